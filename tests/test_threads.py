"""Threads under control (`masndo.fast.threads`) and a light start-up.

The load measure is checked against hand-computed samples of
``/proc/stat`` and against processes that keep every core busy; the
thread choices against their rules (serial below the size, never more
than the cores, one thread in a sweep's job); the compiled kernels on the
threads chosen against the serial kernels (the same numbers); the start
against the modules a fresh interpreter imports (``-X importtime``).
"""

import os
import subprocess
import sys
import time

import numpy as np
import pytest

from masndo.fast import threads


@pytest.fixture
def fresh(monkeypatch):
    """No kept measure, no limit from the environment."""
    monkeypatch.setitem(threads._measured, "at", -float("inf"))
    monkeypatch.setitem(threads._measured, "free", None)
    monkeypatch.delenv("NUMBA_NUM_THREADS", raising=False)
    return threads


class _Clock:
    """`time` for `threads._measure`: a sleep advances the clock."""

    def __init__(self):
        self.now = 100.0

    def monotonic(self):
        return self.now

    def sleep(self, s):
        self.now += s


@pytest.mark.parametrize("others, own, usable, free", [
    (1.0, 0.0, 2, 1),       # one busy process on a 2-core machine
    (0.0, 1.9, 2, 2),       # this process's own threads are no load
    (1.0, 0.9, 2, 1),       # both: only the other counts
    (0.4, 0.0, 2, 2),       # under BUSY_FROM of a core: free
    (0.6, 0.0, 2, 1),
    (3.0, 0.0, 2, 1),       # never below one
    (2.6, 0.0, 8, 5),
])
def test_measure_counts_the_load_of_other_processes(monkeypatch, fresh,
                                                    others, own, usable,
                                                    free):
    hz = 100
    span = threads.SAMPLE_S
    busy = round((others + own) * span * hz)
    samples = iter([(1000, 5000), (1000 + busy, 5000 + usable * span * hz)])
    owns = iter([10.0, 10.0 + own * span])
    monkeypatch.setattr(threads, "time", _Clock())
    monkeypatch.setattr(threads, "_busy_jiffies", lambda cpus: next(samples))
    monkeypatch.setattr(threads, "_own_cpu_s", lambda: next(owns))
    monkeypatch.setattr(threads, "_clock_ticks", lambda: hz)
    assert threads._measure(usable) == free


def test_measure_without_proc_stat_is_every_usable_core(monkeypatch, fresh):
    monkeypatch.setattr(threads, "_busy_jiffies", lambda cpus: None)
    assert threads._measure(3) == 3


def test_busy_jiffies_reads_only_the_cores_given(tmp_path):
    stat = tmp_path / "stat"
    stat.write_text("cpu  30 0 30 100 5 0 2 1 0 0\n"
                    "cpu0 10 0 10 50 5 0 0 0 0 0\n"
                    "cpu1 20 0 20 50 0 0 2 1 0 0\n"
                    "intr 123\n")
    # busy = user + nice + system + irq + softirq + steal (not idle, iowait)
    assert threads._busy_jiffies({1}, stat) == (43, 93)
    assert threads._busy_jiffies(None, stat) == (63, 168)
    assert threads._busy_jiffies(None, tmp_path / "none") is None


def test_a_measure_is_kept_for_keep_s(monkeypatch, fresh):
    calls = []
    monkeypatch.setattr(threads, "_measure",
                        lambda usable: calls.append(usable) or 1)
    assert threads.free_cores() == 1 and threads.free_cores() == 1
    assert len(calls) == 1
    threads._measured["at"] -= threads.KEEP_S
    threads.free_cores()
    assert len(calls) == 2


@pytest.fixture
def spinners():
    """A busy process per core this process may use (`usable_cores`: the
    affinity, at most the cgroup quota), each pinned to a core of the
    affinity."""
    cores = sorted(os.sched_getaffinity(0))[:threads.usable_cores()]
    procs = [subprocess.Popen([sys.executable, "-c",
                               f"import os; os.sched_setaffinity(0, {{{c}}})"
                               "\nwhile True: pass"]) for c in cores]
    time.sleep(0.5)
    yield len(cores)
    for p in procs:
        p.kill()
        p.wait()


@pytest.mark.skipif(not os.path.exists("/proc/stat") or
                    threads.usable_cores() < 2,
                    reason="measures /proc/stat on a machine of 2+ cores")
def test_free_cores_sees_every_core_busy(fresh, spinners):
    assert spinners == threads.usable_cores() >= 2
    assert threads.free_cores() == 1


