"""Bad input through the command line: exit status 2, one
``masndo: error:`` message naming what is wrong, never a traceback; and
the error taxonomy behind it (every user error a `MasndoError` that is
also the builtin it replaces)."""

import os
import subprocess
import sys

import pytest

import masndo.errors as errors
from masndo.cli import main
from masndo.errors import MasndoError

_WORK = {
    # command -> the functions that do its work; none may run when --out
    # cannot be written
    "reproduce": ["masndo.studies.reproduce.reproduce"],
    "simulate": ["masndo.io.scenario.load_scenario"],
    "export-fmu": ["masndo.fmu.export.export_fmu"],
    "sample-study": ["masndo.io.scenario.load_scenario",
                     "masndo.studies.sample_study.sample_study"],
    "linearize": ["masndo.io.scenario.load_scenario",
                  "masndo.analysis.linearize.linearize_along"],
    "sweep": ["masndo.studies.sweeps.load_sweep",
              "masndo.studies.sweeps.run_sweep"],
    "sweep-report": ["masndo.studies.sweeps.report.write_report"],
}

_BAD_TOML = 'name = "x"\n[simulation\nhorizon = 1\n'

# (id, argv, strings the message must name); BLOCKED is a path below a
# regular file (the one way to make a path unwritable for root too)
CASES = [
    ("missing-scenario", ["check", "nope.toml"], ["nope.toml"]),
    ("missing-scenario-simulate",
     ["simulate", "nope.toml", "--out", "out"], ["nope.toml"]),
    ("unknown-shipped-scenario", ["check", "papr"], ["papr"]),
    ("toml-syntax", ["check", "bad.toml"], ["bad.toml", "line 2"]),
    ("unknown-model", ["export-fmu", "nope", "--out", "x.fmu"],
     ["'nope'", "paper"]),
    ("param-not-k=v", ["export-fmu", "paper", "--param", "c", "--out",
                       "x.fmu"], ["--param 'c'", "NAME=VALUE"]),
    ("param-not-number", ["export-fmu", "paper", "--param", "c=fast",
                          "--out", "x.fmu"], ["--param 'c=fast'", "number"]),
    ("params-all-listed", ["export-fmu", "paper", "--param", "c",
                           "--param", "d=x", "--out", "x.fmu"],
     ["--param 'c'", "--param 'd=x'"]),
    ("missing-fmu", ["verify-fmu", "paper", "missing.fmu"], ["missing.fmu"]),
    ("tolerances-all-listed", ["verify-fmu", "paper", "missing.fmu",
                               "--tol", "-1", "--atol", "nan"],
     ["2 bad tolerances", "--tol -1.0", ">= 0", "--atol nan", "> 0"]),
    ("steps-not-numbers", ["sample-study", "paper", "--steps", "0.01,1ms",
                           "--out", "out"], ["--steps '0.01,1ms'"]),
    ("steps-not-positive", ["sample-study", "paper", "--steps", "0.01,-1",
                            "--out", "out"], ["--steps '0.01,-1'", "> 0"]),
    ("times-not-numbers", ["linearize", "paper", "--times", "1:x", "--out",
                           "out"], ["--times '1:x'"]),
    ("times-negative", ["linearize", "paper", "--times=-1,2", "--out",
                        "out"], ["--times '-1,2'", ">= 0"]),
    ("times-too-many", ["linearize", "paper", "--times", "0:1e6:1e-3",
                        "--out", "out"],
     ["--times '0:1e6:1e-3'", "1000000001 times", "at most 100000"]),
    ("times-not-finite", ["linearize", "paper", "--times", "0,inf",
                          "--out", "out"], ["--times '0,inf'", "finite"]),
    ("k-infinite", ["check", "paper", "--k", "inf"], ["`--k`", "finite"]),
    ("sizes", ["bench", "--sizes", "2,10"], ["--sizes '2,10'", "3 agents"]),
    ("missing-sweep-file", ["sweep", "nope.toml", "--out", "out"],
     ["nope.toml"]),
    ("workers-and-scheduler", ["sweep", "nope.toml", "--out", "out",
                               "--workers", "2", "--scheduler", "tcp://a:1"],
     ["--workers", "--scheduler"]),
    ("workers-reproduce", ["reproduce", "--workers", "0", "--out", "out"],
     ["--workers 0", "must be an integer >= 1", "e.g. --workers 2"]),
    ("workers-sample-study", ["sample-study", "paper", "--steps", "0.01",
                              "--workers", "0", "--out", "out"],
     ["--workers 0", "must be an integer >= 1", "e.g. --workers 2"]),
    ("workers-sweep", ["sweep", "sweep.toml", "--workers", "0", "--out",
                       "out"], ["--workers 0", "must be an integer >= 1", "e.g. --workers 2"]),
    ("not-a-sweep-folder", ["sweep-report", "empty"], ["empty"]),
    ("unwritable-reproduce", ["reproduce", "--out", "BLOCKED"],
     ["--out", "BLOCKED", "file"]),
    ("unwritable-simulate", ["simulate", "paper", "--out", "BLOCKED"],
     ["--out", "BLOCKED", "file"]),
    ("unwritable-export-fmu", ["export-fmu", "paper", "--out",
                               "BLOCKED.fmu"], ["--out", "BLOCKED", "file"]),
    ("unwritable-sample-study", ["sample-study", "paper", "--steps", "0.01",
                                 "--out", "BLOCKED"],
     ["--out", "BLOCKED", "file"]),
    ("unwritable-linearize", ["linearize", "paper", "--times", "1",
                              "--out", "BLOCKED"],
     ["--out", "BLOCKED", "file"]),
    ("unwritable-sweep", ["sweep", "sweep.toml", "--out", "BLOCKED"],
     ["--out", "BLOCKED", "file"]),
    ("unwritable-sweep-report", ["sweep-report", "afile"],
     ["afile", "file"]),
    ("foreign-simulate", ["simulate", "paper", "--out", "FOREIGN"],
     ["--out", "FOREIGN", "not the output of an earlier"]),
]


