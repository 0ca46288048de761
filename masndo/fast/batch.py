"""Many independent runs of one scenario as one fused system.

`simulate_batch(networks)` joins independent networks that share a leader
into one network (the disjoint union of their graphs: a block-diagonal
adjacency) and simulates it once on the fused path (`masndo.fast.fused`), so
the solver and the vectorised right-hand side serve every run together;
the metrics of each run (the keys of `masndo.loop.metrics`) are accumulated
over the output times without keeping the outputs.  Agents of run r are
named ``R<r>A<i>``.  scipy's step control bounds the RMS error over all
states, which would let one run's error be up to sqrt(R) times what the
same tolerance allows a run alone; `simulate_batch` therefore divides
`rtol` and `atol` by sqrt(R) (``per_run_tolerance=True``), so every run is
held to the tolerance it would have alone.

`monte_carlo(scenario, runs, seed, ...)` draws the networks: disturbance
amplitudes and phases, initial states and gains perturbed around the
scenario's.  `run_monte_carlo` runs the same draws as an ensemble
(`masndo.fast.compiled.ensemble`): every run integrated alone, with its
own step size and tolerance, on numba's threads, its numbers derived from
the draws on one loop of the scenario (no network built per run), so each
run's metrics are its network's alone and a failed run is reported on its
own; it falls back to `simulate_batch` where an ensemble does not apply.
"""

import copy
import time as _time

import numpy as np
import scipy.sparse as sps

from masndo.blocks import Sinusoid, SumOfSinusoids
from masndo.errors import SettingsError
from masndo.loop.metrics import METRIC_KEYS

__all__ = ["simulate_batch", "monte_carlo", "run_monte_carlo", "batch_params",
           "metrics_from_accumulators", "BatchResult"]


class BatchResult:
    """Per-run metrics of a batch.

    Attributes
    ----------
    metrics : list of dict
        One dict per run, with the `masndo.loop.metrics` keys (None for a
        run that failed).
    settings : dict
        Solver settings, wall time, right-hand-side evaluations.
    draws : list of dict or None
        What `monte_carlo` drew for each run.
    status : list of str
        Per run ``"done"`` or ``"failed"``.
    errors : list
        Per run the `masndo.errors.SimulationError` that stopped it (its
        message and ``time``: what the run alone raises), None if done.
    final_states : array (runs, nstates) or None
        Each run's state at its end (`masndo.fast.compiled.ensemble`;
        None for a fused batch).
    t_stop, nfev, steps : array (runs,) or None
        Each run's end time, right-hand-side evaluations and steps (an
        ensemble's; None for a fused batch, whose runs share them).
    """

    def __init__(self, metrics, settings, draws=None, status=None,
                 errors=None, final_states=None, t_stop=None, nfev=None,
                 steps=None):
        self.metrics, self.settings, self.draws = metrics, settings, draws
        R = len(metrics)
        self.status = list(status) if status is not None else ["done"] * R
        self.errors = list(errors) if errors is not None else [None] * R
        self.final_states = final_states
        self.t_stop, self.nfev, self.steps = t_stop, nfev, steps

    def __len__(self):
        return len(self.metrics)

    def column(self, key):
        """One metric over the runs, as an array (NaN where None)."""
        return np.array([np.nan if m[key] is None else m[key]
                         for m in self.metrics], dtype=float)

    def failed(self):
        """The indices of the runs that failed."""
        return [r for r, st in enumerate(self.status) if st != "done"]

    @classmethod
    def join(cls, parts, runs):
        """One result of `runs` runs from ``[(run indices, BatchResult)]``
        (ensembles of the structures of a set of runs); the settings are
        the first part's with the counts and times summed."""
        metrics, status, errors = [None] * runs, [None] * runs, [None] * runs
        arrays = {"t_stop": np.zeros(runs), "nfev": np.zeros(runs, int),
                  "steps": np.zeros(runs, int)}
        finals = [None] * runs
        settings = dict(parts[0][1].settings)
        settings["timing"] = dict(settings.get("timing", {}))
        for k, (idx, res) in enumerate(parts):
            for j, r in enumerate(idx):
                metrics[r], status[r] = res.metrics[j], res.status[j]
                errors[r] = res.errors[j]
                finals[r] = None if res.final_states is None else \
                    res.final_states[j]
                for key, arr in arrays.items():
                    got = getattr(res, key)
                    if got is not None:
                        arr[r] = got[j]
            if k:
                for key in ("elapsed_s", "rhs_evaluations", "steps",
                            "failed"):
                    if key in res.settings:
                        settings[key] = settings.get(key, 0) + \
                            res.settings[key]
                for key, v in res.settings.get("timing", {}).items():
                    settings["timing"][key] = \
                        settings["timing"].get(key, 0.0) + v
        settings["runs"] = runs
        settings["structures"] = len(parts)
        same = len({None if f is None else f.shape for f in finals}) == 1
        return cls(metrics, settings, parts[0][1].draws if len(parts) == 1
                   else None, status, errors,
                   np.stack(finals) if same and finals[0] is not None
                   else finals, **arrays)


