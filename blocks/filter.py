"""The first-order DSC filter of one level, Eq. (5), generated on its own.

``Gamma dabar/dt + abar = alpha`` with ``Gamma = diag(tau)``: the
protocols' definition (`masndo.protocols.DSCProtocol.dsc_filter`) through
`masndo.blocks.generated`.  Input ``alpha{q}[l]``; state and output
``abar{q}[l]``; second output ``dabar{q}[l] = (alpha - abar) / tau``.
"""

import functools

import numpy as np
import sympy as sp

from masndo.blocks.gains import as_vector

__all__ = ["dsc_filter", "generic_model"]


@functools.lru_cache(maxsize=64)
def generic_model(n, m):
    """A generic symbolic strict-feedback model with `n` levels and `m`
    outputs (``dx^q/dt = x^{q+1}``, ``dx^n/dt = u``, s = m, no
    parameters), compiled: the blocks that do not read the model (the
    filter, the consensus error, the monitor) are generated for it, at any
    size."""
    from masndo.models.base import StrictFeedbackModel

    class _Generic(StrictFeedbackModel):
        name = f"generic_n{n}_m{m}"
        description = (f"generic chain of integrators, n={n}, m={m} (the "
                       f"model-free standalone blocks)")
        parameters = {}

        def equations(self, x, p):
            return ([sp.zeros(m, 1) for _ in range(n)],
                    [sp.eye(m) for _ in range(n)], None)

    _Generic.n, _Generic.m, _Generic.s = n, m, m
    return _Generic().compile()


def _model_for(m, n_min):
    """The generic model (`generic_model`) with `m` outputs and ``max(2,
    n_min)`` levels."""
    from masndo.errors import DimensionError
    if not isinstance(m, (int, np.integer)) or isinstance(m, bool) or m < 1:
        raise DimensionError(f"`m` (the number of outputs) must be a "
                             f"positive int, got {m!r}")
    return generic_model(max(2, int(n_min)), int(m))


def dsc_filter(q, m, tau, name=None):
    """The level-q filter with time constants ``tau`` (scalar or (m,))."""
    from masndo.blocks.generated import standalone_block
    tau = as_vector(tau, m, f"tau (level {q})", positive=True)
    return standalone_block("corrected", _model_for(m, q + 1), f"filter{q}",
                            {f"tau{q}": tau}, name=name or f"filter{q}")
