"""The hybrid driver: a continuous python-control system with events.

`hybrid_response` is `control.input_output_response` for a continuous
system that holds event sources (blocks speaking the protocol of
`masndo.events`: an FMU Model Exchange block, a native plant of a model
with ``sign``/``Piecewise`` terms), run as the FMI 2.0 Model Exchange
master algorithm runs an FMU (FMI 2.0.4, section 3.2.3):

1. Before the first step every source's ``begin_events(t0, x0)`` restores
   the discrete state a run starts from (an FMU that has run before is
   reset), so a second run of the same blocks gives the same result; at
   the end of the run, normally or not, ``end_events()``.  A source
   without these methods is used as it is.  At the first time an event
   iteration sets up the discrete states (and the discrete inputs) of
   every source, as after FMI's initialization.
2. The continuous states are integrated step by step by one of scipy's
   `OdeSolver` classes (`masndo.loop.simulate.SOLVER_METHODS`, with the
   tolerances `scipy.integrate.solve_ivp` takes), its ``t_bound`` set to
   the next time event (``next_event_time()`` of every source), which is
   hit exactly.
3. After every accepted step the event indicators of every source are
   compared with those at the step's start: a domain change (``z > 0`` to
   ``z <= 0`` or back) is a state event.  Its time is located on the
   step's dense output, by `scipy.optimize.brentq` and then a bisection on
   the domain itself down to two units in the last place of t; the step
   is cut at the first point where the crossing indicator already shows
   its new domain.  ``completed_step`` of every source that needs it (an
   FMU's ``needs_completed_step``) then runs at the step's end (a step
   event where one asks for it).
4. At an event (state, time or step) every source enters event mode and
   the event iteration runs (`masndo.events.event_iteration`): one
   ``update_discrete`` of every source per round, with the loop's signals
   recomputed between rounds (`masndo.loop.onepass.OnePass`, or the
   interconnect's own sweeps), until no source asks for another round and
   no source's inputs changed in the last one (a discrete output of one
   block feeding another), at most `masndo.events.MAX_EVENT_ITERATIONS`
   rounds; then every source leaves event mode, the continuous states
   that changed are written into the loop's state, and the solver
   restarts from there.

A system without continuous states has no solver: the driver hops from
output time to time event to output time, with the same event handling
(an indicator that depends on the inputs only is checked at every hop).

Discrete inputs
---------------
FMI sets a discrete input (``discrete_inputs`` of a source) only at
events, so the driver sets it in every event iteration and nowhere else.
A discrete input must therefore change only at events: after every
accepted step its value (from the loop's signals at the step's end) is
compared with the one the last event iteration set, and a change is
refused with a `SimulationError` naming the block, its agent, the input
and the time.  One exception: a discrete input that a system input drives
directly (a row of `U`, no block in between) reads `U` as fmpy's input
tables do for discrete variables, piecewise constant on the output
times: from ``T[k]`` on it holds ``U[:, k]`` (not the linear
interpolation the continuous inputs get), and every output time where
that value changes is a time event of the block (recorded, kind
'time'), where the event iteration sets the new value.

Outputs are kept at the output times `T`, interpolated on the solver's
dense output; at an output time equal to an event time the value is the
one after the event.  Every event is recorded (`masndo.events.Event`:
time, block, agent, kind, indicators).  ``terminate`` from any source
(from ``completed_step`` or ``update_discrete``) stops the run at that
time: the response ends there, with a last point at the termination time
(after the output times before it), and ``terminated`` holds the
'terminate' event.

Guards: the watchdog of `masndo.loop.simulate` (``max_state``, the pace
and collapse rules) on the accepted steps, and the chattering rule of
`masndo.events.ChatterGuard`, refused with a `SimulationError` naming the
block and the time.

Cost: the loop's signals at a step's end are those of the solver's last
right-hand side evaluation for the explicit Runge-Kutta methods (RK45,
RK23, DOP853 evaluate it there) and Radau, which the driver reuses for the
indicators, the completed steps and the discrete-input check (BDF and LSODA
evaluate the loop there once more); a step's dense output is built only
where an output time or a crossing lies in it, and the locating of a state
event evaluates the loop at each trial point.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt
import scipy.integrate as _si
from scipy.optimize import brentq

import control as ct

from masndo import control_adapter as _ct
from masndo.errors import DimensionError, SettingsError, SimulationError
from masndo.events import (ChatterGuard, Event, begin_run, end_run,
                           event_iteration, event_sources)
from masndo.loop.schedule import graph_from, next_switch
from masndo.loop.simulate import (SOLVER_METHODS, STEP_WINDOW,
                                  STEPS_PER_SECOND, _Stopped, _Watch,
                                  blown_error)

if TYPE_CHECKING:                                   # pragma: no cover
    from masndo.blocks.generated import ActiveGraph

__all__ = ["hybrid_response", "HYBRID_METHODS"]

#: The scipy solver classes the driver takes: those of `simulate`
#: (`masndo.loop.simulate.SOLVER_METHODS`, the same tuple).
HYBRID_METHODS = SOLVER_METHODS

#: Units in the last place of t to which a state event is located.
LOCATE_ULPS = 2

#: The fix the discrete-input refusal gives.
DISCRETE_INPUT_FIX = (
    "FMI sets discrete inputs only at events: drive it from a discrete "
    "source (another block's discrete output changes only at events, "
    "which the driver handles), or run the sampled loop, "
    "network.sampled_loop(h), which sets them at every sample")


def hybrid_response(sys: ct.NonlinearIOSystem, T: npt.ArrayLike,
                    U: npt.ArrayLike = 0.0, X0: npt.ArrayLike = 0.0, *,
                    method: str = "RK45", rtol: float = 1e-6,
                    atol: float = 1e-8, max_state: float = 1e6,
                    max_steps: float | None = None, progress: bool = False,
                    agent_of: Callable[[str], str | None] | None = None,
                    switching: ActiveGraph | None = None
                    ) -> ct.TimeResponseData:
    """The response of a continuous system with event sources.

    `masndo.simulate` runs a loop with event sources through it; the
    module docstring (`masndo.loop.hybrid`) gives the algorithm.

    Parameters
    ----------
    sys : control.NonlinearIOSystem
        Continuous (``dt = 0``): a `control.InterconnectedSystem` whose
        blocks include event sources (`masndo.events.event_sources`), or
        one event source alone.  Blocks without events are evaluated as
        python-control evaluates them.
    T : array_like
        The output times, increasing; the run goes from ``T[0]`` to
        ``T[-1]``.
    U : float or array_like
        The inputs, as for `control.input_output_response`: a scalar or
        ``(ninputs,)`` held constant, or values at `T` (shape ``(ninputs,
        len(T))``, or ``(len(T),)`` for one input), interpolated linearly;
        a source's discrete input that an input drives directly holds
        ``U[:, k]`` from ``T[k]`` on instead, with a time event where it
        changes (module docstring).
    X0 : float or array_like
        The initial state: a scalar for every state, or a vector (a shorter
        one padded with zeros, as python-control does).
    method : str
        One of `HYBRID_METHODS`.
    rtol, atol : float
        The solver's tolerances.
    max_state : float
        A state beyond it in magnitude ends the run (`SimulationError`).
    max_steps : int or float, optional
        The watchdog's step budget (`masndo.loop.simulate`; ``math.inf``
        for none); by default ``STEPS_PER_SECOND`` steps per simulated
        second.
    progress : bool
        Draw a progress bar on stderr.
    agent_of : callable, optional
        ``agent_of(block_name) -> agent name or None``, recorded in each
        `masndo.events.Event` and named in the messages.
    switching : masndo.blocks.generated.ActiveGraph, optional
        The active graph of a switching network: its switch instants are
        time events of the run (hit exactly, no step across them), each
        segment integrated with its graph pinned (its end point
        included); the outputs at a switch instant are the new graph's,
        and an event iteration there sets the discrete inputs the new
        graph changes.  Switches are not recorded as events.

    Returns
    -------
    control.TimeResponseData
        With signal names, and three more attributes: ``events`` (the list
        of `masndo.events.Event`, in time order), ``terminated`` (the
        'terminate' event, or None) and ``steps`` (the accepted solver
        steps).  A terminated run ends at the termination time: the output
        times before it, then that time.

    Raises
    ------
    SimulationError
        The solver failed, the state blew up or its step size collapsed,
        the event iteration did not settle, events chatter, a block
        scheduled a time event that is not ahead, or a discrete input
        changed between events; ``time`` says when.
    SettingsError
        An unknown `method`, a discrete system, or output times that are
        not finite and increasing.
    DimensionError
        Inputs `U` or an initial state `X0` of a shape the system cannot
        take.

    Examples
    --------
    The plant of the ``hard_stop`` model (a joint with end stops at
    ``q = +-0.5``, written with ``Piecewise``) alone, pushed by a
    constant torque from ``q = 0.4``:

    >>> import numpy as np
    >>> from masndo.blocks import plant_block
    >>> from masndo.models import get_model
    >>> plant = plant_block(get_model("hard_stop"), "plant", {}, [0.4, 0.0])
    >>> plant.input_labels
    ['u[0]', 'd1[0]', 'd2[0]']
    >>> r = masndo.hybrid_response(plant, np.linspace(0.0, 1.0, 11),
    ...                            U=[2.0, 0.0, 0.0], X0=[0.4, 0.0])
    >>> [(ev.kind, round(ev.time, 3)) for ev in r.events[:2]]
    [('state', 0.293), ('state', 0.367)]
    >>> r.outputs[0, :4].round(3), r.terminated
    (array([0.4  , 0.412, 0.448, 0.505]), None)
    >>> masndo.hybrid_response(plant, [0.0, 1.0], method="Euler")
    Traceback (most recent call last):
    ...
    masndo.errors.SettingsError: `method` must be one of ...
    """
    if method not in HYBRID_METHODS:
        raise SettingsError(f"`method` must be one of {HYBRID_METHODS}, "
                            f"got {method!r}")
    if not ct.isctime(sys, strict=True) and sys.dt is not None and sys.dt:
        raise SettingsError(
            f"system {sys.name!r} is discrete (dt = {sys.dt}); "
            f"hybrid_response runs continuous systems, a sampled loop "
            f"runs through masndo.simulate")
    T = np.asarray(T, dtype=float).reshape(-1)
    if T.size < 1 or not np.all(np.isfinite(T)) or np.any(np.diff(T) <= 0):
        raise SettingsError("`T` must be finite output times in increasing "
                            "order")
    U = _input_array(U, T, sys.ninputs)
    X0 = _initial_state(X0, sys.nstates)
    horizon = float(T[-1])
    if max_steps is None:
        max_steps = max(STEP_WINDOW,
                        math.ceil(STEPS_PER_SECOND * (T[-1] - T[0])))
    what = ("the closed loop" if sys.name == "closed_loop"
            else f"system {sys.name!r}")
    run = _Run(sys, T, U, method, rtol, atol, agent_of, what)
    run.active = switching
    blocks = [s.block for s in run.sources]
    watch = _Watch(horizon, max_state, max_steps, progress)
    failed = True
    pinned = None if switching is None else switching.pinned
    try:
        try:
            begin_run(blocks, T[0], [X0[s.states] for s in run.sources])
            run.go(X0, watch)
        except _Blown:
            pass
        except _Stopped as stop:
            raise stop.error(what, method) from None
        failed = False
    finally:
        watch.close()
        if switching is not None:
            switching.pinned = pinned
        error = end_run(blocks)
        if error is not None and not failed:
            raise error
    if watch.blown is not None:
        raise blown_error(what, watch.blown, max_state)
    return run.response(watch)


# -- the run ---------------------------------------------------------------

class _Terminate(Exception):
    """A source asked to stop the run at ``(t, x)``."""

    def __init__(self, t, x):
        super().__init__(t)
        self.t, self.x = t, x


class _Blown(Exception):
    """The watchdog found the state beyond max_state."""


class _Source:
    """One event source of the system: its block, its state and input
    slices, and what the driver keeps of its discrete inputs."""

    def __init__(self, block, states, inputs):
        self.block, self.states, self.inputs = block, states, inputs
        self.name = block.name
        self.nz = int(getattr(block, "n_event_indicators", 0) or 0)
        self.needs_step = bool(getattr(block, "needs_completed_step", True))
        #: the discrete inputs (indices into the block's inputs)
        self.discrete = np.array(sorted(
            getattr(block, "discrete_inputs", ()) or ()), dtype=int)
        #: those a system input drives directly: their positions in
        #: `discrete`, their values at the output times (rows), the output
        #: times where one changes (time events)
        self.held = np.zeros(0, dtype=int)
        self.held_values = None
        self.held_times = np.zeros(0)
        #: the discrete inputs' values the last event iteration set
        self.last = None

    def hold(self, T, U, weights):
        """Make the discrete inputs `weights` (``{position in discrete:
        row of weights on the system inputs}``) follow `U` piecewise
        constant on `T`."""
        if not weights:
            return
        pos = sorted(weights)
        self.held = np.array(pos, dtype=int)
        self.held_values = np.array([weights[p] @ U for p in pos])
        jumps = np.any(np.diff(self.held_values, axis=1) != 0, axis=0)
        self.held_times = T[1:][jumps]

    def next_held(self, t):
        """The first output time after `t` where a held input changes
        (``inf`` if none)."""
        k = np.searchsorted(self.held_times, t, side="right")
        return float(self.held_times[k]) if k < self.held_times.size \
            else math.inf


class _Run:
    """The state of one `hybrid_response` run."""

    def __init__(self, sys, T, U, method, rtol, atol, agent_of, what):
        self.sys, self.T, self.U = sys, T, U
        self.method, self.rtol, self.atol = method, rtol, atol
        self.agent_of = agent_of or (lambda name: None)
        self.what = what
        self.solver_class = getattr(_si, method)
        self.sources = []
        self.loop = hasattr(sys, "syslist")
        if self.loop:
            from masndo.loop.onepass import one_pass_or_none
            self.fast = one_pass_or_none(sys)
            cmap = np.asarray(sys.connect_map)
            imap = np.asarray(sys.input_map)
            for k, blk in event_sources(sys):
                s0, i0 = sys.state_offset[k], sys.input_offset[k]
                src = _Source(blk, slice(s0, s0 + blk.nstates),
                              slice(i0, i0 + blk.ninputs))
                src.hold(T, U, {p: imap[i0 + j] for p, j in
                                enumerate(src.discrete)
                                if not np.any(cmap[i0 + j])
                                and np.any(imap[i0 + j])})
                self.sources.append(src)
        else:
            self.fast = None
            eye = np.eye(sys.ninputs)
            for _, blk in event_sources(sys):
                src = _Source(blk, slice(None), slice(None))
                src.hold(T, U, {p: eye[j] for p, j in
                                enumerate(src.discrete)})
                self.sources.append(src)
        self.z_sources = [s for s in self.sources if s.nz]
        self.step_sources = [s for s in self.sources if s.needs_step]
        self.d_sources = [s for s in self.sources if s.discrete.size]
        self.nx = sys.nstates
        nT = len(T)
        self.y = np.zeros((sys.noutputs, nT))
        self.x = np.zeros((self.nx, nT))
        self.u = np.zeros((sys.ninputs, nT))
        self.k = 0                  # the next output time to fill
        self.events, self.terminated = [], None
        self._chatter = ChatterGuard()
        self._signals = None        # (t, x bytes, ulist) of the last rhs
        #: the active graph of a switching network (`hybrid_response`)
        self.active = None

    # -- evaluation ---------------------------------------------------------

    def ufun(self, t):
        """The inputs at `t`, interpolated as python-control does."""
        T, U = self.T, self.U
        if len(T) == 1:
            return U[:, 0].copy()
        idx = np.clip(np.searchsorted(T, t, side="left"), 1, len(T) - 1)
        dt = (t - T[idx - 1]) / (T[idx] - T[idx - 1])
        return U[..., idx - 1] * (1. - dt) + U[..., idx] * dt

    def block_inputs(self, t, x):
        """Every block's inputs at ``(t, x)`` (an interconnect's ``ulist``,
        else the system's inputs): those of the last right-hand side
        evaluation when it was at ``(t, x)``."""
        if not self.loop:
            return self.ufun(t)
        last = self._signals
        if last is not None and last[0] == t and last[1] == x.tobytes():
            return last[2]
        u = self.ufun(t)
        if self.fast is not None:
            return self.fast.signals(t, x, u)[0]
        return np.asarray(_ct.static_io(self.sys, t, x, u)[0], dtype=float)

    def rhs(self, t, x):
        u = self.ufun(t)
        if self.fast is not None:
            ulist = self.fast.signals(t, x, u)[0]
            self._signals = (t, x.tobytes(), ulist)
            return self.fast._update(t, x, ulist)
        return np.asarray(_ct.update(self.sys, t, x, u),
                          dtype=float).reshape(-1)

    def output(self, t, x, u):
        if self.fast is not None:
            return self.fast.output(t, x, u)
        return np.asarray(_ct.output(self.sys, t, x, u),
                          dtype=float).reshape(-1)

    def indicators(self, t, x, ul=None, only=None):
        """The indicators of every source (or of source number `only`) at
        ``(t, x)``: a list of arrays (empty for a source without)."""
        if not self.z_sources:
            return [np.zeros(0) for _ in self.sources]
        if ul is None:
            ul = self.block_inputs(t, x)
        return [np.asarray(s.block.event_indicators(t, x[s.states],
                                                    ul[s.inputs]),
                           dtype=float).reshape(-1)
                if s.nz and (only is None or j == only) else np.zeros(0)
                for j, s in enumerate(self.sources)]

    def emit(self, t_stop, dense, inclusive):
        """Fill the output times before `t_stop` (and at it, if
        `inclusive`) from ``dense(t) -> x``."""
        T = self.T
        while self.k < len(T) and (T[self.k] < t_stop or
                                   (inclusive and T[self.k] == t_stop)):
            t = T[self.k]
            x = dense(t)
            u = self.ufun(t)
            self.x[:, self.k] = x
            self.u[:, self.k] = u
            self.y[:, self.k] = self.output(t, x, u)
            self.k += 1

    # -- events -------------------------------------------------------------

    def describe(self, name):
        """What the messages call the block `name`: its name and agent."""
        agent = self.agent_of(name)
        return f"block {name}" + (f" (agent {agent})" if agent else "")

    def record(self, t, source, kind, indicators=()):
        ev = Event(time=float(t), block=source.name,
                   agent=self.agent_of(source.name), kind=kind,
                   indicators=tuple(int(i) for i in indicators))
        self.events.append(ev)
        return ev

    def chatter(self, t, names):
        """The chattering rule (`masndo.events.ChatterGuard`) for an event
        at `t` of the blocks `names`."""
        msg = self._chatter.record(t, names, self.describe)
        if msg is not None:
            raise SimulationError(msg, time=float(t))

    def event_inputs(self, t, x):
        """Every source's inputs for an event iteration at ``(t, x)``: the
        loop's signals, the discrete inputs a system input drives held at
        ``U[:, k]``, ``T[k] <= t`` (module docstring)."""
        ul = self.block_inputs(t, x)
        out = []
        for s in self.sources:
            u = np.array(ul[s.inputs], dtype=float)
            if s.held.size:
                k = max(0, int(np.searchsorted(self.T, t, "right")) - 1)
                u[s.discrete[s.held]] = s.held_values[:, k]
            out.append(u)
        return out

    def iterate(self, t, x):
        """The event iteration at `t` from state `x` (every source): the
        state after it.  Raises `_Terminate` if a source stops the run."""
        self._signals = None            # the discrete states change
        states = [x[s.states] for s in self.sources]
        new, inputs, stopped = event_iteration(
            t, [s.block for s in self.sources], states,
            self.event_inputs(t, x),
            signals=(lambda: self.event_inputs(t, x)) if self.loop
            else None,
            describe=lambda blk: self.describe(blk.name),
            where=f" of {self.what}")
        self._signals = None
        if stopped is not None:
            self.terminated = self.record(t, self.sources[stopped],
                                          "terminate")
            raise _Terminate(t, x)
        x = np.array(x, dtype=float)
        for s, u, xn in zip(self.sources, inputs, new):
            if s.discrete.size:
                s.last = u[s.discrete].copy()
            if xn is not None:
                x[s.states] = np.asarray(xn, dtype=float).reshape(-1)
        return x

    def check_discrete(self, t_old, t, ul):
        """Refuse a discrete input that changed between events: at the end
        `t` of a step from `t_old`, with the loop's signals `ul`."""
        found = []
        for s in self.d_sources:
            now = np.array(ul[s.inputs][s.discrete], dtype=float)
            if s.held.size:             # held on (T[k-1], T[k]]
                k = max(0, int(np.searchsorted(self.T, t, "left")) - 1)
                now[s.held] = s.held_values[:, k]
            for p in np.flatnonzero(~((now == s.last) |
                                      (np.isnan(now) & np.isnan(s.last)))):
                label = s.block.input_labels[s.discrete[p]]
                found.append(f"{self.describe(s.name)}: discrete input "
                             f"{label!r} changed from {s.last[p]:.9g} to "
                             f"{now[p]:.9g}")
        if found:
            raise SimulationError(
                f"{'; '.join(found)}, between t = {t_old:.9g} s and "
                f"t = {t:.9g} s, where no event happened; "
                f"{DISCRETE_INPUT_FIX}", time=float(t))

    # -- state events -------------------------------------------------------

    def locate(self, t0, t1, z0, dense):
        """The first point in ``(t0, t1]`` where an indicator's domain
        differs from `z0` (at `t0`), given that some do at `t1`:
        ``(t_e, crossings)``, crossings a list of ``(source, [indices])``
        whose domain at ``t_e`` differs from `z0`."""
        dom0 = [z > 0 for z in z0]

        def zs(t, only=None):
            return self.indicators(t, dense(t), only=only)

        def crossed(z):
            return [np.flatnonzero((zi > 0) != d) for zi, d in zip(z, dom0)]

        z1 = zs(t1)
        best = t1
        for j, (zj1, d0) in enumerate(zip(z1, dom0)):
            for i in np.flatnonzero((zj1 > 0) != d0):
                a, b = t0, best

                def f(t, j=j, i=i):
                    return zs(t, j)[j][i]

                fb = f(b)
                if (fb > 0) == bool(d0[i]):     # not crossed before `best`
                    continue
                # the interpolant at the step's start (LSODA's may differ
                # from the state there in the last digits)
                za = f(a)
                if (za > 0) != bool(d0[i]):
                    best = a
                    continue
                if za != 0.0 and fb != 0.0 and (za > 0) != (fb > 0) and \
                        b - a > LOCATE_ULPS * np.spacing(b):
                    r = brentq(f, a, b, xtol=LOCATE_ULPS * np.spacing(b),
                               rtol=4 * np.finfo(float).eps)
                    new_side = (f(r) > 0) != bool(d0[i])
                    if new_side:
                        b = r
                    else:
                        a = r
                    # the other side of the root, a few ulps away
                    step = LOCATE_ULPS * np.spacing(r)
                    while True:
                        p = r - step if new_side else r + step
                        if not a < p < b:
                            break
                        p_new = (f(p) > 0) != bool(d0[i])
                        if p_new:
                            b = p
                        else:
                            a = p
                        if p_new != new_side:
                            break
                        step *= 16
                # bisection on the domain itself: b always in the new one
                while b - a > LOCATE_ULPS * np.spacing(b):
                    m = a + (b - a) / 2
                    if m <= a or m >= b:
                        break
                    if (f(m) > 0) != bool(d0[i]):
                        b = m
                    else:
                        a = m
                best = b
        ze = zs(best)
        crossings = [(s, list(ix)) for s, ix in zip(self.sources,
                                                    crossed(ze)) if len(ix)]
        return best, crossings

    # -- the master algorithm ------------------------------------------------

    def next_time_event(self, t):
        """The next time event after the current time `t`: the sources'
        ``next_event_time()`` and the changes of their held inputs."""
        tev = math.inf
        for s in self.sources:
            tev = min(tev, float(s.block.next_event_time()), s.next_held(t))
        if tev <= t:
            late = [f"{self.describe(s.name)} at t = "
                    f"{float(s.block.next_event_time()):.9g} s"
                    for s in self.sources
                    if float(s.block.next_event_time()) <= t]
            raise SimulationError(
                f"{', '.join(late)}: a time event (next_event_time(), an "
                f"FMU's nextEventTime) scheduled at or before the current "
                f"time t = {t:.9g} s of {self.what}, where it was set; a "
                f"time event must lie ahead: the block must schedule its "
                f"next event after the event it was set at (check its "
                f"model's time events)", time=float(t))
        return tev

    def switch(self, t):
        """Pin the graph of a switching network active from `t` on."""
        if self.active is not None:
            self.active.pinned = graph_from(self.active.schedule, t,
                                            float(self.T[0]),
                                            float(self.T[-1]))
            self._signals = None            # the last ones: the old graph

    def next_switch(self, t):
        """The first switch instant after `t` (``inf`` if none); one within
        rounding of `t` is passed, one within rounding of the end is the
        end (`masndo.loop.schedule.next_switch`, the rule
        `masndo.loop.simulate.switch_segments` cuts a run by)."""
        if self.active is None:
            return math.inf
        return next_switch(self.active.schedule, t, float(self.T[0]),
                           float(self.T[-1]))

    def go(self, x0, watch):
        T = self.T
        t = float(T[0])
        x = np.array(x0, dtype=float)
        watch.start(t)
        try:
            self.switch(t)
            x = self.iterate(t, x)
            self.emit(t, lambda s, x=x: x, True)
            while t < T[-1]:
                tev = self.next_time_event(t)
                tsw = self.next_switch(t)
                t, x = self.segment(t, x, min(float(T[-1]), tev, tsw), tev,
                                    watch, tsw)
        except _Terminate as stop:
            self.finish_terminated(stop.t, stop.x)

    def steps(self, t, x, t_bound):
        """The accepted steps from ``(t, x)`` to `t_bound`: yields
        ``(t_old, t_new, x_new, dense, clipped)``."""
        if self.nx == 0:
            empty = np.zeros(0)
            T = self.T
            while t < t_bound:
                k = np.searchsorted(T, t, side="right")
                t_new = min(t_bound, float(T[k])) if k < len(T) else t_bound
                yield t, t_new, empty, (lambda s: empty), t_new == t_bound
                t = t_new
            return
        solver = self.solver_class(self.rhs, t, x, t_bound, rtol=self.rtol,
                                   atol=self.atol)
        while solver.status == "running":
            t_old = solver.t
            msg = solver.step()
            if solver.status == "failed":
                raise SimulationError(
                    f"the solver failed at t = {t_old:.6g} s: {msg}; try a "
                    f"smaller `rtol`, a stiff method (method='Radau') or "
                    f"check the gains", time=float(t_old))
            yield (t_old, solver.t, solver.y.copy(), _LazyDense(solver),
                   solver.status == "finished")

    def segment(self, t, x, t_bound, tev, watch, tsw=math.inf):
        """Integrate from ``(t, x)`` up to `t_bound` or the first event;
        returns the time and state to go on from.  At a switch instant
        `tsw` (= `t_bound`) the new graph is pinned after the step's
        completion, before the event iteration and the outputs at it."""
        z_prev = self.indicators(t, x)
        watch.start(t)
        for t_old, t_new, x_new, dense, clipped in self.steps(t, x, t_bound):
            if self.nx:
                if watch.accept(t_new, x_new, exempt=clipped):
                    raise _Blown
            else:
                watch.reach(t_new)
            z_new = self.indicators(t_new, x_new)
            causes = []
            if any(np.any((a > 0) != (b > 0)) for a, b in zip(z_new, z_prev)):
                t_end, crossings = self.locate(t_old, t_new, z_prev, dense)
                x_end = np.asarray(dense(t_end), dtype=float)
                causes += [(s, "state", ix) for s, ix in crossings]
            else:
                t_end, x_end = t_new, x_new
            # the step end's signals first: for the explicit methods they
            # are the solver's last evaluation (building the dense output
            # or the outputs would evaluate the loop elsewhere)
            ul = (self.block_inputs(t_end, x_end)
                  if self.step_sources or self.d_sources else None)
            self.emit(t_end, dense, False)
            if ul is not None:
                if self.d_sources:
                    self.check_discrete(t_old, t_end, ul)
                for s in self.step_sources:
                    enter, term = s.block.completed_step(
                        t_end, x_end[s.states], ul[s.inputs])
                    if term:
                        self.terminated = self.record(t_end, s, "terminate")
                        raise _Terminate(t_end, x_end)
                    if enter:
                        causes.append((s, "step", ()))
            if t_end == t_bound and tev == t_bound:
                causes += [(s, "time", ()) for s in self.sources
                           if float(s.block.next_event_time()) <= t_end
                           or s.next_held(t) <= t_end]
            if t_end == t_bound and tsw == t_bound:
                self.emit(t_end, dense, False)      # before: the old graph
                self.switch(t_end)
                if not causes and self.d_sources:
                    x_end = self.iterate(t_end, x_end)
                    dense = (lambda s, x=x_end: x)
            if causes:
                for s, kind, ix in causes:
                    self.record(t_end, s, kind, ix)
                self.chatter(t_end, [s.name for s, _, _ in causes])
                x_after = self.iterate(t_end, x_end)
                self.emit(t_end, lambda s, x=x_after: x, True)
                return t_end, x_after
            if t_end == t_bound:
                self.emit(t_end, dense, True)
                return t_end, x_end
            z_prev = z_new
        self.emit(t_bound, lambda s, x=x: x, True)
        return t_bound, x

    def finish_terminated(self, t, x):
        """End a terminated run at `t`: the output times before it, then a
        last point at `t` itself."""
        k = self.k
        u = self.ufun(t)
        y = self.output(t, x, u)
        T = np.append(self.T[:k], t)
        self.y = np.column_stack([self.y[:, :k], y])
        self.x = np.column_stack([self.x[:, :k], x])
        self.u = np.column_stack([self.u[:, :k], u])
        self.T = T
        self.k = len(T)

    def response(self, watch):
        sys = self.sys
        resp = ct.TimeResponseData(
            self.T[:self.k], self.y[:, :self.k], self.x[:, :self.k],
            self.u[:, :self.k], issiso=False,
            output_labels=sys.output_labels, input_labels=sys.input_labels,
            state_labels=sys.state_labels, sysname=sys.name,
            title="Input/output response for " + sys.name)
        resp.events = list(self.events)
        resp.terminated = self.terminated
        resp.steps = watch.steps
        return resp


