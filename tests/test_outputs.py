"""Writing outputs (masndo.outputs): one helper for a file, one for a
folder, both whole or not at all, with the umask's modes; the umask read
without changing it; unwritable outputs refused before any computation;
and the writers that use them (SimulationResult.save, a sweep's results.csv,
exported FMUs)."""

import builtins
import contextlib
import json
import os
import stat

import pytest

import masndo
from masndo.errors import MasndoError
from masndo import outputs
from masndo.outputs import (OutputDirectory, OutputDirectoryError,
                              OutputNotWritableError, atomic_file,
                              check_writable)

MASK = 0o027                   # a umask no test machine has by default
FILE_MODE, DIR_MODE = 0o640, 0o750   # 0o666 & ~MASK, 0o777 & ~MASK


@contextlib.contextmanager
def the_umask(mask):
    old = os.umask(mask)
    try:
        yield
    finally:
        os.umask(old)


def mode_of(path):
    return stat.S_IMODE(os.stat(path).st_mode)


def current_umask():
    """The umask, read the only portable way (set and put back)."""
    mask = os.umask(0)
    os.umask(mask)
    return mask


# -- the umask ----------------------------------------------------------------

@pytest.mark.parametrize("mask", [0o022, 0o077, MASK, 0o002])
def test_umask_is_read_as_os_umask_gives_it_and_left_unchanged(mask,
                                                               monkeypatch):
    with the_umask(mask):
        calls = []
        real = os.umask
        monkeypatch.setattr(outputs.os, "umask",
                            lambda m: calls.append(m) or real(m))
        got = outputs.umask()
        monkeypatch.undo()
        assert got == mask
        assert current_umask() == mask              # unchanged
        assert calls == []                          # never set (Linux)
        assert outputs.file_mode() == 0o666 & ~mask
        assert outputs.dir_mode() == 0o777 & ~mask


def test_umask_falls_back_to_set_and_restore_without_proc(monkeypatch):
    real_open = builtins.open

    def no_proc(file, *args, **kwargs):
        if str(file).startswith("/proc/"):
            raise FileNotFoundError(2, "No such file or directory", file)
        return real_open(file, *args, **kwargs)

    with the_umask(MASK):
        monkeypatch.setattr(builtins, "open", no_proc)
        got = outputs.umask()
        monkeypatch.undo()
        assert got == MASK
        assert current_umask() == MASK              # put back


# -- one file -----------------------------------------------------------------

@pytest.mark.parametrize("binary, data", [(False, "héllo\nworld\n"),
                                          (True, b"\x00\x01\xff")])
def test_atomic_file_writes_the_content_with_the_umask_mode(tmp_path, binary,
                                                            data):
    target = tmp_path / "f.out"
    with the_umask(MASK):
        with atomic_file(target, binary=binary) as fh:
            assert os.path.dirname(fh.name) == str(tmp_path)   # beside it
            assert fh.name != str(target)
            fh.write(data)
            assert not target.exists()           # nothing there until done
    got = target.read_bytes() if binary else target.read_text("utf-8")
    assert got == data
    assert mode_of(target) == FILE_MODE
    assert os.listdir(tmp_path) == ["f.out"]


def test_atomic_file_replaces_an_existing_file_with_the_umask_mode(tmp_path):
    target = tmp_path / "f.txt"
    target.write_text("old")
    os.chmod(target, 0o600)
    with the_umask(0o022):
        with atomic_file(target) as fh:
            fh.write("new")
    assert target.read_text() == "new"
    assert mode_of(target) == 0o644


def test_atomic_file_failing_writer_keeps_the_file_and_leaves_no_temporary(
        tmp_path):
    target = tmp_path / "f.txt"
    target.write_text("previous")
    with pytest.raises(ZeroDivisionError):
        with atomic_file(target) as fh:
            fh.write("half of the new content")
            1 / 0
    assert target.read_text() == "previous"
    assert os.listdir(tmp_path) == ["f.txt"]
    with pytest.raises(KeyError):                # and when there was none
        with atomic_file(tmp_path / "g.txt") as fh:
            fh.write("x")
            raise KeyError("g")
    assert os.listdir(tmp_path) == ["f.txt"]


def test_first_writer_wins(tmp_path):
    target = tmp_path / "kernel.py"
    with atomic_file(target, keep_existing=True) as fh:   # none yet: ours
        fh.write("first")
    assert target.read_text() == "first"
    with atomic_file(target, keep_existing=True) as fh:   # exists: kept
        fh.write("second")
    assert target.read_text() == "first"
    # another writer finishes while this one writes: the other's is kept
    other = tmp_path / "other.py"
    with atomic_file(other, keep_existing=True) as fh:
        fh.write("late")
        other.write_text("early")
    assert other.read_text() == "early"
    assert sorted(os.listdir(tmp_path)) == ["kernel.py", "other.py"]


