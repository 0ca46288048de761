"""Threads on a busy machine: each case idle and beside a busy process.

Cases (each timed warm, in a fresh process of its own):

- ``paper``: the paper loop, fused and compiled (20 s, RK45 rtol 1e-6);
- ``ring``: a ring of 1,000 paper followers, fused (every tenth pinned);
- ``batch``: the paper Monte Carlo of ``--runs`` runs as one fused
  batch of 4 x runs agents (`masndo.fast.batch.simulate_batch`);
- ``ensemble``: the same runs as an ensemble, each run on its own step
  size (`masndo.fast.batch.run_monte_carlo`);
- ``linearize``: `linearize_along` of the paper loop at 200 times.

Each runs four ways: today's threads (numba's threads from
`PARALLEL_FROM_AGENTS` agents on every core; the BLAS on its default
threads) and masndo's choice (`masndo.fast.threads`), each with the
machine as it is and with a competing busy process (a spinning
subprocess pinned to the last core this process may use).  Printed: the
times, the slowdown ratio loaded / as-is for both (goal: at most 2.5x
with masndo's choice) and the threads each run took.

``--crossover`` adds the serial against the threaded kernels per
right-hand-side evaluation and per run for rings of N agents: the size
from which threads pay on this machine (`PARALLEL_FROM_AGENTS`).

    python benchmarks/bench_threads.py [--cases paper,ring,batch,linearize]
        [--horizon 20] [--runs 1000] [--crossover 100,200,500,1000,2000]

The machine's load is printed with the table: on a machine shared with
other work the "as is" column is itself loaded.
"""

import argparse
import json
import os
import subprocess
import sys
import time

CASES = ("paper", "ring", "batch", "ensemble", "linearize")


# -- the cases (run in a child process: `--child CASE POLICY`) -----------

def _today():
    """Today's threads: numba's threads on every core from
    `PARALLEL_FROM_AGENTS` agents, the BLAS unlimited."""
    import contextlib
    from masndo.fast import threads

    def kernel_threads(work, serial_below):
        return 1 if work < serial_below else threads.usable_cores()

    @contextlib.contextmanager
    def blas_threads(n=1):
        yield
    threads.kernel_threads = kernel_threads
    threads.blas_threads = blas_threads


