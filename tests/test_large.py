"""Large networks (issue 17, item 3): the vectorised construction builds
the network and loop today's per-agent code built, and the metrics-only
run gives the full run's metrics without keeping its time series.

Oracles: today's construction written out agent by agent here (one
``rng.uniform`` call per draw, `flat_values` per agent, the disturbance
terms read one by one, networkx's ring), `compute_metrics` read by label
on the full response, and a fresh process's peak memory against the
size of the states a stored run would hold.
"""

import concurrent.futures as cf
import dataclasses
import multiprocessing
import resource

import numpy as np
import pytest

from masndo.fast.fused import FusedLoop, FusedResult, MetricsResult
from masndo.fast.generators import (draw_agents, large_network, pinned,
                                    ring_graph)
from masndo.loop.graph import SPARSE_FROM, Topology
from masndo.loop.network import Network
from masndo.loop.simulate import SimulationResult

numba = pytest.importorskip("numba")

N_RING = 60


def _agents_one_by_one(N, seed=0, spread=0.2, x0_scale=0.3,
                       disturbance=0.3):
    """`draw_agents`' numbers drawn as today's code drew them: per agent,
    its parameters, then each level's and component's phase, then x0, one
    `Generator.uniform` call each."""
    from masndo.models import get_model
    mdl = get_model("paper")
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(N):
        params = {k: v * (1.0 + spread * rng.uniform(-1.0, 1.0))
                  for k, v in mdl.parameter_values().items()}
        phases = [[rng.uniform(0, 2 * np.pi) for _ in range(mdl.m)]
                  for _ in range(mdl.n)]
        x0 = rng.uniform(-x0_scale, x0_scale, mdl.n * mdl.m)
        out.append((params, phases, x0))
    return out


