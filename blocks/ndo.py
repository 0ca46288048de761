"""The nonlinear disturbance observer (NDO) of one level, Eqs. (9)-(25).

For level q, with a designed function ``P^q(xbar^q)`` and
``L^q = dP^q/dx^q``::

    Dhat^q = eta^q + P^q                                            # Eq. (9)
    deta^q/dt = -L^q eta^q - L^q (P^q + F^q + G^q x^{q+1})          # Eq. (10)

(``x^{n+1} := u``), so that ``Dtilde = D - Dhat`` obeys
``dDtilde/dt = dD/dt - L Dtilde`` (Eq. 28).  The block's inputs are
``x1[l] .. xq[l]`` and ``x{q+1}[l]`` (or ``u[k]`` at q = n), its state is
``eta{q}[l]``, its output ``Dhat{q}[l]``.
"""

import numpy as np
import control as ct

from masndo.blocks.gains import as_matrix, as_vector
from masndo.blocks.jacobian import mark_complex_step
from masndo.blocks.signals import vec
from masndo.errors import DimensionError

__all__ = ["LinearGain", "NonlinearGain", "ndo_block", "ndo_initial_state",
           "null_observer"]


class LinearGain:
    """``P(xbar) = L x^q + p`` with a constant (m, m) ``L``."""

    def __init__(self, L, p=0.0, m=None):
        L = np.asarray(L, dtype=float)
        m = m if m is not None else (L.shape[0] if L.ndim else None)
        if m is None:
            raise DimensionError("LinearGain: give `m` when `L` is a "
                                 "scalar")
        self.m = m
        self.L_matrix = as_matrix(L, m, "L", positive_definite=False)
        self.p = as_vector(p, m, "p")

    def P(self, xbar):
        """``P(xbar)``: ``xbar`` holds levels 1..q, the last m are x^q."""
        return self.L_matrix @ xbar[-self.m:] + self.p

    def L(self, xbar):
        """``dP/dx^q``, shape (m, m)."""
        return self.L_matrix

    def __repr__(self):
        return f"LinearGain(L={self.L_matrix.tolist()}, p={self.p.tolist()})"


class NonlinearGain:
    """A general ``P`` with its Jacobian ``L = dP/dx^q``.

    Parameters
    ----------
    P : callable
        ``P(xbar) -> array`` of shape (m,), ``xbar`` of shape (q*m,).
    L : callable
        ``L(xbar) -> array`` of shape (m, m), the Jacobian of ``P`` with
        respect to the last m entries of ``xbar`` (that is, x^q).
    """

    def __init__(self, P, L, m):
        self.m = m
        self._P, self._L = P, L

    def P(self, xbar):
        return _real_unless_complex(self._P(xbar)).reshape(self.m)

    def L(self, xbar):
        return _real_unless_complex(self._L(xbar)).reshape(self.m, self.m)


def _real_unless_complex(value):
    """A float array, or a complex one for complex arguments (the
    complex-step Jacobians of `masndo.analysis.linearize`)."""
    out = np.asarray(value)
    return out if np.iscomplexobj(out) else out.astype(float, copy=False)


def ndo_block(compiled_model, q, gain, name=None):
    """The level-q NDO of an agent whose model is `compiled_model`
    (a `CompiledModel`), with design function `gain` (`LinearGain` or
    `NonlinearGain`)."""
    cm = compiled_model
    n, m, s = cm.n, cm.m, cm.s
    nbar = q * m

    def updfcn(t, eta, u, params):
        xbar, nxt = u[:nbar], u[nbar:]
        L = gain.L(xbar)
        return -L @ eta - L @ (gain.P(xbar) + cm.F(q, xbar)
                               + cm.G(q, xbar) @ nxt)

    def outfcn(t, eta, u, params):
        return eta + gain.P(u[:nbar])

    inputs = [v for k in range(1, q + 1) for v in vec(f"x{k}", m)]
    inputs += vec(f"x{q + 1}", m) if q < n else vec("u", s)
    return mark_complex_step(ct.nlsys(
        updfcn, outfcn, inputs=inputs, outputs=vec(f"Dhat{q}", m),
        states=vec(f"eta{q}", m), name=name or f"ndo{q}"))


def ndo_initial_state(gain, xbar0, Dhat0=None):
    """``eta(0) = Dhat(0) - P(xbar(0))``; ``Dhat(0) = 0`` by default."""
    Dhat0 = np.zeros(gain.m) if Dhat0 is None else np.asarray(Dhat0, float)
    return Dhat0 - gain.P(np.asarray(xbar0, dtype=float))


def null_observer(q, m, name=None):
    """A stand-in for the level-q NDO that estimates nothing
    (``Dhat{q} = 0``), used for runs "without the NDO"."""
    zero = np.zeros(m)
    return ct.nlsys(None, lambda t, x, u, params: zero, inputs=0,
                    outputs=vec(f"Dhat{q}", m),
                    name=name or f"ndo{q}")