# (id, argv, strings the message must name, strings it must not: the
# Python names of the arguments the options stand for)
OPTION_CASES = [
    ("export-fmu-out-not-fmu", ["export-fmu", "paper", "--out", "empty"],
     ["`--out`", "must end in .fmu", "e.g. --out paper.fmu"],
     ["`path`", "export_fmu("]),
    ("export-fmu-cs-step", ["export-fmu", "paper", "--out", "x.fmu",
                            "--cs-step", "-1"],
     ["`--cs-step` must be finite and > 0", "found -1.0",
      "e.g. --cs-step 0.001"], ["`cs_step`", "cs_step="]),
    ("export-fmu-unknown-model", ["export-fmu", "nope", "--out", "x.fmu"],
     ["'nope'"], ["export_fmu("]),
    ("sample-study-substeps", ["sample-study", "paper", "--steps", "0.01",
                               "--substeps", "0", "--out", "out"],
     ["`--substeps` must be an integer >= 1", "found 0",
      "e.g. --substeps 1"], ["`substeps`", "substeps="]),
    ("sample-study-steps-too-small", ["sample-study", "paper", "--steps",
                                      "1e-9", "--out", "out"],
     ["`--steps` = 1e-09 s over `simulation.horizon` = 20 s",
      "2e+10 samples", "MAX_SAMPLES = 1e+07", "at least 2e-06 s"], ["`h`"]),
    ("check-k-inf", ["check", "paper", "--k", "inf"],
     ["`--k` must be finite; found inf"], ["`k`"]),
    ("check-k-nan", ["check", "paper", "--k", "nan"],
     ["`--k` must be finite; found nan"], ["`k`"]),
    ("workers-one-message", ["sweep", "sweep.toml", "--workers", "0",
                             "--out", "out"],
     ["--workers 0: the number of worker processes must be an integer "
      ">= 1; found 0; e.g. --workers 2"], ["give at least 1"]),
]


@pytest.mark.parametrize("argv, names, absent", [c[1:] for c in OPTION_CASES],
                         ids=[c[0] for c in OPTION_CASES])
def test_cli_messages_name_the_option_not_the_python_name(
        workdir, capsys, argv, names, absent):
    before = sorted(os.listdir(workdir))
    status = main(argv)
    out, err = capsys.readouterr()
    assert status == 2, err
    assert err.startswith("masndo: error: "), err
    for name in names:
        assert name in err, (name, err)
    for name in absent:
        assert name not in err, (name, err)
    assert "Traceback" not in err + out
    assert sorted(os.listdir(workdir)) == before


def test_python_callers_keep_the_python_names(tmp_path):
    """Without the CLI's options the messages name the Python arguments."""
    from masndo.blocks.discretize import _check_step
    from masndo.errors import FMUError, SettingsError
    from masndo.fmu.export import export_fmu
    with pytest.raises(FMUError, match=r"`cs_step` must be finite and > 0 "
                                       r".*e\.g\. cs_step=0\.001"):
        export_fmu("paper", tmp_path / "p.fmu", cs_step=-1.0)
    with pytest.raises(FMUError, match=r"`path` .* must end in \.fmu.*e\.g\. "
                                       r"export_fmu\('paper', 'paper\.fmu'\)"):
        export_fmu("paper", tmp_path / "p.zip")
    with pytest.raises(SettingsError, match=r"`substeps` must be an integer "
                                            r">= 1.*e\.g\. substeps=1"):
        _check_step(0.01, 0)


