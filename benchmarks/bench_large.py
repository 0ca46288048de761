"""Large networks: rings of N paper followers (every tenth pinned), the
metrics-only run beside the full response, each case in a fresh process
(its peak memory, ``ru_maxrss``, is its own).

- ``metrics``: `FusedLoop.simulate_metrics` (the compiled integrator
  accumulating the metrics at the output times; no time series kept);
- ``response``: `FusedLoop.simulate` (states and outputs at every output
  time, a `SimulationResult`) and the metrics read agent by agent by
  label (`masndo.loop.metrics.compute_metrics` through
  `SimulationResult.agent_signal`, the interconnect's way).

Both build the network and the loop the same way
(`masndo.studies.bench.bench_ring`, `FusedLoop`), timed apart as ``build``; ``compile`` is the compiled
code's generation, compilation or cache load.  The full response of
10^5 agents over 20 s would hold (10 + 24) x 10^5 x 201 numbers twice
(about 11 GB), so at 10^5 the response is run over a short horizon only
(``--short``), beside the metrics-only run over the same horizon; the
metrics-only run also runs the full horizon.  Printed: wall (build +
compile + run), run alone, evaluations, peak RSS, the ratios, and
time(10^5) / time(10^4) of the metrics-only runs.

    python benchmarks/bench_large.py [--sizes 1000,10000,100000]
                                     [--horizon 20] [--short 2]
"""

import argparse
import time

from masndo.studies.bench import _peak_mb, _run, bench_ring


def _case(N, horizon, kind):
    from masndo.fast.fused import FusedLoop
    from masndo.loop.simulate import SimulationResult
    t0 = time.perf_counter()
    net = bench_ring(N)
    fused = FusedLoop(net)
    build = time.perf_counter() - t0
    fused.compiled                       # generated, compiled or loaded
    if kind == "metrics":                # its integrator, on first call
        fused.simulate_metrics(horizon=1e-3, dt=1e-3, t_after=0.0)
    compile_s = time.perf_counter() - t0 - build
    t1 = time.perf_counter()
    t_after = min(3.0, horizon / 2)
    if kind == "metrics":
        res = fused.simulate_metrics(horizon=horizon, dt=0.1,
                                     t_after=t_after)
        metrics = res.metrics
    else:
        res = fused.simulate(horizon=horizon, dt=0.1, t_after=t_after)
        metrics = SimulationResult.metrics.func(res)   # by label
    run = time.perf_counter() - t1
    return {"build": build, "compile": compile_s, "run": run,
            "wall": time.perf_counter() - t0,
            "evals": res.settings["rhs_evaluations"],
            "peak_mb": _peak_mb(), "metrics": metrics}


def _line(N, horizon, kind, r):
    if "error" in r:
        return f"{N:>7d}{horizon:>6g}  {kind:<9}{r['error']}"
    return (f"{N:>7d}{horizon:>6g}  {kind:<9}{r['build']:>8.2f}"
            f"{r['compile']:>9.2f}{r['run']:>9.2f}{r['wall']:>9.2f}"
            f"{r['evals']:>7d}{r['peak_mb']:>9.0f}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="1000,10000,100000")
    ap.add_argument("--horizon", type=float, default=20.0)
    ap.add_argument("--short", type=float, default=2.0,
                    help="horizon of the full response at 10^5 agents")
    a = ap.parse_args(argv)
    sizes = [int(v) for v in a.sizes.split(",")]
    print(f"{'N':>7}{'T (s)':>6}  {'kind':<9}{'build':>8}{'compile':>9}"
          f"{'run':>9}{'wall':>9}{'evals':>7}{'peak MB':>9}", flush=True)
    full = {}
    for N in sizes:
        pairs = [(a.horizon, "metrics")]
        if N < 100000:
            pairs.append((a.horizon, "response"))
        else:
            pairs += [(a.short, "metrics"), (a.short, "response")]
        got = {}
        for horizon, kind in pairs:
            r = _run(_case, N, horizon, kind)
            got[horizon, kind] = r
            print(_line(N, horizon, kind, r), flush=True)
        for horizon in sorted({h for h, _ in pairs}):
            m, f = got.get((horizon, "metrics")), got.get((horizon,
                                                            "response"))
            if not m or not f or "error" in m or "error" in f:
                continue
            same = max(abs(m["metrics"][k] - f["metrics"][k])
                       for k in m["metrics"] if isinstance(
                           m["metrics"][k], float))
            print(f"        {N} agents, {horizon:g} s: metrics-only vs "
                  f"response: run {f['run'] / m['run']:.2f}x faster, wall "
                  f"{f['wall'] / m['wall']:.2f}x, peak memory "
                  f"{f['peak_mb'] / m['peak_mb']:.1f}x smaller; metrics "
                  f"differ by {same:.1e}", flush=True)
        full[N] = got[a.horizon, "metrics"]
    if 10000 in full and 100000 in full and "error" not in full[10000] \
            and "error" not in full[100000]:
        print(f"time(10^5) / time(10^4), metrics-only, {a.horizon:g} s: "
              f"wall {full[100000]['wall'] / full[10000]['wall']:.1f}, run "
              f"{full[100000]['run'] / full[10000]['run']:.1f}")


if __name__ == "__main__":
    main()
