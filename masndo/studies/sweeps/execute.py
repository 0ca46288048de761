"""Running a sweep on dask.distributed, locally or on a cluster.

`run_sweep` splits the sweep's runs into tasks of ``batch`` runs (fixed by
the run list, so a task means the same runs on every machine and on every
re-run), skips the runs the output folder already holds, submits the rest
to a Dask cluster and records each task's rows as it finishes
(`masndo.studies.sweeps.store`).  The cluster is an embedded `LocalCluster` of
worker processes (``workers``, one thread each) unless ``scheduler``
names an existing one; a scheduler that does not answer within
``connect_timeout`` seconds, or whose workers do not have this masndo, is
reported before anything runs.  The embedded cluster runs with `QUIET`
worker settings, so that its event loops leave the cores to the runs.

A task (`run_tasks`, on a worker) runs its runs as one fused batch
(`masndo.fast.batch.simulate_batch`) when they run on the fused path (engine
``fused``, or ``auto`` where the fused path applies) and can share a
batch, else one by one; a batch that fails is
re-run one by one so each failure is recorded against its own run.  A
run that fails (bad parameters, solver failure, blow-up) becomes a row
with status ``failed`` and its error; the sweep goes on.  When a worker
dies, Dask re-runs its tasks elsewhere; rows are keyed by run, so each
run is recorded once.  A task that is lost for good (it killed every
worker that ran it, or the scheduler went away) records nothing: the
sweep ends with an error naming it, and re-running retries it.
"""

import hashlib
import os
import pickle
import sys
import time

from masndo.studies.sweeps.spec import SweepError
from masndo.studies.sweeps.store import ResultStore

__all__ = ["run_sweep", "run_tasks", "plan_tasks"]


def plan_tasks(sweep):
    """``[(task id, [Run, ...])]``: the runs in consecutive groups of
    ``sweep.batch``."""
    runs = sweep.runs()
    out = []
    for k in range(0, len(runs), sweep.batch):
        group = runs[k:k + sweep.batch]
        tid = hashlib.sha256("".join(r.run_id for r in group).encode())
        out.append((tid.hexdigest()[:16], group))
    return out


def _spec(sweep, run, timeseries):
    from masndo import __version__
    doc, drawn = run.document(sweep)
    return {"run_id": run.run_id, "point": run.point, "draw": run.draw,
            "params": run.params, "drawn": drawn, "doc": doc,
            "base_dir": str(sweep.base_dir), "origin": sweep.origin,
            "engine": sweep.engine, "timeseries": timeseries,
            "masndo": __version__}


def _row(spec, status, engine, elapsed, batch, metrics=None, error=None):
    return {"run_id": spec["run_id"], "point": spec["point"],
            "draw": spec["draw"], "status": status, "error": error,
            "engine": engine, "elapsed_s": elapsed, "batch": batch,
            "params": spec["params"], "drawn": spec["drawn"],
            "metrics": metrics or {}}


def _message(exc):
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {' '.join(t.strip() for t in text)}" \
        if text else type(exc).__name__


def _engine(sc, engine):
    """The engine a run uses: ``auto`` is the fused path wherever it
    applies (native plants, linear NDO gains, continuous loop)."""
    from masndo.io.scenario import _fusable
    if engine != "auto":
        return engine
    return "fused" if (not sc.sampling and _fusable(sc.network)) else \
        "interconnect"


def _one(spec):
    """Run one spec; returns ``(row, time series or None)``."""
    from masndo.io.scenario import parse_scenario
    t0 = time.perf_counter()
    engine = spec["engine"]
    try:
        sc = parse_scenario(spec["doc"], origin=spec["origin"],
                            base_dir=spec["base_dir"])
        engine = _engine(sc, engine)
        res = sc.run(engine=engine)
    except Exception as exc:                  # recorded, the sweep goes on
        return _row(spec, "failed", engine, time.perf_counter() - t0, 1,
                    error=_message(exc)), None
    ts = None
    if spec["timeseries"]:
        ts = {"t": res.time, "outputs": res.response.outputs,
              "labels": list(res.labels)}
    return _row(spec, "done", engine, time.perf_counter() - t0, 1,
                metrics=res.metrics), ts


