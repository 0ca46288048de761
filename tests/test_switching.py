"""Switching topologies in every engine (issue 16, part B).

The schedule: the paper's four agents and three graphs, none of which
reaches every agent from the leader on its own (each leaves a pair of
agents that talk only to each other), repeating with a period of 0.15 s;
the union over every window of one period reaches all.  The references
are independent of the switching code under test: the fixed-graph
networks of each graph (their own blocks and fused code, which know
nothing of schedules), chained segment by segment in the test with the
state carried over, at tighter tolerances.
"""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import masndo
from masndo.errors import FMUError, SettingsError
from masndo.fast.fused import FusedLoop
from masndo.loop.graph import Topology
from masndo.loop.schedule import Schedule

from helpers import SWITCH_GRAPHS, SWITCH_PINNING

#: the switch instants within a period and the period (s)
TIMES, PERIOD = [0.0, 0.05, 0.1], 0.15
#: the solver tolerances of the runs compared with each other
RTOL, ATOL = 1e-8, 1e-10


#: each graph leaves a pair of agents unreached (A3-A4, A1-A4, A2-A4)
GRAPHS, PINNING = SWITCH_GRAPHS, SWITCH_PINNING


def _index(t):
    """The graph at t, written out: ``floor((t mod P) / 0.05)``."""
    tau = t - PERIOD * np.floor(t / PERIOD + 1e-9)
    return min(2, int(np.floor(tau / 0.05 + 1e-9)))


@pytest.fixture(scope="module")
def paper():
    return masndo.load_scenario("paper").network


def _schedule(names, period=PERIOD):
    times = [t * period / PERIOD for t in TIMES]
    return Schedule.from_graphs(times, GRAPHS, pinning=PINNING, names=names,
                                period=period, window=period)


@pytest.fixture(scope="module")
def network(paper):
    return masndo.Network(_schedule(paper.names), paper.agents,
                          paper.leader)


@pytest.fixture(scope="module")
def fixed(paper):
    """The fixed-graph network of each scheduled graph.  `Network` refuses
    a graph that does not reach every agent, so each is built on the
    paper's graph and given the scheduled graph's unchecked Topology."""
    out = []
    for A, h in zip(GRAPHS, PINNING):
        net = masndo.Network(paper.topology, paper.agents, paper.leader)
        net.topology = Topology.from_graph(A, h, paper.names,
                                           reachable=False)
        out.append(net)
    return out


@pytest.fixture(scope="module")
def interconnect(network):
    """The interconnect over 0.5 s (ten switches)."""
    return masndo.simulate(network, horizon=0.5, dt=0.01, rtol=RTOL,
                           atol=ATOL)


def _states(result, labels):
    idx = {lab: k for k, lab in enumerate(result.response.state_labels)}
    return result.response.states[[idx[lab] for lab in labels]]


def test_each_graph_alone_leaves_agents_unreached(network):
    sched = network.schedule
    assert all(g.unreached() for g in sched.graphs)
    assert not sched.union.unreached()
    assert [sched.index_at(t) for t in (0.0, 0.05, 0.1, 0.15, 0.2)] == \
        [0, 1, 2, 0, 1]


def test_fast_switching_tracks_within_one_percent(network):
    """Tracks within 1 % of max |y_r| = 1 after 5 s (fused path)."""
    r = FusedLoop(network).simulate(horizon=6.0, dt=0.01)
    late = r.time >= 5.0
    e = max(np.abs(r.agent_signal(a, "e")[:, late]).max()
            for a in network.names)
    assert e <= 0.01
    assert r.settings["switches"] == pytest.approx(
        network.schedule.switch_times(0.0, 6.0).tolist())


@pytest.mark.slow
def test_interconnect_tracks_as_the_fused_path(network):
    """The 6 s run on the interconnect (120 segments): it tracks within 1 %
    after 5 s and its states agree with the fused path's within 10 (atol
    + rtol |x|) at the default tolerances (rtol 1e-6, atol 1e-8)."""
    ic = masndo.simulate(network, horizon=6.0, dt=0.01)
    fused = FusedLoop(network)
    r = fused.simulate(horizon=6.0, dt=0.01)
    X = _states(ic, fused.state_labels)
    assert np.all(np.abs(r.response.states - X) <=
                  10 * (1e-8 + 1e-6 * np.abs(X)))
    late = ic.time >= 5.0
    assert max(np.abs(ic.agent_signal(a, "e")[:, late]).max()
               for a in network.names) <= 0.01


