"""What the NDO buys, in the frequency domain.

At a frozen operating point (t = 10 s) of the paper's loop, with and without
the NDO, the largest singular value of the transfer matrix from agent A1's
disturbance inputs to every agent's tracking error, and their ratio.

Run: ``python examples/ndo_attenuation.py [--out attenuation.png]``.
"""

import argparse

import numpy as np

import masndo
from masndo.analysis.trajectory import disturbance_attenuation
from masndo.io.plot import plot_attenuation, save_figure

ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
ap.add_argument("--out", default="attenuation.png")
ap.add_argument("--agent", default="A1")
ap.add_argument("--time", type=float, default=10.0)
args = ap.parse_args()

scenario = masndo.load_scenario("paper")
att = disturbance_attenuation(scenario, args.agent, args.time,
                              omega=np.logspace(-2, 3, 300))
for w in (0.1, 0.5, 1.0, 10.0):
    print(f"omega = {w:5.1f} rad/s: gain with NDO "
          f"{np.interp(w, att.omega, att.sigma_ndo):.4g}, without "
          f"{np.interp(w, att.omega, att.sigma_no_ndo):.4g}, attenuation "
          f"{np.interp(w, att.omega, att.attenuation):.3g}x")
print("the frozen models are control.StateSpace:",
      att.systems["ndo"].input_labels)
save_figure(plot_attenuation(att), args.out)
print(f"wrote {args.out}")