def _as_batch(specs):
    """The runs as one fused batch, or None if they cannot share one."""
    from masndo.fast.batch import simulate_batch
    from masndo.io.scenario import parse_scenario
    t0 = time.perf_counter()
    scs = [parse_scenario(s["doc"], origin=s["origin"],
                          base_dir=s["base_dir"]) for s in specs]
    sims = [sc.simulation for sc in scs]
    if any(sim != sims[0] for sim in sims) or any(
            _engine(sc, s["engine"]) != "fused" for sc, s in zip(scs, specs)):
        return None
    sim = dict(sims[0])
    res = simulate_batch([sc.network for sc in scs], **sim)
    each = (time.perf_counter() - t0) / len(specs)
    return [_row(s, "done", "fused batch", each, len(specs), metrics=m)
            for s, m in zip(specs, res.metrics)]


def run_tasks(task_id, specs):
    """One task, on a worker: ``(task id, rows, time series by run)``.

    Refuses (the task is lost, nothing recorded) on a worker whose
    masndo is not the client's, such as one that joined a cluster after
    the sweep's check (`_check_workers`)."""
    from masndo import __version__
    wanted = specs[0].get("masndo") if specs else None
    if wanted is not None and wanted != __version__:
        import socket
        raise RuntimeError(
            f"worker on {socket.gethostname()} has masndo {__version__}, "
            f"the client {wanted}; install the client's masndo on every "
            f"worker")
    rows, series = None, {}
    batchable = len(specs) > 1 and specs[0]["engine"] in ("fused", "auto") \
        and not specs[0]["timeseries"]
    if batchable:
        try:
            rows = _as_batch(specs)
        except Exception:
            rows = None                     # isolate the failure: one by one
    if rows is None:
        rows = []
        for s in specs:
            row, ts = _one(s)
            rows.append(row)
            if ts is not None:
                series[s["run_id"]] = ts
    return task_id, rows, series


def _run_packed(task_id, packed):
    """`run_tasks` with its specs pickled (see `run_sweep`)."""
    return run_tasks(task_id, pickle.loads(packed))


#: Dask settings of the embedded cluster.  A sweep's tasks are long and
#: CPU-bound, and on a small machine every wake-up of the workers' and
#: nannies' event loops takes a core (and a worker's GIL) from the runs:
#: the statistical profiler (a stack sample of every thread each 10 ms),
#: the event-loop health tick (20 ms), the memory monitor (100 ms) and the
#: system monitor (500 ms).  With these, an idle 2-worker cluster takes
#: about 2 % of a core instead of 7 to 12 % (benchmarks/bench_sweep.py).
#: And the nannies do not set MALLOC_TRIM_THRESHOLD_ (Dask's 65536, for
#: workers that hold data): set, it makes glibc map and unmap every
#: allocation above 128 KB, and 30 tasks of 10 fused runs on warm workers
#: took 271,235 page faults instead of 4,583, and 0.31 s in the kernel
#: instead of 0.01 s (benchmarks/bench_sweep.py prints both).  A value
#: the user exported is still inherited.
#: A cluster given by ``--scheduler`` keeps its own settings.
QUIET = {"distributed.worker.profile.enabled": False,
         "distributed.admin.tick.interval": "1s",
         "distributed.worker.memory.monitor-interval": "1s",
         "distributed.admin.system-monitor.interval": "5s",
         "distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None}


def _connect(scheduler, workers, connect_timeout):
    import logging
    from dask.distributed import Client, LocalCluster
    if scheduler:
        try:
            client = Client(scheduler, timeout=connect_timeout)
        except (OSError, TimeoutError) as exc:
            raise SweepError(
                f"--scheduler {scheduler}: no Dask scheduler answered within "
                f"{connect_timeout:g} s ({type(exc).__name__}); start one "
                f"(`dask scheduler`, then `dask worker {scheduler}`) or "
                f"leave out --scheduler to run on this machine") from None
        try:
            client.wait_for_workers(1, timeout=connect_timeout)
        except (OSError, TimeoutError):
            client.close()
            raise SweepError(
                f"--scheduler {scheduler}: the scheduler answers but has no "
                f"worker; start some (`dask worker {scheduler}`)") from None
        try:
            _check_workers(client)
        except BaseException:
            client.close()
            raise
        return client, None
    import dask
    with dask.config.set(QUIET):
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1,
                               processes=True, dashboard_address=":0",
                               silence_logs=logging.ERROR)
    try:
        return Client(cluster), cluster
    except BaseException:
        cluster.close()
        raise


