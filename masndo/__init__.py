"""masndo: distributed cooperative anti-disturbance control of high-order
MIMO nonlinear multi-agent systems, as python-control blocks.

The public API::

    from masndo import Network, Agent, simulate, load_scenario

`Network` builds the closed loop with `control.interconnect` from a graph
and one `Agent` per node; `simulate` runs it through
`control.input_output_response`; `load_scenario` reads a TOML scenario.
Blocks live in `masndo.blocks`, agent models in `masndo.models`, control
protocols (each defined once, symbolically) in `masndo.protocols`.

``import masndo`` itself is light: each public name is imported from its
module on first use (PEP 562), so the command line starts without loading
python-control, NumPy or SciPy.
"""

from typing import TYPE_CHECKING

__version__ = "0.1.0"

__all__ = [
    "Agent", "Network", "ClosedLoop", "Topology", "Schedule",
    "Communication", "simulate",
    "hybrid_response", "SimulationResult", "load_scenario",
    "parse_scenario", "Scenario",
    "compute_metrics", "METRIC_KEYS", "MasndoError", "ModelError",
    "GraphError", "DimensionError", "ScenarioError", "SimulationError",
    "Protocol", "DSCProtocol", "get_protocol", "register_protocol",
]

#: The modules of the public API, in the reference's order: the API
#: reference prints a page for each (docs/_ext/api_pages.py) and
#: tests/test_public_api.py checks that every function and class each
#: exports (its ``__all__``) has type hints and a numpydoc docstring whose
#: example runs.
PUBLIC_MODULES = (
    "masndo", "masndo.blocks", "masndo.models", "masndo.protocols",
    "masndo.fmu", "masndo.fast.fused", "masndo.fast.batch",
    "masndo.analysis.linearize", "masndo.analysis.design",
    "masndo.studies.sweeps", "masndo.errors",
)

#: The module each public name is imported from on first use.
_SOURCES = {
    "MasndoError": "masndo.errors", "ModelError": "masndo.errors",
    "GraphError": "masndo.errors", "DimensionError": "masndo.errors",
    "ScenarioError": "masndo.errors", "SimulationError": "masndo.errors",
    "Topology": "masndo.loop.graph",
    "Schedule": "masndo.loop.schedule",
    "Communication": "masndo.loop.communication",
    "METRIC_KEYS": "masndo.loop.metrics",
    "compute_metrics": "masndo.loop.metrics",
    "Agent": "masndo.loop.network", "ClosedLoop": "masndo.loop.network",
    "Network": "masndo.loop.network",
    "Scenario": "masndo.io.scenario", "load_scenario": "masndo.io.scenario",
    "parse_scenario": "masndo.io.scenario",
    "SimulationResult": "masndo.loop.simulate",
    "simulate": "masndo.loop.simulate",
    "hybrid_response": "masndo.loop.hybrid",
    "Protocol": "masndo.protocols", "DSCProtocol": "masndo.protocols",
    "get_protocol": "masndo.protocols",
    "register_protocol": "masndo.protocols",
}

#: Subpackages and modules reachable as attributes (``masndo.blocks``, ...),
#: imported on first use as well.
_SUBMODULES = frozenset({
    "analysis", "blocks", "cli", "control_adapter", "errors", "fast", "fmu",
    "io", "loop", "models", "outputs", "problems", "progress", "protocols",
    "studies"})

if TYPE_CHECKING:                                   # pragma: no cover
    from masndo.errors import (
        DimensionError, GraphError, MasndoError, ModelError, ScenarioError,
        SimulationError)
    from masndo.io.scenario import Scenario, load_scenario, parse_scenario
    from masndo.loop.graph import Topology
    from masndo.loop.schedule import Schedule
    from masndo.loop.communication import Communication
    from masndo.loop.metrics import METRIC_KEYS, compute_metrics
    from masndo.loop.network import Agent, ClosedLoop, Network
    from masndo.loop.hybrid import hybrid_response
    from masndo.loop.simulate import SimulationResult, simulate
    from masndo.protocols import (
        DSCProtocol, Protocol, get_protocol, register_protocol)


def __getattr__(name):
    """Import a public name from its module on first use (PEP 562)."""
    import importlib
    if name in _SUBMODULES:
        return importlib.import_module(f"masndo.{name}")
    source = _SOURCES.get(name)
    if source is None:
        raise AttributeError(f"module 'masndo' has no attribute {name!r}")
    value = getattr(importlib.import_module(source), name)
    globals()[name] = value                         # later lookups: direct
    return value


def __dir__():
    return sorted(set(globals()) | set(__all__) | _SUBMODULES)
