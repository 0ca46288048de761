"""Runs per second of a sweep on the embedded Dask cluster, against the
same runs in one process in a loop, measured side by side.

The sweep is the paper scenario with its initial states perturbed
(``agents.*.x0.*`` ~ N(0, 0.02) added, one draw per run), run on the
interconnect engine (each run a full closed-loop simulation of a few
seconds) and, as a second case, on the fused engine in batches of 10
(runs of milliseconds, where the cluster's fixed costs show).  Each case
runs the same tasks (`plan_tasks`: the same batches) four ways, one after
the other:

- ``loop``: one after the other in this process (warmed first by one
  untimed task, so that every round's loop is alike);
- ``pool``: a ``multiprocessing`` pool of ``--workers`` spawned processes,
  started inside the timing: what the machine gives two processes with
  no Dask at all, the ceiling for the cluster;
- ``dask``: `masndo.studies.sweeps.run_sweep` on its embedded `LocalCluster`
  (start-up, writing the results, which the loop and pool do not, and
  shut-down included);
- ``dask, defaults``: the same with Dask's default worker settings
  instead of `masndo.studies.parallel.QUIET`.

Printed for each: wall time, runs/s and its ratio to the loop's (the goal
is close to the number of workers); the steady ratio, the rate of the
runs finished after the first ``workers`` tasks (roughly each worker's
first: the start-up is left out), from when each task's rows arrived; the
CPU time of this process and its children, and its excess over the
loop's per run (what the parallel run costs beyond the runs themselves:
start-up, imports, Dask, and the machine's own slowdown under two busy
processes, which ``pool`` shows alone); and the wall overhead per run,
``(workers * T - T_loop) / runs`` worker-seconds.  With ``--repeat R``
the four ways run R rounds, each in a rotated order, and the medians and
ranges of the ratios are printed.  Last, with `QUIET` and with Dask's
defaults: the CPU an idle embedded cluster takes, and the page faults and
kernel time of its warm workers over 30 tasks of 10 fused runs.  Every run must be
done, with metrics bitwise equal in every way and round (else the
benchmark stops).

First, how long the studies take to refuse what they cannot run (times
the tests do not assert): `run_sweep` given a scheduler nobody answers,
with a 2 s ``connect_timeout`` (it should take about that), and
`reproduce` given a folder that holds something else (it should take
well under a second: nothing is simulated).

    python benchmarks/bench_sweep.py [--runs 16] [--fused-runs 320]
                                     [--horizon 20] [--workers 2]
                                     [--repeat 1]

The machine this runs on may be shared: compare figures within one run.
"""

import argparse
import contextlib
import json
import multiprocessing
import os
import resource
import statistics
import tempfile
import time
from pathlib import Path

SWEEP = """
[sweep]
scenario = "paper"
seed = 0
draws = {runs}
engine = "{engine}"
batch = {batch}

[simulation]
horizon = {horizon}
t_after = {t_after}

[random]
"agents.*.x0.*" = {{ perturb = 0.02 }}
"""


def _cpu():
    """CPU seconds of this process and its finished children."""
    me = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime


def _tasks(sweep):
    from masndo.studies.sweeps.execute import _spec, plan_tasks
    return [(tid, [_spec(sweep, r, False) for r in group])
            for tid, group in plan_tasks(sweep)]


def _loop(tasks):
    from masndo.studies.sweeps.execute import run_tasks
    t0, c0 = time.perf_counter(), _cpu()
    rows, done = [], []
    for tid, specs in tasks:
        rows += run_tasks(tid, specs)[1]
        done.append((time.perf_counter() - t0, len(specs)))
    return time.perf_counter() - t0, _cpu() - c0, done, rows


def _pool(tasks, workers):
    t0, c0 = time.perf_counter(), _cpu()
    rows, done = [], []
    with multiprocessing.get_context("spawn").Pool(workers) as pool:
        for _, r, _ in pool.imap_unordered(_star, tasks):
            rows += r
            done.append((time.perf_counter() - t0, len(r)))
        pool.close()
        pool.join()
    return time.perf_counter() - t0, _cpu() - c0, done, rows


def _star(task):
    from masndo.studies.sweeps.execute import run_tasks
    return run_tasks(*task)


@contextlib.contextmanager
def _settings(quiet):
    """The embedded cluster with masndo's `QUIET` settings, or (not
    `quiet`) with Dask's defaults."""
    from masndo.studies import parallel
    saved = parallel.QUIET
    if not quiet:
        parallel.QUIET = {}
    try:
        yield
    finally:
        parallel.QUIET = saved


