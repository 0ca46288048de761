"""Simulation of the closed loop through `control.input_output_response`.

`simulate` runs a `ClosedLoop` (or a `Network`, which it closes) from its
consistent initial state and returns a `SimulationResult`: python-control's
`TimeResponseData` (signal names intact) plus the metrics and saving.  A
solver failure, a state that blows up or a step size that collapses raises
`SimulationError` naming the time it happened; no NaN-filled result is
ever returned or saved.

A sampled loop (`Network.sampled_loop`, ``loop.system.dt = h``) is run
sample by sample at every ``t_k = k h`` (as python-control's discrete-time
`input_output_response` does, with the state checked at each sample) and
its result kept at the output step `dt`, a multiple of h, on its blocks
or compiled (the loop's ``engine``; `masndo.loop.sampled.sampled_engine`).

A continuous loop that holds event sources (`masndo.events`: an FMU
block with events, a native plant of a model with ``sign``/``Piecewise``
terms) is run by the hybrid driver, `masndo.loop.hybrid.hybrid_response`
(engine 'hybrid' in the settings): python-control's
`input_output_response` has no events.  The result's ``events`` lists
every event (time, block, agent, kind); a block that asks to terminate
ends the run there (``terminated``, and a ``terminated`` line in the
settings).  A loop without event sources runs exactly as before.  A
sampled loop's event-aware blocks (`masndo.blocks.discretize`) keep their
events, which the result collects in time order, and so does a
co-simulation FMU block (`masndo.fmu.cosim_block.FMUSlave`) whose FMU
asks to terminate: the run ends there.  Both drivers start every run
with the protocol's ``begin_events(t0, x0)`` of each such block and end
it, normally or not, with ``end_events()`` (`masndo.events`).

Every simulation entry point (`simulate`, `masndo.fast.fused.FusedLoop`'s
``simulate``, `masndo.fast.batch.simulate_batch`, `masndo.Scenario.run`)
takes the keywords of `SIMULATION_DEFAULTS`, checked by `check_settings`.

The watchdog
------------
Besides ``max_state`` (a state beyond it in magnitude ends the run: the
loop blew up), every adaptive run (the interconnect, the fused loop on
either backend) is watched step by step for a step size that collapses,
by two rules on the solver's accepted steps:

- pace: the last `STEP_WINDOW` accepted steps together covered less than
  ``STEP_WINDOW * horizon / max_steps`` of simulated time (their mean step
  is below the mean step a budget of ``max_steps`` steps allows), and the
  run has not reached the horizon.  Sliced into windows of `STEP_WINDOW`
  steps, a run that passes this rule takes at most ``max_steps +
  STEP_WINDOW`` steps, so the rule only stops a run on its way to more
  than its budget, after `STEP_WINDOW` steps at that pace: a loop so stiff
  (or blowing up) that an explicit method crawls;
- collapse: one accepted step shorter than `COLLAPSE_ULPS` units in the
  last place of t (other than a last step that only lands on the
  horizon); the solver would fail at 10 units (scipy's limit).

``max_steps`` defaults to `STEPS_PER_SECOND` steps per simulated second.
The rules read the times of accepted steps only (the solver's own event
hook, or the compiled integrator's step loop), so a run they do not stop
is the same, bit for bit, as without them.  A sampled loop runs at its
fixed step h and is checked at every sample against ``max_state``.
"""

from __future__ import annotations

import contextlib
import functools
import json
import math
import os
import time as _time
from collections.abc import Callable, Iterable, Mapping
from typing import TYPE_CHECKING, Any, cast

import numpy as np
import numpy.typing as npt
import control as ct

from masndo.blocks.discretize import _check_step, samples_per

from masndo.blocks.signals import closed_loop_label, dotted, undotted
from masndo.errors import (DimensionError, SettingsError, SimulationError,
                           UnknownNameError)
from masndo import control_adapter as _ct
from masndo.events import end_run, event_sources
from masndo.loop.metrics import compute_metrics
from masndo.progress import Progress
from masndo.loop.closed_loop import set_params
from masndo.loop.schedule import graph_from, switch_cuts, \
    switch_settings, switch_tolerance

if TYPE_CHECKING:                                   # pragma: no cover
    from masndo.events import Event
    from masndo.loop.closed_loop import ClosedLoop
    from masndo.loop.network import Network
    from masndo.fast.compiled.sampled import CompiledSampledLoop
    from masndo.fast.fused import FusedLoop

__all__ = ["simulate", "SimulationResult", "SOLVER_METHODS",
           "SIMULATION_DEFAULTS", "check_settings", "STEP_WINDOW",
           "STEPS_PER_SECOND", "COLLAPSE_ULPS"]

SOLVER_METHODS = ("RK45", "RK23", "DOP853", "Radau", "BDF", "LSODA")

#: Accepted steps over which the pace rule averages (module docstring).
STEP_WINDOW = 1000
#: The default step budget per simulated second (``max_steps = None``).
STEPS_PER_SECOND = 5000
#: A step shorter than this many units in the last place of t has
#: collapsed (0 turns the rule off).
COLLAPSE_ULPS = 256

#: The simulation keywords of every entry point, with their defaults.
SIMULATION_DEFAULTS = {
    "horizon": 20.0, "dt": 0.01, "method": "RK45", "rtol": 1e-6,
    "atol": 1e-8, "t_after": 3.0, "X0": None, "U": None, "max_state": 1e6,
    "max_steps": None, "progress": False,
}


