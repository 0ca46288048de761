"""Cost of the sampled loop: compiled against the blocks, side by side.

    python benchmarks/bench_sampled.py [--horizon 20] [--block-horizon 2]
                                       [--h 0.001] [--substeps 1] [--more]
                                       [--communication delay=2,loss=0.1]

Runs the paper scenario's sampled loop (h = 1 ms) in this one process:

1. compiled (``loop.engine = "fused"``, then `masndo.simulate(loop)`:
   `masndo.fast.compiled.sampled`) over `--horizon` (20 s), the kernels
   built (or loaded from the cache) before the clock starts, and the
   build's time printed apart;
2. the block path (``loop.engine = "interconnect"``: each sample
   evaluates every python-control block once, `masndo.loop.onepass`) over
   `--block-horizon` (2 s by default: 20 s takes about a minute), its time
   scaled to `--horizon` by the ratio of the samples (the cost per sample
   is constant: the same blocks at every sample);
3. with `--more`: python-control's own sweeps (``system.output`` and
   ``system.dynamics``) and four Co-Simulation FMU plants, over
   `--block-horizon`, as the block path.

`--communication` gives the messages' delays, losses, noise and trigger
(`masndo.Communication` keywords, e.g. ``delay=2,loss=0.1,trigger=0.01``)
for every run.

It prints the wall times, the time per sample, the ratio compiled / blocks
and the largest difference between the two paths' outputs and states over
`--block-horizon` (relative to each signal's largest magnitude, at least
1; it must be below 1e-12).
"""

import argparse
import os
import sys
import tempfile
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))


def _run(network, h, horizon, substeps, engine, one_pass=True, comm=None):
    import masndo
    import masndo.loop.simulate as simulate_module
    keep = simulate_module._one_pass
    if not one_pass:                      # benchmark-only switch
        simulate_module._one_pass = lambda loop: None
    try:
        with network.sampled_loop(h, substeps, communication=comm) as loop:
            settings = dict(horizon=horizon, dt=0.01, t_after=horizon / 2)
            t0 = time.perf_counter()
            if engine == "fused":         # the kernels, before the clock
                from masndo.loop.sampled import sampled_engine
                sampled_engine(loop, "fused")
                t0 = time.perf_counter()
            loop.engine = engine
            res = masndo.simulate(loop, **settings)
            return time.perf_counter() - t0, res
    finally:
        simulate_module._one_pass = keep


def _diff(a, b):
    """The largest difference, relative to each signal's largest
    magnitude (at least 1)."""
    scale = np.maximum(1.0, np.abs(b).max(axis=1, keepdims=True))
    return float(np.max(np.abs(a - b) / scale))


def main(argv=None):
    import masndo
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--horizon", type=float, default=20.0)
    ap.add_argument("--block-horizon", type=float, default=2.0)
    ap.add_argument("--h", type=float, default=0.001)
    ap.add_argument("--substeps", type=int, default=1)
    ap.add_argument("--more", action="store_true",
                    help="also python-control's sweeps and CS FMU plants")
    ap.add_argument("--communication", default=None,
                    help="Communication keywords, e.g. delay=2,loss=0.1")
    a = ap.parse_args(argv)
    comm = None
    if a.communication:
        kw = dict(item.split("=") for item in a.communication.split(","))
        comm = masndo.Communication(**{
            k: (int(v) if k in ("delay", "seed") else float(v))
            for k, v in kw.items()})
    net = masndo.load_scenario("paper").network
    samples = int(round(a.horizon / a.h))
    bsamples = int(round(a.block_horizon / a.h))
    print(f"paper scenario sampled at h = {a.h:g} s, substeps "
          f"{a.substeps}, {os.cpu_count()} cores (load average "
          f"{os.getloadavg()[0]:.2f})" +
          (f", {comm}" if comm is not None else ""))
    from masndo.fast.compiled.sampled import CompiledSampledLoop
    t0 = time.perf_counter()
    CompiledSampledLoop(net, a.h, a.substeps, comm)
    print(f"compiled build (code, import, numba compile or cache load): "
          f"{time.perf_counter() - t0:.2f} s")
    t_fast, _ = _run(net, a.h, a.horizon, a.substeps, "fused", comm=comm)
    t_fshort, r_fshort = _run(net, a.h, a.block_horizon, a.substeps,
                              "fused", comm=comm)
    t_blocks, r_blocks = _run(net, a.h, a.block_horizon, a.substeps,
                              "interconnect", comm=comm)
    scale = samples / bsamples
    rows = [(f"compiled, {a.horizon:g} s", t_fast, samples),
            (f"blocks, {a.block_horizon:g} s", t_blocks, bsamples),
            (f"blocks scaled to {a.horizon:g} s", t_blocks * scale,
             samples)]
    if a.more:
        from masndo.fmu import export_fmu
        from masndo.loop.sampled import CoSimulationPlant
        t_sweeps, _ = _run(net, a.h, a.block_horizon, a.substeps,
                           "interconnect", one_pass=False, comm=comm)
        rows.append((f"python-control sweeps, {a.block_horizon:g} s",
                     t_sweeps, bsamples))
        with tempfile.TemporaryDirectory() as tmp:
            fmu = export_fmu("paper", f"{tmp}/paper.fmu",
                             cs_step=a.h / a.substeps)
            cs = net.with_plants({n: CoSimulationPlant(fmu)
                                  for n in net.names})
            t_cs, _ = _run(cs, a.h, a.block_horizon, a.substeps,
                           "interconnect", comm=comm)
        rows.append((f"blocks, 4 CS FMU plants, {a.block_horizon:g} s",
                     t_cs, bsamples))
    print(f"{'run':<40}{'wall (s)':>10}{'us/sample':>11}")
    for name, t, n in rows:
        print(f"{name:<40}{t:>10.3f}{1e6 * t / n:>11.1f}")
    print(f"blocks / compiled (per sample): "
          f"{(t_blocks / bsamples) / (t_fast / samples):.0f}x")
    dy = _diff(r_fshort.response.outputs, r_blocks.response.outputs)
    dx = _diff(r_fshort.response.states, r_blocks.response.states)
    print(f"compiled vs blocks over {a.block_horizon:g} s: max relative "
          f"difference outputs {dy:.2g}, states {dx:.2g}")


if __name__ == "__main__":
    main()
