"""Running a sweep on dask.distributed, locally or on a cluster.

`run_sweep` splits the sweep's runs into tasks of ``batch`` runs (fixed by
the run list, so a task means the same runs on every machine and on every
re-run), skips the runs the output folder already holds, submits the rest
to a Dask cluster and records each task's rows as it finishes
(`masndo.studies.sweeps.store`).  The cluster is an embedded `LocalCluster` of
worker processes (``workers``, one thread each) unless ``scheduler``
names an existing one; a scheduler that does not answer within
``connect_timeout`` seconds, or whose workers do not have this masndo, is
reported before anything runs (`masndo.studies.parallel.Cluster`, the
runner of every study).  A Ctrl-C closes the cluster quietly and says how
many runs are recorded; running the same sweep again resumes.

A run's loop parameters (the sweep's ``params.`` paths) are passed as
``params=`` to `masndo.Scenario.run` or to the run's
`masndo.fast.fused.FusedLoop` (an ensemble), or to
`masndo.fast.batch.simulate_batch` under its per-run names
(`masndo.fast.batch.batch_params`).

A task (`run_tasks`, on a worker) runs its runs together when they run
on the fused path (engine ``fused``, or ``auto`` where the fused path
applies) with the same simulation settings: as an ensemble
(`masndo.fast.compiled.ensemble`: each run alone, with its own steps, so
its row is the row it has run alone, failures included), or as one fused
batch (`masndo.fast.batch.simulate_batch`) where an ensemble does not
apply (a switching graph, a method other than RK45); else one by one.  A
batch that fails is re-run one by one so each failure is recorded
against its own run.  A
run that fails (bad parameters, solver failure, blow-up) becomes a row
with status ``failed`` and its error; the sweep goes on.  When a worker
dies, Dask re-runs its tasks elsewhere; rows are keyed by run, so each
run is recorded once.  A task that is lost for good (it killed every
worker that ran it, or the scheduler went away) records nothing: the
sweep ends with an error naming it, and re-running retries it.
"""

from __future__ import annotations

import hashlib
import os
import pickle
import time
from typing import TYPE_CHECKING, Any

from masndo.errors import ClusterError
from masndo.progress import Progress, say
from masndo.studies.parallel import Cluster, Job
from masndo.studies.sweeps.spec import SweepError
from masndo.studies.sweeps.store import ResultStore

if TYPE_CHECKING:
    from masndo.studies.sweeps.spec import Run, Sweep

__all__ = ["run_sweep", "run_tasks", "plan_tasks"]


def plan_tasks(sweep: Sweep) -> list[tuple[str, list[Run]]]:
    """``[(task id, [Run, ...])]``: the runs in consecutive groups of
    ``sweep.batch``.

    The groups follow the run list, so a task means the same runs on
    every machine and on every re-run; its id is a hash of its runs' ids.

    Parameters
    ----------
    sweep : Sweep
        The sweep whose runs (`Sweep.runs`) are grouped.

    Returns
    -------
    list of (str, list of Run)
        Each task's id (16 hex digits) and runs, in run order.

    Examples
    --------
    >>> from masndo.studies.sweeps import parse_sweep, plan_tasks
    >>> sweep = parse_sweep({"sweep": {"scenario": "paper", "batch": 2},
    ...                      "grid": {"params.C1": [20.0, 30.0, 40.0]}})
    >>> tasks = plan_tasks(sweep)
    >>> [[run.params["params.C1"] for run in runs] for _, runs in tasks]
    [[20.0, 30.0], [40.0]]
    >>> [len(tid) for tid, _ in tasks]
    [16, 16]
    """
    runs = sweep.runs()
    out = []
    for k in range(0, len(runs), sweep.batch):
        group = runs[k:k + sweep.batch]
        tid = hashlib.sha256("".join(r.run_id for r in group).encode())
        out.append((tid.hexdigest()[:16], group))
    return out


