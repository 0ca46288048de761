"""Switching topologies (`masndo.loop.schedule.Schedule`): the graph active
at a time, the switch instants and segments against a brute-force
implementation written here, the union, the window reachability rule
against an oracle that samples the window, every refusal on its message
(the item and the rule), the scenario keys and the design check of a
schedule."""

import copy

import numpy as np
import pytest

import masndo
from masndo.analysis.design import check_design
from masndo.errors import GraphError, ScenarioError, SettingsError
from masndo.loop.closed_loop import network_sizes
from masndo.loop.graph import Topology
from masndo.loop.schedule import Schedule

from helpers import reached_oracle

# Three directed graphs of 4 agents (a_ij > 0: i receives from j); no one
# of them reaches every agent, their union over 6 s does.
G0 = np.array([[0, 1, 0, 0], [0, 0, 0, 0], [0, 1, 0, 0], [0, 0, 0, 0.]])
G1 = np.array([[0, 0, 0, 0], [0, 0, 0, 0], [0, 0, 0, 0], [0, 0, 2, 0.]])
G2 = np.array([[0, 0.5, 0, 0], [0, 0, 0, 0], [0, 0, 0, 0], [0, 0, 0, 0.]])
H = np.array([0.0, 1.0, 0.0, 0.0])
H2 = np.array([0.0, 1.0, 0.0, 0.7])


def _sched(**kw):
    kw = {"pinning": [H, H, H2], "directed": True, "period": 6.0,
          "window": 6.0, **kw}
    return Schedule.from_graphs([0.0, 2.0, 4.5], [G0, G1, G2], **kw)


def _index_oracle(times, period, t):
    """The graph at t: the last switch <= t (mod the period), brute
    force in exact fractions of the inputs."""
    if period is not None:
        t = t - period * np.floor(t / period)
    idx = 0
    for s, ts in enumerate(times):
        if ts <= t:
            idx = s
    return idx


# -- time ---------------------------------------------------------------------

@pytest.mark.parametrize("period", [None, 6.0])
def test_index_at_against_brute_force(period):
    sch = _sched(period=period, window=None if period is None else 6.0) \
        if period is not None else Schedule.from_graphs(
            [0.0, 2.0, 4.5], [G0, G1, G2 + G1 + G0], [H, H, H2],
            directed=True)
    for t in np.linspace(-1.0, 20.0, 2101):
        assert sch.index_at(t) == _index_oracle(sch.times, period, t), t
    # right-continuous at every switch, also at k P + t_s computed in
    # floating point
    for k in range(4):
        for s, ts in enumerate(sch.times):
            t = (k * period if period else 0.0) + ts
            if period is None and k:
                continue
            assert sch.index_at(t) == s
            assert sch.index_at(t - 1e-9) == (s - 1) % 3 if (s or k) \
                else True
    assert sch.topology_at(3.0) is sch.graphs[1]


def test_index_at_switch_instants_in_floating_point():
    """k P + t_s as the engines compute it is at the switch (graph s),
    whatever the rounding of t mod P."""
    sch = Schedule.from_graphs([0.0, 0.1, 0.3], [G0, G1, G2], [H, H, H2],
                               directed=True, period=0.7)
    for k in range(200):
        for s, ts in enumerate(sch.times):
            assert sch.index_at(k * 0.7 + ts) == s, (k, s)
            assert sch.index_at(k * 0.7 + ts - 1e-7) == (s - 1) % 3
    for k in range(1, 50):
        cuts = sch.switch_times(0.0, k * 0.7 + 0.05)
        assert len(cuts) == 3 * k, k
        assert [sch.index_at(c) for c in cuts] == [1, 2, 0] * k


def test_switch_times_and_segments():
    sch = _sched()
    want = [2.0, 4.5, 6.0, 8.0, 10.5, 12.0, 14.0]
    np.testing.assert_allclose(sch.switch_times(1.0, 14.5), want)
    # strictly inside: the ends are not switches
    np.testing.assert_allclose(sch.switch_times(2.0, 12.0),
                               [4.5, 6.0, 8.0, 10.5])
    seg = sch.segments(1.0, 14.5)
    assert [s[2] for s in seg] == [0, 1, 2, 0, 1, 2, 0, 1]
    cuts = [1.0] + want + [14.5]
    np.testing.assert_allclose([(a, b) for a, b, _ in seg],
                               list(zip(cuts[:-1], cuts[1:])), rtol=1e-15)
    for ta, tb, idx in seg:        # the index holds over the whole segment
        for t in np.linspace(ta, tb, 7)[:-1]:
            assert sch.index_at(t) == idx
    no_period = Schedule.from_graphs([0.0, 1.0], [G0, G0 + G1], H,
                                     directed=True)
    np.testing.assert_array_equal(no_period.switch_times(0.0, 100.0), [1.0])
    assert no_period.segments(0.5, 3.0) == [(0.5, 1.0, 0), (1.0, 3.0, 1)]


