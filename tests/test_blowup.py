"""A loop that blows up is refused on every engine, soon, by the watchdog
of `masndo.loop.simulate` (its module docstring), and a healthy run is not
touched by it.

The bad scenario is the paper's with ``[defaults] C = [1e6, 1e6]`` and
``tau = 1``: C^1 = 1e6 makes RK45's stability bound hold its steps near
3e-6 s, so the 20 s run would take millions of steps (it blows up at about
3.85 s, after tens of millions of evaluations).  The oracles are counts and
times, never wall-clock: the pace rule must stop it once `STEP_WINDOW`
steps have covered less than ``STEP_WINDOW * horizon / max_steps`` of
simulated time, so the error comes before that time, with the evaluations
of about `STEP_WINDOW` steps.
"""

import math
import subprocess
import sys
import tomllib
import types

import numpy as np
import pytest

import masndo
from masndo.errors import SimulationError
from masndo.io.scenario import parse_scenario, shipped_scenario
from masndo.loop import simulate as simulate_module
from masndo.loop.simulate import STEP_WINDOW, STEPS_PER_SECOND

#: the default budget's mean step (s), below which the pace rule fires
BUDGET_STEP = 1.0 / STEPS_PER_SECOND
#: RK45 makes 6 evaluations a step; rejected steps cost 6 more each, and
#: the pace rule fires at the STEP_WINDOW-th step: at most twice that
MAX_EVALUATIONS = 2 * 6 * STEP_WINDOW


def _blow_up_text():
    """The paper scenario's file with the two [defaults] lines changed."""
    text = shipped_scenario("paper").read_text()
    lines = text.splitlines()
    at = lines.index("[defaults]")
    for k in range(at, len(lines)):
        if lines[k].startswith("C = "):
            lines[k] = "C = [1e6, 1e6]"
        elif lines[k].startswith("tau = "):
            lines[k] = "tau = 1.0"
    out = "\n".join(lines) + "\n"
    doc = tomllib.loads(out)
    assert doc["defaults"]["C"] == [1e6, 1e6] and doc["defaults"]["tau"] == 1
    return out


@pytest.fixture(scope="module")
def blow_up():
    return parse_scenario(tomllib.loads(_blow_up_text()),
                          origin="blow_up.toml", base_dir=".")


def _assert_stopped_early(err, evaluations=None):
    assert isinstance(err, SimulationError)
    assert "step size" in str(err) and "collapsed" in str(err)
    assert f"t = {err.time:.6g} s" in str(err)
    assert "method='Radau'" in str(err) and "max_steps" in str(err)
    # the pace rule: STEP_WINDOW steps under the budget's mean step
    assert 0 < err.time < STEP_WINDOW * BUDGET_STEP
    if evaluations is not None:
        assert 6 * STEP_WINDOW <= evaluations <= MAX_EVALUATIONS


def _counting_one_pass(monkeypatch):
    """simulate's one-pass evaluator, its updates counted."""
    calls = [0]
    real = simulate_module._one_pass

    def counted(loop):
        fast = real(loop)

        def update(t, x, u):
            calls[0] += 1
            return fast.update(t, x, u)
        return types.SimpleNamespace(update=update, output=fast.output,
                                     output_and_update=None)
    monkeypatch.setattr(simulate_module, "_one_pass", counted)
    return calls


def test_interconnect_refuses_the_blow_up(blow_up, monkeypatch):
    """...and the closed loop is left with its own functions."""
    calls = _counting_one_pass(monkeypatch)
    with blow_up.network.closed_loop() as loop:
        with pytest.raises(SimulationError) as info:
            masndo.simulate(loop, **blow_up.simulation)
        assert "_rhs" not in vars(loop.system)
        assert "_out" not in vars(loop.system)
    _assert_stopped_early(info.value, calls[0])


def test_scenario_run_refuses_the_blow_up_on_both_engines(blow_up):
    for engine in ("interconnect", "fused"):
        with pytest.raises(SimulationError) as info:
            blow_up.run(engine=engine)
        _assert_stopped_early(info.value)


@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_fused_refuses_the_blow_up(blow_up, backend, monkeypatch):
    from masndo.fast.fused import FusedLoop
    fused = FusedLoop(blow_up.network, backend=backend)
    calls = None
    if backend == "numpy":
        calls = [0]
        rhs = fused.rhs

        def counted(t, X):
            calls[0] += 1
            return rhs(t, X)
        monkeypatch.setattr(fused, "rhs", counted)
    with pytest.raises(SimulationError) as info:
        fused.simulate(**blow_up.simulation)
    _assert_stopped_early(info.value, calls and calls[0])


def test_fused_refuses_the_blow_up_with_scipys_solvers(blow_up):
    """DOP853 through solve_ivp (the compiled right-hand side): the same
    watchdog on the solver's event hook."""
    from masndo.fast.fused import FusedLoop
    fused = FusedLoop(blow_up.network)
    with pytest.raises(SimulationError) as info:
        fused.simulate(**{**blow_up.simulation, "method": "DOP853"})
    assert "collapsed" in str(info.value)
    assert 0 < info.value.time < STEP_WINDOW * BUDGET_STEP


def test_batch_refuses_the_blow_up(blow_up):
    from masndo.fast.batch import simulate_batch
    with pytest.raises(SimulationError) as info:
        simulate_batch([blow_up.network, blow_up.network],
                       **blow_up.simulation)
    _assert_stopped_early(info.value)
    assert "the batch" in str(info.value)


