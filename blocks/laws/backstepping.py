"""The level-q law for q >= 2, common to both protocols, generated on its
own from the protocols' definition (`masndo.protocols.DSCProtocol.level`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy.typing as npt

from masndo.errors import SettingsError

if TYPE_CHECKING:
    import control

    from masndo.models.base import CompiledModel

__all__ = ["backstepping_law"]


def backstepping_law(compiled_model: CompiledModel, q: int,
                     Cq: npt.ArrayLike, name: str | None = None
                     ) -> control.NonlinearIOSystem:
    """The level-q law (q >= 2) with gain ``Cq`` (an (m, m) array).

    Inputs ``x1 .. xq``, ``abar{q-1}``, ``dabar{q-1}``, ``Dhat{q}``,
    ``c{q-1}``; outputs ``alpha{q}`` (``u`` if q = n), ``z{q}`` and, if
    q < n, ``c{q}``.  No states.  Its python-control parameters are
    ``_C{q}`` and the model's (the agent prefix is empty).

    Parameters
    ----------
    compiled_model : CompiledModel
        The agent's model at its parameter values (the block's defaults).
    q : int
        The level, 2..n.
    Cq : array_like
        The (m, m) gain, symmetric positive definite (a scalar is taken
        as that many times the identity).  It is checked when the block
        is evaluated (a `masndo.errors.SettingsError` then), not here.
    name : str, optional
        The system's name (``law{q}`` by default).

    Returns
    -------
    control.NonlinearIOSystem

    Raises
    ------
    masndo.errors.SettingsError
        If `q` is not in 2..n.

    Examples
    --------
    >>> import numpy as np
    >>> from masndo.blocks import backstepping_law
    >>> from masndo.models import get_model
    >>> law = backstepping_law(get_model("paper").compile(), 2, np.eye(2))
    >>> law.input_labels[4:]
    ['abar1[0]', 'abar1[1]', 'dabar1[0]', 'dabar1[1]', 'Dhat2[0]',
     'Dhat2[1]', 'c1[0]', 'c1[1]']
    >>> law.output_labels           # q = n: the control input u
    ['u[0]', 'u[1]', 'z2[0]', 'z2[1]']
    """
    from masndo.blocks.generated import standalone_block
    n = compiled_model.n
    if not 2 <= q <= n:
        raise SettingsError(f"backstepping_law: level `q` must be in "
                            f"2..{n}, got {q}")
    return standalone_block("corrected", compiled_model, f"law{q}",
                            {f"C{q}": Cq}, name=name or f"law{q}")