def test_union_is_the_elementwise_maximum():
    sch = _sched()
    np.testing.assert_array_equal(sch.union.A, np.maximum(np.maximum(
        G0, G1), G2))
    np.testing.assert_array_equal(sch.union.h, np.maximum(H, H2))
    assert sch.union.directed and sch.directed
    assert sch.names == ("A1", "A2", "A3", "A4") and sch.N == 4
    assert sch.union.unreached() == []



def test_directed_argument_is_the_schedule_kind():
    """``directed=True`` makes the schedule, every graph and the union
    directed, even when the first graph is an undirected `Topology` (the
    union of a symmetric and a directed graph is not symmetric, so the
    symmetric-only numbers must not be computed on it)."""
    A0 = np.array([[0, 1, 0], [1, 0, 1], [0, 1, 0.]])
    A1 = np.array([[0, 0, 0], [1, 0, 0], [1, 0, 0.]])
    h = [1.0, 0.0, 0.0]
    t0 = Topology.from_graph(A0, h)                  # undirected
    t1 = Topology.from_graph(A1, h, directed=True)
    for graphs in ([t0, t1], [A0, A1], [t0, A1]):
        sch = Schedule.from_graphs([0.0, 1.0], graphs, pinning=h,
                                   directed=True)
        assert sch.directed and sch.union.directed
        assert all(g.directed for g in sch.graphs)
        np.testing.assert_array_equal(sch.union.A, np.maximum(A0, A1))
        with pytest.raises(GraphError, match="undirected graphs only"):
            sch.union.lambda_max_delta
    # undirected graphs only: an undirected schedule
    und = Schedule.from_graphs([0.0, 1.0], [t0, A0], pinning=h)
    assert not und.directed and not und.union.directed
    with pytest.raises(GraphError, match=r"`schedule\[1\]` must be "
                                         r"undirected like the schedule"):
        Schedule.from_graphs([0.0, 1.0], [t0, t1])


# -- the window rule ------------------------------------------------------------

def _window_oracle(times, graphs, pins, period, window):
    """True if every window [t, t + window) reaches every agent, t on a
    fine grid over one period; the union over a window from sampled
    times."""
    N = len(pins[0])
    for t in np.arange(0.0, period, 0.05):
        idx = {_index_oracle(times, period, u)
               for u in np.arange(t, t + window - 1e-9, 0.01)}
        A = np.max([graphs[s] for s in idx], axis=0)
        h = np.max([pins[s] for s in idx], axis=0)
        if len(reached_oracle(A, h)) < N:
            return False
    return True


def test_window_rule_against_a_sampled_oracle():
    rng = np.random.default_rng(5)
    seen = {True: 0, False: 0}
    for _ in range(40):
        S, N = int(rng.integers(2, 4)), int(rng.integers(2, 4))
        times = [0.0] + sorted(rng.choice(np.arange(0.5, 4.0, 0.5), S - 1,
                                          replace=False).tolist())
        graphs = [(rng.random((N, N)) < 0.4) * 1.0 for _ in range(S)]
        for g in graphs:
            np.fill_diagonal(g, 0.0)
        pins = [(rng.random(N) < 0.4) * 1.0 for _ in range(S)]
        window = float(rng.choice([0.5, 1.0, 2.0, 3.0, 5.0]))
        want = _window_oracle(times, graphs, pins, 4.0, window)
        try:
            Schedule.from_graphs(times, graphs, pins, directed=True,
                                 period=4.0, window=window)
            got = True
        except GraphError as exc:
            assert "must let every agent be reached" in str(exc)
            got = False
        assert got == want, (times, window)
        seen[got] += 1
    assert min(seen.values()) >= 5          # both outcomes exercised


