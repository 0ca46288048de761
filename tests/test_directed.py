"""Directed graphs: orientation (a_ij > 0: i receives from j), reachability
from the leader against a fixed-point oracle (`helpers.reached_oracle`), the
refusals, the design check's numbers for a directed graph (L + H, its eigenvalues, the
diagonal Lyapunov certificate) against independent computations, and the
acceptance run: a directed spanning tree of 6 paper agents tracks within
1 % after 5 s, with the consensus error of the directed graph, and the
fused path agrees with the interconnect."""

import copy

import networkx as nx
import numpy as np
import pytest

import masndo
from masndo.analysis.design import (
    check_design, graph_numbers, lyapunov_certificate)
from masndo.errors import GraphError
from masndo.loop.graph import Topology

from helpers import reached_oracle

# A directed spanning tree rooted at the leader (A2 pinned) with a back
# edge A3 <- A4 and a cross edge A5 <- A6; weights not symmetric.
EDGES = [(0, 1, 1.5), (2, 1, 0.7), (3, 2, 1.2), (2, 3, 0.3), (4, 3, 0.9),
         (5, 1, 0.5), (4, 5, 0.6)]          # (receiver i, sender j, a_ij)
A6 = np.zeros((6, 6))
for _i, _j, _w in EDGES:
    A6[_i, _j] = _w
H6 = np.array([0.0, 1.0, 0.0, 0.0, 0.0, 0.0])


# -- orientation and reachability ---------------------------------------------

def test_digraph_edge_j_to_i_is_a_ij():
    G = nx.DiGraph()
    G.add_nodes_from(range(6))
    for i, j, w in EDGES:
        G.add_edge(j, i, weight=w)          # j sends to i
    top = Topology.from_graph(G, H6, directed=True)
    np.testing.assert_array_equal(top.A, A6)
    assert top.directed
    assert top.neighbours(4) == {"A4": 0.9, "A6": 0.6}
    # an undirected networkx graph is accepted as directed too
    und = Topology.from_graph(nx.path_graph(3), [1, 0, 0], directed=True)
    np.testing.assert_array_equal(und.A, und.A.T)


def test_reachability_against_the_fixed_point_oracle():
    rng = np.random.default_rng(7)
    checked = 0
    for _ in range(300):
        N = int(rng.integers(2, 8))
        A = (rng.random((N, N)) < 0.25) * rng.uniform(0.1, 2.0, (N, N))
        np.fill_diagonal(A, 0.0)
        h = (rng.random(N) < 0.3) * 1.0
        if not h.any():
            h[rng.integers(N)] = 1.0
        top = Topology.from_graph(A, h, directed=True, reachable=False)
        want = [f"A{i + 1}" for i in range(N)
                if i not in reached_oracle(A, h)]
        assert top.unreached() == want
        if want:
            checked += 1
            with pytest.raises(GraphError) as exc:
                Topology.from_graph(A, h, directed=True)
            msg = str(exc.value)
            assert "not reached" in msg and str(want) in msg
        else:
            Topology.from_graph(A, h, directed=True)
    assert checked > 50                     # both outcomes exercised


def test_unreached_agents_are_named_with_the_rule_and_the_fix():
    A = A6.copy()
    A[4, 3] = A[4, 5] = 0.0                 # A5 receives from nobody
    A[3, 4] = 1.0                           # A4 <- A5 does not help A5
    with pytest.raises(GraphError) as exc:
        Topology.from_graph(A, H6, directed=True)
    assert str(exc.value) == (
        "`graph` must reach every agent from the leader (a spanning tree "
        "rooted at the leader: a_ij > 0 means i receives from j); found "
        "agents ['A5'] not reached; add an edge a_ij > 0 from a reached "
        "agent j to each of them, or pin one of them (h_i > 0)")
    # the orientation matters: the transpose of the tree does not reach
    with pytest.raises(GraphError, match=r"agents \['A1', 'A3', 'A4', "
                                         r"'A5', 'A6'\] not reached"):
        Topology.from_graph(A6.T, H6, directed=True)


@pytest.mark.parametrize("graph, rule", [
    (np.zeros((2, 3)), "must be a square (N, N) array"),
    ([[0, -1], [1, 0]], "weights must be >= 0; found a[A1, A2] = -1"),
    ([[1, 0], [1, 0]], "must have a zero diagonal (no self-loops); found "
                       "a[A1, A1] = 1"),
])
def test_bad_directed_graphs_are_refused(graph, rule):
    with pytest.raises(GraphError) as exc:
        Topology.from_graph(graph, [1, 0], directed=True)
    assert rule in str(exc.value) and "`graph`" in str(exc.value)