def _silence_worker():
    import logging
    logging.getLogger("distributed.worker").setLevel(logging.CRITICAL)


def _quiet_shutdown(client):
    """Before the embedded cluster closes: a worker whose heartbeat
    crosses the scheduler's shutdown logs a harmless traceback
    (dask/distributed#7105); its errors no longer matter then."""
    try:
        client.run(_silence_worker, on_error="ignore")
    except Exception:                   # the scheduler gone: no matter
        pass


def _restore_environ(saved):
    """Dask's nannies write their workers' variables (OMP_NUM_THREADS,
    MALLOC_TRIM_THRESHOLD_, ...) into this process's environment and
    leave them there; put it back as it was."""
    for k in set(os.environ) - set(saved):
        del os.environ[k]
    for k, v in saved.items():
        if os.environ.get(k) != v:
            os.environ[k] = v


#: the packages whose versions decide a run's numbers
CHECKED = ("masndo", "numpy", "scipy", "control", "numba")


def _worker_masndo():
    from masndo import __version__
    return __version__


def _check_workers(client):
    """Refuse a cluster whose workers lack the client's masndo version
    (``masndo.__version__``, asked of every worker; one without masndo
    cannot even run the question); warn where numpy, scipy, control or
    numba differ (the numbers may differ in their last digits)."""
    import warnings
    from masndo import __version__
    wrong = []
    answers = client.run(_worker_masndo, on_error="return")
    for addr, v in sorted(answers.items()):
        if isinstance(v, BaseException):
            wrong.append(f"{addr} has no masndo ({type(v).__name__}: {v})")
        elif v != __version__:
            wrong.append(f"{addr} has masndo {v}")
    if wrong:
        raise SweepError(
            f"the cluster's workers do not run this masndo ({__version__}):"
            f" {'; '.join(wrong[:5])}{'; ...' if len(wrong) > 5 else ''}; "
            f"install the same masndo on every worker")
    others = list(CHECKED[1:])
    versions = client.get_versions(packages=others)
    mine = versions["client"]["packages"]
    differ = []
    for addr, info in sorted(versions["workers"].items()):
        theirs = (info or {}).get("packages", {})
        for p in others:
            if theirs.get(p) != mine.get(p):
                differ.append(f"{addr} has {p} {theirs.get(p) or '(none)'}")
    if differ:
        warnings.warn(
            f"the cluster's packages differ from this machine's "
            f"({', '.join(f'{p} {mine.get(p)}' for p in others)}): "
            f"{'; '.join(differ[:5])}{'; ...' if len(differ) > 5 else ''}"
            f"; results may differ in their last digits from runs here",
            stacklevel=3)


def _check_scheduler(scheduler):
    """``tcp://host:port`` (``host:port`` means tcp)."""
    if isinstance(scheduler, str):
        scheduler = scheduler.rstrip("/")
    if isinstance(scheduler, str) and "://" not in scheduler and \
            scheduler.rpartition(":")[2].isdigit():
        scheduler = "tcp://" + scheduler
    if not isinstance(scheduler, str) or "://" not in scheduler or \
            not scheduler.rpartition(":")[2].isdigit():
        raise SweepError(f"--scheduler {scheduler!r}: not an address; give "
                         f"one like tcp://127.0.0.1:8786")
    return scheduler