def test_a_window_that_does_not_reach_is_named():
    with pytest.raises(GraphError) as exc:
        _sched(window=3.0)
    lines = str(exc.value).splitlines()
    assert lines[0] == "invalid schedule:"
    # [0, 3): G0, G1 -> A4 needs A3 (G1) and A3 is reached (G0): fine;
    # [2, 5): G1, G2 -> A3 receives from nobody, A4 only from A3
    want = ("`schedule.window` must let every agent be reached from the "
            "leader in every window (a spanning tree rooted at the leader: "
            "a_ij > 0 means i receives from j); found the graphs active in "
            "the window [2, 5) (schedule[1], schedule[2]; their union) does "
            "not reach agents ['A3']")
    assert lines[1].startswith(f"  - {want}"), lines
    # [4.5, 7.5) (G2, then G0 from 6) reaches A3 through G0
    assert len(lines) == 2


def test_without_a_period_the_last_graph_must_reach_alone():
    with pytest.raises(GraphError) as exc:
        Schedule.from_graphs([0.0, 2.0], [G0 + G1, G1], H, directed=True)
    assert ("`schedule` must let every agent be reached from the leader in "
            "every window") in str(exc.value)
    assert ("the last graph (schedule[1]), which holds for ever from t = 2 "
            "(no period) does not reach agents ['A1', 'A3', 'A4']; make the "
            "last graph reach every agent, or give a period") in \
        str(exc.value)


def test_union_of_all_graphs_without_a_window():
    with pytest.raises(GraphError, match=r"the union of all the graphs does "
                                         r"not reach agents \['A4'\]"):
        Schedule.from_graphs([0.0, 2.0], [G0, G2], H, directed=True,
                             period=4.0)


# -- refusals -----------------------------------------------------------------

@pytest.mark.parametrize("times, kw, want", [
    ([0.0, 2.0, 2.0], {}, "`schedule[2].start` must be later than the "
     "switch before it (two equal instants make an empty segment); found 2 "
     "after schedule[1].start = 2"),
    ([0.0, 3.0, 2.0], {}, "`schedule[2].start` must be later than the "
     "switch before it (the instants strictly increasing)"),
    ([1.0, 2.0, 3.0], {}, "`schedule[0].start` must be 0 (the first graph "
     "holds from the start); found 1.0"),
    ([0.0, float("inf"), 5.0], {}, "`schedule[1].start` must be a finite "
     "number"),
    ([0.0, 2.0], {}, "`schedule.times` must give one switch instant per "
     "graph (3 graphs); found 2 times"),
    ([0.0, 2.0, 4.5], {"window": 0.0}, "`schedule.window` must be a finite "
     "number > 0 (s; an empty or negative window reaches nobody); found 0"),
    ([0.0, 2.0, 4.5], {"window": -1.0}, "`schedule.window` must be a "
     "finite number > 0"),
    ([0.0, 2.0, 4.5], {"window": float("inf")}, "`schedule.window` must be "
     "a finite number > 0"),
    ([0.0, 2.0, 4.5], {"period": 4.5}, "`schedule.period` must be later "
     "than the last switch (the last graph needs a non-empty segment); "
     "found 4.5 <= schedule[2].start = 4.5"),
    ([0.0, 2.0, 4.5], {"period": -6.0}, "`schedule.period` must be a "
     "finite number > 0 (s); found -6.0"),
])
def test_bad_times_period_window_are_refused(times, kw, want):
    with pytest.raises(GraphError) as exc:
        Schedule.from_graphs(times, [G0, G1, G2], [H, H, H2], directed=True,
                             **{"period": 6.0, **kw})
    assert want in str(exc.value)


def test_bad_graphs_are_named_by_their_item():
    bad = G1.copy()
    bad[2, 2] = 1.0
    with pytest.raises(GraphError) as exc:
        Schedule.from_graphs([0.0, 2.0, 4.5], [G0, bad, np.zeros((3, 3))],
                             [H, [0, -1, 0, 0], H], directed=True,
                             period=6.0)
    msg = str(exc.value)
    assert ("`schedule[1].adjacency` must have a zero diagonal (no "
            "self-loops); found a[A3, A3] = 1") in msg
    assert ("`schedule[1].pinning` weights must be finite and >= 0; found "
            "h[A2] = -1") in msg
    assert ("`schedule[2].adjacency` must be 4 x 4 like the other graphs "
            "(the same agents in every graph); found 3 agents") in msg
    # an undirected schedule keeps the symmetry rule
    with pytest.raises(GraphError, match=r"`schedule\[0\]\.adjacency` must "
                                         r"be symmetric"):
        Schedule.from_graphs([0.0], [G0], H)


