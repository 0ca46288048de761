"""The nonlinear disturbance observer (NDO) of one level, Eqs. (9)-(25).

For level q, with a designed function ``P^q(xbar^q)`` and
``L^q = dP^q/dx^q``::

    Dhat^q = eta^q + P^q                                            # Eq. (9)
    deta^q/dt = -L^q eta^q - L^q (P^q + F^q + G^q x^{q+1})          # Eq. (10)

(``x^{n+1} := u``), so that ``Dtilde = D - Dhat`` obeys
``dDtilde/dt = dD/dt - L Dtilde`` (Eq. 28).  The block's inputs are
``x1[l] .. xq[l]`` and ``x{q+1}[l]`` (or ``u[k]`` at q = n), its state is
``eta{q}[l]``, its output ``Dhat{q}[l]``.  The equations are the
protocols' definition (`masndo.protocols.dsc`); this module holds the
design functions ``P`` (`LinearGain`, `NonlinearGain`) and `ndo_block`,
the observer generated on its own.
"""

import numpy as np

from masndo.blocks.gains import as_matrix, as_vector
from masndo.errors import DimensionError

__all__ = ["LinearGain", "NonlinearGain", "ndo_block", "is_linear_gain"]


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


def is_linear_gain(gain):
    """Whether observer design `gain` is linear (``P = L x^q + p``, a
    `LinearGain` or any design with an ``L_matrix``): its ``L`` and ``p``
    are then gains of the protocol's definition; a `NonlinearGain` (user
    callables) is not."""
    return hasattr(gain, "L_matrix")


def _real_unless_complex(value):
    """A float array, or a complex one for complex arguments (the
    complex-step Jacobians of `masndo.analysis.linearize`)."""
    out = np.asarray(value)
    return out if np.iscomplexobj(out) else out.astype(float, copy=False)


def ndo_block(compiled_model, q, gain, name=None):
    """The level-q NDO of an agent whose model is `compiled_model` (a
    `CompiledModel`), with design function `gain` (`LinearGain` or
    `NonlinearGain`): generated from the protocols' observer definition
    (`masndo.protocols.DSCProtocol.observer`, `masndo.blocks.generated`)."""
    from masndo.blocks.generated import standalone_block
    m = compiled_model.m
    if is_linear_gain(gain):
        return standalone_block("corrected", compiled_model, f"ndo{q}",
                                {f"L{q}": gain.L_matrix, f"p{q}": gain.p,
                                 f"Dhat0{q}": np.zeros(m)},
                                name=name or f"ndo{q}")
    return standalone_block("corrected", compiled_model, f"ndo{q}",
                            {f"Dhat0{q}": np.zeros(m)},
                            name=name or f"ndo{q}", ndo_gain=(q, gain))