def simulate(loop: ClosedLoop | Network, horizon: float = 20.0,
             dt: float = 0.01, method: str = "RK45", rtol: float = 1e-6,
             atol: float = 1e-8, t_after: float = 3.0,
             X0: npt.ArrayLike | None = None,
             U: npt.ArrayLike | None = None, max_state: float = 1e6,
             max_steps: float | None = None, progress: bool = False,
             params: Mapping[str, Any] | None = None) -> SimulationResult:
    """Simulate the closed loop.

    A continuous loop runs through `control.input_output_response` (or,
    with event sources, the hybrid driver, `hybrid_response`), a sampled
    loop sample by sample; see `masndo.loop.simulate`.

    Parameters
    ----------
    loop : ClosedLoop or Network
        What to simulate; a `Network` is closed with `Network.closed_loop`.
    horizon : float
        Final time (s); the run starts at t = 0.
    dt : float
        Output step (s): results at ``timepts = 0, dt, ..., horizon``.  For
        a sampled loop (``loop.system.dt = h``) `dt` must be a multiple of
        h; the loop is run at every sample and kept at `timepts`.
    method : str
        The `scipy.integrate.solve_ivp` method, one of `SOLVER_METHODS`
        (unused by a sampled loop).
    rtol, atol : float
        The solver's tolerances (unused by a sampled loop).
    t_after : float
        Start of the window of the ``*_after`` metrics.
    X0 : array_like, optional
        Full closed-loop initial state; `ClosedLoop.initial_state` by
        default.
    U : float or array_like, optional
        The closed-loop inputs (the additive disturbance channels
        ``<agent>_d{q}[l]``), as for `control.input_output_response`; zero
        by default.  For a sampled loop, values given at `timepts` are
        interpolated linearly to the samples.
    max_state : float
        A state whose magnitude exceeds this ends the run with a
        `SimulationError` (the loop has blown up).
    max_steps : int or float, optional
        The solver's step budget for the horizon (the watchdog, module
        docstring): a whole number >= 1; ``STEPS_PER_SECOND * horizon``
        by default, ``math.inf`` for none.
    progress : bool
        Draw a progress bar on stderr (`masndo.progress.Progress`).
    params : dict, optional
        python-control parameters: gains and model parameters by name,
        ``<agent>_<name>`` (``A1_C1``) for one agent or the bare name
        (``C1``) for every agent (`ClosedLoop.params` lists them); the
        loop is not rebuilt.  Unknown names are refused before the run.

    Returns
    -------
    SimulationResult
        With ``events`` (every event, in time order) and ``terminated``
        (the 'terminate' event of a run a block stopped, which ends at
        its time; None otherwise).

    Raises
    ------
    SimulationError
        The solver failed, the loop blew up or its step size collapsed,
        or its events chatter; ``time`` says when.
    SettingsError
        Settings no run can use (each problem named), or `params` names
        or values the loop does not have, before anything is run.
    DimensionError
        An `X0` that is not the full closed-loop state, or not finite.
    ResourceError
        A grid of more output times than `MAX_OUTPUT_TIMES`, or (a
        `Network`) an interconnect larger than the memory available.

    Examples
    --------
    >>> sc = masndo.load_scenario("paper")
    >>> result = masndo.simulate(sc.network, horizon=0.1, dt=0.05,
    ...                          t_after=0.05)
    >>> result.time
    array([0.  , 0.05, 0.1 ])
    >>> result.signal("A1.y[0]").round(3)
    array([0.4  , 0.309, 0.174])
    >>> print(f"{result.metrics['tracking_error_max_after']:.3g}")
    0.713
    >>> masndo.simulate(sc.network, horizon=0.1, dt=0.03)
    Traceback (most recent call last):
    ...
    masndo.errors.SettingsError: `dt` must divide `horizon` = 0.1 ...
    """
    s = check_settings(horizon=horizon, dt=dt, method=method, rtol=rtol,
                       atol=atol, t_after=t_after, max_state=max_state,
                       max_steps=max_steps, progress=progress)
    _check_params(loop, params)
    if not hasattr(loop, "system"):
        with loop.closed_loop() as closed:     # releases FMU plants after
            return simulate(closed, X0=X0, U=U, params=params, **s)
    loop = cast("ClosedLoop", loop)         # it has a `system`: closed
    sysm = loop.system
    if ct.isdtime(sysm, strict=True):           # compiled, if it applies
        from masndo.loop.sampled import sampled_engine
        fast = sampled_engine(loop, getattr(loop, "engine", "auto"),
                              s["horizon"], params)
        if fast is not None:
            return fast.simulate(X0=X0, U=U, params=params, loop=loop, **s)
    if X0 is None:
        X0 = loop.initial_state(params=params) if params else \
            loop.initial_state()
    else:
        X0 = np.asarray(X0, dtype=float)
        # python-control would silently pad a short X0 with zeros
        if X0.shape != (sysm.nstates,):
            raise DimensionError(
                f"`X0` must be the full closed-loop state, shape "
                f"({sysm.nstates},), got shape {X0.shape}; start from "
                f"loop.initial_state() and change the entries you need")
        if not np.all(np.isfinite(X0)):
            raise DimensionError("All components of the initial state `X0` "
                                 "must be finite; start from "
                                 "loop.initial_state()")
    U = 0.0 if U is None else U
    timepts = output_times(s["horizon"], s["dt"])
    if ct.isdtime(sysm, strict=True):
        set_params(sysm, params)
        return _with_params(_simulate_sampled(loop, timepts, U, X0, s,
                                              params), params)
    if event_sources(sysm):
        set_params(sysm, params)
        return _with_params(_simulate_hybrid(loop, timepts, U, X0, s),
                            params)
    watch = _Watch(s["horizon"], s["max_state"], s["max_steps"],
                   s["progress"])
    t_start = _time.perf_counter()
    try:
        with _evaluated_in_one_pass(loop):
            resp = _continuous_response(loop, timepts, U, X0, params, s,
                                        watch)
    except _Stopped as stop:
        raise stop.error("the closed loop", s["method"]) from None
    finally:
        watch.close()
    elapsed = _time.perf_counter() - t_start
    if not resp.success:
        raise SimulationError(
            f"the solver failed at t = {watch.t:.6g} s: {resp.message}; "
            f"try a smaller `rtol`, a stiff method (method='Radau') or "
            f"check the gains", time=watch.t)
    if watch.blown is not None:
        raise blown_error("the closed loop", watch.blown, s["max_state"])
    if resp.time[-1] < timepts[-1] or not np.all(np.isfinite(resp.outputs)):
        raise SimulationError(
            f"the run stopped at t = {resp.time[-1]:.6g} s with non-finite "
            f"values", time=float(resp.time[-1]))
    return SimulationResult(resp, loop, t_after=s["t_after"],
                            settings=dict(horizon=s["horizon"], dt=s["dt"],
                                          method=s["method"], rtol=s["rtol"],
                                          atol=s["atol"],
                                          engine="interconnect",
                                          elapsed_s=elapsed,
                                          steps=watch.steps,
                                          **switch_settings(
                                              loop_schedule(loop), timepts)),
                            params=params)


def active_graph(loop):
    """The `masndo.blocks.generated.ActiveGraph` of a loop's switching
    network (None for a fixed graph or a system that is not a masndo
    loop)."""
    return getattr(getattr(loop, "network", loop), "active_graph", None)


