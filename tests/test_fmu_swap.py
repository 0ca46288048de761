"""Swapping exported FMUs into the closed loop, and proving the swap."""

import os
import subprocess
import sys
import tempfile

import numpy as np
import pytest

import masndo
from masndo.errors import FMUError
from masndo.fmu import export_fmu
from masndo.fmu.archive import UNZIP_PREFIX
from masndo.studies.verify import verify_swap


@pytest.fixture(scope="module")
def fmus(tmp_path_factory):
    d = tmp_path_factory.mktemp("fmus")
    out = {m: export_fmu(m, d / f"{m}.fmu") for m in ("paper", "arm")}
    # the paper's model with another constant: a plant that does not match
    out["paper_c1"] = export_fmu("paper", d / "paper_c1.fmu",
                                 params={"c": 1.0})
    return out


@pytest.fixture(scope="module")
def scenario():
    return masndo.load_scenario("paper")


@pytest.fixture
def private_tmp(tmp_path, monkeypatch):
    """Unzip folders go to a directory of this test's own, so that other
    processes' and other tests' FMU blocks cannot disturb the count."""
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    return tmp_path


def _unzip_folders(where):
    return {f for f in os.listdir(where) if f.startswith(UNZIP_PREFIX)}


def test_mixed_native_and_fmu_agents_match_the_native_loop(scenario, fmus,
                                                           private_tmp):
    rep = verify_swap(scenario, {"A2": fmus["paper"], "A4": fmus["paper"]},
                      tol=1e-9, rtol=1e-8, atol=1e-10, horizon=0.5)
    assert rep.passed, rep.to_text()
    assert rep.max_abs_diff["u"] < 1e-7 and rep.max_abs_diff["Dhat"] < 1e-9
    assert _unzip_folders(private_tmp) == set()   # every FMU block closed


@pytest.mark.slow
def test_all_four_plants_swapped_match_the_native_run_within_1e_6(scenario,
                                                                  fmus):
    """The issue's acceptance test: the paper's scenario, every plant the
    exported FMU, 20 s at rtol 1e-8: max |y_native - y_fmu| <= 1e-6."""
    rep = verify_swap(scenario, {a: fmus["paper"]
                                 for a in scenario.network.names},
                      tol=1e-6, rtol=1e-8)
    print("\n" + rep.to_text())
    assert rep.settings["horizon"] == 20.0 and rep.settings["rtol"] == 1e-8
    assert rep.passed, rep.to_text()


def test_an_fmu_of_another_model_is_refused_naming_each_variable(
        scenario, fmus, private_tmp):
    swapped = scenario.network.with_plants({"A3": fmus["arm"]})
    with pytest.raises(FMUError) as exc:
        swapped.closed_loop()
    text = str(exc.value)
    assert "does not fit agent A3" in text
    assert "'d3[0]', 'd3[1]'" in text          # inputs the loop cannot drive
    assert "x3[0]" in text                     # outputs it does not expect
    assert "6 states where model 'paper'" in text
    assert _unzip_folders(private_tmp) == set()


def test_a_scenario_with_fmu_agents_runs(tmp_path, fmus, scenario):
    text = masndo.io.scenario.shipped_scenario("paper").read_text()
    text = text.replace('name = "A1"\n', 'name = "A1"\nfmu = "plant.fmu"\n')
    text = text.replace("horizon = 20.0", "horizon = 0.5").replace(
        "t_after = 3.0", "t_after = 0.2")
    (tmp_path / "plant.fmu").write_bytes(open(fmus["paper"], "rb").read())
    (tmp_path / "s.toml").write_text(text)
    sc = masndo.load_scenario(tmp_path / "s.toml")
    res = masndo.simulate(sc.network, **sc.simulation)
    ref = masndo.simulate(scenario.network, **sc.simulation)
    assert "A1_plant" in [s.name for s in res.loop.system.syslist]
    np.testing.assert_allclose(res.agent_signal("A1", "y"),
                               ref.agent_signal("A1", "y"),
                               rtol=0, atol=1e-6)


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "masndo", *args],
                          capture_output=True, text=True, timeout=600)


def test_verify_fmu_command_passes_and_fails(fmus):
    ok = _cli("verify-fmu", "paper", str(fmus["paper"]), "--horizon", "0.2",
              "--agents", "A2", "--quiet")
    assert ok.returncode == 0, ok.stderr
    assert "PASS" in ok.stdout and "max |native - swapped| in y" in ok.stdout
    # A plant with another constant c is a different plant: status 1.
    wrong = _cli("verify-fmu", "paper", str(fmus["paper_c1"]), "--horizon",
                 "0.5", "--agents", "A2", "--quiet")
    assert wrong.returncode == 1, wrong.stderr
    assert "FAIL" in wrong.stdout


def test_verify_fmu_command_refuses_bad_input(tmp_path, fmus):
    missing = _cli("verify-fmu", "paper", str(tmp_path / "nope.fmu"))
    assert missing.returncode == 2 and "masndo: error:" in missing.stderr
    none = _cli("verify-fmu", "arm", str(fmus["arm"]), "--horizon", "0.2")
    assert none.returncode == 2
    assert "no agent of model 'arm'" in none.stderr
