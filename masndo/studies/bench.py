"""The fast-path benchmark (``masndo bench``), measured side by side.

Cases, each run in its own worker process so its peak memory is its own
(``ru_maxrss``):

1. the paper scenario, 20 s, RK45 rtol 1e-6: the plain interconnect
   (python-control's sweeps), the interconnect as masndo runs it (one
   pass per evaluation) and the fused loop on both backends (numpy with
   scipy's `solve_ivp`; compiled, warm: its compilation or cache load
   and its first run timed apart, then the median of `WARM` runs); and
   scipy's RK45 alone on a
   trivial right-hand side making as many evaluations (the solver's own
   cost, the floor for any right-hand side run through `solve_ivp`);
2. rings of N paper followers (every tenth agent pinned, parameters drawn
   20 % around the defaults; output step 0.1 s), fused, for each N:
   ``simulate`` is `FusedLoop.simulate_metrics` (integration with the
   metrics accumulated at the output times, no time series kept),
   ``wall`` adds generating the network and loading the compiled code
   (`benchmarks/bench_large.py` sets it beside the full response);
3. a Monte Carlo of the paper scenario (disturbance amplitudes and phases,
   initial states), all runs as one fused batch (one shared step size)
   and as an ensemble (`masndo.fast.batch.run_monte_carlo`: each run
   alone, with its own steps, on numba's threads), with their ratio.

For each: wall time, right-hand-side evaluations, time per evaluation,
peak memory; then the ratios and the growth exponent of the cost per
evaluation in N.
"""

import concurrent.futures as cf
import resource
import sys
import time

import numpy as np

__all__ = ["run_bench", "bench_ring"]


def _peak_mb():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


#: warm runs of the compiled paper loop, of which the median is reported
WARM = 5


def _case_paper(kind, horizon):
    import masndo
    from masndo.fast.fused import FusedLoop
    import masndo.loop.simulate as sim_module    # `import masndo` is lazy
    sc = masndo.load_scenario("paper")
    settings = {**sc.simulation, "horizon": horizon}
    t0 = time.perf_counter()
    compile_s = None
    if kind in ("fused", "fused_numpy"):
        fused = FusedLoop(sc.network, backend="numba" if kind == "fused"
                          else "numpy")
        first = None
        if fused.compiled is not None:        # generated and compiled (or
            compile_s = fused.compiled.compile_s  # loaded from the cache)
            # warm: the first run also loads the entry points numba
            # compiles on their first call; then the median of WARM runs
            t0 = time.perf_counter()
            fused.simulate(**settings)
            first = time.perf_counter() - t0
            walls = []
            for _ in range(WARM):
                t0 = time.perf_counter()
                res = fused.simulate(**settings)
                walls.append(time.perf_counter() - t0)
            return {"wall": float(np.median(walls)), "first": first,
                    "evals": res.settings["rhs_evaluations"],
                    "peak_mb": _peak_mb(), "compile": compile_s,
                    "tracking": res.metrics["tracking_error_max_after"]}
        res = fused.simulate(**settings)
        n = res.settings["rhs_evaluations"]
    else:
        from masndo import control_adapter
        calls = [0]
        with sc.network.closed_loop() as loop:
            fast = sim_module._one_pass(loop)
            if kind == "plain":                   # python-control's sweeps
                update, output = control_adapter.class_functions(
                    loop.system)
            else:
                update, output = fast.update, fast.output

            def counted(t, x, u):
                calls[0] += 1
                return update(t, x, u)
            # the run evaluates `counted` (simulate's own one-pass
            # evaluator is turned off, as it would replace it)
            keep = sim_module._one_pass
            sim_module._one_pass = lambda lp: None
            try:
                with control_adapter.evaluated_by(loop.system, counted,
                                                  output):
                    res = masndo.simulate(loop, **settings)
            finally:
                sim_module._one_pass = keep
        n = calls[0]
    return {"wall": time.perf_counter() - t0, "evals": n,
            "peak_mb": _peak_mb(), "compile": compile_s,
            "tracking": res.metrics["tracking_error_max_after"]}


