"""Parameter sweeps on Dask (masndo.studies.sweeps, `masndo sweep`).

Oracles: runs simulated directly (`Scenario.run` on the run's own
scenario), the same sweep on another cluster (bitwise equal metrics), an
uninterrupted sweep (after an interrupted one is resumed), and counts
worked out by hand from the sweep file.
"""

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

import masndo
from masndo.loop.metrics import METRIC_KEYS
from masndo.studies.sweeps import load_sweep, parse_sweep, run_sweep
from masndo.studies.sweeps.report import write_report
from masndo.errors import ClusterError, SettingsError
from masndo.studies.sweeps.spec import SweepError

pd = pytest.importorskip("pandas")

FAST = """
[sweep]
scenario = "paper"
seed = 3
draws = {draws}
engine = "{engine}"
batch = {batch}

[simulation]
horizon = {horizon}
t_after = 0.5

[grid]
"defaults.C.0" = [60.0, 100.0]
"defaults.tau" = {{ start = 0.01, stop = 0.03, num = 2 }}

[random]
"agents.*.disturbance.*.*.*.amplitude" = {{ scale = [0.8, 1.2] }}
"agents.*.x0.*" = {{ perturb = 0.02 }}
"""


def _write(tmp_path, text, name="sweep.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def _fast(tmp_path, draws=5, engine="fused", batch=4, horizon=1.0,
          name="sweep.toml"):
    return _write(tmp_path, FAST.format(draws=draws, engine=engine,
                                        batch=batch, horizon=horizon), name)


#: Seconds a cluster test waits for something to happen (a scheduler to
#: answer, a task to finish) before it fails saying what did not happen:
#: generous, for a loaded machine; only a hang reaches it.
DEADLINE = 120


def _wait_for(cond, what, proc=None, timeout=DEADLINE):
    """Poll `cond()` until it is true; fail naming `what` after `timeout`
    seconds, or at once if `proc` (a subprocess) has ended."""
    deadline = time.monotonic() + timeout
    while not cond():
        if proc is not None and proc.poll() is not None:
            out, err = proc.communicate()
            if isinstance(err, bytes):
                err = err.decode(errors="replace")
            pytest.fail(f"the process ended (status {proc.returncode}) "
                        f"before {what}; its stderr:\n{err[-3000:]}")
        if time.monotonic() > deadline:
            pytest.fail(f"{what}: not within {timeout} s")
        time.sleep(0.05)


def _batches(out):
    """The batch files a sweep folder holds so far."""
    return list((Path(out) / "batches").glob("*.json")) \
        if (Path(out) / "batches").exists() else []


def _metrics_table(out):
    df = pd.read_csv(Path(out) / "results.csv", dtype=str,
                     keep_default_na=False)
    cols = ["run_id", "status", "error", "engine", "drawn"] + \
        [c for c in df.columns if c.startswith("param:")] + list(METRIC_KEYS)
    return df[cols].sort_values("run_id").reset_index(drop=True)


# -------------------------------------------------------------- sweep files

def test_runs_of_a_sweep_file(tmp_path):
    sw = load_sweep(_fast(tmp_path, draws=5))
    runs = sw.runs()
    assert len(runs) == 2 * 2 * 5                 # grid x draws
    assert len({r.run_id for r in runs}) == 20
    assert sorted({tuple(sorted(r.params.items())) for r in runs}) == sorted(
        {(("defaults.C.0", c), ("defaults.tau", t))
         for c in (60.0, 100.0) for t in (0.01, 0.03)})
    # the same file means the same runs; ids do not depend on the order of
    # the grid's keys
    again = load_sweep(_fast(tmp_path, draws=5, name="again.toml")).runs()
    assert [r.run_id for r in again] == [r.run_id for r in runs]
    text = _fast(tmp_path).read_text().replace(
        '"defaults.C.0" = [60.0, 100.0]\n"defaults.tau" = { start = 0.01, '
        'stop = 0.03, num = 2 }', '"defaults.tau" = [0.01, 0.03]\n'
        '"defaults.C.0" = [60.0, 100.0]')
    swapped = load_sweep(_write(tmp_path, text, "swapped.toml")).runs()
    assert {r.run_id for r in swapped} == {r.run_id for r in runs}
    # draws are reproducible, differ between draws, and follow the seed
    d0, drawn0 = runs[0].document(sw)
    _, drawn0b = runs[0].document(sw)
    assert drawn0 == drawn0b
    _, drawn1 = runs[1].document(sw)
    assert drawn0 != drawn1
    amp = drawn0["agents.*.disturbance.*.*.*.amplitude"]
    base = [t["amplitude"] for a in sw.base["agents"]
            for lv in a["disturbance"] for c in lv for t in c]
    ratio = np.array(amp) / np.array(base)
    assert len(amp) == 16 and np.all((ratio >= 0.8) & (ratio <= 1.2))
    assert d0["defaults"]["C"][0] == runs[0].params["defaults.C.0"]
    other = parse_sweep({**_toml(_fast(tmp_path)), "sweep": {
        **_toml(_fast(tmp_path))["sweep"], "seed": 4}},
        base_dir=tmp_path).runs()
    assert other[0].run_id != runs[0].run_id
    # draw k is the same at every grid point (common random numbers) ...
    at = {(r.point, r.draw): r for r in runs}
    assert at[(0, 2)].document(sw)[1] == at[(3, 2)].document(sw)[1]
    # ... and does not depend on the order of [random]
    data = _toml(_fast(tmp_path))
    data["random"] = dict(reversed(list(data["random"].items())))
    rev = parse_sweep(data, base_dir=tmp_path)
    assert [r.run_id for r in rev.runs()] == [r.run_id for r in runs]
    assert rev.runs()[7].document(rev)[1] == runs[7].document(sw)[1]


def _toml(path):
    import tomllib
    with open(path, "rb") as f:
        return tomllib.load(f)


def test_zip_columns_may_repeat_and_draws_may_vary_around_grid_values(
        tmp_path):
    sw = parse_sweep({
        "sweep": {"scenario": "paper", "draws": 2},
        "grid": {"defaults.tau": [0.01, 0.02]},
        "zip": {"protocol": ["paper", "paper", "corrected"],
                "ndo": [True, False, True]},
        "random": {"defaults.tau": {"perturb": 0.001}}}, base_dir=tmp_path)
    runs = sw.runs()
    assert len(runs) == 2 * 3 * 2
    doc, drawn = runs[0].document(sw)
    assert abs(doc["defaults"]["tau"] - 0.01) < 0.01 and \
        doc["defaults"]["tau"] == drawn["defaults.tau"][0] != 0.01