def loop_schedule(loop):
    """The `masndo.loop.schedule.Schedule` of a loop's switching network
    (None for a fixed graph or a system that is not a masndo loop)."""
    return getattr(active_graph(loop), "schedule", None)


def switch_segments(schedule, timepts):
    """The pieces of a run at output times `timepts` between the switch
    instants of `schedule`: ``[(ta, tb, index, tseg, sel, pos)]`` with
    `index` the graph of ``[ta, tb)``, `tseg` the times to integrate the
    piece at (``ta``, the output times inside, ``tb``), `sel` the
    positions in `timepts` of the output times it gives and `pos` their
    positions in `tseg` (an output time at a switch
    instant is the next piece's first point: right-continuous outputs;
    one within rounding of it counts as at it; a switch within rounding
    of the run's start or end makes no piece: the output at the end is
    then the graph's at the end, ``schedule.index_at(timepts[-1])``, as
    at any switch instant)."""
    t0, t1 = float(timepts[0]), float(timepts[-1])
    tol = switch_tolerance(t0, t1)
    cuts = switch_cuts(schedule, t0, t1)
    segs = [(ta, tb, graph_from(schedule, ta, t0, t1))
            for ta, tb in zip(cuts[:-1], cuts[1:])]
    out = []
    for k, (ta, tb, idx) in enumerate(segs):
        last = k == len(segs) - 1
        inside = (timepts > ta - tol) & ((timepts < tb - tol) | last)
        sel = np.flatnonzero(inside)
        tsel = np.array(timepts[sel], dtype=float)
        tsel[np.abs(tsel - ta) <= tol] = ta
        if last:
            tsel[np.abs(tsel - tb) <= tol] = tb
        tseg = np.unique(np.concatenate([[ta], tsel, [tb]]))
        out.append((ta, tb, idx, tseg, sel, np.searchsorted(tseg, tsel)))
    return out


def _continuous_response(loop, timepts, U, X0, params, s, watch):
    """`control.input_output_response` of the loop at `timepts` (the
    watchdog's event `watch`); for a switching network segment by segment
    between the switch instants (`switch_segments`), each with its graph
    pinned (`masndo.blocks.generated.ActiveGraph.segment`, its end point
    included), the state carried across: no solver step crosses a
    switch."""
    sysm = loop.system
    kw = dict(params=params, ignore_errors=True,
              solve_ivp_method=s["method"],
              solve_ivp_kwargs=dict(rtol=s["rtol"], atol=s["atol"],
                                    events=watch.event))
    active = active_graph(loop)
    if active is None:
        return ct.input_output_response(sysm, timepts, U, X0, **kw)
    n = len(timepts)
    Y = np.full((sysm.noutputs, n), np.nan)
    Xs = np.full((sysm.nstates, n), np.nan)
    Us = np.full((sysm.ninputs, n), np.nan)
    x, filled, ok, message = np.asarray(X0, dtype=float), 0, True, None
    for _, _, idx, tseg, sel, pos in switch_segments(active.schedule,
                                                     timepts):
        useg = _sampled_inputs(U, timepts, tseg, sysm.ninputs)
        with active.segment(idx):
            r = ct.input_output_response(sysm, tseg, useg, x, **kw)
        got = pos[pos < len(r.time)]      # fewer if the run stopped
        cols = sel[:got.size]
        Y[:, cols] = np.asarray(r.outputs).reshape(sysm.noutputs, -1)[:, got]
        Xs[:, cols] = np.asarray(r.states).reshape(sysm.nstates, -1)[:, got]
        Us[:, cols] = np.asarray(r.inputs).reshape(sysm.ninputs, -1)[:, got]
        filled = int(cols[-1]) + 1 if cols.size else filled
        if not r.success or len(r.time) < len(tseg):
            ok, message = r.success, r.message
            break
        x = np.asarray(r.states)[:, -1]
    end = active.schedule.index_at(timepts[-1])
    if filled == n and end != idx:     # a switch at the end: its graph
        set_params(sysm, params)
        with active.segment(end):
            Y[:, -1] = np.asarray(sysm.output(timepts[-1], Xs[:, -1],
                                              Us[:, -1])).reshape(-1)
    resp = ct.TimeResponseData(
        timepts[:filled], Y[:, :filled], Xs[:, :filled], Us[:, :filled],
        issiso=False, output_labels=sysm.output_labels,
        input_labels=sysm.input_labels, state_labels=sysm.state_labels,
        sysname=sysm.name, title="Input/output response for " + sysm.name,
        success=ok, message=message)
    return resp


def _with_params(result, params):
    """`result` (a `SimulationResult`) recording the run's `params`."""
    result.params = dict(params) if params else None
    return result


def _check_params(loop, params):
    """Refuse (`SettingsError`, every problem) `params` names the loop
    does not have, before anything is built or run."""
    if not params:
        return
    if not isinstance(params, dict):
        raise SettingsError(f"`params` must be a dict {{name: value}} (the "
                            f"names of `loop.params`), got {params!r}")
    net = getattr(loop, "network", loop)
    if not hasattr(net, "definition"):
        return                  # a system that is not a masndo loop
    from masndo.protocols.params import check_params
    system = getattr(loop, "system", None)
    check_params(net.names, [net.definition(i)
                             for i in range(len(net.names))], params,
                 available=None if system is None else set(system.params))
    problems = []               # the values, every agent's, before a step
    for i in range(len(net.names)):
        try:
            net.parameter_values(i, params)
        except SettingsError as err:
            problems.extend(err.problems)      # each names its agent
    if problems:
        raise SettingsError(problems, header="`params`: values refused "
                            "(the gains as `masndo.Agent` takes them):")


def agent_lookup(loop):
    """``agent_of(block_name) -> agent name or None`` for the blocks of a
    `ClosedLoop` (None for the leader and for names it does not hold)."""
    owner = {}
    for agent, blks in getattr(loop, "blocks", {}).items():
        if isinstance(blks, dict):
            for sys in blks.values():
                owner[sys.name] = agent
    return owner.get


def termination_note(event):
    """The settings line of a run that `event` (kind 'terminate') ended."""
    who = f"block {event.block}" + (f" (agent {event.agent})"
                                    if event.agent else "")
    return (f"{who} asked to terminate the simulation at t = "
            f"{event.time:.9g} s; the run ends there")


