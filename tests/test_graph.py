"""The communication graph: every refusal, networkx input, and the matrices
of Section 1 against an independent computation."""

import networkx as nx
import numpy as np
import pytest

import masndo
from masndo import GraphError, Topology

PATH = np.array([[0, 1, 0, 0], [1, 0, 1, 0], [0, 1, 0, 1], [0, 0, 1, 0]],
                dtype=float)
H_PAPER = [0, 1, 0, 0]


def refused(graph, pinning=H_PAPER, **kw):
    with pytest.raises(GraphError) as info:
        Topology.from_graph(graph, pinning, **kw)
    return str(info.value)


# -- every refusal, one test each ---------------------------------------------

def test_non_square_adjacency_is_refused():
    msg = refused(np.zeros((3, 4)), [1, 0, 0])
    assert "square" in msg and "(3, 4)" in msg


def test_non_symmetric_adjacency_is_refused():
    A = PATH.copy()
    A[0, 1] = 2.0
    msg = refused(A, names=["P", "Q", "R", "S"])
    assert "`graph` must be symmetric" in msg and "a[P, Q] = 2" in msg \
        and "a[Q, P] = 1" in msg


def test_negative_weight_is_refused():
    A = PATH.copy()
    A[2, 3] = A[3, 2] = -0.5
    msg = refused(A)
    assert ">= 0" in msg and "-0.5" in msg


def test_non_zero_diagonal_is_refused():
    A = PATH.copy()
    A[1, 1] = 1.0
    msg = refused(A)
    assert "diagonal" in msg and "a[A2, A2] = 1" in msg


def test_wrong_pinning_length_is_refused():
    msg = refused(PATH, [0, 1, 0])
    assert "`pinning` must have one weight per agent (length N = 4)" in msg \
        and "found shape (3,)" in msg


def test_agent_without_a_path_to_a_pinned_agent_is_refused_by_name():
    A = PATH.copy()
    A[1, 2] = A[2, 1] = 0.0          # {A1, A2} | {A3, A4}; only A2 pinned
    msg = refused(A, names=["P", "Q", "R", "S"])
    assert "['R', 'S']" in msg and "no path" in msg
    assert "'P'" not in msg and "'Q'" not in msg


@pytest.mark.parametrize("pinning", [None, [0, 0, 0, 0]])
def test_nothing_pinned_is_refused(pinning):
    msg = refused(PATH, pinning)
    assert "`pinning` must pin at least one agent" in msg


def test_every_problem_is_listed_at_once():
    A = PATH.copy()
    A[0, 0] = 1.0
    A[2, 3] = -1.0
    msg = refused(A, [0, 1])
    assert "diagonal" in msg and ">= 0" in msg and "`pinning`" in msg


def test_messages_name_the_agents_and_the_callers_keys():
    A = PATH.copy()
    A[2, 3] = -0.5                   # negative and not symmetric
    with pytest.raises(GraphError) as info:
        Topology.from_graph(A, [0, 1, 0, float("inf")],
                            names=["P", "Q", "R", "S"],
                            keys={"graph": "graph.adjacency",
                                  "pinning": "graph.pinning"})
    assert info.value.problems == [
        "`graph.pinning` weights must be finite and >= 0; found h[S] = inf",
        "`graph.adjacency` weights must be >= 0; found a[R, S] = -0.5",
        "`graph.adjacency` must be symmetric (an undirected graph); found "
        "a[R, S] = -0.5 but a[S, R] = 1"]


def test_a_non_square_graph_still_gets_its_names_checked():
    msg = refused(np.zeros((3, 4)), [1, 0, 0], names=["A1", "1x", "A1"])
    assert "`graph` must be a square (N, N) array" in msg \
        and "found shape (3, 4)" in msg
    assert "`names` must be valid agent names" in msg and "['1x']" in msg
    assert "`names` must not repeat a name; found ['A1'] more than once" \
        in msg


def test_names_of_another_length_than_the_graph_are_refused():
    msg = refused(PATH, names=["A1", "A2", "A3"])
    assert "`names` must name each of the N = 4 agents of the 4 x 4 " \
        "adjacency; found 3 names" in msg