def test_names_must_match_between_graphs():
    t0 = Topology.from_graph(G0 + G1, H, directed=True)
    t1 = Topology.from_graph(G0 + G1, H, names=["A1", "A2", "B3", "A4"],
                             directed=True)
    with pytest.raises(GraphError) as exc:
        Schedule.from_graphs([0.0, 1.0], [t0, t1], directed=True)
    assert ("`schedule[1].names` must be the agents of the schedule, in "
            "order (['A1', 'A2', 'A3', 'A4']); found ['A1', 'A2', 'B3', "
            "'A4']; give every graph the same agents") in str(exc.value)
    with pytest.raises(GraphError, match=r"`schedule\[0\]` must be "
                                         r"undirected like the schedule"):
        Schedule.from_graphs([0.0], [t0])


# -- the network and the scenario file ---------------------------------------

@pytest.fixture(scope="module")
def paper():
    return masndo.load_scenario("paper")


def test_network_of_a_schedule(paper):
    sch = _sched()
    net = masndo.Network(sch, paper.network.agents, paper.network.leader)
    assert net.schedule is sch
    np.testing.assert_array_equal(net.topology.A, sch.union.A)
    assert net.names == ["A1", "A2", "A3", "A4"]
    assert net.with_agents(net.agents).schedule is sch
    fixed = masndo.Network(G0 + G1, paper.network.agents,
                           paper.network.leader, pinning=H, directed=True)
    assert fixed.schedule is None and fixed.topology.directed
    # a Topology given directed=True, as it says itself: accepted
    assert masndo.Network(fixed.topology, paper.network.agents,
                          paper.network.leader, directed=True).topology \
        is fixed.topology


@pytest.mark.parametrize("kw, names", [
    ({"pinning": [5, 5, 5, 5]}, "`pinning`"),
    ({"names": ["B1", "B2", "B3", "B4"]}, "`names`"),
    ({"pinning": H, "names": ["B1", "B2", "B3", "B4"]}, "`pinning`, `names`"),
])
def test_network_refuses_what_a_schedule_holds(paper, kw, names):
    """A pinning or names next to a Schedule (or a Topology) would be
    ignored: refused, naming them and where to give them."""
    agents, leader = paper.network.agents, paper.network.leader
    with pytest.raises(SettingsError) as exc:
        masndo.Network(_sched(), agents, leader, **kw)
    msg = str(exc.value)
    assert msg.startswith(f"{names}: must not be given with a Schedule as "
                          f"`graph`")
    assert "give " in msg and " to Schedule.from_graphs" in msg
    top = paper.network.topology                       # undirected
    with pytest.raises(SettingsError) as exc:
        masndo.Network(top, agents, leader, directed=True, **kw)
    msg = str(exc.value)
    assert msg.startswith(f"{names}, `directed`: must not be given with a "
                          f"Topology as `graph`")
    assert "give them to Topology.from_graph" in msg


SCHEDULE_TOML = {
    "names": ["A1", "A2", "A3", "A4"], "pinning": [0, 1, 0, 0],
    "directed": True, "period": 6.0, "window": 6.0,
    "schedule": [
        {"start": 0.0, "adjacency": G0.tolist()},
        {"start": 2.0, "adjacency": G1.tolist()},
        {"start": 4.5, "adjacency": G2.tolist(), "pinning": H2.tolist()},
    ]}


def _with_graph(paper, graph):
    data = copy.deepcopy(paper.source)
    data["graph"] = graph
    return masndo.parse_scenario(data, origin="s.toml")


def test_scenario_schedule(paper):
    sc = _with_graph(paper, copy.deepcopy(SCHEDULE_TOML))
    sch = sc.network.schedule
    assert sch.times == (0.0, 2.0, 4.5) and sch.period == 6.0
    assert sch.window == 6.0 and sch.directed
    for g, want, h in zip(sch.graphs, (G0, G1, G2), (H, H, H2)):
        np.testing.assert_array_equal(g.A, want)
        np.testing.assert_array_equal(g.h, h)
    assert sc.sizes["edges"] == 3 and sc.sizes["pinned"] == 2
    # one edge count (the union's arcs: directed) for both size estimates
    assert network_sizes(sc.network)["edges"] == sch.union.edge_count == 3
    # the same as the Python API
    api = _sched()
    for g, h in zip(sch.graphs, api.graphs):
        np.testing.assert_array_equal(g.A, h.A)