def test_kernel_threads_rules(monkeypatch, fresh):
    monkeypatch.setattr(threads, "usable_cores", lambda: 4)
    monkeypatch.setattr(threads, "free_cores", lambda: 3)
    assert threads.kernel_threads(499, 500) == 1
    assert threads.kernel_threads(500, 500) == 3
    assert threads.max_threads(499, 500) == 1
    assert threads.max_threads(500, 500) == 4
    monkeypatch.setattr(threads, "free_cores", lambda: 64)
    assert threads.kernel_threads(10 ** 6, 500) == 4        # the cores
    with threads.limited(2):
        assert threads.kernel_threads(10 ** 6, 500) == 2
        with threads.limited(3):                            # the smallest
            assert threads.kernel_threads(10 ** 6, 500) == 2
        with threads.limited(1):
            assert threads.max_threads(10 ** 6, 500) == 1
    assert threads.kernel_threads(10 ** 6, 500) == 4
    monkeypatch.setenv("NUMBA_NUM_THREADS", "1")
    assert threads.kernel_threads(10 ** 6, 500) == 1


def test_serial_runs_and_limited_runs_never_measure(monkeypatch, fresh):
    def measure(usable):
        raise AssertionError("measured")
    monkeypatch.setattr(threads, "_measure", measure)
    assert threads.kernel_threads(10, 500) == 1
    with threads.limited(1):
        assert threads.kernel_threads(10 ** 6, 500) == 1


def test_cgroup_quota_rounds_up():
    assert threads._quota_v2("150000 100000\n", "") == 2
    assert threads._quota_v2("max 100000\n", "") is None
    assert threads._quota_v2("50000 100000\n", "") == 1


def test_numba_threads_sets_and_restores():
    numba = pytest.importorskip("numba")
    before = numba.get_num_threads()
    with threads.numba_threads(1):
        assert numba.get_num_threads() == 1
    assert numba.get_num_threads() == before
    with threads.numba_threads(10 ** 4):                    # numba's pool
        assert numba.get_num_threads() == numba.config.NUMBA_NUM_THREADS
    with threads.numba_threads(0):
        assert numba.get_num_threads() == 1


def _blas_threads_now():
    from threadpoolctl import threadpool_info
    return sorted({i["num_threads"] for i in threadpool_info()
                   if i["user_api"] == "blas"})


def test_blas_threads_limits_and_restores():
    pytest.importorskip("threadpoolctl")
    import scipy.linalg
    scipy.linalg.inv(np.eye(2))                 # scipy's own BLAS, loaded
    before = _blas_threads_now()
    with threads.blas_threads(1):
        assert _blas_threads_now() == [1]
    assert _blas_threads_now() == before

    @threads.blas_threads(1)
    def inside():
        return _blas_threads_now()
    assert inside() == [1] and inside() == [1]
    assert _blas_threads_now() == before


def test_blas_threads_without_threadpoolctl_is_a_no_op(monkeypatch):
    # a cache of its own, so the module's (with its controller) is back
    # untouched after the test
    monkeypatch.setattr(threads, "_blas", {"key": None, "controller": None})
    monkeypatch.setitem(sys.modules, "threadpoolctl", None)
    ran = []
    with threads.blas_threads(1):
        ran.append(True)
    assert ran == [True]
    assert threads._blas["controller"] is None


def test_linearize_along_runs_on_one_blas_thread(paper_scenario,
                                                 monkeypatch):
    pytest.importorskip("threadpoolctl")
    import masndo
    from masndo.analysis import linearize
    seen = []
    assemble = linearize._assemble

    def spy(*args, **kwargs):
        seen.append(_blas_threads_now())
        return assemble(*args, **kwargs)
    monkeypatch.setattr(linearize, "_assemble", spy)
    with paper_scenario.network.closed_loop() as loop:
        res = masndo.simulate(loop, horizon=0.1, dt=0.05)
        linearize.linearize_along(loop, res, timepts=[0.0, 0.1])
    assert seen == [[1], [1]]


def test_worker_environment_is_one_thread_each():
    env = threads.worker_environment()
    for k in ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS",
              "MKL_NUM_THREADS"):
        assert env[k] == "1"


# -- the compiled kernels on the threads chosen ----------------------------

@pytest.fixture(scope="module")
def ring130():
    from masndo.fast.fused import FusedLoop
    from helpers import ring_network
    # the structure of test_compiled's parallel test: compiled once
    return FusedLoop(ring_network("paper", N=130, seed=4, disturbance=True))


@pytest.mark.parametrize("free", [1, 2])
def test_threaded_kernels_on_the_threads_chosen_are_the_serial_ones(
        ring130, monkeypatch, free):
    pytest.importorskip("numba")
    from masndo.fast.compiled import CompiledLoop
    monkeypatch.setattr(threads, "free_cores", lambda: free)
    from helpers import spy_numba_threads
    used = spy_numba_threads(monkeypatch)
    serial = CompiledLoop(ring130, parallel=False)
    threaded = CompiledLoop(ring130, parallel=True)
    X0 = ring130.initial_state()
    t = np.linspace(0.0, 0.5, 6)
    a = serial.integrate(X0, t, 0.5, 1e-6, 1e-8, 1e6)
    used.clear()
    b = threaded.integrate(X0, t, 0.5, 1e-6, 1e-8, 1e6)
    cap = min(free, threads.usable_cores())
    assert threaded.threads == cap and used == [cap]
    np.testing.assert_array_equal(b[2], a[2])
    assert b[3:5] == a[3:5]                         # nfev, steps
    np.testing.assert_array_equal(threaded.outputs_at(t, b[2]),
                                  serial.outputs_at(t, a[2]))


