"""Sampled loops from scenario files (``[sampling]``, Co-Simulation FMU
plants) and the sample study (`masndo.studies.sample_study`, ``masndo
sample-study``).

Oracles: a sampled loop built and simulated directly from Python for the
scenario keys; a direct run at each h for every row of a study.
"""

import copy
import csv
import json
import os
import subprocess
import sys

import numpy as np
import pytest

import masndo
from masndo.errors import ScenarioError, SettingsError, SimulationError
from masndo.fmu import export_fmu
from masndo.outputs import OutputDirectoryError
from masndo.studies.sample_study import TRACKING_BAND, sample_study
from masndo.loop.sampled import CoSimulationPlant
from masndo.io.scenario import parse_scenario

H = 1e-3
SAME_TOL = 1e-12                # the same RK4 in native and CS plants


@pytest.fixture(scope="module")
def paper_fmu(tmp_path_factory):
    return export_fmu("paper", tmp_path_factory.mktemp("study") /
                      "paper.fmu", cs_step=H)


@pytest.fixture(scope="module")
def source(paper_scenario):
    return copy.deepcopy(paper_scenario.source)


def _with(source, **tables):
    data = copy.deepcopy(source)
    for key, val in tables.items():
        if val is None:
            data.pop(key, None)
        else:
            data[key] = val
    return data


# ------------------------------------------------------ scenario files

def test_sampling_table_builds_the_sampled_loop(source, paper_scenario):
    data = _with(source, sampling={"step": 0.002, "substeps": 2},
                 simulation={**source["simulation"], "horizon": 0.2,
                             "t_after": 0.1})
    sc = parse_scenario(data)
    assert sc.sampling == {"step": 0.002, "substeps": 2}
    with sc.closed_loop() as loop:
        assert loop.system.dt == 0.002 and loop.substeps == 2
    got = sc.run()
    with paper_scenario.network.sampled_loop(0.002, 2) as loop:
        want = masndo.simulate(loop, horizon=0.2, dt=0.01, t_after=0.1)
    assert got.settings["method"] == "sampled"
    assert np.array_equal(got.response.outputs, want.response.outputs)
    # and back: without [sampling] the loop is continuous
    cont = sc.with_options(step=False)
    assert cont.sampling is None
    with cont.closed_loop() as loop:
        assert loop.system.dt == 0


@pytest.mark.parametrize("sampling, key, rule", [
    ({"step": 0.0}, "sampling.step", "must be a number > 0"),
    ({"step": "1ms"}, "sampling.step", "must be a number > 0"),
    ({"step": 0.003}, "sampling.step", "must divide simulation.dt = 0.01"),
    ({}, "sampling.step", "is required"),
    ({"step": 0.001, "substeps": 0}, "sampling.substeps", "integer >= 1"),
    ({"step": 0.001, "substeps": 1.5}, "sampling.substeps", "integer >= 1"),
    ({"step": 0.001, "order": 4}, "sampling.order", "unknown key"),
])
def test_bad_sampling_is_refused(source, sampling, key, rule):
    with pytest.raises(ScenarioError) as info:
        parse_scenario(_with(source, sampling=sampling))
    msg = str(info.value)
    assert f"`{key}` " in msg and rule in msg, msg


