"""A continuous python-control block as a discrete-time block of step h.

`discretize` turns one block of the networked loop into a block with
``dt = h`` that reads and publishes the same signal names, with its inputs
held over each step (zero-order hold):

==========================  ==============================  ===============
block                       discrete-time block              local order
==========================  ==============================  ===============
linear `StateSpace` with    exact zero-order hold,           exact under ZOH
states (filters)            ``control.sample_system(sys,
                            h, method='zoh')``
no states (consensus,       the same output function (the    exact
monitor, laws, sources)     same D), ``dt = h``; a source's
                            output is sampled at t_k
`NonlinearIOSystem` with    ``substeps`` classical RK4        RK4: global
states (NDO, plant, an ME   steps of ``h / substeps`` over   error O(h^4)
FMU plant)                  ``[t_k, t_k + h]``, inputs held  per block
==========================  ==============================  ===============

A sampled block's output function is the continuous block's own, evaluated
at the sample ``(t_k, x_k, u_k)``.  The wrapper forwards `close` to a
continuous block that holds resources (an FMU plant), so a sampled loop
releases them as the continuous loop does.
"""

import numpy as np
import control as ct

from masndo.errors import SettingsError

__all__ = ["discretize", "SampledBlock", "rk4_step", "DISCRETIZE_METHODS",
           "samples_per"]

#: Methods for blocks that are neither linear nor static.
DISCRETIZE_METHODS = ("rk4",)


class SampledBlock(ct.NonlinearIOSystem):
    """A continuous `NonlinearIOSystem` advanced by fixed-step RK4 over each
    sample step, inputs held; or, without states, its output function at
    ``dt = h``.

    Parameters
    ----------
    sys : control.NonlinearIOSystem
        The continuous block (``sys.dt == 0``), not a `StateSpace` (see
        `discretize`, which samples those exactly).
    h : float
        The step (s), > 0.
    substeps : int
        RK4 steps per sample, >= 1.

    Attributes
    ----------
    continuous : control.NonlinearIOSystem
        The block discretised.
    h : float
    substeps : int

    Notes
    -----
    Callbacks follow python-control, with `x` of shape (nstates,) and `u` of
    shape (ninputs,):

    - ``updfcn(t, x, u, params) -> x_next``, shape (nstates,): the RK4
      solution at ``t + h`` of ``dx/dt = f(s, x, u)`` from ``x`` at ``t``
      with `u` held, ``f = sys.updfcn``;
    - ``outfcn(t, x, u, params) -> y = sys.outfcn(t, x, u, params)`` (the
      state itself when the continuous block has no output function).
    """

    def __init__(self, sys, h, substeps=1):
        h, substeps = _check_step(h, substeps)
        self.continuous, self.h, self.substeps = sys, h, substeps
        f, g = sys.updfcn, sys.outfcn
        dt = h / substeps

        def updfcn(t, x, u, params):
            return rk4_step(f, t, x, u, params, dt, substeps)

        if g is None:
            def outfcn(t, x, u, params):
                return np.array(x, dtype=float)
        else:
            outfcn = g
        super().__init__(updfcn if sys.nstates else None, outfcn,
                         inputs=list(sys.input_labels),
                         outputs=list(sys.output_labels),
                         states=list(sys.state_labels) if sys.nstates else None,
                         params=dict(sys.params), dt=h, name=sys.name)
        # what the loop's evaluation order knows of the continuous block
        for attr in ("direct_feedthrough", "jacobian_method"):
            if hasattr(sys, attr):
                setattr(self, attr, getattr(sys, attr))

    @property
    def closed(self):
        """True once the continuous block's resources are released (always
        True for a block that holds none)."""
        if not hasattr(self.continuous, "close"):
            return True
        return bool(getattr(self.continuous, "closed", False))

    def close(self):
        """Close the continuous block (an FMU plant), if it holds
        resources."""
        if not self.closed:
            self.continuous.close()


