"""A continuous python-control block as a discrete-time block of step h.

`discretize` turns one block of the networked loop into a block with
``dt = h`` that reads and publishes the same signal names, with its inputs
held over each step (zero-order hold):

==========================  ==============================  ===============
block                       discrete-time block              local order
==========================  ==============================  ===============
linear `StateSpace` with    exact zero-order hold,           exact under ZOH
states; a generated linear  ``control.sample_system(sys,
block with parameters (the  h, method='zoh')`` (a
DSC filters)                `SampledLinear`: at the run's
                            parameters)
no states (consensus,       the same output function (the    exact
monitor, laws, sources)     same D), ``dt = h``; a source's
                            output is sampled at t_k
`NonlinearIOSystem` with    ``substeps`` classical RK4        RK4: global
states (NDO, plant, an ME   steps of ``h / substeps`` over   error O(h^4)
FMU plant)                  ``[t_k, t_k + h]``, inputs held  per block
==========================  ==============================  ===============

A sampled block's output function is the continuous block's own, evaluated
at the sample ``(t_k, x_k, u_k)``.

An event source (`masndo.events`: an FMU with events, a native plant of a
model with ``sign``/``Piecewise`` terms) becomes an `EventSampledBlock`:
the same RK4 substeps with inputs held, but events handled inside the
step (a sign change of an indicator at a substep's end is located by
bisection on the RK4 step from the substep's start, the event handled and
the substep finished under the new discrete state; a time event splits
the substep at its time; ``completed_step`` after every substep), and an
event iteration at every sample for a block with discrete inputs.  Its
events are kept in its ``events`` list.  The wrapper forwards `close` to a
continuous block that holds resources (an FMU plant), so a sampled loop
releases them as the continuous loop does.
"""

import numpy as np
import control as ct

from masndo.errors import SettingsError, SimulationError
from masndo.events import (ChatterGuard, Event, begin_run, end_run,
                           event_iteration)

__all__ = ["discretize", "SampledBlock", "SampledLinear",
           "EventSampledBlock", "rk4_step",
           "DISCRETIZE_METHODS", "samples_per", "LOCATE_STEP"]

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
    control.StateSpace, SampledLinear or SampledBlock
        With ``dt = h``, the name and signal names of `sys`: a linear block
        with states sampled exactly (``sample_system(sys, h, 'zoh')``; a
        generated one with parameters as a `SampledLinear`), a
        static linear block with the same ``D``, any other block as a
        `SampledBlock` (an event source as an `EventSampledBlock`).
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
    from masndo.blocks.generated import linear_matrices
    if linear_matrices(sys) is not None:
        return SampledLinear(sys, h)
    if isinstance(sys, ct.StateSpace):
        if sys.nstates == 0:
            return ct.ss(sys.A, sys.B, sys.C, sys.D, dt=h, **names)
        return ct.sample_system(sys, h, method="zoh", name=sys.name)
    from masndo.events import is_event_source
    if is_event_source(sys):
        return EventSampledBlock(sys, h, substeps)
    return SampledBlock(sys, h, substeps)