@pytest.mark.parametrize("fmu, sampling, key, rule", [
    ({"path": "p.fmu", "interface": "co-simulation"}, None,
     "agents[0] (A1).fmu.interface", "needs a [sampling] table"),
    ({"path": "p.fmu", "interface": "cs"}, {"step": 0.001},
     "agents[0] (A1).fmu.interface", "must be one of"),
    ({"interface": "co-simulation"}, {"step": 0.001},
     "agents[0] (A1).fmu.path", "is required"),
    ({"path": "p.fmu", "start_values": {"cs_step": 1e-3}}, None,
     "agents[0] (A1).fmu.start_values", "co-simulation interface only"),
    ({"path": "p.fmu", "interface": "co-simulation",
      "start_values": {"cs_step": "fine"}}, {"step": 0.001},
     "agents[0] (A1).fmu.start_values", "table of numbers"),
    ({"path": "p.fmu", "kind": "cs"}, None, "agents[0] (A1).fmu.kind",
     "unknown key"),
    (42, None, "agents[0] (A1).fmu", "must be a path"),
])
def test_bad_fmu_table_is_refused(source, fmu, sampling, key, rule):
    data = _with(source, sampling=sampling)
    data["agents"][0]["fmu"] = fmu
    with pytest.raises(ScenarioError) as info:
        parse_scenario(data)
    msg = str(info.value)
    assert f"`{key}` " in msg and rule in msg, msg


