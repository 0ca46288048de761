"""Simulation of the closed loop through `control.input_output_response`.

`simulate` runs a `ClosedLoop` (or a `Network`, which it closes) from its
consistent initial state and returns a `SimulationResult`: python-control's
`TimeResponseData` (signal names intact) plus the metrics and saving.  A
solver failure or a state that blows up raises `SimulationError` naming the
time it happened; no NaN-filled result is ever returned or saved.

A sampled loop (`Network.sampled_loop`, ``loop.system.dt = h``) is run
sample by sample at every ``t_k = k h`` (as python-control's discrete-time
`input_output_response` does, with the state checked at each sample) and
its result kept at the output step `dt`, a multiple of h.
"""

import contextlib
import functools
import json
import os
import shutil
import sys
import tempfile
import time as _time

import numpy as np
import control as ct

from masndo.blocks.discretize import samples_per

from masndo.blocks.signals import closed_loop_label, dotted, undotted
from masndo.errors import SimulationError
from masndo.loop.metrics import compute_metrics

__all__ = ["simulate", "SimulationResult", "SOLVER_METHODS"]

SOLVER_METHODS = ("RK45", "RK23", "DOP853", "Radau", "BDF", "LSODA")


def simulate(loop, horizon=20.0, dt=0.01, method="RK45", rtol=1e-6,
             atol=1e-8, t_after=3.0, X0=None, U=0.0, max_state=1e6,
             progress=False):
    """Simulate the closed loop.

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
    method, rtol, atol :
        `scipy.integrate.solve_ivp` method and tolerances (unused by a
        sampled loop).
    t_after : float
        Start of the window of the ``*_after`` metrics.
    X0 : array_like, optional
        Full closed-loop initial state; `ClosedLoop.initial_state` by
        default.
    U : float or array_like
        The closed-loop inputs (the additive disturbance channels
        ``<agent>_d{q}[l]``), as for `control.input_output_response`; for
        a sampled loop, values given at `timepts` are interpolated
        linearly to the samples.
    max_state : float
        A state whose magnitude exceeds this ends the run with a
        `SimulationError` (the loop has blown up).
    progress : bool
        Print a progress line to stderr.
    """
    check_settings(horizon, dt, method, rtol, atol, max_state)
    if not hasattr(loop, "system"):
        with loop.closed_loop() as closed:     # releases FMU plants after
            return simulate(closed, horizon, dt, method, rtol, atol,
                            t_after, X0, U, max_state, progress)
    sysm = loop.system
    if X0 is None:
        X0 = loop.initial_state()
    else:
        X0 = np.asarray(X0, dtype=float)
        # python-control would silently pad a short X0 with zeros
        if X0.shape != (sysm.nstates,):
            raise ValueError(
                f"`X0` must be the full closed-loop state, shape "
                f"({sysm.nstates},), got shape {X0.shape}; start from "
                f"loop.initial_state() and change the entries you need")
        if not np.all(np.isfinite(X0)):
            raise ValueError("All components of the initial state `X0` "
                             "must be finite.")
    timepts = np.linspace(0.0, horizon, int(round(horizon / dt)) + 1)
    if ct.isdtime(sysm, strict=True):
        return _simulate_sampled(loop, timepts, U, X0, max_state, progress,
                                 t_after)
    watch = _Watch(horizon, max_state, progress)
    t_start = _time.perf_counter()
    with _evaluated_in_one_pass(loop):
        resp = ct.input_output_response(
            sysm, timepts, U, X0, ignore_errors=True,
            solve_ivp_method=method,
            solve_ivp_kwargs=dict(rtol=rtol, atol=atol, events=watch.event))
    watch.close()
    elapsed = _time.perf_counter() - t_start
    if not resp.success:
        raise SimulationError(
            f"the solver failed at t = {watch.t:.6g} s: {resp.message}; "
            f"try a smaller `rtol`, a stiff method (method='Radau') or "
            f"check the gains", time=watch.t)
    if watch.blown is not None:
        raise SimulationError(
            f"the closed loop blew up at t = {watch.blown:.6g} s (a state "
            f"exceeded max_state = {max_state:g} in magnitude); check the "
            f"gains, the graph and the protocol", time=watch.blown)
    if resp.time[-1] < timepts[-1] or not np.all(np.isfinite(resp.outputs)):
        raise SimulationError(
            f"the run stopped at t = {resp.time[-1]:.6g} s with non-finite "
            f"values", time=float(resp.time[-1]))
    return SimulationResult(resp, loop, t_after=t_after,
                            settings=dict(horizon=horizon, dt=dt,
                                          method=method, rtol=rtol,
                                          atol=atol, engine="interconnect",
                                          elapsed_s=elapsed))


