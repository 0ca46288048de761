"""Scenario files: the shipped paper.toml is Table 1, and every refusal
names the key, the rule and what was found."""

import copy
import tomllib

import numpy as np
import pytest

import masndo
from masndo import ScenarioError
from masndo.io.scenario import parse_scenario, shipped_scenario


@pytest.fixture(scope="module")
def paper_data():
    with open(shipped_scenario("paper"), "rb") as f:
        return tomllib.load(f)


def refused(data, mutate):
    d = copy.deepcopy(data)
    mutate(d)
    with pytest.raises(ScenarioError) as info:
        parse_scenario(d, origin="bad.toml")
    msg = str(info.value)
    assert msg.startswith("bad.toml")
    return msg


# -- the shipped scenario -----------------------------------------------------

def test_paper_toml_is_table_1(paper_scenario):
    """Values from docs/theory.md (Section 3, Table 1), spot-checked."""
    sc = paper_scenario
    net = sc.network
    assert net.names == ["A1", "A2", "A3", "A4"]
    assert net.protocol == "corrected" and net.use_ndo is True
    np.testing.assert_array_equal(
        net.topology.A, [[0, 1, 0, 0], [1, 0, 1, 0], [0, 1, 0, 1],
                         [0, 0, 1, 0]])
    np.testing.assert_array_equal(net.topology.h, [0, 1, 0, 0])
    x0 = {"A1": [0.4, 0, 0.3, 0], "A2": [0.3, 0.2, 0, 0],
          "A3": [0.3, 0.2, 0.5, 0], "A4": [0.3, 0.2, 0.2, 0]}
    for name, ag in zip(net.names, net.agents):
        assert ag.model.name == "paper"
        np.testing.assert_array_equal(ag.x0, x0[name])
        np.testing.assert_array_equal(ag.C[0], 100 * np.eye(2))
        np.testing.assert_array_equal(ag.C[1], 10 * np.eye(2))
        np.testing.assert_array_equal(ag.tau[0], [0.02, 0.02])
    a1, a4 = net.agents[0], net.agents[3]
    xbar = np.array([0.7, -0.4])
    np.testing.assert_allclose(a1.ndo[0].P(xbar), 0.8 * xbar + [0.3, 0.1])
    np.testing.assert_allclose(a1.ndo[1].P(xbar), 0.8 * xbar)
    np.testing.assert_allclose(a4.ndo[0].P(xbar), xbar + [0.3, 0])
    np.testing.assert_allclose(net.agents[1].ndo[0].P(xbar), xbar)
    for t in (0.0, 1.3, 7.9):
        d1, d4 = a1.disturbance, a4.disturbance
        assert d1[0][0](t) == pytest.approx(0.3 * np.cos(0.5 * t), abs=1e-15)
        assert d1[1][0](t) == pytest.approx(0.8 * np.sin(0.5 * t), abs=1e-15)
        # the second D^1 entry of A4 (printed D_41^1, it is D_42^1)
        assert d4[0][1](t) == pytest.approx(0.2 * np.cos(0.2 * t), abs=1e-15)
        assert d4[1][0](t) == pytest.approx(0.6 * np.sin(0.7 * t), abs=1e-15)
        assert net.agents[2].disturbance[1][1](t) == pytest.approx(
            0.3 * np.cos(0.2 * t), abs=1e-15)
        assert net.leader[0](t) == pytest.approx(np.sin(0.5 * t), abs=1e-15)
        assert net.leader[1](t) == pytest.approx(np.cos(0.5 * t), abs=1e-15)
    assert sc.simulation == {"horizon": 20.0, "dt": 0.01, "method": "RK45",
                             "rtol": 1e-6, "atol": 1e-8, "t_after": 3.0}


def test_with_options_changes_only_protocol_and_ndo(paper_scenario):
    sc = paper_scenario.with_options(protocol="paper", use_ndo=False)
    assert sc.network.protocol == "paper" and sc.network.use_ndo is False
    assert paper_scenario.network.protocol == "corrected"
    np.testing.assert_array_equal(sc.network.agents[2].x0,
                                  paper_scenario.network.agents[2].x0)


# -- every refusal, one test each ---------------------------------------------

def test_unknown_key(paper_data):
    msg = refused(paper_data, lambda d: d["simulation"].update(horizn=5.0))
    assert "`simulation.horizn` unknown key (known: atol, dt, horizon, max_state, " \
        "max_steps, method, rtol, t_after); found 5.0; did you mean `horizon`?" in msg


