"""The controller blocks generated from a protocol's definition
(`masndo.blocks.generated`): outputs and derivatives against closed forms
written here with the model's compiled F and G, exact Jacobians against
central differences of the block itself, the wiring (inputs per neighbour,
the leader input of an unpinned agent) and the parameter resolution."""

import numpy as np
import pytest

from masndo.blocks.jacobian import block_jacobian, central_difference_jacobian
from helpers import ring_network


@pytest.fixture(scope="module", params=["overactuated", "arm"])
def case(request):
    net = ring_network(request.param, protocol="corrected", C=4.0)
    return net, [net.agent_blocks(i) for i in range(3)]


def _rel(a, b):
    if not b.size:
        return 0.0
    return np.abs(a - b).max() / max(1.0, np.abs(b).max())


def test_exact_jacobians_are_the_blocks_derivatives(case):
    """Every generated block says 'exact' and its (A, B, C, D) equal the
    central differences of its own update and output."""
    net, blocks = case
    rng = np.random.default_rng(5)
    for key, sys in blocks[0].items():
        if key in ("plant", "disturbance"):
            continue
        x = rng.normal(scale=0.4, size=sys.nstates)
        u = rng.normal(scale=0.4, size=sys.ninputs)
        *J, method = block_jacobian(sys, 0.2, x, u)
        assert method == "exact", key
        K = central_difference_jacobian(sys, 0.2, x, u)
        for name, a, b in zip("ABCD", J, K):
            assert a.shape == b.shape
            assert _rel(a, b) <= 1e-6, (key, name, _rel(a, b))


def test_blocks_equal_the_closed_forms(case):
    """The NDO, the message, the first law, a filter and the last law of
    agent A2 (unpinned, two neighbours) against the protocol's equations
    written with the compiled model (docs/theory.md)."""
    net, blocks = case
    ag, b = net.agents[1], blocks[1]
    cm = ag.model.compile(ag.params)
    n, m, s = cm.n, cm.m, cm.s
    rng = np.random.default_rng(11)
    x = rng.normal(scale=0.3, size=n * m)
    xq = x.reshape(n, m)
    # NDO level 1 (L = I, p = 0): Dhat = eta + x1,
    # deta = -eta - (x1 + F1 + G1 x2)
    eta = rng.normal(size=m)
    ndo = b["ndo1"]
    u = np.concatenate([xq[0], xq[1]])
    np.testing.assert_allclose(ndo.output(0, eta, u), eta + xq[0],
                               rtol=1e-13, atol=1e-14)
    want = -eta - (xq[0] + cm.F(1, xq[0]) + cm.G(1, xq[0]) @ xq[1])
    np.testing.assert_allclose(ndo.dynamics(0, eta, u), want, rtol=1e-12,
                               atol=1e-13)
    # message v = F1 + G1 x2 + Dhat1
    D1 = rng.normal(size=m)
    np.testing.assert_allclose(
        b["message"].output(0, [], np.concatenate([xq[0], xq[1], D1])),
        cm.F(1, xq[0]) + cm.G(1, xq[0]) @ xq[1] + D1, rtol=1e-12,
        atol=1e-13)
    # first law: unpinned, two neighbours of weight 1 (b = 2)
    law = b["law1"]
    assert not any(lab.startswith("dyr") for lab in law.input_labels)
    assert [lab for lab in law.input_labels if "__" in lab] == [
        "A1__v[0]", "A1__v[1]", "A3__v[0]", "A3__v[1]"] or \
        [lab for lab in law.input_labels if "__" in lab] == [
        "A3__v[0]", "A3__v[1]", "A1__v[0]", "A1__v[1]"]
    z1, v1, v3 = (rng.normal(size=m) for _ in range(3))
    uin = np.concatenate([xq[0], D1, z1, v1, v3])
    C1 = ag.C[0]
    alpha = np.linalg.solve(cm.G(1, xq[0]), -cm.F(1, xq[0]) - D1 +
                            (v1 + v3 - C1 @ z1) / 2.0)
    want = np.concatenate([alpha, 2.0 * cm.G(1, xq[0]).T @ z1])
    np.testing.assert_allclose(law.output(0, [], uin), want, rtol=1e-11,
                               atol=1e-12)
    # filter: dabar = (alpha - abar) / tau
    tau = ag.tau[0]
    abar = rng.normal(size=m)
    a1 = rng.normal(size=m)
    np.testing.assert_allclose(b["filter1"].dynamics(0, abar, a1),
                               (a1 - abar) / tau, rtol=1e-13)
    # the last law: u = (G^n)^+ [-C z - c - F - Dhat + dabar], z = x^n - abar
    lawn = b[f"law{n}"]
    ab, dab, Dn, cp = (rng.normal(size=m) for _ in range(4))
    uin = np.concatenate([x, ab, dab, Dn, cp])
    z = xq[-1] - ab
    rhs = -ag.C[-1] @ z - cp - cm.F(n, x) - Dn + dab
    Gn = cm.G(n, x)
    want = np.concatenate([Gn.T @ np.linalg.solve(Gn @ Gn.T, rhs), z])
    np.testing.assert_allclose(lawn.output(0, [], uin), want, rtol=1e-10,
                               atol=1e-11)
    assert lawn.output_labels == [f"u[{k}]" for k in range(s)] + \
        [f"z{n}[{l}]" for l in range(m)]