def test_co_simulation_plants_from_a_scenario_file(source, paper_fmu,
                                                   paper_scenario, tmp_path):
    """A scenario file with every plant the exported FMU in Co-Simulation
    (paths relative to the file) runs the sampled loop, and equals the
    loop with native plants; `masndo simulate` runs it too."""
    d = tmp_path / "case"
    d.mkdir()
    os.symlink(paper_fmu, d / "plant.fmu")
    text = (masndo.io.scenario.shipped_scenario("paper").read_text()
            .replace("horizon = 20.0", "horizon = 0.2")
            .replace("t_after = 3.0", "t_after = 0.1")
            .replace("[defaults]", "[sampling]\nstep = 0.001\n\n[defaults]\n"
                     'fmu = { path = "plant.fmu", interface = '
                     '"co-simulation", start_values = { cs_step = 0.001 } }'))
    path = d / "cs.toml"
    path.write_text(text)
    sc = masndo.load_scenario(path)
    assert all(isinstance(a.plant, CoSimulationPlant)
               for a in sc.network.agents)
    assert sc.network.agents[0].plant.path == str(d / "plant.fmu")
    got = sc.run()
    with paper_scenario.network.sampled_loop(H) as loop:
        want = masndo.simulate(loop, horizon=0.2, dt=0.01, t_after=0.1)
    y = [f"{a}_y" for a in sc.network.names]
    rows = [k for k, lab in enumerate(got.labels)
            if any(lab.startswith(p) for p in y)]
    assert np.max(np.abs(got.response.outputs[rows] -
                         want.response.outputs[rows])) <= SAME_TOL
    r = subprocess.run([sys.executable, "-m", "masndo", "simulate",
                        str(path), "--out", str(tmp_path / "out"),
                        "--quiet"], capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, r.stderr
    assert "sampled at h = 0.001 s" in r.stdout
    metrics = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert metrics["settings"]["h"] == 0.001


# ------------------------------------------------------ the study

STUDY_HORIZON = 3.5             # t_after = 3 s: a short but real window


@pytest.fixture(scope="module")
def study(paper_fmu, fmu_variant, tmp_path_factory):
    """A study with A1's plant a Co-Simulation FMU of fixed step 2 ms:
    h = 2 ms runs, 5 ms is refused (not a multiple), 50 ms blows up."""
    d = tmp_path_factory.mktemp("study_out")

    def edit(root):
        root.find("CoSimulation").set(
            "canHandleVariableCommunicationStepSize", "false")
        root.find("DefaultExperiment").set("stepSize", "0.002")
    fixed = fmu_variant(paper_fmu, d / "fixed.fmu", edit)
    plants = {"A1": CoSimulationPlant(fixed, start_values={"cs_step": 0.002},
                                      tempdir=d)}
    out = d / "out"
    result = sample_study("paper", [0.05, 0.002, 0.005], out, plants=plants,
                          horizon=STUDY_HORIZON, progress=False)
    return result, out, plants


def test_study_rows_are_direct_runs(study, paper_scenario):
    result, out, plants = study
    rows = {r["h"]: r for r in result["rows"]}
    assert sorted(rows) == [0.002, 0.005, 0.05]
    net = paper_scenario.network.with_plants(plants)
    with net.sampled_loop(0.002) as loop:
        direct = masndo.simulate(loop, horizon=STUDY_HORIZON, dt=0.01)
    from masndo.loop.metrics import METRIC_KEYS
    for k in METRIC_KEYS:
        assert rows[0.002][k] == direct.metrics[k], k
    ok = direct.metrics["tracking_error_max_after"] <= TRACKING_BAND
    assert rows[0.002]["status"] == ("tracks" if ok else "does not track")
    # refused, with the FMU's reason, as a result
    assert rows[0.005]["status"] == "refused"
    assert "not a multiple" in rows[0.005]["message"]
    # unstable, at the time a direct run blows up
    with net.sampled_loop(0.05) as loop:
        with pytest.raises(SimulationError) as info:
            masndo.simulate(loop, horizon=STUDY_HORIZON, dt=0.05)
    assert rows[0.05]["status"] == "unstable"
    assert rows[0.05]["blew_up_at_s"] == info.value.time
    assert rows[0.05]["dt"] == 0.05        # output step raised to h
    # the reference is the continuous loop with native plants
    ref = masndo.simulate(paper_scenario.network, horizon=STUDY_HORIZON,
                          dt=0.01)
    assert result["reference"]["tracking_error_max_after"] == \
        ref.metrics["tracking_error_max_after"]


def test_study_verdict_and_files(study):
    """At 3.5 s the 2 ms loop has not settled into the band by t_after = 3 s
    (it settles at 3.19 s over 20 s), so no step that ran tracks; 5 ms was
    refused and is listed apart."""
    result, out, _ = study
    v = result["verdict"]
    first = result["rows"][0]
    assert first["status"] == "does not track"
    assert first["tracking_error_max_after"] > TRACKING_BAND
    assert v["tracks_up_to_h"] is None and v["fails_from_h"] == 0.002
    assert v["refused_h"] == [0.005]
    assert v["text"].endswith("refused: h = 0.005 s")
    assert sorted(os.listdir(out)) == [
        "runs", "sample_study.csv", "sample_study.json", "sample_study.md",
        "sample_study.png"]
    with open(out / "sample_study.csv") as f:
        table = list(csv.DictReader(f))
    assert [r["h"] for r in table] == ["continuous", "0.002", "0.005",
                                       "0.05"]
    assert float(table[1]["tracking_error_max_after"]) == \
        first["tracking_error_max_after"]
    assert table[2]["status"] == "refused" and \
        table[2]["tracking_error_max_after"] == ""
    md = (out / "sample_study.md").read_text()
    assert v["text"] in md and "unstable at t = " in md
    assert json.loads((out / "sample_study.json").read_text()) == \
        json.loads(json.dumps(result))
    assert (out / "runs" / "h=0.002" / "metrics.json").exists()
    assert table[3]["dt"] == "0.05"               # raised to h


def test_study_of_a_scenario_with_cs_plants(paper_fmu, tmp_path):
    """A scenario file whose plants are Co-Simulation FMUs: the sampled
    runs use them, the continuous reference the native plants."""
    d = tmp_path / "case"
    d.mkdir()
    os.symlink(paper_fmu, d / "plant.fmu")
    text = (masndo.io.scenario.shipped_scenario("paper").read_text()
            .replace("[defaults]", "[sampling]\nstep = 0.01\n\n[defaults]\n"
                     'fmu = { path = "plant.fmu", interface = '
                     '"co-simulation" }'))
    (d / "cs.toml").write_text(text)
    result = sample_study(d / "cs.toml", [0.01], tmp_path / "out",
                          horizon=3.5, progress=False)
    sc = masndo.load_scenario("paper")
    ref = masndo.simulate(sc.network, horizon=3.5, dt=0.01)
    assert result["reference"]["tracking_error_max_after"] == \
        ref.metrics["tracking_error_max_after"]
    with masndo.load_scenario(d / "cs.toml").network.sampled_loop(0.01) \
            as loop:
        assert type(loop.blocks["A1"]["plant"]).__name__ == "FMUSlave"
        direct = masndo.simulate(loop, horizon=3.5, dt=0.01)
    assert result["rows"][0]["tracking_error_max_after"] == \
        direct.metrics["tracking_error_max_after"]


def test_study_refuses_bad_substeps_and_plants_before_running(tmp_path):
    with pytest.raises(ValueError, match="`substeps` must be an integer"):
        sample_study("paper", [0.01], tmp_path / "out", substeps=0,
                     progress=False)
    with pytest.raises(masndo.errors.FMUError, match="missing.fmu"):
        sample_study("paper", [0.01], tmp_path / "out",
                     plants={"A1": CoSimulationPlant(tmp_path /
                                                     "missing.fmu")},
                     progress=False)
    assert not (tmp_path / "out").exists()


def test_study_refuses_a_foreign_directory_before_running(tmp_path):
    out = tmp_path / "busy"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    with pytest.raises(OutputDirectoryError, match="not empty"):
        sample_study("paper", [0.01], out, progress=False)
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["busy"]


@pytest.mark.parametrize("steps, rule", [
    ([], "non-empty"), ([0.01, -1.0], "> 0"), (["fast"], "list of numbers"),
    ([0.01, 0.01], "twice"), ([0.003], "does not divide the horizon"),
])
def test_study_bad_steps(tmp_path, steps, rule):
    with pytest.raises(SettingsError, match=rule):
        sample_study("paper", steps, tmp_path / "out", horizon=3.5,
                     progress=False)
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("workers", [0, 2.0, "2"])
def test_study_bad_workers(tmp_path, workers):
    with pytest.raises(SettingsError, match=r"`workers` .*: the number of "
                                            r"worker processes must be an "
                                            r"integer >= 1"):
        sample_study("paper", [0.01], tmp_path / "out", workers=workers,
                     progress=False)
    assert not (tmp_path / "out").exists()


def _cli(*args, timeout=300):
    return subprocess.run([sys.executable, "-m", "masndo", *args],
                          capture_output=True, text=True, timeout=timeout)


def test_cli_sample_study(tmp_path, paper_fmu):
    out = tmp_path / "study"
    r = _cli("sample-study", "paper", "--steps", "0.02,0.05", "--horizon",
             "3.5", "--fmu", str(paper_fmu), "--agents", "A2", "--start",
             "cs_step=0.001", "--out", str(out), "--quiet")
    assert r.returncode == 0, r.stderr
    assert "verdict: " in r.stdout and "| continuous | tracks |" in r.stdout
    study = json.loads((out / "sample_study.json").read_text())
    assert study["plants"] == {"A2": "co-simulation FMU paper.fmu"}
    assert [row["status"] for row in study["rows"]] == ["unstable"] * 2


@pytest.mark.parametrize("args, says", [
    (["--steps", "1ms"], "--steps '1ms' must be numbers"),
    (["--steps", "0.01", "--agents", "A1"], "give --fmu FILE.fmu"),
    (["--steps", "0.01", "--fmu", "missing.fmu"], "missing.fmu"),
    (["--steps", "0.01", "--fmu", "PAPER", "--agents", "A9"],
     "--agents: no agent(s) ['A9']"),
    (["--steps", "0.003", "--horizon", "3.5"], "does not divide"),
])
def test_cli_sample_study_bad_input(tmp_path, paper_fmu, args, says):
    args = [str(paper_fmu) if a == "PAPER" else a for a in args]
    out = tmp_path / "out"
    r = _cli("sample-study", "paper", *args, "--out", str(out), "--quiet")
    assert r.returncode == 2
    assert r.stderr.startswith("masndo: error: ") and says in r.stderr, \
        r.stderr
    assert not out.exists()