def test_scenario_directed_fixed_graph(paper):
    sc = _with_graph(paper, {"adjacency": (G0 + G1).tolist(),
                             "pinning": H.tolist(), "directed": True})
    assert sc.network.topology.directed and sc.network.schedule is None
    with pytest.raises(ScenarioError, match=r"`graph.adjacency` must be "
                                            r"symmetric"):
        _with_graph(paper, {"adjacency": (G0 + G1).tolist(),
                            "pinning": H.tolist()})


def _problems(paper, graph):
    with pytest.raises(ScenarioError) as exc:
        _with_graph(paper, graph)
    return str(exc.value).splitlines()[1:]


def test_scenario_schedule_problems(paper):
    g = copy.deepcopy(SCHEDULE_TOML)
    g["schedule"][1]["start"] = 0.0
    g["schedule"][2]["colour"] = "red"
    g["directed"] = "yes"
    lines = _problems(paper, g)
    assert lines[0].startswith("  - `graph.directed` must be true or false")
    assert any(line.startswith("  - `graph.schedule[2].colour` unknown key")
               for line in lines)
    g = copy.deepcopy(SCHEDULE_TOML)
    g["schedule"][1]["start"] = 0.0
    g["schedule"][2]["colour"] = "red"
    lines = _problems(paper, g)
    assert ("  - `graph.schedule[1].start` must be later than the switch "
            "before it (two equal instants make an empty segment); found 0 "
            "after graph.schedule[0].start = 0; remove one of the graphs or "
            "give increasing times") in lines
    g = copy.deepcopy(SCHEDULE_TOML)
    g["window"] = 3.0
    lines = _problems(paper, g)
    assert lines[0].startswith("  - `graph.window` must let every agent be "
                               "reached from the leader in every window")
    assert "[2, 5)" in lines[0] and "graph.schedule[1], graph.schedule[2]" \
        in lines[0]
    g = copy.deepcopy(SCHEDULE_TOML)
    g["window"] = -1
    g["schedule"][0]["adjacency"] = [[0, 1], [1, 0]]
    lines = _problems(paper, g)
    assert any(line.startswith("  - `graph.schedule[0].adjacency` must be "
                               "4 x 4") for line in lines)
    g = copy.deepcopy(SCHEDULE_TOML)
    g["window"] = 0
    assert _problems(paper, g) == [
        "  - `graph.window` must be a finite number > 0 (s; an empty or "
        "negative window reaches nobody); found 0; give the length of the "
        "window over which the union of the graphs reaches every agent"]
    g = copy.deepcopy(SCHEDULE_TOML)
    del g["pinning"]
    assert _problems(paper, g) == [
        f"  - `graph.schedule[{k}].pinning` is required (or graph.pinning, "
        f"the default of every scheduled graph): a list of N weights h_i >= "
        f"0, one per agent" for k in (0, 1)]
    g = copy.deepcopy(SCHEDULE_TOML)
    g["schedule"][2]["pinning"] = [0, -1, 0, 0]
    assert any("`graph.schedule[2].pinning` weights must be finite and >= 0"
               in line for line in _problems(paper, g))


def test_scenario_key_combinations_refused(paper):
    g = {"adjacency": (G0 + G1).tolist(), "pinning": H.tolist(),
         "directed": True, "period": 6.0, "window": 1.0}
    lines = _problems(paper, g)
    assert lines == [
        "  - `graph.period` applies to a switching graph only (a "
        "[[graph.schedule]] of graphs); found 6.0; add [[graph.schedule]] "
        "tables or remove the key",
        "  - `graph.window` applies to a switching graph only (a "
        "[[graph.schedule]] of graphs); found 1.0; add [[graph.schedule]] "
        "tables or remove the key"]
    g = copy.deepcopy(SCHEDULE_TOML)
    g["adjacency"] = G0.tolist()
    assert _problems(paper, g) == [
        "  - `graph.adjacency` must not be given with [[graph.schedule]] "
        "(each scheduled graph has its own adjacency); found both; move it "
        "into a [[graph.schedule]] table"]


# -- the design check of a schedule ------------------------------------------

