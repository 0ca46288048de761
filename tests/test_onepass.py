"""The one-pass evaluator (masndo.loop.onepass.OnePass) that `masndo.simulate`
uses for sampled and continuous loops.

Oracle: python-control's own evaluation of the same interconnect (its
Jacobi sweeps in ``system.output`` / ``system.dynamics`` and
``input_output_response`` without the one-pass evaluator).
"""

import sys

import numpy as np
import pytest

import masndo
from masndo.fmu import export_fmu
from masndo.loop.onepass import OnePass

H = 1e-3


@pytest.fixture(scope="module")
def paper_fmu(tmp_path_factory):
    return export_fmu("paper", tmp_path_factory.mktemp("sweep") /
                      "paper.fmu", cs_step=H)


def test_one_pass_is_python_controls_evaluation(network_cases):
    """Output and next state (or derivative) equal python-control's own
    Jacobi sweeps at random points, for a sampled loop with a Model
    Exchange FMU plant and for the continuous loop.  (A Co-Simulation
    plant only steps in order from its own state: the full runs below
    compare it.)"""
    rng = np.random.default_rng(3)
    for loop in network_cases:
        sysm = loop.system
        fast = OnePass(sysm)
        calls = [0]
        for blk, *_ in fast._steps:
            orig = blk._out

            def counted(t, x, u, orig=orig):
                calls[0] += 1
                return orig(t, x, u)
            blk._out = counted
        for _ in range(4):
            t = rng.uniform(0, 5)
            X = loop.initial_state() + rng.normal(scale=0.1,
                                                  size=sysm.nstates)
            U = rng.normal(scale=0.3, size=sysm.ninputs)
            calls[0] = 0
            y, xn = fast.output_and_update(t, X, U)
            assert calls[0] == len(sysm.syslist)     # each block once
            np.testing.assert_allclose(y, sysm.output(t, X, U), rtol=1e-14,
                                       atol=1e-14)
            np.testing.assert_allclose(xn, sysm.dynamics(t, X, U),
                                       rtol=1e-14, atol=1e-13)
            assert calls[0] > 4 * len(sysm.syslist)  # python-control sweeps


@pytest.fixture
def network_cases(paper_scenario, paper_fmu, tmp_path):
    net = paper_scenario.network
    loops = [net.with_plants({"A3": str(paper_fmu)}).sampled_loop(H),
             net.closed_loop()]
    yield loops
    for loop in loops:
        loop.close()


def test_sampled_loop_with_cs_plant_is_python_controls(paper_scenario,
                                                       paper_fmu, tmp_path,
                                                       monkeypatch):
    """A sampled loop with a Co-Simulation plant (which only steps in
    order, so is compared over whole runs): one pass and python-control's
    sweeps give the same run bit for bit."""
    from masndo.loop.sampled import CoSimulationPlant
    net = paper_scenario.network.with_plants(
        {"A3": CoSimulationPlant(paper_fmu, tempdir=tmp_path)})
    with net.sampled_loop(H) as loop:
        fast = masndo.simulate(loop, horizon=0.05, dt=H, t_after=0.01)
    monkeypatch.setattr(sys.modules["masndo.loop.simulate"], "_one_pass",
                        lambda lp: None)
    with net.sampled_loop(H) as loop:
        plain = masndo.simulate(loop, horizon=0.05, dt=H, t_after=0.01)
    assert np.array_equal(fast.response.outputs, plain.response.outputs)


def test_unknown_blocks_count_as_feedthrough():
    """A block masndo does not know is taken to pass every input through
    (safe); masndo's own blocks are probed or declare it."""
    import control as ct
    from masndo.blocks.feedthrough import direct_feedthrough
    mine = ct.nlsys(lambda t, x, u, p: -x, lambda t, x, u, p: x,
                    states=1, inputs=["a", "b"], outputs=["y"], name="m")
    assert direct_feedthrough(mine) == {"a", "b"}
    net = masndo.load_scenario("paper").network
    blocks = net.agent_blocks(0)
    assert direct_feedthrough(blocks["plant"]) == {
        "d1[0]", "d1[1]", "d2[0]", "d2[1]"}
    ndo = blocks["ndo2"]         # Dhat = eta + L x^2 + p: x^2 only, not u
    assert direct_feedthrough(ndo) == {"x2[0]", "x2[1]"}


def test_self_feeding_block_is_an_algebraic_loop():
    """A block whose output feeds its own feedthrough input has no
    evaluation order."""
    import control as ct
    from masndo.blocks.feedthrough import evaluation_order
    blk = ct.ss([], [], [], [[0.5, 1.0]], inputs=["a", "r"], outputs=["y"],
                name="A")
    src = ct.ss([], [], [], [[1.0]], inputs=["w"], outputs=["r"], name="S")
    assert evaluation_order([blk, src], [[("A", "a"), ("A", "y")],
                                         [("A", "r"), ("S", "r")]]) is None
    assert [s.name for s in evaluation_order(
        [blk, src], [[("A", "r"), ("S", "r")]])] == ["S", "A"]


def test_feedthrough_cycle_is_refused():
    import control as ct
    a = ct.nlsys(None, lambda t, x, u, p: u, inputs=["a"], outputs=["b"],
                 name="A", dt=0.1)
    b = ct.nlsys(None, lambda t, x, u, p: 0.5 * u, inputs=["b"],
                 outputs=["a"], name="B", dt=0.1)
    loop = ct.interconnect([a, b], connections=[["A.a", "B.a"],
                                                ["B.b", "A.b"]],
                           outlist=["A.b"], outputs=["y"], dt=0.1)
    from masndo.loop.onepass import AlgebraicLoopError, one_pass_or_none
    with pytest.raises(AlgebraicLoopError, match="algebraic loop") as info:
        OnePass(loop)
    assert isinstance(info.value, ValueError)
    assert repr(loop.name) in str(info.value)
    assert one_pass_or_none(loop) is None       # python-control's sweeps



def test_continuous_simulation_is_python_controls(paper_scenario,
                                                  monkeypatch):
    """`simulate` of a continuous loop runs python-control's
    input_output_response with the one-pass evaluator: the same trajectory
    bit for bit as with python-control's own sweeps, and the system is
    left as it was."""
    simulate_module = sys.modules["masndo.loop.simulate"]
    with paper_scenario.network.closed_loop() as loop:
        fast = masndo.simulate(loop, horizon=0.5, dt=0.01)
        assert "_rhs" not in vars(loop.system)          # restored
        assert "_out" not in vars(loop.system)
        monkeypatch.setattr(simulate_module, "_one_pass", lambda lp: None)
        plain = masndo.simulate(loop, horizon=0.5, dt=0.01)
    assert np.array_equal(fast.response.states, plain.response.states)
    assert np.array_equal(fast.response.outputs, plain.response.outputs)