def union_network(networks):
    """The disjoint union of `networks` (same leader, same protocol and
    NDO setting) as one `Network`; agents of run r named ``R<r>A<i>``."""
    from masndo.loop.network import Network
    if not networks:
        raise SettingsError("`networks` is empty; give at least one network")
    first = networks[0]
    problems = []
    for r, net in enumerate(networks):
        if net.protocol != first.protocol or net.use_ndo != first.use_ndo:
            problems.append(
                f"run {r}: protocol {net.protocol!r}, NDO "
                f"{'on' if net.use_ndo else 'off'}; run 0 has "
                f"{first.protocol!r}, NDO {'on' if first.use_ndo else 'off'}"
                f": every network of a batch must have the same protocol "
                f"and NDO setting")
        if net.leader != first.leader:
            problems.append(f"run {r}: every network of a batch must "
                            f"follow the same leader (run 0's)")
    problems += _schedule_problems(networks)
    if problems:
        raise SettingsError(problems, header="the networks cannot share a "
                            "batch (simulate them separately):")
    agents, names = [], []
    for r, net in enumerate(networks):
        agents += copy.copy(net.agents)
        names += [f"R{r}A{i + 1}" for i in range(net.topology.N)]
    schedule = getattr(first, "schedule", None)
    if schedule is None:
        A, h = _block_diagonal([net.topology for net in networks])
        return Network(A, agents, first.leader, pinning=h, names=names,
                       protocol=first.protocol_spec, use_ndo=first.use_ndo,
                       directed=any(net.topology.directed
                                    for net in networks))
    from masndo.loop.schedule import Schedule
    graphs = [_block_diagonal([net.schedule.graphs[k] for net in networks])
              for k in range(len(schedule.graphs))]
    union = Schedule.from_graphs(
        schedule.times, [A for A, _ in graphs], pinning=[h for _, h in graphs],
        names=names, directed=schedule.directed, period=schedule.period,
        window=schedule.window)
    return Network(union, agents, first.leader, protocol=first.protocol_spec,
                   use_ndo=first.use_ndo)


def _block_diagonal(tops):
    """``(A, h)`` of the disjoint union of the `Topology` objects
    `tops`."""
    blocks = [sps.csr_array(top.A) if not top.sparse else top.A
              for top in tops]
    return (sps.csr_array(sps.block_diag(blocks, format="csr")),
            np.concatenate([np.asarray(top.h) for top in tops]))


