"""Many independent runs of one compiled structure, each with its own steps.

An ensemble is R runs of loops of one structure (the same generated
module: models, protocol, observer on or off, agents per group), which
differ in their numbers only: gains and model parameters, disturbances,
initial states, graph weights.  Each run is the single run's compiled
integration (``integrate_metrics`` of `masndo.fast.compiled.codegen`: the
same Dormand-Prince steps, step-size control and error norm, the metrics
reduced at the output times), so each run's steps, states and final
state are those of ``FusedLoop(network).simulate`` of that run alone, bit
for bit, and its metrics equal the single run's to rounding (the single
run reduces the same outputs in another summation order:
``ndo_error_rms_after`` may differ in its last bits): no run's step size
is set by another's, and no tolerance is shared.

The runs are spread over numba's threads (``ensemble_metrics``, printed
into every generated module by `ensemble_source`): a ``prange`` over the
runs, dynamically scheduled (`CHUNK_RUNS` runs at a time, so a thread on
a core another process holds takes fewer), each run serial inside.  The
threads are `masndo.fast.threads.kernel_threads` of the run count.

A run that fails (a blow-up, the watchdog) stops alone: its status, time
and error (the `SimulationError` its single run raises, naming the run)
are reported, the other runs go on.  What cannot be an ensemble is
refused before the first step (`Ensemble`): a switching graph (its
segments), another method than RK45 (the compiled integrator), the numpy
backend; `masndo.fast.batch.simulate_batch` runs those.

`Ensemble(fused)` holds the template loop; `Ensemble.run_view` gives a
run's light copy with its own parameters and disturbances (for
`masndo.fast.compiled._pack` and `FusedLoop.initial_state`), and
`Ensemble.simulate(args, X0s, ...)` integrates.  `simulate_ensemble(loops)`
runs loops built separately (a sweep's runs), grouped by structure.
"""

import copy
import time as _time
import warnings

import numpy as np
import scipy.sparse as sps

from masndo.errors import DimensionError, SettingsError, SimulationError

__all__ = ["Ensemble", "simulate_ensemble", "ensemble_source", "CHUNK_RUNS",
           "PARALLEL_FROM_RUNS"]

#: runs a thread takes at a time from the ensemble's queue (numba's
#: dynamic scheduling, `numba.parallel_chunksize`)
CHUNK_RUNS = 4

#: ensembles of fewer runs stay on one thread (a thread launch per
#: ensemble is nothing against one run's integration: 2 runs suffice)
PARALLEL_FROM_RUNS = 2

_TEMPLATE = '''
from numba.typed import List as _List


@nb.njit(cache=True)
def ensemble_list(item):
    """A typed List of the runs' argument tuples, `item` first (built by
    compiled code cached with the module: numba's own typed-List methods
    compile in every process)."""
    runs = _List()
    runs.append(item)
    return runs


@nb.njit(cache=True)
def ensemble_append(runs, item):
    runs.append(item)


@nb.njit(cache=True, parallel=True)
def ensemble_metrics(runs_args, X0s, t_eval, t_end, rtol, atol, max_state,
                     window, min_span, ulps, t_after, band, ny, rows,
                     status, t_stop, nfev, nsteps, value, x_end, e_max,
                     z_max, u_max, sq, count, last_out):
    """Run r of the ensemble (masndo.fast.compiled.ensemble): the module's
    integrate_metrics from X0s[r] with the arguments runs_args[r], into
    row r of the per-run outputs."""
    for w in nb.prange(X0s.shape[0]):
        r = np.int64(w)                  # typed List indices are signed
        acc = (e_max[r], z_max[r], u_max[r], sq[r], count[r], last_out[r])
        st, ts, nf, ns, val = integrate_metrics(
            runs_args[r], X0s[r], t_eval, t_end, rtol, atol, max_state,
            window, min_span, ulps, t_after, band, ny, 0, rows, acc,
            x_end[r])
        status[r] = st
        t_stop[r] = ts
        nfev[r] = nf
        nsteps[r] = ns
        value[r] = val
'''