def test_sampled_loop_refuses_the_blow_up(blow_up):
    """At a fixed step h = 1e-3 the sampled loop's state leaves max_state
    within a few samples: refused at the first sample beyond it."""
    h = 1e-3
    with blow_up.network.sampled_loop(h) as loop:
        with pytest.raises(SimulationError, match="sampled loop blew up") \
                as info:
            masndo.simulate(loop, horizon=1.0, dt=0.01, t_after=0.5)
    k = round(info.value.time / h)
    assert info.value.time == pytest.approx(k * h, abs=1e-12)
    assert 0 < k < 50


def test_a_smaller_budget_stops_sooner_and_the_budget_is_a_setting(
        blow_up):
    """max_steps sets the mean step of the pace rule: a budget of
    2e4 steps for 20 s (1e-3 s a step) stops the run before 1000 steps
    have covered 1 s; math.inf turns the rule off (the collapse rule
    stays), which the blow-up would not survive either, so only the
    setting's validation is checked for it."""
    from masndo.fast.fused import FusedLoop
    with pytest.raises(SimulationError) as info:
        FusedLoop(blow_up.network).simulate(**blow_up.simulation,
                                            max_steps=20_000)
    assert "max_steps = 20000" in str(info.value)
    assert 0 < info.value.time < STEP_WINDOW * 20.0 / 20_000
    with pytest.raises(ValueError, match="`max_steps` must be a whole"):
        masndo.simulate(blow_up.network, max_steps=0.5)


def test_the_budget_is_a_scenario_key():
    """``[simulation] max_steps`` reaches the watchdog: the healthy paper
    loop (1,533 steps over 20 s) given a budget of 300 steps is stopped by
    the pace rule, and the message names the key to raise."""
    doc = tomllib.loads(shipped_scenario("paper").read_text())
    doc["simulation"]["max_steps"] = 300
    sc = parse_scenario(doc)
    assert sc.simulation["max_steps"] == 300
    with pytest.raises(SimulationError, match=r"max_steps = 300 allows.*"
                                              r"simulation\.max_steps"):
        sc.run(engine="fused")


def test_the_cli_refuses_the_blow_up_in_one_line(tmp_path):
    path = tmp_path / "blow_up.toml"
    path.write_text(_blow_up_text())
    r = subprocess.run([sys.executable, "-m", "masndo", "simulate",
                        str(path), "--out", str(tmp_path / "out"),
                        "--quiet"], capture_output=True, text=True,
                       timeout=600)
    assert r.returncode == 2, r.stderr
    assert "Traceback" not in r.stderr
    assert "collapsed at t = " in r.stderr
    assert not (tmp_path / "out").exists()


# -- a healthy run is not touched --------------------------------------------

def _watchdog_off(monkeypatch):
    monkeypatch.setattr(simulate_module, "COLLAPSE_ULPS", 0)
    return dict(max_steps=math.inf)


def test_the_paper_run_is_unchanged_by_the_watchdog(run_corrected_ndo,
                                                    paper_scenario,
                                                    monkeypatch):
    """The session's 20 s paper run (watchdog on, default budget) equals,
    bit for bit, the same run with both rules off; it took a small part of
    its budget."""
    sim = paper_scenario.simulation
    off = masndo.simulate(paper_scenario.network, **sim,
                          **_watchdog_off(monkeypatch))
    on = run_corrected_ndo
    assert np.array_equal(on.response.states, off.response.states)
    assert np.array_equal(on.response.outputs, off.response.outputs)
    assert on.settings["steps"] == off.settings["steps"]
    assert on.settings["steps"] < STEPS_PER_SECOND * sim["horizon"] / 20


@pytest.mark.parametrize("backend, method", [("numba", "RK45"),
                                             ("numpy", "RK45"),
                                             ("numba", "LSODA")])
def test_fused_paper_runs_are_unchanged_by_the_watchdog(
        paper_scenario, monkeypatch, backend, method):
    from masndo.fast.fused import FusedLoop
    fused = FusedLoop(paper_scenario.network, backend=backend)
    sim = {**paper_scenario.simulation, "horizon": 5.0, "method": method}
    on = fused.simulate(**sim)
    off = fused.simulate(**sim, **_watchdog_off(monkeypatch))
    assert np.array_equal(on.response.states, off.response.states)
    assert np.array_equal(on.response.outputs, off.response.outputs)
    assert on.settings["rhs_evaluations"] == off.settings["rhs_evaluations"]
    assert on.settings["steps"] == off.settings["steps"] > 0


@pytest.mark.parametrize("method", ["RK45", "DOP853", "Radau", "BDF",
                                    "LSODA"])
def test_the_advice_fits_the_method_in_use(method):
    """A run that already uses a stiff method is not told to use one; an
    explicit one is told how, in Python and in a scenario file."""
    from masndo.loop.simulate import (STIFF_METHODS, collapse_error,
                                      pace_error)
    for err in (pace_error("the loop", 1.0, 1e-9, 1e-4, 1e5, method),
                collapse_error("the loop", 1.0, 1e-15, method)):
        text = str(err)
        if method in STIFF_METHODS:
            assert f"already a stiff one ({method})" in text
            assert "method='Radau'" not in text
        else:
            assert "method='Radau'" in text and \
                '`method = "Radau"` under [simulation]' in text


def test_a_sampled_grid_too_large_is_refused_before_it_is_allocated():
    """A sampled loop built in Python at h = 1e-9 s over 20 s (2e10
    samples) is refused with a ResourceError naming the samples, before
    any sample grid is allocated (it would need 160 GB per row)."""
    from masndo.errors import ResourceError
    sc = masndo.load_scenario("paper")
    with sc.network.sampled_loop(1e-9) as loop:
        with pytest.raises(ResourceError, match="samples"):
            masndo.simulate(loop, horizon=20.0, dt=0.01)
