"""Swapping an agent's plant (the mechanism; FMU plants in test_fmu_swap)."""

import numpy as np
import control as ct
import pytest

import masndo
from masndo.blocks import plant_block
from masndo.blocks.external_plant import check_plant
from masndo.errors import GraphError, ScenarioError
from masndo.models import get_model

HORIZON = 0.3


@pytest.fixture(scope="module")
def scenario():
    return masndo.load_scenario("paper")


@pytest.fixture(scope="module")
def native(scenario):
    return masndo.simulate(scenario.network, horizon=HORIZON, dt=0.01)


def _swapped(scenario, plants):
    return scenario.network.with_plants(plants)


def _bare_plant(model, name="bare", drop_inputs=(), drop_states=0):
    """The model's plant written by hand as a python-control system without
    the D outputs (so the loop must supply D = d)."""
    cm = model.compile()
    n, m, s = model.n, model.m, model.s
    states = [f"x{q}[{l}]" for q in range(1, n + 1) for l in range(m)]
    states = states[:len(states) - drop_states]
    inputs = [f"u[{k}]" for k in range(s)] + [
        f"d{q}[{l}]" for q in range(1, n + 1) for l in range(m)]
    inputs = [v for v in inputs if v not in drop_inputs]
    return ct.nlsys(lambda t, x, u, p: cm.rhs(x, u[:s], u[s:]),
                    lambda t, x, u, p: x, inputs=inputs, states=states,
                    outputs=states, name=name)


def test_swapping_in_the_native_plant_changes_nothing(scenario, native):
    model = get_model("paper")
    res = masndo.simulate(_swapped(scenario, {"A2": plant_block(model)}),
                          horizon=HORIZON, dt=0.01)
    np.testing.assert_array_equal(res.response.outputs,
                                  native.response.outputs)


def test_a_plant_without_D_outputs_reports_D_as_d(scenario, native):
    # The paper's model has no uncertainty, so D = d exactly.
    model = get_model("paper")
    res = masndo.simulate(_swapped(scenario, {"A3": _bare_plant(model)}),
                          horizon=HORIZON, dt=0.01)
    assert "A3_compound" in [s.name for s in
                             res.loop.system.syslist]
    for q in (1, 2):
        np.testing.assert_allclose(res.agent_signal("A3", f"D{q}"),
                                   native.agent_signal("A3", f"D{q}"),
                                   rtol=0, atol=1e-12)
    np.testing.assert_allclose(res.agent_signal("A3", "y"),
                               native.agent_signal("A3", "y"),
                               rtol=0, atol=1e-12)


def test_swapped_states_start_at_x0_whatever_their_order(scenario, native):
    model = get_model("paper")
    cm = model.compile()
    order = [2, 0, 3, 1]            # x2[0], x1[0], x2[1], x1[1]
    names = [f"x{q}[{l}]" for q in (1, 2) for l in (0, 1)]
    perm = [names[k] for k in order]
    inv = np.argsort(order)
    shuffled = ct.nlsys(
        lambda t, x, u, p: cm.rhs(x[inv], u[:2], u[2:])[order],
        lambda t, x, u, p: x[inv],
        inputs=["u[0]", "u[1]", "d1[0]", "d1[1]", "d2[0]", "d2[1]"],
        states=perm, outputs=names, name="shuffled")
    res = masndo.simulate(_swapped(scenario, {"A1": shuffled}),
                          horizon=HORIZON, dt=0.01)
    np.testing.assert_allclose(res.agent_signal("A1", "y"),
                               native.agent_signal("A1", "y"),
                               rtol=1e-6, atol=1e-8)


@pytest.mark.parametrize("kwargs, needle", [
    (dict(drop_inputs=("u[1]",)), "missing input(s) ['u[1]']"),
    (dict(drop_inputs=("d2[0]", "d2[1]")), "missing input(s) ['d2[0]', "
                                           "'d2[1]']"),
    (dict(drop_states=1), "missing output(s) ['x2[1]']"),
])
def test_mismatched_plants_are_refused_naming_each_variable(scenario, kwargs,
                                                            needle):
    bad = _bare_plant(get_model("paper"), **kwargs)
    with pytest.raises(ValueError) as exc:
        _swapped(scenario, {"A2": bad}).closed_loop()
    assert needle in str(exc.value)
    assert "A2" in str(exc.value)


def test_wrong_n_and_extra_inputs_are_named():
    arm = get_model("arm")            # n = 3: wrong for the paper's agents
    problems = check_plant(plant_block(arm, "p"), get_model("paper"), "A1")
    text = "\n".join(problems)
    assert "unexpected output(s)" in text and "x3[0]" in text
    assert "input(s) ['d3[0]', 'd3[1]'] that the loop cannot drive" in text
    assert "6 states where model 'paper' (n=2, m=2) has n*m = 4" in text


def test_plants_for_unknown_agents_are_refused(scenario):
    with pytest.raises(GraphError, match=r"no agent\(s\) \['A9'\]"):
        _swapped(scenario, {"A9": plant_block(get_model("paper"))})


def test_scenario_fmu_key_is_a_path_relative_to_the_file(tmp_path):
    text = masndo.io.scenario.shipped_scenario("paper").read_text()
    text = text.replace('name = "A2"\n', 'name = "A2"\nfmu = "plants/a2.fmu"\n')
    path = tmp_path / "swap.toml"
    path.write_text(text)
    sc = masndo.load_scenario(path)
    assert sc.network.agents[1].plant == str(tmp_path / "plants" / "a2.fmu")
    assert all(a.plant is None for i, a in enumerate(sc.network.agents)
               if i != 1)
    path.write_text(text.replace('fmu = "plants/a2.fmu"', "fmu = 3"))
    with pytest.raises(ScenarioError, match=r"`agents\[1\] \(A2\)\.fmu` must "
                                            r"be a path"):
        masndo.load_scenario(path)


def test_a_discrete_plant_is_refused_by_the_continuous_loop(scenario):
    model = get_model("paper")
    sampled = ct.sample_system(ct.ss(-np.eye(4), np.ones((4, 6)), np.eye(4),
                                     0, inputs=plant_block(model).input_labels,
                                     states=4,
                                     outputs=plant_block(model).state_labels),
                               0.01)
    with pytest.raises(ValueError, match="discrete-time.*sampled_loop"):
        _swapped(scenario, {"A2": sampled}).closed_loop()
