"""The fused loop's exact Jacobian (`masndo.fast.compiled.jacobian`,
`FusedLoop.jacobian`, `linearize_along` of a fused loop).

Oracles:

- the block-assembled Jacobians of the interconnect of the same network
  (`masndo.analysis.linearize.loop_jacobian`: each block's own generated
  Jacobian, assembled through python-control's connection maps), at
  points along a fused run, to 1e-10 relative: the paper loop (both
  protocols, NDO on and off), a saturated loop (a channel at its bound),
  the leader observer on a directed chain, with inputs ``u != 0``;
- central differences of `FusedLoop.rhs` and `FusedLoop.outputs` (step
  ``eps^(1/3) max(1, |x|)``, tolerance scaled by the step);
- for a switching network, the fixed-graph network of the graph active at
  each time (which knows nothing of schedules);
- the dense assembly for the sparse one, numba for numpy.

The paper structure's kernels are those other tests compile; the other
structures run on the numpy backend (no compilation).
"""

import numpy as np
import pytest

import masndo
from masndo.analysis.linearize import linearize_along, loop_jacobian
from masndo.blocks import Sinusoid, SumOfSinusoids
from masndo.errors import DimensionError, SettingsError
from masndo.fast.compiled.jacobian import fused_jacobian
from masndo.fast.fused import FusedLoop
from masndo.loop.graph import Topology
from masndo.loop.schedule import Schedule

from helpers import SWITCH_GRAPHS, SWITCH_PINNING, ring_network

#: relative agreement with the block-assembled Jacobian (issue 17)
TOL = 1e-10


def _rel(a, b):
    a, b = np.asarray(a), np.asarray(b)
    return float(np.max(np.abs(a - b))) / max(1.0, float(np.max(np.abs(b))))


def _points(fused, horizon=1.0, dt=0.05, rtol=1e-6):
    """Times and fused states along a run of `fused`."""
    res = fused.simulate(horizon=horizon, dt=dt, rtol=rtol, atol=1e-8,
                         t_after=0.0)
    return res, np.asarray(res.time), np.asarray(res.response.states).T


def _against_blocks(network, fused, ts, Xs, U=None):
    """The worst relative difference of A, B, C, D and the outputs from
    the interconnect's block-assembled ones at the points."""
    jac = fused_jacobian(fused)
    A, B, C, D, Y = jac.matrices(ts, Xs, U, order="interconnect")
    worst = dict.fromkeys("ABCDY", 0.0)
    with network.closed_loop() as loop:
        sysm = loop.system
        assert jac.state_labels == list(sysm.state_labels)
        assert jac.input_labels == list(sysm.input_labels)
        assert jac.output_labels == list(sysm.output_labels)
        for k, t in enumerate(ts):
            x = Xs[k][jac.permutation]
            u = np.zeros(sysm.ninputs) if U is None else U[k]
            ref = loop_jacobian(sysm, t, x, u)[:4] + (
                np.asarray(sysm._out(t, x, u)),)
            for name, got, want in zip("ABCDY", (A[k], B[k], C[k], D[k],
                                                 Y[k]), ref):
                worst[name] = max(worst[name], _rel(got, want))
    return worst


# -- the paper loop -----------------------------------------------------------

@pytest.fixture(scope="module")
def paper_fused(paper_scenario):
    """The paper loop on numba (the structure other tests compile), and
    points along a 3 s run."""
    fused = FusedLoop(paper_scenario.network)
    res, ts, Xs = _points(fused, horizon=3.0, dt=0.01)
    pick = [0, 7, 40, 133, 250, 300]
    return fused, res, ts[pick], Xs[pick]


def test_paper_loop_equals_the_block_assembled_jacobian(paper_scenario,
                                                        paper_fused):
    fused, _, ts, Xs = paper_fused
    worst = _against_blocks(paper_scenario.network, fused, ts, Xs)
    print("paper loop, numba: worst relative difference", worst)
    assert max(worst.values()) <= TOL, worst


