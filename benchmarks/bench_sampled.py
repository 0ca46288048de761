"""Cost of the sampled loop: one pass per sample against python-control's
sweeps, side by side, and with Co-Simulation FMU plants.

Runs the paper scenario's sampled loop (h = 1 ms) three ways in this one
process, all over the same horizon:

1. `masndo.simulate` as shipped: each sample evaluates every block once in
   feedthrough order (`masndo.loop.onepass.OnePass`);
2. the same loop stepped with python-control's own ``system.output`` and
   ``system.dynamics`` (Jacobi sweeps until the signals settle, twice per
   sample);
3. as 1, with all four plants the exported FMU in Co-Simulation.

It prints each wall time, the time per sample, the ratios, and the largest
difference in y between 1 and 2 (which must be 0: same functions, same
inputs).

    python benchmarks/bench_sampled.py [--horizon 2] [--h 0.001]
"""

import argparse
import tempfile
import time

import numpy as np

import masndo
from masndo.fmu import export_fmu
from masndo.loop.sampled import CoSimulationPlant
import masndo.loop.simulate as simulate_module


def run(network, h, horizon, one_pass=True):
    keep = simulate_module._one_pass
    if not one_pass:                      # benchmark-only switch
        simulate_module._one_pass = lambda loop: None
    try:
        with network.sampled_loop(h) as loop:
            t0 = time.perf_counter()
            res = masndo.simulate(loop, horizon=horizon, dt=0.01,
                                  t_after=horizon / 2)
            return time.perf_counter() - t0, res
    finally:
        simulate_module._one_pass = keep


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--horizon", type=float, default=2.0)
    ap.add_argument("--h", type=float, default=0.001)
    args = ap.parse_args(argv)
    net = masndo.load_scenario("paper").network
    samples = int(round(args.horizon / args.h))
    with tempfile.TemporaryDirectory() as tmp:
        fmu = export_fmu("paper", f"{tmp}/paper.fmu", cs_step=args.h)
        cs = net.with_plants({a: CoSimulationPlant(fmu) for a in net.names})
        t_fast, r_fast = run(net, args.h, args.horizon)
        t_slow, r_slow = run(net, args.h, args.horizon, one_pass=False)
        t_cs, r_cs = run(cs, args.h, args.horizon)
    dy = np.max(np.abs(r_fast.response.outputs - r_slow.response.outputs))
    print(f"paper scenario, sampled at h = {args.h:g} s, "
          f"{args.horizon:g} s = {samples} samples")
    print(f"{'run':<34}{'wall (s)':>10}{'ms/sample':>11}")
    for name, t in (("one pass (masndo.simulate)", t_fast),
                    ("python-control sweeps", t_slow),
                    ("one pass, 4 Co-Simulation FMUs", t_cs)):
        print(f"{name:<34}{t:>10.2f}{1e3 * t / samples:>11.3f}")
    print(f"python-control sweeps / one pass: {t_slow / t_fast:.2f}x")
    print(f"Co-Simulation FMU plants / native: {t_cs / t_fast:.2f}x")
    print(f"max |output difference| one pass vs sweeps: {dy:.3g}")


if __name__ == "__main__":
    main()
