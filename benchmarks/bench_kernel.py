"""The compiled kernels against issue 16's, side by side in one run.

1. The paper scenario (the shipped ``paper.toml``: 4 followers, 20 s,
   RK45 rtol 1e-6, output step 0.01 s), warm: `FusedLoop.simulate`
   (integration, outputs at the 2,001 output times, metrics) and the
   compiled integration alone (``CompiledLoop.integrate``), each the
   median of ``--repeats`` runs, repeats interleaved (new, old, new,
   ...); wall and CPU time (the process's, `time.process_time`: on a
   loaded machine the wall time includes other processes' time slices),
   the time per right-hand-side evaluation, the ratio old / new; and the
   right-hand side's floating-point operations per evaluation, counted
   on the generated straight-line code (`flops`).
2. The benchmarks' ring of ``--agents`` paper followers
   (`masndo.studies.bench.bench_ring`, default 10,000; several sizes,
   comma-separated, are run one after another) over a short horizon
   (``--horizon``, default 0.2 s) on the threaded module (the kernels
   over chunks of agents on numba's threads), the integration alone, both
   ways; and the new kernels'
   evaluation alone (``evaluate`` called from Python on six states in
   turn), so the integration's time per evaluation splits into the
   evaluation and the rest of the step (its vector work).
3. With ``--vector``: the step's vector work (`dopri`'s stage sums,
   scaled error and interpolant: one step's worth) on one thread
   (``_stage`` ...) and on numba's threads (``_stage_threads`` ...),
   side by side, for vectors of ``--sizes`` elements, four sets of
   vectors taken in turn (as a run's stages read vectors the previous
   ones wrote, the largest do not stay in the cache): the crossover
   that sets `dopri.THREADED_FROM`.
4. With ``--compile``: the cold build of the paper structure (a fresh
   process, empty ``MASNDO_CACHE_DIR`` and ``NUMBA_CACHE_DIR``: code
   generation and numba's compilation of ``integrate`` and
   ``outputs_at``, and of ``integrate_metrics`` for the new kernels),
   each way, wall and CPU time.

"old" is masndo's compiled code as issue 16 left it (commit
`ISSUE16`: its codegen, integrator and `CompiledLoop`, printing the same
programs), taken from the repository's history by `old_kernels` into a
temporary package ``kernels_issue16`` (so it needs a git clone).  Both
run the same arithmetic per element; the new kernels hold the states
agent by agent (`masndo.fast.compiled.codegen`), so the error norm sums
the same squares in another order and a long run's steps may part in the
last bits: the evaluation counts and the largest difference of the
states at the output times (relative to the largest state) are printed.

    python benchmarks/bench_kernel.py [--repeats 5] [--agents 10000,100000]
    python benchmarks/bench_kernel.py --compile      # adds the cold builds
    python benchmarks/bench_kernel.py --vector       # the crossover only
"""

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

#: the commit whose compiled kernels are "old" (the end of issue 16)
ISSUE16 = "6e13d79"

#: (file in masndo/fast/compiled at `ISSUE16`, module of the package,
#: its imports of masndo's compiled modules, renamed to the package's)
_OLD_FILES = (("codegen.py", "codegen"), ("dopri.py", "dopri"),
              ("runtime.py", "runtime"), ("__init__.py", "compiled"))
_OLD_RENAMES = (
    ("from masndo.fast.compiled.runtime import", "from kernels_issue16."
     "runtime import"),
    ("from masndo.fast.compiled import dopri", "from kernels_issue16 import "
     "dopri"),
    ("from masndo.fast.compiled.dopri import", "from kernels_issue16.dopri "
     "import"),
    ("from masndo.fast.compiled import codegen", "from kernels_issue16 "
     "import codegen"),
    # its own generated modules, apart from today's in the cache
    ('for f in ("runtime.py", "dopri.py", "codegen.py", "program.py"):',
     'for f in ("runtime.py", "dopri.py", "codegen.py"):'),
    ('name = f"masndo_kernel_{', 'name = f"masndo_kernel16_{'),
)
_old_root = []


def old_kernels():
    """The folder holding the package ``kernels_issue16`` (issue 16's
    compiled kernels, written from ``git show ISSUE16:...`` with their
    imports renamed), put on ``sys.path``; made once per process."""
    if _old_root:
        return _old_root[0]
    import atexit
    import shutil
    root = Path(tempfile.mkdtemp(prefix="masndo-bench-"))
    atexit.register(shutil.rmtree, root, ignore_errors=True)
    pkg = root / "kernels_issue16"
    pkg.mkdir()
    (pkg / "__init__.py").write_text(
        f'"""masndo.fast.compiled at {ISSUE16} (bench_kernel.py)."""\n')
    for name, module in _OLD_FILES:
        try:
            text = subprocess.run(
                ["git", "-C", str(HERE.parent), "show",
                 f"{ISSUE16}:masndo/fast/compiled/{name}"],
                capture_output=True, text=True, check=True).stdout
        except (OSError, subprocess.CalledProcessError) as exc:
            sys.exit(f"bench_kernel.py: the old kernels come from commit "
                     f"{ISSUE16} of the repository's history, which git "
                     f"could not read here ({exc}); run it in a git clone")
        for a, b in _OLD_RENAMES:
            text = text.replace(a, b)
        (pkg / f"{module}.py").write_text(text)
    sys.path.insert(0, str(root))
    _old_root.append(root)
    return root


