"""How long masndo takes to refuse what it cannot run.

Prints the wall time (the tests assert only counts and messages):

- of refusing the interconnect of a ring of N paper followers too large
  for this machine's memory (``Network.closed_loop``, from the sizes
  alone, before any block is built), formerly a bound in
  ``tests/test_fused.py``;
- of refusing the paper scenario with ``[defaults] C = [1e6, 1e6]`` and
  ``tau = 1`` (it blows up) on each engine: the interconnect, the fused
  loop on numpy with scipy's RK45 and compiled, and the sampled loop, with
  the simulated time reached and the right-hand-side evaluations where
  they are counted.

    python benchmarks/bench_refusals.py [--agents 3000]
"""

import argparse
import importlib
import time
import tomllib
import types

import masndo
from masndo.errors import SimulationError
from masndo.io.scenario import parse_scenario, shipped_scenario

sim_module = importlib.import_module("masndo.loop.simulate")


def blow_up_scenario():
    doc = tomllib.loads(shipped_scenario("paper").read_text())
    doc["defaults"]["C"] = [1e6, 1e6]
    doc["defaults"]["tau"] = 1.0
    return parse_scenario(doc, origin="blow_up", base_dir=".")


def refuse_interconnect(N):
    from masndo.studies.bench import bench_ring
    net = bench_ring(N)
    t0 = time.perf_counter()
    try:
        net.closed_loop().close()
        return None, time.perf_counter() - t0
    except MemoryError as exc:
        return str(exc).splitlines()[0], time.perf_counter() - t0


def timed(fn):
    t0 = time.perf_counter()
    try:
        fn()
        return "ran to the end", None, time.perf_counter() - t0
    except SimulationError as exc:
        return str(exc)[:60] + "...", exc.time, time.perf_counter() - t0


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--agents", type=int, default=3000)
    args = ap.parse_args()
    msg, wall = refuse_interconnect(args.agents)
    print(f"interconnect of {args.agents} agents: "
          f"{'built' if msg is None else 'refused'} in {wall:.2f} s"
          + (f" ({msg[:70]}...)" if msg else ""))

    sc = blow_up_scenario()
    from masndo.fast.fused import FusedLoop
    calls = [0]
    real = sim_module._one_pass

    def counting(loop):
        fast = real(loop)

        def update(t, x, u):
            calls[0] += 1
            return fast.update(t, x, u)
        return types.SimpleNamespace(update=update, output=fast.output)

    def interconnect():
        sim_module._one_pass = counting
        try:
            masndo.simulate(sc.network, **sc.simulation)
        finally:
            sim_module._one_pass = real

    numpy_loop = FusedLoop(sc.network, backend="numpy")
    compiled = FusedLoop(sc.network, backend="numba")
    compiled.compiled                       # compile or load first

    def sampled():
        with sc.network.sampled_loop(1e-3) as loop:
            masndo.simulate(loop, horizon=sc.simulation["horizon"], dt=0.01)

    print("paper scenario with C = [1e6, 1e6], tau = 1 (blows up):")
    print(f"{'engine':<28}{'wall (s)':>9}{'t reached (s)':>15}{'evals':>8}"
          f"  message")
    for name, fn, counted in (
            ("interconnect", interconnect, calls),
            ("fused, numpy + solve_ivp",
             lambda: numpy_loop.simulate(**sc.simulation), None),
            ("fused, compiled",
             lambda: compiled.simulate(**sc.simulation), None),
            ("sampled, h = 1 ms", sampled, None)):
        msg, t, wall = timed(fn)
        evals = f"{counted[0]:>8d}" if counted else f"{'':>8}"
        reached = f"{t:>15.6g}" if t is not None else f"{'':>15}"
        print(f"{name:<28}{wall:>9.2f}{reached}{evals}  {msg}")


if __name__ == "__main__":
    main()