def ensemble_source():
    """The ensemble integrator's text, printed into every generated module
    (`masndo.fast.compiled.codegen.module_source`)::

        ensemble_metrics(runs_args, X0s, t_eval, t_end, rtol, atol,
                         max_state, window, min_span, ulps, t_after, band,
                         ny, rows, status, t_stop, nfev, nsteps, value,
                         x_end, e_max, z_max, u_max, sq, count, last_out)

    `runs_args` a numba typed List of the runs' argument tuples (each
    run its own message scratch; built by ``ensemble_list(first)`` and
    ``ensemble_append(runs, item)``), `X0s` and `x_end` (R, nstates), the
    per-run outputs (R,) and the accumulators (R, N) written row by row;
    the other arguments are ``integrate_metrics``'s, shared.  numba
    compiles it on its first call only."""
    return _TEMPLATE


class Ensemble:
    """Runs of the structure of `fused` (a `masndo.fast.fused.FusedLoop`
    on the numba backend, fixed graph), each with its own numbers.

    Parameters
    ----------
    fused : FusedLoop
        The template: its structure (groups, agents per group, output
        layout) is every run's; its numbers are the defaults of
        `run_view`.

    Attributes
    ----------
    compiled : masndo.fast.compiled.CompiledLoop
        The template's serial compiled loop (the ensemble's threads are
        the runs').
    rows : dict
        `masndo.fast.compiled.metric_rows` of the template.
    """

    def __init__(self, fused):
        from masndo.fast.compiled import CompiledLoop, metric_rows
        problems = ensemble_problems(fused)
        if problems:
            raise SettingsError(problems, header="the loop cannot run as an "
                                "ensemble (use masndo.fast.batch."
                                "simulate_batch, or simulate the runs "
                                "separately):")
        self.fused = fused
        for g in fused.groups:
            g.numpy                      # built once, shared by the views
        self.compiled = CompiledLoop(fused, parallel=False)
        self.module = self.compiled.module
        self.rows = metric_rows(fused)

    def run_view(self, P=None, amp=None, phase=None):
        """A light copy of the template for one run: group k's flat
        parameters ``P[k]`` (N_k, nparams), disturbance amplitudes
        ``amp[k]`` and phases ``phase[k]`` (nm, K, N_k: the layout of the
        group's ``d_amp``) in place of the template's (None: the
        template's); everything else is shared.  Its ``initial_state(x0)``
        is the run's consistent initial state and
        `masndo.fast.compiled._pack` of it the run's arguments."""
        view = copy.copy(self.fused)
        view._compiled = None
        groups = []
        for k, g in enumerate(self.fused.groups):
            v = copy.copy(g)
            if P is not None:
                v.P = P[k]
                v.PT = np.ascontiguousarray(P[k].T)
            if amp is not None:
                v.d_amp = amp[k]
            if phase is not None:
                v.d_phase = phase[k]
            groups.append(v)
        view.groups = groups
        return view

    def initial_states(self, x0, P=None, amp=None, phase=None):
        """The runs' consistent initial states (`FusedLoop.initial_state`
        of each run's `run_view`), (R, nstates), evaluated for every run
        at once.

        `x0[r]` is run r's plants' initial states (one array per agent,
        agent order); ``P[k]`` (R, N_k, nparams), ``amp[k]`` and
        ``phase[k]`` (R, nm, K, N_k) group k's numbers per run (None: the
        template's).  The runs are evaluated as the agents of one loop
        (their disjoint union: a view of the template with the runs' agents
        side by side, the graph block-diagonal), which is each run's
        evaluation elementwise."""
        f = self.fused
        R, N = len(x0), f.N
        u = copy.copy(f)
        u._compiled = None
        u.N, u.nstates = N * R, f.nstates * R
        A = f.A
        nnz = A.indptr[-1]
        u.A = sps.csr_matrix((np.tile(A.data, R), np.concatenate(
            [A.indices + r * N for r in range(R)]), np.concatenate(
            [A.indptr[:-1] + r * nnz for r in range(R)] + [[R * nnz]])),
            shape=(N * R, N * R))
        u.deg, u.h = np.tile(f.deg, R), np.tile(f.h, R)
        groups, offsets = [], []
        for k, (g, off) in enumerate(zip(f.groups, f._offsets)):
            v = copy.copy(g)
            v.index = (np.arange(R)[:, None] * N + g.index[None]).reshape(-1)
            v.N, v.nstates = g.N * R, g.nstates * R
            Pk = np.broadcast_to(g.P, (R,) + g.P.shape) if P is None else \
                P[k]
            v.P = np.reshape(Pk, (R * g.N, -1))
            v.PT = np.ascontiguousarray(v.P.T)

            def side_by_side(per_run, own):          # (nm, K, R * N_k)
                a = np.broadcast_to(own, (R,) + own.shape) if per_run is \
                    None else per_run[k]
                return np.ascontiguousarray(a.transpose(1, 2, 0, 3)).reshape(
                    own.shape[0], own.shape[1], -1)
            v.d_amp = side_by_side(amp, g.d_amp)
            v.d_phase = side_by_side(phase, g.d_phase)
            v.d_freq = np.tile(g.d_freq, (1, 1, R))
            v.d_offset = np.tile(g.d_offset, (1, R))
            groups.append(v)
            offsets.append(off * R)
        u.groups, u._offsets = groups, offsets
        Xu = u.initial_state([x0[r][i] for r in range(R) for i in range(N)])
        X = np.empty((R, f.nstates))
        for g, off, uoff in zip(f.groups, f._offsets, offsets):
            rows = g.nstates // g.N
            block = Xu[uoff:uoff + g.nstates * R].reshape(rows, R, g.N)
            X[:, off:off + g.nstates] = block.transpose(1, 0, 2).reshape(
                R, -1)
        return X

    def simulate(self, args, X0s, horizon=20.0, dt=0.01, method="RK45",
                 rtol=1e-6, atol=1e-8, t_after=3.0, max_state=1e6,
                 max_steps=None, progress=False, threads=None, names=None,
                 draws=None):
        """Integrate the runs; returns a `masndo.fast.batch.BatchResult`.

        Parameters
        ----------
        args : sequence of tuple
            Each run's arguments (`masndo.fast.compiled._pack` of its
            loop or `run_view`; each with its own message array).
        X0s : array (R, nstates)
            Each run's initial state (the template's layout).
        horizon, dt, method, rtol, atol, t_after, max_state, max_steps,
        progress
            `masndo.loop.simulate.simulate`'s settings (checked by its
            `check_settings`), every run held to `rtol` and `atol` alone;
            `method` must be RK45.
        threads : int, optional
            numba threads (default `masndo.fast.threads.kernel_threads`
            of the run count); ``settings["threads"]`` of the result is
            how many ran runs (at most numba's pool and the runs started;
            0 if none started).
        names : list of str, optional
            How errors name each run (default ``run <r>``).
        draws : list of dict, optional
            Kept in the result (`masndo.fast.batch.monte_carlo`'s).

        Raises
        ------
        DimensionError
            A row of `X0s` that is not finite (as ``FusedLoop.simulate``
            refuses such an `X0`, the run named).
        """
        from masndo.fast import threads as _threads
        from masndo.fast.batch import BatchResult, metrics_from_accumulators
        from masndo.fast.compiled import ACCUMULATORS, METRIC_OUTPUTS
        from masndo.fast.fused import status_error
        from masndo.loop import simulate as _sim
        from masndo.loop.metrics import SETTLING_BAND
        s = _sim.check_settings(horizon=horizon, dt=dt, method=method,
                                rtol=rtol, atol=atol, t_after=t_after,
                                max_state=max_state, max_steps=max_steps,
                                progress=progress)
        if s["method"] != "RK45":
            raise SettingsError(
                f"an ensemble integrates with the compiled RK45; got method="
                f"{method!r}: use method='RK45', or "
                f"masndo.fast.batch.simulate_batch(networks, method="
                f"{method!r})")
        horizon, rtol, atol = s["horizon"], s["rtol"], s["atol"]
        max_state, t_after = s["max_state"], s["t_after"]
        timepts = _sim.output_times(horizon, s["dt"])
        if not np.any(timepts >= t_after):
            raise SettingsError(f"`t_after` = {t_after} is beyond the "
                                f"horizon {horizon}; choose t_after < "
                                f"horizon")
        if rtol < 100 * np.finfo(float).eps:          # as FusedLoop's
            warnings.warn(f"`rtol` = {rtol:g} is below 100 * eps; using "
                          f"{100 * np.finfo(float).eps:g}", stacklevel=2)
            rtol = 100 * np.finfo(float).eps
        X0s = np.ascontiguousarray(X0s, dtype=float)
        R, n = len(args), self.fused.nstates
        if X0s.shape != (R, n):
            raise SettingsError(f"`X0s` must be (runs, nstates) = ({R}, {n}),"
                                f" got {X0s.shape}")
        names = names or [f"run {r}" for r in range(R)]
        for r in np.flatnonzero(~np.all(np.isfinite(X0s), axis=1)):
            try:                      # refused as the run alone refuses it
                self.fused._run_settings(horizon, dt, "RK45", rtol, atol,
                                         X0s[r], max_state, max_steps,
                                         False, names[r])
            except DimensionError as err:
                raise DimensionError(f"{names[r]}: {err}") from None
        window, min_span, ulps = _sim.watchdog_limits(horizon,
                                                      s["max_steps"])
        N = self.fused.N
        acc = {"e_max": np.zeros((R, N)), "z_max": np.zeros((R, N)),
               "u_max": np.zeros((R, N)), "sq": np.zeros((R, N)),
               "count": np.zeros((R, N)),
               "last_out": np.full((R, N), -1, dtype=np.int64)}
        status = np.zeros(R, dtype=np.int64)
        t_stop = np.zeros(R)
        nfev = np.zeros(R, dtype=np.int64)
        nsteps = np.zeros(R, dtype=np.int64)
        value = np.zeros(R)
        x_end = X0s.copy()
        start = np.max(np.abs(X0s), axis=1) < max_state if R else \
            np.zeros(0, bool)
        todo = np.flatnonzero(start)
        if threads is None:
            threads = _threads.kernel_threads(len(todo), PARALLEL_FROM_RUNS)
        threads = max(1, int(threads))
        used = 0                                    # threads that ran runs
        t0 = _time.perf_counter()
        if todo.size:
            seen = set()
            runs_args = self.module.ensemble_list(
                _own_scratch(args[todo[0]], seen))
            for r in todo[1:]:
                self.module.ensemble_append(runs_args,
                                            _own_scratch(args[r], seen))
            out = [status, t_stop, nfev, nsteps, value, x_end] + \
                [acc[k] for k in ACCUMULATORS]
            sub = [a[todo] for a in out]
            rows = tuple(np.ascontiguousarray(self.rows[k], dtype=np.int64)
                         for k in METRIC_OUTPUTS)
            with _threads.numba_threads(threads), \
                    _chunksize(CHUNK_RUNS):
                import numba
                used = min(numba.get_num_threads(), todo.size)
                self.module.ensemble_metrics(
                    runs_args, X0s[todo], timepts, float(horizon),
                    float(rtol), float(atol), float(max_state), int(window),
                    float(min_span), float(ulps), float(t_after),
                    float(SETTLING_BAND), int(self.fused._yr_position),
                    rows, *sub)
            for a, b in zip(out, sub):
                a[todo] = b
        elapsed = _time.perf_counter() - t0
        t1 = _time.perf_counter()
        errors = [None] * R
        for r in np.flatnonzero(~start):
            errors[r] = SimulationError(
                f"{names[r]} starts beyond max_state = {max_state:g} (max "
                f"|x(0)| = {np.max(np.abs(X0s[r])):.6g}, observer states "
                f"included); raise max_state", time=0.0)
        finite = np.all(np.isfinite(np.column_stack(
            [acc[k] for k in ("e_max", "z_max", "u_max", "sq")])), axis=1)
        for r in todo:
            if status[r] != 0:
                errors[r] = status_error(int(status[r]), names[r],
                                         float(t_stop[r]), float(value[r]),
                                         max_state, horizon, s["max_steps"])
            elif not finite[r]:
                errors[r] = SimulationError(
                    f"{names[r]} has non-finite outputs (NaN or inf) "
                    f"before t = {t_stop[r]:.6g} s", time=float(t_stop[r]))
        ok = np.array([e is None for e in errors], dtype=bool)
        run_of = np.repeat(np.arange(R), N)
        flat = {k: v.reshape(-1) for k, v in acc.items()}
        metrics = [None] * R
        good = np.flatnonzero(ok)
        if good.size:
            sel = np.isin(run_of, good)
            done = metrics_from_accumulators(
                {k: v[sel] for k, v in flat.items()},
                np.searchsorted(good, run_of[sel]), good.size, timepts,
                t_after)
            for r, m in zip(good, done):
                metrics[r] = m
        from masndo.loop.metrics import METRIC_KEYS
        for r in np.flatnonzero(~ok):
            metrics[r] = dict.fromkeys(METRIC_KEYS) | {"t_after": t_after}
        settings = dict(horizon=horizon, dt=dt, method="RK45", rtol=rtol,
                        atol=atol, solver_rtol=rtol, solver_atol=atol,
                        engine="fused ensemble", runs=R, threads=used,
                        elapsed_s=elapsed,
                        rhs_evaluations=int(nfev.sum()),
                        steps=int(nsteps.sum()), failed=int((~ok).sum()),
                        timing={"integrate_s": elapsed,
                                "metrics_s": _time.perf_counter() - t1})
        return BatchResult(metrics, settings, draws, status=[
            "done" if k else "failed" for k in ok], errors=errors,
            final_states=x_end, t_stop=t_stop, nfev=nfev, steps=nsteps)