def flops(fused):
    """Floating-point operations of one right-hand-side evaluation of
    `fused`, counted on the straight-line code (sympy's `count_ops` of the
    program's lines: every +, -, *, / and power with an integer exponent
    counted as one) plus the loops the template prints (per neighbour and
    message row a multiply-add, per disturbance and leader term a
    multiply-add inside and out of the sine): ``(flops, sines)``, the
    sines and cosines apart."""
    import sympy as sp
    total = sines = 0
    for g in fused.groups:
        prog = g.program
        done = set()
        lines = prog.lines(prog.message_sinks, set())
        lines += prog.lines(prog.derivative, done)
        ops = sp.Add(*[sp.count_ops(e, visual=True) for _, e in lines])
        counts = {str(k): int(v) for k, v in ops.as_coefficients_dict().items()}
        trig = counts.pop("SIN", 0) + counts.pop("COS", 0)
        N = len(g.index)
        total += N * sum(counts.values())
        sines += N * trig
        terms = g.d_amp.size                # (rows, terms, agents)
        total += 4 * terms                  # a sin(w t + p) + ...
        sines += terms
    total += 2 * fused.A.nnz * fused.nmsg   # sum_j a_ij msg_j
    from masndo.fast.compiled.codegen import _leader
    _, read = _leader([g.program for g in fused.groups], "")
    lead = len(read) * fused._lw.shape[1]   # the leader's signals read
    total += 4 * lead
    sines += lead
    return total, sines


def _median_runs(fns, repeats):
    """Each of `fns` run `repeats` times, interleaved: medians of (wall,
    cpu) per function."""
    times = {k: [] for k in fns}
    for _ in range(repeats):
        for k, fn in fns.items():
            w, c = time.perf_counter(), time.process_time()
            fn()
            times[k].append((time.perf_counter() - w,
                             time.process_time() - c))
    return {k: (statistics.median(a for a, _ in v),
                statistics.median(b for _, b in v)) for k, v in times.items()}


def _agree(a, b):
    """How two `integrate` results agree: the largest state difference at
    the output times relative to the largest state, and a phrase."""
    diff = float(np.max(np.abs(a[2] - b[2])) / np.max(np.abs(b[2])))
    return diff, (f"evaluations {a[3]} and {b[3]}, states equal to "
                  f"{diff:.1e} of the largest" if diff else
                  f"evaluations {a[3]} and {b[3]}, states equal bit for bit")


def paper(repeats):
    import masndo
    from masndo.fast.fused import FusedLoop
    old_kernels()
    from kernels_issue16.compiled import CompiledLoop as OldLoop
    sc = masndo.load_scenario("paper")
    kw = dict(sc.simulation)
    new = FusedLoop(sc.network)
    old = FusedLoop(sc.network)
    new.compiled
    old._compiled = OldLoop(old, parallel=False)
    X0 = new.initial_state()
    t_eval = np.arange(0.0, kw["horizon"] + kw["dt"] / 2, kw["dt"])
    args = (X0, t_eval, kw["horizon"], kw["rtol"], kw["atol"], 1e6)
    a = new.compiled.integrate(*args)
    b = old.compiled.integrate(*args)
    same = _agree(a, b)
    for loop in (new, old):                 # warm-up
        loop.simulate(**kw)
    t = _median_runs({"simulate new": lambda: new.simulate(**kw),
                      "simulate old": lambda: old.simulate(**kw),
                      "integrate new": lambda: new.compiled.integrate(*args),
                      "integrate old": lambda: old.compiled.integrate(*args)},
                     repeats)
    nfev = a[3]
    f, s = flops(new)
    print(f"paper loop ({new.N} agents, {new.nstates} states, "
          f"{kw['horizon']} s, rtol {kw['rtol']}): {nfev} evaluations, "
          f"{a[4]} steps; against the old kernels: {same[1]}")
    print(f"  right-hand side: {f} flops and {s} sines/cosines per "
          f"evaluation (counted on the generated code)")
    print(f"  {'':22s} {'new wall':>9s} {'new cpu':>9s} {'old wall':>9s} "
          f"{'old cpu':>9s} {'ratio (cpu)':>11s}")
    out = {"evaluations": nfev, "flops": f, "sines": s,
           "state_difference": same[0]}
    for what in ("simulate", "integrate"):
        (nw, nc), (ow, oc) = t[f"{what} new"], t[f"{what} old"]
        print(f"  {what + ' [ms]':22s} {nw * 1e3:9.2f} {nc * 1e3:9.2f} "
              f"{ow * 1e3:9.2f} {oc * 1e3:9.2f} {oc / nc:10.2f}x")
        out[what] = {"new": [nw, nc], "old": [ow, oc]}
    (nw, nc), (ow, oc) = t["integrate new"], t["integrate old"]
    print(f"  {'integrate [us/eval]':22s} {nw / nfev * 1e6:9.3f} "
          f"{nc / nfev * 1e6:9.3f} {ow / nfev * 1e6:9.3f} "
          f"{oc / nfev * 1e6:9.3f} {oc / nc:10.2f}x")
    print(f"  new: {nc / nfev * 1e9 / (f + s):.2f} ns per operation (a sine "
          f"counted as one), {f / (nc / nfev) / 1e9:.2f} GFlop/s (cpu)")
    return out


