"""Control laws: the virtual laws alpha^q and the final law u.

Every law block is static (no states) and follows one contract: the level-q
block reads the agent's ``x1 .. xq``, ``Dhat{q}`` and, for q >= 2, the
previous level's filter (``abar{q-1}``, ``dabar{q-1}``) and cross term
``c{q-1}``; it publishes ``alpha{q}`` (``u`` at q = n), its surface error
``z{q}`` (q >= 2) and the cross term ``c{q}`` (q < n) the next level needs.

The two protocols differ only at level 1 (`first_level`); levels
q >= 2 are the same for both (`backstepping`).
"""

from masndo.blocks.laws.backstepping import backstepping_law
from masndo.blocks.laws.first_level import (
    corrected_first_law, paper_first_law, velocity_message)

__all__ = ["backstepping_law", "corrected_first_law", "paper_first_law",
           "velocity_message"]