def _schedule_problems(networks):
    """Why switching `networks` cannot share a batch: a batch switches
    every run at the same instants, so either no network switches or all
    have schedules with the same switch instants and period."""
    scheds = [getattr(net, "schedule", None) for net in networks]
    if all(s is None for s in scheds):
        return []
    first = scheds[0]

    def kind(s):
        return "a fixed graph" if s is None else "a switching graph"
    out = []
    for r, s in enumerate(scheds):
        if (s is None) != (first is None):
            out.append(f"run {r} has {kind(s)}, run 0 {kind(first)}: a "
                       f"batch switches every run at the same instants")
        elif (s.times, s.period, s.window, s.directed) != \
                (first.times, first.period, first.window, first.directed):
            out.append(f"run {r}: switch instants {list(s.times)} (period "
                       f"{s.period}) differ from run 0's {list(first.times)} "
                       f"(period {first.period}): a batch switches every run "
                       f"at the same instants")
    return out


def batch_params(networks, params):
    """One `params` dict for `simulate_batch(networks, params=...)` from
    one dict per run (`params[r]`, python-control's names for network r
    alone, `masndo.protocols.params`; None for none): each name of run r
    under its per-run names, ``R<r>A<i>_<name>`` (a bare name for every
    agent of run r that has it).  Every name no agent has is listed in
    one `SettingsError`."""
    from masndo.protocols.params import check_params
    out, problems = {}, []
    for r, (net, given) in enumerate(zip(networks, params)):
        defs = [net.definition(i) for i in range(len(net.agents))]
        names = [list(d.gains()) + sorted(d.model.parameters) for d in defs]
        try:                     # unknown names, bare and per-agent both
            check_params(net.names, defs, given)
        except SettingsError as err:
            problems += [f"run {r}: {p}" for p in err.problems]
            continue
        for key, v in (given or {}).items():
            hits = []
            for i, (agent, have) in enumerate(zip(net.names, names)):
                if key in have:
                    hits.append((i, key))
                elif key.startswith(f"{agent}_") and \
                        key[len(agent) + 1:] in have:
                    hits.append((i, key[len(agent) + 1:]))
            if not hits:
                problems.append(f"run {r}: {key!r} is not a parameter of "
                                f"its loop")
            for i, name in hits:
                out[f"R{r}A{i + 1}_{name}"] = v
    if problems:
        raise SettingsError(problems, header="`params` of the batch's runs"
                            " (names as `masndo.protocols.params` gives "
                            "them for the run alone):")
    return out


def simulate_batch(networks, horizon=20.0, dt=0.01, method="RK45",
                   rtol=1e-6, atol=1e-8, t_after=3.0, X0=None, U=None,
                   max_state=1e6, max_steps=None, progress=False,
                   draws=None, per_run_tolerance=True, params=None):
    """Simulate independent runs together; returns a `BatchResult`.

    The simulation keywords are `masndo.loop.simulate.simulate`'s
    (checked by its `check_settings`); each run starts from its network's
    initial state and has no inputs, so `X0` and a non-zero `U` are
    refused.  With `per_run_tolerance` the solver's `rtol` and `atol` are
    divided by sqrt(runs), so that each run's RMS error is held to the
    tolerance it would have alone (module docstring).  `params` sets
    gains and model parameters by python-control's names
    (`masndo.protocols.params`): ``C1`` for every agent of every run,
    ``R<r>A<i>_C1`` for one agent of run r."""
    from masndo.fast.fused import FusedLoop
    from masndo.loop.simulate import check_settings, refuse_settings
    refuse_settings("simulate_batch", {"X0": X0, "U": U},
                    "each run starts from its own network's initial state "
                    "and has no inputs; change the networks' x0 or "
                    "disturbances, or simulate a run alone")
    s = check_settings(horizon=horizon, dt=dt, method=method, rtol=rtol,
                       atol=atol, t_after=t_after, max_state=max_state,
                       max_steps=max_steps, progress=progress)
    union = union_network(networks)
    if s["t_after"] > s["horizon"]:
        raise SettingsError(f"`t_after` = {t_after} is beyond the horizon "
                            f"{horizon}; choose t_after < horizon")
    fused = FusedLoop(union, params=params)
    sizes = [net.topology.N for net in networks]
    run_of = np.repeat(np.arange(len(networks)), sizes)
    scale = np.sqrt(len(networks)) if per_run_tolerance else 1.0
    t0 = _time.perf_counter()
    sol, calls, _ = fused.integrate(
        horizon, dt, method, rtol / scale, atol / scale, max_state=max_state,
        max_steps=max_steps, progress=progress,
        what="the batch (a run, or the solver; simulate the runs "
             "separately to find which)")
    metrics = _metrics(fused, sol, run_of, len(networks), t_after)
    from masndo.loop.schedule import switch_settings
    switches = switch_settings(fused.schedule, sol.t)
    settings = dict(horizon=horizon, dt=dt, method=method, rtol=rtol,
                    atol=atol, solver_rtol=rtol / scale,
                    solver_atol=atol / scale, engine="fused batch",
                    runs=len(networks),
                    elapsed_s=_time.perf_counter() - t0,
                    rhs_evaluations=calls, steps=sol.steps, **switches)
    return BatchResult(metrics, settings, draws)


