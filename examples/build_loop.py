"""
Build a closed loop in Python
=============================

A ring of five of the paper's followers, one of them pinned to the
leader, with the corrected protocol (the default), built block by block
with `control.interconnect` and simulated.

Run on its own: ``python examples/build_loop.py``.
"""

import networkx as nx
import numpy as np

import masndo
from masndo.blocks import LinearGain, Sinusoid, SumOfSinusoids

# %%
# The graph, the leader's signal (one sum of sinusoids per output
# channel) and one `masndo.Agent` per node: the model, its initial state,
# the gains C^q, the DSC filters' time constant, the NDO's design
# functions P^q and the disturbances at each level.
graph = nx.cycle_graph(5)                       # undirected, weights 1
leader = [SumOfSinusoids([Sinusoid(1.0, 0.5)]),            # sin 0.5t
          SumOfSinusoids([Sinusoid.cos(1.0, 0.5)])]        # cos 0.5t
rng = np.random.default_rng(0)
agents = [
    masndo.Agent(
        model="paper",
        x0=rng.uniform(-0.3, 0.3, size=4),
        C=[100.0, 10.0],                        # C^1 = 100 I, C^2 = 10 I
        tau=0.02,                               # DSC filter time constant
        ndo=[LinearGain(2.0, m=2), LinearGain(2.0, m=2)],   # P^q = 2 x^q
        disturbance=[[SumOfSinusoids([Sinusoid(0.3, 0.4)])] * 2,
                     [SumOfSinusoids([Sinusoid.cos(0.2, 0.3)])] * 2])
    for _ in range(5)]
network = masndo.Network(graph, agents, leader, pinning=[1, 0, 0, 0, 0])

# %%
# The closed loop is a python-control system with named signals.
loop = network.closed_loop()                    # control.interconnect
print(loop.system.nstates, "states,", loop.system.ninputs, "inputs,",
      loop.system.noutputs, "outputs")
print("first outputs:", loop.system.output_labels[:6])

# %%
# Simulate it (`control.input_output_response` underneath) and read the
# metrics and any agent's signals.
result = masndo.simulate(loop, horizon=10.0, dt=0.01, rtol=1e-6)
for key, value in result.metrics.items():      # None: never settled
    print(f"{key:32s} {value if value is None else format(value, '.4g')}")
print("A3 output at t = 10 s:", result.agent_signal("A3", "y")[:, -1])

# %%
# The tracking errors of the five agents.
import matplotlib.pyplot as plt

fig, ax = plt.subplots(figsize=(7, 3.5))
for name in network.names:
    ax.plot(result.time, result.agent_signal(name, "e")[0], label=name)
ax.set(xlabel="t (s)", ylabel="e (channel 1)",
       title="Tracking errors on the ring of five")
ax.legend(ncol=5, fontsize="small")
fig.tight_layout()
plt.show()
