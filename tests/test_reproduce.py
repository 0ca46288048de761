"""``masndo reproduce``: one full run (slow), checked for structure, for
verdicts that follow from the measured numbers, and for its figures; and the
refusal of an output directory that holds something else (fast)."""

import json
import os
import pathlib
import re
import shutil
import subprocess
import sys

import numpy as np
import pytest

from masndo.errors import SettingsError
from masndo.loop.metrics import METRIC_KEYS
from masndo.studies import reproduce as reproduce_module
from masndo.studies.reproduce import (NDO_PEAK_FACTOR, NDO_PEAK_TOLERANCE,
                                      OutputDirectoryError, reproduce)

RUNS = [("corrected", "ndo"), ("corrected", "no_ndo"), ("paper", "ndo"),
        ("paper", "no_ndo")]
R, NR, INC = "reproduced", "not reproduced", "the paper is inconsistent"


def _script():
    exe = shutil.which("masndo") or str(pathlib.Path(sys.executable).parent
                                        / "masndo")
    assert os.path.exists(exe), "install the package: pip install -e ."
    return exe


# -- fast ---------------------------------------------------------------------

def _no_runs(*args):
    raise AssertionError("reproduce started its runs")


def test_refuses_a_foreign_non_empty_directory(tmp_path, monkeypatch):
    out = tmp_path / "out"
    out.mkdir()
    (out / "precious.txt").write_text("keep me")
    monkeypatch.setattr(reproduce_module, "_run_all", _no_runs)
    with pytest.raises(OutputDirectoryError, match="`out_dir`.*not empty"):
        reproduce(out, progress=False)          # refused before any run
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]
    assert (out / "precious.txt").read_text() == "keep me"


