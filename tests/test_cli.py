"""The ``masndo`` command line, run as a subprocess (console script and
``python -m masndo``)."""

import json
import os
import pathlib
import re
import shutil
import subprocess
import sys

import numpy as np
import pytest

from masndo.loop.metrics import METRIC_KEYS
from masndo.models import MODELS

PAPER_TOML = (pathlib.Path(__file__).resolve().parents[1] / "masndo" /
              "scenarios" / "paper.toml")


def _script():
    exe = shutil.which("masndo")
    if exe is None:
        cand = pathlib.Path(sys.executable).parent / "masndo"
        exe = str(cand) if cand.exists() else None
    if exe is None:
        pytest.fail("the `masndo` console script is not installed; run "
                    "`pip install -e .`")
    return exe


def run(*args, module=False, timeout=300):
    cmd = ([sys.executable, "-m", "masndo"] if module else [_script()])
    env = dict(os.environ, MPLBACKEND="Agg")
    return subprocess.run(cmd + [str(a) for a in args], capture_output=True,
                          text=True, timeout=timeout, env=env)


def _short_toml(tmp_path, horizon, t_after, name="short.toml"):
    text = PAPER_TOML.read_text()
    text, n1 = re.subn(r"(?m)^horizon = .*$", f"horizon = {horizon}", text)
    text, n2 = re.subn(r"(?m)^t_after = .*$", f"t_after = {t_after}", text)
    assert n1 == n2 == 1, "paper.toml no longer has horizon/t_after lines"
    path = tmp_path / name
    path.write_text(text)
    return path


# -- help ---------------------------------------------------------------------

def test_help_lists_every_subcommand():
    r = run("--help")
    assert r.returncode == 0, r.stderr
    for cmd in ("reproduce", "simulate", "check", "models"):
        assert cmd in r.stdout


@pytest.mark.parametrize("cmd, options", [
    ("reproduce", ["--out"]),
    ("simulate", ["SCENARIO", "--out", "--plot", "--protocol", "--no-ndo"]),
    ("check", ["SCENARIO"]),
    ("models", []),
])
def test_each_subcommand_has_help(cmd, options):
    r = run(cmd, "--help")
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith(f"usage: masndo {cmd}")
    for opt in options:
        assert opt in r.stdout


def test_python_dash_m():
    r = run("--help", module=True)
    assert r.returncode == 0 and "reproduce" in r.stdout
    r = run(module=True)                     # no subcommand: a usage error
    assert r.returncode == 2
    assert "usage: masndo" in r.stderr and r.stdout == ""
    r = run("--version", module=True)
    assert r.returncode == 0 and r.stdout.startswith("masndo ")


# -- models, check ------------------------------------------------------------

def test_models_lists_each_model_with_n_m_s():
    r = run("models")
    assert r.returncode == 0, r.stderr
    rows = {ln.split()[0]: ln.split() for ln in r.stdout.splitlines()[1:]}
    assert set(rows) == set(MODELS)
    for name, cls in MODELS.items():
        assert rows[name][1:4] == [str(cls.n), str(cls.m), str(cls.s)]
        assert cls.description and cls.description in r.stdout


def test_check_paper_prints_the_design_report():
    r = run("check", "paper")
    assert r.returncode == 0, r.stderr
    out = r.stdout
    assert "5.7834" in out and "4.4142" in out
    assert "Eq.11" in out and "kappa" in out
    ndo_rows = [ln for ln in out.splitlines()
                if ln.startswith("Thm1: lmin(L^q)")]
    assert len(ndo_rows) == 8 and all(ln.rstrip().endswith("NO")
                                      for ln in ndo_rows)


def test_check_json():
    r = run("check", "paper", "--json")
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    assert d["lambda_max_delta"] == pytest.approx(5.7834, abs=1e-4)
    assert d["holds"] is False and d["kappa"] == pytest.approx(-0.2)


# -- errors -------------------------------------------------------------------

def _bad_toml(tmp_path):
    text = PAPER_TOML.read_text()
    text = text.replace('protocol = "corrected"', 'protocol = "bogus"')
    text = text.replace("[0, 1, 0, 0],\n  [1, 0, 1, 0],",
                        "[0, 1, 0, 0],\n  [2, 0, 1, 0],")   # non-symmetric
    path = tmp_path / "bad.toml"
    path.write_text(text)
    return path


