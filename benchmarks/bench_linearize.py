"""Linearisation along a trajectory: the fused loop's generated Jacobian,
the block-assembled one and python-control's `linearize` in a loop, side
by side on the same trajectory.

The paper's closed loop (40 states), simulated for 20 s through the
interconnect, linearised at 200 times:

- `linearize_along(FusedLoop(network), result)`: the fused path's exact
  Jacobian, generated from the groups' programs
  (`masndo.fast.compiled.jacobian`), every point in one compiled call
  (goal of issue 17: <= 0.1 s, equal to the block-assembled one to
  1e-10);
- `linearize_along(loop, result)`: exact Jacobians of the blocks,
  assembled through the interconnection at each point;
- `control.linearize` (forward differences of the whole interconnect,
  absolute step 1e-6) at the same operating points (``--skip-control``
  leaves it out).

Prints the times, the ratios and how far apart the matrices are.  The
fused path's first call (its kernels loaded or compiled) is reported on
its own line; the timed call is the next.

    python benchmarks/bench_linearize.py [--points 200] [--horizon 20]
        [--skip-control]
"""

import argparse
import time

import numpy as np
import control as ct

import masndo
from masndo.analysis.linearize import linearize_along
from masndo.fast.fused import FusedLoop


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=200)
    ap.add_argument("--horizon", type=float, default=20.0)
    ap.add_argument("--skip-control", action="store_true",
                    help="leave out python-control's linearize")
    args = ap.parse_args(argv)
    sc = masndo.load_scenario("paper")
    times = np.linspace(0.0, args.horizon, args.points)
    with sc.network.closed_loop() as loop:
        res = masndo.simulate(loop, horizon=args.horizon, dt=0.01)
        t0 = time.perf_counter()
        lin = linearize_along(loop, res, timepts=times)
        t_block = time.perf_counter() - t0
        fused = FusedLoop(sc.network)
        t0 = time.perf_counter()
        linearize_along(fused, res, timepts=times[:2])
        t_first = time.perf_counter() - t0
        t0 = time.perf_counter()
        lin_f = linearize_along(fused, res, timepts=times)
        t_fused = time.perf_counter() - t0
        sysm = loop.system
        t_pc = None
        if not args.skip_control:
            t0 = time.perf_counter()
            A_pc = [ct.linearize(sysm, lin.states[k], lin.inputs[k],
                                 t=times[k]).A for k in range(len(times))]
            t_pc = time.perf_counter() - t0
    n = sysm.nstates
    print(f"paper closed loop ({n} states), {len(times)} times along "
          f"{args.horizon:g} s")
    print(f"{'method':<50}{'time (s)':>10}{'ms/point':>10}")
    rows = [("fused generated Jacobian (linearize_along)", t_fused),
            ("block-assembled exact Jacobians (linearize_along)", t_block)]
    if t_pc is not None:
        rows.append(("python-control linearize in a loop", t_pc))
    for name, t in rows:
        print(f"{name:<50}{t:>10.3f}{1e3 * t / len(times):>10.3f}")
    print(f"fused first call (kernels loaded, 2 points): {t_first:.2f} s")
    print(f"speed-up fused / block-assembled: {t_block / t_fused:.1f}x")
    if t_pc is not None:
        print(f"speed-up block-assembled / python-control: "
              f"{t_pc / t_block:.1f}x")
    worst = 0.0
    for name in "ABCD":
        a, b = getattr(lin_f, name), getattr(lin, name)
        worst = max(worst, float(np.max(np.abs(a - b))) /
                    max(1.0, float(np.max(np.abs(b)))))
    print(f"max |fused - block-assembled| / max(1, |block|) over A, B, C, "
          f"D: {worst:.2e} (goal 1e-10)")
    if t_pc is not None:
        err = max(np.max(np.abs(lin.A[k] - A_pc[k])) / np.max(np.abs(
            lin.A[k])) for k in range(len(times)))
        print(f"max |A_masndo - A_control| / max |A|: {err:.2e} "
              f"(python-control's forward difference)")
    print(f"blocks: {sorted(set(lin.methods.values()))}")


if __name__ == "__main__":
    main()
