"""The level-q law for q >= 2, common to both protocols, generated on its
own from the protocols' definition (`masndo.protocols.DSCProtocol.level`).
"""

from masndo.errors import SettingsError

__all__ = ["backstepping_law"]


def backstepping_law(compiled_model, q, Cq, name=None):
    """The level-q law (q >= 2) with gain ``Cq`` (an (m, m) array).

    Inputs ``x1 .. xq``, ``abar{q-1}``, ``dabar{q-1}``, ``Dhat{q}``,
    ``c{q-1}``; outputs ``alpha{q}`` (``u`` if q = n), ``z{q}`` and, if
    q < n, ``c{q}``."""
    from masndo.blocks.generated import standalone_block
    n = compiled_model.n
    if not 2 <= q <= n:
        raise SettingsError(f"backstepping_law: level `q` must be in "
                            f"2..{n}, got {q}")
    return standalone_block("corrected", compiled_model, f"law{q}",
                            {f"C{q}": Cq}, name=name or f"law{q}")