@pytest.mark.parametrize("protocol, use_ndo", [
    ("corrected", False), ("paper", True), ("paper", False)])
def test_protocols_with_and_without_ndo(paper_scenario, protocol, use_ndo):
    net = paper_scenario.with_options(protocol=protocol,
                                      use_ndo=use_ndo).network
    fused = FusedLoop(net, backend="numpy")
    _, ts, Xs = _points(fused, horizon=0.6, dt=0.1)
    worst = _against_blocks(net, fused, ts, Xs)
    assert max(worst.values()) <= TOL, (protocol, use_ndo, worst)


def test_numba_equals_numpy(paper_scenario, paper_fused):
    fused, _, ts, Xs = paper_fused
    other = FusedLoop(paper_scenario.network, backend="numpy")
    got = fused_jacobian(fused).matrices(ts, Xs)
    want = fused_jacobian(other).matrices(ts, Xs)
    for a, b in zip(got, want):
        assert _rel(a, b) <= 1e-13


def test_central_differences_of_the_rhs_and_outputs(paper_fused):
    """An oracle independent of every Jacobian code: central differences
    of the compiled right-hand side and outputs; truncation ~ h^2 |f'''|,
    rounding ~ eps |f| / h, so 1e-6 relative for h = eps^(1/3)."""
    fused, _, ts, Xs = paper_fused
    eps = np.finfo(float).eps ** (1 / 3)
    for t, x in zip(ts[[1, 4]], Xs[[1, 4]]):
        J, Cj = fused.jacobian(t, x), fused.output_jacobian(t, x)
        assert J.shape == (fused.nstates, fused.nstates)
        Jd, Cd = np.zeros_like(J), np.zeros_like(Cj)
        for j in range(fused.nstates):
            h = eps * max(1.0, abs(x[j]))
            xp, xm = x.copy(), x.copy()
            xp[j] += h
            xm[j] -= h
            Jd[:, j] = (fused.rhs(t, xp) - fused.rhs(t, xm)) / (xp[j] - xm[j])
            Cd[:, j] = (fused.outputs(t, xp) - fused.outputs(t, xm)) / (
                xp[j] - xm[j])
        assert _rel(J, Jd) <= 1e-6, _rel(J, Jd)
        assert _rel(Cj, Cd) <= 1e-6, _rel(Cj, Cd)
        assert np.count_nonzero(J) > 2 * fused.nstates     # coupled


def test_inputs_enter_as_the_disturbance_channels(paper_scenario,
                                                  paper_fused):
    """At u != 0 (the interconnect's additive d channels) the fused
    Jacobians and outputs are the block-assembled ones at (x, u)."""
    fused, _, ts, Xs = paper_fused
    rng = np.random.default_rng(3)
    U = rng.normal(scale=0.5, size=(2, fused_jacobian(fused).nu))
    worst = _against_blocks(paper_scenario.network, fused, ts[2:4],
                            Xs[2:4], U)
    assert max(worst.values()) <= TOL, worst


def test_linearize_along_a_fused_run(paper_scenario, paper_fused):
    """`linearize_along(result.loop, result)` of a fused run: the
    interconnect's names and order, the block-assembled matrices at the
    run's states, operating points as the interconnect's."""
    fused, res, _, _ = paper_fused
    times = [0.05, 1.234, 2.9]
    lin = linearize_along(res.loop, res, timepts=times)
    with paper_scenario.network.closed_loop() as loop:
        sysm = loop.system
        assert lin.state_labels == list(sysm.state_labels)
        assert lin.input_labels == list(sysm.input_labels)
        assert lin.output_labels == list(sysm.output_labels)
        labels = list(res.response.state_labels)
        for k, t in enumerate(times):
            x = np.array([np.interp(t, res.time, res.response.states[
                labels.index(lab)]) for lab in sysm.state_labels])
            np.testing.assert_allclose(lin.states[k], x, rtol=0, atol=0)
            u = np.zeros(sysm.ninputs)
            A, B, C, D, _ = loop_jacobian(sysm, t, x, u)
            for got, want in ((lin.A[k], A), (lin.B[k], B), (lin.C[k], C),
                              (lin.D[k], D)):
                assert _rel(got, want) <= TOL
            assert _rel(lin.outputs[k], sysm._out(t, x, u)) <= TOL
    assert lin.methods == {"closed_loop": "exact"}
    ss = lin[1]
    assert ss.state_labels == lin.state_labels and ss.nstates == 40
    # the fused loop given as `sys` works on an interconnect run too
    again = linearize_along(fused, res, timepts=times)
    np.testing.assert_array_equal(again.A, lin.A)