def test_consensus_reads_the_leader_only_when_pinned(case):
    net, blocks = case
    m = net.m
    pinned, free = blocks[0]["consensus"], blocks[1]["consensus"]
    assert [f"yr[{l}]" for l in range(m)] == [
        lab for lab in pinned.input_labels if lab.startswith("yr")]
    assert not any(lab.startswith("yr") for lab in free.input_labels)
    # z1 = b x1 - sum_j x1_j - h yr, b = 3 for A1 (deg 2, h 1)
    rng = np.random.default_rng(2)
    u = rng.normal(size=pinned.ninputs).reshape(-1, m)
    np.testing.assert_allclose(pinned.output(0, [], u.reshape(-1)),
                               3 * u[0] - u[1] - u[2] - u[3], rtol=1e-14,
                               atol=1e-14)


def test_block_params_bare_over_prefixed_and_cached(case):
    """A block's defaults are its own prefixed names; a bare name wins over
    the prefixed one; one params dict is resolved once."""
    net, blocks = case
    flt = blocks[1]["filter1"]
    assert set(flt.params) == {"A2_tau1"}
    m = net.m
    abar, a1 = np.zeros(m), np.ones(m)
    d = flt.dynamics(0, abar, a1, params={"A2_tau1": 0.5})
    np.testing.assert_allclose(d, a1 / 0.5, rtol=1e-15)
    d = flt.dynamics(0, abar, a1, params={"tau1": 0.25})
    np.testing.assert_allclose(d, a1 / 0.25, rtol=1e-15)


# -------------------------------- weights, pinning and parameters at runtime

@pytest.fixture(scope="module")
def weighted():
    """A 3-agent network with unequal weights and fractional pinning."""
    import masndo
    base = ring_network("paper", protocol="corrected", C=4.0)
    A = np.array([[0.0, 0.7, 1.9], [0.7, 0.0, 2.3], [1.9, 2.3, 0.0]])
    net = masndo.Network(A, base.agents, base.leader,
                         pinning=[0.8, 0.0, 1.3], protocol="corrected")
    return net, A, [0.8, 0.0, 1.3]


def test_weights_and_pinning_are_runtime_arguments(weighted):
    """The consensus error of each agent is sum_j a_ij (x1 - x1_j) + h (x1
    - yr) with its own weights, while agents with the same number of
    neighbours and pinning share one generated function; the first law's
    exact Jacobian (it reads the neighbours' messages) equals central
    differences at these weights."""
    from masndo.blocks import generated as gen
    net, A, h = weighted
    m = net.m
    rng = np.random.default_rng(11)
    before = gen._generated.cache_info()
    blocks = [net.agent_blocks(i) for i in range(3)]
    after = gen._generated.cache_info()
    # 3 agents x blocks, 2 pinnings: at most 2 new functions per block
    nblk = len(net.definition(0).blocks)
    assert after.misses - before.misses <= 2 * nblk
    assert after.hits - before.hits >= nblk - 1
    for i in range(3):
        cons = blocks[i]["consensus"]
        nb = net.topology.neighbours(i)
        u = rng.normal(size=cons.ninputs)
        x1 = u[:m]
        want = h[i] * x1
        for k, (j, a) in enumerate(nb.items()):
            xj = u[(k + 1) * m:(k + 2) * m]
            assert a == A[i, net.names.index(j)]
            want = want + a * (x1 - xj)
        if h[i]:
            want = want - h[i] * u[-m:]
        else:
            assert cons.ninputs == 3 * m
        np.testing.assert_allclose(cons.output(0, [], u), want,
                                   rtol=1e-13, atol=1e-14)
        law = blocks[i]["law1"]
        x = rng.normal(scale=0.4, size=law.nstates)
        uu = rng.normal(scale=0.4, size=law.ninputs)
        *J, method = block_jacobian(law, 0.2, x, uu)
        assert method == "exact"
        K = central_difference_jacobian(law, 0.2, x, uu)
        for name, a, b in zip("ABCD", J, K):
            assert _rel(a, b) <= 1e-6, (i, name, _rel(a, b))


def test_block_jacobian_at_its_current_params(weighted):
    """After python-control's _update_params (a run's params), a block's
    exact Jacobian is taken at those values: the law's equals central
    differences at C1 = 7, and the plant's at c = 0.45."""
    from masndo import control_adapter as _ct
    net, _, _ = weighted
    blocks = net.agent_blocks(2)
    rng = np.random.default_rng(3)
    for key, P in (("law1", {"C1": 7.0}), ("ndo1", {"A3_L1": [3.0, 0.5]}),
                   ("plant", {"c": 0.45})):
        sys = blocks[key]
        x = rng.normal(scale=0.5, size=sys.nstates)
        u = rng.normal(scale=0.5, size=sys.ninputs)
        J0 = block_jacobian(sys, 0.1, x, u)[:4]
        _ct.update_params(sys, P)
        *J, method = block_jacobian(sys, 0.1, x, u)
        assert method == "exact"
        K = central_difference_jacobian(sys, 0.1, x, u)
        for name, a, b in zip("ABCD", J, K):
            assert _rel(a, b) <= 1e-6, (key, name, _rel(a, b))
        assert max(np.abs(a - b).max(initial=0.0)
                   for a, b in zip(J, J0)) > 1e-3, key
        _ct.update_params(sys, None)
