"""The fused path against the interconnect, side by side, and its growth
in the number of agents.

1. The paper scenario, 20 s at rtol 1e-6 (RK45), three ways in this one
   process: the plain interconnect (python-control's own sweeps), the
   interconnect as masndo runs it (one pass per evaluation), and the fused
   vectorised loop (`masndo.fused.FusedLoop`).  Prints wall times, ratios,
   right-hand-side evaluations and the time per evaluation.
2. Rings of N paper followers (every tenth pinned), fused, over the same
   horizon: time, evaluations, time per evaluation, and the growth
   exponent of the cost per evaluation fitted over the N run.

    python benchmarks/bench_fused.py [--horizon 20] [--sizes 10,100,1000]
"""

import argparse
import sys
import time

import numpy as np

import masndo
from masndo.blocks import LinearGain, Sinusoid, SumOfSinusoids
from masndo.fused import FusedLoop

simulate_module = sys.modules["masndo.simulate"]


def ring(N, seed=0):
    A = np.zeros((N, N))
    for i in range(N):
        A[i, (i + 1) % N] = A[(i + 1) % N, i] = 1.0
    leader = [SumOfSinusoids([Sinusoid(1.0, 0.5)]),
              SumOfSinusoids([Sinusoid.cos(1.0, 0.5)])]
    rng = np.random.default_rng(seed)
    dist = [[SumOfSinusoids([Sinusoid(0.3, 0.5)])] * 2,
            [SumOfSinusoids([Sinusoid.cos(0.2, 0.3)])] * 2]
    agents = [masndo.Agent("paper", x0=rng.uniform(-0.3, 0.3, 4),
                           C=[100.0, 10.0], tau=0.02,
                           ndo=[LinearGain(1.0, m=2)] * 2, disturbance=dist)
              for _ in range(N)]
    pin = np.zeros(N)
    pin[::10] = 1.0
    return masndo.Network(A, agents, leader, pinning=pin)


def interconnect(network, settings, one_pass):
    keep = simulate_module._one_pass
    if not one_pass:                       # benchmark-only switch
        simulate_module._one_pass = lambda loop: None
    try:
        with network.closed_loop() as loop:
            calls = [0]
            fast = simulate_module._one_pass(loop)
            t0 = time.perf_counter()
            if fast is not None:
                orig = fast.update

                def counted(t, x, u):
                    calls[0] += 1
                    return orig(t, x, u)
                fast.update = counted
                simulate_module._one_pass = lambda lp: fast
            else:
                orig = loop.system._rhs

                def counted(t, x, u):
                    calls[0] += 1
                    return orig(t, x, u)
                loop.system._rhs = counted
            res = masndo.simulate(loop, **settings)
            return time.perf_counter() - t0, calls[0], res
    finally:
        simulate_module._one_pass = keep


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--horizon", type=float, default=20.0)
    ap.add_argument("--sizes", default="10,100,1000")
    args = ap.parse_args(argv)
    sc = masndo.load_scenario("paper")
    settings = {**sc.simulation, "horizon": args.horizon}
    t_plain, n_plain, r_plain = interconnect(sc.network, settings, False)
    t_one, n_one, r_one = interconnect(sc.network, settings, True)
    t0 = time.perf_counter()
    r_fused = FusedLoop(sc.network).simulate(**settings)
    t_fused = time.perf_counter() - t0
    n_fused = r_fused.settings["rhs_evaluations"]
    dy = np.max(np.abs(r_fused.response.outputs - r_plain.response.outputs))
    print(f"paper scenario, {args.horizon:g} s, RK45 rtol 1e-6")
    print(f"{'engine':<34}{'wall (s)':>10}{'evals':>8}{'us/eval':>10}")
    for name, t, n in (("interconnect, python-control sweeps", t_plain,
                        n_plain),
                       ("interconnect, one pass", t_one, n_one),
                       ("fused (vectorised numpy)", t_fused, n_fused)):
        print(f"{name:<34}{t:>10.3f}{n:>8d}{1e6 * t / n:>10.1f}")
    print(f"fused vs plain interconnect: {t_plain / t_fused:.1f}x; vs one "
          f"pass: {t_one / t_fused:.1f}x; max |dy| fused - plain: {dy:.2g}")
    sizes = [int(v) for v in args.sizes.split(",")]
    rows = []
    print(f"\nrings of N paper followers, fused, {args.horizon:g} s")
    print(f"{'N':>7}{'wall (s)':>10}{'evals':>8}{'ms/eval':>10}")
    for N in sizes:
        net = ring(N)
        t0 = time.perf_counter()
        res = FusedLoop(net).simulate(horizon=args.horizon, dt=0.1,
                                      t_after=min(3.0, args.horizon / 2))
        t = time.perf_counter() - t0
        n = res.settings["rhs_evaluations"]
        rows.append((N, t, n))
        print(f"{N:>7d}{t:>10.2f}{n:>8d}{1e3 * t / n:>10.3f}")
    if len(rows) >= 2:
        N = np.array([r[0] for r in rows], float)
        per = np.array([r[1] / r[2] for r in rows])
        slope = np.polyfit(np.log(N), np.log(per), 1)[0]
        print(f"growth exponent of the cost per evaluation in N: "
              f"{slope:.2f}")


if __name__ == "__main__":
    main()
