"""The fused path's kernels generated from the protocol's definition:
python-control's parameter names on the fused path, and the two printings
(numba, numpy) of one program.

Oracles: a network rebuilt with the changed gains and model parameters
in its agents (no `params`), whose right-hand side the parameters must
reproduce to 1e-12; the numpy printing for the numba one.
"""

import copy

import numpy as np
import pytest

import masndo
from masndo.blocks import LinearGain
from masndo.errors import MasndoError, SettingsError
from masndo.fast import compiled as _compiled
from masndo.fast.fused import FusedLoop

from helpers import ring_network

BACKENDS = ["numpy"] + (["numba"] if _compiled.available() else [])


@pytest.fixture(scope="module")
def arm_ring():
    return ring_network("arm", N=3, seed=3, disturbance=True)


def _rebuilt(net, changes):
    """`net` with agent i's fields changed: ``{i: {field: value}}``
    (``params`` merged)."""
    agents = []
    for i, ag in enumerate(net.agents):
        a = copy.copy(ag)
        for k, v in changes.get(i, {}).items():
            if k == "params":
                a.params = {**a.params, **v}
            else:
                setattr(a, k, v)
        agents.append(a)
    return net.with_agents(agents)


def _points(fused, k=3, seed=4):
    rng = np.random.default_rng(seed)
    return [(rng.uniform(0, 5), rng.normal(scale=0.3, size=fused.nstates))
            for _ in range(k)]


def _close(a, b, tol=1e-12):
    bad = np.abs(a - b) > tol * (1 + np.abs(b))
    assert not bad.any(), f"differ by up to {np.abs(a - b).max():.3g}"


@pytest.mark.parametrize("backend", BACKENDS)
def test_params_equal_rebuilding_with_those_gains(arm_ring, backend):
    n, m = 3, 2
    C1 = np.array([[6.0, 1.0], [1.0, 4.0]])
    L2 = np.array([[2.0, 0.3], [0.0, 1.5]])
    params = {"C1": C1, "tau2": [0.02, 0.03], "A2_L2": L2,
              "A2_p2": [0.1, -0.2], "A3_La": 0.12, "A1_Dhat01": [0.3, 0.1]}
    got = FusedLoop(arm_ring, backend=backend, params=params)
    nd = [LinearGain(np.eye(m)), LinearGain(L2, p=[0.1, -0.2]),
          LinearGain(np.eye(m))]
    want = FusedLoop(_rebuilt(arm_ring, {
        i: {"C": [C1, 10.0, 10.0], "tau": [[0.01, 0.01], [0.02, 0.03]]}
        for i in range(3)} | {
        0: {"C": [C1, 10.0, 10.0], "tau": [[0.01, 0.01], [0.02, 0.03]],
            "Dhat0": [[0.3, 0.1], [0, 0], [0, 0]]},
        1: {"C": [C1, 10.0, 10.0], "tau": [[0.01, 0.01], [0.02, 0.03]], "ndo": nd},
        2: {"C": [C1, 10.0, 10.0], "tau": [[0.01, 0.01], [0.02, 0.03]],
            "params": {"La": 0.12}}}), backend=backend)
    plain = FusedLoop(arm_ring, backend=backend)
    assert got.state_labels == want.state_labels
    _close(got.initial_state(), want.initial_state())
    for t, X in _points(got):
        _close(got.rhs(t, X), want.rhs(t, X))
        _close(got.outputs(t, X), want.outputs(t, X))
        assert np.abs(got.rhs(t, X) - plain.rhs(t, X)).max() > 1e-3
    assert n == arm_ring.agents[0].model.n


def test_per_agent_params_change_that_agent_only(arm_ring):
    got = FusedLoop(arm_ring, backend="numpy", params={"A2_C1": 4.0,
                                                       "A1_fv": 0.7})
    want = FusedLoop(_rebuilt(arm_ring, {1: {"C": [4.0, 10.0, 10.0]},
                                         0: {"params": {"fv": 0.7}}}),
                     backend="numpy")
    for t, X in _points(got):
        _close(got.rhs(t, X), want.rhs(t, X))
    p = got.params
    np.testing.assert_array_equal(p["A2_C1"], 4.0 * np.eye(2))
    np.testing.assert_array_equal(p["A1_C1"], 10.0 * np.eye(2))
    np.testing.assert_array_equal(p["A3_C1"], 10.0 * np.eye(2))
    assert p["A1_fv"] == 0.7 and p["A2_fv"] == 0.5