def test_directed_graph_needs_directed_true():
    with pytest.raises(GraphError, match=r"must be symmetric \(an "
                                         r"undirected graph\)"):
        Topology.from_graph(A6, H6)
    with pytest.raises(GraphError, match="directed=True"):
        Topology.from_graph(nx.DiGraph([(0, 1)]), [1, 0])


def test_edge_count_is_arcs_directed_and_pairs_undirected():
    """`Topology.edge_count`: every arc of a directed graph (here the list
    it was built from), each pair {i, j} once for an undirected one; the
    interconnect's size estimate uses it."""
    from masndo.loop.closed_loop import network_sizes
    assert Topology.from_graph(A6, H6, directed=True).edge_count == \
        len(EDGES)
    sym = A6 + A6.T                     # A3 <-> A4 both ways: one pair
    pairs = {frozenset((i, j)) for i, j, _ in EDGES}
    assert Topology.from_graph(sym, H6).edge_count == len(pairs) == 6
    # the same symmetric weights read as directed: both arcs of each pair
    assert Topology.from_graph(sym, H6, directed=True).edge_count == 12
    sc = masndo.load_scenario("paper")
    assert network_sizes(sc.network)["edges"] == sc.sizes["edges"] == 3


def test_lambda_max_delta_is_for_undirected_graphs_only():
    top = Topology.from_graph(A6, H6, directed=True)
    with pytest.raises(GraphError, match="undirected graphs only"):
        top.lambda_max_delta


def test_network_refuses_an_unchecked_topology_that_does_not_reach():
    top = Topology.from_graph(A6.T, H6, directed=True, reachable=False)
    sc = masndo.load_scenario("paper")
    agents = list(sc.network.agents) + list(sc.network.agents[:2])
    with pytest.raises(GraphError, match=r"agents \['A1', 'A3'"):
        masndo.Network(top, agents, sc.network.leader)


# -- L + H and the Lyapunov certificate -----------------------------------------

def _m_matrices(seed, count):
    """Random nonsingular M-matrices s I - B (B >= 0, s > rho(B))."""
    rng = np.random.default_rng(seed)
    for _ in range(count):
        N = int(rng.integers(2, 9))
        B = (rng.random((N, N)) < 0.5) * rng.uniform(0, 3, (N, N))
        rho = max(abs(np.linalg.eigvals(B)))
        yield (rho * rng.uniform(1.01, 1.5) + 1e-3) * np.eye(N) - B


def test_certificate_of_random_m_matrices():
    for M in _m_matrices(11, 200):
        cert = lyapunov_certificate(M)
        assert cert is not None
        P, lam = cert
        assert np.all(P > 0)
        S = np.diag(P) @ M + M.T @ np.diag(P)     # written out again here
        assert lam == pytest.approx(np.linalg.eigvalsh(S).min(), rel=1e-9,
                                    abs=1e-12)
        # positive definite: a Cholesky factorisation exists
        np.linalg.cholesky(S)


def test_no_certificate_without_a_nonsingular_m_matrix():
    L = np.array([[1.0, -1.0], [-1.0, 1.0]])       # singular (no pinning)
    assert lyapunov_certificate(L) is None
    M = np.array([[1.0, -2.0], [-2.0, 1.0]])       # Z-matrix, not M
    assert lyapunov_certificate(M) is None


def test_graph_numbers_of_a_directed_graph():
    top = Topology.from_graph(A6, H6, directed=True)
    g = graph_numbers(top)
    M = np.diag(A6.sum(axis=1) + H6) - A6
    eig = np.linalg.eigvals(M)
    assert g["min_re_eig"] == pytest.approx(eig.real.min(), rel=1e-12)
    assert g["nonsingular"] and abs(np.linalg.det(M)) > 1e-6
    assert g["lambda_max_delta"] is None
    P = np.array(g["lyapunov_P"])
    q, p = np.linalg.solve(M, np.ones(6)), np.linalg.solve(M.T, np.ones(6))
    np.testing.assert_allclose(P, p / q, rtol=1e-12)
    S = P[:, None] * M + (P[:, None] * M).T
    assert g["lyapunov_min_eig"] == pytest.approx(
        np.linalg.eigvalsh(S).min(), rel=1e-9)
    assert g["lyapunov_min_eig"] > 0
    # a graph that does not reach: L + H singular, no certificate
    bad = graph_numbers(Topology.from_graph(A6.T, H6, directed=True,
                                            reachable=False))
    assert not bad["nonsingular"] and bad["lyapunov_P"] is None
    Mb = np.diag(A6.T.sum(axis=1) + H6) - A6.T
    assert abs(np.linalg.det(Mb)) < 1e-12