def test_first_writer_wins_falls_back_to_replace_without_hard_links(
        tmp_path, monkeypatch):
    def no_link(src, dst):
        raise PermissionError(1, "Operation not permitted")
    monkeypatch.setattr(outputs.os, "link", no_link)
    target = tmp_path / "kernel.py"
    with atomic_file(target, keep_existing=True) as fh:
        fh.write("text")
    assert target.read_text() == "text"
    assert os.listdir(tmp_path) == ["kernel.py"]


# -- one folder ---------------------------------------------------------------

GEN = "masndo test-writer"


def _write_output(tmp, text):
    with open(os.path.join(tmp, "marker.json"), "w") as f:
        json.dump({"generator": GEN}, f)
    with open(os.path.join(tmp, "data.txt"), "w") as f:
        f.write(text)


def test_folder_is_written_whole_with_the_umask_modes(tmp_path):
    out = tmp_path / "deep" / "out"
    with the_umask(MASK):
        target = OutputDirectory(out, GEN, "marker.json")
        with target.writing() as tmp:
            assert os.path.dirname(tmp) == str(out.parent)
            assert mode_of(tmp) == DIR_MODE
            _write_output(tmp, "one")
            assert not out.exists()
    assert sorted(os.listdir(out)) == ["data.txt", "marker.json"]
    assert (out / "data.txt").read_text() == "one"
    assert mode_of(out) == DIR_MODE
    assert mode_of(out / "data.txt") == FILE_MODE
    assert os.listdir(out.parent) == ["out"]


def test_folder_refuses_a_foreign_folder_and_leaves_it(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "precious.txt").write_text("keep me")
    with pytest.raises(OutputDirectoryError) as info:
        OutputDirectory(out, GEN, "marker.json")
    msg = str(info.value)
    assert str(out) in msg and "not empty" in msg and GEN in msg
    assert "marker.json" in msg and "remove it" in msg
    assert isinstance(info.value, (MasndoError, ValueError))
    # a marker of another generator is foreign too
    (out / "marker.json").write_text(json.dumps({"generator": "other"}))
    with pytest.raises(OutputDirectoryError, match="not empty"):
        OutputDirectory(out, GEN, "marker.json")
    assert sorted(os.listdir(out)) == ["marker.json", "precious.txt"]
    assert os.listdir(tmp_path) == ["out"]


def test_folder_refuses_a_file(tmp_path):
    out = tmp_path / "out"
    out.write_text("a file")
    with pytest.raises(OutputDirectoryError, match="not a directory"):
        OutputDirectory(out, GEN, "marker.json")
    assert out.read_text() == "a file"


def test_folder_replaces_an_earlier_output_of_its_generator(tmp_path):
    out = tmp_path / "out"
    with OutputDirectory(out, GEN, "marker.json").writing() as tmp:
        _write_output(tmp, "one")
        open(os.path.join(tmp, "stale.txt"), "w").close()
    with OutputDirectory(out, GEN, "marker.json").writing() as tmp:
        _write_output(tmp, "two")
    assert sorted(os.listdir(out)) == ["data.txt", "marker.json"]  # whole
    assert (out / "data.txt").read_text() == "two"
    assert os.listdir(tmp_path) == ["out"]


def test_folder_failure_leaves_nothing_and_the_earlier_output(tmp_path):
    out = tmp_path / "out"
    with pytest.raises(RuntimeError, match="boom"):
        with OutputDirectory(out, GEN, "marker.json").writing() as tmp:
            _write_output(tmp, "one")
            raise RuntimeError("boom")
    assert os.listdir(tmp_path) == []
    with OutputDirectory(out, GEN, "marker.json").writing() as tmp:
        _write_output(tmp, "one")
    with pytest.raises(RuntimeError, match="boom"):
        with OutputDirectory(out, GEN, "marker.json").writing() as tmp:
            _write_output(tmp, "two")
            raise RuntimeError("boom")
    assert (out / "data.txt").read_text() == "one"
    assert os.listdir(tmp_path) == ["out"]


