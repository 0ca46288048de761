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
scenario's.
"""

import copy
import time as _time

import numpy as np
import scipy.sparse as sps

from masndo.blocks import Sinusoid, SumOfSinusoids
from masndo.errors import SettingsError
from masndo.loop.metrics import METRIC_KEYS, SETTLING_BAND

__all__ = ["simulate_batch", "monte_carlo", "batch_params", "BatchResult"]


class BatchResult:
    """Per-run metrics of a batch.

    Attributes
    ----------
    metrics : list of dict
        One dict per run, with the `masndo.loop.metrics` keys.
    settings : dict
        Solver settings, wall time, right-hand-side evaluations.
    draws : list of dict or None
        What `monte_carlo` drew for each run.
    """

    def __init__(self, metrics, settings, draws=None):
        self.metrics, self.settings, self.draws = metrics, settings, draws

    def __len__(self):
        return len(self.metrics)

    def column(self, key):
        """One metric over the runs, as an array (NaN where None)."""
        return np.array([np.nan if m[key] is None else m[key]
                         for m in self.metrics], dtype=float)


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


def _output_rows(g, pos):
    """The output indices (rows, N_g) of a group's e, z1, u, D (all
    levels) and Dhat (all levels), from the protocol's output layout
    (`masndo.protocols.Protocol.outputs`, as the group's program has it)."""
    rows, k = {}, 0
    for base, size in g.program.outputs:
        key = base.rstrip("0123456789") if base[:1] == "D" else base
        rows.setdefault(key, []).extend(range(k, k + size))
        k += size
    return {key: pos[rows[key]] for key in ("u", "Dhat", "D", "z1", "e")}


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
    t = sol.t
    if not np.any(t >= t_after):
        raise SettingsError(f"`t_after` = {t_after} is beyond the horizon "
                            f"{t[-1]}; choose t_after < horizon")
    N = fused.N
    e_max = np.zeros(N)
    z_max = np.zeros(N)
    u_max = np.zeros(N)
    sq = np.zeros(N)
    count = np.zeros(N)
    last_out = np.full(N, -1)
    rows = [_output_rows(g, pos) for g, pos in
            zip(fused.groups, fused._output_positions())]
    for k0 in range(0, len(t), chunk):
        ks = np.arange(k0, min(k0 + chunk, len(t)))
        graph = getattr(sol, "segment", None)
        Y = fused.outputs_at(t[ks], sol.y[:, ks],
                             None if graph is None else graph[ks])
        after = t[ks] >= t_after
        for g, r in zip(fused.groups, rows):
            idx = g.index
            e = np.abs(Y[r["e"]]).max(axis=0)            # (N_g, T)
            late = np.nonzero(e > SETTLING_BAND)
            np.maximum.at(last_out, idx[late[0]], ks[late[1]])
            if not after.any():
                continue
            e_max[idx] = np.maximum(e_max[idx], e[:, after].max(axis=1))
            z_max[idx] = np.maximum(z_max[idx], np.abs(
                Y[r["z1"]][:, :, after]).max(axis=(0, 2)))
            u_max[idx] = np.maximum(u_max[idx], np.abs(
                Y[r["u"]][:, :, after]).max(axis=(0, 2)))
            err = Y[r["D"]][:, :, after] - Y[r["Dhat"]][:, :, after]
            sq[idx] += np.sum(err ** 2, axis=(0, 2))
            count[idx] += err.shape[0] * err.shape[2]
    out = []
    for r in range(runs):
        sel = run_of == r
        last = int(last_out[sel].max())
        settle = None if last == len(t) - 1 else \
            float(t[0]) if last < 0 else float(t[last + 1])
        out.append({
            "tracking_error_max_after": float(e_max[sel].max()),
            "consensus_error_max_after": float(z_max[sel].max()),
            "settling_time_1pct": settle,
            "u_max_after": float(u_max[sel].max()),
            "ndo_error_rms_after": float(np.sqrt(sq[sel].sum() /
                                                 count[sel].sum())),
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
    U(-1, 1)`` (one factor per agent and level).

    Returns
    -------
    (list of Network, list of dict)
        The networks, and per run what was drawn: ``run`` (its index),
        ``x0`` (per agent, the initial state's offsets) and ``gain``
        (the factors by the loop's parameter names,
        `masndo.protocols.params`: ``{"A1_C1": factor, ...}``; run r's
        ``C1`` of agent A1 is its scenario's times that factor).
    """
    import dataclasses
    from masndo.loop.network import Network
    rng = np.random.default_rng(seed)
    net = scenario.network
    nets, draws = [], []
    for r in range(runs):
        agents, drawn = [], {"run": r, "x0": [], "gain": {}}
        for name, ag in zip(net.names, net.agents):
            dist = [[SumOfSinusoids(
                [Sinusoid(t.amplitude * (1 + amplitude * rng.uniform(-1, 1)),
                          t.frequency,
                          t.phase + phase * rng.uniform(-1, 1))
                 for t in sig.terms], sig.offset) for sig in level]
                for level in ag.disturbance]
            dx = x0 * rng.normal(size=ag.x0.size)
            g = 1 + gain * rng.uniform(-1, 1, size=len(ag.C))
            drawn["x0"].append(dx.tolist())
            drawn["gain"].update({f"{name}_C{q + 1}": float(gq)
                                  for q, gq in enumerate(g)})
            agents.append(dataclasses.replace(
                ag, x0=ag.x0 + dx, C=[c * gq for c, gq in zip(ag.C, g)],
                disturbance=dist))
        nets.append(Network(getattr(net, "schedule", None) or net.topology,
                            agents, net.leader, protocol=net.protocol,
                            use_ndo=net.use_ndo))
        draws.append(drawn)
    return nets, draws