def ring(N, horizon, repeats):
    from masndo.fast.fused import FusedLoop
    from masndo.fast.compiled import CompiledLoop
    old_kernels()
    from kernels_issue16.compiled import CompiledLoop as OldLoop
    from masndo.studies.bench import bench_ring
    fused = FusedLoop(bench_ring(N))
    t0 = time.perf_counter()
    new = CompiledLoop(fused, parallel=True)
    t1 = time.perf_counter()
    old = OldLoop(fused, parallel=True)
    t2 = time.perf_counter()
    X0 = fused.initial_state()
    t_eval = np.linspace(0.0, horizon, 11)
    args = (X0, t_eval, horizon, 1e-6, 1e-8, 1e6)
    a, b = new.integrate(*args), old.integrate(*args)
    same = _agree(a, b)
    t = _median_runs({"new": lambda: new.integrate(*args),
                      "old": lambda: old.integrate(*args)}, repeats)
    nfev = a[3]
    print(f"ring of {N} ({fused.nstates} states, {horizon} s, threaded "
          f"module, {getattr(new, 'threads', '?')} threads): {nfev} "
          f"evaluations; against the old kernels: {same[1]}; build (or cache "
          f"load) new {t1 - t0:.1f} s, old {t2 - t1:.1f} s")
    (nw, nc), (ow, oc) = t["new"], t["old"]
    alone = _evaluate_alone(new, X0, repeats)
    print(f"  integrate [s]          new {nw:.3f} wall {nc:.3f} cpu, old "
          f"{ow:.3f} wall {oc:.3f} cpu: {ow / nw:.2f}x (wall)")
    print(f"  per evaluation [ms]    new {nw / nfev * 1e3:.3f}, old "
          f"{ow / nfev * 1e3:.3f}; the new evaluation alone "
          f"{alone * 1e3:.3f} ({alone / N * 1e9:.1f} ns per agent), the "
          f"rest of a step's work {(nw / nfev - alone) * 1e3:.3f} per "
          f"evaluation")
    return {"N": N, "evaluations": nfev, "state_difference": same[0],
            "new": [nw, nc], "old": [ow, oc], "evaluate": alone}