def test_params_lists_every_agents_names_and_values(arm_ring):
    from masndo.protocols.params import parameter_names
    fused = FusedLoop(arm_ring, backend="numpy")
    defs = [arm_ring.definition(i) for i in range(3)]
    assert list(fused.params) == parameter_names(arm_ring.names, defs)
    p = fused.params
    np.testing.assert_array_equal(p["A1_C3"], 10.0 * np.eye(2))
    np.testing.assert_array_equal(p["A3_tau1"], [0.01, 0.01])
    np.testing.assert_array_equal(p["A2_L1"], np.eye(2))
    np.testing.assert_array_equal(p["A2_p3"], [0.0, 0.0])
    assert p["A3_La"] == 0.1 and p["A1_Kt"] == 1.0
    assert "A1_Dhat02" in p and "C1" not in p


def test_bad_params_are_refused_with_every_problem(arm_ring):
    with pytest.raises(SettingsError) as err:
        FusedLoop(arm_ring, backend="numpy",
                  params={"C1": 3.0, "A2_C1": 4.0, "A9_C1": 1.0, "Cx": 2})
    msg = str(err.value)
    assert "'A9_C1' is not a parameter of this loop" in msg
    assert "'Cx' is not a parameter of this loop" in msg
    assert "'C1' (every agent) and ['A2_C1'] (one agent)" in msg
    with pytest.raises(MasndoError, match=r"params\['A1_tau1'\]. must be "
                       r"> 0"):
        FusedLoop(arm_ring, backend="numpy", params={"A1_tau1": -1.0})


@pytest.mark.skipif(not _compiled.available(), reason="numba")
@pytest.mark.parametrize("protocol, use_ndo", [("corrected", True),
                                               ("paper", False)])
def test_numpy_and_numba_printings_agree(protocol, use_ndo):
    net = ring_network("flexible_joint", N=4, protocol=protocol, seed=2,
                       disturbance=True, use_ndo=use_ndo)
    params = {"A3_C2": 7.0, "tau1": 0.015}
    a = FusedLoop(net, backend="numpy", params=params)
    b = FusedLoop(net, backend="numba", params=params)
    for t, X in _points(a, seed=9):
        np.testing.assert_allclose(b.rhs(t, X), a.rhs(t, X), rtol=1e-13,
                                   atol=1e-13 * np.abs(a.rhs(t, X)).max())
        ya = a.outputs(t, X)
        np.testing.assert_allclose(b.outputs(t, X), ya, rtol=1e-13,
                                   atol=1e-13 * np.abs(ya).max())


def test_a_user_protocol_runs_on_the_fused_path():
    """A protocol defined in a few lines (the corrected one with a
    first-level law that adds a damping term -k z1 through a new gain)
    runs on both printings; the oracle is the corrected protocol with C1
    raised by k, which is the same law."""
    import sympy as sp
    from masndo.protocols import Block, Corrected

    class Damped(Corrected):
        name = "damped_test"

        def first_level(self, a):
            blk = super().first_level(a)
            k = a.gain("k1", (a.m,))
            z1 = a.signal("z1")
            extra = a.solve_G(1, -sp.diag(*k) * z1 / a.b)
            return Block("law1", blk.inputs,
                         {"alpha1": blk.outputs["alpha1"] + extra,
                          "c1": blk.outputs["c1"]})

        def gain_values(self, agent):
            return {**super().gain_values(agent),
                    "k1": np.full(agent.model.m, 2.0)}

    base = ring_network("paper", N=3, seed=1, disturbance=True)
    net = masndo.Network(base.topology, base.agents, base.leader,
                         protocol=Damped())
    oracle = _rebuilt(base, {i: {"C": [12.0, 10.0]} for i in range(3)})
    for backend in BACKENDS:
        got = FusedLoop(net, backend=backend)
        want = FusedLoop(oracle, backend=backend)
        _close(got.initial_state(), want.initial_state())
        for t, X in _points(got):
            _close(got.rhs(t, X), want.rhs(t, X))
        assert "A1_k1" in got.params