def _own_scratch(args, seen):
    """`args` with a message array no other run of the call has (`seen`:
    the ids of those already given): the runs write it concurrently."""
    if id(args[0]) in seen:
        args = (np.zeros_like(args[0]),) + tuple(args[1:])
    seen.add(id(args[0]))
    return args


def ensemble_problems(fused):
    """Why `fused` cannot be an ensemble's template (empty: it can)."""
    out = []
    if fused.backend != "numba":
        out.append(f"the loop is on the {fused.backend!r} backend; an "
                   f"ensemble runs the compiled kernels (numba)")
    if fused.schedule is not None:
        out.append("the loop has a switching graph; an ensemble integrates "
                   "each run in one span (no switch segments)")
    return out


class _chunksize:
    """numba's parallel chunk size for the block (dynamic scheduling)."""

    def __init__(self, n):
        self.n = n

    def __enter__(self):
        import numba
        self.old = numba.set_parallel_chunksize(self.n)

    def __exit__(self, *exc):
        import numba
        numba.set_parallel_chunksize(self.old)


def structure_key(fused):
    """What two loops must share to be runs of one ensemble (one generated
    module, one state layout): the protocol and observer setting, each
    group's model as `FusedLoop` tells models apart (type, name, symbolic
    right-hand side; input saturated or not) and its agents.

    The key is these fields, not the generated module's source
    (`masndo.fast.compiled.codegen.module_source`, which would be the
    module's identity but costs several times a `FusedLoop`'s build per
    loop): a constant that code generation prints from another field of
    the loop must be added here, or loops that differ in it would share
    one module."""
    import sympy as sp
    protocol = fused.protocol_spec
    try:
        hash(protocol)
    except TypeError:
        protocol = repr(protocol)
    return (fused.protocol, protocol, fused.use_ndo, fused.nstates,
            tuple((type(g.model), g.model.name,
                   sp.srepr(g.model.symbolic["rhs"]),
                   g.program.definition.saturated,
                   tuple(int(i) for i in g.index)) for g in fused.groups))