def _cluster(sweep, workers, folder, quiet=True):
    from masndo.studies.sweeps import run_sweep
    with _settings(quiet):
        t_wall, c0 = time.time(), _cpu()
        t0 = time.perf_counter()
        store = run_sweep(sweep, folder, workers=workers, progress=False)
        wall, cpu = time.perf_counter() - t0, _cpu() - c0
    # when each task's rows arrived: its batch file's modification time
    done = []
    for f in (Path(folder) / "batches").glob("*.json"):
        n = len(json.loads(f.read_text()))
        done.append((f.stat().st_mtime_ns / 1e9 - t_wall, n))
    return wall, cpu, sorted(done), list(store.rows.values())


def _steady(done, workers):
    """Runs per second after the first ``workers`` tasks finished."""
    done = sorted(done)
    if len(done) <= workers:
        return float("nan")
    t_start = done[workers - 1][0]
    n = sum(k for _, k in done[workers:])
    return n / max(done[-1][0] - t_start, 1e-9)


@contextlib.contextmanager
def _embedded(workers, quiet):
    """A client of an embedded cluster, as `run_sweep` starts it (with
    masndo's settings, or Dask's defaults), closed afterwards and the
    environment its nannies wrote into put back."""
    from masndo.studies import parallel
    saved = dict(os.environ)
    try:
        with _settings(quiet):
            client, cluster = parallel._connect(None, workers, 5.0)
        try:
            yield client
        finally:
            parallel._quiet_shutdown(client)
            client.close()
            cluster.close()
    finally:
        parallel._restore_environ(saved)


def _idle_cpu(workers, quiet, seconds=10.0):
    """Percent of one core an idle embedded cluster takes."""
    import psutil
    with _embedded(workers, quiet):
        time.sleep(2.0)
        procs = [psutil.Process()] + psutil.Process().children(True)

        def total():
            return sum(sum(p.cpu_times()[:2]) for p in procs)
        c0 = total()
        time.sleep(seconds)
        return 100 * (total() - c0) / seconds


def _outcome(rows):
    """Each run's status and metrics, floats by repr (NaN equals NaN)."""
    return {r["run_id"]: (r["status"], {k: repr(v) for k, v in
                                        r["metrics"].items()}) for r in rows}


def _case(sweep, tasks, runs, w, repeat, folder):
    """The four ways, `repeat` times, each time in a rotated order (the
    machine's drift then falls on each way alike); ratios are to the
    same round's loop."""
    names = ["loop", "pool", "dask", "dask, defaults"]
    go = {"loop": lambda k: _loop(tasks),
          "pool": lambda k: _pool(tasks, w),
          "dask": lambda k: _cluster(sweep, w, f"{folder}-q{k}"),
          "dask, defaults": lambda k: _cluster(sweep, w, f"{folder}-d{k}",
                                               quiet=False)}
    print(f"{'round':<6}{'':<16}{'wall s':>8}{'runs/s':>8}{'ratio':>7}"
          f"{'steady':>8}{'CPU s':>8}{'CPU excess/run':>16}"
          f"{'wall overhead/run':>19}")
    summary = {n: [] for n in names}
    ref = None
    from masndo.studies.sweeps.execute import run_tasks
    run_tasks(*tasks[0])        # warm this process once: every loop alike
    for k in range(repeat):
        order = names[k % 4:] + names[:k % 4]
        got = {}
        for n in order:
            # Dask's nannies leave their workers' variables in this
            # process's environment (run_sweep puts it back; the pool's
            # processes would inherit them)
            saved = dict(os.environ)
            got[n] = go[n](k)
            assert os.environ == saved, f"{n} changed the environment"
        t_loop, c_loop, done_loop, _ = got["loop"]
        for n in names:
            t, c, done, rows = got[n]
            out = _outcome(rows)
            assert all(st == "done" for st, _ in out.values()), \
                f"{n}: runs failed: {[r for r in rows if r['status'] != 'done'][:1]}"
            ref = ref or out
            assert out == ref, f"{n}: metrics differ from the other ways'"
            p = 1 if n == "loop" else w
            ratio = t_loop / t
            steady = _steady(done, p) / _steady(done_loop, 1)
            summary[n].append((ratio, steady))
            print(f"{k + 1:<6}{n:<16}{t:>8.2f}{runs / t:>8.2f}{ratio:>7.2f}"
                  f"{steady:>8.2f}{c:>8.2f}{(c - c_loop) / runs:>16.3f}"
                  f"{(p * t - t_loop) / runs:>19.3f}", flush=True)
    print("metrics: every run done, bitwise equal in every way and round")
    if repeat > 1:
        for n in names[1:]:
            r = sorted(x for x, _ in summary[n])
            s = sorted(y for _, y in summary[n])
            print(f"{n:<22}ratio median {statistics.median(r):.2f} "
                  f"({r[0]:.2f} to {r[-1]:.2f}), steady median "
                  f"{statistics.median(s):.2f} ({s[0]:.2f} to {s[-1]:.2f})")