def _simulate_sampled(loop, timepts, U, X0, max_state, progress, t_after):
    """`simulate` for a discrete loop, sample by sample as
    `control.input_output_response` does for a discrete system (outputs at
    ``(t_k, x_k, u_k)``, then ``x_{k+1}`` from the update), but the state is
    checked before each sample is evaluated: the run stops at the first
    sample whose state is non-finite or above `max_state` (python-control
    would go on with NaN and fail in the interconnect's static I/O loop)."""
    sysm = loop.system
    h = float(sysm.dt)
    dt, horizon = timepts[1] - timepts[0], timepts[-1]
    every = samples_per(dt, h)
    if every is None:
        raise ValueError(
            f"`dt` = {dt:g} must be a multiple of the sampled loop's step "
            f"h = {h:g} (its outputs exist at the samples k h only); choose "
            f"e.g. dt = {h * max(1, round(dt / h)):g}")
    K = (len(timepts) - 1) * every
    tk = np.arange(K + 1) * h
    tk[-1] = horizon
    u = _sampled_inputs(U, timepts, tk, sysm.ninputs)
    watch = _Watch(horizon, max_state, progress)
    y = np.empty((sysm.noutputs, K + 1))
    xs = np.empty((sysm.nstates, K + 1))
    x = np.asarray(X0, dtype=float)
    fast = _one_pass(loop)
    t_start = _time.perf_counter()
    for k, t in enumerate(tk):
        if not (np.all(np.isfinite(x)) and
                (x.size == 0 or np.max(np.abs(x)) <= max_state)):
            watch.close()
            raise SimulationError(
                f"the sampled loop blew up at t = {t:.6g} s (a state is "
                f"non-finite or exceeded max_state = {max_state:g} in "
                f"magnitude); try a smaller step h (now {h:g} s), check the "
                f"gains, the graph and the protocol", time=float(t))
        xs[:, k] = x
        if fast is None:
            y[:, k] = sysm.output(t, x, u[:, k])
            if k < K:
                x = np.asarray(sysm.dynamics(t, x, u[:, k]), dtype=float)
        elif k < K:
            y[:, k], x = fast.output_and_update(t, x, u[:, k])
        else:                       # no step past the horizon
            y[:, k] = fast.output(t, x, u[:, k])
        if progress and k % 100 == 0:
            watch._show(t)
    watch.close()
    elapsed = _time.perf_counter() - t_start
    if not np.all(np.isfinite(y)):
        k = int(np.argmax(~np.all(np.isfinite(y), axis=0)))
        raise SimulationError(
            f"the sampled loop has non-finite outputs at t = {tk[k]:.6g} s; "
            f"try a smaller step h (now {h:g} s)", time=float(tk[k]))
    sel = slice(None, None, every)
    resp = ct.TimeResponseData(
        tk[sel], y[:, sel], xs[:, sel], u[:, sel], issiso=False,
        output_labels=sysm.output_labels, input_labels=sysm.input_labels,
        state_labels=sysm.state_labels, sysname=sysm.name,
        title="Input/output response for " + sysm.name)
    return SimulationResult(
        resp, loop, t_after=t_after,
        settings=dict(horizon=float(horizon), dt=float(dt), method="sampled",
                      h=h, substeps=getattr(loop, "substeps", None),
                      elapsed_s=elapsed))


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
    right-hand side and outputs evaluated by `masndo.loop.onepass.OnePass`: the
    same values as the interconnect's own sweeps, about 4.5 times faster.
    The system is restored afterwards."""
    fast = _one_pass(loop)
    sysm = loop.system
    if fast is None:
        yield
        return
    sysm._rhs, sysm._out = fast.update, fast.output
    try:
        yield
    finally:
        del sysm._rhs, sysm._out        # back to the class's methods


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
        raise ValueError(f"`U` must give the loop's {ninputs} inputs, got "
                         f"{U.shape[0]} rows")
    return np.array(np.broadcast_to(U, (ninputs, len(tk))))


def check_settings(horizon, dt, method, rtol, atol, max_state):
    """Refuse simulation settings no run can use (each error names the
    setting, the rule and a fix)."""
    _check_positive(horizon=horizon, dt=dt, rtol=rtol, atol=atol,
                    max_state=max_state)
    if method not in SOLVER_METHODS:
        raise ValueError(f"`method` must be one of {SOLVER_METHODS}, got "
                         f"{method!r}")
    if dt > horizon:
        raise ValueError(f"`dt` = {dt} must not exceed `horizon` = "
                         f"{horizon}")
    steps = horizon / dt
    if abs(steps - round(steps)) > 1e-9 * max(1.0, steps):
        raise ValueError(f"`dt` = {dt} must divide `horizon` = {horizon} "
                         f"(output times 0, dt, ..., horizon); choose e.g. "
                         f"dt = {horizon / max(1, round(steps)):g}")


def _check_positive(**values):
    for k, v in values.items():
        if not (np.isscalar(v) and np.isfinite(v) and v > 0):
            raise ValueError(f"`{k}` must be a finite number > 0, got {v!r}")


class _Watch:
    """A terminal solve_ivp event that stops a run that blows up, records
    the last time reached and shows progress."""

    def __init__(self, horizon, max_state, progress):
        self.horizon, self.max_state = horizon, max_state
        self.t, self.blown = 0.0, None
        self.progress = progress
        self._shown = -1

        def event(t, x):
            self.t = t
            if self.progress:
                self._show(t)
            big = np.max(np.abs(x)) if np.all(np.isfinite(x)) else np.inf
            if big > self.max_state:
                self.blown = t if self.blown is None else self.blown
                return -1.0
            return 1.0

        event.terminal = True
        self.event = event

    def _show(self, t):
        pct = int(100 * t / self.horizon)
        if pct // 5 != self._shown:
            self._shown = pct // 5
            print(f"\r  simulating: t = {t:7.3f} / {self.horizon:g} s "
                  f"({pct:3d} %)", end="", file=sys.stderr, flush=True)

    def close(self):
        if self.progress:
            print(file=sys.stderr, flush=True)


class SimulationResult:
    """A closed-loop run.

    Attributes
    ----------
    response : control.TimeResponseData
        As returned by `control.input_output_response`; ``time``,
        ``outputs``, ``states``, ``inputs`` with their labels.
    loop : ClosedLoop
    t_after : float
    settings : dict
        Horizon, output step, method, tolerances and wall time.
    """

    def __init__(self, response, loop, t_after=3.0, settings=None):
        self.response = response
        self.loop = loop
        self.t_after = t_after
        self.settings = dict(settings or {})
        self._index = {lab: k for k, lab in
                       enumerate(response.output_labels)}

    @property
    def time(self):
        return self.response.time

    @property
    def labels(self):
        """Output labels as python-control names them (``A1_y[0]``)."""
        return list(self.response.output_labels)

    def signal(self, label):
        """One output over time, by label ``A1_y[0]`` or ``A1.y[0]``."""
        try:
            return self.response.outputs[self._index[undotted(label)]]
        except KeyError:
            raise KeyError(f"no output {label!r}; outputs are named like "
                           f"{self.labels[:3]}") from None

    def agent_signal(self, agent, base):
        """All components of an agent's signal ``base`` (``e``, ``u``,
        ``x2``, ...), shape (components, K)."""
        rows = []
        k = 0
        while closed_loop_label(agent, f"{base}[{k}]") in self._index:
            rows.append(self._index[closed_loop_label(agent, f"{base}[{k}]")])
            k += 1
        if not rows:
            raise KeyError(f"agent {agent!r} has no output {base!r}")
        return self.response.outputs[rows]

    @functools.cached_property
    def metrics(self):
        """The metrics of `masndo.loop.metrics` for this run."""
        net = self.loop.network
        agents = [(nm, a.model.n) for nm, a in zip(net.names, net.agents)]
        return compute_metrics(self.time, self.agent_signal, agents,
                               self.t_after)

    # -- saving -------------------------------------------------------------

    def save(self, path, extra_metrics=None, writers=()):
        """Write ``timeseries.csv`` and ``metrics.json`` into directory
        ``path``.

        Parameters
        ----------
        path : str or path-like
            The directory (created if needed; files of the same names are
            replaced).
        extra_metrics : dict, optional
            More entries for ``metrics.json``.
        writers : sequence of callable
            ``writer(directory)`` writes more files (figures, say) beside
            the two; it runs before anything is moved into ``path``.

        Everything is written to a temporary directory beside ``path`` and
        moved into place at the end, so a failure leaves nothing
        half-written.
        """
        path = os.fspath(path)
        parent = os.path.dirname(os.path.abspath(path))
        os.makedirs(parent, exist_ok=True)
        tmp = tempfile.mkdtemp(prefix=".masndo-", dir=parent)
        try:
            header = ["t"] + [dotted(lab) for lab in self.labels]
            data = np.column_stack([self.time, self.response.outputs.T])
            np.savetxt(os.path.join(tmp, "timeseries.csv"), data,
                       delimiter=",", header=",".join(header), comments="",
                       fmt="%.10g")
            metrics = dict(self.metrics)
            metrics.update(extra_metrics or {})
            metrics["settings"] = self.settings
            with open(os.path.join(tmp, "metrics.json"), "w") as f:
                json.dump(metrics, f, indent=2)
            for writer in writers:
                writer(tmp)
            if not os.path.exists(path):
                os.chmod(tmp, 0o755)        # mkdtemp makes it 0700
                os.rename(tmp, path)        # atomic: all files or none
            else:
                for name in sorted(os.listdir(tmp)):
                    os.replace(os.path.join(tmp, name),
                               os.path.join(path, name))
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
        return path