def _evaluate_alone(loop, X0, repeats):
    """Wall time of one call of the module's ``evaluate`` (the kernels
    alone, no integrator) on six states taken in turn (so a large
    network's do not stay in the cache), on the loop's threads: the
    best of `repeats` rounds."""
    from masndo.fast import threads
    m, n = loop.module, X0.size
    rng = np.random.default_rng(0)
    states = []
    for _ in range(6):
        Z = np.empty(n)
        m.to_kernel(X0 + 0.01 * rng.normal(size=n), Z, loop.args)
        states.append((Z, np.empty(n)))
    work, no_y = m.workspace(loop.args, n), np.empty(0)
    calls = max(6, int(1e6 // loop.fused.N))
    best = np.inf
    with threads.numba_threads(loop.threads):
        m.evaluate(0.0, *states[0], no_y, work)
        for _ in range(max(repeats, 1)):
            t0 = time.perf_counter()
            for k in range(calls):
                m.evaluate(0.01 * k, *states[k % 6], no_y, work)
            best = min(best, (time.perf_counter() - t0) / calls)
    return best


_COLD = r"""
import json, sys, time
sys.path.insert(0, {here!r})
w, c = time.perf_counter(), time.process_time()
import numpy as np
import masndo
from masndo.fast.fused import FusedLoop
fused = FusedLoop(masndo.load_scenario("paper").network)
w1, c1 = time.perf_counter(), time.process_time()
if {old!r}:
    from kernels_issue16.compiled import CompiledLoop
else:
    from masndo.fast.compiled import CompiledLoop
loop = CompiledLoop(fused, parallel=False)
w2, c2 = time.perf_counter(), time.process_time()
metrics = None
if not {old!r}:
    from masndo.fast.compiled import metric_rows
    X0 = fused.initial_state()
    loop.integrate_metrics(X0, np.zeros(1), 1e-9, 1e-3, 1e-6, np.inf, 1,
                           0.0, 0.0, 0.0, metric_rows(fused))
    metrics = [time.perf_counter() - w2, time.process_time() - c2]
print(json.dumps({{"build": [w2 - w1, c2 - c1], "metrics": metrics}}))
"""


def cold_build(old):
    with tempfile.TemporaryDirectory() as d:
        env = dict(os.environ, MASNDO_CACHE_DIR=os.path.join(d, "m"),
                   NUMBA_CACHE_DIR=os.path.join(d, "n"))
        out = subprocess.run(
            [sys.executable, "-c", _COLD.format(here=str(old_kernels()),
                                                old=old)],
            env=env, capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def compile_times():
    res = {"new": cold_build(False), "old": cold_build(True)}
    n, o = res["new"]["build"], res["old"]["build"]
    print("cold build of the paper structure (integrate and outputs_at; "
          "empty caches):")
    print(f"  new {n[0]:.1f} s wall {n[1]:.1f} s cpu, old {o[0]:.1f} s wall "
          f"{o[1]:.1f} s cpu: new / old {n[1] / o[1]:.2f} (cpu)")
    m = res["new"]["metrics"]
    print(f"  new integrate_metrics on first use: {m[0]:.1f} s wall "
          f"{m[1]:.1f} s cpu")
    return res


def _vector_step(dopri, threaded, K, y, ynew, out, Q):
    """One step's vector work (six stage sums, the scaled error, the
    interpolant) on one thread or on numba's threads."""
    stage = dopri._stage_threads if threaded else dopri._stage
    for s in range(1, 7):
        stage(s, K, y, 1e-3, out)
    (dopri._error_threads if threaded else dopri._scaled_error)(
        K, y, ynew, 1e-3, 1e-8, 1e-6, out)
    (dopri._interpolant_threads if threaded else dopri._interpolant)(K, Q)


def vector_work(sizes, repeats):
    from masndo.fast.compiled import dopri
    rng = np.random.default_rng(0)
    print(f"the step's vector work, one thread against numba's threads "
          f"({os.cpu_count()} cores; THREADED_FROM = "
          f"{dopri.THREADED_FROM:,}):")
    print(f"  {'elements':>10s} {'1 thread [ms]':>14s} {'threads [ms]':>13s}"
          f" {'1 thread / threads':>19s}")
    out = []
    for n in sizes:
        sets = [(rng.normal(size=(7, n)), rng.normal(size=n),
                 rng.normal(size=n), np.empty(n), np.empty((4, n)))
                for _ in range(4)]
        inner = max(1, int(2e6 // n))       # steps per timing
        fns = {}
        for threaded in (False, True):
            def run(threaded=threaded):
                for k in range(inner):
                    _vector_step(dopri, threaded, *sets[k % 4])
            run()                                   # compile, warm
            fns[threaded] = run
        t = _median_runs(fns, repeats)
        one, many = t[False][0] / inner, t[True][0] / inner
        print(f"  {n:10,d} {one * 1e3:14.3f} {many * 1e3:13.3f} "
              f"{one / many:18.2f}x")
        out.append({"n": n, "serial": one, "threads": many})
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--agents", default="10000",
                    help="ring sizes, comma-separated (0: no ring)")
    ap.add_argument("--horizon", type=float, default=0.2)
    ap.add_argument("--compile", action="store_true",
                    help="also time the cold builds (fresh processes)")
    ap.add_argument("--vector", action="store_true",
                    help="the step's vector work on one thread and on "
                    "numba's threads (no paper loop)")
    ap.add_argument("--sizes", default="10000,30000,100000,300000,1000000",
                    help="--vector's vector sizes, comma-separated")
    ap.add_argument("--json", help="write the figures to this file")
    a = ap.parse_args(argv)
    if a.vector:
        sizes = [int(v) for v in a.sizes.split(",")]
        res = {"vector": vector_work(sizes, a.repeats)}
        if a.json:
            Path(a.json).write_text(json.dumps(res, indent=1))
        return 0
    res = {"paper": paper(a.repeats)}
    sizes = [int(v) for v in a.agents.split(",") if int(v) > 0]
    if sizes:
        res["ring"] = [ring(N, a.horizon, min(a.repeats, 3)) for N in sizes]
    if a.compile:
        res["compile"] = compile_times()
    if a.json:
        Path(a.json).write_text(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