@pytest.fixture
def workdir(tmp_path, monkeypatch):
    """A working directory with a bad TOML file, a regular file `afile`
    (BLOCKED = afile/out cannot be created), an empty folder and a sweep
    file."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "bad.toml").write_text(_BAD_TOML)
    (tmp_path / "afile").write_text("not a folder\n")
    (tmp_path / "empty").mkdir()
    (tmp_path / "FOREIGN").mkdir()
    (tmp_path / "FOREIGN" / "notes.txt").write_text("the user's own\n")
    (tmp_path / "sweep.toml").write_text(
        'scenario = "paper"\n[grid]\n"defaults.tau" = [0.01, 0.02]\n')
    return tmp_path


def _argv(argv):
    blocked = os.path.join("afile", "out")
    return [a.replace("BLOCKED", blocked) for a in argv]


def _names(names):
    return [n.replace("BLOCKED", os.path.join("afile", "out"))
            for n in names]


@pytest.mark.parametrize("argv, names", [c[1:] for c in CASES],
                         ids=[c[0] for c in CASES])
def test_bad_input_exits_2_with_one_message(workdir, capsys, monkeypatch,
                                            argv, names):
    if "BLOCKED" in " ".join(argv) or "FOREIGN" in argv or \
            argv[0] == "sweep-report" and "afile" in argv:
        for target in _WORK[argv[0]]:       # nothing is computed first
            monkeypatch.setattr(target, _must_not_run(target))
    before = sorted(os.listdir(workdir))
    status = main(_argv(argv))
    out, err = capsys.readouterr()
    assert status == 2, err
    assert err.startswith("masndo: error: "), err
    for name in _names(names):
        assert name in err, (name, err)
    assert "Traceback" not in err + out
    assert sorted(os.listdir(workdir)) == before         # nothing written


def _must_not_run(target):
    def work(*args, **kwargs):
        raise AssertionError(f"{target} ran although --out cannot be "
                             f"written")
    return work


@pytest.mark.parametrize("argv, names", [
    (["simulate", "nope.toml", "--out", "out"], ["nope.toml"]),
    (["check", "bad.toml"], ["bad.toml"]),
    (["linearize", "paper", "--times", "1", "--out", "BLOCKED"],
     ["--out", "BLOCKED"]),
    (["export-fmu", "paper", "--param", "c=fast", "--out", "x.fmu"],
     ["--param 'c=fast'"]),
])
def test_bad_input_through_python_dash_m(workdir, argv, names):
    r = subprocess.run([sys.executable, "-m", "masndo", *_argv(argv)],
                       capture_output=True, text=True, timeout=300,
                       env=dict(os.environ, MPLBACKEND="Agg"))
    assert r.returncode == 2, r.stderr
    assert r.stderr.startswith("masndo: error: "), r.stderr
    assert len(r.stderr.splitlines()) == 1, r.stderr
    for name in _names(names):
        assert name in r.stderr, (name, r.stderr)
    assert "Traceback" not in r.stderr + r.stdout
    assert r.stdout == ""


# -- operating-system errors on the user's paths --------------------------

@pytest.mark.parametrize("exc_type, errno_, says", [
    (FileNotFoundError, 2, "does not exist"),
    (PermissionError, 13, "cannot be accessed: permission denied"),
    (IsADirectoryError, 21, "is a folder where a file is expected"),
    (NotADirectoryError, 20, "has a part that is a file"),
])
def test_os_error_on_a_user_path_names_the_argument(
        workdir, capsys, monkeypatch, exc_type, errno_, says):
    path = str(workdir / "scen.toml")

    def load(p):
        raise exc_type(errno_, os.strerror(errno_), path)
    monkeypatch.setattr("masndo.io.scenario.load_scenario", load)
    assert main(["check", path]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"masndo: error: SCENARIO {path!r}: {says}"), err
    assert os.strerror(errno_) in err and err.count("\n") == 1


def test_os_error_below_out_names_out(workdir, capsys, monkeypatch):
    out = workdir / "res"
    inner = str(out / "timeseries.csv")

    def load(p):
        raise PermissionError(13, "Permission denied", inner)
    monkeypatch.setattr("masndo.io.scenario.load_scenario", load)
    assert main(["simulate", "paper", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"masndo: error: --out {inner!r}: cannot be "
                          f"accessed: permission denied"), err


def test_programming_errors_still_raise(workdir, monkeypatch):
    """An OSError about no path, or a plain ValueError, is a bug: it is not
    turned into a one-line message."""
    def no_path(p):
        raise FileNotFoundError("no path given")
    monkeypatch.setattr("masndo.io.scenario.load_scenario", no_path)
    with pytest.raises(FileNotFoundError, match="no path given"):
        main(["check", "paper"])

    def bug(p):
        raise ValueError("a bug")
    monkeypatch.setattr("masndo.io.scenario.load_scenario", bug)
    with pytest.raises(ValueError, match="a bug"):
        main(["check", "paper"])


# -- the taxonomy -------------------------------------------------------------

@pytest.mark.parametrize("cls, builtin", [
    (errors.ModelError, ValueError), (errors.GraphError, ValueError),
    (errors.DimensionError, ValueError), (errors.ScenarioError, ValueError),
    (errors.SettingsError, ValueError), (errors.BlockError, ValueError),
    (errors.FMUError, ValueError), (errors.SettingsTypeError, TypeError),
    (errors.UnknownNameError, KeyError), (errors.ResourceError, MemoryError),
    (errors.InputFileError, OSError),
    (errors.SimulationError, RuntimeError),
    (errors.FMICallError, RuntimeError),
])
def test_each_error_is_a_masndo_error_and_its_builtin(cls, builtin):
    assert issubclass(cls, MasndoError) and issubclass(cls, builtin)
    assert cls.__name__ in errors.__all__


def test_unknown_name_error_prints_its_message_unquoted():
    exc = errors.UnknownNameError("no agent 'A9'; the agents are ['A1']")
    assert str(exc) == "no agent 'A9'; the agents are ['A1']"
    assert str(KeyError("x")) == "'x'"           # what it avoids


def test_problem_list_one_per_indented_line():
    exc = errors.SettingsError(["`k` bad", "`box` bad"], header="2 bad:")
    assert str(exc).splitlines() == ["2 bad:", "  - `k` bad",
                                     "  - `box` bad"]
    assert exc.problems == ["`k` bad", "`box` bad"]


def test_library_raises_are_masndo_errors():
    """A few of the converted raises, called as a user would."""
    import helpers
    from masndo.analysis.design import check_design
    from masndo.blocks.discretize import discretize
    with pytest.raises(errors.SettingsError,
                       match=r"`protocol` must be one of .*'bogus'"):
        helpers.ring_network("paper", protocol="bogus")
    net = helpers.ring_network("paper")
    with pytest.raises(errors.SettingsError) as info:
        check_design(net, k=[1.0, 2.0], box=-1.0)
    assert len(info.value.problems) == 2
    assert "(length 3), got shape (2,)" in info.value.problems[0]
    assert "`box` must be a finite number >= 0, got -1.0" in str(info.value)
    with net.closed_loop() as loop:
        with pytest.raises(KeyError) as info:
            loop.agent_subsystem("A9")
        assert isinstance(info.value, errors.UnknownNameError)
        assert str(info.value).startswith("no agent 'A9'; the agents are")
        plant = next(iter(loop.blocks["A1"].values()))
        with pytest.raises(errors.SettingsError,
                           match="`method` must be one of"):
            discretize(plant, 0.01, method="euler")


def test_a_problem_list_without_header_gets_one(capsys, monkeypatch):
    def load(p):
        raise errors.ScenarioError(["`C` must be > 0", "`tau` is missing"])
    monkeypatch.setattr("masndo.io.scenario.load_scenario", load)
    assert main(["check", "x.toml"]) == 2
    assert capsys.readouterr().err.splitlines() == [
        "masndo: error: 2 problems:", "  - `C` must be > 0",
        "  - `tau` is missing"]


@pytest.mark.parametrize("argv", [
    ["reproduce", "--out", "RO/out"],
    ["simulate", "paper", "--out", "RO/out"],
    ["sample-study", "paper", "--steps", "0.01", "--out", "RO/out"],
    ["export-fmu", "paper", "--out", "RO/paper.fmu"],
], ids=lambda a: a[0])
def test_a_read_only_folder_is_refused_before_any_work(workdir, capsys,
                                                       monkeypatch, argv):
    """A folder on a read-only file system (permission bits do not show
    it, and root ignores them): creating anything in it fails with EROFS,
    simulated here at the one place masndo tries (`masndo.outputs`). The
    command exits 2 naming --out and the system's reason, before any
    work."""
    import errno
    import tempfile
    import masndo.outputs as outputs
    ro = os.path.abspath("RO")
    os.mkdir(ro)
    real = tempfile.mkstemp

    def mkstemp(*args, dir=None, **kwargs):
        if dir is not None and os.path.abspath(dir).startswith(ro):
            raise OSError(errno.EROFS, os.strerror(errno.EROFS), dir)
        return real(*args, dir=dir, **kwargs)
    monkeypatch.setattr(outputs.tempfile, "mkstemp", mkstemp)
    for target in _WORK[argv[0]]:
        monkeypatch.setattr(target, _must_not_run(target))
    status = main(argv)
    out, err = capsys.readouterr()
    assert status == 2, err
    assert err.startswith("masndo: error: ") and "--out" in err, err
    assert os.strerror(errno.EROFS) in err, err
    assert "Traceback" not in err + out
    assert os.listdir(ro) == []
