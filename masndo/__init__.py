"""masndo: distributed cooperative anti-disturbance control of high-order
MIMO nonlinear multi-agent systems, as python-control blocks.

The public API::

    from masndo import Network, Agent, simulate, load_scenario

`Network` builds the closed loop with `control.interconnect` from a graph
and one `Agent` per node; `simulate` runs it through
`control.input_output_response`; `load_scenario` reads a TOML scenario.
Blocks live in `masndo.blocks`, agent models in `masndo.models`.
"""

from masndo.errors import (
    DimensionError, GraphError, MasndoError, ModelError, ScenarioError,
    SimulationError)
from masndo.loop.graph import Topology
from masndo.loop.metrics import METRIC_KEYS, compute_metrics
from masndo.loop.network import Agent, ClosedLoop, Network
from masndo.io.scenario import Scenario, load_scenario, parse_scenario
from masndo.loop.simulate import SimulationResult, simulate

__version__ = "0.1.0"

__all__ = [
    "Agent", "Network", "ClosedLoop", "Topology", "simulate",
    "SimulationResult", "load_scenario", "parse_scenario", "Scenario",
    "compute_metrics", "METRIC_KEYS", "MasndoError", "ModelError",
    "GraphError", "DimensionError", "ScenarioError", "SimulationError",
]