def test_ranges_and_zip(tmp_path):
    sw = parse_sweep({
        "sweep": {"scenario": "paper"},
        "grid": {"defaults.C.1": {"start": 5.0, "stop": 20.0, "step": 5.0},
                 "defaults.tau": {"start": 0.01, "stop": 0.04, "num": 3,
                                  "log": True}},
        "zip": {"protocol": ["corrected", "paper"], "ndo": [True, False]}})
    assert sw.grid["defaults.C.1"] == [5.0, 10.0, 15.0, 20.0]
    np.testing.assert_allclose(sw.grid["defaults.tau"], [0.01, 0.02, 0.04])
    runs = sw.runs()
    assert len(runs) == 4 * 3 * 2
    assert {(r.params["protocol"], r.params["ndo"]) for r in runs} == {
        ("corrected", True), ("paper", False)}
    doc, _ = runs[-1].document(sw)
    sc = masndo.parse_scenario(doc, base_dir=sw.base_dir)
    assert sc.network.protocol == "paper" and not sc.network.use_ndo
    assert sc.network.agents[0].C[1][0, 0] == 20.0


def test_agents_without_a_name_are_addressed_by_their_default_name(
        tmp_path):
    # the scenario parser names an unnamed agent A<k+1>; so does a path
    text = (Path(masndo.io.scenario.shipped_scenario("paper")).read_text()
            .replace('name = "A2"\n', "").replace('name = "A3"\n', ""))
    (tmp_path / "unnamed.toml").write_text(text)
    sw = parse_sweep({"sweep": {"scenario": "unnamed.toml"},
                      "grid": {"agents.A3.x0.0": [0.25, 0.5]}},
                     base_dir=tmp_path)
    doc, _ = sw.runs()[1].document(sw)
    assert "name" not in doc["agents"][2]
    sc = masndo.parse_scenario(doc, base_dir=tmp_path)
    assert list(sc.network.topology.names) == ["A1", "A2", "A3", "A4"]
    assert sc.network.agents[2].x0[0] == 0.5
    with pytest.raises(SweepError, match=r"no agent named `A5`"):
        parse_sweep({"sweep": {"scenario": "unnamed.toml"},
                     "grid": {"agents.A5.x0.0": [0.5]}}, base_dir=tmp_path)


@pytest.mark.parametrize("table, match", [
    ({"grid": {"defaults.Cx": [1.0]}}, r"`defaults.Cx` unknown key"),
    ({"grid": {"defaults.C.0.gain": [1.0]}}, r"is a value, not a table"),
    ({"grid": {"graph.edges.x": [1.0]}}, r"no `edges` in graph"),
    ({"grid": {"agents.B7.x0.0": [1.0]}}, r"no agent named `B7`"),
    ({"grid": {"defaults.C.5": [1.0]}}, r"`5` is not an index"),
    ({"grid": {"defaults.tau": []}}, r"`grid.defaults.tau` must not be empty"),
    ({"grid": {"defaults.tau": {"start": 0.05, "stop": 0.01,
                                "step": 0.01}}},
     r"`grid.defaults.tau.step` must be a finite number going from start"),
    ({"grid": {"defaults.tau": {"start": 0.01, "stop": 0.05}}},
     r"exactly one of num and step"),
    ({"grid": {"defaults.tau": "fast"}}, r"must be a list"),
    ({"grid": {"defaults.tau": ["fast", 0.02]}},
     r"`defaults.tau` must be a number; found 'fast'"),
    ({"grid": {"defaults.C.0": [100.0, [1, 2, 3]]}},
     r"(?s)the run with \{\"defaults.C.0\": \[1, 2, 3\]\}.*`defaults.C\[0\]` "
     r"must be .* not of shape \(3,\)"),
    ({"grid": {"defaults.tau": [0.02, 0.02]}}, r"repeated values"),
    ({"grid": {"defaults": {"tau": [0.02]}}}, r"quote the path"),
    ({"grid": {"defaults.tau": {"start": 0.01, "stop": 0.05, "num": 1}}},
     r"must have start = stop with num = 1"),
    ({"grid": {"defaults.tau": {"start": 0.01, "stop": 0.05, "step": 0.01,
                                "log": True}}}, r"log goes with num"),
    ({"sweep": {"scenario": "paper", "draws": 3}},
     r"`sweep.draws` must be 1 without \[random\]"),
    ({"sweep": {"scenario": "paper", "draws": 2},
      "grid": {"defaults.tau": [0.01, 0.02]},
      "random": {"defaults.tau": {"uniform": [0.01, 0.03]}}},
     r"`random.defaults.tau` and `grid.defaults.tau` set the same values"),
    ({"sweep": {"scenario": "paper", "draws": 2},
      "random": {"agents.A1.params": {"scale": [0.9, 1.1]}}},
     r"scale needs a value to scale"),
    ({"grid": {"defaults.C.0": [50.0, 100.0], "defaults.C": [[60.0, 10.0]]}},
     r"`grid.defaults.C` and `grid.defaults.C.0` set the same values"),
    ({"sweep": {"scenario": "paper", "draws": 2},
      "random": {"agents.*.x0.0": {"uniform": [0, 1]},
                 "agents.A1.x0.0": {"uniform": [0, 1]}}},
     r"`random.agents.A1.x0.0` and `random.agents.\*.x0.0` set the same"),
    ({"zip": {"protocol": ["paper", "paper"], "ndo": [True, True]}},
     r"repeated rows"),
    ({"grid": {"defaults.tau": {"start": 0.01, "stop": 0.04, "num": 3,
                                "log": "no"}}},
     r"`grid.defaults.tau.log` must be true or false"),
    ({"sweep": {"scenario": "."}}, r"cannot be read as a scenario file"),
    ({"zip": {"protocol": ["paper"], "ndo": [True, False]}},
     r"equal lengths"),
    ({"random": {"defaults.tau": {"uniform": [0.01, 0.02]}}},
     r"`sweep.draws` is required"),
    ({"sweep": {"scenario": "paper", "draws": 2},
      "random": {"defaults.tau": {"gauss": 1}}}, r"one distribution"),
    ({"sweep": {"scenario": "paper", "draws": 2},
      "random": {"protocol": {"scale": [0.5, 2.0]}}}, r"needs a number"),
    ({"sweep": {"scenario": "nowhere.toml"}}, r"no such scenario file"),
    ({"sweep": {"scenario": "paper", "workers": 3}}, r"unknown key"),
    ({"sweep": {"scenario": "paper", "draws": 0}}, r"integer >= 1"),
    ({"grids": {}}, r"unknown table"),
])
def test_bad_sweep_files_are_refused(tmp_path, table, match):
    data = {"sweep": {"scenario": "paper"}, **table}
    with pytest.raises(SweepError, match=match):
        parse_sweep(data, base_dir=tmp_path)