class SampledLinear(ct.NonlinearIOSystem):
    """A generated linear block with parameters (the DSC filter, an
    observer of a linear model) sampled exactly: ``x_{k+1} = Ad x_k + Bd
    u_k + cd``, ``y_k = C x_k + D u_k + e`` with ``(Ad, [Bd cd])`` the
    zero-order hold of its ``(A, [B c])`` (``control.sample_system(...,
    method='zoh')``; the constant term ``c`` is an input held at 1) at
    the run's python-control parameters (computed once per params dict;
    `masndo.blocks.generated.linear_offsets` gives ``c`` and ``e``).

    Attributes
    ----------
    continuous : control.NonlinearIOSystem
    h : float
    A, B, C, D : ndarray
        The sampled matrices at the block's default parameters.
    """

    def __init__(self, sys, h):
        from masndo.blocks.generated import linear_matrices, linear_offsets
        self.continuous, self.h = sys, float(h)
        self._lin = lambda params: (linear_matrices(sys, params),
                                    linear_offsets(sys, params))
        self._dict, self._mats = None, None
        self.A, self.B, self.C, self.D = self._matrices(None)[:4]

        def updfcn(t, x, u, params):
            Ad, Bd, _, _, cd, _ = self._matrices(params)
            return Ad @ x + Bd @ u + cd

        def outfcn(t, x, u, params):
            _, _, C, D, _, e = self._matrices(params)
            return C @ x + D @ u + e

        super().__init__(updfcn, outfcn, inputs=list(sys.input_labels),
                         outputs=list(sys.output_labels),
                         states=list(sys.state_labels),
                         params=dict(sys.params), dt=self.h, name=sys.name)

    def _matrices(self, params):
        if params is not None and params is self._dict:
            return self._mats
        (A, B, C, D), (c, e) = self._lin(params)
        A, B, C, D = (np.atleast_2d(np.asarray(M, dtype=float))
                      for M in (A, B, C, D))
        nu = B.shape[1]
        c = np.asarray(c, dtype=float).reshape(-1)
        if np.any(c):           # the constant term: an input held at 1
            B = np.hstack([B, c.reshape(-1, 1)])
            D = np.hstack([D, np.zeros((D.shape[0], 1))])
        d = ct.sample_system(ct.ss(A, B, C, D), self.h, method="zoh")
        Bd = np.asarray(d.B)
        cd = Bd[:, nu] if np.any(c) else np.zeros(A.shape[0])
        mats = (np.asarray(d.A), Bd[:, :nu], np.asarray(d.C),
                np.asarray(d.D)[:, :nu], cd,
                np.asarray(e, dtype=float).reshape(-1))
        self._dict, self._mats = params, mats
        return mats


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


#: The step (s) to which a sampled event block locates a state event.
LOCATE_STEP = 1e-12


