"""
A parameter sweep on Dask
=========================

The sweep file ``examples/gain_sweep.toml``: the paper's scenario with the
first-level gain C^1 and the filters' time constant tau^1 on a grid, four
Monte Carlo draws of the disturbances at each point, 32 runs of 10 s on the
fused path, run on an embedded Dask cluster of two workers.  The same file
runs unchanged from the command line (``masndo sweep examples/gain_sweep.toml
--out sweep-out``) or on an existing cluster (``--scheduler
tcp://host:8786``).

Run on its own: ``python examples/sweep_gains.py``.
"""
import tempfile
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from masndo.studies.sweeps import load_sweep, read_results, run_sweep

# %%
# Read and check the sweep file (every problem is listed before any run),
# then run it into a results folder.  Running it again into the same folder
# would skip the runs already recorded.  The guard keeps Dask's worker
# processes, which import this file, from running the sweep themselves.
if __name__ == "__main__":          # the workers import this file
    try:
        here = Path(__file__).parent
    except NameError:                   # sphinx-gallery: run in examples/
        here = Path.cwd()
    sweep = load_sweep(here / "gain_sweep.toml")
    out = Path(tempfile.mkdtemp()) / "sweep-out"
    run_sweep(sweep, out, workers=2, progress=False)
    rows = read_results(out)
    print(len(rows), "runs;", sum(r["status"] == "done" for r in rows), "done")
    print("columns:", [k for k in rows[0] if k.startswith("param:")])

# %%
# The median and the spread over the draws of the tracking error after
# 3 s, against C^1, one line per tau^1.
if __name__ == "__main__":
    fig, ax = plt.subplots(figsize=(6, 3.5))
    for tau in sorted({r["param:params.tau1"] for r in rows}):
        C = sorted({r["param:params.C1"] for r in rows})
        runs = [[r["tracking_error_max_after"] for r in rows
                 if r["param:params.tau1"] == tau and r["param:params.C1"] == c]
                for c in C]
        med = [np.median(v) for v in runs]
        ax.plot(C, med, "o-", label=f"tau1 = {tau:g} s")
        ax.fill_between(C, [min(v) for v in runs], [max(v) for v in runs],
                        alpha=0.2)
        for c, m in zip(C, med):
            print(f"tau1 = {tau:5.3f} s, C1 = {c:5.0f}: median max |e| after "
                  f"3 s = {m:.3g}")
    ax.set(xscale="log", yscale="log", xlabel="C1",
           ylabel="max |y_i - y_r|, t >= 3 s")
    ax.legend()
    fig.tight_layout()
    plt.show()
