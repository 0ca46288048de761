"""Frozen-time eigenvalues of the paper's closed loop along its trajectory.

Simulates the paper's scenario for 20 s, linearises the 40-state closed loop
at 200 times (exact Jacobians assembled from the blocks), and plots the real
parts of the eigenvalues of A(t_k) against t.

Run: ``python examples/eigenvalues_along.py [--out eigenvalues.png]``.
"""

import argparse

import numpy as np

import masndo
from masndo.analysis.linearize import linearize_along
from masndo.io.plot import plot_eigenvalues, save_figure

ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
ap.add_argument("--out", default="eigenvalues.png")
ap.add_argument("--horizon", type=float, default=20.0)
args = ap.parse_args()

scenario = masndo.load_scenario("paper")
with scenario.network.closed_loop() as loop:
    result = masndo.simulate(loop, horizon=args.horizon, dt=0.01)
    lin = linearize_along(loop, result,
                          timepts=np.linspace(0.0, args.horizon, 200))

ev = lin.eigenvalues()                    # (200, 40), by decreasing Re
worst = int(np.argmax(ev.real[:, 0]))
print(f"{len(lin)} linearisations of the {len(lin.state_labels)}-state loop")
print(f"largest Re(lambda) along the run: {ev.real[worst, 0]:.4g} at "
      f"t = {lin.times[worst]:.3g} s")
print(f"at t = {lin.times[-1]:g} s: Re(lambda) in "
      f"[{ev.real[-1].min():.4g}, {ev.real[-1].max():.4g}]")
print("each lin[k] is a control.StateSpace:", type(lin[0]).__name__,
      lin[0].input_labels[:2], "...")
save_figure(plot_eigenvalues(lin), args.out)
print(f"wrote {args.out}")
