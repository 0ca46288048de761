"""How fast must the graph switch?  The scenario of examples/switching.toml
(three graphs, none of which reaches every agent alone) with its schedule
stretched to other periods, each run on the fused path: max |y_i - y_r|
after 5 s of an 8 s run, beside the paper's fixed graph.

    python examples/switching_period.py
"""
from pathlib import Path

import masndo
from masndo.fast.fused import FusedLoop
from masndo.loop.schedule import Schedule


def tracking(network):
    r = FusedLoop(network).simulate(horizon=8.0, t_after=5.0)
    return r.metrics["tracking_error_max_after"]


if __name__ == "__main__":
    net = masndo.load_scenario(Path(__file__).parent /
                               "switching.toml").network
    base = net.schedule
    print(f"fixed paper graph  max |e| after 5 s = "
          f"{tracking(masndo.load_scenario('paper').network):.2g}")
    for period in (0.06, 0.15, 0.3, 0.6, 1.5, 3.0, 6.0):
        k = period / base.period
        sched = Schedule.from_graphs([t * k for t in base.times],
                                     base.graphs, period=period,
                                     window=period)
        print(f"period {period:4.2f} s        max |e| after 5 s = "
              f"{tracking(masndo.Network(sched, net.agents, net.leader)):.2g}")