@pytest.fixture(scope="module")
def ring():
    net = large_network(N_RING, graph="ring", seed=0,
                        pinned_agents=N_RING // 10, spacing="even")
    return net, FusedLoop(net)


@pytest.fixture(scope="module")
def runs(ring):
    """The full run and the metrics-only run of the ring, 4 s."""
    _, fused = ring
    kw = dict(horizon=4.0, dt=0.1, t_after=2.0)
    return fused.simulate(**kw), fused.simulate_metrics(**kw)


@pytest.mark.parametrize("seed", [0, 7])
def test_draw_agents_draws_todays_numbers(seed):
    """Every parameter, phase and initial state equals the per-agent
    draws bit for bit (the draws made at once, in the same order)."""
    ref = _agents_one_by_one(25, seed)
    got = draw_agents(25, seed=seed)
    for (params, phases, x0), ag in zip(ref, got):
        assert ag.params == params
        assert np.array_equal(ag.x0, x0)
        assert [[s.terms[0].phase for s in lv] for lv in ag.disturbance] \
            == phases
        assert all(s.terms[0].amplitude == 0.3 and s.terms[0].frequency
                   == 0.5 for lv in ag.disturbance for s in lv)


@pytest.mark.parametrize("N", [3, 57, SPARSE_FROM + 5])
def test_ring_adjacency_is_networkx_ring(N):
    """The ring built without networkx is `ring_graph`'s (same storage:
    dense below `SPARSE_FROM`, the same CSR pattern above)."""
    k = max(1, N // 10)
    net = large_network(N, graph="ring", pinned_agents=k, spacing="even",
                        seed=1)
    ref = Topology.from_graph(ring_graph(N), pinned(N, k, 1,
                                                    spacing="even"))
    A, B = net.topology.A, ref.A
    assert type(A) is type(B)
    if N >= SPARSE_FROM:
        assert np.array_equal(A.indptr, B.indptr)
        assert np.array_equal(A.indices, B.indices)
        A, B = A.data, B.data
    assert np.array_equal(A, B)
    assert np.array_equal(net.topology.h, ref.h)


def _per_agent_loop(fused):
    """Today's `_Group` arrays, agent by agent: the flat parameters
    (`flat_values` of `Network.parameter_values`) and the disturbance
    terms, and today's output positions."""
    from masndo.fast.fused import agent_outputs
    from masndo.protocols.params import flat_values
    net = fused.network
    out = []
    start, k = {}, 0
    for i, ag in enumerate(net.agents):
        start[i] = k
        k += sum(s for _, s in agent_outputs(ag.model.n, ag.model.m,
                                             ag.model.s, fused.protocol_spec))
    for g in fused.groups:
        d = net.definition(g.index[0])
        P = np.array([flat_values(d, net.parameter_values(i,
                                                          fused._params))
                      for i in g.index])
        amp = np.zeros_like(g.d_amp)
        phase = np.zeros_like(g.d_phase)
        freq = np.zeros_like(g.d_freq)
        off = np.zeros_like(g.d_offset)
        for j, i in enumerate(g.index):
            sigs = [s for lv in net.agents[i].disturbance for s in lv]
            for r, sig in enumerate(sigs):
                for q, t in enumerate(sig.terms):
                    amp[r, q, j], freq[r, q, j], phase[r, q, j] = (
                        t.amplitude, t.frequency, t.phase)
                off[r, j] = sig.offset
        rows = len(fused._output_positions()[len(out)])
        pos = np.array([[start[i] + r for i in g.index]
                        for r in range(rows)])
        out.append((P, amp, freq, phase, off, pos))
    return out, k


def _mixed_network(net):
    """`net` with agents that break the shared gains: a vector C, another
    tau with a saturation (another group), an offset disturbance with two
    terms, a nonzero Dhat0."""
    from masndo.blocks import Sinusoid, SumOfSinusoids
    ags = list(net.agents)
    ags[3] = dataclasses.replace(ags[3], C=[np.array([50.0, 60.0]), 10.0])
    ags[7] = dataclasses.replace(ags[7], tau=0.05, u_max=5.0)
    dist = [list(lv) for lv in ags[9].disturbance]
    dist[1][0] = SumOfSinusoids([Sinusoid(0.1, 2.0, 0.3),
                                 Sinusoid(0.2, 1.0)], offset=0.05)
    ags[9] = dataclasses.replace(ags[9], disturbance=dist,
                                 Dhat0=[[0.1, 0.0], [0.0, -0.2]])
    return Network(net.topology, ags, net.leader)


@pytest.mark.parametrize("case", ["ring", "mixed", "params"])
def test_construction_matches_per_agent(ring, case):
    """The loop's flat parameters, disturbance arrays, output positions,
    adjacency and initial state equal today's per-agent construction."""
    net, fused = ring
    if case != "ring":
        params = {"A5_C1": 30.0, "tau1": 0.03} if case == "params" else None
        fused = FusedLoop(_mixed_network(net), params=params)
    ref, ny = _per_agent_loop(fused)
    assert len(fused.groups) == (1 if case == "ring" else 2)
    for g, pos, (P, amp, freq, phase, off, pos_ref) in zip(
            fused.groups, fused._output_positions(), ref):
        assert np.array_equal(g.P, P)
        assert np.array_equal(g.d_amp, amp)
        assert np.array_equal(g.d_freq, freq)
        assert np.array_equal(g.d_phase, phase)
        assert np.array_equal(g.d_offset, off)
        assert np.array_equal(pos, pos_ref)
    assert fused._yr_position == ny
    A = np.asarray(fused.network.topology.A.todense()
                   if hasattr(fused.network.topology.A, "todense")
                   else fused.network.topology.A)
    assert np.array_equal(fused.A.toarray(), A)
    X0 = fused.initial_state()
    for g, o in zip(fused.groups, fused._offsets):
        plant = np.stack([fused.network.agents[i].x0 for i in g.index]).T
        assert np.array_equal(X0[o:o + plant.size], plant.reshape(-1))


def test_shared_scalar_gains_are_copies(ring):
    """Agents given one scalar gain get equal, separate matrices."""
    net, _ = ring
    a, b = net.agents[0], net.agents[1]
    assert np.array_equal(a.C[0], 100.0 * np.eye(2))
    assert a.C[0] is not b.C[0] and a.C[0].flags.writeable


def test_metrics_only_equals_full_run(ring, runs):
    """`simulate_metrics` gives the metrics of the full run read by label
    (`compute_metrics`) to 1e-12, and its end state is the full run's."""
    _, fused = ring
    full, light = runs
    assert isinstance(full, FusedResult) and isinstance(light,
                                                        MetricsResult)
    by_label = SimulationResult.metrics.func(full)
    assert set(light.metrics) == set(by_label)
    for key, ref in by_label.items():
        for got in (light.metrics[key], full.metrics[key]):
            if ref is None:
                assert got is None
            else:
                assert got == pytest.approx(ref, rel=1e-12, abs=0)
    assert np.array_equal(light.x_end, full.response.states[:, -1])
    assert light.settings["rhs_evaluations"] == \
        full.settings["rhs_evaluations"]
    assert light.settings["steps"] == full.settings["steps"]


@pytest.mark.parametrize("settles", ["at_t", "never", "from_start"])
def test_output_accumulators_are_compute_metrics(settles):
    """`accumulate` (by index, padded rows, in chunks of output times)
    reduced by `metrics_from_accumulators` equals `compute_metrics`
    (agent by agent) on synthetic outputs whose tracking error settles at
    a known time, never, or from the start."""
    from masndo.fast.batch import metrics_from_accumulators
    from masndo.loop.metrics import accumulate, accumulators, compute_metrics
    rng = np.random.default_rng(3)
    t = np.linspace(0.0, 2.0, 41)
    # agent 0: n = 2 (e, z1, u of 2 components, D1 D2, Dhat1 Dhat2);
    # agent 1: n = 1 with one component fewer (padded with -1)
    layout = {0: {"e": 2, "z1": 2, "u": 2, "D1": 2, "D2": 2, "Dhat1": 2,
                  "Dhat2": 2},
              1: {"e": 1, "z1": 1, "u": 1, "D1": 1, "Dhat1": 1}}
    where, k = {}, 0
    for a, sig in layout.items():
        for base, size in sig.items():
            where[a, base] = list(range(k, k + size))
            k += size
    Y = rng.normal(size=(k, t.size))
    e_rows = where[0, "e"] + where[1, "e"]
    Y[e_rows] = rng.uniform(-0.009, 0.009, (len(e_rows), t.size))  # in
    if settles == "at_t":
        Y[where[1, "e"][0], 17] = 0.5          # the band but at t[17]
    elif settles == "never":
        Y[where[0, "e"][1], -1] = -0.2
    rows = {}
    for key, bases in (("e", ["e"]), ("z1", ["z1"]), ("u", ["u"]),
                       ("D", ["D1", "D2"]), ("Dhat", ["Dhat1", "Dhat2"])):
        per = [sum((where.get((a, b), []) for b in bases), [])
               for a in layout]
        width = max(map(len, per))
        rows[key] = np.array([r + [-1] * (width - len(r)) for r in per])
    agents = [("a0", 2), ("a1", 1)]

    def signals(agent, base):
        return Y[where[int(agent[1]), base]]
    ref = compute_metrics(t, signals, agents, t_after=0.5)
    acc = accumulators(2)
    for ks in np.array_split(np.arange(t.size), 3):     # 3 segments
        accumulate(Y[:, ks], rows, ks, t[ks] >= 0.5, acc)
    got = metrics_from_accumulators(acc, np.zeros(2, int), 1, t, 0.5)[0]
    assert ref["settling_time_1pct"] == {"at_t": t[18], "never": None,
                                         "from_start": 0.0}[settles]
    assert got.keys() == ref.keys()
    for key, v in ref.items():
        assert got[key] == (v if v is None else pytest.approx(v, rel=1e-14))


def test_metrics_only_fallback_paths(ring):
    """The numpy backend (scipy's RK45 on the numpy right-hand side,
    chunked metrics of the stored states) gives the compiled run's
    metrics: the same Dormand-Prince steps, equal to rounding (measured
    2e-15)."""
    net, fused = ring
    kw = dict(horizon=1.0, dt=0.1, t_after=0.5)
    ref = fused.simulate_metrics(**kw).metrics
    got = FusedLoop(net, backend="numpy").simulate_metrics(**kw).metrics
    assert got["settling_time_1pct"] == ref["settling_time_1pct"]
    for key in ("tracking_error_max_after", "consensus_error_max_after",
                "u_max_after", "ndo_error_rms_after"):
        assert got[key] == pytest.approx(ref[key], rel=1e-10, abs=0)


def test_metrics_only_refuses_t_after_beyond_horizon(ring):
    from masndo.errors import SettingsError
    _, fused = ring
    with pytest.raises(SettingsError, match="t_after"):
        fused.simulate_metrics(horizon=1.0, dt=0.1, t_after=2.0)


def _peak_growth(horizon, dt):
    """In a forked process: the growth of the peak RSS (bytes) over one
    metrics-only run of a 100-agent ring, and its state count."""
    net = large_network(100, graph="ring", seed=0, pinned_agents=10,
                        spacing="even")
    fused = FusedLoop(net)
    fused.simulate_metrics(horizon=0.2, dt=0.1, t_after=0.1)  # warm
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    fused.simulate_metrics(horizon=horizon, dt=dt, t_after=1.0)
    after = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return (after - before) * 1024, fused.nstates


def test_metrics_only_memory_does_not_grow_with_horizon(ring):
    """20,001 output times: stored states would be nstates x 20,001
    doubles (16 MB here, outputs 2.4 times that); the metrics-only run's
    peak grows by less than an eighth of the states alone (a fresh
    process's ``ru_maxrss``, so an earlier peak cannot hide it)."""
    ctx = multiprocessing.get_context("fork")
    with cf.ProcessPoolExecutor(max_workers=1, mp_context=ctx) as pool:
        growth, n = pool.submit(_peak_growth, 20.0, 1e-3).result()
    stored = n * 20001 * 8
    assert growth < stored / 8, (growth, stored)