def _simulate_hybrid(loop, timepts, U, X0, s):
    """`simulate` for a continuous loop with event sources: through
    `masndo.loop.hybrid.hybrid_response` (engine 'hybrid'), the events in
    the result."""
    from masndo.loop.hybrid import hybrid_response
    t_start = _time.perf_counter()
    resp = hybrid_response(
        loop.system, timepts, U, X0, method=s["method"], rtol=s["rtol"],
        atol=s["atol"], max_state=s["max_state"], max_steps=s["max_steps"],
        progress=s["progress"], agent_of=agent_lookup(loop),
        switching=active_graph(loop))
    elapsed = _time.perf_counter() - t_start
    if not np.all(np.isfinite(resp.outputs)):
        k = int(np.argmax(~np.all(np.isfinite(resp.outputs), axis=0)))
        raise SimulationError(
            f"the closed loop has non-finite outputs at t = "
            f"{resp.time[k]:.6g} s; check the blocks' outputs there",
            time=float(resp.time[k]))
    settings = dict(horizon=s["horizon"], dt=s["dt"], method=s["method"],
                    rtol=s["rtol"], atol=s["atol"], engine="hybrid",
                    elapsed_s=elapsed, steps=resp.steps,
                    events=len(resp.events), **switch_settings(loop_schedule(loop), timepts))
    if resp.terminated is not None:
        settings["terminated"] = termination_note(resp.terminated)
    return SimulationResult(resp, loop, t_after=s["t_after"],
                            settings=settings, events=resp.events,
                            terminated=resp.terminated)


def output_times(horizon, dt):
    """The output times ``0, dt, ..., horizon`` of checked settings."""
    return np.linspace(0.0, horizon, int(round(horizon / dt)) + 1)


def blown_error(what, t, max_state):
    """The error of a run of `what` whose state crossed `max_state` at `t`
    (every engine)."""
    return SimulationError(
        f"{what} blew up at t = {t:.6g} s (a state exceeded max_state = "
        f"{max_state:g} in magnitude); check the gains, the graph and the "
        f"protocol", time=float(t))


#: The solve_ivp methods for stiff problems (implicit, or switching).
STIFF_METHODS = ("Radau", "BDF", "LSODA")


def _stiff_advice(method):
    """What to try about a crawling step, given the method in use."""
    if method in STIFF_METHODS:
        return (f"the method is already a stiff one ({method}), so the "
                f"loop itself is blowing up")
    return ("or, if the loop is stiff rather than unstable, use a stiff "
            "method: method='Radau' (`method = \"Radau\"` under "
            "[simulation] in a scenario file)")


def pace_error(what, t, mean_step, budget_step, max_steps, method="RK45"):
    """The error of the watchdog's pace rule (module docstring) for a run
    with solver `method`."""
    return SimulationError(
        f"the step size of {what} collapsed at t = {t:.6g} s: its last "
        f"{STEP_WINDOW} steps averaged {mean_step:.3g} s, below the "
        f"{budget_step:.3g} s a budget of max_steps = {max_steps:g} allows; "
        f"check the gains C and the filter constants tau; "
        f"{_stiff_advice(method)}; or raise max_steps "
        f"(`simulation.max_steps` in a scenario file)",
        time=float(t))


def collapse_error(what, t, step, method="RK45"):
    """The error of the watchdog's collapse rule (module docstring) for a
    run with solver `method`."""
    return SimulationError(
        f"the step size of {what} collapsed at t = {t:.6g} s (a step of "
        f"{step:.3g} s, under {COLLAPSE_ULPS} units in the last place of "
        f"t): the loop is blowing up; check the gains, the graph and the "
        f"protocol; {_stiff_advice(method)}", time=float(t))


def watchdog_limits(horizon, max_steps):
    """``(window, min_span, collapse_ulps)`` of the watchdog for checked
    settings: the pace rule stops a run whose last `window` steps covered
    less than `min_span` seconds (``min_span = 0``: never)."""
    if math.isinf(max_steps):
        return STEP_WINDOW, 0.0, COLLAPSE_ULPS
    return STEP_WINDOW, STEP_WINDOW * horizon / max_steps, COLLAPSE_ULPS


def sample_grid(timepts, h):
    """``(every, K, tk)`` of a sampled run at the output times `timepts`:
    samples per output step, the number of steps K and the sample times
    ``t_k = k h`` (the last one the horizon); a `dt` that is not a multiple
    of `h`, or a grid too large, is refused."""
    dt, horizon = timepts[1] - timepts[0], timepts[-1]
    _check_step(h, 1, horizon=horizon)      # refuses a grid too large
    every = samples_per(dt, h)
    if every is None:
        raise SettingsError(
            f"`dt` = {dt:g} must be a multiple of the sampled loop's step "
            f"h = {h:g} (its outputs exist at the samples k h only); choose "
            f"e.g. dt = {h * max(1, round(dt / h)):g}")
    K = (len(timepts) - 1) * every
    tk = np.arange(K + 1) * h
    tk[-1] = horizon
    return every, K, tk