def test_a_failed_rename_puts_the_earlier_output_back(tmp_path, monkeypatch):
    out = tmp_path / "out"
    with OutputDirectory(out, GEN, "marker.json").writing() as tmp:
        _write_output(tmp, "one")
    real = os.rename

    def fail_on_partial(src, dst):
        if ".partial-" in os.path.basename(src):
            raise OSError(28, "No space left on device")
        return real(src, dst)

    monkeypatch.setattr(outputs.os, "rename", fail_on_partial)
    with pytest.raises(OSError, match="No space left"):
        with OutputDirectory(out, GEN, "marker.json").writing() as tmp:
            _write_output(tmp, "two")
    monkeypatch.undo()
    assert (out / "data.txt").read_text() == "one"
    assert os.listdir(tmp_path) == ["out"]


# -- can it be written? -------------------------------------------------------

@pytest.mark.parametrize("below", ["out", "a/b/out.csv"])
def test_a_parent_that_is_a_regular_file_is_refused(tmp_path, below):
    blocker = tmp_path / "results.txt"
    blocker.write_text("not a folder")
    path = blocker / below
    with pytest.raises(OutputDirectoryError) as info:
        check_writable(path, what="--out")
    err = info.value
    assert isinstance(err, OutputNotWritableError)
    assert isinstance(err, MasndoError) and isinstance(err, OSError)
    msg = str(err)
    assert msg.startswith(f"cannot write --out {str(path)!r}: ")
    assert f"{str(blocker)!r} is a regular file, not a folder" in msg
    assert "give a path" in msg
    assert err.path == str(path)
    assert blocker.read_text() == "not a folder"
    assert os.listdir(tmp_path) == ["results.txt"]


