"""The level-q law for q >= 2, common to both protocols.

With ``z^q = x^q - abar^{q-1}`` (Eqs. 3, 4)::

    alpha^q = (G^q)^{-1} [ -C^q z^q - c^{q-1} - F^q - Dhat^q + dabar^{q-1} ]
                                                      # Eqs. (16), (21)
    u       = (G^n)^+    [ -C^n z^n - c^{n-1} - F^n - Dhat^n + dabar^{n-1} ]
                                                      # Eq. (26), fixed
    c^q     = (G^q)^T z^q                            (cross term for q + 1)

with ``G^+ = G^T (G G^T)^{-1}``.  The paper's printed form
``-(G)^{-1}[C z + c + F - dabar + Dhat]`` is the same expression.
"""

import numpy as np
import control as ct

from masndo.blocks.jacobian import mark_complex_step
from masndo.blocks.signals import vec
from masndo.errors import SettingsError

__all__ = ["backstepping_law"]


def backstepping_law(compiled_model, q, Cq, name=None):
    """The level-q law (q >= 2) with gain ``Cq`` (an (m, m) array).

    Inputs ``x1 .. xq``, ``abar{q-1}``, ``dabar{q-1}``, ``Dhat{q}``,
    ``c{q-1}``; outputs ``alpha{q}`` (``u`` if q = n), ``z{q}`` and, if
    q < n, ``c{q}``."""
    cm = compiled_model
    n, m, s = cm.n, cm.m, cm.s
    if not 2 <= q <= n:
        raise SettingsError(f"backstepping_law: level `q` must be in "
                            f"2..{n}, got {q}")
    nbar = q * m
    final = q == n

    def outfcn(t, x, u, params):
        xbar = u[:nbar]
        abar, dabar, Dhat, cprev = u[nbar:].reshape(4, m)
        z = xbar[-m:] - abar                                  # Eq. (3)
        rhs = -Cq @ z - cprev - cm.F(q, xbar) - Dhat + dabar
        v = cm.solve_G(q, xbar, rhs)                          # Eqs. (21), (26)
        if final:
            return np.concatenate([v, z])
        return np.concatenate([v, z, cm.G(q, xbar).T @ z])

    inputs = [v for k in range(1, q + 1) for v in vec(f"x{k}", m)]
    inputs += (vec(f"abar{q - 1}", m) + vec(f"dabar{q - 1}", m)
               + vec(f"Dhat{q}", m) + vec(f"c{q - 1}", m))
    outputs = (vec("u", s) if final else vec(f"alpha{q}", m)) + vec(f"z{q}", m)
    if not final:
        outputs += vec(f"c{q}", m)
    return mark_complex_step(ct.nlsys(None, outfcn, inputs=inputs,
                                      outputs=outputs,
                                      name=name or f"law{q}"))
