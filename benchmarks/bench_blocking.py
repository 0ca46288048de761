"""One Dormand-Prince step, streamed or blocked in time, at two ring sizes.

Why the compiled integrator streams: the question this answers is whether
time(10^5) / time(10^4) (tracker issue 17 asks <= 11) grows because the
step streams its stages from memory at 10^5 agents, and whether blocking
the step in time (a wavefront) brings it back.

Both ways compute one step's six new stages and its error norm on the
benchmarks' ring (`masndo.studies.bench.bench_ring`) with the generated
per-agent code of `masndo.fast.compiled.codegen` (`_phase1`, `_phase2`)
and `masndo.fast.compiled.dopri`'s per-element stage and error sums, in
one thread:

* ``stream``: stage after stage over all agents, as `dopri.dopri5` does
  (stage sums, messages, derivatives);
* ``wave``: the agents in blocks of ``--block``; at sweep position p,
  stage s sums and sends for block p - 2 (s - 1) and evaluates block
  p - 2 (s - 1) - 1, the error reads block p - 12.  A block's stage data
  are used while they are in the cache; it needs every agent's
  neighbours within one block, so the ring's agents are reordered
  (0, 1, N-1, 2, N-2, ...: neighbours at most two positions apart).

Both run on the same reordered arguments and random states; their stages
are compared bit for bit and their error sums to rounding.  The sizes'
rounds are interleaved (this machine drifts); the minimum of each is
printed, and the ratios between sizes.

    python benchmarks/bench_blocking.py [--agents 10000,100000] [--block 256] [--rounds 5]
"""

import argparse
import importlib.util
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def module_text(prog):
    """The two ways' step functions for one group's program."""
    from masndo.fast.compiled.codegen import _COMMON, _phase1, _phase2, \
        _unpack
    S = prog.nstates
    src = ["import math", "import numba as nb",
           "from masndo.fast.compiled.dopri import _C, _error_at, "
           "_stage_at", "",
           '@nb.njit(_nrt=False, error_model="numpy")',
           "def send(X, msg, deg, h, lead, g0, J0, J1):"]
    src += _unpack(0, "    ")
    src += ["    for j in range(J0, J1):"] + _phase1(prog, 0, " " * 8, False)
    src += ["", '@nb.njit(_nrt=False, error_model="numpy")',
            "def evaluate(t, X, out, Y, want_y, msg, indptr, indices, data, "
            "deg, h, lead, g0, J0, J1):"]
    src += _unpack(0, "    ")
    src += ["    for j in range(J0, J1):"] + _phase2(prog, 0, " " * 8, False)
    head = [f"    {_COMMON}, g0, = args", "    n = y.size",
            "    N = deg.size"]

    def stage(s, J0, J1, pad):
        """Stage s's sums and messages for agents J0:J1."""
        return [f"{pad}for e in range({J0} * {S}, {J1} * {S}):",
                f"{pad}    Ys[{s - 1}, e] = _stage_at({s}, K, y, hh, e)",
                f"{pad}send(Ys[{s - 1}], msgs[{s - 1}], deg, h, leads[{s}], "
                f"g0, {J0}, {J1})"]

    def derivs(s, J0, J1, pad):
        tt = f"t + _C[{s}] * hh" if s < 6 else "t + hh"
        return [f"{pad}evaluate({tt}, Ys[{s - 1}], K[{s}], Ys[0, :0], False, "
                f"msgs[{s - 1}], indptr, indices, data, deg, h, leads[{s}], "
                f"g0, {J0}, {J1})"]

    def error(J0, J1, pad):
        return [f"{pad}for e in range({J0} * {S}, {J1} * {S}):",
                f"{pad}    v = _error_at(K, y, Ys[5], hh, atol, rtol, e)",
                f"{pad}    acc += v * v"]

    sig = "(t, hh, y, K, Ys, msgs, leads, atol, rtol, args"
    src += ["", '@nb.njit(error_model="numpy")', f"def stream{sig}):"] + head
    for s in range(1, 7):
        src += stage(s, 0, "N", "    ") + derivs(s, 0, "N", "    ")
    src += ["    acc = 0.0"] + error(0, "N", "    ") + ["    return acc"]
    src += ["", '@nb.njit(error_model="numpy")', f"def wave{sig}, B):"]
    src += head + ["    NB = (N + B - 1) // B", "    acc = 0.0",
                   "    for p in range(NB + 12):"]
    for s in range(1, 7):
        for lag, part in ((2 * (s - 1), stage), (2 * (s - 1) + 1, derivs)):
            src += [f"        q = p - {lag}", "        if 0 <= q < NB:",
                    "            J0 = q * B", "            J1 = min(N, J0 + B)"]
            src += part(s, "J0", "J1", " " * 12)
    src += ["        q = p - 12", "        if 0 <= q < NB:",
            "            J0 = q * B", "            J1 = min(N, J0 + B)"]
    src += error("J0", "J1", " " * 12) + ["    return acc"]
    return "\n".join(src) + "\n"