def test_bad_scenario_exits_2_and_writes_nothing(tmp_path):
    bad = _bad_toml(tmp_path)
    out = tmp_path / "out"
    r = run("simulate", bad, "--out", out, "--plot")
    assert r.returncode == 2
    assert r.stderr.startswith("masndo: error: ")
    assert "`protocol`" in r.stderr and "bogus" in r.stderr
    assert r.stdout == ""
    assert not out.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.toml"]
    r = run("check", bad)
    assert r.returncode == 2 and r.stderr.startswith("masndo: error: ")


def test_graph_error_exits_2(tmp_path):
    text = PAPER_TOML.read_text().replace(
        "[0, 1, 0, 0],\n  [1, 0, 1, 0],", "[0, 1, 0, 0],\n  [2, 0, 1, 0],")
    bad = tmp_path / "asym.toml"
    bad.write_text(text)
    r = run("simulate", bad, "--out", tmp_path / "out")
    assert r.returncode == 2
    assert r.stderr.startswith("masndo: error: ")
    assert "symmetric" in r.stderr
    assert not (tmp_path / "out").exists()


def test_missing_scenario_file_exits_2(tmp_path):
    r = run("simulate", tmp_path / "nope.toml", "--out", tmp_path / "out")
    assert r.returncode == 2 and "no such file" in r.stderr
    assert not (tmp_path / "out").exists()


# -- simulate -----------------------------------------------------------------

CSV_COLUMNS = ["t", "A1.y[0]", "A1.x2[1]", "A1.u[0]", "A1.Dhat1[0]",
               "A1.D1[0]", "A1.z1[0]", "A1.e[0]", "yr[0]"]


def test_simulate_short_scenario_writes_files(tmp_path):
    scen = _short_toml(tmp_path, 2.0, 1.0)
    out = tmp_path / "out"
    r = run("simulate", scen, "--out", out, "--plot")
    assert r.returncode == 0, r.stderr
    assert "simulating" in r.stderr                   # progress on stderr
    files = sorted(p.name for p in out.iterdir())
    assert "timeseries.csv" in files and "metrics.json" in files
    assert sum(f.endswith(".png") for f in files) == 5
    header = (out / "timeseries.csv").read_text().splitlines()[0].split(",")
    for col in CSV_COLUMNS:
        assert col in header, col
    assert header[0] == "t"
    data = np.loadtxt(out / "timeseries.csv", delimiter=",", skiprows=1)
    np.testing.assert_allclose(data[:, 0], np.linspace(0, 2, 201))
    np.testing.assert_allclose(data[:, header.index("yr[0]")],
                               np.sin(0.5 * data[:, 0]), atol=1e-9)
    metrics = json.loads((out / "metrics.json").read_text())
    assert set(METRIC_KEYS) | {"t_after"} <= set(metrics)
    assert metrics["t_after"] == 1.0
    for key in METRIC_KEYS:
        assert f"{key}" in r.stdout                   # printed
    # nothing left beside the output directory
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out", "short.toml"]


def test_simulate_options_protocol_and_no_ndo(tmp_path):
    scen = _short_toml(tmp_path, 1.0, 0.5)
    out = tmp_path / "out"
    r = run("simulate", scen, "--out", out, "--protocol", "paper", "--no-ndo")
    assert r.returncode == 0, r.stderr
    assert "'paper'" in r.stdout and "NDO off" in r.stdout
    header = (out / "timeseries.csv").read_text().splitlines()[0].split(",")
    data = np.loadtxt(out / "timeseries.csv", delimiter=",", skiprows=1)
    col = {h: data[:, k] for k, h in enumerate(header)}
    # without the NDO every estimate is zero
    for h in header:
        if ".Dhat" in h:
            assert np.all(col[h] == 0.0), h
    # the printed protocol drives the outputs to zero, not to y_r
    # (docs/theory.md, the documented defect): y_r[1](1 s) = cos 0.5 = 0.88
    assert abs(col["A2.y[1]"][-1]) < 0.05
    assert col["yr[1]"][-1] == pytest.approx(np.cos(0.5), abs=1e-9)


