"""The compiled sampled loop (`masndo.fast.compiled.sampled`) against the
block path (`Network.sampled_loop` simulated by `masndo.simulate` on its
blocks) and against one sample step written here in numpy from the
continuous blocks (outputs at t_k, then RK4 with held inputs for the plant
and the observers and the exact zero-order hold of the filters).

- `test_same_samples_as_the_blocks`: the paper loop over 0.3 s at h = 1 ms,
  substeps 1 and 2, with params and with an input U: outputs, states,
  inputs, times, labels equal to 1e-12 (relative to each signal's largest
  magnitude, at least 1: ``u`` is ~100, and its rounding differences of
  1e-12 where it crosses zero are not relative errors of 1e-12), the
  metrics and the message counts alike;
- `test_one_sample_step_against_numpy`: one step from x0 against the numpy
  step of the continuous blocks;
- `test_imperfect_communication`: delays, losses, noise (white and
  band-limited) and the trigger, against the blocks;
- engine selection (`sampled_engine`) and refusals by name;
- `test_sample_study_runs_compiled`: a study's sampled row is compiled,
  with the block path's metrics;
- slow: the paper protocol with NDO off and a saturated input (one more
  structure to compile).
"""

from dataclasses import replace

import numpy as np
import pytest
from scipy.linalg import expm

import masndo
from masndo.errors import SettingsError
from masndo.fast.compiled.sampled import CompiledSampledLoop, unsupported
from masndo.loop.communication import Communication
from masndo.loop.sampled import COMPILED_FROM, sampled_engine

H = 1e-3
HORIZON = 0.3
SETTINGS = dict(horizon=HORIZON, dt=0.01, t_after=0.1)


@pytest.fixture(scope="module")
def network():
    return masndo.load_scenario("paper").network


