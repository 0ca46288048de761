"""Cost of the interconnect path on the paper's scenario, solver by solver.

Prints, for each solve_ivp method, the wall time of a 20 s run at the
scenario's tolerances, the number of right-hand-side evaluations, the time
per evaluation, the tracking error reached, and each method's time as a ratio
to RK45's measured in the same run (this machine is shared: compare ratios).

    python benchmarks/bench_interconnect.py [--horizon 20] [--methods RK45,LSODA]
"""

import argparse
import importlib
import time
import types

import numpy as np

import masndo
from masndo.loop.onepass import OnePass

sim_module = importlib.import_module("masndo.loop.simulate")


def run(method, horizon):
    sc = masndo.load_scenario("paper")
    loop = sc.network.closed_loop()
    fast = OnePass(loop.system)          # what simulate evaluates
    calls = [0]

    def counting_update(t, x, u):
        calls[0] += 1
        return fast.update(t, x, u)

    counting = types.SimpleNamespace(update=counting_update,
                                     output=fast.output)
    keep = sim_module._one_pass          # benchmark-only instrumentation
    sim_module._one_pass = lambda lp: counting
    try:
        settings = dict(sc.simulation, horizon=horizon, method=method)
        t0 = time.perf_counter()
        res = masndo.simulate(loop, **settings)
        wall = time.perf_counter() - t0
    finally:
        sim_module._one_pass = keep
    t1 = time.perf_counter()
    x0 = loop.initial_state()
    for _ in range(200):
        fast.update(0.0, x0, np.zeros(loop.system.ninputs))
    per_rhs = (time.perf_counter() - t1) / 200
    return wall, calls[0], per_rhs, res.metrics["tracking_error_max_after"]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--horizon", type=float, default=20.0)
    ap.add_argument("--methods", default="RK45,LSODA,DOP853")
    args = ap.parse_args()
    rows = [(m, *run(m, args.horizon)) for m in args.methods.split(",")]
    base = rows[0][1]
    print(f"paper scenario, corrected protocol with NDO, horizon "
          f"{args.horizon:g} s, rtol 1e-6, atol 1e-8")
    print(f"{'method':8s} {'wall s':>8s} {'nfev':>7s} {'ms/rhs':>7s} "
          f"{'e_max':>9s} {'x ' + rows[0][0]:>9s}")
    for m, wall, nfev, per, err in rows:
        print(f"{m:8s} {wall:8.2f} {nfev:7d} {per * 1e3:7.2f} {err:9.2e} "
              f"{wall / base:9.2f}")


if __name__ == "__main__":
    main()