def test_refusals(paper_fused):
    fused, res, _, _ = paper_fused
    with pytest.raises(SettingsError, match="linearises the whole loop"):
        linearize_along("A1_plant", res)
    with pytest.raises(SettingsError, match="the fused loop's Jacobian is "
                                            "exact"):
        linearize_along(fused, res, method="central-difference")
    with pytest.raises(SettingsError, match="outside the response"):
        linearize_along(fused, res, timepts=[9.0])
    with pytest.raises(DimensionError, match="fused layout"):
        fused.jacobian(0.1, np.zeros(3))
    short = masndo.load_scenario("paper").with_options(use_ndo=False)
    with pytest.raises(DimensionError, match="not the 24 states"):
        linearize_along(FusedLoop(short.network, backend="numpy"), res,
                        timepts=[0.1])


def test_params_of_the_run(paper_scenario):
    """A run with params is linearised at them: the Jacobian of the loop
    built with them, and the block-assembled one at those params."""
    P = {"C1": 5.0, "A2_tau1": 0.03}
    fused = FusedLoop(paper_scenario.network, backend="numpy")
    res = fused.simulate(horizon=0.2, dt=0.1, params=P, t_after=0.0)
    plain = FusedLoop(paper_scenario.network, backend="numpy")
    lin = linearize_along(plain, res, timepts=[0.1])
    with paper_scenario.network.closed_loop() as loop:
        x = lin.states[0]
        A = loop_jacobian(loop.system, 0.1, x, np.zeros(16), params=P)[0]
        A0 = loop_jacobian(loop.system, 0.1, x, np.zeros(16), params={})[0]
    assert _rel(lin.A[0], A) <= TOL
    assert np.max(np.abs(A - A0)) > 1.0               # the params matter


# -- saturation, the leader observer, switching ------------------------------

def _saturated():
    leader = [SumOfSinusoids([Sinusoid(1.0, 0.5)]),
              SumOfSinusoids([Sinusoid(1.0, 0.5, np.pi / 2)])]
    agents = [masndo.Agent("paper", x0=[0.4, -0.2, 0.3, 0.0], C=[20.0, 5.0],
                           tau=0.05, u_max=[1.0, np.inf]),
              masndo.Agent("paper", x0=[-0.3, 0.2, 0.0, 0.1], C=[20.0, 5.0],
                           tau=0.05)]
    return masndo.Network(np.array([[0.0, 1.0], [1.0, 0.0]]), agents, leader,
                          pinning=[1.0, 0.0])


def test_saturated_loop():
    """A1's channel 0 bounded at 1: at points where it is at the bound
    and where it is not, the fused Jacobian is the block-assembled one
    (the bound's slope 0 inside both)."""
    net = _saturated()
    fused = FusedLoop(net, backend="numpy")
    res, ts, Xs = _points(fused, horizon=1.0, dt=0.05)
    assert len(fused.groups) == 2                  # saturated: own group
    u = res.response.outputs[res.response.output_labels.index("A1_u[0]")]
    at_bound = np.abs(np.abs(u) - 1.0) < 1e-12
    assert at_bound.any() and (~at_bound).any()
    pick = [int(np.flatnonzero(at_bound)[0]), int(np.flatnonzero(
        ~at_bound)[-1])]
    worst = _against_blocks(net, fused, ts[pick], Xs[pick])
    assert max(worst.values()) <= TOL, worst


