"""Start-up: ``import masndo``, ``masndo --help`` and ``--version`` against
importing the heavy dependencies up front.

Each command runs in a fresh interpreter, ``--repeat`` times (median
printed): the bare interpreter (``python -c pass``), masndo's light start
(its public names are imported on first use, the command line imports a
command's modules only when it runs), and the imports a start that loaded
everything up front would pay (numba, Dask's distributed, SymPy, fmpy,
python-control, and all of them).  The ratios say what the lazy start
saves.  Goals: ``import masndo`` under 1 s, ``--help`` and ``--version``
under 0.5 s.

    python benchmarks/bench_startup.py [--repeat 5]
"""

import argparse
import os
import shutil
import statistics
import subprocess
import sys
import time


def _masndo():
    """The installed ``masndo`` command, else ``python -m masndo``."""
    exe = shutil.which("masndo")
    return [exe] if exe else [sys.executable, "-m", "masndo"]


def _py(code):
    return [sys.executable, "-c", code]


HEAVY = {"numba": "import numba", "distributed": "import dask.distributed",
         "sympy": "import sympy", "fmpy": "import fmpy, fmpy.simulation",
         "control": "import control"}


def _time(cmd, repeat):
    walls = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        r = subprocess.run(cmd, stdout=subprocess.DEVNULL,
                           stderr=subprocess.PIPE, text=True)
        walls.append(time.perf_counter() - t0)
        if r.returncode != 0:
            raise SystemExit(f"{' '.join(cmd)} failed: {r.stderr[-500:]}")
    return statistics.median(walls)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args(argv)
    print(f"fresh processes, median of {args.repeat}; load average "
          f"{os.getloadavg()[0]:.2f}")
    rows = [("python -c pass", _py("pass"), None),
            ("import masndo", _py("import masndo"), 1.0),
            ("masndo --help", _masndo() + ["--help"], 0.5),
            ("masndo --version", _masndo() + ["--version"], 0.5)]
    light = {}
    print(f"{'command':<34}{'time (s)':>10}{'goal (s)':>10}")
    for name, cmd, goal in rows:
        light[name] = _time(cmd, args.repeat)
        print(f"{name:<34}{light[name]:>10.3f}"
              f"{'' if goal is None else f'{goal:>10.1f}'}"
              + ("" if goal is None or light[name] <= goal else "  over"),
              flush=True)
    heavy = {}
    for name, code in [*HEAVY.items(),
                       ("all of them", "; ".join(HEAVY.values()))]:
        heavy[name] = _time(_py(code), args.repeat)
        print(f"{'import ' + name:<34}{heavy[name]:>10.3f}", flush=True)
    base = light["import masndo"]
    print(f"importing everything up front / import masndo: "
          f"{heavy['all of them'] / base:.1f}x; / masndo --help: "
          f"{heavy['all of them'] / light['masndo --help']:.1f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