def test_undirected_graph_lemma_value_equals_the_directed_numbers():
    A = np.array([[0, 1, 0, 0], [1, 0, 1, 0], [0, 1, 0, 1], [0, 0, 1, 0.]])
    h = [0, 1, 0, 0]
    und = Topology.from_graph(A, h)
    asdir = Topology.from_graph(A, h, directed=True)
    g_und, g_dir = graph_numbers(und), graph_numbers(asdir)
    # Lemma 2's number for the undirected graph: 1 / lambda_min(L + H)
    assert g_und["lambda_max_delta"] == pytest.approx(
        und.lambda_max_delta, rel=1e-12)
    assert 1.0 / g_dir["min_re_eig"] == pytest.approx(
        und.lambda_max_delta, rel=1e-12)
    # symmetric M: P (L + H) + (L + H) P with this P is positive definite,
    # and never better than 2 lambda_min with P scaled to max(P) = 1
    P = np.array(g_dir["lyapunov_P"])
    assert g_dir["lyapunov_min_eig"] / P.max() <= \
        2 * g_dir["min_re_eig"] + 1e-12
    assert g_dir["lyapunov_min_eig"] > 0


def test_check_design_of_a_directed_network(directed_network):
    rep = check_design(directed_network)
    assert rep.lambda_max_delta is None and rep.lambda_max_L_plus_I is None
    assert not [c for c in rep.conditions if c["name"].startswith("Eq.11")]
    graph = {c["name"]: c for c in rep.conditions
             if c["name"].startswith("graph:")}
    M = np.diag(A6.sum(axis=1) + H6) - A6
    assert graph["graph: min Re eig(L + H) > 0"]["value"] == pytest.approx(
        np.linalg.eigvals(M).real.min(), rel=1e-12)
    assert all(c["holds"] for c in graph.values())
    # the per-agent conditions are still there, as for an undirected graph
    names = {c["name"] for c in rep.conditions}
    assert "Thm1: lmin(C^n) > 1/2" in names
    assert "Thm1: kappa > 0 (Eq. 39)" in names
    text = rep.to_text()
    assert "Theorem 1 assumes an undirected graph" in text
    assert "Not applicable: Eq. 11" in text
    assert rep.to_dict()["graphs"][0]["directed"] is True


# -- the acceptance run -------------------------------------------------------

@pytest.fixture(scope="module")
def directed_network():
    """6 agents of the paper's model (its four, and copies of A3 and A4
    started elsewhere) on the directed graph A6, corrected protocol."""
    net = masndo.load_scenario("paper").network
    agents = list(net.agents)
    a5, a6 = copy.copy(agents[2]), copy.copy(agents[3])
    a5.x0 = np.array([-0.2, 0.1, 0.4, 0.0])
    a6.x0 = np.array([0.5, -0.1, -0.3, 0.1])
    return masndo.Network(A6, agents + [a5, a6], net.leader,
                          pinning=H6, directed=True, protocol="corrected")


@pytest.fixture(scope="module")
def directed_runs(directed_network):
    from masndo.fast.fused import FusedLoop
    ic = masndo.simulate(directed_network.closed_loop(), 6.0, dt=0.01,
                         rtol=1e-8, atol=1e-10)
    fused = FusedLoop(directed_network, backend="numpy").simulate(
        6.0, dt=0.01, rtol=1e-10, atol=1e-12)
    return ic, fused


