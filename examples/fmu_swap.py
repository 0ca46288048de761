"""
Swap a plant for an FMU
=======================

The paper model's plant exported as an FMI 2.0 FMU (Model Exchange and
Co-Simulation in one archive, C generated from the model's one SymPy
definition), checked with fmpy, and swapped in for agent A2's native plant
in the paper's closed loop; the two loops' outputs compared.  The same
steps on the command line: ``masndo export-fmu paper --out paper.fmu`` and
``masndo verify-fmu paper paper.fmu``.

Run on its own: ``python examples/fmu_swap.py``.
"""
import tempfile
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
from fmpy import read_model_description
from fmpy.validation import validate_fmu

import masndo
from masndo.fmu import export_fmu

# %%
# Export the plant and look inside: fmpy's validator and the variables,
# named as the native block's signals.
path = Path(tempfile.mkdtemp()) / "paper.fmu"
export_fmu("paper", path)
print("fmpy validate_fmu problems:", validate_fmu(str(path)))
md = read_model_description(str(path))
print("FMI", md.fmiVersion, "| model exchange:",
      md.modelExchange is not None, "| co-simulation:",
      md.coSimulation is not None)
for causality in ("input", "output", "parameter"):
    names = [v.name for v in md.modelVariables if v.causality == causality]
    print(f"{causality:9s}: {', '.join(names)}")

# %%
# The paper's loop, native and with A2's plant swapped for the FMU, over
# 3 s at rtol 1e-8 (``masndo.studies.verify.verify_swap`` and ``masndo
# verify-fmu`` run this comparison for every signal and report it).
scenario = masndo.load_scenario("paper")
net = scenario.network
run = dict(horizon=3.0, dt=0.01, rtol=1e-8, atol=1e-10)
native = masndo.simulate(net, **run)
swapped = masndo.simulate(net.with_plants({"A2": str(path)}), **run)
for sig in ("y", "u", "Dhat1", "Dhat2"):
    d = max(np.abs(native.agent_signal(n, sig) -
                   swapped.agent_signal(n, sig)).max() for n in net.names)
    print(f"max |native - swapped| of {sig:5s} over all agents: {d:.2e}")

# %%
# A2's outputs in both loops, and their difference.
y_n, y_f = native.agent_signal("A2", "y"), swapped.agent_signal("A2", "y")
fig, (a, b) = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
for k in range(y_n.shape[0]):
    a.plot(native.time, y_n[k], label=f"native y[{k}]")
    a.plot(swapped.time, y_f[k], "--", label=f"FMU y[{k}]")
b.semilogy(native.time, np.abs(y_n - y_f).max(axis=0) + 1e-20)
a.set(ylabel="A2 output")
a.legend(ncol=2, fontsize="small")
b.set(xlabel="t (s)", ylabel="max |y_native - y_FMU|")
fig.tight_layout()
plt.show()