def simulate_ensemble(loops, names=None, **settings):
    """Runs of loops built separately (`masndo.fast.fused.FusedLoop`, one
    per run, with their own gains, disturbances, initial states and
    graphs), as ensembles of those that share a structure
    (`structure_key`); returns one `masndo.fast.batch.BatchResult` in the
    order of `loops`.

    `settings` are `Ensemble.simulate`'s keywords.  Every loop must be
    able to be an ensemble's (`ensemble_problems`); one `SettingsError`
    lists those that cannot.
    """
    from masndo.fast.batch import BatchResult
    from masndo.fast.compiled import _pack
    if not loops:
        raise SettingsError("`loops` is empty; give at least one loop")
    problems = [f"run {r}: {p}" for r, f in enumerate(loops)
                for p in ensemble_problems(f)]
    if problems:
        raise SettingsError(problems, header="the loops cannot run as an "
                            "ensemble (use masndo.fast.batch."
                            "simulate_batch, or simulate them separately):")
    names = names or [f"run {r}" for r in range(len(loops))]
    groups = {}
    for r, f in enumerate(loops):
        groups.setdefault(structure_key(f), []).append(r)
    parts = []
    for idx in groups.values():
        ens = Ensemble(loops[idx[0]])
        t0 = _time.perf_counter()
        args = [_pack(loops[r]) for r in idx]
        X0s = np.stack([loops[r].initial_state() for r in idx])
        prep = _time.perf_counter() - t0
        res = ens.simulate(args, X0s, names=[names[r] for r in idx],
                           **settings)
        res.settings["timing"]["prepare_s"] = prep
        parts.append((idx, res))
    return BatchResult.join(parts, len(loops))