def _close(a, b, tol=1e-12):
    """Equal to `tol` relative to each signal's largest magnitude (at
    least 1): a row of a (signals, times) array, or each entry of a
    vector."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    assert a.shape == b.shape
    scale = np.maximum(1.0, np.abs(b).max(axis=-1, keepdims=True)
                       if b.ndim == 2 else np.abs(b))
    err = np.max(np.abs(a - b) / scale) if a.size else 0.0
    assert err <= tol, err


def _run(loop, engine, **settings):
    """`masndo.simulate` of a sampled loop on `engine` (its ``engine``)."""
    loop.engine = engine
    return masndo.simulate(loop, **settings)


def _same(fast, slow):
    assert fast.settings["engine"] == "compiled"
    assert "engine" not in slow.settings
    assert fast.labels == slow.labels
    assert list(fast.response.state_labels) == list(
        slow.response.state_labels)
    assert list(fast.response.input_labels) == list(
        slow.response.input_labels)
    np.testing.assert_array_equal(fast.time, slow.time)
    _close(fast.response.outputs, slow.response.outputs)
    _close(fast.response.states, slow.response.states)
    _close(fast.response.inputs, slow.response.inputs)
    assert fast.messages == slow.messages
    assert fast.metrics.keys() == slow.metrics.keys()
    for k, v in slow.metrics.items():
        if v is None:           # e.g. no settling within a short run
            assert fast.metrics[k] is None, k
        else:
            _close(fast.metrics[k], v)


@pytest.mark.parametrize("case", [
    dict(substeps=1),
    dict(substeps=2, params={"tau1": 0.03, "A2_C1": 80.0}),
    dict(substeps=1, U=0.05),
])
def test_same_samples_as_the_blocks(network, case):
    case = dict(case)
    substeps = case.pop("substeps")
    with network.sampled_loop(H, substeps) as loop:
        slow = _run(loop, "interconnect", **SETTINGS,
                               **case)
        fast = _run(loop, "fused", **SETTINGS, **case)
    _same(fast, slow)
    assert fast.loop is slow.loop                 # the same accessors
    if case.get("U"):
        assert np.all(fast.response.inputs == case["U"])


@pytest.mark.parametrize("comm", [
    Communication(delay=2, loss=0.1, noise=0.01, trigger=0.01,
                  trigger_rel=0.1, seed=3),
    Communication(delay={("A1", "A2"): 3, ("A3", "A4"): 1}, noise=0.02,
                  noise_bandwidth=20.0),
])
def test_imperfect_communication(network, comm):
    """Delays (one for all edges, or per edge), losses, white and
    band-limited noise and the trigger: the same samples, the senders'
    and channels' states and the message counts as the blocks'."""
    with network.sampled_loop(H, communication=comm) as loop:
        slow = _run(loop, "interconnect", **SETTINGS)
        fast = _run(loop, "fused", **SETTINGS)
        assert isinstance(sampled_engine(loop, "auto", 100.0),
                          CompiledSampledLoop)
    _same(fast, slow)
    assert any("_channel_" in lab for lab in fast.response.state_labels)
    # the communication acted: fewer messages than an ideal network's
    assert fast.messages["delivered"] < fast.messages["edges"] * \
        fast.messages["samples"]


def test_one_sample_step_against_numpy(network):
    """x(h) from x0: outputs at t_0 from the continuous interconnect's
    signals, then each block advanced with its inputs held (RK4 of its
    own right-hand side; exp of the filters' [[A, B], [0, 0]] h)."""
    from masndo.blocks.generated import linear_matrices
    from masndo.loop.onepass import OnePass
    fast = CompiledSampledLoop(network, H, 2).simulate(horizon=H, dt=H)
    with network.closed_loop() as cl:
        sysm = cl.system
        x0 = cl.initial_state()
        ulist, _ = OnePass(sysm).signals(0.0, x0, np.zeros(sysm.ninputs))
        y0 = OnePass(sysm).output(0.0, x0, np.zeros(sysm.ninputs))
        x1 = np.empty_like(x0)
        for k, b in enumerate(sysm.syslist):
            if not b.nstates:
                continue
            xs = slice(sysm.state_offset[k], sysm.state_offset[k] +
                       b.nstates)
            u = ulist[sysm.input_offset[k]:sysm.input_offset[k] +
                      b.ninputs]
            lin = linear_matrices(b)
            if lin is not None:
                A, B = lin[0], lin[1]
                n, m = B.shape
                M = np.zeros((n + m, n + m))
                M[:n, :n], M[:n, n:] = A, B
                E = expm(M * H)
                x1[xs] = E[:n, :n] @ x0[xs] + E[:n, n:] @ u
                continue
            x, dt = x0[xs].copy(), H / 2

            def f(v):
                return np.asarray(b.updfcn(0.0, v, u, {}), dtype=float)
            for _ in range(2):
                k1 = f(x)
                k2 = f(x + dt / 2 * k1)
                k3 = f(x + dt / 2 * k2)
                k4 = f(x + dt * k3)
                x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            x1[xs] = x
        assert list(sysm.state_labels) == list(fast.response.state_labels)
    _close(fast.response.states[:, 0], x0)
    _close(fast.response.outputs[:, 0], y0)
    _close(fast.response.states[:, 1], x1)
    # the step is far larger than the tolerance: a check that could fail
    assert np.max(np.abs(x1 - x0)) > 1e-2


def test_auto_engine(network):
    """'auto' compiles long runs only, and falls back to the blocks where
    the compiled engine does not apply."""
    with network.sampled_loop(H) as loop:
        assert sampled_engine(loop, "auto", HORIZON) is None
        long = COMPILED_FROM * H / len(network.names)
        assert isinstance(sampled_engine(loop, "auto", long),
                          CompiledSampledLoop)
        assert sampled_engine(loop, "interconnect", long) is None
        res = masndo.simulate(loop, **SETTINGS)
        assert "engine" not in res.settings
    from masndo.blocks.plant import plant_block
    swapped = network.with_plants(
        {"A2": plant_block(network.agents[1].model, "A2_plant")})
    with swapped.sampled_loop(H) as loop:
        assert sampled_engine(loop, "auto", 100.0) is None
        with pytest.raises(SettingsError, match="agent A2 has a swapped"):
            _run(loop, "fused", **SETTINGS)


def test_refusals(network):
    with network.sampled_loop(H) as loop:
        with pytest.raises(SettingsError, match="`engine` must be one of"):
            _run(loop, "numba", **SETTINGS)
    swapped = network.with_agents(
        [replace(ag, plant="plant.fmu") if nm == "A2" else ag
         for nm, ag in zip(network.names, network.agents)])
    why = unsupported(swapped)
    assert why == ["agent A2 has a swapped plant (FMU or other system)"]
    with pytest.raises(SettingsError, match="agent A2 has a swapped plant"):
        CompiledSampledLoop(swapped, H)


def test_sample_study_runs_compiled(network, tmp_path):
    """A sample study's sampled row (the worker's `_run_one`) is a compiled
    run with the block path's metrics (at a step where the loop is
    stable: where it blows up, both engines blow up, their rounding
    differences amplified)."""
    from masndo.loop.metrics import METRIC_KEYS
    from masndo.studies import sample_study as study
    sc = study._with_simulation(masndo.load_scenario("paper"), horizon=3.2)
    kind, row = study._run_one(sc.source, sc.base_dir, sc.name, "sampled",
                               0.002, {}, 1, str(tmp_path / "run"))
    assert kind == "sampled" and row["engine"] == "compiled"
    assert row["status"] == "does not track"      # 3.2 s: not settled
    with network.sampled_loop(0.002) as loop:
        direct = _run(loop, "interconnect", horizon=3.2, dt=0.01)
    for k in METRIC_KEYS:
        if direct.metrics[k] is None:
            assert row[k] is None, k
        else:
            _close(row[k], direct.metrics[k])
    assert (tmp_path / "run" / "metrics.json").exists()


def _combined(network):
    """The paper protocol, NDO off and a saturated input: one more
    structure (one compilation) for all three."""
    net = masndo.load_scenario("paper").with_options(
        protocol="paper", use_ndo=False).network
    return net.with_agents([replace(ag, u_max=[3.0, 3.0])
                            for ag in net.agents])


@pytest.mark.slow
def test_paper_protocol_ndo_off_saturated(network):
    net = _combined(network)
    with net.sampled_loop(H) as loop:
        slow = _run(loop, "interconnect", **SETTINGS)
        fast = _run(loop, "fused", **SETTINGS)
    _same(fast, slow)
    # the bound is reached: a case that tests it
    u = np.vstack([fast.agent_signal(a, "u") for a in net.names])
    assert np.max(np.abs(u)) == pytest.approx(3.0, abs=1e-12)


def test_scenario_run_takes_the_engine_of_a_sampled_scenario():
    """`Scenario.run(engine=...)` on a scenario with [sampling] runs the
    sampled loop on that engine: the compiled and block runs agree."""
    sc = masndo.load_scenario("paper").with_options(step=H)
    fast = sc.run(engine="fused", **SETTINGS)
    slow = sc.run(engine="interconnect", **SETTINGS)
    _same(fast, slow)
