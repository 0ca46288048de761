"""The paper Monte Carlo: the ensemble against today's fused batch and
against single compiled runs, side by side in one process.

    python benchmarks/bench_ensemble.py [--runs 1000] [--singles 1000]
                                        [--no-batch] [--threads K]

Three ways to run the same `runs` draws of the paper scenario
(`masndo.fast.batch.monte_carlo`, seed 0) over the scenario's simulation
(20 s, rtol 1e-6):

- ensemble: `masndo.fast.batch.run_monte_carlo`, each run alone with its
  own step size on numba's threads (`masndo.fast.compiled.ensemble`);
  the time split into drawing, the runs' arguments and initial states,
  the integration (with the metrics reduced in it) and the metrics'
  tail;
- fused batch: `monte_carlo` (the networks) and `simulate_batch` (one
  fused system of runs x 4 agents, one shared step size at tolerance /
  sqrt(runs)), as before the ensemble;
- single runs: ``FusedLoop(network).simulate`` of each network one after
  another (`--singles` of them; the total is scaled to `runs` when fewer).

The ratios are printed, and each single run's metrics are compared with
its ensemble run's (they must agree to 1e-12).  The compiled code is
built (or loaded) before the clocks start.
"""

import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))


def main(argv=None):
    import masndo
    from masndo.fast.batch import (monte_carlo, run_monte_carlo,
                                   simulate_batch)
    from masndo.fast.fused import FusedLoop
    from masndo.loop.metrics import METRIC_KEYS
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=1000)
    ap.add_argument("--singles", type=int, default=None,
                    help="single runs to time (default: --runs)")
    ap.add_argument("--no-batch", action="store_true",
                    help="skip today's fused batch")
    ap.add_argument("--threads", type=int, default=None)
    a = ap.parse_args(argv)
    runs = a.runs
    singles = runs if a.singles is None else min(a.singles, runs)
    sc = masndo.load_scenario("paper")
    sim = dict(sc.simulation)
    print(f"paper Monte Carlo, {runs} runs, {sim['horizon']:g} s, rtol "
          f"{sim['rtol']:g}, {os.cpu_count()} cores "
          f"(load average {os.getloadavg()[0]:.2f})")
    t0 = time.perf_counter()
    run_monte_carlo(sc, 2, seed=0, **{**sim, "horizon": 0.1,
                                      "t_after": 0.05})
    print(f"compile or load the ensemble's code: "
          f"{time.perf_counter() - t0:.2f} s (not timed below)")

    t0 = time.perf_counter()
    ens = run_monte_carlo(sc, runs, seed=0, threads=a.threads, **sim)
    wall_e = time.perf_counter() - t0
    tm = ens.settings["timing"]
    print(f"\n{'way':<40}{'wall (s)':>10}{'evals':>12}{'ratio':>8}")
    print(f"{'ensemble (' + str(ens.settings['threads']) + ' threads)':<40}"
          f"{wall_e:>10.2f}{ens.settings['rhs_evaluations']:>12d}"
          f"{1.0:>8.2f}")
    print(f"  draw {tm['draw_s']:.3f} s, initial states "
          f"{tm.get('initial_states_s', 0):.3f} s, arguments "
          f"{tm.get('arguments_s', 0):.3f} s, run 0 checked against its "
          f"network {tm.get('check_s', 0):.3f} s (all preparation "
          f"{tm['prepare_s']:.3f} s), integration with the metrics "
          f"{tm['integrate_s']:.3f} s, metrics' tail {tm['metrics_s']:.3f}"
          f" s; {len(ens.failed())} failed; derived from "
          f"{ens.settings['derived_from']}")

    if not a.no_batch:
        t0 = time.perf_counter()
        nets, draws = monte_carlo(sc, runs, seed=0)
        t_nets = time.perf_counter() - t0
        batch = simulate_batch(nets, draws=draws, **sim)
        wall_b = time.perf_counter() - t0
        print(f"{'fused batch (monte_carlo + simulate_batch)':<40}"
              f"{wall_b:>10.2f}{batch.settings['rhs_evaluations']:>12d}"
              f"{wall_b / wall_e:>8.2f}")
        print(f"  networks {t_nets:.2f} s, batch {wall_b - t_nets:.2f} s "
              f"(solver tolerance rtol {batch.settings['solver_rtol']:.3g})")

    nets, _ = monte_carlo(sc, singles, seed=0)
    t0 = time.perf_counter()
    worst, evals = 0.0, 0
    for r, net in enumerate(nets):
        res = FusedLoop(net).simulate(**sim)
        evals += res.settings["rhs_evaluations"]
        for k in METRIC_KEYS:
            v, w = res.metrics[k], ens.metrics[r][k]
            if v is None or w is None:
                worst = max(worst, 0.0 if v == w else np.inf)
            else:
                worst = max(worst, abs(v - w) / max(abs(v), 1e-300))
    wall_s = (time.perf_counter() - t0) * runs / singles
    scaled = "" if singles == runs else f" ({singles} timed, scaled)"
    print(f"{'single compiled runs' + scaled:<40}{wall_s:>10.2f}"
          f"{evals * runs // singles:>12d}{wall_s / wall_e:>8.2f}")
    print(f"\nensemble vs single runs: worst relative difference of a "
          f"metric {worst:.2e} over {singles} runs (must be <= 1e-12)")
    track = ens.column("tracking_error_max_after")
    print(f"tracking error: median {np.nanmedian(track):.4g}, worst "
          f"{np.nanmax(track):.4g}")


if __name__ == "__main__":
    main()