def test_slow_switching_does_not_track(paper):
    """The same graphs held 0.5 s each: a pair that talks only to itself
    drifts away (the corrected protocol's feed-forward of the neighbours'
    velocities leaves its common mode unstabilised), so the 1 % check
    above can fail."""
    net = masndo.Network(_schedule(paper.names, period=1.5), paper.agents,
                         paper.leader)
    r = FusedLoop(net).simulate(horizon=6.0, dt=0.01)
    late = r.time >= 5.0
    assert max(np.abs(r.agent_signal(a, "e")[:, late]).max()
               for a in net.names) > 0.1


@pytest.mark.parametrize("backend", ["numba", "numpy"])
def test_interconnect_and_fused_agree(network, interconnect, backend):
    """States and outputs agree to the solver's tolerance: |difference|
    <= 10 (atol + rtol |value|) at every output time (rtol = 1e-8, atol =
    1e-10, the same RK45 on both paths)."""
    fused = FusedLoop(network, backend=backend)
    r = fused.simulate(horizon=0.5, dt=0.01, rtol=RTOL, atol=ATOL)
    Xi = _states(interconnect, fused.state_labels)
    assert np.all(np.abs(r.response.states - Xi) <=
                  10 * (ATOL + RTOL * np.abs(Xi)))
    Yi = interconnect.response.outputs
    assert r.labels == interconnect.labels
    scale = np.abs(Yi).max(axis=1, keepdims=True)
    assert np.all(np.abs(r.response.outputs - Yi) <=
                  10 * (ATOL + RTOL * scale))
    assert r.settings["switches"] == interconnect.settings["switches"]


def _chained_oracle(fixed, horizon, timepts):
    """The fixed-graph fused loops (numpy) chained in the test: each
    segment [k 0.05, (k + 1) 0.05] integrated by solve_ivp (rtol 1e-11) on
    its graph's own right-hand side, the state carried over."""
    loops = [FusedLoop(net, backend="numpy") for net in fixed]
    labels = loops[0].state_labels
    assert all(lp.state_labels == labels for lp in loops)
    x = loops[0].initial_state()
    cuts = np.round(np.arange(0.0, horizon + 1e-9, 0.05), 12)
    out = np.empty((x.size, len(timepts)))
    for ta, tb in zip(cuts[:-1], cuts[1:]):
        lp = loops[_index(ta)]
        inside = (timepts >= ta - 1e-12) & (timepts < tb - 1e-12)
        sol = solve_ivp(lp.rhs, (ta, tb), x, rtol=1e-11, atol=1e-13,
                        dense_output=True)
        out[:, inside] = sol.sol(timepts[inside])
        x = sol.y[:, -1]
    out[:, -1] = x
    return labels, out


def test_against_chained_fixed_graphs(fixed, interconnect, network):
    """The interconnect and the fused path against the independent
    reference: |difference| <= 10 rtol max |x| of each state (rtol = 1e-8;
    measured: 4e-9)."""
    t = interconnect.time
    labels, ref = _chained_oracle(fixed, 0.5, t)
    scale = np.abs(ref).max(axis=1, keepdims=True) + 1e-3
    Xi = _states(interconnect, labels)
    assert np.all(np.abs(Xi - ref) <= 10 * RTOL * scale)
    r = FusedLoop(network).simulate(horizon=0.5, dt=0.01, rtol=RTOL,
                                    atol=ATOL)
    assert np.all(np.abs(_states(r, labels) - ref) <= 10 * RTOL * scale)
    # and the reference sees the switches: one fixed graph alone differs
    lp = FusedLoop(fixed[0], backend="numpy")
    alone = solve_ivp(lp.rhs, (0.0, 0.5), lp.initial_state(), rtol=1e-8,
                      atol=1e-10, t_eval=t).y
    assert np.abs(alone - ref).max() > 1e-2 * scale.max()


def _cut_run(net, engine, horizon):
    if engine == "interconnect":
        return masndo.simulate(net, horizon=horizon, dt=0.01, rtol=RTOL,
                               atol=ATOL)
    return FusedLoop(net, backend=engine).simulate(
        horizon=horizon, dt=0.01, rtol=RTOL, atol=ATOL)