class EventSampledBlock(SampledBlock):
    """An event source (`masndo.events`) advanced over each sample step by
    RK4 substeps with its inputs held, its events handled inside the step.

    Over ``[t_k, t_k + h)``:

    - at the first sample of a run (after `begin_events`), an event
      iteration (not recorded), as the continuous driver starts;
    - if the block has ``discrete_inputs``, an event iteration at ``t_k``
      with the held inputs (an `Event` of kind 'sample'), so the block
      takes them at every sample (they reach its outputs from the next
      sample on: the output at ``t_k`` is evaluated before the update);
    - ``substeps`` RK4 substeps of ``h / substeps``, as `SampledBlock`,
      except that a time event (``next_event_time()``) inside a substep
      splits it at the event's time, and a substep at whose end an
      indicator has changed its domain is re-stepped from its start with
      shorter steps (bisection) until the crossing is located to
      `LOCATE_STEP` s; the event is handled there (event iteration, new
      continuous states) and the substep finished under the new discrete
      state;
    - ``completed_step`` after every (part of a) substep: a step event
      where the block asks for one.

    A block without states has no update: its time events up to ``t_k``
    and its discrete inputs at ``t_k`` are handled when its output at
    ``t_k`` is evaluated (an indicator that depends on the inputs only is
    checked at every sample).

    Attributes
    ----------
    events : list of masndo.events.Event
        The block's events (with `agent`), in time order;
        `begin_events` empties it.
    agent : str or None
        The agent the block belongs to (messages and events), set by
        `masndo.simulate`; None by default.
    terminated : masndo.events.Event or None
        Set when the block asked to terminate; the block is not advanced
        past that time (its update returns the state there).

    Notes
    -----
    The update changes the block's discrete state: evaluate it once per
    sample, in order, as `masndo.simulate` does.
    """

    def __init__(self, sys, h, substeps=1):
        super().__init__(sys, h, substeps)
        self.events, self.terminated = [], None
        #: the agent the block belongs to, for the messages (set by
        #: `masndo.simulate`)
        self.agent = None
        self._nz = int(getattr(sys, "n_event_indicators", 0) or 0)
        self._discrete = tuple(getattr(sys, "discrete_inputs", ()) or ())
        self._last_t, self._last_ud, self._z = None, None, None
        self._sample_ud = None
        self._chatter = ChatterGuard()
        self._started = False       # the first event iteration done
        self._begun = False         # begin_events called for this run
        self._t_seen = None         # the latest time evaluated
        own = self.outfcn
        if sys.nstates:
            self.updfcn = self._advance

            def outfcn(t, x, u, params):
                if self._t_seen is not None and t < self._t_seen:
                    self._run_at(t, x)      # a new run: the time went back
                return own(t, x, u, params)
        else:
            def outfcn(t, x, u, params):
                self._run_at(t, x)
                self._stateless(t, u)
                return own(t, x, u, params)

        self.outfcn = outfcn

    def reset_events(self):
        """Forget the recorded events and the run's progress (a new run
        starts with its first event iteration)."""
        self.events, self.terminated = [], None
        self._last_t, self._last_ud, self._z = None, None, None
        self._sample_ud = None
        self._chatter = ChatterGuard()
        self._started = False
        self._t_seen = None

    def begin_events(self, t0, x0):
        """Start a run at ``(t0, x0)``: `reset_events`, then the continuous
        block's ``begin_events(t0, x0)`` (the protocol's start of a run: an
        FMU is reset) where it has one.  `masndo.simulate` calls it before
        the first sample (and `end_events` after the last); a block run on
        its own (python-control's ``input_output_response``) calls it
        itself at its first update (a block without states: its first
        output) and at any evaluation whose time goes back (a new run)."""
        self.reset_events()
        self._begun, self._t_seen = True, float(t0)
        begin_run([self.continuous], t0, [np.asarray(x0, dtype=float)])

    def end_events(self):
        """End a run: the continuous block's ``end_events()`` where it has
        one."""
        self._begun = False
        error = end_run([self.continuous])
        if error is not None:
            raise error

    def _run_at(self, t, x):
        """Begin a run at `t` if none is begun or the time went back."""
        if not self._begun or t < self._t_seen:
            self.begin_events(t, x)
        elif t > self._t_seen:
            self._t_seen = t

    # -- the protocol -------------------------------------------------------

    def _describe(self, blk=None):
        return f"block {self.name}" + (f" (agent {self.agent})"
                                       if self.agent else "")

    def _record(self, t, kind, indicators=()):
        if kind != "sample":
            msg = self._chatter.record(t, [self.name],
                                       lambda n: self._describe())
            if msg is not None:
                raise SimulationError(msg, time=float(t))
        ev = Event(time=float(t), block=self.name, agent=self.agent,
                   kind=kind, indicators=tuple(int(i) for i in indicators))
        self.events.append(ev)
        return ev

    def _f(self, t, x, u, params=None):
        from masndo import control_adapter as _ct
        return np.asarray(_ct.update(self.continuous, t, x, u),
                          dtype=float).reshape(-1)

    def _indicators(self, t, x, u):
        if not self._nz:
            return np.zeros(0)
        return np.asarray(self.continuous.event_indicators(t, x, u),
                          dtype=float).reshape(-1)

    def _iterate(self, t, x, u):
        """The event iteration at `t` (`x`, `u` held;
        `masndo.events.event_iteration`): the state after it, or None if
        the block asked to terminate."""
        new, _, stopped = event_iteration(
            t, [self.continuous], [x], [u], describe=self._describe)
        if stopped is not None:
            self.terminated = self._record(t, "terminate")
            return None
        x = np.array(x, dtype=float)
        if new[0] is not None and x.size:
            x = np.asarray(new[0], dtype=float).reshape(-1)
        return x

    def _after_step(self, t, x, u):
        """``completed_step`` at ``(t, x)``: whether a step event is due;
        None if the block asked to terminate."""
        enter, term = self.continuous.completed_step(t, x, u)
        if term:
            self.terminated = self._record(t, "terminate")
            return None
        return bool(enter)

    # -- a block with states ------------------------------------------------

    def _advance(self, t, x, u, params=None):
        """The state at ``t + h`` from ``x`` at `t` (`updfcn`)."""
        x = np.array(x, dtype=float)
        u = np.asarray(u, dtype=float)
        self._run_at(t, x)
        if self.terminated is not None:
            return x
        first, self._started = not self._started, True
        if self._discrete or first:
            if self._sample_changed(u):
                self._record(t, "sample")
            xi = self._iterate(t, x, u)
            if xi is None:
                return x
            x = xi
        z = self._indicators(t, x, u)
        n, dt = self.substeps, self.h / self.substeps
        s = float(t)
        for k in range(n):
            end = t + (k + 1) * dt
            while s < end:
                tev = float(self.continuous.next_event_time())
                if tev <= s:        # due (at a sample a rounding put past)
                    self._record(s, "time")
                    xi = self._iterate(s, x, u)
                    if xi is None:
                        return x
                    x = xi
                    z = self._indicators(s, x, u)
                    continue
                stop, timed = end, False
                if s < tev <= end:
                    stop, timed = tev, True
                # a whole substep is the step of `rk4_step`, bit for bit
                step = dt if s == t + k * dt and not timed else stop - s
                x1 = rk4_step(self._f, s, x, u, None, step)
                z1 = self._indicators(stop, x1, u)
                kinds = []
                if np.any((z1 > 0) != (z > 0)):
                    stop, x1, crossed = self._locate(s, x, u, step, z)
                    kinds.append(("state", crossed))
                    timed = False
                due = self._after_step(stop, x1, u)
                if due is None:
                    return x1
                if due:
                    kinds.append(("step", ()))
                if timed:
                    kinds.append(("time", ()))
                s, x = stop, x1
                if kinds:
                    for kind, ix in kinds:
                        self._record(s, kind, ix)
                    xi = self._iterate(s, x, u)
                    if xi is None:
                        return x
                    x = xi
                z = self._indicators(s, x, u)
        return x

    def _locate(self, s, x, u, dt, z):
        """Bisect the RK4 step from ``(s, x)``: the shortest step whose end
        shows an indicator in its new domain, to `LOCATE_STEP`:
        ``(t_e, x_e, crossed)``."""
        a, b = 0.0, dt
        xb = rk4_step(self._f, s, x, u, None, b)
        while b - a > LOCATE_STEP:
            m = a + (b - a) / 2
            if m <= a or m >= b:
                break
            xm = rk4_step(self._f, s, x, u, None, m)
            zm = self._indicators(s + m, xm, u)
            if np.any((zm > 0) != (z > 0)):
                b, xb = m, xm
            else:
                a = m
        te = s + b
        zb = self._indicators(te, xb, u)
        return te, xb, np.flatnonzero((zb > 0) != (z > 0))

    # -- a block without states ---------------------------------------------

    def _stateless(self, t, u):
        """Handle the events of a stateless block up to `t` (its output)."""
        u = np.asarray(u, dtype=float)
        same = t == self._last_t and np.array_equal(self._ud(u),
                                                    self._last_ud)
        if self.terminated is not None or same:
            return
        x = np.zeros(0)
        while True:
            tev = float(self.continuous.next_event_time())
            if not tev <= t:
                break
            self._record(tev, "time")
            if self._iterate(tev, x, u) is None:
                return
        first, self._started = not self._started, True
        kinds = []
        z = self._indicators(t, x, u)
        if self._z is not None and z.size:
            crossed = np.flatnonzero((z > 0) != (self._z > 0))
            if crossed.size:
                kinds.append(("state", crossed))
        if self._sample_changed(u):
            kinds.append(("sample", ()))
        if kinds or first or self._discrete:
            for kind, ix in kinds:
                self._record(t, kind, ix)
            if self._iterate(t, x, u) is None:
                return
            z = self._indicators(t, x, u)
        self._last_t, self._last_ud, self._z = t, self._ud(u), z

    def _sample_changed(self, u):
        """Whether the discrete inputs at this sample differ from those of
        the last one (not at the first sample: like the start of every
        run, that iteration is not recorded): a 'sample' event is recorded
        only then, though the event iteration that sets them runs at every
        sample."""
        if not self._discrete:
            return False
        ud = self._ud(u)
        last, self._sample_ud = self._sample_ud, ud
        return last is not None and not np.array_equal(last, ud,
                                                       equal_nan=True)

    def _ud(self, u):
        u = np.asarray(u, dtype=float)
        return u[list(self._discrete)] if self._discrete else u[:0]