def test_leader_observer_on_a_directed_chain():
    leader = [SumOfSinusoids([Sinusoid(1.0, 0.5)]),
              SumOfSinusoids([Sinusoid(0.5, 1.2, 0.4)], offset=0.3)]
    agents = [masndo.Agent("paper", x0=[0.2, -0.1, 0.0, 0.1], C=[4.0, 4.0],
                           tau=0.05, gains={"mu": 2.0}),
              masndo.Agent("paper", x0=[-0.3, 0.2, 0.1, 0.0], C=[4.0, 4.0],
                           tau=0.05, gains={"mu": 2.0})]
    net = masndo.Network(np.array([[0.0, 0.0], [1.5, 0.0]]), agents, leader,
                         pinning=[1.5, 0.0], protocol="leader_observer",
                         directed=True)
    fused = FusedLoop(net, backend="numpy")
    _, ts, Xs = _points(fused, horizon=0.6, dt=0.2)
    worst = _against_blocks(net, fused, ts, Xs)
    assert max(worst.values()) <= TOL, worst


GRAPHS, PINNING = SWITCH_GRAPHS, SWITCH_PINNING


def test_switching_uses_the_graph_at_each_time(paper_scenario):
    """At t in segment s the switching loop's Jacobian is that of the
    fixed network of graph s (its own fused code), not of another."""
    paper = paper_scenario.network
    sched = Schedule.from_graphs([0.0, 0.05, 0.1], GRAPHS, pinning=PINNING,
                                 names=paper.names, period=0.15,
                                 window=0.15)
    net = masndo.Network(sched, paper.agents, paper.leader)
    fused = FusedLoop(net, backend="numpy")
    ts = np.array([0.02, 0.07, 0.12, 0.31])
    X = fused.initial_state() + 0.1 * np.sin(np.arange(fused.nstates))
    Xs = np.tile(X, (ts.size, 1))
    A = fused_jacobian(fused).matrices(ts, Xs)[0]
    for k, t in enumerate(ts):
        s = sched.index_at(t)
        fixed = masndo.Network(paper.topology, paper.agents, paper.leader)
        fixed.topology = Topology.from_graph(GRAPHS[s], PINNING[s],
                                             paper.names, reachable=False)
        ref = FusedLoop(fixed, backend="numpy")
        assert ref.state_labels == fused.state_labels
        assert _rel(A[k], ref.jacobian(t, X)) <= 1e-14
        with fused.segment((s + 1) % 3):   # a pinned segment is used
            assert not np.allclose(fused.jacobian(t, X), A[k])


# -- large loops: sparse ------------------------------------------------------

def test_sparse_for_large_rings():
    """A ring of 240 agents (numpy backend): CSR by default, equal to the
    dense assembly, and the Jacobian-vector product equal to central
    differences of the right-hand side along random directions."""
    net = ring_network("paper", N=240, disturbance=True)
    fused = FusedLoop(net, backend="numpy")
    X = fused.initial_state() + 0.05 * np.cos(np.arange(fused.nstates))
    J = fused.jacobian(0.4, X)
    assert hasattr(J, "tocsr") and J.nnz < 0.01 * fused.nstates ** 2
    dense = fused.jacobian(0.4, X, sparse=False)
    np.testing.assert_array_equal(J.toarray(), dense)
    rng = np.random.default_rng(0)
    h = np.finfo(float).eps ** (1 / 3)
    for _ in range(3):
        v = rng.normal(size=fused.nstates)
        v /= np.linalg.norm(v)
        cd = (fused.rhs(0.4, X + h * v) - fused.rhs(0.4, X - h * v)) / (2 * h)
        assert _rel(J @ v, cd) <= 1e-6
    C = fused.output_jacobian(0.4, X)
    np.testing.assert_array_equal(
        C.toarray(), fused.output_jacobian(0.4, X, sparse=False))