@pytest.mark.parametrize("engine", ["interconnect", "numba", "numpy"])
def test_no_step_crosses_a_switch(network, interconnect, engine):
    """The state at the switch instant 0.1 s of a run to 0.2 s is, bit for
    bit, that of a run stopped exactly there: every run integrates up to
    the switch and restarts from it.  The outputs there are the new
    graph's in both (right-continuous: the longer run's are its next
    segment's first point)."""
    longer = interconnect if engine == "interconnect" else \
        _cut_run(network, engine, 0.2)
    stopped = _cut_run(network, engine, 0.1)
    k = int(np.flatnonzero(np.isclose(longer.time, 0.1))[0])
    assert np.array_equal(longer.response.states[:, k],
                          stopped.response.states[:, -1])
    y = longer.response.outputs[:, k]
    assert np.allclose(stopped.response.outputs[:, -1], y, rtol=1e-12,
                       atol=1e-12)


def test_hybrid_engine_switches(network, interconnect):
    """The hybrid driver with the switches as time events: the same run
    as the interconnect's (rtol 1e-8), the active graph unpinned after."""
    from masndo.loop.hybrid import hybrid_response
    loop = interconnect.loop
    resp = hybrid_response(loop.system, interconnect.time, 0.0,
                           loop.initial_state(), rtol=RTOL, atol=ATOL,
                           switching=network.active_graph)
    X = interconnect.response.states
    assert np.all(np.abs(resp.states - X) <= 10 * (ATOL + RTOL * np.abs(X)))
    Y = interconnect.response.outputs
    scale = np.abs(Y).max(axis=1, keepdims=True)
    assert np.all(np.abs(resp.outputs - Y) <= 10 * (ATOL + RTOL * scale))
    assert network.active_graph.pinned is None


@pytest.mark.parametrize("h, K", [(0.01, 30), (0.03, 10)])
def test_sampled_loop_equals_chained_fixed_sampled_loops(network, fixed, h,
                                                         K):
    """The switching sampled loop against the fixed graphs' sampled loops
    stepped in the test, sample k by the graph active at t_k: h = 0.01 s
    (the switches at samples) and h = 0.03 s (most inside a sample: the
    new graph from the next sample on)."""
    loop = network.sampled_loop(h)
    r = masndo.simulate(loop, horizon=K * h, dt=h)
    loops = [net.sampled_loop(h) for net in fixed]
    assert all(lp.system.state_labels == loop.system.state_labels
               for lp in loops)
    x = loops[0].initial_state()
    u = np.zeros(loop.system.ninputs)
    ref = [x]
    for k in range(K):
        t = k * h
        x = np.asarray(loops[_index(t)].system.dynamics(t, x, u), float)
        ref.append(x)
    ref = np.array(ref).T
    X = r.response.states
    assert np.all(np.abs(X - ref) <= 1e-10 * (1 + np.abs(ref)))
    assert r.settings["switches"] == pytest.approx(
        network.schedule.switch_times(0.0, K * h).tolist())


def test_linearize_along_uses_the_graph_at_each_time(interconnect, fixed):
    """At t in segment s, linearize_along gives linearize_at of the fixed
    network of graph s (same states, inputs and outputs)."""
    from masndo.analysis.linearize import linearize_along, linearize_at
    times = [0.07, 0.12, 0.31]
    lin = linearize_along(interconnect.loop, interconnect, timepts=times)
    for k, t in enumerate(times):
        s = _index(t)
        loop = fixed[s].closed_loop()
        ref = linearize_at(loop.system, t, lin.states[k], lin.inputs[k])
        for M, R in zip((lin.A[k], lin.B[k], lin.C[k], lin.D[k]),
                        (ref.A, ref.B, ref.C, ref.D)):
            assert np.allclose(M, R, rtol=1e-10, atol=1e-10)
        other = fixed[(s + 1) % 3].closed_loop()
        wrong = linearize_at(other.system, t, lin.states[k], lin.inputs[k])
        assert not np.allclose(lin.A[k], wrong.A, rtol=1e-6, atol=1e-6)


def test_batch_of_switching_networks(network):
    """A batch of two copies of the switching network gives each run's
    metrics of the network alone (the same steps: the RMS norm of two
    equal halves is that of one); a batch mixing fixed and switching
    graphs is refused."""
    from masndo.fast.batch import simulate_batch
    alone = FusedLoop(network).simulate(horizon=1.0, dt=0.01, t_after=0.5)
    batch = simulate_batch([network, network], horizon=1.0, dt=0.01,
                           t_after=0.5, per_run_tolerance=False)
    ref = alone.metrics["tracking_error_max_after"]
    for m in batch.metrics:
        assert m["tracking_error_max_after"] == pytest.approx(ref,
                                                              rel=1e-9)
    assert batch.settings["switches"] == alone.settings["switches"]
    paper = masndo.load_scenario("paper").network
    with pytest.raises(SettingsError, match="switches every run"):
        simulate_batch([network, paper], horizon=1.0)


