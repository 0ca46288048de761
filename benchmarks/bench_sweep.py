"""Runs per second of a sweep on the embedded Dask cluster, against the
same runs in one process in a loop, measured side by side.

The sweep is the paper scenario with its initial states perturbed
(``agents.*.x0.*`` ~ N(0, 0.02) added, one draw per run), run on the
interconnect engine (each run a full closed-loop simulation) and, as a
second case, on the fused engine in batches of 10 (runs of a few
milliseconds, where the cluster's overhead shows).  The loop runs the
same tasks (the same batches) one after the other in this process.
Prints, for each: the loop's and the cluster's wall time and runs/s,
their ratio (the goal is close to the number of workers), the ratio with
the cluster's start-up (measured apart) taken out, and the overhead per
run, ``(workers * T_cluster - T_loop) / runs`` worker-seconds (start-up
included).

    python benchmarks/bench_sweep.py [--runs 8] [--horizon 20] [--workers 2]
"""

import argparse
import logging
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


def _loop(sweep):
    """The sweep's tasks (`plan_tasks`: the same batches) one after the
    other in this process."""
    from masndo.sweeps.execute import _spec, plan_tasks, run_tasks
    t0 = time.perf_counter()
    rows = []
    for tid, group in plan_tasks(sweep):
        rows += run_tasks(tid, [_spec(sweep, r, False) for r in group])[1]
    assert all(r["status"] == "done" for r in rows), rows
    return time.perf_counter() - t0, rows


def _cluster(sweep, workers, folder):
    from masndo.sweeps import run_sweep
    t0 = time.perf_counter()
    store = run_sweep(sweep, folder, workers=workers, progress=False)
    wall = time.perf_counter() - t0
    assert all(r["status"] == "done" for r in store.rows.values())
    return wall, store


def _startup(workers):
    from dask.distributed import Client, LocalCluster
    t0 = time.perf_counter()
    with LocalCluster(n_workers=workers, threads_per_worker=1,
                      processes=True, dashboard_address=":0",
                      silence_logs=logging.ERROR) as c, Client(c):
        pass
    return time.perf_counter() - t0


def main(argv=None):
    from masndo.sweeps import load_sweep
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=8)
    ap.add_argument("--horizon", type=float, default=20.0)
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args(argv)
    start = _startup(args.workers)
    print(f"embedded LocalCluster of {args.workers} workers: start-up and "
          f"shut-down {start:.2f} s")
    print(f"{'case':<34}{'runs':>5}{'loop (s)':>10}{'cluster (s)':>12}"
          f"{'loop runs/s':>12}{'cluster runs/s':>15}{'ratio':>7}"
          f"{'ratio w/o start':>16}{'overhead/run (s)':>18}")
    cases = [("paper, interconnect, one per task", "interconnect", 1,
              args.runs, args.horizon),
             ("paper, fused, batches of 10", "fused", 10, 20 * args.runs,
              args.horizon)]
    with tempfile.TemporaryDirectory() as tmp:
        for label, engine, batch, runs, horizon in cases:
            path = Path(tmp) / f"{engine}.toml"
            path.write_text(SWEEP.format(runs=runs, engine=engine,
                                         batch=batch, horizon=horizon,
                                         t_after=min(3.0, horizon / 2)))
            sweep = load_sweep(path)
            t_loop, rows = _loop(sweep)
            t_cl, store = _cluster(sweep, args.workers,
                                   Path(tmp) / f"out-{engine}")
            same = all(store.rows[r["run_id"]]["metrics"] == r["metrics"]
                       for r in rows)
            over = (args.workers * t_cl - t_loop) / runs
            print(f"{label:<34}{runs:>5}{t_loop:>10.2f}{t_cl:>12.2f}"
                  f"{runs / t_loop:>12.2f}{runs / t_cl:>15.2f}"
                  f"{t_loop / t_cl:>7.2f}"
                  f"{t_loop / max(t_cl - start, 1e-9):>16.2f}{over:>18.3f}"
                  f"   (metrics bitwise equal to the loop's: {same})")


if __name__ == "__main__":
    main()
