"""The controller generated from the protocol's definition against the
hand-written kernels it replaced (issue 15), side by side in one run.

1. Warm run times (compiled backend, RK45): the paper scenario (the
   shipped ``paper.toml``, 20 s, rtol 1e-6) and a ring of ``--agents``
   paper followers (default 10,000; every tenth pinned, parameters drawn
   around the defaults; 20 s, output step 0.1 s), each simulated by the
   generated kernels (`masndo.fast.fused.FusedLoop`) and by the
   hand-written ones (``benchmarks/handwritten``, masndo's code before
   the change), repeats interleaved (generated, hand-written, generated,
   ...), after one untimed warm-up run each; medians and their ratio.
   ``simulate`` is `FusedLoop.simulate`'s wall time (integration, outputs,
   metrics), ``solve`` the integration alone.
2. The time to generate and compile a protocol's kernels for the paper
   loop: cold (a fresh process and an empty ``MASNDO_CACHE_DIR``: the
   definition, the straight-line program, printing, numba compilation)
   and warm (a fresh process, the same cache: numba's cache loaded); the
   hand-written kernels' cold and warm build for comparison.
3. Lines of controller code before (commit 7027280: ``blocks/ndo.py``,
   ``blocks/filter.py``, ``blocks/laws/*.py``, ``blocks/consensus.py``,
   the controller parts of ``masndo/fast/fused.py`` and
   ``masndo/fast/compiled/kernels.py``) and after
   (``masndo/protocols/*.py`` and the generators), counted as the lines
   holding code: not blank, not only a comment, not inside a docstring
   (module, class or function docstrings, found with `ast`).

    python benchmarks/bench_protocols.py [--agents 10000] [--repeats 3]
    python benchmarks/bench_protocols.py --quick      # a short check
"""

import argparse
import ast
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))

BEFORE = "7027280"

#: the controller parts of the fused path before the change (the
#: equations written by hand; the model's vectorisation, the solver and
#: the leader are not the controller's)
BEFORE_PARTS = {
    "masndo/fast/fused.py": ["_Group", "_solve", "_matvec", "_tmatvec",
                             "agent_outputs", "FusedLoop.signals",
                             "FusedLoop.initial_state", "FusedLoop.outputs",
                             "FusedLoop._output_positions"],
    "masndo/fast/compiled/kernels.py": ["_solve", "_apply_inverse",
                                        "phase1", "phase2"],
}

#: the generators after the change (whole files, or the named parts)
AFTER_PARTS = {
    "masndo/fast/compiled/program.py": None,
    "masndo/fast/compiled/codegen.py": ["_code", "_loads", "_body",
                                        "kernel_source", "module_source"],
    "masndo/fast/fused.py": ["_np_code", "_np_loads", "numpy_source",
                             "_numpy_module"],
    "blocks/generated.py": None,
    "fmu/protocol_codegen.py": None,
}


# -- 3. lines of code ---------------------------------------------------------

def code_lines(text, parts=None):
    """Lines holding code in `text` (module docstring), only within the
    top-level definitions `parts` (``name`` or ``Class.method``) if
    given."""
    tree = ast.parse(text)
    doc = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef,
                             ast.AsyncFunctionDef)) and node.body:
            first = node.body[0]
            if isinstance(first, ast.Expr) and isinstance(
                    getattr(first, "value", None), ast.Constant) and \
                    isinstance(first.value.value, str):
                doc.update(range(first.lineno, first.end_lineno + 1))
    lines = text.splitlines()
    if parts is None:
        spans = [(1, len(lines))]
    else:
        spans = []
        for part in parts:
            cls, _, meth = part.partition(".")
            for node in tree.body:
                if getattr(node, "name", None) != cls:
                    continue
                if meth:
                    node = next(n for n in node.body
                                if getattr(n, "name", None) == meth)
                start = min([node.lineno] + [d.lineno for d in
                                             getattr(node, "decorator_list",
                                                     [])])
                spans.append((start, node.end_lineno))
    count = 0
    for a, b in spans:
        for k in range(a, b + 1):
            s = lines[k - 1].strip()
            if s and not s.startswith("#") and k not in doc:
                count += 1
    return count