def load(text, folder):
    path = Path(folder) / "blocking_steps.py"
    path.write_text(text)
    spec = importlib.util.spec_from_file_location("blocking_steps", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def ring_order(N):
    """0, 1, N-1, 2, N-2, ...: a ring's neighbours at most 2 apart."""
    order, lo, hi = [0], 1, N - 1
    while lo <= hi:
        order.append(lo)
        lo += 1
        if lo <= hi:
            order.append(hi)
            hi -= 1
    return np.array(order)


def case(N, folder):
    """The reordered arguments, random states and the two ways."""
    from masndo.fast.compiled import CompiledLoop
    from masndo.fast.compiled.dopri import _C
    from masndo.fast.compiled.runtime import leader
    from masndo.fast.fused import FusedLoop
    from masndo.studies.bench import bench_ring
    fused = FusedLoop(bench_ring(N))
    args = CompiledLoop(fused, parallel=False).args
    if len(args) != 11:
        raise SystemExit("bench_blocking: the ring must be one group")
    order = ring_order(N)
    g = args[10]
    group = (g[0][order].copy(), g[1], *(a[order].copy() for a in g[2:]))
    args = (*args[:10], group)
    where = np.empty(N, int)
    where[order] = np.arange(N)
    A = fused.A
    rows = np.repeat(np.arange(N), np.diff(A.indptr))
    width = int(np.abs(where[rows] - where[A.indices]).max())
    prog = fused.groups[0].program
    mod = load(module_text(prog), folder)
    n = N * prog.nstates
    rng = np.random.default_rng(0)
    y = 0.1 * rng.normal(size=n)
    K = np.zeros((7, n))
    K[0] = 0.1 * rng.normal(size=n)
    t, hh = 0.3, 0.01
    leads = np.array([leader(t + (_C[s] if s < 6 else 1.0) * hh, *args[6:10])
                      for s in range(7)])
    return {"mod": mod, "args": args, "y": y, "K": K, "t": t, "hh": hh,
            "Ys": np.zeros((6, n)), "msgs": np.zeros((6, N, prog.nmsg)),
            "leads": leads, "width": width}


def step(c, way, block):
    fn = c["mod"].stream if way == "stream" else c["mod"].wave
    extra = () if way == "stream" else (block,)
    return fn(c["t"], c["hh"], c["y"], c["K"], c["Ys"], c["msgs"],
              c["leads"], 1e-6, 1e-6, c["args"], *extra)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--agents", default="10000,100000")
    ap.add_argument("--block", type=int, default=256)
    ap.add_argument("--rounds", type=int, default=5)
    a = ap.parse_args(argv)
    sizes = [int(s) for s in a.agents.split(",")]
    best = {}
    with tempfile.TemporaryDirectory() as folder:
        cases = {N: case(N, folder) for N in sizes}
        for N, c in cases.items():
            e1 = step(c, "stream", a.block)
            K1 = c["K"].copy()
            c["K"][1:] = 0.0
            e2 = step(c, "wave", a.block)
            same = np.array_equal(K1, c["K"])
            print(f"{N:>7} agents: neighbours at most {c['width']} positions "
                  f"apart (block {a.block}); stages equal bit for bit: "
                  f"{same}; error sums differ by {abs(e1 - e2) / e1:.1e} "
                  f"relative")
            if not same or c["width"] > a.block:
                raise SystemExit("bench_blocking: the two ways disagree")
        for _ in range(a.rounds):
            for N, c in cases.items():
                for way in ("stream", "wave"):
                    reps = max(3, int(3e6 // N))
                    t0 = time.perf_counter()
                    for _ in range(reps):
                        step(c, way, a.block)
                    dt = (time.perf_counter() - t0) / reps
                    best[N, way] = min(best.get((N, way), np.inf), dt)
    print(f"{'agents':>7}{'way':>8}{'ms per step':>13}{'ns per agent-stage':>20}"
          f"  (one thread, the minimum of {a.rounds} rounds)")
    for N in sizes:
        for way in ("stream", "wave"):
            dt = best[N, way]
            print(f"{N:>7}{way:>8}{1e3 * dt:>13.2f}{1e9 * dt / N / 6:>20.1f}")
    for small, big in zip(sizes, sizes[1:]):
        print(f"time({big:,}) / time({small:,}): stream "
              f"{best[big, 'stream'] / best[small, 'stream']:.1f}, wave "
              f"{best[big, 'wave'] / best[small, 'wave']:.1f}; at {big:,} "
              f"wave / stream "
              f"{best[big, 'wave'] / best[big, 'stream']:.2f}")


if __name__ == "__main__":
    sys.exit(main())
