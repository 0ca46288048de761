"""
A sampled loop with Co-Simulation FMU plants
============================================

A networked controller runs sampled, and most FMUs from other tools are
Co-Simulation only.  Here the paper's loop is sampled at h = 2 ms with
two of its four plants replaced: A2's by the exported FMU in
Co-Simulation (one ``fmi2DoStep(t_k, h)`` per sample) and A3's by the
same FMU in Model Exchange (RK4 steps with inputs held).  It is compared
with the native sampled loop at the same h and with the continuous loop.

Run on its own: ``python examples/sampled_cosim.py``.
"""
import tempfile
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

import masndo
from masndo.fmu import export_fmu
from masndo.loop.sampled import CoSimulationPlant

# %%
# The FMU.  In Co-Simulation it takes RK4 sub-steps of ``cs_step``; set to
# h, one per sample, as the native plant takes one RK4 step per sample.
h = 0.002
path = str(Path(tempfile.mkdtemp()) / "paper.fmu")
export_fmu("paper", path, cs_step=h)
net = masndo.load_scenario("paper").network
mixed = net.with_plants({"A2": CoSimulationPlant(path), "A3": path})

# %%
# Three runs of 5 s: the mixed sampled loop, the native sampled loop and
# the continuous loop.
run = dict(horizon=5.0, dt=0.01)
with mixed.sampled_loop(h) as loop:
    fmu_run = masndo.simulate(loop, **run)
with net.sampled_loop(h) as loop:
    native_run = masndo.simulate(loop, **run)
continuous = masndo.simulate(net, **run, rtol=1e-8, atol=1e-10)
for name, other in (("native sampled", native_run),
                    ("continuous", continuous)):
    d = max(np.abs(fmu_run.agent_signal(n, "y") -
                   other.agent_signal(n, "y")).max() for n in net.names)
    print(f"max |y_FMU loop - y_{name}| = {d:.3g}")
print("tracking error after 3 s, sampled with FMUs:",
      f"{fmu_run.metrics['tracking_error_max_after']:.4g}; continuous:",
      f"{continuous.metrics['tracking_error_max_after']:.4g}")

# %%
# A2's tracking error in the three runs.
fig, ax = plt.subplots(figsize=(7, 3.5))
for label, r, style in (("sampled, A2 a CS FMU", fmu_run, "-"),
                        ("sampled, native", native_run, "--"),
                        ("continuous", continuous, ":")):
    ax.plot(r.time, r.agent_signal("A2", "e")[0], style, label=label)
ax.set(xlabel="t (s)", ylabel="A2 e[0]", title=f"h = {h * 1e3:g} ms")
ax.legend()
fig.tight_layout()
plt.show()
