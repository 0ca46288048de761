"""The fused fast path (masndo.fast.fused.FusedLoop) against the interconnect.

Oracle: the interconnect built from the same network (python-control's
evaluation of the blocks).  The right-hand sides and outputs agree to
rounding at random points; whole runs agree to a scaled error below 5 at
rtol 1e-8 (``e = |y_f - y_i| / (atol + rtol |y_i|)``, RMS over signals,
max over time).
"""

import numpy as np
import pytest

import masndo
from masndo.errors import DimensionError, SettingsError
from masndo.fast.fused import FusedLoop

from helpers import ring_network

RTOL, ATOL = 1e-8, 1e-10


def _ring(model, N=4):
    return ring_network(model, N=N, seed=1, disturbance=True)


CASES = {
    "paper/corrected": lambda sc: sc.network,
    "paper/paper": lambda sc: sc.with_options(protocol="paper").network,
    "paper/no-ndo": lambda sc: sc.with_options(use_ndo=False).network,
    "arm (n=3)": lambda sc: _ring("arm"),
    "flexible_joint (n=4)": lambda sc: _ring("flexible_joint"),
    "overactuated (s>m)": lambda sc: _ring("overactuated"),
}


@pytest.mark.parametrize("backend", ["numpy", "numba"])
@pytest.mark.parametrize("case", sorted(CASES))
def test_same_equations_at_random_points(paper_scenario, case, backend):
    net = CASES[case](paper_scenario)
    fused = FusedLoop(net, backend=backend)
    with net.closed_loop() as loop:
        sysm = loop.system
        perm = [fused.state_labels.index(s) for s in sysm.state_labels]
        assert sorted(perm) == list(range(fused.nstates))
        assert fused.output_labels() == list(sysm.output_labels)
        np.testing.assert_allclose(fused.initial_state()[perm],
                                   loop.initial_state(), rtol=1e-12,
                                   atol=1e-12)
        rng = np.random.default_rng(2)
        for _ in range(4):
            X = rng.normal(scale=0.3, size=sysm.nstates)
            t = rng.uniform(0.0, 10.0)
            _same_at(fused, sysm, perm, t, X)


def _same_at(fused, sysm, perm, t, X, outputs=True, out_atol=None):
    """The fused right-hand side (and outputs) equal the interconnect's at
    ``(t, X)``, X in the interconnect's layout, `perm` mapping it to the
    fused one; to 1e-10 relative."""
    Xf = np.empty_like(X)
    Xf[perm] = X
    U = np.zeros(sysm.ninputs)
    want = sysm.dynamics(t, X, U)
    np.testing.assert_allclose(fused.rhs(t, Xf)[perm], want, rtol=1e-10,
                               atol=1e-12 * np.abs(want).max())
    if outputs:
        want = sysm.output(t, X, U)
        np.testing.assert_allclose(
            fused.outputs(t, Xf), want, rtol=1e-10,
            atol=1e-12 * np.abs(want).max() if out_atol is None else
            out_atol)


def _scaled(a, b):
    e = np.abs(a - b) / (ATOL + RTOL * np.abs(b))
    return np.sqrt(np.mean(e ** 2, axis=0)).max()


@pytest.mark.slow
@pytest.mark.parametrize("case, horizon", [
    ("paper/corrected", 20.0), ("arm (n=3)", 5.0),
    ("flexible_joint (n=4)", 5.0)])
def test_runs_agree_with_the_interconnect(paper_scenario, case, horizon):
    net = CASES[case](paper_scenario)
    kw = dict(horizon=horizon, dt=0.01, rtol=RTOL, atol=ATOL,
              t_after=min(3.0, horizon / 2))
    fused = FusedLoop(net).simulate(**kw)
    plain = masndo.simulate(net, **kw)
    assert fused.labels == plain.labels
    err = _scaled(fused.response.outputs, plain.response.outputs)
    print(f"{case}: scaled error {err:.3g}; metrics fused "
          f"{fused.metrics['tracking_error_max_after']:.6g}, interconnect "
          f"{plain.metrics['tracking_error_max_after']:.6g}")
    assert err < 5


def test_swapped_plants_are_refused(paper_scenario, tmp_path):
    net = paper_scenario.network.with_plants({"A2": "plant.fmu"})
    with pytest.raises(SettingsError, match="agent A2 has a swapped plant.*"
                       "engine='interconnect'"):
        FusedLoop(net)


# ------------------------------------------------ large networks, engines

def test_interconnect_memory_estimate(paper_scenario):
    """The estimate matches the maps python-control builds (within 5 %)."""
    for net in (paper_scenario.network, _ring("arm", N=6),
                paper_scenario.with_options(protocol="paper").network):
        with net.closed_loop() as loop:
            s = loop.system
            actual = 8 * (s.connect_map.size + s.input_map.size +
                          s.output_map.size)
        assert net.interconnect_bytes() == pytest.approx(actual, rel=0.05)