def _simulate_sampled(loop, timepts, U, X0, s, params=None):
    """`simulate` for a discrete loop, sample by sample as
    `control.input_output_response` does for a discrete system (outputs at
    ``(t_k, x_k, u_k)``, then ``x_{k+1}`` from the update), but the state is
    checked before each sample is evaluated: the run stops at the first
    sample whose state is non-finite or above `max_state` (python-control
    would go on with NaN and fail in the interconnect's static I/O loop)."""
    sysm = loop.system
    h = float(sysm.dt)
    every, K, tk = sample_grid(timepts, h)
    u = _sampled_inputs(U, timepts, tk, sysm.ninputs)
    y = np.empty((sysm.noutputs, K + 1))
    xs = np.empty((sysm.nstates, K + 1))
    x = np.asarray(X0, dtype=float)
    fast = _one_pass(loop)
    pairs = _sampled_event_blocks(sysm)
    sources = [blk for blk, _ in pairs]
    agent_of = agent_lookup(loop)
    active = active_graph(loop)
    pinned = None if active is None else active.pinned
    t_start = _time.perf_counter()
    failed = True
    try:                    # the protocol's start and end of a run
        for blk, x0 in pairs:
            if hasattr(blk, "agent"):
                blk.agent = agent_of(blk.name)
            blk.begin_events(tk[0], x0(x))
        last = _run_samples(sysm, fast, sources, tk, u, y, xs, x, s, h,
                            params, active=active)
        failed = False
    finally:
        if active is not None:
            active.pinned = pinned
        error = end_run(sources)
        if error is not None and not failed:
            raise error
    elapsed = _time.perf_counter() - t_start
    messages = _message_counts(loop, xs[:, last], last)
    if last < K:
        keep = np.union1d(np.arange(0, last + 1, every), [last])
        y, xs, u, tk = y[:, :last + 1], xs[:, :last + 1], u[:, :last + 1], \
            tk[:last + 1]
        sel = keep
    else:
        sel = slice(None, None, every)
    if not np.all(np.isfinite(y)):
        k = int(np.argmax(~np.all(np.isfinite(y), axis=0)))
        raise SimulationError(
            f"the sampled loop has non-finite outputs at t = {tk[k]:.6g} s; "
            f"try a smaller step h (now {h:g} s)", time=float(tk[k]))
    resp = ct.TimeResponseData(
        tk[sel], y[:, sel], xs[:, sel], u[:, sel], issiso=False,
        output_labels=sysm.output_labels, input_labels=sysm.input_labels,
        state_labels=sysm.state_labels, sysname=sysm.name,
        title="Input/output response for " + sysm.name)
    settings = dict(horizon=float(timepts[-1]),
                    dt=float(timepts[1] - timepts[0]), method="sampled",
                    h=h, substeps=getattr(loop, "substeps", None),
                    elapsed_s=elapsed, **switch_settings(loop_schedule(loop), timepts))
    if not sources:
        return SimulationResult(resp, loop, t_after=s["t_after"],
                                settings=settings, messages=messages)
    import dataclasses
    events = sorted((dataclasses.replace(ev, agent=agent_of(ev.block))
                     for b in sources for ev in b.events),
                    key=lambda ev: ev.time)
    terminated = min((ev for ev in events if ev.kind == "terminate"),
                     key=lambda ev: ev.time, default=None)
    settings["events"] = len(events)
    if terminated is not None:
        settings["terminated"] = termination_note(terminated) + (
            f" (the last sample kept is t = {tk[last]:.9g} s)")
    return SimulationResult(resp, loop, t_after=s["t_after"],
                            settings=settings, events=events,
                            terminated=terminated, messages=messages)


def _message_counts(loop, x, samples):
    """``result.messages`` of a sampled run
    (`masndo.loop.communication.message_counts`), None for a system that
    is not a masndo loop."""
    if not (hasattr(loop, "blocks") and hasattr(loop, "network")):
        return None
    from masndo.loop.communication import message_counts
    return message_counts(loop, x, samples)


def _run_samples(sysm, fast, sources, tk, u, y, xs, x, s, h, params=None,
                 active=None):
    """The samples of `_simulate_sampled` from state `x`, filling `y` and
    `xs`; returns the last sample kept (``len(tk) - 1`` unless a block
    terminated the run).  `active` (a switching network's
    `masndo.blocks.generated.ActiveGraph`) is pinned at each sample to the
    graph active at t_k, for the whole sample ``[t_k, t_k + h)``."""
    K = len(tk) - 1
    max_state = s["max_state"]
    last = K
    with Progress(total=float(tk[-1]), desc="simulating", unit="s",
                  enabled=s["progress"]) as bar:
        for k, t in enumerate(tk):
            if sources and any(b.terminated is not None for b in sources):
                last = k - 1            # the update from t_{k-1} stopped
                break
            if not (np.all(np.isfinite(x)) and
                    (x.size == 0 or np.max(np.abs(x)) <= max_state)):
                raise SimulationError(
                    f"the sampled loop blew up at t = {t:.6g} s (a state is "
                    f"non-finite or exceeded max_state = {max_state:g} in "
                    f"magnitude); try a smaller step h (now {h:g} s), check "
                    f"the gains, the graph and the protocol", time=float(t))
            xs[:, k] = x
            if active is not None:
                active.pinned = active.schedule.index_at(t)
            if fast is None:
                y[:, k] = sysm.output(t, x, u[:, k], params=params)
                if k < K:
                    x = np.asarray(sysm.dynamics(t, x, u[:, k],
                                                 params=params), dtype=float)
            elif k < K:
                y[:, k], x = fast.output_and_update(t, x, u[:, k])
            else:                       # no step past the horizon
                y[:, k] = fast.output(t, x, u[:, k])
            bar.update_to(float(t))
    return last


def _sampled_event_blocks(system):
    """The blocks of a sampled loop that keep events and may end the run:
    the event-aware blocks (`EventSampledBlock`) and any other block with
    ``begin_events``, ``events`` and ``terminated`` (a co-simulation FMU
    block, `masndo.fmu.cosim_block.FMUSlave`, whose FMU may ask to
    terminate), as ``(block, x0)``: ``x0(x)`` the block's part of the
    loop's state."""
    from masndo.blocks.discretize import EventSampledBlock

    def keeps(b):
        return isinstance(b, EventSampledBlock) or all(
            hasattr(b, a) for a in ("begin_events", "events", "terminated"))

    if not hasattr(system, "syslist"):
        return [(system, lambda x: x)] if keeps(system) else []
    return [(b, lambda x, s=slice(system.state_offset[k],
                                  system.state_offset[k] + b.nstates): x[s])
            for k, b in enumerate(system.syslist) if keeps(b)]


def _one_pass(loop):
    """The loop's `masndo.loop.onepass.OnePass` evaluator (each block once per
    sample), or None to use python-control's own sweeps (a system that is
    not a masndo loop, or one with an algebraic loop)."""
    from masndo.loop.onepass import one_pass_or_none
    if not hasattr(loop, "blocks"):
        return None
    return one_pass_or_none(loop.system)


@contextlib.contextmanager
def _evaluated_in_one_pass(loop):
    """python-control's `input_output_response` as it is (its input
    interpolation, solver call and output times), with the loop's
    right-hand side and outputs evaluated by `masndo.loop.onepass.OnePass`
    (the same values as the interconnect's own sweeps, from one visit per
    block), through `masndo.control_adapter.evaluated_by`.  The
    system is restored afterwards."""
    fast = _one_pass(loop)
    if fast is None:
        yield
        return
    with _ct.evaluated_by(loop.system, fast.update, fast.output):
        yield


