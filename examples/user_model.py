"""
A user-defined follower model
=============================

A third-order MIMO follower (n = 3, m = s = 2) written once in SymPy: its
nominal F^q and G^q per level.  Registered, it is a model name like the
shipped ones (``masndo models`` lists them), and every path masndo
generates from a model works for it: the python-control plant block, the
fused path's compiled kernels and FMU export.  Four such followers on a
path graph track a sinusoidal leader with the corrected protocol.

Run on its own: ``python examples/user_model.py``.
"""
import matplotlib.pyplot as plt
import networkx as nx
import numpy as np
import sympy as sp

import masndo
from masndo.blocks import LinearGain, Sinusoid, SumOfSinusoids
from masndo.fast.fused import FusedLoop
from masndo.models import StrictFeedbackModel, register_model


# %%
# The model: ``equations`` returns the lists F = [F^1, F^2, F^3] and
# G = [G^1, G^2, G^3] (G^q invertible for q < n, G^n of full row rank) and
# the model uncertainty DeltaF seen only by the plant (None: none).
@register_model
class ThirdOrderDemo(StrictFeedbackModel):
    """x^1' = x^2, x^2' = -k sin x^1 + x^3, x^3' = F^3 + G^3 u."""
    name = "third_order_demo"
    n, m, s = 3, 2, 2
    description = "a third-order MIMO demo follower (user_model.py)"
    parameters = {"k": 0.5}

    def equations(self, x, p):
        x1, x2, x3 = x
        F1 = sp.zeros(2, 1)
        F2 = sp.Matrix([-p["k"] * sp.sin(x1[0]), -p["k"] * sp.sin(x1[1])])
        F3 = sp.Matrix([-0.5 * x3[0] + 0.1 * x2[1] * x3[1], -0.5 * x3[1]])
        G3 = sp.Matrix([[1, 0.2], [0, 1]])
        return [F1, F2, F3], [sp.eye(2), sp.eye(2), G3], None


print(masndo.models.get_model("third_order_demo").description)

# %%
# Four followers on a path graph, A1 pinned; gains C^q per level, the
# filters' time constant and an NDO at each level; a disturbance at the
# last level.
leader = [SumOfSinusoids([Sinusoid(1.0, 0.5)]),
          SumOfSinusoids([Sinusoid.cos(0.5, 0.5)])]
rng = np.random.default_rng(1)
dist = [[SumOfSinusoids()] * 2, [SumOfSinusoids()] * 2,
        [SumOfSinusoids([Sinusoid(0.5, 1.0)])] * 2]
agents = [masndo.Agent(model="third_order_demo",
                       x0=rng.uniform(-0.2, 0.2, size=6),
                       C=[20.0, 10.0, 10.0], tau=0.01,
                       ndo=[LinearGain(5.0, m=2)] * 3, disturbance=dist)
          for _ in range(4)]
network = masndo.Network(nx.path_graph(4), agents, leader,
                         pinning=[1, 0, 0, 0])

# %%
# The same loop as python-control blocks and on the fused path (its
# kernels compiled for the new structure on first use, then cached),
# compared over 2 s; then 10 s on the fused path.
check = dict(horizon=2.0, dt=0.01, rtol=1e-8, atol=1e-10)
blocks = masndo.simulate(network, **check)
short = FusedLoop(network).simulate(**check)
diff = max(np.abs(blocks.agent_signal(n, "y") - short.agent_signal(n, "y"))
           .max() for n in network.names)
print(f"interconnect vs fused over 2 s, max |dy| = {diff:.2e}")
fused = FusedLoop(network).simulate(horizon=10.0, dt=0.01)
print("tracking error after 3 s:",
      f"{fused.metrics['tracking_error_max_after']:.4g}")

fig, ax = plt.subplots(figsize=(7, 3.5))
for n in network.names:
    ax.plot(fused.time, fused.agent_signal(n, "e")[0], label=n)
ax.set(xlabel="t (s)", ylabel="e[0]", yscale="symlog",
       title="third-order followers: tracking errors")
ax.legend(ncol=4)
fig.tight_layout()
plt.show()