def _metrics(fused, sol, run_of, runs, t_after, chunk=64):
    """`masndo.loop.metrics.compute_metrics` per run, accumulated over the
    output times from the loop's outputs (`chunk` times at a time, so the
    outputs of a large batch are never all held)."""
    from masndo.fast.compiled import metric_rows
    from masndo.loop.metrics import accumulate, accumulators
    t = sol.t
    if not np.any(t >= t_after):
        raise SettingsError(f"`t_after` = {t_after} is beyond the horizon "
                            f"{t[-1]}; choose t_after < horizon")
    rows = metric_rows(fused)
    acc = accumulators(fused.N)
    graph = getattr(sol, "segment", None)
    for k0 in range(0, len(t), chunk):
        ks = np.arange(k0, min(k0 + chunk, len(t)))
        Y = fused.outputs_at(t[ks], sol.y[:, ks],
                             None if graph is None else graph[ks])
        accumulate(Y, rows, ks, t[ks] >= t_after, acc)
    return metrics_from_accumulators(acc, run_of, runs, t, t_after)


def metrics_from_accumulators(acc, run_of, runs, t, t_after):
    """The metrics of each run (`masndo.loop.metrics.compute_metrics`'s
    keys) from per-agent accumulators over the output times.

    Parameters
    ----------
    acc : dict of array (N,)
        Per agent: ``e_max``, ``z_max``, ``u_max`` (max over components
        and output times ``t >= t_after`` of ``|e|``, ``|z1|``, ``|u|``),
        ``sq`` (sum of (D - Dhat)^2 over those times), ``count`` (its
        number of terms) and ``last_out`` (int: the index of the last
        output time at which some ``|e_il|`` exceeds
        `masndo.loop.metrics.SETTLING_BAND`, -1 if none; over all times).
    run_of : array of int (N,)
        The run of each agent.
    runs : int
    t : array (K,)
        The output times.
    t_after : float

    Returns
    -------
    list of dict
        One dict per run: `METRIC_KEYS` and ``t_after``.
    """
    t = np.asarray(t)
    run_of = np.asarray(run_of)
    out = []
    for r in range(runs):
        sel = run_of == r
        last = int(acc["last_out"][sel].max())
        settle = None if last == len(t) - 1 else \
            float(t[0]) if last < 0 else float(t[last + 1])
        out.append({
            "tracking_error_max_after": float(acc["e_max"][sel].max()),
            "consensus_error_max_after": float(acc["z_max"][sel].max()),
            "settling_time_1pct": settle,
            "u_max_after": float(acc["u_max"][sel].max()),
            "ndo_error_rms_after": float(np.sqrt(acc["sq"][sel].sum() /
                                                 acc["count"][sel].sum())),
            "t_after": float(t_after),
        })
    assert all(set(METRIC_KEYS) <= set(m) for m in out)
    return out