def test_fmu_export_of_a_switching_network_refused(network, tmp_path):
    from masndo.fmu import export_controller_fmu, export_network_fmu
    with pytest.raises(FMUError, match="graph switches") as err:
        export_network_fmu(network, tmp_path / "net.fmu")
    assert "fixed graph" in str(err.value)
    with pytest.raises(FMUError, match="graph switches"):
        export_controller_fmu(network, "A2", tmp_path / "ctl.fmu")
    assert not list(tmp_path.iterdir())


SCENARIO = """
name = "switching"
[graph]
names = ["A1", "A2"]
pinning = [1, 0]
period = 1.0
[[graph.schedule]]
start = 0.0
adjacency = [[0, 1], [1, 0]]
[[graph.schedule]]
start = 0.5
adjacency = [[0, 1], [1, 0]]
pinning = [0, 1]
[leader]
components = [[{ amplitude = 1.0, frequency = 0.5 }],
              [{ amplitude = 1.0, frequency = 0.5, basis = "cos" }]]
[simulation]
horizon = 1.0
t_after = 0.5
[defaults]
model = "paper"
C = [100.0, 10.0]
[[agents]]
name = "A1"
x0 = [0.4, 0.0, 0.3, 0.0]
[[agents]]
name = "A2"
x0 = [0.3, 0.2, 0.0, 0.0]
"""


@pytest.mark.parametrize("what", [["--network"], ["--controller"]])
def test_cli_export_of_a_switching_scenario_exits_2(tmp_path, capsys, what):
    from masndo.cli import main
    path = tmp_path / "switching.toml"
    path.write_text(SCENARIO)
    out = tmp_path / "x.fmu"
    argv = ["export-fmu", *what, str(path), "--out", str(out)]
    if what == ["--controller"]:
        argv += ["--agent", "A1"]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("masndo: error: cannot export the ")
    assert "graph switches" in err and "Traceback" not in err
    assert not out.exists()


def test_one_cut_rule_for_every_engine(network):
    """`masndo.loop.schedule.next_switch` / `switch_cuts`, the rule the
    interconnect's pieces (`switch_segments`), the fused path and the
    hybrid engine share, against the switch instants written out
    (k * 0.05): a switch within rounding of the current time is passed,
    one within rounding of the end is the end, none left is inf;
    `switch_segments`' pieces are those cuts, each with the graph written
    out (`_index`); `switch_settings` lists the instants inside the run
    (the hybrid engine calls `next_switch` itself:
    test_hybrid_engine_switches checks its runs)."""
    from masndo.loop.schedule import (next_switch, switch_cuts,
                                      switch_settings, switch_tolerance)
    from masndo.loop.simulate import switch_segments
    sch = network.schedule
    eps = np.finfo(float).eps
    assert next_switch(sch, 0.0, 0.0, 0.3) == sch.switch_times(0, 1)[0]
    assert next_switch(sch, 0.05 - 4 * eps, 0.0, 0.3) == \
        sch.switch_times(0.06, 1)[0]                          # passed
    assert next_switch(sch, 0.2, 0.0, 0.25 + 4 * eps) == 0.25 + 4 * eps
    assert next_switch(sch, 0.26, 0.0, 0.28) == np.inf
    assert switch_tolerance(0.0, 0.3) == 64 * eps
    want = [0.0] + [k * 0.05 for k in range(1, 6)] + [0.3]
    cuts = switch_cuts(sch, 0.0, 0.3 - 8 * eps)
    assert np.allclose(cuts[:-1], want[:-1], rtol=0, atol=1e-15)
    assert len(cuts) == 7 and cuts[-1] == 0.3 - 8 * eps   # no sliver
    timepts = np.linspace(0.0, 0.3, 31)
    pieces = switch_segments(sch, timepts)
    assert [p[0] for p in pieces] + [pieces[-1][1]] == \
        switch_cuts(sch, 0.0, 0.3)
    assert [p[2] for p in pieces] == [_index(p[0]) for p in pieces]
    assert switch_settings(sch, timepts)["switches"] == \
        sch.switch_times(0.0, 0.3).tolist()
    assert switch_settings(None, timepts) == {}