def _sampled_inputs(U, timepts, tk, ninputs):
    """The closed-loop inputs at the samples `tk`, shape (ninputs, K+1):
    a scalar or (ninputs,) held constant, values at `timepts` (last axis)
    interpolated linearly."""
    U = np.asarray(U, dtype=float)
    if U.ndim and U.shape[-1] == len(timepts) and len(timepts) > 1:
        rows = U.reshape(-1, len(timepts))
        U = np.array([np.interp(tk, timepts, r) for r in rows])
    elif U.ndim and U.shape[-1] == len(tk):
        U = U.reshape(-1, len(tk))
    else:
        U = np.broadcast_to(U.reshape(-1, 1), (U.size, len(tk)))
    if U.shape[0] not in (1, ninputs):
        raise DimensionError(f"`U` must give the loop's {ninputs} inputs, "
                             f"got {U.shape[0]} rows")
    return np.array(np.broadcast_to(U, (ninputs, len(tk))))


#: The most output times (``horizon / dt + 1``) a run may ask for: every
#: signal is kept at each, so more would not fit in memory.
MAX_OUTPUT_TIMES = 10**7


def check_settings(horizon=20.0, dt=0.01, method="RK45", rtol=1e-6,
                   atol=1e-8, t_after=3.0, max_state=1e6, max_steps=None,
                   progress=False):
    """The simulation settings every entry point shares, checked.

    Returns them as a dict (numbers as float, ``max_steps`` resolved to its
    default); raises `SettingsError` listing every problem, each naming
    the setting, the rule, what was given and a fix (the rules are
    `settings_problems`'), or `ResourceError` if the output times would
    be more than `MAX_OUTPUT_TIMES`.  `X0` and `U` are checked against
    the loop by the entry point that takes them.
    """
    from masndo.errors import ResourceError
    from masndo.problems import Problems
    p = Problems("simulation settings", SettingsError)
    s, too_many = settings_problems(p, dict(
        horizon=horizon, dt=dt, method=method, rtol=rtol, atol=atol,
        t_after=t_after, max_state=max_state, max_steps=max_steps,
        progress=progress))
    if len(p):
        raise SettingsError(p.items, header="bad simulation settings:"
                            if len(p) > 1 else None)
    if too_many:
        raise ResourceError(too_many)
    return s


def settings_problems(p, settings, prefix="", window=False):
    """Check the simulation `settings` (keywords of `SIMULATION_DEFAULTS`;
    those absent take their defaults), adding each problem to `p` (a
    `masndo.problems.Problems`) with its key written ``prefix + name``
    (``simulation.dt`` in a scenario file).

    The rules: `horizon`, `dt`, `rtol`, `atol` and `max_state` are
    finite numbers > 0; `t_after` a finite number >= 0 (and, with
    `window`, < `horizon`: a scenario's run always reports its metrics,
    whose window starts at t_after; a Python caller meets that rule when
    it asks for ``SimulationResult.metrics``); `method` is one of
    `SOLVER_METHODS`; `dt` does not exceed `horizon` and divides it, in
    at most `MAX_OUTPUT_TIMES` output times; `max_steps` is a whole
    number >= 1 (or inf); `progress` is true or false.

    Returns
    -------
    settings : dict
        The settings, numbers as float, ``max_steps`` resolved to its
        default (a refused value is left as given).
    too_many : str or None
        The message of a grid of more than `MAX_OUTPUT_TIMES` output
        times (a `ResourceError` for `check_settings`, a problem of the
        file for a scenario, which adds it to `p` itself), or None.
    """
    from masndo.problems import is_number
    s = {k: v for k, v in {**SIMULATION_DEFAULTS, **settings}.items()
         if k not in ("X0", "U")}
    given = dict(s)

    def key(name):
        return f"{prefix}{name}"

    good = {}
    for name in ("horizon", "dt", "rtol", "atol", "max_state", "t_after"):
        x = p.number(key(name), s[name], positive=name != "t_after",
                     nonnegative=name == "t_after")
        good[name] = x is not None
        if good[name]:
            s[name] = x
    if s["method"] not in SOLVER_METHODS:
        p.choice(key("method"), s["method"], SOLVER_METHODS)
    too_many = None
    horizon, dt = s["horizon"], s["dt"]
    if good["horizon"] and good["dt"]:
        steps = horizon / dt
        if dt > horizon:
            p.add(key("dt"), f"must not exceed `{key('horizon')}` = "
                  f"{horizon:g}", given["dt"])
        elif steps + 1 > MAX_OUTPUT_TIMES:
            too_many = (
                f"`{key('dt')}` = {dt:g} with `{key('horizon')}` = "
                f"{horizon:g} asks for {steps + 1:.3g} output times (0, dt, "
                f"..., horizon), more than MAX_OUTPUT_TIMES = "
                f"{MAX_OUTPUT_TIMES:g} (every signal is kept at each, which "
                f"would not fit in memory); raise `{key('dt')}` to at least "
                f"{horizon / (MAX_OUTPUT_TIMES - 1):.3g} or shorten "
                f"`{key('horizon')}`")
        elif abs(steps - round(steps)) > 1e-9 * max(1.0, steps):
            p.add(key("dt"), f"must divide `{key('horizon')}` = {horizon:g} "
                  f"(output times 0, dt, ..., horizon)", given["dt"],
                  f"e.g. {key('dt')} = "
                  f"{horizon / max(1, round(steps)):g}")
    if window and good["horizon"] and good["t_after"] and \
            s["t_after"] >= horizon:
        p.add(key("t_after"), f"must be < `{key('horizon')}` = "
              f"{horizon:g} (the metrics are taken after it)", given["t_after"],
              f"e.g. {key('t_after')} = {horizon / 2:g}")
    max_steps = s["max_steps"]
    if max_steps is None:
        if good["horizon"]:
            s["max_steps"] = max(STEP_WINDOW,
                                 math.ceil(STEPS_PER_SECOND * horizon))
    elif not (isinstance(max_steps, (int, float, np.integer, np.floating))
              and not isinstance(max_steps, (bool, np.bool_)) and
              max_steps >= 1 and (math.isinf(max_steps) or
                                  float(max_steps).is_integer())):
        why = "write the number itself" if isinstance(
            max_steps, (bool, np.bool_)) or (isinstance(
                max_steps, str) and _parses(max_steps)) else None
        p.add(key("max_steps"), "must be a whole number >= 1 (or inf for "
              "no step budget)", max_steps, why and (
                  f"write {max_steps.strip()} without quotes"
                  if isinstance(max_steps, str) else why))
    elif not is_number(max_steps):
        s["max_steps"] = math.inf
    if not isinstance(s["progress"], (bool, np.bool_)):
        p.add(key("progress"), "must be true or false", s["progress"])
    else:
        s["progress"] = bool(s["progress"])
    return s, too_many