def test_check_design_of_a_schedule(paper):
    net = masndo.Network(_sched(), paper.network.agents,
                         paper.network.leader)
    rep = check_design(net)
    labels = [g["label"] for g in rep.graphs]
    assert labels == ["schedule[0] (from t = 0)", "schedule[1] (from t = 2)",
                      "schedule[2] (from t = 4.5)", "union"]
    for g, A, h in zip(rep.graphs, (G0, G1, G2), (H, H, H2)):
        want = [f"A{i + 1}" for i in range(4) if i not in reached_oracle(A, h)]
        assert g["unreached"] == want and g["nonsingular"] == (not want)
        M = np.diag(A.sum(axis=1) + h) - A
        assert g["min_re_eig"] == pytest.approx(
            np.linalg.eigvals(M).real.min(), abs=1e-12)
        # singular exactly when some agent is not reached
        assert (abs(np.linalg.det(M)) < 1e-12) == bool(want)
    union = rep.graphs[-1]
    assert union["nonsingular"] and union["lyapunov_min_eig"] > 0
    assert rep.lambda_max_delta is None         # directed
    assert "a switching schedule is outside it" in " ".join(
        rep.to_text().split())


def test_check_design_of_an_undirected_schedule(paper):
    path = np.array([[0, 1, 0, 0], [1, 0, 1, 0], [0, 1, 0, 1], [0, 0, 1, 0.]])
    star = np.array([[0, 1, 0, 0], [1, 0, 1, 1], [0, 1, 0, 0], [0, 1, 0, 0.]])
    sch = Schedule.from_graphs([0.0, 3.0], [path, 2 * star], H, period=6.0)
    rep = check_design(masndo.Network(sch, paper.network.agents,
                                      paper.network.leader))
    lams = [1 / np.linalg.eigvalsh(np.diag(A.sum(axis=1) + H) - A).min()
            for A in (path, 2 * star)]
    assert rep.lambda_max_delta == pytest.approx(max(lams), rel=1e-12)
    eq11 = [c for c in rep.conditions if c["name"].startswith("Eq.11")]
    lbar = 1.0                                  # paper model: G = I
    assert eq11[0]["threshold"] == pytest.approx(
        2.0 / 2 * max(lams) + (lbar + 1) / 2, rel=1e-12)
    # a scheduled graph that does not reach alone: Eq. 11 cannot hold
    sch = Schedule.from_graphs([0.0, 3.0], [path, np.zeros((4, 4))], H,
                               period=6.0)
    rep = check_design(masndo.Network(sch, paper.network.agents,
                                      paper.network.leader))
    assert rep.lambda_max_delta == np.inf
    assert not any(c["holds"] for c in rep.conditions
                   if c["name"].startswith("Eq.11"))


def test_a_schedule_built_directly_must_label_its_graphs():
    """`Schedule(...)` without `from_graphs` refuses graphs of the other
    kind (the union would be built with the wrong kind)."""
    A = np.array([[0, 0, 0], [1, 0, 0], [1, 0, 0]], dtype=float)
    g = Topology.from_graph(A, [1, 0, 0], directed=True)
    with pytest.raises(GraphError, match=r"Schedule\(directed=False\) "
                       r"holds directed graphs.*Schedule.from_graphs"):
        Schedule(times=(0.0,), graphs=(g,))
    assert Schedule(times=(0.0,), graphs=(g,), directed=True).union.directed


def test_a_piece_starting_within_rounding_of_a_switch_has_the_new_graph():
    """`next_switch` passes a switch within `switch_tolerance` after t; the
    piece from t then runs on the new graph (`graph_from`), also where
    `index_at`'s own rounding (8 ulps of t) still gives the old one."""
    from masndo.loop.schedule import graph_from, next_switch, \
        switch_tolerance
    A = np.array([[0, 1], [1, 0]], dtype=float)
    sch = Schedule.from_graphs([0.0, 0.1], [A, A],
                               pinning=[[1, 0], [0, 1]])
    t = 0.1 - 0.5 * switch_tolerance(0.0, 20.0)
    assert sch.index_at(t) == 0                 # beyond index_at's rounding
    assert next_switch(sch, t, 0.0, 20.0) == np.inf     # passed
    assert graph_from(sch, t, 0.0, 20.0) == 1
    assert graph_from(sch, 0.05, 0.0, 20.0) == 0