def monte_carlo(scenario, runs, seed=0, amplitude=0.2, phase=np.pi,
                x0=0.05, gain=0.0):
    """`runs` networks drawn around `scenario`'s, and what was drawn.

    Every disturbance term's amplitude is scaled by ``1 + amplitude *
    U(-1, 1)`` and its phase shifted by ``phase * U(-1, 1)``; every initial
    state moved by ``x0 * N(0, 1)``; every gain C^q scaled by ``1 + gain *
    U(-1, 1)`` (one factor per agent and level).  `run_monte_carlo` runs
    the same draws without building the networks.

    Returns
    -------
    (list of Network, list of dict)
        The networks, and per run what was drawn: ``run`` (its index),
        ``x0`` (per agent, the initial state's offsets) and ``gain``
        (the factors by the loop's parameter names,
        `masndo.protocols.params`: ``{"A1_C1": factor, ...}``; run r's
        ``C1`` of agent A1 is its scenario's times that factor).
    """
    net = scenario.network
    drawn = _draw(net, runs, seed, amplitude, phase, x0, gain)
    return ([_drawn_network(net, per, amplitude, phase) for per in drawn],
            _draw_records(net, drawn))


def _draw(net, runs, seed, amplitude, phase, x0, gain):
    """The random numbers of `monte_carlo`, in its order (run by run, agent
    by agent: each disturbance term's amplitude and phase uniforms, term
    after term; the initial state's normals; the gains' uniforms): per
    run, per agent ``(u_amplitude (T,), u_phase (T,), dx, g)``, T the
    agent's disturbance terms over its levels and signals, ``dx`` the
    initial state's offsets, ``g`` the gain factors per level."""
    rng = np.random.default_rng(seed)
    counts = [sum(len(sig.terms) for level in ag.disturbance for sig in level)
              for ag in net.agents]
    out = []
    for _ in range(runs):
        per = []
        for ag, T in zip(net.agents, counts):
            # one array of uniforms is the same numbers as one call per
            # number: amplitude, phase, amplitude, phase, ...
            u = rng.uniform(-1, 1, size=2 * T)
            dx = x0 * rng.normal(size=ag.x0.size)
            g = 1 + gain * rng.uniform(-1, 1, size=len(ag.C))
            per.append((u[0::2], u[1::2], dx, g))
        out.append(per)
    return out


def _draw_records(net, drawn):
    """`monte_carlo`'s per-run dicts of what was drawn."""
    out = []
    for r, per in enumerate(drawn):
        rec = {"run": r, "x0": [], "gain": {}}
        for name, (_, _, dx, g) in zip(net.names, per):
            rec["x0"].append(dx.tolist())
            rec["gain"].update({f"{name}_C{q + 1}": float(gq)
                                for q, gq in enumerate(g)})
        out.append(rec)
    return out


def _drawn_network(net, per, amplitude, phase):
    """The `Network` of one run's draws `per` (`_draw`)."""
    import dataclasses
    from masndo.loop.network import Network
    agents = []
    for ag, (ua, up, dx, g) in zip(net.agents, per):
        ua, up = iter(ua.tolist()), iter(up.tolist())
        dist = [[SumOfSinusoids(
            [Sinusoid(t.amplitude * (1 + amplitude * next(ua)), t.frequency,
                      t.phase + phase * next(up))
             for t in sig.terms], sig.offset) for sig in level]
            for level in ag.disturbance]
        agents.append(dataclasses.replace(
            ag, x0=ag.x0 + dx, C=[c * gq for c, gq in zip(ag.C, g.tolist())],
            disturbance=dist))
    return Network(getattr(net, "schedule", None) or net.topology, agents,
                   net.leader, protocol=net.protocol, use_ndo=net.use_ndo)


