"""python-control ``params``: the gains and model parameters of a loop by
name, changed without rebuilding it (issue 15, item 6)."""

import numpy as np
import pytest

import masndo
from masndo.errors import SettingsError
from helpers import ring_network, rhs_and_output


@pytest.fixture(scope="module")
def loops():
    """The loop with its defaults, and the loop rebuilt with C^1 = 5 for
    every agent, tau^1 = 0.02 for A2 and the model parameter c = 0.2."""
    net = ring_network("paper", disturbance=True)
    other = ring_network("paper", disturbance=True)
    for a in other.agents:
        a.C[0] = 5.0 * np.eye(2)
        a.params = {"c": 0.2}
    other.agents[1].tau[0] = np.array([0.02, 0.02])
    other = other.with_agents(other.agents)
    return net.closed_loop(), other.closed_loop()


PARAMS = {"C1": 5.0, "A2_tau1": 0.02, "c": 0.2}


def test_loop_lists_its_parameters(loops):
    loop, _ = loops
    names = set(loop.params)
    for agent in ("A1", "A2", "A3"):
        assert {f"{agent}_C1", f"{agent}_C2", f"{agent}_tau1",
                f"{agent}_L1", f"{agent}_c"} <= names
    np.testing.assert_array_equal(loop.params["A2_C1"], 10.0 * np.eye(2))
    assert loop.params["A3_c"] == 0.1


def test_params_change_the_rhs_as_rebuilding_does(loops):
    import control as ct
    loop, rebuilt = loops
    X0 = rebuilt.initial_state()
    U = np.zeros(loop.system.ninputs)
    np.testing.assert_allclose(loop.initial_state(params=PARAMS), X0,
                               rtol=0, atol=1e-12)
    rng = np.random.default_rng(3)
    for _ in range(3):
        x = X0 + rng.normal(scale=0.1, size=X0.size)
        t = rng.uniform(0, 2)
        want = rhs_and_output(rebuilt.system, t, x, U)
        dx = loop.system.dynamics(t, x, U, params=PARAMS)
        y = loop.system.output(t, x, U, params=PARAMS)
        np.testing.assert_allclose(dx, want[0], rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(y, want[1], rtol=1e-12, atol=1e-12)
        base = rhs_and_output(loop.system, t, x, U)[0]
        assert np.abs(base - want[0]).max() > 1e-3     # params do matter
    # per-agent names set one agent only
    per_agent = {f"A{k}_C1": 5.0 for k in (1, 2, 3)}
    per_agent.update({"A2_tau1": 0.02, "A1_c": 0.2, "A2_c": 0.2,
                      "A3_c": 0.2})
    np.testing.assert_allclose(
        loop.system.dynamics(0.4, X0, U, params=per_agent),
        rhs_and_output(rebuilt.system, 0.4, X0, U)[0], rtol=1e-12,
        atol=1e-12)
    L1 = ct.linearize(loop.system, X0, U, params=PARAMS)
    L2 = ct.linearize(rebuilt.system, X0, U)
    np.testing.assert_allclose(L1.A, L2.A, rtol=1e-9, atol=1e-9)


def test_simulate_with_params_is_the_rebuilt_run(loops):
    loop, rebuilt = loops
    r1 = masndo.simulate(loop, horizon=0.3, dt=0.05, params=PARAMS)
    r2 = masndo.simulate(rebuilt, horizon=0.3, dt=0.05)
    np.testing.assert_allclose(r1.response.outputs, r2.response.outputs,
                               rtol=0, atol=1e-9)


def test_unknown_and_doubled_names_are_refused_together(loops):
    loop, _ = loops
    with pytest.raises(SettingsError) as err:
        masndo.simulate(loop, horizon=0.1,
                        params={"C9": 1.0, "C1": 2.0, "A1_C1": 3.0})
    msg = str(err.value)
    assert "'C9' is not a parameter of this loop" in msg
    assert "'C1' (every agent) and ['A1_C1'] (one agent) are both given" \
        in msg
    assert isinstance(err.value, ValueError)


def test_sampled_loop_takes_params():
    """The sampled loop (the filters' exact hold included) with params is
    the rebuilt sampled loop."""
    net = ring_network("paper", disturbance=True)
    other = ring_network("paper", disturbance=True)
    for a in other.agents:
        a.tau[0] = np.array([0.03, 0.03])
        a.C[1] = 6.0 * np.eye(2)
    other = other.with_agents(other.agents)
    with net.sampled_loop(0.002) as a, other.sampled_loop(0.002) as b:
        r1 = masndo.simulate(a, horizon=0.1, dt=0.01,
                             params={"tau1": 0.03, "C2": 6.0})
        r2 = masndo.simulate(b, horizon=0.1, dt=0.01)
        r0 = masndo.simulate(a, horizon=0.1, dt=0.01)
    np.testing.assert_allclose(r1.response.outputs, r2.response.outputs,
                               rtol=0, atol=1e-12)
    assert np.abs(r0.response.outputs - r2.response.outputs).max() > 1e-4


def test_event_plant_takes_model_params():
    """A model with events (the hard stop): its plant's parameters by name
    in the hybrid run, as rebuilding the agents with them."""
    net = ring_network("hard_stop", C=3.0)
    other = ring_network("hard_stop", C=3.0)
    for a in other.agents:
        a.params = {"b": 0.2}
    other = other.with_agents(other.agents)
    r1 = masndo.simulate(net, horizon=0.3, dt=0.05, params={"b": 0.2})
    r2 = masndo.simulate(other, horizon=0.3, dt=0.05)
    np.testing.assert_allclose(r1.response.outputs, r2.response.outputs,
                               rtol=0, atol=1e-9)
    assert r1.settings["engine"] == "hybrid"


def test_bad_values_are_refused_before_the_run(loops):
    loop, _ = loops
    with pytest.raises(SettingsError) as err:
        masndo.simulate(loop, horizon=0.1,
                        params={"A1_tau1": -1.0, "A3_C2": [[1, 2], [0, 1]],
                                "A2_c": "x"})
    msg = str(err.value)
    assert "params['A1_tau1']` must be > 0 (every entry); found -1.0" in msg
    assert "params['A3_C2']` must be symmetric" in msg
    assert "params['A2_c'] must be a number, got 'x'" in msg