def test_network_refuses_a_bad_graph_when_it_is_described(paper_scenario):
    """`Network(...)` itself refuses, before any block exists."""
    net = paper_scenario.network
    with pytest.raises(GraphError, match="symmetric"):
        masndo.Network(PATH + np.triu(PATH), net.agents, net.leader,
                       pinning=H_PAPER)


# -- networkx -----------------------------------------------------------------

def test_networkx_graph_with_weights_and_pinning_attributes():
    G = nx.Graph()
    G.add_nodes_from(["a", "b", "c"])
    G.add_edge("a", "b", weight=2.5)
    G.add_edge("b", "c")                         # weight 1 by default
    G.nodes["c"]["pinning"] = 0.7
    top = Topology.from_graph(G)
    np.testing.assert_array_equal(
        top.A, [[0, 2.5, 0], [2.5, 0, 1], [0, 1, 0]])
    np.testing.assert_array_equal(top.h, [0, 0, 0.7])
    assert top.names == ("A1", "A2", "A3")


def test_networkx_pinning_dict_by_node():
    top = Topology.from_graph(nx.path_graph(4), {1: 2.0})
    np.testing.assert_array_equal(top.A, PATH)
    np.testing.assert_array_equal(top.h, [0, 2.0, 0, 0])


def test_directed_networkx_graph_is_refused():
    G = nx.DiGraph([(0, 1), (1, 0)])
    with pytest.raises(GraphError, match="directed"):
        Topology.from_graph(G, [1, 0])


# -- matrices -----------------------------------------------------------------

def test_matrices_against_an_independent_computation():
    rng = np.random.default_rng(3)
    G = nx.connected_watts_strogatz_graph(7, 4, 0.5, seed=3)
    for u, v in G.edges:
        G.edges[u, v]["weight"] = rng.uniform(0.2, 2.0)
    h = np.zeros(7)
    h[[2, 5]] = [0.5, 1.5]
    top = Topology.from_graph(G, h)
    Lnx = nx.laplacian_matrix(G, nodelist=list(G.nodes),
                              weight="weight").toarray()
    np.testing.assert_allclose(top.laplacian, Lnx, rtol=1e-14, atol=1e-14)
    np.testing.assert_allclose(top.Ltilde, Lnx + np.diag(h), rtol=1e-14,
                               atol=1e-14)
    deg = [G.degree(v, weight="weight") for v in G.nodes]
    np.testing.assert_allclose(top.b, np.array(deg) + h, rtol=1e-14)
    assert np.linalg.eigvalsh(top.Ltilde).min() > 0
    np.testing.assert_allclose(top.lambda_max_delta,
                               np.linalg.eigvalsh(
                                   np.linalg.inv(Lnx + np.diag(h))).max(),
                               rtol=1e-12)


def test_lambda_max_delta_of_the_paper_graph():
    """docs/theory.md, claim 1: 5.783 with H = diag(0, 1, 0, 0); the paper's
    4.414 is lambda_max(L + I)."""
    top = Topology.from_graph(PATH, H_PAPER)
    assert round(top.lambda_max_delta, 3) == 5.783
    assert round(np.linalg.eigvalsh(top.laplacian + np.eye(4)).max(), 3) \
        == 4.414
    np.testing.assert_array_equal(top.b, [1, 3, 2, 1])
    assert top.neighbours(1) == {"A1": 1.0, "A3": 1.0}


# -- sparse graphs (large networks) -------------------------------------------

def _weighted_graph():
    rng = np.random.default_rng(4)
    N = 30
    A = np.zeros((N, N))
    for i in range(N):
        for j in (i + 1, i + 3):
            if j < N:
                A[i, j] = A[j, i] = rng.uniform(0.5, 2.0)
    h = np.zeros(N)
    h[[0, 17]] = [1.0, 0.5]
    return A, h


def test_sparse_graph_matches_the_dense_one():
    import scipy.sparse as sps
    A, h = _weighted_graph()
    dense = Topology.from_graph(A, h)
    sparse = Topology.from_graph(sps.csr_array(A), h)
    assert sparse.sparse and not dense.sparse
    np.testing.assert_allclose(sparse.degree, dense.degree)
    np.testing.assert_allclose(sparse.laplacian.toarray(), dense.laplacian)
    np.testing.assert_allclose(sparse.Ltilde.toarray(), dense.Ltilde)
    assert sparse.lambda_max_delta == pytest.approx(dense.lambda_max_delta,
                                                    rel=1e-10)
    for i in (0, 5, 29):
        assert sparse.neighbours(i) == dense.neighbours(i)