class _LazyDense:
    """A step's dense output, built on its first use (DOP853's costs three
    evaluations of the loop, and most steps hold no output time and no
    crossing); used only before the solver takes its next step."""

    def __init__(self, solver):
        self._solver, self._dense = solver, None

    def __call__(self, t):
        if self._dense is None:
            self._dense = self._solver.dense_output()
        return self._dense(t)


# -- arguments --------------------------------------------------------------

def _input_array(U, T, ninputs):
    """`U` as python-control's ``input_output_response`` reads it, shape
    ``(ninputs, len(T))``."""
    n = len(T)
    if isinstance(U, (list, tuple)) and len(U) != n:
        rows = []
        for u in U:
            u = np.asarray(u, dtype=float)
            if u.ndim == 0 or (u.ndim == 1 and u.shape[0] != n):
                u = np.outer(u, np.ones(n))
            rows.append(u.reshape(-1, n))
        U = np.vstack(rows) if rows else np.zeros((0, n))
    U = np.asarray(U, dtype=float)
    if U.ndim == 0:
        return np.full((ninputs, n), float(U))
    if U.ndim == 1 and ninputs == 1 and U.shape[0] == n:
        return U.reshape(1, n).copy()
    if U.ndim == 1 and U.shape[0] == ninputs:
        return np.repeat(U.reshape(-1, 1), n, axis=1)
    if U.ndim == 2 and U.shape == (ninputs, n):
        return U.copy()
    raise DimensionError(
        f"`U` must be a scalar, ({ninputs},) or ({ninputs}, {n}) (the "
        f"system's {ninputs} inputs at the {n} output times), got shape "
        f"{U.shape}")


def _initial_state(X0: npt.ArrayLike,
                   nstates: int) -> npt.NDArray[np.float64]:
    """`X0` as python-control reads it: a scalar for every state, or a
    vector (lists of vectors joined), padded with zeros."""
    if isinstance(X0, (list, tuple)):
        X0 = np.hstack([np.asarray(v, dtype=float).reshape(-1)
                        for v in X0]) if len(X0) else np.zeros(0)
    X0 = np.asarray(X0, dtype=float)
    if X0.ndim == 0:
        X0 = np.full(nstates, float(X0))
    X0 = X0.reshape(-1)
    if X0.size > nstates:
        raise DimensionError(f"`X0` has {X0.size} entries, more than the "
                             f"system's {nstates} states")
    if X0.size < nstates:
        X0 = np.concatenate([X0, np.zeros(nstates - X0.size)])
    if not np.all(np.isfinite(X0)):
        raise DimensionError("All components of the initial state `X0` "
                             "must be finite")
    return X0