def run_monte_carlo(scenario, runs, seed=0, amplitude=0.2, phase=np.pi,
                    x0=0.05, gain=0.0, threads=None, **settings):
    """`monte_carlo`'s runs, simulated as an ensemble; returns a
    `BatchResult` with the draws.

    The draws are `monte_carlo`'s (the same random numbers for the same
    seed; ``result.draws`` its dicts).  Each run is integrated alone with
    its own step size (`masndo.fast.compiled.ensemble`, on numba's
    threads), so its metrics are those of its network simulated alone
    (``FusedLoop(network).simulate``) and a run that fails is reported in
    ``result.status`` and ``result.errors`` while the others go on.  The
    runs' numbers are derived from the draws on one loop of the scenario
    (no network is built per run); the first run's are checked against its
    network's loop, and where they differ (a protocol whose gains are not
    the fields `monte_carlo` scales) every run's loop is built from its
    network.

    `settings` are `masndo.simulate`'s keywords over the scenario's
    ``[simulation]`` (horizon, dt, rtol, atol, t_after, max_state,
    max_steps) and ``params`` (gains and model parameters by
    python-control's names for the scenario's loop alone,
    `masndo.protocols.params`, set on each run's loop as
    ``FusedLoop(network, params=...)`` sets them); `threads` numba's threads (default: the cores free,
    `masndo.fast.threads.kernel_threads`).  What the ensemble cannot run
    (a switching graph, a method other than RK45, numba absent) runs as
    one fused batch (`simulate_batch`) instead, ``settings["engine"]``
    saying which ran; a loop off the fused path (FMU plants, nonlinear
    observer gains) is refused as `simulate_batch` refuses it, and so is
    a scenario with ``[sampling]`` or ``[communication]`` (a
    `SettingsError` before any run: the ensemble is the continuous
    loop's).
    """
    from masndo.fast.compiled import ensemble as _ens
    from masndo.fast.fused import FusedLoop
    kinds = [f"[{k}]" for k in ("sampling", "communication")
             if getattr(scenario, k, None)]
    if kinds:
        raise SettingsError(
            f"run_monte_carlo simulates the continuous loop, but the "
            f"scenario has a {' and a '.join(kinds)} table (a sampled "
            f"loop); remove the table to study the continuous loop, or "
            f"run the sampled draws one by one (`monte_carlo`'s networks)")
    net = scenario.network
    sim = {k: v for k, v in {**scenario.simulation, **settings}.items()
           if k != "progress"}
    params = sim.pop("params", None) or None
    t0 = _time.perf_counter()
    drawn = _draw(net, runs, seed, amplitude, phase, x0, gain)
    draws = _draw_records(net, drawn)
    t_draw = _time.perf_counter() - t0
    template = FusedLoop(net, params=params)
    if _ens.ensemble_problems(template) or sim.get("method",
                                                   "RK45") != "RK45":
        nets = [_drawn_network(net, per, amplitude, phase) for per in drawn]
        if params:
            params = batch_params(nets, [params] * len(nets))
        res = simulate_batch(nets, draws=draws, params=params, **sim)
        res.settings.setdefault("timing", {})["draw_s"] = t_draw
        return res
    ens = _ens.Ensemble(template)
    t1 = _time.perf_counter()
    args, X0s, timing = _drawn_runs(ens, net, drawn, amplitude, phase)
    t2 = _time.perf_counter()
    first = FusedLoop(_drawn_network(net, drawn[0], amplitude, phase),
                      params=params)
    derived = "draws"
    same = _same_run(args[0], X0s[0], first)
    timing["check_s"] = _time.perf_counter() - t2
    if not same:
        derived = "networks"
        loops = [first] + [FusedLoop(_drawn_network(net, per, amplitude,
                                                    phase), params=params)
                           for per in drawn[1:]]
        args = [_pack_run(f) for f in loops]
        X0s = np.stack([f.initial_state() for f in loops])
    t_prep = _time.perf_counter() - t1
    res = ens.simulate(args, X0s, threads=threads, draws=draws, **sim)
    res.settings["derived_from"] = derived
    res.settings["timing"].update(draw_s=t_draw, prepare_s=t_prep,
                                  **timing)
    return res


