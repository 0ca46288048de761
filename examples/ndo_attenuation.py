"""
What the NDO buys, in the frequency domain
==========================================

At a frozen operating point (t = 10 s) of the paper's loop, with and
without the NDO: the largest singular value of the transfer matrix from
agent A1's disturbance inputs to every agent's tracking error, and their
ratio.

Run on its own: ``python examples/ndo_attenuation.py``.
"""

import numpy as np
import matplotlib.pyplot as plt

import masndo
from masndo.analysis.trajectory import disturbance_attenuation
from masndo.io.plot import plot_attenuation

# %%
# Linearise the loop at t = 10 s with and without the observer, and
# sweep the frequency.
scenario = masndo.load_scenario("paper")
att = disturbance_attenuation(scenario, "A1", 10.0,
                              omega=np.logspace(-2, 3, 300))
for w in (0.1, 0.5, 1.0, 10.0):
    print(f"omega = {w:5.1f} rad/s: gain with NDO "
          f"{np.interp(w, att.omega, att.sigma_ndo):.4g}, without "
          f"{np.interp(w, att.omega, att.sigma_no_ndo):.4g}, attenuation "
          f"{np.interp(w, att.omega, att.attenuation):.3g}x")
print("the frozen models are control.StateSpace, inputs",
      att.systems["ndo"].input_labels)

# %%
# Both singular values and their ratio.
plot_attenuation(att)
plt.show()
