"""The closed loop and its simulation.

- `graph`: the communication graph and pinning (`Topology`), validated;
- `schedule`: a switching topology, a time-triggered schedule of graphs
  (`Schedule`);
- `network`: agents and the network (`Agent`, `Network`), which build the
  python-control blocks and interconnect them into a `ClosedLoop`;
- `closed_loop`: the `ClosedLoop` a network builds (continuous or sampled);
- `sampled`: the same loop as discrete-time blocks at a communication step;
- `onepass`: evaluates an interconnected system's blocks once per call, in
  feedthrough order;
- `simulate`: runs a loop (`simulate`, `SimulationResult`);
- `metrics`: the figures of merit of a run.
"""

from masndo.loop.graph import Topology
from masndo.loop.schedule import Schedule

__all__ = ["Topology", "Schedule"]