def _worker_faults():
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_minflt, r.ru_stime, os.environ.get("MALLOC_TRIM_THRESHOLD_")


def _faults(tasks, workers, quiet):
    """Minor page faults and kernel seconds of the embedded cluster's
    workers over `tasks` (warm: each has run one task first)."""
    import pickle
    from masndo.studies.sweeps.execute import _run_packed
    with _embedded(workers, quiet) as client:
        first = pickle.dumps(tasks[0][1])
        client.gather([client.submit(_run_packed, f"warm-{a}", first,
                                     workers=[a], pure=False)
                       for a in client.scheduler_info()["workers"]])
        f0 = client.run(_worker_faults)
        client.gather(client.map(_run_packed, [t for t, _ in tasks],
                                 [pickle.dumps(s) for _, s in tasks],
                                 pure=False))
        f1 = client.run(_worker_faults)
        return (sum(f1[a][0] - f0[a][0] for a in f0),
                sum(f1[a][1] - f0[a][1] for a in f0),
                {f1[a][2] for a in f1})


def _refusals(folder):
    """Seconds `run_sweep` and `reproduce` take to refuse (printed)."""
    import socket
    from masndo.errors import ClusterError
    from masndo.outputs import OutputDirectoryError
    from masndo.studies.reproduce import reproduce
    from masndo.studies.sweeps import load_sweep, run_sweep
    folder = Path(folder)
    path = folder / "refused.toml"
    path.write_text(SWEEP.format(runs=2, engine="fused", batch=1,
                                 horizon=1.0, t_after=0.5))
    with socket.socket() as s:              # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    t0 = time.perf_counter()
    try:
        run_sweep(load_sweep(path), folder / "sweep", progress=False,
                  scheduler=f"tcp://127.0.0.1:{port}", connect_timeout=2.0)
    except ClusterError:
        pass
    else:
        raise AssertionError("run_sweep did not refuse the scheduler")
    t_sweep = time.perf_counter() - t0
    busy = folder / "busy"
    busy.mkdir()
    (busy / "notes.txt").write_text("mine")
    t0 = time.perf_counter()
    try:
        reproduce(busy, progress=False)
    except OutputDirectoryError:
        pass
    else:
        raise AssertionError("reproduce did not refuse the folder")
    t_rep = time.perf_counter() - t0
    print(f"refused: run_sweep, no scheduler answering (connect_timeout "
          f"2 s), in {t_sweep:.2f} s; reproduce, a folder holding "
          f"something else, in {t_rep:.3f} s")


def main(argv=None):
    from masndo.studies.sweeps import load_sweep
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=16,
                    help="interconnect runs (one per task); 0 skips them")
    ap.add_argument("--fused-runs", type=int, default=320,
                    help="fused runs (in batches of 10); 0 skips them")
    ap.add_argument("--horizon", type=float, default=20.0)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--repeat", type=int, default=1,
                    help="rounds, each in a rotated order")
    args = ap.parse_args(argv)
    w = args.workers
    print(f"{os.cpu_count()} cores; {w} workers; paper scenario, "
          f"{args.horizon:g} s")
    with tempfile.TemporaryDirectory() as tmp:
        _refusals(tmp)
    cases = [("interconnect, one run per task", "interconnect", 1,
              args.runs),
             ("fused, batches of 10", "fused", 10, args.fused_runs)]
    with tempfile.TemporaryDirectory() as tmp:
        for label, engine, batch, runs in cases:
            if runs <= 0:                           # --runs 0: skipped
                continue
            path = Path(tmp) / f"{engine}.toml"
            path.write_text(SWEEP.format(
                runs=runs, engine=engine, batch=batch, horizon=args.horizon,
                t_after=min(3.0, args.horizon / 2)))
            sweep = load_sweep(path)
            tasks = _tasks(sweep)
            print(f"\n{label}: {runs} runs, {len(tasks)} tasks")
            _case(sweep, tasks, runs, w, args.repeat, Path(tmp) / engine)
    print("\nidle embedded cluster, 10 s: "
          f"{_idle_cpu(w, True):.1f} % of a core with masndo's settings, "
          f"{_idle_cpu(w, False):.1f} % with Dask's defaults")
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "faults.toml"
        path.write_text(SWEEP.format(runs=300, engine="fused", batch=10,
                                     horizon=args.horizon,
                                     t_after=min(3.0, args.horizon / 2)))
        tasks = _tasks(load_sweep(path))
        for quiet, name in ((True, "masndo's settings"),
                            (False, "Dask's defaults")):
            n, sys_s, trim = _faults(tasks, w, quiet)
            print(f"warm workers, 30 tasks of 10 fused runs, {name}: "
                  f"{n} page faults, {sys_s:.2f} s in the kernel "
                  f"(MALLOC_TRIM_THRESHOLD_ {sorted(map(str, trim))})")

if __name__ == "__main__":
    main()