def _spec(sweep, run, timeseries):
    from masndo import __version__
    doc, drawn, params = run.inputs(sweep)
    return {"run_id": run.run_id, "point": run.point, "draw": run.draw,
            "params": run.params, "drawn": drawn, "doc": doc,
            "loop_params": params,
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
        res = sc.run(engine=engine, params=spec.get("loop_params") or None)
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
    """The runs together, or None if they cannot share a batch (another
    engine than the fused path, a ``[sampling]`` or ``[communication]``
    scenario, other simulation settings).

    As an ensemble (`masndo.fast.compiled.ensemble.simulate_ensemble`:
    each run integrated alone with its own steps, on numba's threads),
    so each row is the run's row alone, a failed run's error included;
    where an ensemble cannot run them (a switching graph, a method other
    than RK45, numba absent), as one fused batch
    (`masndo.fast.batch.simulate_batch`)."""
    from masndo.fast.batch import batch_params, simulate_batch
    from masndo.fast.compiled import ensemble
    from masndo.fast.fused import FusedLoop
    from masndo.io.scenario import parse_scenario
    t0 = time.perf_counter()
    scs = [parse_scenario(s["doc"], origin=s["origin"],
                          base_dir=s["base_dir"]) for s in specs]
    sims = [sc.simulation for sc in scs]
    # a sampled or communicating loop runs on its own engine, one by one
    if any(sc.sampling or sc.communication for sc in scs) or any(
            sim != sims[0] for sim in sims) or any(
            _engine(sc, s["engine"]) != "fused" for sc, s in zip(scs, specs)):
        return None
    sim = dict(sims[0])
    loops = [FusedLoop(sc.network, params=s.get("loop_params") or None)
             for sc, s in zip(scs, specs)]
    if sim.get("method", "RK45") == "RK45" and not any(
            ensemble.ensemble_problems(f) for f in loops):
        # errors named as the run alone names them (`_one`'s rows)
        res = ensemble.simulate_ensemble(
            loops, names=["the closed loop"] * len(loops), **sim)
        each = (time.perf_counter() - t0) / len(specs)
        return [_row(s, "done", "fused ensemble", each, len(specs),
                     metrics=m) if st == "done" else
                _row(s, "failed", "fused ensemble", each, len(specs),
                     error=_message(err))
                for s, m, st, err in zip(specs, res.metrics, res.status,
                                         res.errors)]
    nets = [sc.network for sc in scs]
    params = batch_params(nets, [s.get("loop_params") for s in specs])
    res = simulate_batch(nets, params=params or None, **sim)
    each = (time.perf_counter() - t0) / len(specs)
    return [_row(s, "done", "fused batch", each, len(specs), metrics=m)
            for s, m in zip(specs, res.metrics)]


def run_tasks(task_id: str, specs: list[dict[str, Any]]
              ) -> tuple[str, list[dict[str, Any]], dict[str, Any]]:
    """One task, on a worker: ``(task id, rows, time series by run)``.

    Refuses (the task is lost, nothing recorded) on a worker whose
    masndo is not the client's, such as one that joined a cluster after
    the sweep's check (`_check_workers`)."""
    from masndo import __version__
    wanted = specs[0].get("masndo") if specs else None
    if wanted is not None and wanted != __version__:
        import socket
        raise ClusterError(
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


def run_sweep(sweep: Sweep, out: str | os.PathLike[str], workers: int = 2,
              scheduler: str | None = None, progress: bool = True,
              timeseries: bool = False, connect_timeout: float = 5.0,
              write_every: float = 2.0) -> ResultStore:
    """Run `sweep` into folder `out`; returns the `ResultStore`.

    Runs already recorded in `out` are skipped.  `workers` local worker
    processes (ignored with `scheduler`, an address such as
    ``tcp://host:8786``); see `masndo.studies.parallel.Cluster`.
    `progress` draws a bar on stderr.  Interrupted (Ctrl-C), it closes
    the cluster quietly, says how many runs are recorded and re-raises
    `KeyboardInterrupt`; running it again resumes.

    Parameters
    ----------
    sweep : Sweep
        The sweep to run (`load_sweep`, `parse_sweep`).
    out : str or path-like
        The output folder (`ResultStore`): new, empty, or one of this
        sweep's, whose recorded runs are skipped.
    workers : int, optional
        The embedded `LocalCluster`'s worker processes (one thread each).
    scheduler : str or None, optional
        The address of an existing Dask scheduler to run on instead.
    progress : bool, optional
        Whether to draw a progress bar on stderr.
    timeseries : bool, optional
        Whether to keep each run's outputs (``timeseries/<run>.npz``;
        the runs then run one by one, not batched).
    connect_timeout : float, optional
        Seconds to wait for the scheduler and a worker to answer.
    write_every : float, optional
        The least seconds between two rewrites of ``results.csv`` while
        the sweep runs (it is written again at the end).

    Returns
    -------
    ResultStore
        The output folder's records, every recorded run in `rows`.

    Raises
    ------
    SettingsError
        Before anything runs, if `workers` is not an integer >= 1 or
        `scheduler` is not an address.
    ClusterError
        If no scheduler answers within `connect_timeout`, it has no
        worker, or its workers do not run this masndo.
    SweepError
        If `out` is not a folder, holds another sweep's results or other
        files, or (at the end) if tasks were lost; their runs are retried
        by running the sweep again.
    OutputNotWritableError
        If `out` cannot be written.

    Examples
    --------
    Two runs of 0.1 s on one local worker, then the same sweep again,
    which finds them recorded:

    >>> from masndo.studies.sweeps import parse_sweep, run_sweep
    >>> sweep = parse_sweep({
    ...     "sweep": {"scenario": "paper"},
    ...     "simulation": {"horizon": 0.1, "t_after": 0.05},
    ...     "grid": {"params.C1": [20.0, 40.0]}})
    >>> store = run_sweep(sweep, "out", workers=1, progress=False)
    >>> sorted(row["status"] for row in store.rows.values())
    ['done', 'done']
    >>> again = run_sweep(sweep, "out", workers=1, progress=False)
    >>> len(again.done())
    2
    """
    cluster = Cluster(workers, scheduler, connect_timeout)   # checked first
    store = ResultStore(out, sweep)
    done = store.done()
    tasks = plan_tasks(sweep)
    todo = [(tid, [r for r in group if r.run_id not in done])
            for tid, group in tasks]
    todo = [(tid, group) for tid, group in todo if group]
    total = sum(len(g) for _, g in tasks)
    skipped = total - sum(len(g) for _, g in todo)
    counts = {"done": 0, "failed": 0, "lost": 0}
    store.write_csv()
    with Progress(total, "runs", unit="run", enabled=progress,
                  initial=skipped) as bar:
        bar.set_postfix_str(_counts(counts, skipped))
        if not todo:
            return store
        specs = {tid: [_spec(sweep, r, timeseries) for r in g]
                 for tid, g in todo}
        # packed, or Dask walks each run's scenario document looking for
        # futures, at a cost in this process that grows with the runs
        jobs = [Job(tid, _run_packed, (tid, pickle.dumps(specs[tid])),
                    key=f"masndo-sweep-{sweep.key}-{tid}") for tid in specs]
        last, wait = time.perf_counter(), write_every
        lost = []
        try:
            with cluster:
                for fin in cluster.run(jobs):
                    if fin.error is not None:
                        # the task itself was lost (KilledWorker: it took
                        # down every worker that ran it; the scheduler
                        # gone; a worker without masndo): nothing is
                        # recorded, a re-run retries it
                        lost.append((fin.name, _message(fin.error)))
                        counts["lost"] += len(specs[fin.name])
                        bar.set_postfix_str(_counts(counts, skipped))
                        bar.advance(len(specs[fin.name]))
                        continue
                    tid, rows, series = fin.value
                    store.add(tid, rows, series)
                    for r in rows:
                        counts["done" if r["status"] == "done" else
                               "failed"] += 1
                    bar.set_postfix_str(_counts(counts, skipped))
                    bar.advance(len(rows))
                    if time.perf_counter() - last >= wait:
                        t = time.perf_counter()
                        store.write_csv()
                        last = time.perf_counter()
                        # the file is rewritten whole (0.17 s for 10,000
                        # rows), on a core the workers may need: at most
                        # 2 % of the time
                        wait = max(write_every, 50 * (last - t))
        except KeyboardInterrupt:
            bar.close()
            say(True, f"interrupted: {len(store.rows)} of {total} runs are "
                      f"recorded in {store.out}; run the same command "
                      f"again to run the other {total - len(store.rows)}")
            raise
        finally:
            store.write_csv()
    if lost:
        n = sum(len(specs[tid]) for tid, _ in lost)
        raise SweepError(
            f"{len(lost)} task(s) ({', '.join(t for t, _ in lost[:5])}"
            f"{', ...' if len(lost) > 5 else ''}) of {n} run(s) were lost; "
            f"the first: {lost[0][1]}.  {counts['done'] + counts['failed']}"
            f" runs finished in this invocation and {len(store.rows)} are "
            f"recorded in {store.out}; run the same command again to retry "
            f"the rest")
    return store


def _counts(counts, skipped):
    """The bar's postfix: what happened to the runs."""
    text = f"{counts['done']} done, {counts['failed']} failed"
    if counts["lost"]:
        text += f", {counts['lost']} lost"
    if skipped:
        text += f", {skipped} already recorded"
    return text