def test_wrong_type(paper_data):
    msg = refused(paper_data, lambda d: d["simulation"].update(horizon="20"))
    assert "`simulation.horizon` must be a number > 0, not a string; found " \
        "'20'; write 20 without quotes" in msg


def test_missing_required_key(paper_data):
    msg = refused(paper_data, lambda d: d["agents"][2].pop("x0"))
    assert "`agents[2] (A3).x0` is required" in msg and "found" not in msg


def test_bad_protocol(paper_data):
    msg = refused(paper_data, lambda d: d.update(protocol="papr"))
    assert "`protocol` must be one of ['corrected', 'leader_observer', " \
        "'paper']; found 'papr'; did you mean `paper`?" in msg


def test_bad_sinusoid(paper_data):
    def mutate(d):
        d["agents"][1]["disturbance"][0][1][0]["basis"] = "tan"
    msg = refused(paper_data, mutate)
    assert "`agents[1] (A2).disturbance[0][1][0].basis` must be one of " \
        "['sin', 'cos']; found 'tan'" in msg


def test_bad_x0_length(paper_data):
    msg = refused(paper_data, lambda d: d["agents"][3].update(x0=[1, 2, 3]))
    assert "`agents[3] (A4).x0` must have n*m = 4 entries for model 'paper' " \
        "(n = 2, m = 2); found 3 entries" in msg


def test_bad_gain_shape(paper_data):
    msg = refused(paper_data,
                  lambda d: d["agents"][0].update(C=[[1.0, 2.0, 3.0], 10]))
    assert "`agents[0] (A1).C[0]` must be a scalar, a length-2 vector or a " \
        "(2, 2) matrix, not of shape (3,); found [1.0, 2.0, 3.0]" in msg


def test_unknown_model(paper_data):
    msg = refused(paper_data, lambda d: d["agents"][1].update(model="robot"))
    assert "`agents[1] (A2).model` unknown model (known: arm, " \
        "arm_coulomb, flexible_joint, hard_stop, overactuated, paper); " \
        "found 'robot'" in msg


def test_dt_greater_than_horizon(paper_data):
    msg = refused(paper_data, lambda d: d["simulation"].update(dt=30.0))
    assert "`simulation.dt`" in msg and "must not exceed" in msg \
        and "`simulation.horizon` = 20;" in msg and "found 30.0" in msg


def test_invalid_toml(tmp_path):
    path = tmp_path / "broken.toml"
    path.write_text('name = "x"\n[graph\nadjacency = [[0]]\n')
    with pytest.raises(ScenarioError) as info:
        masndo.load_scenario(path)
    msg = str(info.value)
    assert str(path) in msg and "not valid TOML" in msg and "line 2" in msg


def test_missing_file(tmp_path):
    path = tmp_path / "nowhere.toml"
    with pytest.raises(ScenarioError) as info:
        masndo.load_scenario(path)
    assert str(path) in str(info.value) and "no such file" in str(info.value)


def test_all_problems_reported_at_once(paper_data):
    def mutate(d):
        d.update(protocol="x", ndo="yes")
        d["simulation"]["rtol"] = -1
    d = copy.deepcopy(paper_data)
    mutate(d)
    with pytest.raises(ScenarioError) as info:
        parse_scenario(d, origin="bad.toml")
    keys = [p.split("`")[1] for p in info.value.problems]
    assert keys == ["protocol", "ndo", "simulation.rtol"]


# -- errors found only once the model is known, still with their key ----------

def test_bad_tau_is_refused_when_loading(paper_data):
    msg = refused(paper_data, lambda d: d["agents"][0].update(tau=-0.1))
    assert "`agents[0] (A1).tau` must be > 0 (every entry); found -0.1" in msg


def test_unknown_model_parameter_is_refused_when_loading(paper_data):
    msg = refused(paper_data,
                  lambda d: d["agents"][2].update(params={"cc": 1.0}))
    assert "`agents[2] (A3).params.cc` unknown parameter of model 'paper' " \
        "(known: c); found 1.0; did you mean `c`?" in msg


def test_bad_Dhat0_is_refused_when_loading(paper_data):
    msg = refused(paper_data,
                  lambda d: d["agents"][0].update(Dhat0=[0.1, 0.2, 0.3]))
    assert "`agents[0] (A1).Dhat0` must hold n*m = 4 numbers (levels 1..2, " \
        "2 each) for model 'paper' (n = 2, m = 2); found [0.1, 0.2, 0.3]" \
        in msg