def _parses(text):
    """True if `text` reads as a number."""
    try:
        float(text)
    except ValueError:
        return False
    return True


def refuse_settings(entry, given, reason):
    """Refuse the settings of `given` (``{name: value}``) that are not
    None (nor zero inputs) at an entry point that cannot honour them."""
    used = [k for k, v in given.items() if v is not None and not (
        k == "U" and np.all(np.asarray(v, dtype=object) == 0))]
    if used:
        names = ", ".join(f"`{k}`" for k in used)
        raise SettingsError(f"{entry} cannot honour {names}: {reason}")


class _Stopped(Exception):
    """Raised from the solver's event hook by the watchdog: the run
    ends there (`error` builds the `SimulationError`)."""

    def __init__(self, kind, t, value, limit, max_steps):
        self.kind, self.t, self.value = kind, t, value
        self.limit, self.max_steps = limit, max_steps

    def error(self, what, method):
        if self.kind == "pace":
            return pace_error(what, self.t, self.value, self.limit,
                              self.max_steps, method)
        return collapse_error(what, self.t, self.value, method)


class _Watch:
    """The watchdog of an adaptive run (module docstring), shared by both
    drivers: it stops a run that blows up (``max_state``), runs the pace
    and collapse rules on the accepted steps, records the last time reached
    and the accepted steps, and draws the progress bar.

    `accept` takes one accepted step (the hybrid driver,
    `masndo.loop.hybrid`); `event` is the same watchdog as a terminal
    solve_ivp event (the interconnect's path).  solve_ivp calls the event
    once at the start and once per accepted step, at increasing times;
    when a terminal event fires it calls it again at earlier times to
    locate the crossing: those calls only evaluate the state."""

    def __init__(self, horizon, max_state, max_steps, progress):
        self.horizon, self.max_state = horizon, max_state
        self.t, self.blown, self.steps = 0.0, None, 0
        window, self.min_span, self.ulps = watchdog_limits(horizon,
                                                           max_steps)
        self.max_steps = max_steps
        self._ring = np.zeros(window)           # ends of the last steps
        self._bar = Progress(total=horizon, desc="simulating", unit="s",
                             enabled=progress)
        self._last = None

        def event(t, x):
            if self._last is None or t > self._last:
                self._step(t)
            if self.exceeds(x):
                self.blown = t if self.blown is None else self.blown
                return -1.0
            return 1.0

        event.terminal = True
        self.event = event

    def exceeds(self, x):
        """True if state `x` is non-finite or beyond ``max_state``."""
        big = np.max(np.abs(x)) if np.all(np.isfinite(x)) else np.inf
        return big > self.max_state

    def start(self, t):
        """The run (re)starts at `t` (its first point, or a restart after an
        event): the next accepted step is measured from `t`."""
        if self._last is None:
            self._last = self.t = t
            self._bar.update_to(t)
        else:
            self._last = t

    def accept(self, t, x, exempt=False):
        """One accepted step ending at ``(t, x)``: raises `_Stopped` if a
        rule stops the run, records `blown` (and returns True) if `x` is
        beyond ``max_state``.  An `exempt` step (one cut short by an event
        or a time event) is not held to the collapse rule."""
        self._step(t, exempt)
        if self.exceeds(x):
            self.blown = t if self.blown is None else self.blown
            return True
        return False

    def _step(self, t, exempt=False):
        if self._last is not None:          # not the call at the start
            k = self.steps = self.steps + 1
            h = t - self._last
            W = self._ring.size
            if h < self.ulps * np.spacing(t) and t < self.horizon and \
                    not exempt:
                raise _Stopped("collapse", t, h, None, self.max_steps)
            if k >= W and t < self.horizon and \
                    t - self._ring[k % W] < self.min_span:
                raise _Stopped("pace", t, (t - self._ring[k % W]) / W,
                               self.min_span / W, self.max_steps)
            self._ring[k % W] = t
        self._last = self.t = t
        self._bar.update_to(t)

    def reach(self, t):
        """The run reached `t` without a solver step (a hop of a system
        without states): the progress bar only."""
        self._bar.update_to(t)

    def close(self):
        self._bar.close()