@pytest.mark.parametrize("table, problems", [
    # a TOML date is no value of a scenario: refused, shown as TOML writes it
    ({"grid": {"defaults.tau": [__import__("datetime").date(1979, 5, 27),
                                0.02]}},
     ["`grid.defaults.tau[0]` must be a number, a string, true/false, a "
      "list or a table (a scenario holds no dates or times); found "
      "1979-05-27; write the value as a number or a string"]),
    # the one number check, with its fix
    ({"sweep": {"scenario": "paper", "draws": 2},
      "random": {"agents.*.x0.*": {"perturb": "0.05"}}},
     ["`random.agents.*.x0.*.perturb` must be a number >= 0, not a string; "
      "found '0.05'; write 0.05 without quotes"]),
    ({"sweep": {"scenario": "paper", "draws": 2},
      "random": {"defaults.C.1": {"uniform": [5.0, "15"]}}},
     ["`random.defaults.C.1.uniform[1]` must be a number, not a string; "
      "found '15'; write 15 without quotes"]),
    # one problem for one mistake
    ({"sweep": {"scenario": "paper", "draws": 0}},
     ["`sweep.draws` must be an integer >= 1; found 0; e.g. draws = 20"]),
    ({"sweep": {"scenario": "paper", "name": 3}},
     ["`sweep.name` must be a string (the sweep's name in its report); "
      "found 3; e.g. name = \"gains\""]),
])
def test_bad_spec_values_one_problem_each(tmp_path, table, problems):
    data = {"sweep": {"scenario": "paper"}, **table}
    with pytest.raises(SweepError) as info:
        parse_sweep(data, base_dir=tmp_path)
    assert info.value.problems == problems
    assert "Traceback" not in str(info.value)


def test_a_random_path_typo_gets_did_you_mean(tmp_path):
    data = {"sweep": {"scenario": "paper", "draws": 2}, "random": {
        "agents.*.disturbance.*.*.*.amplitud": {"scale": [0.8, 1.2]}}}
    with pytest.raises(SweepError) as info:
        parse_sweep(data, base_dir=tmp_path)
    (prob,) = info.value.problems
    assert prob.startswith("`random.agents.*.disturbance.*.*.*.amplitud` ")
    assert "did you mean `amplitude`?" in prob


TWO_AGENTS = """
[graph]
adjacency = [[0, 1], [1, 0]]
pinning = [1, 0]
[leader]
components = [[{ amplitude = 1.0, frequency = 0.5 }],
              [{ amplitude = 1.0, frequency = 0.5, basis = "cos" }]]
[defaults]
model = "paper"
C = [100.0, 10.0]
tau = 0.02
[[agents]]
name = "A1"
x0 = [0.4, 0.0, 0.3, 0.0]
disturbance = [[[{ amplitude = 0.3, frequency = 0.5 }], []], [[], []]]
[[agents]]
name = "A2"
x0 = [0.3, 0.2, 0.0, 0.0]
"""


def test_a_star_path_missing_in_some_entries_names_them(tmp_path):
    """``agents.*.disturbance...`` when A2 has no disturbance: not
    "selects nothing" (it selects A1's), but which entries lack the key,
    since a `*` sweep must reach every agent it names."""
    _write(tmp_path, TWO_AGENTS, "two.toml")
    data = {"sweep": {"scenario": "two.toml", "draws": 2}, "random": {
        "agents.*.disturbance.0.0.0.amplitude": {"scale": [0.8, 1.2]}}}
    with pytest.raises(SweepError) as info:
        parse_sweep(data, base_dir=tmp_path)
    (prob,) = info.value.problems
    assert "selects nothing" not in prob
    assert "reaches only some of the 2 entries `agents.*` selects: no " \
        "`disturbance` in agents.A2 (agents.A2 has ['name', 'x0'])" in prob
    assert "give `disturbance` to each of them" in prob
    # named instead of `*`, the path selects A1's disturbance
    data["random"] = {"agents.A1.disturbance.0.0.0.amplitude":
                      {"scale": [0.8, 1.2]}}
    assert len(parse_sweep(data, base_dir=tmp_path).runs()) == 2