def test_cli_refusal_exits_2(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "precious.txt").write_text("keep me")
    r = subprocess.run([_script(), "reproduce", "--out", str(out)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2
    assert r.stderr.startswith("masndo: error: ")
    assert sorted(p.name for p in out.iterdir()) == ["precious.txt"]


def test_a_previous_reproduction_is_replaced_atomically(tmp_path):
    from masndo.outputs import OutputDirectory
    from masndo.studies.reproduce import GENERATOR
    out = tmp_path / "out"
    out.mkdir()
    (out / "report.json").write_text(json.dumps({"generator": GENERATOR}))
    (out / "old.png").write_text("old")
    new = tmp_path / ".out.partial-x"
    new.mkdir()
    (new / "report.json").write_text(json.dumps({"generator": GENERATOR,
                                                 "new": True}))
    OutputDirectory(out, GENERATOR, "report.json").move_into_place(str(new))
    assert sorted(p.name for p in out.iterdir()) == ["report.json"]
    assert json.loads((out / "report.json").read_text())["new"] is True
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


@pytest.mark.parametrize("workers", [0, 1.5, True, "2"])
def test_bad_workers_is_refused(tmp_path, monkeypatch, workers):
    monkeypatch.setattr(reproduce_module, "_run_all", _no_runs)
    with pytest.raises(SettingsError, match=re.escape(
            f"`workers` {workers!r}: the number of worker processes must "
            f"be an integer >= 1")):
        reproduce(tmp_path / "out", workers=workers, progress=False)
    assert not (tmp_path / "out").exists()


def _paper_text():
    from masndo.io.scenario import shipped_scenario
    return pathlib.Path(shipped_scenario("paper")).read_text()


@pytest.mark.parametrize("case", ["u_max", "communication", "both"])
def test_scenarios_outside_the_paper_are_refused(tmp_path, monkeypatch,
                                                 case):
    """Input saturation would make claim 3 (inputs within +-2) hold by
    clipping, and imperfect communication degrades the loop the claims
    are about: both refused before any run, each naming its key and the
    rule (one error listing every item); the paper scenario passes."""
    monkeypatch.setattr(reproduce_module, "_run_all", _no_runs)
    text = _paper_text()
    keys = []
    if case in ("u_max", "both"):
        text = text.replace('tau = 0.02 ', 'u_max = 2.0\ntau = 0.02 ', 1)
        text = text.replace('name = "A3"\n', 'name = "A3"\nu_max = 1.5\n',
                            1)
        keys += ["`defaults.u_max`", "`agents[2].u_max`"]
    if case in ("communication", "both"):
        text += "\n[sampling]\nstep = 0.01\n\n[communication]\ndelay = 1\n"
        keys += ["`[communication]`"]
    src = tmp_path / "outside.toml"
    src.write_text(text)
    with pytest.raises(SettingsError) as exc:
        reproduce(tmp_path / "out", progress=False, scenario=src)
    msg = str(exc.value)
    assert len(exc.value.problems) == len(keys)
    rule = ("reproduce judges the paper's claims, which are for a fixed "
            "undirected graph, unbounded inputs and ideal communication")
    for key, line in zip(keys, exc.value.problems):
        assert line.startswith(key) and rule in line
    assert "an input bound u_max = 2.0" in msg or case == "communication"
    assert not (tmp_path / "out").exists()
    # the unmodified scenario is not refused (it reaches the runs), nor
    # one whose bound is inf (no bound)
    for text in (_paper_text(), _paper_text().replace(
            'tau = 0.02 ', 'u_max = inf\ntau = 0.02 ', 1)):
        src.write_text(text)
        with pytest.raises(AssertionError,
                           match="reproduce started its runs"):
            reproduce(tmp_path / "out", progress=False, scenario=src)


def test_claim_values_are_formatted_for_the_report():
    """A paper value given as a table (claim 2's band and time) is
    written as text, not as a Python dict."""
    assert reproduce_module._fmt({"band": 0.01, "t_after": 3.0}) == \
        "band = 0.01, t_after = 3"
    assert reproduce_module._fmt([0.5, None, True]) == "[0.5, never, yes]"


# -- slow: one full reproduction ----------------------------------------------

@pytest.fixture(scope="module")
def reproduction(tmp_path_factory):
    base = tmp_path_factory.mktemp("reproduce")
    out = base / "rep"
    r = subprocess.run([_script(), "reproduce", "--out", str(out),
                        "--workers", "2"],
                       capture_output=True, text=True, timeout=900,
                       env=dict(os.environ, MPLBACKEND="Agg"))
    assert r.returncode == 0, r.stderr
    report = json.loads((out / "report.json").read_text())
    return {"out": out, "base": base, "report": report, "proc": r}


def _csv(path):
    header = path.read_text().splitlines()[0].split(",")
    data = np.loadtxt(path, delimiter=",", skiprows=1)
    return {h: data[:, k] for k, h in enumerate(header)}


def _claim(report, cid):
    (c,) = [c for c in report["claims"] if c["id"] == cid]
    return c


@pytest.mark.slow
def test_progress_and_the_final_line(reproduction):
    """Progress of the runs and of the figures on stderr; the runs named
    running are never more than the 2 workers; the final line once."""
    proc, rep = reproduction["proc"], reproduction["report"]
    err = proc.stderr
    assert "[4/4]" in err                               # each run reported
    assert "simulations: 100%" in err and "4/4" in err
    n = len(rep["figures"])
    assert n == 10 and "figures: 100%" in err and f"{n}/{n}" in err
    lists = re.findall(r", running ([^;\]\r\n]*)", err)     # the bar's
    assert lists, err
    for names in lists:
        assert 1 <= len(names.split(", ")) <= 2, names
    assert "wrote" not in err
    assert proc.stdout.count("wrote ") == 1


@pytest.mark.slow
def test_report_says_each_thing_once(reproduction):
    """The lambda_max(Delta) explanation once in report.md; claim 2's
    paper value as text."""
    rep, out = reproduction["report"], reproduction["out"]
    md = " ".join((out / "report.md").read_text().split())
    explanation = " ".join(rep["lambda_explanation"].split())
    assert md.count(explanation) == 1
    for sentence in explanation.split(". "):            # not even wrapped
        assert md.count(sentence) == 1, sentence
    assert "{'band'" not in md and "band = 0.01, t_after = 3" in md
    for c in rep["design_check"]["conditions"]:
        assert f"| {c['name']} | {c['agent'] or '-'} |" in md


@pytest.mark.slow
def test_structure(reproduction):
    rep, out = reproduction["report"], reproduction["out"]
    assert rep["lambda_max_delta"] == pytest.approx(5.783, abs=5e-4)
    assert rep["lambda_max_L_plus_I"] == pytest.approx(3 + np.sqrt(2))
    assert rep["design_check"]["holds"] is False
    for protocol, key in RUNS:
        m = rep["runs"][protocol][key]
        on_disk = json.loads((out / "runs" / protocol / key /
                              "metrics.json").read_text())
        assert m == on_disk
        assert set(METRIC_KEYS) | {"t_after"} <= set(m)
        assert (out / "runs" / protocol / key / "timeseries.csv").stat() \
            .st_size > 100_000
    assert [c["id"] for c in rep["claims"]] == ["1", "2", "3", "4", "5a",
                                                 "5b"]
    for c in rep["claims"]:
        assert set(c["verdict"]) == {"corrected", "paper"}
        assert all(v in (R, NR, INC) for v in c["verdict"].values())
        assert c["paper_value"] is not None and c["command"]
    md = (out / "report.md").read_text()
    for c in rep["claims"]:
        assert f"| {c['id']} |" in md
    # nothing half-written left beside the output
    assert sorted(p.name for p in reproduction["base"].iterdir()) == ["rep"]


@pytest.mark.slow
def test_verdicts_follow_from_the_metrics(reproduction):
    rep, out = reproduction["report"], reproduction["out"]
    runs = rep["runs"]
    c1 = _claim(rep, "1")
    expect1 = (R if abs(rep["lambda_max_delta"] - 4.414) < 5e-4 else
               INC if abs(rep["lambda_max_L_plus_I"] - 4.414) < 5e-4 else NR)
    assert set(c1["verdict"].values()) == {expect1} == {INC}
    for p in ("corrected", "paper"):
        m = runs[p]["ndo"]
        ok2 = (m["tracking_error_max_after"] <= 0.01 and
               m["consensus_error_max_after"] <= 0.01)
        assert _claim(rep, "2")["verdict"][p] == (R if ok2 else NR)
        assert _claim(rep, "3")["verdict"][p] == \
            (R if m["u_max_after"] <= 2 else NR)
        # claim 4 recomputed from the time series on disk
        w = _csv(out / "runs" / p / "ndo" / "timeseries.csv")
        wo = _csv(out / "runs" / p / "no_ndo" / "timeseries.csv")
        after = w["t"] >= m["t_after"]
        ratios = []
        for base in ("e", "z1"):
            pw = max(np.abs(w[f"A1.{base}[{l}]"][after]).max()
                     for l in range(2))
            po = max(np.abs(wo[f"A1.{base}[{l}]"][after]).max()
                     for l in range(2))
            ratios.append(po / pw)
        meas = _claim(rep, "4")["measured"][p]
        assert meas["ratio_e"] == pytest.approx(ratios[0], rel=1e-6)
        assert meas["ratio_z1"] == pytest.approx(ratios[1], rel=1e-6)
        lo = NDO_PEAK_FACTOR / NDO_PEAK_TOLERANCE
        hi = NDO_PEAK_FACTOR * NDO_PEAK_TOLERANCE
        ok4 = all(lo <= r <= hi for r in ratios)
        assert _claim(rep, "4")["verdict"][p] == (R if ok4 else NR)
        print(f"{p}: claim 4 ratios e {ratios[0]:.2f}, z1 {ratios[1]:.2f}")
    # the documented defect of the printed protocol
    assert runs["paper"]["ndo"]["tracking_error_max_after"] > 0.9
    assert _claim(rep, "2")["verdict"]["paper"] == NR
    # the corrected protocol meets the paper's accuracy; the NDO helps
    assert runs["corrected"]["ndo"]["tracking_error_max_after"] < 0.005
    assert runs["corrected"]["no_ndo"]["consensus_error_max_after"] > \
        runs["corrected"]["ndo"]["consensus_error_max_after"]
    # claim 5: Eq. 11 holds, kappa < 0 because of Table 1's L
    assert set(_claim(rep, "5a")["verdict"].values()) == {R}
    assert rep["design_check"]["kappa"] == pytest.approx(-0.2)
    assert set(_claim(rep, "5b")["verdict"].values()) == {INC}


@pytest.mark.slow
def test_figures_exist_and_are_not_blank(reproduction):
    import matplotlib.image as mpimg
    out, rep = reproduction["out"], reproduction["report"]
    names = ["fig2_outputs.png", "fig3_tracking_errors.png",
             "fig4_consensus_errors.png", "fig5_inputs.png",
             "fig6_disturbance_estimates.png", "fig7_ndo_comparison_A1.png",
             "paper_fig2_outputs.png", "paper_fig3_tracking_errors.png"]
    for name in names:
        path = out / name
        assert path.stat().st_size > 30_000, name
        img = mpimg.imread(path)
        assert img.shape[0] >= 600 and img.shape[1] >= 1000, name
        assert img[..., :3].std() > 0.05, name
        assert name in rep["figures"]
        assert f"]({name})" in (out / "report.md").read_text()