def discretize(sys, h, method="rk4", substeps=1):
    """The block `sys` as a discrete-time block of step `h`.

    Parameters
    ----------
    sys : control.StateSpace or control.NonlinearIOSystem
        A continuous block (``dt = 0``); a discrete block of step `h` is
        returned as it is.
    h : float
        The sample step (s), > 0.
    method : {'rk4'}
        The method for a nonlinear block with states (classical RK4).
    substeps : int
        RK4 steps per sample step, >= 1.

    Returns
    -------
    control.StateSpace or SampledBlock
        With ``dt = h``, the name and signal names of `sys`: a linear block
        with states sampled exactly (``sample_system(sys, h, 'zoh')``), a
        static linear block with the same ``D``, any other block as a
        `SampledBlock`.
    """
    h, substeps = _check_step(h, substeps)
    if method not in DISCRETIZE_METHODS:
        raise SettingsError(f"`method` must be one of "
                            f"{DISCRETIZE_METHODS}, got {method!r}")
    if ct.isdtime(sys, strict=True):
        if not np.isclose(sys.dt, h, rtol=1e-9, atol=0.0):
            raise SettingsError(f"block {sys.name}: it is discrete with "
                                f"dt = {sys.dt}, not the loop's step h = "
                                f"{h}; build it with dt={h}")
        return sys
    names = dict(inputs=list(sys.input_labels),
                 outputs=list(sys.output_labels), name=sys.name)
    if isinstance(sys, ct.StateSpace):
        if sys.nstates == 0:
            return ct.ss(sys.A, sys.B, sys.C, sys.D, dt=h, **names)
        return ct.sample_system(sys, h, method="zoh", name=sys.name)
    return SampledBlock(sys, h, substeps)


def rk4_step(f, t, x, u, params, dt, substeps=1):
    """`substeps` classical RK4 steps of size `dt` from ``(t, x)`` for
    ``dx/dt = f(t, x, u, params)`` with `u` held; shape (nstates,)."""
    x = np.array(x, dtype=float)
    for k in range(substeps):
        s = t + k * dt
        k1 = f(s, x, u, params)
        k2 = f(s + dt / 2, x + dt / 2 * k1, u, params)
        k3 = f(s + dt / 2, x + dt / 2 * k2, u, params)
        k4 = f(s + dt, x + dt * k3, u, params)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x


#: The most samples (``horizon / h + 1``) a sampled run may take: the
#: loop's outputs and states are kept at each, so more would not fit in
#: memory.
MAX_SAMPLES = 10**7


def _check_step(h, substeps, horizon=None, names=None):
    """``(h, substeps)`` checked: h a finite number > 0, substeps an
    integer >= 1 and, with `horizon`, at most `MAX_SAMPLES` samples over
    it (`ResourceError` beyond).  `names` maps ``h``, ``substeps`` and
    ``horizon`` to what the messages call them (a command-line option such
    as ``--substeps``; the Python names by default)."""
    from masndo.errors import ResourceError
    names = {"h": "h", "substeps": "substeps", "horizon": "horizon",
             **(names or {})}

    def example(name, value):
        return f"{name} {value}" if name.startswith("-") else \
            f"{name}={value}"

    given = h
    try:
        h = float(h)
    except (TypeError, ValueError):
        h = np.nan
    if isinstance(given, (bool, np.bool_)) or not (np.isfinite(h) and h > 0):
        raise SettingsError(f"`{names['h']}` must be a finite number > 0 "
                            f"(the sample step in seconds); found "
                            f"{given!r}; e.g. {example(names['h'], 0.001)}")
    if isinstance(substeps, bool) or not isinstance(
            substeps, (int, np.integer)) or substeps < 1:
        raise SettingsError(f"`{names['substeps']}` must be an integer >= 1 "
                            f"(RK4 steps per sample step); found "
                            f"{substeps!r}; e.g. "
                            f"{example(names['substeps'], 1)}")
    if horizon is not None and np.isfinite(horizon) and horizon > 0 and \
            horizon / h + 1 > MAX_SAMPLES:
        raise ResourceError(
            f"`{names['h']}` = {h:g} s over `{names['horizon']}` = "
            f"{horizon:g} s is {horizon / h + 1:.3g} samples, more than "
            f"MAX_SAMPLES = {MAX_SAMPLES:g} (the loop's outputs and states "
            f"are kept at each sample, which would not fit in memory); give "
            f"a step of at least {horizon / (MAX_SAMPLES - 1):.3g} s or a "
            f"shorter {names['horizon']}")
    return h, int(substeps)


def samples_per(dt, h):
    """The number of steps h in `dt` if `dt` is a whole multiple (>= 1) of
    h (to a relative 1e-9), else None."""
    every = dt / h
    if abs(every - round(every)) > 1e-9 * max(1.0, every) or round(every) < 1:
        return None
    return int(round(every))