@pytest.mark.slow
def test_directed_tree_tracks_within_one_percent(directed_network,
                                                 directed_runs):
    ic, _ = directed_runs
    t = ic.time
    yr = np.vstack([ic.signal("yr[0]"), ic.signal("yr[1]")])
    Y = {nm: ic.agent_signal(nm, "y") for nm in directed_network.names}
    for nm in directed_network.names:
        err = np.abs(Y[nm] - yr)[:, t >= 5.0].max()
        assert err <= 0.01 * np.abs(yr).max(), (nm, err)
    # the consensus error is the directed one: z1_i = sum_j a_ij (y_i -
    # y_j) + h_i (y_i - y_r), row i = what i receives
    names = directed_network.names
    for i, nm in enumerate(names):
        z1 = H6[i] * (Y[nm] - yr)
        for j in range(6):
            z1 = z1 + A6[i, j] * (Y[nm] - Y[names[j]])
        np.testing.assert_allclose(ic.agent_signal(nm, "z1"), z1,
                                   rtol=0, atol=1e-12)


@pytest.mark.slow
def test_directed_fused_agrees_with_the_interconnect(directed_runs):
    """The interconnect at rtol 1e-8 against the fused path at rtol 1e-10
    (a tighter run): every output within 1e-7 of its range (max(1,
    max |signal|); the inputs u reach a few hundred at the start), ten
    times the rtol of the looser run."""
    ic, fused = directed_runs
    np.testing.assert_allclose(fused.time, ic.time, rtol=0, atol=1e-12)
    for label in ic.labels:
        ref = ic.signal(label)
        scale = max(1.0, float(np.abs(ref).max()))
        np.testing.assert_allclose(fused.signal(label), ref, rtol=0,
                                   atol=1e-7 * scale, err_msg=label)


def test_large_directed_graph_is_sparse_and_oriented():
    """A directed chain of 1200 agents (held sparse): A{k+1} receives from
    A{k}; pinning the head reaches all, pinning the tail reaches one."""
    N = 1200
    G = nx.DiGraph()
    G.add_nodes_from(range(N))
    G.add_edges_from((k, k + 1) for k in range(N - 1))
    top = Topology.from_graph(G, {0: 1.0}, directed=True)
    assert top.sparse
    assert top.neighbours(5) == {"A5": 1.0} and top.neighbours(0) == {}
    with pytest.raises(GraphError) as exc:
        Topology.from_graph(G, {N - 1: 1.0}, directed=True)
    assert "agents ['A1', 'A2'," in str(exc.value)
    assert "'A20'] ... not reached (1199 agents)" in str(exc.value)
    tail = Topology.from_graph(G, {N - 1: 1.0}, directed=True,
                               reachable=False)
    assert len(tail.unreached()) == N - 1


def test_sampled_loop_reads_the_directed_graph():
    """The sampled loop's consensus error is the directed one at every
    sample (z1 from the logged outputs and the adjacency written here)."""
    net = masndo.load_scenario("paper").network
    A = A6[:4, :4]
    d = masndo.Network(A, net.agents, net.leader, pinning=H6[:4],
                       directed=True)
    r = masndo.simulate(d.sampled_loop(0.01), 0.5, dt=0.01)
    yr = np.vstack([r.signal("yr[0]"), r.signal("yr[1]")])
    Y = [r.agent_signal(nm, "y") for nm in d.names]
    for i, nm in enumerate(d.names):
        z1 = H6[i] * (Y[i] - yr) + sum(A[i, j] * (Y[i] - Y[j])
                                       for j in range(4))
        np.testing.assert_allclose(r.agent_signal(nm, "z1"), z1, rtol=0,
                                   atol=1e-12)


def test_batch_and_monte_carlo_of_directed_networks():
    """A fused batch of two copies of a directed network gives each run's
    metrics of the network alone (the same steps: the RMS norm of two
    equal halves is that of one); Monte Carlo draws of a directed
    scenario stay directed."""
    from pathlib import Path
    from masndo.fast.batch import monte_carlo, simulate_batch
    from masndo.fast.fused import FusedLoop
    sc = masndo.load_scenario(Path(__file__).parents[1] / "examples" /
                              "directed.toml")
    net = sc.network
    kw = dict(horizon=1.0, dt=0.01, t_after=0.5)
    alone = FusedLoop(net).simulate(**kw).metrics
    batch = simulate_batch([net, net], per_run_tolerance=False, **kw)
    for m in batch.metrics:
        for key in ("tracking_error_max_after", "u_max_after"):
            assert m[key] == pytest.approx(alone[key], rel=1e-9), key
    nets, _ = monte_carlo(sc, 2, seed=3, gain=0.1)
    assert all(n.topology.directed for n in nets)
    np.testing.assert_array_equal(nets[1].topology.A, net.topology.A)