def _case_solver_overhead(evals, horizon, n=40):
    """scipy's RK45 on a trivial n-state right-hand side, its step capped
    so it makes about `evals` evaluations: the solver's own cost."""
    from scipy.integrate import solve_ivp
    zero = np.zeros(n)
    steps = max(1, evals // 6)
    t0 = time.perf_counter()
    sol = solve_ivp(lambda t, x: zero, (0.0, horizon), np.ones(n),
                    max_step=horizon / steps, first_step=horizon / steps,
                    t_eval=np.linspace(0.0, horizon, 2001))
    return {"wall": time.perf_counter() - t0, "evals": int(sol.nfev),
            "peak_mb": _peak_mb()}


def bench_ring(N):
    """The benchmarks' ring: N paper followers on a ring, every tenth
    pinned (evenly spaced), parameters drawn 20 % around the defaults with
    seed 0 (`masndo.fast.generators.large_network`)."""
    from masndo.fast.generators import large_network
    return large_network(N, graph="ring", seed=0,
                         pinned_agents=max(1, N // 10), spacing="even")


def _case_ring(N, horizon):
    from masndo.fast.fused import FusedLoop
    t0 = time.perf_counter()
    net = bench_ring(N)
    fused = FusedLoop(net)
    t_build = time.perf_counter() - t0
    fused.compiled                      # generated, compiled or loaded
    # and the metrics' integrator, which numba compiles on its first call
    fused.simulate_metrics(horizon=1e-3, dt=1e-3, t_after=0.0)
    t_compile = time.perf_counter() - t0 - t_build
    t1 = time.perf_counter()
    # the metrics only (`FusedLoop.simulate_metrics`): the run's steps,
    # without the states and outputs at every output time
    res = fused.simulate_metrics(horizon=horizon, dt=0.1,
                                 t_after=min(3.0, horizon / 2))
    t_sim = time.perf_counter() - t1
    return {"wall": time.perf_counter() - t0, "build": t_build,
            "compile": t_compile, "simulate": t_sim,
            "evals": res.settings["rhs_evaluations"],
            "solve": res.settings["elapsed_s"], "peak_mb": _peak_mb(),
            "tracking": res.metrics["tracking_error_max_after"]}


def _case_monte_carlo(runs, horizon, way="batch"):
    """The Monte Carlo as one fused batch (``way="batch"``: `monte_carlo`'s
    networks, `simulate_batch`) or as an ensemble (``"ensemble"``:
    `run_monte_carlo`, each run alone on numba's threads; its compiled
    code loaded before the clock starts)."""
    import masndo
    from masndo.fast.batch import monte_carlo, run_monte_carlo, simulate_batch
    sc = masndo.load_scenario("paper")
    t_after = min(3.0, horizon / 2)
    compile_s = 0.0
    if way == "ensemble":
        t0 = time.perf_counter()
        run_monte_carlo(sc, 2, seed=0, horizon=0.1, t_after=0.05)
        compile_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    if way == "ensemble":
        res = run_monte_carlo(sc, runs, seed=0, horizon=horizon,
                              t_after=t_after)
    else:
        nets, draws = monte_carlo(sc, runs, seed=0)
        res = simulate_batch(nets, horizon=horizon, draws=draws,
                             t_after=t_after)
    track = res.column("tracking_error_max_after")
    return {"wall": time.perf_counter() - t0, "compile": compile_s,
            "evals": res.settings["rhs_evaluations"], "peak_mb": _peak_mb(),
            "threads": res.settings.get("threads"),
            "failed": len(res.failed()),
            "tracking": float(np.nanmax(track)),
            "tracking_median": float(np.nanmedian(track))}


def _run(fn, *args):
    """The case in a fresh process; a case that blows up or fails is
    reported (``{"error": message}``), not raised."""
    from masndo.errors import MasndoError
    with cf.ProcessPoolExecutor(max_workers=1) as pool:
        try:
            return pool.submit(fn, *args).result()
        except (MasndoError, MemoryError) as exc:
            return {"error": str(exc).splitlines()[0]}


def run_bench(sizes=(10, 100, 1000, 10000), mc_runs=1000, horizon=20.0,
              out=sys.stdout):
    """Run the cases one after another (each in a fresh process) and print
    the table; returns the measurements as a dict."""
    def say(msg):
        print(msg, file=out, flush=True)

    results = {"paper": {}, "rings": {}, "monte_carlo": None}
    say(f"paper scenario, {horizon:g} s, RK45 rtol 1e-6")
    say(f"{'engine':<38}{'wall (s)':>9}{'evals':>8}{'us/eval':>9}"
        f"{'peak MB':>9}")
    for kind, label in (("plain", "interconnect, python-control sweeps"),
                        ("one_pass", "interconnect, one pass"),
                        ("fused_numpy", "fused, numpy + scipy solve_ivp"),
                        ("fused", "fused, compiled (numba)")):
        r = _run(_case_paper, kind, horizon)
        results["paper"][kind] = r
        say(f"{label:<38}{r['wall']:>9.3f}{r['evals']:>8d}"
            f"{1e6 * r['wall'] / r['evals']:>9.1f}{r['peak_mb']:>9.0f}")
    say(f"  (compiled: the median of {WARM} warm runs; code generation "
        f"and numba compilation or cache load before them, "
        f"{results['paper']['fused']['compile']:.2f} s, and the first run, "
        f"{results['paper']['fused']['first']:.3f} s, not in its wall "
        f"time)")
    p = results["paper"]
    r = _run(_case_solver_overhead, p["fused"]["evals"], horizon)
    results["solver_overhead"] = r
    say(f"{'scipy RK45 alone (trivial rhs)':<38}{r['wall']:>9.3f}"
        f"{r['evals']:>8d}{1e6 * r['wall'] / r['evals']:>9.1f}"
        f"{r['peak_mb']:>9.0f}")
    say(f"fused (compiled) vs plain interconnect: "
        f"{p['plain']['wall'] / p['fused']['wall']:.0f}x faster; numpy "
        f"backend vs plain: "
        f"{p['plain']['wall'] / p['fused_numpy']['wall']:.1f}x")
    say(f"\nrings of N paper followers, fused, {horizon:g} s (output step "
        f"0.1 s)")
    say(f"{'N':>7}{'simulate (s)':>13}{'wall (s)':>10}{'evals':>8}"
        f"{'ms/eval':>9}{'peak MB':>9}")
    for N in sizes:
        r = _run(_case_ring, N, horizon)
        if "error" in r:
            say(f"{N:>7d}  {r['error']}")
            continue
        results["rings"][N] = r
        say(f"{N:>7d}{r['simulate']:>13.2f}{r['wall']:>10.2f}"
            f"{r['evals']:>8d}{1e3 * r['solve'] / r['evals']:>9.3f}"
            f"{r['peak_mb']:>9.0f}")
    rings = results["rings"]
    if len(rings) >= 2:
        N = np.array(sorted(rings), float)
        per = np.array([rings[n]["solve"] / rings[n]["evals"]
                        for n in sorted(rings)])
        slope = float(np.polyfit(np.log(N), np.log(per), 1)[0])
        results["growth_exponent"] = slope
        say(f"growth exponent of the cost per evaluation in N: {slope:.2f}")
        for small, big in ((1000, 10000), (10000, 100000)):
            if small in rings and big in rings:
                say(f"time({big:,}) / time({small:,}): simulate "
                    f"{rings[big]['simulate'] / rings[small]['simulate']:.1f}"
                    f", wall {rings[big]['wall'] / rings[small]['wall']:.1f}")
    if mc_runs:
        r = _run(_case_monte_carlo, mc_runs, horizon, "batch")
        e = _run(_case_monte_carlo, mc_runs, horizon, "ensemble")
        results["monte_carlo"] = r
        results["monte_carlo_ensemble"] = e
        say(f"\nMonte Carlo of the paper scenario, {mc_runs} runs, "
            f"{horizon:g} s")
        for label, x in ((f"{mc_runs} runs as one fused batch", r),
                         (f"{mc_runs} runs as an ensemble", e)):
            if "error" in x:
                say(f"{label}: {x['error']}")
                continue
            extra = f", {x['threads']} threads, {x['failed']} failed" if \
                x["threads"] else ""
            say(f"{label}: {x['wall']:.1f} s, {x['evals']} evaluations, "
                f"peak {x['peak_mb']:.0f} MB{extra}; tracking error median "
                f"{x['tracking_median']:.4g}, worst {x['tracking']:.4g}")
        if "error" not in r and "error" not in e:
            say(f"ensemble vs fused batch: {r['wall'] / e['wall']:.1f}x "
                f"faster (each run with its own steps; the ensemble's code "
                f"loaded in {e['compile']:.2f} s, not in its wall time)")
    return results


def run_stamp():
    """``{"date": ..., "machine": ...}`` of a recorded run: now (UTC, to
    the minute) and this machine's processor count, platform and Python,
    as every record of measured figures says where it was taken."""
    import datetime
    import os
    import platform
    return {"date": datetime.datetime.now(datetime.timezone.utc)
            .strftime("%Y-%m-%d %H:%M UTC"),
            "machine": {"cpus": os.cpu_count(),
                        "platform": platform.platform(terse=True),
                        "python": platform.python_version()}}


def record(results, path, sizes, runs, horizon):
    """Write `run_bench`'s `results` to the JSON file `path`, whole, with
    the command that reproduces them and its settings, the date and the
    machine (its processor count and platform): the documentation's
    measured figures (``docs/measured/bench.json``) are such a file."""
    import json
    import os
    from masndo.outputs import atomic_file
    command = (f"masndo bench --sizes {','.join(str(n) for n in sizes)} "
               f"--runs {runs} --horizon {horizon:g}")
    data = {"command": command,
            "settings": {"sizes": list(sizes), "runs": runs,
                         "horizon": horizon},
            **run_stamp(),
            "results": results}
    folder = os.path.dirname(os.path.abspath(path))
    os.makedirs(folder, exist_ok=True)        # `check_writable` allowed it
    with atomic_file(path) as fh:
        json.dump(data, fh, indent=1, sort_keys=True, default=float)
        fh.write("\n")