def test_large_networkx_graph_is_held_sparse():
    from masndo.loop.graph import SPARSE_FROM
    g = nx.cycle_graph(SPARSE_FROM)
    top = Topology.from_graph(g, {0: 1.0})
    assert top.sparse and top.A.nnz == 2 * SPARSE_FROM
    assert top.neighbours(0) == {"A2": 1.0, f"A{SPARSE_FROM}": 1.0}


@pytest.mark.parametrize("edit, says", [
    (lambda A: A.__setitem__((0, 1), 5.0),
     r"must be symmetric \(an undirected graph\); found a\[A1, A2\] = 5 "),
    (lambda A: (A.__setitem__((0, 1), -1.0), A.__setitem__((1, 0), -1.0)),
     "weights must be >= 0"),
    (lambda A: A.__setitem__((2, 2), 1.0),
     r"zero diagonal \(no self-loops\); found a\[A3, A3\] = 1"),
    (lambda A: A.__setitem__((3, 4), np.inf), "must be finite"),
])
def test_sparse_graph_errors(edit, says):
    import scipy.sparse as sps
    A, h = _weighted_graph()
    edit(A)
    with pytest.raises(GraphError, match=says):
        Topology.from_graph(sps.csr_array(A), h)


def test_sparse_graph_unreached_agents_are_named():
    import scipy.sparse as sps
    A, h = _weighted_graph()
    A[:, 29] = A[29, :] = 0.0                 # agent A30 cut off
    with pytest.raises(GraphError, match=r"\['A30'\]"):
        Topology.from_graph(sps.csr_array(A), h)


def test_sparse_stored_zero_is_not_an_edge():
    import scipy.sparse as sps
    A, h = _weighted_graph()
    A[:, 29] = A[29, :] = 0.0
    coo = sps.coo_array(A)
    S = sps.csr_array((np.r_[coo.data, 0.0, 0.0],
                       (np.r_[coo.row, 28, 29], np.r_[coo.col, 29, 28])),
                      shape=A.shape)           # two stored explicit zeros
    assert S.nnz == coo.nnz + 2
    with pytest.raises(GraphError, match=r"\['A30'\]"):
        Topology.from_graph(S, h)


def test_dense_and_sparse_graphs_get_the_same_problems():
    """One check of the entries for both: a negative weight, a self-loop
    and an asymmetric pair give the same problems, in the collector's
    format, whether A is dense or sparse."""
    import scipy.sparse as sps
    A = PATH.copy()
    A[0, 1] = A[1, 0] = -0.5                 # negative (and symmetric)
    A[2, 2] = 2.0                            # self-loop
    A[2, 3] = 3.0                            # a[A3, A4] = 3, a[A4, A3] = 1
    problems = []
    for graph in (A, sps.csr_array(A)):
        with pytest.raises(GraphError) as info:
            Topology.from_graph(graph, H_PAPER)
        problems.append(info.value.problems)
    assert problems[0] == problems[1] == [
        "`graph` weights must be >= 0; found a[A1, A2] = -0.5",
        "`graph` must have a zero diagonal (no self-loops); found "
        "a[A3, A3] = 2",
        "`graph` must be symmetric (an undirected graph); found "
        "a[A3, A4] = 3 but a[A4, A3] = 1"]


@pytest.mark.parametrize("sparse", [False, True])
def test_a_non_finite_weight_is_named_by_its_agents(sparse):
    import scipy.sparse as sps
    A = PATH.copy()
    A[1, 2] = np.nan
    with pytest.raises(GraphError) as info:
        Topology.from_graph(sps.csr_array(A) if sparse else A, H_PAPER)
    assert info.value.problems == [
        "`graph` weights must be finite; found a[A2, A3] = nan"]


def test_graph_module_writes_problems_with_the_collector():
    import inspect
    import masndo.loop.graph as graph
    src = inspect.getsource(graph)
    assert "Problems(" in src and "_sparse_problems" not in src and \
        "_dense_problems" not in src and '"; found' not in src