def test_parallel_code_only_from_parallel_from_agents(ring130, monkeypatch):
    pytest.importorskip("numba")
    from masndo.fast import compiled
    assert compiled.CompiledLoop(ring130).parallel is False      # 130 < 500
    monkeypatch.setattr(compiled, "PARALLEL_FROM_AGENTS", 100)
    monkeypatch.setattr(threads, "free_cores", lambda: 1)   # busy: 1 thread
    cl = compiled.CompiledLoop(ring130)
    assert cl.parallel is (threads.usable_cores() > 1) and cl.threads == 1
    with threads.limited(1):                    # a sweep's worker: serial
        assert compiled.CompiledLoop(ring130).parallel is False


# -- a light start ----------------------------------------------------------

#: what `import masndo`, `masndo --help` and `--version` must not import
HEAVY = ("numba", "dask", "distributed", "sympy", "fmpy", "matplotlib",
         "control", "scipy", "numpy", "threadpoolctl")


def _imported(*args):
    """The top-level packages a fresh ``python -X importtime ARGS``
    imports."""
    r = subprocess.run([sys.executable, "-X", "importtime", *args],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
    names = set()
    for ln in r.stderr.splitlines():
        if ln.startswith("import time:") and "|" in ln:
            name = ln.rsplit("|", 1)[1].strip()
            if name != "imported package":
                names.add(name.split(".")[0])
    return names, r.stdout


@pytest.mark.parametrize("args", [
    ("-c", "import masndo"),
    ("-m", "masndo", "--help"),
    ("-m", "masndo", "--version"),
    ("-m", "masndo", "simulate", "--help"),
])
def test_start_imports_nothing_heavy(args):
    names, out = _imported(*args)
    assert "masndo" in names            # the parse saw the imports
    assert sorted(names & set(HEAVY)) == []
    if "--version" in args:
        assert out.strip() == "masndo 0.1.0"


# -- a sweep's workers: one thread each ---------------------------------------

def _threads_in_a_job():
    return ({k: os.environ.get(k) for k in threads.THREAD_VARIABLES},
            threads.kernel_threads(10 ** 6, 1), _blas_threads_now())


@pytest.mark.slow
def test_a_sweep_s_jobs_run_on_one_thread():
    """The embedded cluster's workers start with one thread for numba,
    OpenMP and the BLAS, and a job's kernels choose one thread."""
    pytest.importorskip("threadpoolctl")
    from masndo.studies.parallel import Cluster, Job, one_thread
    with Cluster(workers=1) as cluster:
        done = list(cluster.run([Job("threads", _threads_in_a_job)]))
    env, kernel, blas = done[0].result()
    assert env == threads.worker_environment()      # numba reads it
    assert kernel == 1 and blas == [1]
    # and on a cluster of other settings, the job's own limits
    assert one_thread(threads.kernel_threads, 10 ** 6, 1) == 1
    assert one_thread(_blas_threads_now) == [1]


# -- the compiled kernels' first build, reported ---------------------------

@pytest.mark.slow
def test_simulate_reports_the_kernels_build_or_cache_load(tmp_path):
    """`masndo simulate` on the fused engine says whether the kernels
    were built or loaded from the per-machine cache; a second run of the
    same structure loads them; other engines say nothing of it."""
    import re
    from masndo.io.scenario import shipped_scenario
    text = re.sub(r"(?m)^horizon = .*$", "horizon = 0.2",
                  shipped_scenario("paper").read_text())
    text = re.sub(r"(?m)^t_after = .*$", "t_after = 0.1", text)
    scen = tmp_path / "short.toml"
    scen.write_text(text)

    # empty caches: the first run must build, the second load
    env = dict(os.environ, MASNDO_CACHE_DIR=str(tmp_path / "masndo-cache"),
               NUMBA_CACHE_DIR=str(tmp_path / "numba-cache"))

    def lines(engine, k):
        r = subprocess.run([sys.executable, "-m", "masndo", "simulate",
                            str(scen), "--engine", engine, "--quiet",
                            "--out", str(tmp_path / f"out{k}")],
                           capture_output=True, text=True, timeout=600,
                           env=env)
        assert r.returncode == 0, r.stderr[-2000:]
        return [ln for ln in r.stdout.splitlines()
                if ln.startswith("compiled kernels:")]
    first = lines("fused", 1)
    assert len(first) == 1 and re.match(
        r"compiled kernels: built for this structure in [0-9.]+ s, cached "
        r"in .+masndo-cache.+$", first[0])
    second = lines("fused", 2)
    assert len(second) == 1 and second[0].startswith(
        "compiled kernels: loaded from the cache in ")
    from types import SimpleNamespace
    from masndo.cli import _compile_note
    assert _compile_note(SimpleNamespace(settings={
        "engine": "interconnect"})) is None
