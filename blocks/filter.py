"""The first-order DSC filter of one level, Eq. (5), generated on its own.

``Gamma dabar/dt + abar = alpha`` with ``Gamma = diag(tau)``: the
protocols' definition (`masndo.protocols.DSCProtocol.dsc_filter`) through
`masndo.blocks.generated`.  Input ``alpha{q}[l]``; state and output
``abar{q}[l]``; second output ``dabar{q}[l] = (alpha - abar) / tau``.
"""

from masndo.blocks.gains import as_vector

__all__ = ["dsc_filter"]


def _model_for(m, n_min):
    """A shipped model with m outputs and n >= n_min (the filter, the
    consensus error and the monitor do not read the model)."""
    from masndo.errors import DimensionError
    from masndo.models import MODELS, get_model
    for key in sorted(MODELS):
        mdl = get_model(key)
        if mdl.m == m and mdl.n >= n_min and not mdl.has_events:
            return mdl.compile()
    raise DimensionError(f"no shipped model has m = {m} outputs and n >= "
                         f"{n_min} levels; build the network's blocks with "
                         f"`Network.agent_blocks`")


def dsc_filter(q, m, tau, name=None):
    """The level-q filter with time constants ``tau`` (scalar or (m,))."""
    from masndo.blocks.generated import standalone_block
    tau = as_vector(tau, m, f"tau (level {q})", positive=True)
    return standalone_block("corrected", _model_for(m, q + 1), f"filter{q}",
                            {f"tau{q}": tau}, name=name or f"filter{q}")
