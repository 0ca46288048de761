"""Linearisation along a trajectory: masndo against python-control's
`linearize` called in a loop, side by side.

The paper's closed loop (40 states), simulated for 20 s, linearised at 200
times: `masndo.analysis.linearize.linearize_along` (exact Jacobians from the blocks,
assembled through the interconnection) against `control.linearize` (forward
differences of the whole interconnect, absolute step 1e-6) at the same
operating points.  Prints both times, their ratio (goal: masndo at least
20x faster and at most 2 s) and how far apart the two A matrices are.

    python benchmarks/bench_linearize.py [--points 200] [--horizon 20]
"""

import argparse
import time

import numpy as np
import control as ct

import masndo
from masndo.analysis.linearize import linearize_along


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=200)
    ap.add_argument("--horizon", type=float, default=20.0)
    args = ap.parse_args(argv)
    sc = masndo.load_scenario("paper")
    with sc.network.closed_loop() as loop:
        res = masndo.simulate(loop, horizon=args.horizon, dt=0.01)
        times = np.linspace(0.0, args.horizon, args.points)
        t0 = time.perf_counter()
        lin = linearize_along(loop, res, timepts=times)
        t_masndo = time.perf_counter() - t0
        sysm = loop.system
        t0 = time.perf_counter()
        A_pc = [ct.linearize(sysm, lin.states[k], lin.inputs[k],
                             t=times[k]).A for k in range(len(times))]
        t_pc = time.perf_counter() - t0
    err = max(np.max(np.abs(lin.A[k] - A_pc[k])) / np.max(np.abs(lin.A[k]))
              for k in range(len(times)))
    n = sysm.nstates
    print(f"paper closed loop ({n} states), {len(times)} times along "
          f"{args.horizon:g} s")
    print(f"{'method':<46}{'time (s)':>10}{'ms/point':>10}")
    print(f"{'masndo linearize_along (exact, assembled)':<46}"
          f"{t_masndo:>10.2f}{1e3 * t_masndo / len(times):>10.2f}")
    print(f"{'python-control linearize in a loop':<46}"
          f"{t_pc:>10.2f}{1e3 * t_pc / len(times):>10.2f}")
    print(f"speed-up: {t_pc / t_masndo:.1f}x")
    print(f"max |A_masndo - A_control| / max |A|: {err:.2e} (python-control's"
          f" forward difference)")
    print(f"blocks: {sorted(set(lin.methods.values()))}")


if __name__ == "__main__":
    main()