def test_simulate_sampled_prints_message_counts(tmp_path):
    """A sampled run with a delay of 2 samples on every edge: the printed
    counts are what the rules give (every agent with a receiver sends at
    each of the K samples; each arc delivers from sample 2 on) and what
    metrics.json holds."""
    import tomllib
    scen = _short_toml(tmp_path, 0.5, 0.25)
    h, d = 0.005, 2
    scen.write_text(scen.read_text() + f"\n[sampling]\nstep = {h}\n\n"
                    f"[communication]\ndelay = {d}\n")
    A = np.array(tomllib.loads(scen.read_text())["graph"]["adjacency"])
    np.fill_diagonal(A, 0)
    K = round(0.5 / h)
    senders, arcs = int(np.sum(A.sum(axis=0) > 0)), int(np.sum(A > 0))
    out = tmp_path / "out"
    r = run("simulate", scen, "--out", out)
    assert r.returncode == 0, r.stderr
    line, = [ln for ln in r.stdout.splitlines()
             if ln.strip().startswith("messages")]
    assert line.split(None, 1)[1] == (
        f"sent {senders * K} / possible {senders * K}, delivered "
        f"{arcs * (K - d)}")
    saved = json.loads((out / "metrics.json").read_text())["messages"]
    assert (saved["sent"], saved["delivered"]) == (senders * K,
                                                   arcs * (K - d))


def test_simulate_continuous_prints_no_message_counts(tmp_path):
    scen = _short_toml(tmp_path, 0.2, 0.1)
    r = run("simulate", scen, "--out", tmp_path / "out")
    assert r.returncode == 0, r.stderr
    assert not any(ln.strip().startswith("messages")
                   for ln in r.stdout.splitlines())


# -- a light start, a closed pipe ---------------------------------------------

HEAVY = ("control", "numpy", "scipy", "dask", "numba", "matplotlib")


def test_version_and_help_import_nothing_heavy():
    code = (
        "import sys\n"
        "from masndo.cli import main, build_parser\n"
        "build_parser()\n"
        "try:\n"
        "    main(['--version'])\n"
        "except SystemExit as exc:\n"
        "    assert exc.code == 0, exc.code\n"
        f"print(sorted(m for m in {HEAVY!r} if m in sys.modules))\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.splitlines() == ["masndo 0.1.0", "[]"]


def test_import_masndo_is_light_and_names_resolve_lazily():
    code = (
        "import sys, masndo\n"
        f"print(sorted(m for m in {HEAVY!r} if m in sys.modules))\n"
        "missing = [n for n in masndo.__all__ if n not in dir(masndo)]\n"
        "print(missing)\n"
        "masndo.Network\n"
        "print('control' in sys.modules)\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.splitlines() == ["[]", "[]", "True"]


def test_lazy_public_names_are_the_modules_objects():
    import importlib
    import masndo
    assert set(masndo._SOURCES) == set(masndo.__all__)
    for name, source in masndo._SOURCES.items():
        assert getattr(masndo, name) is getattr(
            importlib.import_module(source), name), name
    assert masndo.blocks is importlib.import_module("masndo.blocks")
    with pytest.raises(AttributeError, match="no attribute 'Nope'"):
        masndo.Nope


def test_light_constants_equal_the_modules_they_stand_for():
    from masndo import cli
    from masndo.blocks import PROTOCOLS
    from masndo.fmu.export import DEFAULT_CS_STEP
    from masndo.io.scenario import ENGINES, SHIPPED
    assert cli.PROTOCOLS == tuple(PROTOCOLS)
    from masndo.protocols import PROTOCOLS as REGISTERED
    assert set(PROTOCOLS) <= set(REGISTERED)
    assert cli.SHIPPED == tuple(SHIPPED)
    assert cli.ENGINES == tuple(ENGINES)
    assert cli.DEFAULT_CS_STEP == DEFAULT_CS_STEP
    assert cli.DEFAULT_METRIC in METRIC_KEYS


def test_closed_pipe_ends_quietly():
    """``masndo check paper --json | head -1``: the reader is gone before
    masndo writes; no BrokenPipeError traceback, the exit status of a
    closed pipe (1)."""
    read, write = os.pipe()
    os.close(read)                               # closed before any output
    try:
        r = subprocess.run([sys.executable, "-m", "masndo", "check", "paper",
                            "--json"], stdout=write, stderr=subprocess.PIPE,
                           text=True, timeout=300)
    finally:
        os.close(write)
    assert r.stderr == ""
    assert r.returncode == 1
