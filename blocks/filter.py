"""The first-order DSC filter of one level, Eq. (5), generated on its own.

``Gamma dabar/dt + abar = alpha`` with ``Gamma = diag(tau)``: the
protocols' definition (`masndo.protocols.DSCProtocol.dsc_filter`) through
`masndo.blocks.generated`.  Input ``alpha{q}[l]``; state and output
``abar{q}[l]``; second output ``dabar{q}[l] = (alpha - abar) / tau``.
"""

from __future__ import annotations

import functools
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt
import sympy as sp

from masndo.blocks.gains import as_vector

if TYPE_CHECKING:
    import control

    from masndo.models.base import CompiledModel

__all__ = ["dsc_filter", "generic_model"]


@functools.lru_cache(maxsize=64)
def generic_model(n: int, m: int) -> CompiledModel:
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


def dsc_filter(q: int, m: int, tau: npt.ArrayLike,
               name: str | None = None) -> control.NonlinearIOSystem:
    """The level-q filter with time constants ``tau`` (scalar or (m,)).

    ``tau_l dabar{q}[l]/dt + abar{q}[l] = alpha{q}[l]``: input
    ``alpha{q}[l]``, state and output ``abar{q}[l]``, second output
    ``dabar{q}[l] = (alpha - abar) / tau`` (module docstring).  The block
    is linear, marked so (`masndo.blocks.discretize` samples it
    exactly); its python-control parameter is ``_tau{q}`` (the agent
    prefix is empty).

    Parameters
    ----------
    q : int
        The level, >= 1 (a loop of order n has filters at levels 1 to
        n-1).
    m : int
        The number of outputs (components).
    tau : array_like
        The time constants (s), a scalar (the same for every component)
        or a length-m vector, every entry > 0.
    name : str, optional
        The system's name (``filter{q}`` by default).

    Returns
    -------
    control.NonlinearIOSystem

    Raises
    ------
    masndo.errors.DimensionError
        If `m` is not a positive int, or `tau` is not a scalar or a
        length-m vector of finite numbers > 0.

    Examples
    --------
    >>> import numpy as np
    >>> from masndo.blocks import dsc_filter
    >>> f = dsc_filter(1, 2, [0.05, 0.1])
    >>> f.input_labels, f.state_labels
    (['alpha1[0]', 'alpha1[1]'], ['abar1[0]', 'abar1[1]'])
    >>> f.output_labels
    ['abar1[0]', 'abar1[1]', 'dabar1[0]', 'dabar1[1]']
    >>> f.output(0.0, np.zeros(2), np.array([1.0, 1.0]))
    array([ 0.,  0., 20., 10.])
    """
    from masndo.blocks.generated import standalone_block
    tau = as_vector(tau, m, f"tau (level {q})", positive=True)
    return standalone_block("corrected", _model_for(m, q + 1), f"filter{q}",
                            {f"tau{q}": tau}, name=name or f"filter{q}")