def _pack_run(fused):
    from masndo.fast.compiled import _pack
    return _pack(fused)


def _same_run(args, X0, fused):
    """Whether a run's derived arguments and initial state are those of
    its own loop `fused`, exactly."""
    ref = _pack_run(fused)

    def flat(a):
        out = []
        for v in a:
            out += flat(v) if isinstance(v, tuple) else [np.asarray(v)]
        return out
    mine, theirs = flat(args[1:]), flat(ref[1:])     # [0]: message scratch
    return len(mine) == len(theirs) and all(
        a.shape == b.shape and np.array_equal(a, b)
        for a, b in zip(mine, theirs)) and np.array_equal(
            X0, fused.initial_state())


def _drawn_runs(ens, net, drawn, amplitude, phase):
    """Each run's arguments and initial state, from its draws (`_draw`) on
    the ensemble's template loop: the disturbance terms' amplitudes and
    phases, the gains C^q's entries of the flat parameters scaled, the
    plants' initial states moved, then the consistent initial state
    (`FusedLoop.initial_state`) and the arguments
    (`masndo.fast.compiled._pack`) of the run's view."""
    from masndo.fast.compiled import _pack
    from masndo.protocols.base import parameter_entries
    fused = ens.fused
    R = len(drawn)
    # where each agent's draws go: its group, its column in the group, its
    # terms' (signal, term) cells, its C^q entries of P
    where = {}
    for k, g in enumerate(fused.groups):
        names = [name for name, _, _ in parameter_entries(
            fused.network.definition(g.index[0]))]
        for j, i in enumerate(g.index):
            ag = net.agents[i]
            cells = [(r, t) for r, sig in enumerate(
                s_ for lv in ag.disturbance for s_ in lv)
                for t in range(len(sig.terms))]
            cols = [[c for c, nm in enumerate(names) if nm == f"C{q + 1}"]
                    for q in range(len(ag.C))]
            where[i] = (k, j, np.array(cells, dtype=int).reshape(-1, 2),
                        cols)
    P = [np.repeat(g.P[None], R, axis=0) for g in fused.groups]
    amp = [np.repeat(g.d_amp[None], R, axis=0) for g in fused.groups]
    ph = [np.repeat(g.d_phase[None], R, axis=0) for g in fused.groups]
    x0 = [[None] * len(net.agents) for _ in range(R)]
    for i, ag in enumerate(net.agents):
        k, j, cells, cols = where[i]
        ua = np.array([per[i][0] for per in drawn])          # (R, T)
        up = np.array([per[i][1] for per in drawn])
        g_ = np.array([per[i][3] for per in drawn])          # (R, levels)
        rs, ts = cells[:, 0], cells[:, 1]
        amp[k][:, rs, ts, j] = fused.groups[k].d_amp[rs, ts, j] * (
            1 + amplitude * ua)
        ph[k][:, rs, ts, j] = fused.groups[k].d_phase[rs, ts, j] + \
            phase * up
        for q, c in enumerate(cols):
            P[k][:, j, c] = fused.groups[k].P[j, c] * g_[:, q:q + 1]
        for r, per in enumerate(drawn):
            x0[r][i] = ag.x0 + per[i][2]
    t0 = _time.perf_counter()
    X0s = ens.initial_states(x0, P, amp, ph)
    t1 = _time.perf_counter()
    args = [_pack(ens.run_view([p[r] for p in P], [a[r] for a in amp],
                               [p[r] for p in ph])) for r in range(R)]
    return args, X0s, {"initial_states_s": t1 - t0,
                       "arguments_s": _time.perf_counter() - t1}