class SimulationResult:
    """A closed-loop run.

    `simulate` (and every other simulation entry point) makes it; the
    constructor stores its arguments (copies of `settings`, `params` and
    `events`).  Its outputs are read by label (`signal`, `agent_signal`),
    its `metrics` computed on first use, and `save` writes it.

    Parameters
    ----------
    response : control.TimeResponseData
        As returned by `control.input_output_response`; ``time``,
        ``outputs``, ``states``, ``inputs`` with their labels.
    loop : ClosedLoop, FusedLoop or CompiledSampledLoop
        The loop that ran (its ``network`` gives the agents of the
        metrics).
    t_after : float
        Start of the window of the ``*_after`` metrics (s).
    settings : dict, optional
        Horizon, output step, method, tolerances and wall time (and, for
        a loop with events, their number and a ``terminated`` line if a
        block ended the run).
    events : sequence of masndo.events.Event
        Every event of the run in time order (time, block, agent, kind,
        indicators); empty (the default) for a loop without event
        sources.
    terminated : masndo.events.Event or None
        The 'terminate' event of a run a block stopped: the result ends
        at its time (the output times before it, then that time).
    params : dict or None
        The python-control ``params`` of the run (None: the defaults).
    messages : dict or None
        A sampled run's message counts
        (`masndo.loop.communication.message_counts`: ``sent``,
        ``possible``, ``delivered``, ``by_agent``, ...; ``sent ==
        possible`` without event-triggered sending); None for a continuous
        run.

    Attributes
    ----------
    params : dict or None
        A copy of `params`; None for an empty or no `params`.  The other
        arguments are kept as attributes of their names (`settings` and
        `events` copied).

    Raises
    ------
    UnknownNameError
        `signal`: a label that is not an output; `agent_signal`: an agent
        or signal that has no output.
    SettingsError
        `metrics`: if no output time is at or after `t_after` (a run that
        ended before it; `simulate` does not refuse a `t_after` beyond
        the horizon).
    masndo.outputs.OutputDirectoryError
        `save`: if `path` is a file, a non-empty directory that `save`
        did not write, or in a folder that cannot be written.
    TypeError
        `save`: if `extra_metrics` holds a value JSON cannot write.

    Examples
    --------
    >>> import os
    >>> sc = masndo.load_scenario("paper")
    >>> result = sc.run(horizon=0.1, dt=0.05, t_after=0.05)
    >>> result.labels[:3]
    ['A1_y[0]', 'A1_y[1]', 'A1_x1[0]']
    >>> result.agent_signal("A1", "e").round(3)
    array([[ 0.4  ,  0.284,  0.124],
           [-1.   , -0.712, -0.281]])
    >>> print(f"{result.metrics['consensus_error_max_after']:.3g}")
    0.364
    >>> result.settings["engine"], result.events, result.terminated
    ('interconnect', [], None)
    >>> sorted(os.listdir(result.save("run")))
    ['metrics.json', 'timeseries.csv']
    >>> result.signal("A9_y[0]")
    Traceback (most recent call last):
    ...
    masndo.errors.UnknownNameError: no output 'A9_y[0]'; outputs are ...
    """

    def __init__(self, response: ct.TimeResponseData,
                 loop: ClosedLoop | FusedLoop | CompiledSampledLoop,
                 t_after: float = 3.0,
                 settings: Mapping[str, Any] | None = None,
                 events: Iterable[Event] = (),
                 terminated: Event | None = None,
                 params: Mapping[str, Any] | None = None,
                 messages: dict[str, Any] | None = None) -> None:
        self.response = response
        self.loop = loop
        #: the python-control ``params`` the run was made with (None: the
        #: loop's defaults); `linearize_along` linearises at them
        self.params: dict[str, Any] | None = \
            dict(params) if params else None
        self.t_after = t_after
        self.settings = dict(settings or {})
        self.events = list(events)
        self.terminated = terminated
        self.messages = messages
        self._index = {lab: k for k, lab in
                       enumerate(response.output_labels)}

    @property
    def time(self) -> npt.NDArray[np.float64]:
        return self.response.time

    @property
    def labels(self) -> list[str]:
        """Output labels as python-control names them (``A1_y[0]``)."""
        return list(self.response.output_labels)

    def signal(self, label: str) -> npt.NDArray[np.float64]:
        """One output over time, by label ``A1_y[0]`` or ``A1.y[0]``."""
        try:
            return self.response.outputs[self._index[undotted(label)]]
        except KeyError:
            raise UnknownNameError(f"no output {label!r}; outputs are "
                                   f"named like {self.labels[:3]}") \
                from None

    def agent_signal(self, agent: str,
                     base: str) -> npt.NDArray[np.float64]:
        """All components of an agent's signal ``base`` (``e``, ``u``,
        ``x2``, ...), shape (components, K)."""
        rows = []
        k = 0
        while closed_loop_label(agent, f"{base}[{k}]") in self._index:
            rows.append(self._index[closed_loop_label(agent, f"{base}[{k}]")])
            k += 1
        if not rows:
            raise UnknownNameError(f"agent {agent!r} has no output "
                                   f"{base!r}; its outputs are named like "
                                   f"{self.labels[:3]}")
        return self.response.outputs[rows]

    @functools.cached_property
    def metrics(self) -> dict[str, Any]:
        """The metrics of `masndo.loop.metrics` for this run."""
        net = self.loop.network
        agents = [(nm, cast(Any, a.model).n)      # a model: resolved
                  for nm, a in zip(net.names, net.agents)]
        return compute_metrics(self.time, self.agent_signal, agents,
                               self.t_after)

    # -- saving -------------------------------------------------------------

    #: The ``generator`` key of the ``metrics.json`` that `save` writes; a
    #: folder whose ``metrics.json`` carries it is an earlier `save`.
    SAVE_GENERATOR = "masndo.SimulationResult.save"

    def save(self, path: str | os.PathLike[str],
             extra_metrics: Mapping[str, Any] | None = None,
             writers: Iterable[Callable[[str], object]] = ()) -> str:
        """Write ``timeseries.csv`` and ``metrics.json`` into directory
        ``path`` (and ``events.csv``, one line per event: time, block,
        agent, kind, indicators, when the run had events).

        Parameters
        ----------
        path : str or path-like
            The directory: absent, empty, or an earlier output of `save`
            (its ``metrics.json`` has ``"generator":
            "masndo.SimulationResult.save"``), which is replaced whole.
        extra_metrics : dict, optional
            More entries for ``metrics.json``.
        writers : sequence of callable
            ``writer(directory)`` writes more files (figures, say) beside
            the two; it runs before anything is moved into ``path``.

        Returns
        -------
        str
            `path`.

        Raises
        ------
        masndo.outputs.OutputDirectoryError
            If ``path`` is a file, a non-empty directory that `save` did not
            write, or in a folder that cannot be written; nothing is written.

        Notes
        -----
        Everything is written to a temporary directory beside ``path`` and
        renamed into place at the end (`masndo.outputs.OutputDirectory`),
        so a failure leaves nothing half-written and an earlier output as
        it was.
        """
        from masndo.outputs import OutputDirectory
        target = OutputDirectory(path, self.SAVE_GENERATOR, "metrics.json")
        with target.writing() as tmp:
            header = ["t"] + [dotted(lab) for lab in self.labels]
            data = np.column_stack([self.time, self.response.outputs.T])
            np.savetxt(os.path.join(tmp, "timeseries.csv"), data,
                       delimiter=",", header=",".join(header), comments="",
                       fmt="%.10g")
            metrics: dict[str, Any] = {"generator": self.SAVE_GENERATOR}
            metrics.update(self.metrics)
            metrics.update(extra_metrics or {})
            metrics["settings"] = self.settings
            if self.messages is not None:
                metrics["messages"] = self.messages
            metrics["generator"] = self.SAVE_GENERATOR
            with open(os.path.join(tmp, "metrics.json"), "w") as f:
                json.dump(metrics, f, indent=2)
            if self.events:
                _write_events(os.path.join(tmp, "events.csv"), self.events)
            for writer in writers:
                writer(tmp)
        return os.fspath(path)


def _write_events(path, events):
    """``events.csv``: one line per `masndo.events.Event` (time with 17
    significant digits; indicators separated by spaces)."""
    import csv
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["time", "block", "agent", "kind", "indicators"])
        for ev in events:
            w.writerow([repr(float(ev.time)), ev.block,
                        "" if ev.agent is None else ev.agent, ev.kind,
                        " ".join(str(i) for i in ev.indicators)])
