"""
Eigenvalues along the trajectory
================================

The paper's scenario simulated for 20 s on the fused path, its 40-state
closed loop linearised at 200 times by the fused loop's exact Jacobian,
and the real parts of the frozen-time eigenvalues of A(t_k) against t.

Run on its own: ``python examples/eigenvalues_along.py``.
"""

import numpy as np
import matplotlib.pyplot as plt

import masndo
from masndo.analysis.linearize import linearize_along
from masndo.fast.fused import FusedLoop
from masndo.io.plot import plot_eigenvalues

# %%
# Simulate, then linearise at 200 points of the run.
scenario = masndo.load_scenario("paper")
loop = FusedLoop(scenario.network)
result = loop.simulate(horizon=20.0, dt=0.01)
lin = linearize_along(loop, result, timepts=np.linspace(0.0, 20.0, 200))

# %%
# Each ``lin[k]`` is a `control.StateSpace` with the loop's named
# signals; `Linearization.eigenvalues` sorts each point's eigenvalues by
# decreasing real part.
ev = lin.eigenvalues()                    # (200, 40)
worst = int(np.argmax(ev.real[:, 0]))
print(f"{len(lin)} linearisations of the {len(lin.state_labels)}-state loop")
print(f"largest Re(lambda) along the run: {ev.real[worst, 0]:.4g} at "
      f"t = {lin.times[worst]:.3g} s")
print(f"at t = {lin.times[-1]:g} s: Re(lambda) in "
      f"[{ev.real[-1].min():.4g}, {ev.real[-1].max():.4g}]")
print("lin[0] is a", type(lin[0]).__name__, "with inputs",
      lin[0].input_labels[:2], "...")

# %%
# The frozen-time spectrum along the run.
plot_eigenvalues(lin)
plt.show()