def test_too_large_an_interconnect_is_refused_before_building(monkeypatch):
    from masndo.loop.closed_loop import check_interconnect_memory
    net = _ring("paper", N=300)
    need = net.interconnect_bytes()
    with pytest.raises(MemoryError, match="300 agents.*fused path"):
        check_interconnect_memory(net, available=need / 2)
    check_interconnect_memory(net, available=need * 2)      # fits: fine
    big = _ring("paper", N=3000)               # ~310 GB of dense maps

    def built(self, *args, **kw):
        raise AssertionError("the blocks were built before the refusal")
    monkeypatch.setattr(type(big), "blocks", built)   # refused, nothing built
    with pytest.raises(MemoryError, match="3000 agents.*GB"):
        big.closed_loop()


def test_engines_from_a_scenario(paper_scenario, tmp_path):
    import json
    import subprocess
    import sys
    sc = paper_scenario
    short = dict(horizon=1.0, t_after=0.5)
    fused = sc.run(engine="fused", **short)
    plain = sc.run(engine="interconnect", **short)
    auto = sc.run(**short)                     # 4 agents: the interconnect
    assert fused.settings["engine"] == "fused"
    assert auto.settings["engine"] == "interconnect"
    np.testing.assert_allclose(fused.response.outputs,
                               plain.response.outputs, rtol=1e-5, atol=1e-7)
    with pytest.raises(masndo.errors.ScenarioError, match="`engine`"):
        sc.run(engine="fast")
    r = subprocess.run([sys.executable, "-m", "masndo", "simulate", "paper",
                        "--engine", "fused", "--out", str(tmp_path / "o"),
                        "--quiet"], capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, r.stderr
    assert "fused engine" in r.stdout
    m = json.loads((tmp_path / "o" / "metrics.json").read_text())
    assert m["settings"]["engine"] == "fused"
    assert m["tracking_error_max_after"] == pytest.approx(0.00383, rel=0.01)


# ------------------------------------------------ generators

@pytest.mark.parametrize("graph", ["ring", "grid", "geometric"])
def test_generated_networks_are_valid_and_fused(graph):
    """Generated graphs pass the graph checks (symmetric, every agent
    reached from a pinned one), agents differ in their parameters, and the
    fused loop equals the interconnect on them at a random point."""
    from masndo.fast.generators import large_network
    net = large_network(12, graph=graph, pinned_agents=2, seed=3)
    top = net.topology
    assert top.N == 12 and np.count_nonzero(top.h) == 2
    np.testing.assert_array_equal(top.A, top.A.T)
    c = {a.params["c"] for a in net.agents} if "c" in net.agents[0].params \
        else {tuple(sorted(a.params.items())) for a in net.agents}
    assert len(c) == 12                          # heterogeneous
    again = large_network(12, graph=graph, pinned_agents=2, seed=3)
    np.testing.assert_array_equal(again.topology.A, top.A)   # same seed
    fused = FusedLoop(net)
    with net.closed_loop() as loop:
        sysm = loop.system
        perm = [fused.state_labels.index(s) for s in sysm.state_labels]
        X = np.random.default_rng(0).normal(scale=0.3, size=sysm.nstates)
        _same_at(fused, sysm, perm, 0.7, X, outputs=False)


def test_generator_errors():
    from masndo.errors import GraphError
    from masndo.fast.generators import large_network, pinned, random_geometric_graph
    with pytest.raises(GraphError, match="`graph` must be"):
        large_network(10, graph="star")
    with pytest.raises(GraphError, match="`k` pinned agents"):
        pinned(5, 6)
    with pytest.raises(GraphError, match="larger `radius`"):
        random_geometric_graph(50, radius=0.01, max_tries=3)


# ------------------------------------------------ batches

def test_batch_metrics_are_the_separate_runs(paper_scenario):
    """Three Monte Carlo draws simulated as one fused system (compiled)
    give each run's metrics as simulating it alone (numpy backend, metrics
    computed there from the full outputs by masndo.loop.metrics), to the
    solver's tolerance."""
    from masndo.fast.batch import monte_carlo, simulate_batch
    nets, draws = monte_carlo(paper_scenario, 3, seed=1, gain=0.1)
    kw = dict(horizon=4.0, dt=0.01, rtol=1e-9, atol=1e-11, t_after=2.0)
    batch = simulate_batch(nets, draws=draws, **kw)
    assert len(batch) == 3 and batch.draws[2]["run"] == 2
    for r, net in enumerate(nets):
        alone = FusedLoop(net, backend="numpy").simulate(**kw).metrics
        for key in ("tracking_error_max_after", "consensus_error_max_after",
                    "u_max_after", "ndo_error_rms_after"):
            assert batch.metrics[r][key] == pytest.approx(alone[key],
                                                          rel=1e-6), key
        assert batch.metrics[r]["settling_time_1pct"] == pytest.approx(
            alone["settling_time_1pct"], abs=0.011)
    # the draws differ, and the same seed draws the same runs
    assert len(set(batch.column("tracking_error_max_after"))) == 3
    again, _ = monte_carlo(paper_scenario, 3, seed=1, gain=0.1)
    np.testing.assert_array_equal(again[2].agents[1].x0, nets[2].agents[1].x0)


def test_batch_refuses_different_leaders_and_protocols(paper_scenario):
    from masndo.fast.batch import simulate_batch
    a = paper_scenario.network
    b = paper_scenario.with_options(protocol="paper").network
    with pytest.raises(SettingsError, match="same protocol"):
        simulate_batch([a, b], horizon=1.0)
    c = _ring("paper", N=4)
    with pytest.raises(SettingsError, match="same leader"):
        simulate_batch([a, c], horizon=1.0)
    with pytest.raises(SettingsError, match="`networks` is empty"):
        simulate_batch([], horizon=1.0)


def test_cli_bench_runs_and_refuses_bad_input(tmp_path):
    import json
    import subprocess
    import sys
    record = tmp_path / "new" / "bench.json"      # its folder is created
    r = subprocess.run([sys.executable, "-m", "masndo", "bench", "--sizes",
                        "10,30", "--runs", "2", "--horizon", "3.5",
                        "--record", str(record)],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    for part in ("interconnect, python-control sweeps",
                 "fused (compiled) vs plain", "numpy + scipy solve_ivp",
                 "growth exponent", "2 runs as one fused batch"):
        assert part in r.stdout, part
    # the record holds what the table printed, and the command that ran
    data = json.loads(record.read_text())
    assert data["command"] == ("masndo bench --sizes 10,30 --runs 2 "
                               "--horizon 3.5")
    assert data["settings"] == {"sizes": [10, 30], "runs": 2,
                                "horizon": 3.5}
    assert data["machine"]["cpus"] >= 1
    rows = {int(line.split()[0]): line.split() for line in
            r.stdout.splitlines() if line.split()[:1] in (["10"], ["30"])}
    for n, ring in data["results"]["rings"].items():
        assert int(rows[int(n)][3]) == ring["evals"]
        assert float(rows[int(n)][1]) == round(ring["simulate"], 2)
    r = subprocess.run([sys.executable, "-m", "masndo", "bench", "--sizes",
                        "ten"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "--sizes 'ten'" in r.stderr


# ------------------------------------------------ after review

def test_auto_engine_fuses_large_networks():
    from masndo.fast.generators import large_network
    from masndo.io.scenario import FUSED_FROM_AGENTS, Scenario
    net = large_network(FUSED_FROM_AGENTS, seed=2, pinned_agents=20,
                        spacing="even")
    sc = Scenario(name="big", network=net, simulation=dict(
        horizon=0.5, dt=0.05, method="RK45", rtol=1e-6, atol=1e-8,
        t_after=0.2))
    assert sc.run().settings["engine"] == "fused"


def test_sparse_and_mixed_model_networks_are_fused_exactly():
    """A sparse topology, agents of two models (n = 3 and n = 4), uneven
    weights and two pinning weights: the fused right-hand side is the
    interconnect's."""
    import scipy.sparse as sps
    a = _ring("arm", N=3)
    b = _ring("flexible_joint", N=3)
    N = 6
    A = np.zeros((N, N))
    for i in range(N):
        A[i, (i + 1) % N] = A[(i + 1) % N, i] = 0.5 + 0.25 * i
    net = masndo.Network(sps.csr_array(A), list(a.agents) + list(b.agents),
                         a.leader, pinning=[1.0, 0, 0, 0.5, 0, 0])
    assert net.topology.sparse
    with net.closed_loop() as loop:
        sysm = loop.system
        X = np.random.default_rng(5).normal(scale=0.3, size=sysm.nstates)
        for backend in ("numpy", "numba"):
            fused = FusedLoop(net, backend=backend)
            assert len(fused.groups) == 2
            perm = [fused.state_labels.index(s) for s in sysm.state_labels]
            _same_at(fused, sysm, perm, 1.3, X, out_atol=1e-12)


def test_fused_simulate_refuses_bad_settings(paper_scenario):
    fused = FusedLoop(paper_scenario.network)
    with pytest.raises(SettingsError, match="must divide `horizon`"):
        fused.simulate(horizon=1.0, dt=0.3)
    with pytest.raises(SettingsError, match="`method` must be one of"):
        fused.simulate(horizon=1.0, method="Euler")
    with pytest.raises(DimensionError, match="fused layout"):
        fused.simulate(horizon=1.0, X0=np.zeros(3))


def test_design_check_on_a_sparse_graph():
    import networkx as nx
    from masndo.analysis.design import check_design
    from masndo.fast.generators import large_network
    from masndo.loop.graph import SPARSE_FROM
    net = large_network(SPARSE_FROM, seed=0, pinned_agents=100,
                        spacing="even")
    assert net.topology.sparse
    rep = check_design(net, samples=0)
    L = nx.laplacian_matrix(nx.cycle_graph(SPARSE_FROM)).toarray() + \
        np.diag(net.topology.h)
    assert rep.lambda_max_delta == pytest.approx(
        1.0 / np.linalg.eigvalsh(L).min(), rel=1e-8)


def test_generator_gain_count_is_checked():
    from masndo.errors import GraphError
    from masndo.fast.generators import draw_agents
    with pytest.raises(GraphError, match="`C` must give one gain or n = 3"):
        draw_agents(2, model="arm", C=[1.0, 2.0])
