"""
How fast must the graph switch?
===============================

The scenario of ``examples/switching.toml`` (three graphs, none of which
reaches every agent alone) with its schedule stretched to other periods,
each run on the fused path: ``max |y_i - y_r|`` after 5 s of an 8 s run,
beside the paper's fixed graph.

Run on its own: ``python examples/switching_period.py``.
"""
from pathlib import Path

import matplotlib.pyplot as plt

import masndo
from masndo.fast.fused import FusedLoop
from masndo.loop.schedule import Schedule


def tracking(network):
    """max |y_i - y_r| over 5 s <= t <= 8 s of a fused run."""
    r = FusedLoop(network).simulate(horizon=8.0, t_after=5.0)
    return r.metrics["tracking_error_max_after"]


# %%
# The switching scenario next to this script (sphinx-gallery runs it in
# the examples folder, without ``__file__``) and the fixed graph for
# reference.
try:
    here = Path(__file__).parent
except NameError:
    here = Path.cwd()
net = masndo.load_scenario(here / "switching.toml").network
base = net.schedule
fixed = tracking(masndo.load_scenario("paper").network)
print(f"fixed paper graph  max |e| after 5 s = {fixed:.2g}")

# %%
# The same three graphs in the same order, the period stretched.
periods = (0.06, 0.15, 0.3, 0.6, 1.5, 3.0, 6.0)
errors = []
for period in periods:
    k = period / base.period
    sched = Schedule.from_graphs([t * k for t in base.times], base.graphs,
                                 period=period, window=period)
    errors.append(tracking(masndo.Network(sched, net.agents, net.leader)))
    print(f"period {period:4.2f} s        max |e| after 5 s = "
          f"{errors[-1]:.2g}")

fig, ax = plt.subplots(figsize=(6, 3.5))
ax.loglog(periods, errors, "o-", label="switching graphs")
ax.axhline(fixed, color="k", ls="--", label="fixed paper graph")
ax.set(xlabel="switching period (s)", ylabel="max |y_i - y_r|, t >= 5 s")
ax.legend()
fig.tight_layout()
plt.show()