def test_output_directory_refuses_an_unwritable_place_at_once(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("")
    with pytest.raises(OutputNotWritableError, match="is a regular file"):
        OutputDirectory(blocker / "out", GEN, "marker.json")


def test_a_folder_where_nothing_can_be_created_is_refused(tmp_path,
                                                          monkeypatch):
    """Root ignores permission bits, so the failure of the trial file is
    simulated; the message carries the system's reason."""
    def refuse(*args, **kwargs):
        raise PermissionError(13, "Permission denied")
    monkeypatch.setattr(outputs.tempfile, "mkstemp", refuse)
    path = tmp_path / "sub" / "out"
    with pytest.raises(OutputNotWritableError) as info:
        check_writable(path)
    msg = str(info.value)
    assert str(path) in msg and str(tmp_path) in msg
    assert "(Permission denied)" in msg and "writable" in msg
    assert info.value.reason == "Permission denied"


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes anywhere")
def test_a_read_only_folder_is_refused(tmp_path):
    ro = tmp_path / "ro"
    ro.mkdir()
    os.chmod(ro, 0o555)
    try:
        with pytest.raises(OutputNotWritableError, match="Permission denied"):
            check_writable(ro / "out")
        with pytest.raises(OutputNotWritableError, match="Permission denied"):
            check_writable(ro)
    finally:
        os.chmod(ro, 0o755)
    assert os.listdir(ro) == []


def test_writable_places_pass_and_leave_nothing(tmp_path):
    check_writable(tmp_path)                     # an existing folder
    check_writable(tmp_path / "new" / "deeper")  # below a missing folder
    (tmp_path / "f.csv").write_text("x")
    check_writable(tmp_path / "f.csv")           # an existing file
    assert os.listdir(tmp_path) == ["f.csv"]


# -- SimulationResult.save ----------------------------------------------------

@pytest.fixture(scope="module")
def short_run():
    from helpers import ring_network
    return masndo.simulate(ring_network("paper", N=2), horizon=0.2, dt=0.05,
                           t_after=0.1)


def test_save_refuses_a_foreign_folder(short_run, tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    with pytest.raises(OutputDirectoryError) as info:
        short_run.save(out)
    assert str(out) in str(info.value) and "not empty" in str(info.value)
    assert os.listdir(out) == ["notes.txt"]
    assert os.listdir(tmp_path) == ["run"]
    # a metrics.json someone else wrote does not make it an earlier run
    (out / "metrics.json").write_text(json.dumps({"t_after": 1.0}))
    with pytest.raises(OutputDirectoryError, match="metrics.json"):
        short_run.save(out)
    assert sorted(os.listdir(out)) == ["metrics.json", "notes.txt"]


def test_save_replaces_its_earlier_output_whole(short_run, tmp_path):
    out = tmp_path / "run"
    with the_umask(MASK):
        short_run.save(out, writers=[
            lambda d: open(os.path.join(d, "fig.png"), "w").close()])
        assert sorted(os.listdir(out)) == ["fig.png", "metrics.json",
                                           "timeseries.csv"]
        metrics = json.loads((out / "metrics.json").read_text())
        assert metrics["generator"] == short_run.SAVE_GENERATOR
        assert metrics["t_after"] == 0.1
        short_run.save(out, extra_metrics={"note": "again",
                                           "generator": "not this"})
    assert sorted(os.listdir(out)) == ["metrics.json", "timeseries.csv"]
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["note"] == "again"
    assert metrics["generator"] == "masndo.SimulationResult.save"
    assert mode_of(out) == DIR_MODE
    assert mode_of(out / "timeseries.csv") == FILE_MODE
    assert mode_of(out / "metrics.json") == FILE_MODE
    assert os.listdir(tmp_path) == ["run"]


# -- the writers that use the helpers -----------------------------------------

SWEEP = """
[sweep]
scenario = "paper"
draws = 1

[grid]
"defaults.tau" = [0.01, 0.02]
"""


def test_results_csv_and_batches_get_the_umask_mode(tmp_path):
    from masndo.studies.sweeps import load_sweep
    from masndo.studies.sweeps.store import ResultStore, read_results
    (tmp_path / "sweep.toml").write_text(SWEEP)
    sweep = load_sweep(tmp_path / "sweep.toml")
    run = sweep.runs()[0]
    out = tmp_path / "out"
    with the_umask(MASK):
        store = ResultStore(out, sweep)
        row = {"run_id": run.run_id, "point": 0, "draw": 0,
               "status": "failed", "error": "by hand", "engine": "fused",
               "elapsed_s": 0.5, "batch": "b0", "params": {}, "metrics": {}}
        assert store.add("b0", [row]) == 1
        csv_path = store.write_csv()
    assert mode_of(csv_path) == FILE_MODE
    assert mode_of(out / "sweep.json") == FILE_MODE
    assert mode_of(out / "batches" / "b0.json") == FILE_MODE
    rows = read_results(out)
    assert [(r["run_id"], r["status"], r["error"]) for r in rows] == [
        (run.run_id, "failed", "by hand")]
    assert sorted(os.listdir(out)) == ["batches", "results.csv",
                                       "sweep.json"]


def test_a_sweep_folder_below_a_file_is_refused(tmp_path):
    from masndo.studies.sweeps import load_sweep
    from masndo.studies.sweeps.store import ResultStore
    (tmp_path / "sweep.toml").write_text(SWEEP)
    blocker = tmp_path / "blocker"
    blocker.write_text("")
    with pytest.raises(OutputNotWritableError, match="--out .*regular file"):
        ResultStore(blocker / "out", load_sweep(tmp_path / "sweep.toml"))


def test_an_unreadable_batch_file_is_named(tmp_path):
    from masndo.studies.sweeps import load_sweep
    from masndo.studies.sweeps.spec import SweepError
    from masndo.studies.sweeps.store import ResultStore
    (tmp_path / "sweep.toml").write_text(SWEEP)
    sweep = load_sweep(tmp_path / "sweep.toml")
    out = tmp_path / "out"
    ResultStore(out, sweep)
    bad = out / "batches" / "b0.json"
    bad.write_text("[{")
    with pytest.raises(SweepError) as info:
        ResultStore(out, sweep)
    assert str(bad) in str(info.value) and "delete that file" in str(
        info.value)


def test_an_exported_fmu_gets_the_umask_mode(tmp_path):
    from masndo.fmu import export_fmu
    with the_umask(MASK):
        path = export_fmu("paper", tmp_path / "paper.fmu")
    assert path == str(tmp_path / "paper.fmu")
    assert mode_of(path) == FILE_MODE
    assert os.listdir(tmp_path) == ["paper.fmu"]


def test_export_fmu_refuses_an_unwritable_path_before_compiling(
        tmp_path, monkeypatch):
    from masndo.errors import FMUError
    from masndo.fmu import export as export_module
    from masndo.fmu import export_fmu

    def no_compiling(*args):
        raise AssertionError("compiled before checking the path")

    def refuse(*args, **kwargs):
        raise OSError(30, "Read-only file system")
    monkeypatch.setattr(export_module, "_compile", no_compiling)
    monkeypatch.setattr(outputs.tempfile, "mkstemp", refuse)
    path = tmp_path / "paper.fmu"
    with pytest.raises(FMUError) as info:
        export_fmu("paper", path)
    msg = str(info.value)
    assert f"cannot write `path` {str(path)!r}" in msg
    assert "(Read-only file system)" in msg
    assert os.listdir(tmp_path) == []