def test_a_date_in_a_sweep_file_through_the_cli(tmp_path, capsys):
    from masndo.cli import main
    path = _write(tmp_path, '[sweep]\nscenario = "paper"\n[grid]\n'
                  '"defaults.tau" = [1979-05-27, 0.02]\n')
    assert main(["sweep", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert "`grid.defaults.tau[0]`" in err and "found 1979-05-27;" in err
    assert "Traceback" not in err and "datetime" not in err


@pytest.mark.parametrize("rows, says", [(1, "1 run recorded (0 failed)"),
                                        (2, "2 runs recorded (0 failed)")])
def test_the_sweep_summary_counts_runs(tmp_path, capsys, monkeypatch, rows,
                                       says):
    import masndo.studies.sweeps as sweeps
    from masndo.cli import main

    class Store:
        out = tmp_path / "out"
        def __init__(self):
            self.rows = {k: {"status": "done"} for k in range(rows)}
    monkeypatch.setattr(sweeps, "load_sweep", lambda path: None)
    monkeypatch.setattr(sweeps, "run_sweep", lambda *a, **k: Store())
    assert main(["sweep", "s.toml", "--out", str(tmp_path / "out"),
                 "--workers", "1", "--quiet"]) == 0
    assert capsys.readouterr().out.startswith(says + " in ")


def test_bad_execution_settings_are_refused_before_any_run(tmp_path):
    sw = load_sweep(_fast(tmp_path))
    with pytest.raises(SettingsError, match="--workers 0: the number of "
                                            "worker processes must be an "
                                            "integer >= 1"):
        run_sweep(sw, tmp_path / "a", workers=0, progress=False)
    with pytest.raises(SettingsError, match="not an address"):
        run_sweep(sw, tmp_path / "b", scheduler="localhost", progress=False)
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()
    port = _free_port()                        # nobody listens there
    with pytest.raises(ClusterError, match=r"no Dask scheduler answered "
                                           r"within 2 s"):
        run_sweep(sw, tmp_path / "c", scheduler=f"tcp://127.0.0.1:{port}",
                  progress=False, connect_timeout=2.0)
    assert not list((tmp_path / "c" / "batches").glob("*"))
    sched = subprocess.Popen(
        [sys.executable, "-m", "dask", "scheduler", "--host", "127.0.0.1",
         "--port", str(port), "--no-dashboard"], stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        from dask.distributed import Client
        deadline = time.monotonic() + DEADLINE
        while True:                              # until it is up
            try:
                Client(f"tcp://127.0.0.1:{port}", timeout=2).close()
                break
            except OSError:
                assert time.monotonic() < deadline, (
                    f"the test's `dask scheduler` on port {port} did not "
                    f"answer within {DEADLINE} s")
        with pytest.raises(ClusterError, match="answers but has no worker"):
            run_sweep(sw, tmp_path / "c2", scheduler=f"127.0.0.1:{port}/",
                      progress=False, connect_timeout=3.0)
    finally:
        os.killpg(sched.pid, signal.SIGKILL)
        sched.wait(timeout=30)
    (tmp_path / "d").mkdir()
    (tmp_path / "d" / "notes.txt").write_text("mine")
    with pytest.raises(SweepError, match="not a sweep's folder"):
        run_sweep(sw, tmp_path / "d", progress=False)
    r = subprocess.run([sys.executable, "-m", "masndo", "sweep",
                        str(_fast(tmp_path)), "--out", str(tmp_path / "e"),
                        "--workers", "2", "--scheduler", "tcp://x:1"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "not both" in r.stderr


def _worker_settings():
    import dask
    import distributed              # noqa: F401  (loads its config)
    return (dask.config.get("distributed.worker.profile.enabled"),
            dask.config.get("distributed.admin.tick.interval"),
            dask.config.get("distributed.worker.memory.monitor-interval"),
            dask.config.get("distributed.admin.system-monitor.interval"),
            os.environ.get("MALLOC_TRIM_THRESHOLD_"))


def test_the_embedded_cluster_runs_with_quiet_workers(monkeypatch):
    """`QUIET` reaches the worker processes (their config and the
    environment their nanny spawns them with), and only the embedded
    cluster's: this process keeps Dask's defaults."""
    from masndo.studies import parallel
    monkeypatch.delenv("MALLOC_TRIM_THRESHOLD_", raising=False)
    before, environ = _worker_settings(), dict(os.environ)
    client, cluster = parallel._connect(None, 1, 5.0)
    try:
        got = set(client.run(_worker_settings).values())
    finally:
        client.close()
        cluster.close()
        parallel._restore_environ(environ)   # what the nanny wrote here
    assert got == {(False, "1s", "1s", "5s", None)}
    assert _worker_settings() == before and before[0] is True


def _sigint_state():
    return (signal.getsignal(signal.SIGINT),
            signal.SIGINT in signal.pthread_sigmask(signal.SIG_BLOCK, []))


def test_the_embedded_cluster_s_workers_ignore_sigint():
    """Each worker ignores SIGINT (and starts with it blocked), so a
    Ctrl-C reaches the client only; this process's own handling of SIGINT
    is as before, and so is its environment."""
    from masndo.studies.parallel import Cluster
    before, environ = _sigint_state(), dict(os.environ)
    with Cluster(workers=2) as cluster:
        assert cluster.threads == 2
        got = cluster.client.run(_sigint_state)
        assert _sigint_state() == before
    assert len(got) == 2
    assert set(got.values()) == {(signal.SIG_IGN, True)}
    assert before == (signal.default_int_handler, False)
    assert _sigint_state() == before and dict(os.environ) == environ


def _square_after(x, delay):
    time.sleep(delay)
    if x < 0:
        raise ValueError(f"negative: {x}")
    return x * x


def test_the_runner_runs_at_most_limit_jobs_and_hands_back_errors():
    """`Cluster.run` with a limit submits no more jobs than the limit (the
    names it reports running), returns every job's value or its error,
    and a job's error is re-raised by `Finished.result`."""
    from masndo.studies.parallel import Cluster, Job
    jobs = [Job(f"x={x}", _square_after, (x, 0.2)) for x in (3, -1, 2, 5)]
    seen = []
    with Cluster(workers=2) as cluster:
        finished = cluster.run(jobs, limit=cluster.threads)
        seen.append(cluster.running())
        out = {}
        for fin in finished:
            out[fin.name] = fin
            seen.append(cluster.running())
    assert seen[0] == ["x=3", "x=-1"]             # the first two, in order
    assert all(len(r) <= 2 for r in seen) and seen[-1] == []
    assert {n: f.value for n, f in out.items() if f.error is None} == {
        "x=3": 9, "x=2": 4, "x=5": 25}
    assert isinstance(out["x=-1"].error, ValueError)
    with pytest.raises(ValueError, match="negative: -1"):
        out["x=-1"].result()
    with pytest.raises(ClusterError, match="the cluster is not open"):
        next(iter(cluster.run(jobs)))


def test_a_sweep_leaves_this_process_environment_as_it_was(tmp_path,
                                                           monkeypatch):
    """Dask's nannies write OMP_NUM_THREADS and the like into the client's
    environment; `run_sweep` puts it back."""
    monkeypatch.delenv("OMP_NUM_THREADS", raising=False)
    monkeypatch.setenv("MASNDO_TEST_MARK", "kept")
    before = dict(os.environ)
    sw = load_sweep(_fast(tmp_path, draws=1))
    run_sweep(sw, tmp_path / "out", workers=1, progress=False)
    assert dict(os.environ) == before


class _StubClient:
    """What `_check_workers` asks of a cluster, answered from a table:
    worker address -> masndo version (an exception: none) and package
    versions."""

    def __init__(self, workers):
        self.workers, self.closed = workers, False

    def run(self, func, on_error="raise"):
        assert on_error == "return"
        return {a: w.get("masndo", masndo.__version__)
                for a, w in self.workers.items()}

    def get_versions(self, packages=None):
        from masndo.studies.parallel import CHECKED
        assert set(packages) == set(CHECKED) - {"masndo"}
        mine = {p: "1.0" for p in packages}
        return {"client": {"packages": mine},
                "workers": {a: {"packages": {**mine, **{
                    k: v for k, v in w.items() if k != "masndo"}}}
                            for a, w in self.workers.items()}}

    def wait_for_workers(self, n, timeout=None):
        pass

    def close(self):
        self.closed = True


def test_workers_without_this_masndo_are_refused(tmp_path, monkeypatch):
    """A cluster's workers must run the client's masndo (asked of each
    worker on connecting, and checked by each task on its worker); other
    numeric packages that differ are warned about."""
    import warnings
    from masndo.studies import parallel
    from masndo.studies.sweeps import execute
    with warnings.catch_warnings():
        warnings.simplefilter("error")                   # no warning
        parallel._check_workers(_StubClient({"tcp://a:1": {}}))
    with pytest.raises(ClusterError, match=r"tcp://b:2 has no masndo "
                                           r"\(ModuleNotFoundError.*install "
                                           r"the same masndo"):
        parallel._check_workers(_StubClient({"tcp://a:1": {}, "tcp://b:2": {
            "masndo": ModuleNotFoundError("No module named 'masndo'")}}))
    with pytest.raises(ClusterError, match=r"tcp://a:1 has masndo 0\.0\.9"):
        parallel._check_workers(_StubClient({"tcp://a:1": {"masndo":
                                                           "0.0.9"}}))
    with pytest.warns(UserWarning, match=r"tcp://a:1 has scipy 0\.9; "
                                         r"results may differ"):
        parallel._check_workers(_StubClient({"tcp://a:1": {"scipy": "0.9"}}))
    # on connecting to a scheduler: checked, and the client closed
    stub = _StubClient({"tcp://a:1": {"masndo": "0.0.9"}})
    import dask.distributed
    monkeypatch.setattr(dask.distributed, "Client", lambda *a, **k: stub)
    with pytest.raises(ClusterError, match=r"has masndo 0\.0\.9"):
        parallel._connect("tcp://127.0.0.1:1", 2, 1.0)
    assert stub.closed
    monkeypatch.undo()
    # a task sent by another masndo is refused on the worker, not run
    sw = load_sweep(_fast(tmp_path))
    specs = [execute._spec(sw, r, False) for r in sw.runs()[:2]]
    assert specs[0]["masndo"] == masndo.__version__
    assert len(execute.run_tasks("t", specs)[1]) == 2
    specs[0]["masndo"] = "0.0.9"
    with pytest.raises(ClusterError, match=r"has masndo .*, the client "
                                           r"0\.0\.9; install"):
        execute.run_tasks("t", specs)


@pytest.mark.slow
def test_a_cluster_without_masndo_is_refused_before_any_run(tmp_path):
    """Real workers where `import masndo` fails (a package of that name,
    first on their path, that cannot be imported)."""
    fake = tmp_path / "shadow" / "masndo"
    fake.mkdir(parents=True)
    (fake / "__init__.py").write_text(
        "raise ImportError('masndo is not installed here')\n")
    c = _Cluster(tmp_path, env={"PYTHONPATH": str(fake.parent)})
    try:
        sw = load_sweep(_fast(tmp_path))
        with pytest.raises(ClusterError, match=r"do not run this masndo .*"
                                               r"has no masndo"):
            run_sweep(sw, tmp_path / "out", scheduler=c.address,
                      progress=False)
        assert not list((tmp_path / "out" / "batches").glob("*.json"))
    finally:
        c.close()


# ------------------------------------------------------------ execution

def test_rows_are_the_runs_simulated_directly(tmp_path):
    """Each row's metrics are those of its run's scenario simulated alone
    (interconnect engine, one by one), and the CSV reads into pandas."""
    sw = load_sweep(_fast(tmp_path, draws=1, engine="interconnect",
                          batch=2, horizon=0.6))
    store = run_sweep(sw, tmp_path / "out", workers=2, progress=False)
    df = pd.read_csv(tmp_path / "out" / "results.csv", dtype=str,
                     keep_default_na=False)     # exact: float() of each cell
    assert len(df) == 4 and set(df["status"]) == {"done"}
    assert set(pd.read_csv(tmp_path / "out" / "results.csv")[
        "tracking_error_max_after"].map(type)) == {float}   # pandas reads it
    for run in sw.runs():
        doc, _ = run.document(sw)
        want = masndo.parse_scenario(doc, base_dir=sw.base_dir).run(
            engine="interconnect").metrics
        row = df[df["run_id"] == run.run_id].iloc[0]
        assert row["engine"] == "interconnect"
        assert float(row["param:defaults.C.0"]) == run.params["defaults.C.0"]
        for k in ("tracking_error_max_after", "u_max_after",
                  "ndo_error_rms_after"):
            assert float(row[k]) == want[k]           # bitwise, via repr
    assert len(store.done()) == 4


def test_failed_runs_are_recorded_and_the_rest_done(tmp_path):
    """A run starting beyond max_state fails (inside a fused ensemble,
    which reports each run's own error); it is a row with its error, the
    others are done."""
    text = FAST.format(draws=1, engine="fused", batch=4, horizon=1.0) + \
        '\n[zip]\n"agents.A3.x0.1" = [0.2, 5e6]\n'
    sw = load_sweep(_write(tmp_path, text))
    run_sweep(sw, tmp_path / "out", workers=1, progress=False)
    df = pd.read_csv(tmp_path / "out" / "results.csv",
                     keep_default_na=False)
    assert len(df) == 8
    bad = df[df["param:agents.A3.x0.1"] == 5e6]
    good = df[df["param:agents.A3.x0.1"] == 0.2]
    assert set(bad["status"]) == {"failed"} and len(bad) == 4
    assert all("starts beyond max_state" in e for e in bad["error"])
    assert set(good["status"]) == {"done"}
    assert all(e == "" for e in good["error"])
    assert np.all(good["tracking_error_max_after"].astype(float) < 1.0)


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class _Cluster:
    """A `dask scheduler` and two `dask worker` processes on 127.0.0.1,
    started in `tmp_path` (so they import the installed masndo, not a
    checkout that happens to be the working folder)."""

    def __init__(self, tmp_path, env=None):
        self.port = _free_port()
        self.address = f"tcp://127.0.0.1:{self.port}"
        env = {**os.environ, "PYTHONUNBUFFERED": "1", **(env or {})}
        log = open(tmp_path / "cluster.log", "w")
        dask = [sys.executable, "-m", "dask"]
        self.scheduler = subprocess.Popen(
            dask + ["scheduler", "--host", "127.0.0.1", "--port",
                    str(self.port), "--no-dashboard"], stdout=log,
            stderr=subprocess.STDOUT, env=env, start_new_session=True,
            cwd=tmp_path)
        self.workers = [subprocess.Popen(
            dask + ["worker", self.address, "--nthreads", "1",
                    "--nworkers", "1", "--no-dashboard", "--host",
                    "127.0.0.1"], stdout=log, stderr=subprocess.STDOUT,
            env=env, start_new_session=True, cwd=tmp_path)
            for _ in range(2)]
        self.log = log
        from dask.distributed import Client
        deadline = time.monotonic() + DEADLINE
        try:
            while True:
                try:
                    with Client(self.address, timeout=5) as c:
                        c.wait_for_workers(2, timeout=DEADLINE)
                    break
                except OSError:             # TimeoutError included
                    if time.monotonic() > deadline:
                        log.flush()
                        text = (tmp_path / "cluster.log").read_text()
                        pytest.fail(
                            f"the test cluster at {self.address} did not "
                            f"have 2 workers within {DEADLINE} s; its log:"
                            f"\n{text[-3000:]}")
                    time.sleep(0.5)
        except BaseException:
            self.close()
            raise

    def kill(self, proc):
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)

    def close(self):
        for p in self.workers + [self.scheduler]:
            if p.poll() is None:
                self.kill(p)
        self.log.close()


@pytest.fixture
def cluster(tmp_path):
    c = _Cluster(tmp_path)
    yield c
    c.close()


@pytest.mark.slow
def test_embedded_and_real_cluster_give_bitwise_equal_results(tmp_path,
                                                              cluster):
    sw = load_sweep(_fast(tmp_path, draws=5))          # 20 runs
    run_sweep(sw, tmp_path / "local", workers=2, progress=False)
    run_sweep(sw, tmp_path / "remote", scheduler=cluster.address,
              progress=False)
    a, b = _metrics_table(tmp_path / "local"), _metrics_table(
        tmp_path / "remote")
    assert len(a) == 20 and set(a["status"]) == {"done"}
    assert set(a["engine"]) == {"fused ensemble"}      # the fast path batched
    pd.testing.assert_frame_equal(a, b)                # every digit


@pytest.mark.slow
def test_a_killed_worker_loses_no_run(tmp_path, cluster):
    """SIGKILL one of the two workers once the first task is recorded;
    Dask re-runs its tasks on the other; every run is there once."""
    sw = load_sweep(_fast(tmp_path, draws=5, engine="interconnect",
                          batch=2, horizon=0.6))        # 20 runs, 10 tasks
    out = tmp_path / "out"
    box = {}

    def go():
        try:
            box["store"] = run_sweep(sw, out, scheduler=cluster.address,
                                     progress=False)
        except BaseException as exc:                # reported below
            box["error"] = exc
    th = threading.Thread(target=go, daemon=True)
    th.start()
    _wait_for(lambda: _batches(out) or "error" in box,
              "the sweep's first task finished")
    assert "error" not in box, box["error"]
    from dask.distributed import Client
    with Client(cluster.address, timeout=10) as c:
        pids = c.run(os.getpid)                     # worker address -> pid
        busy = [w for w, tasks in c.processing().items() if tasks]
        assert busy, "no task running to interrupt"
        os.kill(pids[busy[0]], signal.SIGKILL)      # mid-task; its nanny
    th.join(timeout=300)                            # starts a new worker
    assert not th.is_alive() and "error" not in box, box.get("error")
    df = pd.read_csv(out / "results.csv")
    assert len(df) == 20 and df["run_id"].is_unique
    assert set(df["run_id"]) == {r.run_id for r in sw.runs()}
    assert set(df["status"]) == {"done"}


def _kill_busy_worker(address):
    from dask.distributed import Client
    with Client(address, timeout=10) as c:
        pids = c.run(os.getpid)                     # worker address -> pid
        _wait_for(lambda: any(c.processing().values()),
                  "a task of the sweep running on the test cluster (to "
                  "kill its worker)")
        busy = [w for w, t in c.processing().items() if t]
        os.kill(pids[busy[0]], signal.SIGKILL)


@pytest.mark.slow
def test_a_lost_task_is_not_recorded_and_a_rerun_finishes(tmp_path):
    """With a scheduler that allows no failure, the task on a killed
    worker is lost (KilledWorker): the sweep ends with an error naming the
    lost task, records none of its runs, and the same call again runs
    just those and completes the sweep."""
    c = _Cluster(tmp_path, env={
        "DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES": "0"})
    try:
        sw = load_sweep(_fast(tmp_path, draws=5, engine="interconnect",
                              batch=2, horizon=0.6))
        out = tmp_path / "out"
        box = {}

        def go():
            try:
                run_sweep(sw, out, scheduler=c.address, progress=False)
            except BaseException as exc:
                box["error"] = exc
        th = threading.Thread(target=go, daemon=True)
        th.start()
        _kill_busy_worker(c.address)
        th.join(timeout=300)
        assert not th.is_alive()
        err = box.get("error")
        assert isinstance(err, SweepError), err
        assert "were lost" in str(err) and "KilledWorker" in str(err)
        assert "run the same command again" in str(err)
        recorded = {r["run_id"] for f in (out / "batches").glob("*.json")
                    for r in json.loads(f.read_text())}
        assert len(recorded) < 20                  # the lost runs are not
        store = run_sweep(sw, out, scheduler=c.address, progress=False)
        assert len(store.rows) == 20
        assert all(r["status"] == "done" for r in store.rows.values())
    finally:
        c.close()


@pytest.mark.slow
def test_an_interrupted_sweep_resumes_without_repeating_runs(tmp_path):
    """Kill `masndo sweep` (client and local cluster) after its first
    tasks; re-running the command runs only what is missing, and the
    results equal an uninterrupted sweep's."""
    path = _fast(tmp_path, draws=5, engine="interconnect", batch=2,
                 horizon=0.6)
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "masndo", "sweep", str(path), "--out",
           str(out), "--workers", "2", "--quiet"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, start_new_session=True)
    _wait_for(lambda: len(_batches(out)) >= 2,
              "two tasks of `masndo sweep` finished", proc=proc)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait(timeout=30)
    first = {f.name: (f.stat().st_mtime_ns, f.read_text())
             for f in (out / "batches").glob("*.json")}
    recorded = {r["run_id"] for text in (v[1] for v in first.values())
                for r in json.loads(text)}         # every file is whole
    assert 0 < len(recorded) < 20
    r = subprocess.run(cmd[:-1], capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, r.stderr
    assert f"{len(recorded)} already recorded" in r.stderr
    for name, (stamp, text) in first.items():      # not redone, not touched
        f = out / "batches" / name
        assert f.stat().st_mtime_ns == stamp and f.read_text() == text
    later = [json.loads(f.read_text()) for f in (out / "batches").glob(
        "*.json") if f.name not in first]
    assert sum(len(rows) for rows in later) == 20 - len(recorded)
    assert not {r["run_id"] for rows in later for r in rows} & recorded
    whole = tmp_path / "whole"
    subprocess.run(cmd[:5] + ["--out", str(whole), "--workers", "2",
                              "--quiet"],
                   check=True, capture_output=True, timeout=300)
    pd.testing.assert_frame_equal(_metrics_table(out),
                                  _metrics_table(whole))


@pytest.mark.slow
def test_ctrl_c_stops_a_sweep_quietly_and_a_rerun_completes(tmp_path):
    """SIGINT to `masndo sweep`'s process group (what Ctrl-C in a terminal
    sends: the client, its nannies and workers) once the first results
    are recorded: no traceback, a line saying how many runs are recorded
    and that re-running resumes, exit status 130; the same command then
    runs the rest and completes the sweep (that resumed results equal an
    uninterrupted sweep's is the test above)."""
    path = _fast(tmp_path, draws=5, engine="interconnect", batch=2,
                 horizon=0.6)                       # 20 runs, 10 tasks
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "masndo", "sweep", str(path), "--out",
           str(out), "--workers", "2"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    try:
        _wait_for(lambda: _batches(out), "the sweep's first task was "
                  "recorded", proc=proc)
        os.killpg(proc.pid, signal.SIGINT)
        _, err = proc.communicate(timeout=DEADLINE)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=30)
    recorded = {r["run_id"] for f in _batches(out)
                for r in json.loads(f.read_text())}
    assert "Traceback" not in err, err
    assert proc.returncode == 130, err
    assert err.rstrip().endswith("masndo: interrupted"), err
    assert (f"interrupted: {len(recorded)} of 20 runs are recorded in "
            f"{out}; run the same command again to run the other "
            f"{20 - len(recorded)}") in err, err
    assert 0 < len(recorded) <= 20
    r = subprocess.run(cmd, capture_output=True, text=True,
                       timeout=5 * DEADLINE)
    assert r.returncode == 0 and "Traceback" not in r.stderr, r.stderr
    assert f"{len(recorded)} already recorded" in r.stderr
    df = pd.read_csv(out / "results.csv")
    assert sorted(df["run_id"]) == sorted(r.run_id for r in
                                          load_sweep(path).runs())
    assert set(df["status"]) == {"done"}


def test_another_sweeps_folder_is_refused(tmp_path):
    sw = load_sweep(_fast(tmp_path, draws=1, horizon=0.6))
    run_sweep(sw, tmp_path / "out", workers=1, progress=False)
    other = load_sweep(_fast(tmp_path, draws=2, horizon=0.6, name="o.toml"))
    with pytest.raises(SweepError, match="holds the results of another "
                                         "sweep"):
        run_sweep(other, tmp_path / "out", workers=1, progress=False)
    # the same sweep again: nothing to do, nothing rewritten
    files = sorted((tmp_path / "out" / "batches").iterdir())
    before = [(f, f.stat().st_mtime_ns) for f in files]
    run_sweep(sw, tmp_path / "out", workers=1, progress=False)
    after = sorted((tmp_path / "out" / "batches").iterdir())
    assert [(f, f.stat().st_mtime_ns) for f in after] == before


# -------------------------------------------------------------- the report

def test_sweep_report(tmp_path):
    text = FAST.format(draws=3, engine="fused", batch=4, horizon=1.0) + \
        '\n[zip]\n"agents.A3.x0.1" = [0.2, 5e6]\n'
    path = _write(tmp_path, text)
    out = tmp_path / "out"
    r = subprocess.run([sys.executable, "-m", "masndo", "sweep", str(path),
                        "--out", str(out), "--workers", "2", "--quiet"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    r = subprocess.run([sys.executable, "-m", "masndo", "sweep-report",
                        str(out)], capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, r.stderr
    rep = json.loads((out / "report" / "report.json").read_text())
    assert rep["runs"] == 24 and rep["failed"] == 12
    figs = set(rep["figures"])
    assert {"tracking_error_max_after_vs_defaults_C_0.png",
            "tracking_error_max_after_vs_defaults_tau.png",
            "tracking_error_max_after_map_defaults_C_0__defaults_tau.png"
            } <= figs
    for f in figs:
        assert (out / "report" / f).stat().st_size > 1000
    # the best settings, against pandas on the CSV
    df = pd.read_csv(out / "results.csv")
    done = df[df["status"] == "done"]
    med = done.groupby("point")["tracking_error_max_after"].median()
    best = rep["best"][0]
    assert best["point"] == int(med.idxmin())
    assert best["median"] == pytest.approx(med.min(), rel=1e-12)
    assert all(s["median"] is None for s in rep["best"] if s["failed"] ==
               s["runs"])
    md = (out / "report" / "report.md").read_text()
    assert "| rank | defaults.C.0 | defaults.tau | agents.A3.x0.1" in md
    assert "starts beyond max_state" in md
    r = subprocess.run([sys.executable, "-m", "masndo", "sweep-report",
                        str(out), "--metric", "speed"], capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 2 and "not a metric" in r.stderr
    r = subprocess.run([sys.executable, "-m", "masndo", "sweep-report",
                        str(tmp_path)], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 2 and "no results.csv" in r.stderr


def _synthetic_results(out, seed=0):
    """A results.csv as `masndo sweep` writes it, made up: a zip of
    protocol and ndo (categorical), a grid of C and tau, 3 draws; the
    metric depends on every parameter; a few runs failed."""
    from masndo.studies.sweeps.store import COLUMNS
    rng = np.random.default_rng(seed)
    params = ["protocol", "ndo", "defaults.C.0", "defaults.tau"]
    rows, point = [], 0
    for proto, ndo in (("corrected", True), ("paper", True),
                       ("paper", False)):
        for C in (50.0, 100.0, 200.0):
            for tau in (0.01, 0.03):
                for draw in range(3):
                    failed = rng.random() < 0.1
                    base = (0.9 if proto == "paper" else 0.01) * \
                        (1.5 if not ndo else 1.0) * 100.0 / C * tau / 0.01
                    m = {k: "" if failed else repr(float(
                        base * rng.uniform(0.5, 1.5))) for k in METRIC_KEYS}
                    rows.append({
                        "run_id": f"r{len(rows)}", "point": point,
                        "draw": draw, "status": "failed" if failed else
                        "done", "error": "boom" if failed else "",
                        "engine": "fused", "elapsed_s": 0.1, "batch": 1,
                        "param:protocol": proto, "param:ndo": ndo,
                        "param:defaults.C.0": C, "param:defaults.tau": tau,
                        "drawn": "{}", **m})
                point += 1
    out.mkdir()
    pd.DataFrame(rows, columns=COLUMNS + [f"param:{p}" for p in params] +
                 ["drawn"] + list(METRIC_KEYS)).to_csv(
        out / "results.csv", index=False)
    return pd.read_csv(out / "results.csv")


def test_the_report_facets_by_categorical_parameters(tmp_path):
    """The medians (tables and figures) of a sweep that varies protocol
    and ndo are split by them: per facet, the median at each value of a
    parameter equals pandas' groupby over the finished runs; the heat map
    has one panel per (protocol, ndo) and its cells are those medians."""
    from masndo.studies.sweeps import report
    from masndo.studies.sweeps.store import read_results
    metric = "tracking_error_max_after"
    out = tmp_path / "sweep"
    df = _synthetic_results(out)
    done = df[df["status"] == "done"]
    rows = read_results(out)
    assert report.categorical(rows) == ["protocol", "ndo"]
    write_report(out, metric=metric)
    rep = json.loads((out / "report" / "report.json").read_text())
    assert rep["categorical"] == ["protocol", "ndo"]
    for p in ("defaults.C.0", "defaults.tau", "protocol", "ndo"):
        by = [c for c in ("param:protocol", "param:ndo")
              if c != f"param:{p}"]
        want = done.groupby(by + [f"param:{p}"])[metric].median()
        got = {}
        for e in rep["medians"][p]:
            key = tuple(str(e["facet"][c[6:]]) for c in by)
            for v, m in zip(e["values"], e["median"]):
                got[key + (str(v),)] = m
        assert got.keys() == {tuple(str(x) for x in k) for k in want.index}
        for k, m in want.items():
            assert got[tuple(str(x) for x in k)] == pytest.approx(
                m, rel=1e-12), (p, k)
    # the figures: one panel per facet, drawing those medians
    fig = report.versus_figure(rows, "defaults.C.0", metric)
    panels = [ax for ax in fig.axes if ax.get_visible()]
    facets = done.groupby(["param:protocol", "param:ndo"])
    assert len(panels) == len(facets) == 3
    for ax, ((proto, ndo), g) in zip(panels, facets):
        assert f"protocol = {proto}, ndo = {ndo}" in ax.get_title()
        (line,) = [ln for ln in ax.get_lines() if ln.get_label() == "median"]
        want = g.groupby("param:defaults.C.0")[metric].median()
        np.testing.assert_allclose(line.get_xdata(), want.index)
        np.testing.assert_allclose(line.get_ydata(), want.values,
                                   rtol=1e-12)
    fig = report.map_figure(rows, "defaults.C.0", "defaults.tau", metric)
    panels = [ax for ax in fig.axes if ax.get_images()]
    assert len(panels) == 3
    for ax, ((proto, ndo), g) in zip(panels, facets):
        want = g.pivot_table(index="param:defaults.tau",
                             columns="param:defaults.C.0", values=metric,
                             aggfunc="median")
        np.testing.assert_allclose(ax.get_images()[0].get_array(),
                                   want.values, rtol=1e-12)
    import matplotlib.pyplot as plt
    plt.close("all")
    md = (out / "report" / "report.md").read_text()
    assert "| protocol | ndo | defaults.C.0 = 50 | defaults.C.0 = 100 |" \
        in md
    assert {"tracking_error_max_after_vs_protocol.png",
            "tracking_error_max_after_map_defaults_C_0__defaults_tau.png",
            "tracking_error_max_after_distribution.png"} <= set(
        rep["figures"])


@pytest.mark.parametrize("key, value, match", [
    ("tau", "fast", r"`defaults.tau` must be a number; found 'fast'"),
    ("C", ["high", 10.0], r"`defaults.C\[0\]` must be a number; found "
                          r"'high'"),
])
def test_scenario_values_that_are_not_numbers_name_the_key(key, value,
                                                          match):
    """Found by the sweep's checks: a string gain was a bare numpy
    ValueError; it is now a scenario error naming the agent and gain."""
    import copy
    import tomllib
    from masndo.errors import MasndoError
    from masndo.io.scenario import shipped_scenario
    with open(shipped_scenario("paper"), "rb") as f:
        doc = tomllib.load(f)
    doc = copy.deepcopy(doc)
    doc["defaults"][key] = value
    with pytest.raises(MasndoError, match=match):
        masndo.parse_scenario(doc)
    doc = copy.deepcopy(doc)
    doc["defaults"][key] = [100.0, 10.0] if key == "C" else 0.02
    doc["agents"][0]["x0"] = ["a", 0, 0, 0]
    with pytest.raises(MasndoError, match=r"`agents\[0\] \(A1\).x0\[0\]` "
                       r"must be a number; found 'a'"):
        masndo.parse_scenario(doc)


def test_timeseries_and_graph_draws(tmp_path):
    """--timeseries keeps each run's outputs, equal to the run simulated
    directly; a graph drawn from a list of adjacencies (a graph family)
    changes the run's network."""
    ring = [[0, 1, 0, 1], [1, 0, 1, 0], [0, 1, 0, 1], [1, 0, 1, 0]]
    path = [[0, 1, 0, 0], [1, 0, 1, 0], [0, 1, 0, 1], [0, 0, 1, 0]]
    data = {"sweep": {"scenario": "paper", "seed": 5, "draws": 6,
                      "engine": "fused", "batch": 2},
            "simulation": {"horizon": 0.6, "t_after": 0.3},
            "random": {"graph.adjacency": {"choice": [ring, path]}}}
    sw = parse_sweep(data, base_dir=tmp_path)
    run_sweep(sw, tmp_path / "out", workers=1, progress=False,
              timeseries=True)
    seen = set()
    for run in sw.runs():
        doc, drawn = run.document(sw)
        seen.add(json.dumps(drawn["graph.adjacency"]))
        res = masndo.parse_scenario(doc, base_dir=sw.base_dir).run(
            engine="fused")
        with np.load(tmp_path / "out" / "timeseries" /
                     f"{run.run_id}.npz") as z:
            np.testing.assert_array_equal(z["outputs"],
                                          res.response.outputs)
            assert list(z["labels"]) == list(res.labels)
    assert len(seen) == 2                              # both graphs drawn


def test_sweep_file_errors_name_the_file(tmp_path):
    with pytest.raises(SweepError, match=r"nope.toml: no such sweep file"):
        load_sweep(tmp_path / "nope.toml")
    bad = _write(tmp_path, "[sweep\nscenario = 1\n", "bad.toml")
    with pytest.raises(SweepError, match=r"bad.toml: not valid TOML"):
        load_sweep(bad)