def _median(fn, repeat):
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return sorted(times)[len(times) // 2], out


def _case_paper(horizon, runs):
    import masndo
    from masndo.fast.fused import FusedLoop
    sc = masndo.load_scenario("paper")
    fused = FusedLoop(sc.network)
    fused.simulate(**{**sc.simulation, "horizon": 0.1})         # warm
    wall, _ = _median(lambda: fused.simulate(
        **{**sc.simulation, "horizon": horizon}), 5)
    return wall, fused.compiled.threads


def _case_ring(horizon, runs):
    from masndo.fast.fused import FusedLoop
    from masndo.studies.bench import bench_ring
    net = bench_ring(1000)
    fused = FusedLoop(net)
    fused.simulate(horizon=0.1, dt=0.1, t_after=0.0)           # warm
    t0 = time.perf_counter()
    fused.simulate(horizon=horizon, dt=0.1, t_after=min(3.0, horizon / 2))
    return time.perf_counter() - t0, fused.compiled.threads


def _case_batch(horizon, runs):
    import masndo
    from masndo.fast import batch, threads
    sc = masndo.load_scenario("paper")
    nets, draws = batch.monte_carlo(sc, runs, seed=0)
    batch.simulate_batch(nets, horizon=0.1, draws=draws, t_after=0.0)
    t0 = time.perf_counter()
    batch.simulate_batch(nets, horizon=horizon, draws=draws,
                         t_after=min(3.0, horizon / 2))
    return time.perf_counter() - t0, threads.kernel_threads(4 * runs, 500)


def _case_ensemble(horizon, runs):
    import masndo
    from masndo.fast import batch
    sc = masndo.load_scenario("paper")
    batch.run_monte_carlo(sc, 2, horizon=0.1, t_after=0.0)        # warm
    t0 = time.perf_counter()
    res = batch.run_monte_carlo(sc, runs, horizon=horizon,
                                t_after=min(3.0, horizon / 2))
    return time.perf_counter() - t0, res.settings.get("threads")


def _case_linearize(horizon, runs):
    import numpy as np
    import masndo
    from masndo.analysis.linearize import linearize_along
    sc = masndo.load_scenario("paper")
    with sc.network.closed_loop() as loop:
        res = masndo.simulate(loop, horizon=horizon, dt=0.01)
        times = np.linspace(0.0, horizon, 200)
        linearize_along(loop, res, timepts=times[:5])             # warm
        wall, _ = _median(lambda: linearize_along(loop, res,
                                                  timepts=times), 3)
    return wall, None                       # the BLAS's: not counted


def _child(case, policy, horizon, runs):
    if policy == "today":
        _today()
    wall, nthreads = globals()[f"_case_{case}"](horizon, runs)
    print(json.dumps({"wall": wall, "threads": nthreads}))


# -- the driver ---------------------------------------------------------------

def _spinner():
    """A busy process on the last core this process may use."""
    last = max(os.sched_getaffinity(0))
    code = (f"import os; os.sched_setaffinity(0, {{{last}}})\n"
            "while True: pass\n")
    proc = subprocess.Popen([sys.executable, "-c", code])
    time.sleep(0.5)                        # running before the case starts
    return proc


def _run_case(case, policy, loaded, horizon, runs):
    spin = _spinner() if loaded else None
    try:
        out = subprocess.run(
            [sys.executable, __file__, "--child", case, policy,
             "--horizon", str(horizon), "--runs", str(runs)],
            capture_output=True, text=True, check=False)
    finally:
        if spin is not None:
            spin.kill()
            spin.wait()
    if out.returncode != 0:
        tail = out.stderr.strip().splitlines()[-1:] or ["?"]
        return {"error": tail[0]}
    return json.loads(out.stdout.strip().splitlines()[-1])


def _crossover(sizes, horizon):
    """Serial against threaded kernels for rings of N agents, in this
    process: microseconds per right-hand side and seconds per run."""
    import numpy as np
    from masndo.fast import threads
    from masndo.fast.compiled import CompiledLoop
    from masndo.fast.fused import FusedLoop
    from masndo.studies.bench import bench_ring
    cores = threads.usable_cores()
    print(f"\nserial against threaded kernels ({cores} threads), rings of "
          f"N paper followers, {horizon:g} s runs (best of 5)")
    print(f"{'N':>7} {'rhs serial':>11} {'threaded':>9} {'ratio':>6} "
          f"{'1 thread':>9} {'run serial':>11} {'threaded':>9} "
          f"{'ratio':>6}")
    for N in sizes:
        net = bench_ring(N)
        fused = FusedLoop(net)
        ser = CompiledLoop(fused, parallel=False)
        par = CompiledLoop(fused, parallel=True)
        X = fused.initial_state() + 0.01
        out = np.empty_like(X)
        reps = max(20, 100000 // N)

        def per_eval(cl, n):
            best = np.inf
            with threads.numba_threads(n):
                for _ in range(5):
                    t0 = time.perf_counter()
                    for _ in range(reps):
                        cl.module.rhs(0.1, X, out, cl.args)
                    best = min(best, (time.perf_counter() - t0) / reps)
            return best

        def per_run(cl, n):
            best = np.inf
            t_eval = np.linspace(0.0, horizon, 11)
            with threads.numba_threads(n):
                for _ in range(5):
                    t0 = time.perf_counter()
                    cl.module.integrate(cl.args, X, t_eval, horizon, 1e-6,
                                        1e-8, 1e6, 1, 0.0, 0.0)
                    best = min(best, time.perf_counter() - t0)
            return best
        # one thread first: numba's idle threads may still be spinning
        # after a threaded call, which a loaded machine makes visible
        rs, r1 = per_eval(ser, 1), per_eval(par, 1)
        ws = per_run(ser, 1)
        rp, wp = per_eval(par, cores), per_run(par, cores)
        print(f"{N:>7} {1e6 * rs:>9.1f}us {1e6 * rp:>7.1f}us "
              f"{rs / rp:>6.2f} {1e6 * r1:>7.1f}us {ws:>10.3f}s "
              f"{wp:>8.3f}s {ws / wp:>6.2f}", flush=True)
    print("ratio: serial / threaded (> 1: threads pay); 1 thread: the "
          "threaded code run on one thread")


def _n(threads):
    return "-" if threads is None else str(threads)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", default=",".join(CASES))
    ap.add_argument("--horizon", type=float, default=20.0)
    ap.add_argument("--runs", type=int, default=1000)
    ap.add_argument("--crossover", default="",
                    help="ring sizes, e.g. 100,200,500,1000,2000")
    ap.add_argument("--crossover-horizon", type=float, default=1.0)
    ap.add_argument("--child", nargs=2, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        return _child(*args.child, args.horizon, args.runs)
    cases = [c for c in args.cases.split(",") if c]
    unknown = sorted(set(cases) - set(CASES))
    if unknown:
        ap.error(f"--cases: unknown {unknown}; known: {list(CASES)}")
    from masndo.fast import threads
    print(f"{threads.usable_cores()} usable cores, {threads.free_cores()} "
          f"free now; load average {os.getloadavg()[0]:.2f}; horizon "
          f"{args.horizon:g} s, batch of {args.runs} runs")
    head = (f"{'case':<10} {'policy':<7} {'as is (s)':>10} {'loaded (s)':>11}"
            f" {'slowdown':>9} {'threads':>8}")
    print(head)
    worst = 0.0
    for case in cases:
        for policy in ("today", "masndo"):
            idle = _run_case(case, policy, False, args.horizon, args.runs)
            busy = _run_case(case, policy, True, args.horizon, args.runs)
            if "error" in idle or "error" in busy:
                print(f"{case:<10} {policy:<7} failed: "
                      f"{idle.get('error') or busy.get('error')}")
                continue
            ratio = busy["wall"] / idle["wall"]
            if policy == "masndo":
                worst = max(worst, ratio)
            print(f"{case:<10} {policy:<7} {idle['wall']:>10.3f} "
                  f"{busy['wall']:>11.3f} {ratio:>8.2f}x "
                  f"{_n(idle['threads']):>3}/{_n(busy['threads']):<3}",
                  flush=True)
    print(f"worst slowdown with masndo's threads: {worst:.2f}x (goal <= "
          f"2.5x); threads: as is / loaded")
    if args.crossover:
        _crossover([int(v) for v in args.crossover.split(",")],
                   args.crossover_horizon)
    return 0


if __name__ == "__main__":
    sys.exit(main())