def _git_show(path):
    return subprocess.run(["git", "show", f"{BEFORE}:{path}"], cwd=ROOT,
                          capture_output=True, text=True,
                          check=True).stdout


def lines_of_code():
    files = subprocess.run(["git", "ls-tree", "-r", "--name-only", BEFORE,
                            "blocks/laws"], cwd=ROOT, capture_output=True,
                           text=True, check=True).stdout.split()
    before = {p: None for p in ["blocks/ndo.py", "blocks/filter.py",
                                "blocks/consensus.py"] +
              [f for f in files if f.endswith(".py")]}
    before.update(BEFORE_PARTS)
    rows_b = [(p, code_lines(_git_show(p), parts))
              for p, parts in before.items()]
    after = {str(p.relative_to(ROOT)): None
             for p in sorted((ROOT / "masndo" / "protocols").glob("*.py"))}
    after.update(AFTER_PARTS)
    rows_a = [(p, code_lines((ROOT / p).read_text(), parts))
              for p, parts in after.items() if (ROOT / p).exists()]
    return rows_b, rows_a


# -- 2. generate and compile ----------------------------------------------------

def _compile_worker(kind):
    """In a fresh process: build the paper loop's kernels; print JSON."""
    t0 = time.perf_counter()
    import masndo
    from masndo.fast.fused import FusedLoop
    from handwritten.fused import HandwrittenLoop
    net = masndo.load_scenario("paper").network
    t_import = time.perf_counter() - t0
    out = {"import_s": t_import}
    if kind == "generated":
        from masndo.fast.compiled import codegen
        from masndo.fast.compiled.program import GroupProgram
        t0 = time.perf_counter()
        prog = GroupProgram(net.definition(0))
        out["definition_and_program_s"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        codegen.module_source([prog])
        out["print_s"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        fused = FusedLoop(net, backend="numba")
        fused.compiled
        out["build_s"] = time.perf_counter() - t0
        out["compile_s"] = fused.compiled.compile_s
    else:
        t0 = time.perf_counter()
        fused = HandwrittenLoop(net, backend="numba")
        fused.compiled
        out["build_s"] = time.perf_counter() - t0
        out["compile_s"] = fused.compiled.compile_s
    print(json.dumps(out))


def _compile_times():
    res = {}
    with tempfile.TemporaryDirectory(prefix="masndo-bench-") as cache:
        env = {**os.environ, "MASNDO_CACHE_DIR": cache,
               "NUMBA_CACHE_DIR": os.path.join(cache, "numba")}
        for kind in ("generated", "handwritten"):
            for state in ("cold", "warm"):
                p = subprocess.run([sys.executable, __file__,
                                    "--compile-worker", kind], env=env,
                                   capture_output=True, text=True)
                if p.returncode:
                    raise RuntimeError(p.stderr)
                res[kind, state] = json.loads(p.stdout.strip().splitlines()
                                              [-1])
    return res


# -- 1. warm runs -------------------------------------------------------------

def _side_by_side(net, repeats, sim):
    from masndo.fast.fused import FusedLoop
    from handwritten.fused import HandwrittenLoop
    loops = {"generated": FusedLoop(net, backend="numba"),
             "handwritten": HandwrittenLoop(net, backend="numba")}
    times = {k: [] for k in loops}
    solve = {k: [] for k in loops}
    results = {}
    for k, lp in loops.items():                # compile and warm up
        lp.compiled
        results[k] = lp.simulate(**sim)
    for _ in range(repeats):
        for k, lp in loops.items():
            t0 = time.perf_counter()
            res = lp.simulate(**sim)
            times[k].append(time.perf_counter() - t0)
            solve[k].append(res.settings["elapsed_s"])
    import numpy as np
    a = results["generated"].response.outputs
    b = results["handwritten"].response.outputs
    diff = float(np.max(np.abs(a - b)) / max(1.0, np.max(np.abs(b))))
    evals = {k: r.settings["rhs_evaluations"] for k, r in results.items()}
    return times, solve, evals, diff


def _report_runs(name, times, solve, evals, diff):
    med = {k: statistics.median(v) for k, v in times.items()}
    sol = {k: statistics.median(v) for k, v in solve.items()}
    print(f"\n{name}")
    print(f"  {'':12s} {'simulate s':>11s} {'solve s':>9s} {'evals':>7s}"
          f"   (medians of {len(times['generated'])}, interleaved)")
    for k in ("generated", "handwritten"):
        print(f"  {k:12s} {med[k]:11.4f} {sol[k]:9.4f} {evals[k]:7d}   "
              f"runs: {', '.join(f'{v:.4f}' for v in times[k])}")
    print(f"  generated / hand-written: simulate "
          f"{med['generated'] / med['handwritten']:.3f}, solve "
          f"{sol['generated'] / sol['handwritten']:.3f}; outputs differ by "
          f"{diff:.2g} (relative to max |output|)")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--agents", type=int, default=10000)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--quick", action="store_true",
                    help="300 agents, 2 s, one repeat")
    ap.add_argument("--compile-worker", choices=["generated", "handwritten"],
                    help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.compile_worker:
        _compile_worker(args.compile_worker)
        return 0
    import masndo
    from masndo.studies.bench import bench_ring
    agents = 300 if args.quick else args.agents
    repeats = 1 if args.quick else args.repeats
    horizon = 2.0 if args.quick else 20.0
    print("masndo: generated controller kernels vs the hand-written ones "
          f"(commit {BEFORE}){' [--quick]' if args.quick else ''}")
    sc = masndo.load_scenario("paper")
    sim = {**sc.simulation, "horizon": horizon, "rtol": 1e-6,
           "progress": False}
    _report_runs(f"1a. paper scenario ({horizon:g} s, RK45 rtol 1e-6)",
                 *_side_by_side(sc.network, repeats, sim))
    net = bench_ring(agents)
    _report_runs(f"1b. ring of {agents} paper agents ({horizon:g} s, "
                 f"dt 0.1, every tenth pinned)",
                 *_side_by_side(net, repeats,
                                dict(horizon=horizon, dt=0.1,
                                     t_after=min(3.0, horizon / 2))))
    ct = _compile_times()
    print("\n2. generate and compile the paper loop's kernels (fresh "
          "process each; cold: empty MASNDO_CACHE_DIR)")
    for (kind, state), r in ct.items():
        extra = "" if kind != "generated" else (
            f" (definition + program {r['definition_and_program_s']:.2f} s,"
            f" printing {r['print_s']:.2f} s)")
        print(f"  {kind:12s} {state}: {r['build_s']:7.2f} s{extra}")
    before, after = lines_of_code()
    print("\n3. lines of controller code (not blank, not comments, not "
          "docstrings)")
    print(f"  before (commit {BEFORE}): {sum(n for _, n in before)}")
    for p, n in before:
        part = " (controller parts)" if p in BEFORE_PARTS else ""
        print(f"    {n:5d}  {p}{part}")
    print(f"  after: {sum(n for _, n in after)}")
    for p, n in after:
        part = " (the generator's parts)" if AFTER_PARTS.get(p) else ""
        print(f"    {n:5d}  {p}{part}")
    shipped = sum(n for p, n in after if p.endswith(("protocols/dsc.py",
                                                      "protocols/shipped.py")))
    print(f"  of which the two shipped protocols' definitions (dsc.py, "
          f"shipped.py): {shipped}; the rest is written once for every "
          f"protocol")
    return 0


if __name__ == "__main__":
    sys.exit(main())