class _Progress:
    def __init__(self, total, skipped, out):
        self.total, self.out = total, out
        self.done = self.failed = self.lost = 0
        self.skipped = skipped
        self.t0 = time.perf_counter()

    def update(self, rows):
        for r in rows:
            if r["status"] == "done":
                self.done += 1
            else:
                self.failed += 1
        self.show()

    def show(self, end=""):
        if self.out is None:
            return
        n = self.done + self.failed
        rate = n / max(time.perf_counter() - self.t0, 1e-9)
        width = 30
        frac = (n + self.skipped) / max(self.total, 1)
        bar = "#" * int(width * frac) + "-" * (width - int(width * frac))
        self.out.write(f"\r[{bar}] {n + self.skipped}/{self.total} runs: "
                       f"{self.done} done, {self.failed} failed"
                       f"{f', {self.lost} lost' if self.lost else ''}"
                       f"{f', {self.skipped} already recorded' if self.skipped else ''}"
                       f", {rate:.2f} runs/s{end}")
        self.out.flush()


def run_sweep(sweep, out, workers=2, scheduler=None, progress=True,
              timeseries=False, connect_timeout=5.0, write_every=2.0):
    """Run `sweep` into folder `out`; returns the `ResultStore`.

    Runs already recorded in `out` are skipped.  `workers` local worker
    processes (ignored with `scheduler`, an address such as
    ``tcp://host:8786``).  `progress` draws a bar on stderr.
    """
    from dask.distributed import as_completed
    if scheduler is not None:
        scheduler = _check_scheduler(scheduler)
    elif not isinstance(workers, int) or isinstance(workers, bool) or \
            workers < 1:
        raise SweepError(f"--workers {workers!r}: must be an integer >= 1; "
                         f"e.g. --workers 2")
    store = ResultStore(out, sweep)
    done = store.done()
    tasks = plan_tasks(sweep)
    todo = [(tid, [r for r in group if r.run_id not in done])
            for tid, group in tasks]
    todo = [(tid, group) for tid, group in todo if group]
    total = sum(len(g) for _, g in tasks)
    bar = _Progress(total, total - sum(len(g) for _, g in todo),
                    sys.stderr if progress else None)
    store.write_csv()
    if not todo:
        bar.show("\n")
        return store
    environ = dict(os.environ)
    try:
        client, cluster = _connect(scheduler, workers, connect_timeout)
    except BaseException:
        _restore_environ(environ)
        raise
    try:
        specs = {tid: [_spec(sweep, r, timeseries) for r in g]
                 for tid, g in todo}
        # packed, or Dask walks each run's scenario document looking for
        # futures: 12 ms of this process's time per task of 10 runs
        futures = {client.submit(_run_packed, tid, pickle.dumps(specs[tid]),
                                 key=f"masndo-sweep-{sweep.key}-{tid}",
                                 pure=False): tid for tid in specs}
        last, wait = time.perf_counter(), write_every
        lost = []
        for fut in as_completed(list(futures)):
            tid = futures[fut]
            try:
                tid, rows, series = fut.result()
            except Exception as exc:
                # the task itself was lost (KilledWorker: it took down
                # every worker that ran it; the scheduler gone; a worker
                # without masndo): nothing is recorded, a re-run retries
                lost.append((tid, _message(exc)))
                bar.lost += len(specs[tid])
                bar.show()
                continue
            store.add(tid, rows, series)
            bar.update(rows)
            if time.perf_counter() - last >= wait:
                t = time.perf_counter()
                store.write_csv()
                last = time.perf_counter()
                # the file is rewritten whole (0.17 s for 10,000 rows), on
                # a core the workers may need: at most 2 % of the time
                wait = max(write_every, 50 * (last - t))
            fut.release()
    finally:
        try:
            store.write_csv()
            bar.show("\n")
            if cluster is not None:
                _quiet_shutdown(client)
        finally:
            try:
                client.close()
            finally:
                if cluster is not None:
                    try:
                        cluster.close()
                    finally:
                        _restore_environ(environ)
    if lost:
        n = sum(len(specs[tid]) for tid, _ in lost)
        raise SweepError(
            f"{len(lost)} task(s) ({', '.join(t for t, _ in lost[:5])}"
            f"{', ...' if len(lost) > 5 else ''}) of {n} run(s) were lost; "
            f"the first: {lost[0][1]}.  {bar.done + bar.failed} runs "
            f"finished in this invocation and {len(store.rows)} are "
            f"recorded in {store.out}; run the same command again to retry "
            f"the rest")
    return store
