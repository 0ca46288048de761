"""Scenario files (TOML): a whole closed-loop experiment written as data.

A scenario names the graph, the leader, each agent's model, parameters,
initial state, gains, filter constants, NDO design and disturbances, the
protocol, and the simulation settings.  Signals are sums of sinusoids written
as tables ``{amplitude, frequency, phase, basis}`` (``basis`` "sin" or
"cos", ``phase`` 0 by default); a component is a list of such terms, or a
table ``{offset = c, terms = [...]}``.  Nothing in a file is evaluated as
code.  See ``masndo/scenarios/paper.toml`` for a complete example.

Sampled loops.  A ``[sampling]`` table (``step = h`` in seconds, optional
``substeps``, RK4 steps per sample, default 1) makes the scenario run as
the sampled loop of `masndo.loop.sampled` at communication step h instead of the
continuous loop; ``simulation.dt`` must then be a multiple of h and the
solver keys are not used.  A ``[communication]`` table (the fields of
`masndo.loop.communication.Communication`: delays, loss, noise, event
trigger) needs ``[sampling]``.

FMU plants.  An agent's ``fmu`` key swaps its plant for an FMI 2.0 FMU,
either a path (its Model Exchange interface) or a table ``{path = "...",
interface = "model-exchange" | "co-simulation", start_values = {...}}``;
paths are relative to the scenario file.  A Co-Simulation plant
(`masndo.loop.sampled.CoSimulationPlant`, its states started at the agent's
``x0``, ``start_values`` such as ``cs_step`` for an FMU exported by
masndo) needs ``[sampling]``.

`load_scenario` checks the whole file, every section on its own (a bad
section does not hide the next), and raises one `ScenarioError` listing
every problem (`masndo.problems`), each with its key (``defaults.C``
for a value an agent takes from ``[defaults]``, ``agents[2] (A3).C`` for
an agent's own), the rule and what was found.  The `Network` is built when
it is first used; `Scenario.closed_loop` refuses a loop too large for
python-control's interconnect from the sizes alone, before building it.
"""

from __future__ import annotations

import copy
import math
import os
import tomllib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from masndo.blocks import LinearGain, Sinusoid, SumOfSinusoids
from masndo.blocks.discretize import _check_step, samples_per
from masndo.blocks.gains import as_matrix, as_vector
from masndo.errors import DimensionError, GraphError, MasndoError, \
    ResourceError, ScenarioError
from masndo.problems import (
    MISSING, Found, Problems, close_matches, is_number)
from masndo.loop.closed_loop import check_interconnect_memory
from masndo.loop.graph import NAME_RULE, Topology, is_agent_name
from masndo.loop.network import Agent, Network
from masndo.loop.simulate import settings_problems
from masndo.io.scenario_keys import defaults_of, keys_of

if TYPE_CHECKING:                                   # pragma: no cover
    from masndo.loop.closed_loop import ClosedLoop
    from masndo.loop.communication import Communication
    from masndo.loop.simulate import SimulationResult

__all__ = ["Scenario", "load_scenario", "parse_scenario", "shipped_scenario",
           "SHIPPED"]

SHIPPED = ("paper", "coulomb_arms")

# the keys each table accepts and the defaults the validator fills in: the
# one table of what a scenario file holds (`masndo.io.scenario_keys`)
_TOP = set(keys_of(""))
_AGENT = set(keys_of("agents"))
_DEFAULTS = set(keys_of("defaults"))
_GRAPH = set(keys_of("graph"))
_SCHEDULE = set(keys_of("graph.schedule"))
_SIMULATION = defaults_of("simulation")
#: [simulation] keys kept only where the file sets them (the defaults are
#: `masndo.loop.simulate.SIMULATION_DEFAULTS`): the blow-up threshold and
#: the watchdog's step budget.
_SIMULATION_OPTIONAL = tuple(k for k in keys_of("simulation")
                             if k not in _SIMULATION)
_SAMPLING = set(keys_of("sampling"))
#: [communication] keys: the fields of `masndo.loop.communication.Communication`
_COMMUNICATION = keys_of("communication")
_FMU = set(keys_of("fmu"))
_TERM = set(keys_of("term"))
_TAU = defaults_of("agents")["tau"]
FMU_INTERFACES = ("model-exchange", "co-simulation")


@dataclass
class Scenario:
    """A validated scenario: the `Network` and the simulation settings.

    `network` is built on first use when the scenario was read from a file
    (`parse_scenario` has checked everything it needs); `sizes` are the
    keywords of `masndo.loop.closed_loop.interconnect_bytes`, so that
    `closed_loop` refuses a loop too large before building anything.
    `load_scenario` and `parse_scenario` make it; the constructor stores
    its arguments unchecked.

    Parameters
    ----------
    name : str
        The scenario's name (the file's ``name``, else its stem).
    network : Network, optional
        The network; None (the default): `build` makes it on first use
        of ``scenario.network``.
    simulation : dict
        The settings of `masndo.simulate` the scenario runs with
        (``horizon``, ``dt``, ``method``, ``rtol``, ``atol``,
        ``t_after``, and ``max_state``, ``max_steps`` where the file sets
        them).
    description : str
        The file's ``description``.
    source : dict
        The parsed TOML the scenario was read from (`with_options`
        modifies a copy of it).
    base_dir : str
        The folder relative FMU paths are taken from.
    sampling : dict, optional
        ``{"step": h, "substeps": k}`` of a ``[sampling]`` table (the
        sampled loop); None: the continuous loop.
    communication : Communication, optional
        The ``[communication]`` table (needs `sampling`); None: ideal
        messages.
    sizes : dict, optional
        The keywords of `masndo.loop.closed_loop.interconnect_bytes`
        (None: not known, `closed_loop` does not check them).
    build : callable, optional
        ``build() -> Network``, called once on first use of `network`.

    Raises
    ------
    ScenarioError
        `with_options`: if the modified scenario is not valid
        (`parse_scenario`: an unknown protocol, a bad step or substeps,
        a ``[communication]`` without ``[sampling]`` ...); `network`
        (and so `closed_loop`, `run`): if the `Network` cannot be built
        (its error, naming the scenario); `run`: an `engine` not in
        `ENGINES`, or with ``engine="fused"`` a loop or `params` the
        fused path refuses.
    SettingsError
        `run`: an unknown setting, `X0` with ``engine="auto"``, settings
        out of range or `params` the loop does not have (as
        `masndo.simulate`), before anything is run.
    DimensionError
        `run`: an `X0` that is not the engine's full state, or not
        finite.
    ResourceError
        `closed_loop` (and so `run`): an interconnect larger than the
        memory available, from `sizes`; `run`: more output times than
        `masndo.loop.simulate.MAX_OUTPUT_TIMES`.
    SimulationError
        `run`: the solver failed, the loop blew up or its step size
        collapsed; ``time`` says when.

    Examples
    --------
    >>> sc = masndo.load_scenario("paper")
    >>> sc.name, sc.simulation["horizon"], sc.sampling
    ('paper', 20.0, None)
    >>> sc.network.names
    ['A1', 'A2', 'A3', 'A4']
    >>> sampled = sc.with_options(step=0.01, protocol="paper")
    >>> sampled.sampling
    {'step': 0.01, 'substeps': 1}
    >>> result = sampled.run(horizon=0.1, dt=0.05, t_after=0.05)
    >>> result.settings["method"], result.settings["h"]
    ('sampled', 0.01)
    >>> sc.run(horizon=0.1, engine="fast")
    Traceback (most recent call last):
    ...
    masndo.errors.ScenarioError: Scenario.run: `engine` must be one of ...
    """

    name: str
    # None until built: the `network` property below builds it on first
    # use, so that reading it gives a Network
    network: Network = field(  # type: ignore[assignment]
        default=None, repr=False)
    simulation: dict[str, Any] = field(default_factory=dict)
    description: str = ""
    source: dict[str, Any] = field(default_factory=dict, repr=False)
    base_dir: str = "."
    sampling: dict[str, Any] | None = None
    communication: Communication | None = None
    sizes: dict[str, Any] | None = field(default=None, repr=False,
                                         compare=False)
    build: Callable[[], Network] | None = field(default=None, repr=False,
                                                compare=False)

    def with_options(self, protocol: str | None = None,
                     use_ndo: bool | None = None,
                     step: float | Literal[False] | None = None,
                     substeps: int | None = None,
                     communication: Communication | Mapping[str, Any] |
                     Literal[False] | None = None) -> Scenario:
        """The same scenario with another protocol, with/without NDO, or
        sampled at another step.

        Parameters
        ----------
        protocol : str, optional
        use_ndo : bool, optional
        step : float or False, optional
            ``sampling.step`` (the sampled loop at step h); False removes
            ``[sampling]`` (the continuous loop) and ``[communication]``,
            which needs it.
        substeps : int, optional
            ``sampling.substeps``.
        communication : Communication, dict or False, optional
            The ``[communication]`` table (a
            `masndo.loop.communication.Communication` or a dict of its
            keys); False removes it.
        """
        data = copy.deepcopy(self.source)
        if protocol is not None:
            data["protocol"] = protocol
        if use_ndo is not None:
            data["ndo"] = bool(use_ndo)
        if step is False:
            data.pop("sampling", None)
            data.pop("communication", None)
        elif step is not None:
            data.setdefault("sampling", {})["step"] = step
        if substeps is not None:
            data.setdefault("sampling", {})["substeps"] = substeps
        if communication is False:
            data.pop("communication", None)
        elif communication is not None:
            data["communication"] = _communication_table(communication)
        return parse_scenario(data, origin=f"{self.name} (modified)",
                              base_dir=self.base_dir)

    def closed_loop(self) -> ClosedLoop:
        """The loop this scenario runs: ``network.sampled_loop(step,
        substeps)`` with ``[sampling]``, ``network.closed_loop()``
        without.  Close it after use (it may hold FMU plants).

        Raises
        ------
        ResourceError
            For an interconnect larger than the memory available, from
            the scenario's sizes, before the `Network` is built.
        """
        if self.sizes is not None:
            check_interconnect_memory(sizes=self.sizes)
        if self.sampling:
            return self.network.sampled_loop(
                self.sampling["step"], self.sampling["substeps"],
                communication=self.communication)
        return self.network.closed_loop()

    def run(self, progress: bool = False, engine: str = "auto",
            params: Mapping[str, Any] | None = None,
            **settings: Any) -> SimulationResult:
        """Simulate the scenario's loop with its settings and release its
        FMU plants; returns the `SimulationResult`.

        `settings` are the simulation keywords of `masndo.simulate`
        (`masndo.loop.simulate.SIMULATION_DEFAULTS`: ``horizon``, ``dt``,
        ``method``, ``rtol``, ``atol``, ``t_after``, ``X0``, ``U``,
        ``max_state``, ``max_steps``), overriding the ``[simulation]``
        keys, and checked the same way on every engine.

        `engine` is ``"interconnect"`` (the python-control blocks),
        ``"fused"`` (`masndo.fast.fused.FusedLoop`, one compiled right-hand
        side and integrator; native plants and linear NDO gains, no
        inputs `U`) or
        ``"auto"``: fused for networks of `FUSED_FROM_AGENTS` agents or
        more when it applies, the interconnect otherwise.  A scenario with
        ``[sampling]`` runs its sampled loop with that ``engine``
        (`masndo.loop.sampled.sampled_engine`: ``"fused"`` is the compiled
        sampled loop, refused with its reasons where it does not apply;
        ``"auto"`` compiles long runs where it applies).  `X0` is in the
        layout of the engine's states (their ``state_labels``), so it
        needs an engine named explicitly.  `params` sets gains and model
        parameters by python-control's names (``A1_C1``, or ``C1`` for
        every agent; `masndo.protocols.params`) on either engine."""
        from masndo.errors import SettingsError
        from masndo.loop.simulate import SIMULATION_DEFAULTS, simulate
        known = set(SIMULATION_DEFAULTS) - {"progress"}
        unknown = sorted(set(settings) - known)
        if unknown:
            raise SettingsError(f"Scenario.run: unknown setting(s) {unknown}"
                                f"; known: {sorted(known)}")
        if engine not in ENGINES:
            raise ScenarioError(f"Scenario.run: `engine` must be one of "
                                f"{list(ENGINES)}, not {engine!r}")
        if engine == "auto" and settings.get("X0") is not None:
            raise SettingsError("Scenario.run: `X0` is in the layout of the "
                                "engine's states; give engine='interconnect'"
                                " or engine='fused' with it")
        if self.sampling:
            # the sampled loop picks its engine itself (compiled where it
            # applies on "auto"; `masndo.loop.sampled.sampled_engine`)
            sim = {**self.simulation, **settings, "progress": progress}
            with self.closed_loop() as loop:
                loop.engine = engine
                return simulate(loop, params=params, **sim)
        if engine == "auto":
            engine = "fused" if (self.network.topology.N >= FUSED_FROM_AGENTS
                                 and not self.sampling
                                 and _fusable(self.network)
                                 and settings.get("U") is None) \
                else "interconnect"
        sim = {**self.simulation, **settings, "progress": progress}
        if engine == "fused":
            from masndo.fast.fused import FusedLoop
            try:
                fused = FusedLoop(self.network, params=params)
            except SettingsError as exc:
                raise ScenarioError(str(exc)) from None
            return fused.simulate(**sim)
        with self.closed_loop() as loop:
            return simulate(loop, params=params, **sim)


#: The simulation engines of `Scenario.run`.
ENGINES = ("auto", "interconnect", "fused")

#: `Scenario.run(engine="auto")` fuses networks of this many agents or more.
FUSED_FROM_AGENTS = 200


def _get_network(self: Scenario) -> Network | None:
    net = self.__dict__.get("network")
    if net is None and self.build is not None:
        net = self.__dict__["network"] = self.build()
    return net


def _set_network(self: Scenario, network: Network | None) -> None:
    self.__dict__["network"] = network


# built on first use (the dataclass's __init__ sets it through the setter)
setattr(Scenario, "network", property(
    _get_network, _set_network, doc="The `Network` (built on first use)."))


def _fusable(network):
    from masndo.blocks import LinearGain
    return all(a.plant is None and not a.model.has_events and (
        not network.use_ndo or all(isinstance(g, LinearGain)
                                   for g in a.ndo))
               for a in network.agents)


def shipped_scenario(name="paper"):
    """Path of a scenario shipped with masndo."""
    if name not in SHIPPED:
        sugg = close_matches(name, SHIPPED)
        raise ScenarioError(
            f"no shipped scenario {name!r} (shipped: {', '.join(SHIPPED)})"
            + (f"; did you mean `{sugg[0]}`?" if sugg else "")
            + "; or give the path of a scenario file")
    return resources.files("masndo.scenarios") / f"{name}.toml"


def load_scenario(path: str | os.PathLike[str]) -> Scenario:
    """Read and validate a scenario file (or a shipped scenario's name).

    The file is checked whole (`parse_scenario`); its relative FMU paths
    are taken from the file's folder.

    Parameters
    ----------
    path : str or path-like
        A TOML scenario file, or the name of a shipped scenario
        (`SHIPPED`: ``"paper"``, ``"coulomb_arms"``) where no file of
        that name exists.

    Returns
    -------
    Scenario
        The validated scenario; its `Network` is built on first use.

    Raises
    ------
    ScenarioError
        A missing or unreadable file, invalid TOML, or a scenario with
        problems: one error listing every problem, each with its key.

    Examples
    --------
    >>> sc = masndo.load_scenario("paper")
    >>> sc.description
    'Jin et al. (2023), Section 3: four followers on a path, A2 pinned'
    >>> with open("bad.toml", "w") as f:
    ...     _ = f.write('name = "bad"')
    >>> masndo.load_scenario("bad.toml")
    Traceback (most recent call last):
    ...
    masndo.errors.ScenarioError: bad.toml: invalid scenario (3 problems):
      - `leader` is required (a table with `components`)
      - `agents` must be a non-empty array of tables ([[agents]])
      - `graph` is required (a table with adjacency and pinning)
    """
    if isinstance(path, str) and path in SHIPPED and not Path(path).exists():
        path = shipped_scenario(path)
    return parse_scenario(read_toml(path), origin=str(path),
                          base_dir=Path(str(path)).parent)


def read_toml(path, error=ScenarioError, what="file"):
    """The parsed TOML file at `path`; a missing or invalid file raises
    `error` naming it."""
    try:
        with open(path, "rb") as f:
            return tomllib.load(f)
    except FileNotFoundError:
        raise error(f"{path}: no such {what}") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise error(f"{path}: not valid TOML ({exc})") from None
    except OSError as exc:                      # a folder, no permission
        raise error(f"{path}: cannot be read as a {what} "
                    f"({exc.strerror or exc}); give a TOML file") from None


def parse_scenario(data: dict[str, Any], origin: str = "<scenario>",
                   base_dir: str | os.PathLike[str] = ".") -> Scenario:
    """Validate a scenario given as a dict (the parsed TOML); relative FMU
    paths (an agent's ``fmu`` key) are taken from `base_dir`.

    Every section is checked on its own and every problem is listed in
    one `ScenarioError`; the `Network` is built on first use of
    ``Scenario.network``.

    Parameters
    ----------
    data : dict
        The scenario's tables, as `tomllib` reads a scenario file.
    origin : str
        What the messages name the scenario by (a file's path); its stem
        is the scenario's name where `data` has no ``name``.
    base_dir : str or path-like
        The folder relative FMU paths are taken from.

    Returns
    -------
    Scenario
        The validated scenario (`source` is `data`).

    Raises
    ------
    ScenarioError
        Listing every problem of `data`, each with its key (``agents[1]
        (A2).x0``), the rule and what was found; `data` not a dict.

    Examples
    --------
    >>> data = {
    ...     "graph": {"adjacency": [[0, 1], [1, 0]], "pinning": [1, 0]},
    ...     "leader": {"components": [
    ...         [{"amplitude": 1.0, "frequency": 0.5}],
    ...         [{"amplitude": 1.0, "frequency": 0.5, "basis": "cos"}]]},
    ...     "defaults": {"model": "paper", "C": [100.0, 10.0]},
    ...     "agents": [{"x0": [0.4, 0.0, 0.3, 0.0]},
    ...                {"x0": [0.3, 0.2, 0.0, 0.0]}]}
    >>> sc = masndo.parse_scenario(data, origin="two.toml")
    >>> sc.name, sc.network.names, sc.simulation["dt"]
    ('two', ['A1', 'A2'], 0.01)
    >>> data["agents"][1]["x0"] = [0.3]
    >>> masndo.parse_scenario(data, origin="two.toml")
    Traceback (most recent call last):
    ...
    masndo.errors.ScenarioError: two.toml: invalid scenario (1 problem):
      - `agents[1] (A2).x0` must have n*m = 4 entries for model 'paper' ...
    """
    if not isinstance(data, dict):
        raise ScenarioError(f"{origin}: a scenario must be a table")
    p = Problems(origin)
    p.keys(data, "", _TOP)
    for k in ("name", "description"):
        if k in data and not isinstance(data[k], str):
            p.add(k, "must be a string", data[k])
    protocol = data.get("protocol", "corrected")
    from masndo.protocols import PROTOCOLS as registered
    if not isinstance(protocol, str) or protocol not in registered:
        p.choice("protocol", protocol, sorted(registered))
    use_ndo = data.get("ndo", True)
    if not isinstance(use_ndo, bool):
        p.add("ndo", "must be true or false", use_ndo)
    leader = _leader(p, data)
    sim, bad = _simulation(p, data)
    sampling = _sampling(p.table(data, "sampling"), sim, bad, p) \
        if "sampling" in data else None
    models, agents, names = _agents(p, data, base_dir, sampling)
    topology = _graph(p, data, names)
    communication = _communication(p, data, sampling, topology) \
        if "communication" in data else None
    ms = {m.m for m in models if m is not None}
    if len(ms) > 1:
        p.add("agents", "must all have models with the same number of "
              "outputs m", {nm: m.m for nm, m in zip(names, models)
                            if m is not None})
    elif ms and leader is not None and len(leader) != min(ms):
        p.add("leader.components", f"must have m = {min(ms)} components, "
              f"one signal per output of the agents' models",
              Found(f"{len(leader)} components"))
    if not len(p):
        _gain_names(p, data, protocol, leader, models, agents, names)
    p.raise_if_any()
    top = getattr(topology, "union", topology)     # a Schedule's union
    sizes = {"N": top.N, "m": min(ms), "n": [m.n for m in models],
             "s": [m.s for m in models],
             "edges": top.edge_count,
             "pinned": int(np.count_nonzero(top.h > 0)), "protocol": protocol,
             "directed": top.directed}

    build = _Build(origin, topology, agents, leader, protocol, use_ndo)
    return Scenario(name=data.get("name", Path(origin).stem),
                    simulation=sim, description=data.get("description", ""),
                    source=data, base_dir=str(base_dir), sampling=sampling,
                    communication=communication, sizes=sizes, build=build)


class _Build:
    """Builds a checked scenario's `Network` (a class, so that a
    `Scenario` pickles)."""

    def __init__(self, origin, *args):
        self.origin, self.args = origin, args

    def __call__(self):
        top, agents, leader, protocol, use_ndo = self.args
        try:
            return Network(top, agents, leader, protocol=protocol,
                           use_ndo=use_ndo)
        except MasndoError as exc:
            raise ScenarioError([str(exc)], header=f"{self.origin}:") \
                from None


# -- sections -----------------------------------------------------------------

def _leader(p, data):
    """The leader's components (a list of `SumOfSinusoids`), or None."""
    if "leader" not in data:
        return p.add("leader", "is required (a table with `components`)")
    leader = p.table(data, "leader")
    p.keys(leader, "leader", set(keys_of("leader")))
    comps = leader.get("components", MISSING)
    if not isinstance(comps, list) or not comps:
        return p.add("leader.components", "must be a non-empty list, one "
                     "signal per output component", comps)
    return [_signal(p, c, f"leader.components[{q}]")
            for q, c in enumerate(comps)]


def _simulation(p, data):
    """``([simulation] over its defaults, the keys refused)``: the rules
    are those of every simulation entry point
    (`masndo.loop.simulate.settings_problems`, each key written
    ``simulation.<key>``); a refused value is left out of the checks
    between keys (`_sampling`)."""
    sim = dict(_SIMULATION)
    given = {}
    for k, v in p.table(data, "simulation").items():
        if k not in _SIMULATION and k not in _SIMULATION_OPTIONAL:
            p.unknown(f"simulation.{k}", k,
                      [*_SIMULATION, *_SIMULATION_OPTIONAL], v)
        else:
            given[k] = v
    before = len(p)
    checked, too_many = settings_problems(p, {**sim, **given},
                                          prefix="simulation.",
                                          window=True)
    bad = {prob.where[len("simulation."):] for prob in p.items[before:]
           if isinstance(prob.where, str)}
    if too_many:
        p.add(None, too_many)
        bad |= {"dt", "horizon"}
    for k in [*_SIMULATION, *given]:
        if k not in bad:             # a refused value keeps the default
            sim[k] = checked[k]
    return sim, bad


def _sampling(table, sim, bad, p):
    """The ``[sampling]`` table: ``{"step": h, "substeps": k}`` (`bad`:
    the ``[simulation]`` keys whose values were refused)."""
    p.keys(table, "sampling", _SAMPLING)
    step = table.get("step")
    if step is None:
        p.add("sampling.step", "is required in [sampling]: the sample step "
              "h in seconds (remove [sampling] for the continuous loop)")
    else:
        step = p.number("sampling.step", step, positive=True,
                        fix="the step in seconds")
    substeps = p.integer("sampling.substeps", table.get("substeps", 1), 1,
                         "RK4 steps per sample") or 1
    if step is None:
        return {"step": None, "substeps": substeps}
    if "dt" not in bad and samples_per(sim["dt"], step) is None:
        p.add("sampling.step", f"must divide simulation.dt = "
              f"{sim['dt']:g} (outputs exist at the samples only)", step,
              f"e.g. step = {sim['dt'] / math.ceil(sim['dt'] / step):g} or "
              f"simulation.dt = {step * math.ceil(sim['dt'] / step):g}")
    if "horizon" not in bad and step > sim["horizon"]:
        p.add("sampling.step", f"must not exceed simulation.horizon = "
              f"{sim['horizon']:g}", step)
    elif "horizon" not in bad:
        try:
            _check_step(step, substeps, horizon=sim["horizon"], names={
                "h": "sampling.step", "horizon": "simulation.horizon"})
        except ResourceError as exc:
            p.add(None, str(exc))
    return {"step": step, "substeps": substeps}


def _communication_table(communication):
    """A `Communication` (or a dict) as a ``[communication]`` table: its
    fields but the None ones, a delay array as nested lists."""
    import dataclasses
    if not dataclasses.is_dataclass(communication):
        return dict(communication)
    table = {}
    for f in _COMMUNICATION:
        v = getattr(communication, f)
        if v is None:
            continue
        if f == "delay" and not isinstance(v, (int, np.integer, dict)):
            v = np.asarray(v).tolist()
        table[f] = v
    return table


def _communication(p, data, sampling, topology):
    """The ``[communication]`` table as a
    `masndo.loop.communication.Communication` (None with the problems
    added): its keys are the dataclass's fields (``delay`` a number or an
    N x N array; ``noise_bandwidth`` and ``trigger`` left out for None), it
    needs ``[sampling]``, and the delays are checked on the graph's edges
    (a switching graph's union)."""
    from types import SimpleNamespace
    from masndo.loop.communication import (
        Communication, communication_problems)
    table = p.table(data, "communication")
    p.keys(table, "communication", _COMMUNICATION)
    if sampling is None:
        p.add("communication", "needs a [sampling] table (step = h): "
              "delays, losses, noise and event-triggered messages are "
              "modelled in the sampled loop only", Found("no [sampling]"),
              "add [sampling] with step = h, or remove [communication]")
    values = {k: v for k, v in table.items() if k in _COMMUNICATION}
    defaults = Communication.__dataclass_fields__
    fields = SimpleNamespace(**{**{f: defaults[f].default
                                   for f in _COMMUNICATION}, **values})
    before = len(p)
    communication_problems(p, fields, topology,
                           None if sampling is None else sampling["step"],
                           where="communication.")
    if len(p) > before:
        return None
    return Communication(**values)


def _agents(p, data, base_dir, sampling):
    """``(models, agents, names)``, one entry per ``[[agents]]`` table (a
    model None where it is not known); names None if ``agents`` is not a
    list of tables."""
    defaults = p.table(data, "defaults")
    p.keys(defaults, "defaults", _DEFAULTS)
    raw_agents = data.get("agents", MISSING)
    if not isinstance(raw_agents, list) or not raw_agents:
        p.add("agents", "must be a non-empty array of tables ([[agents]])",
              raw_agents)
        return [], [], None
    models, agents, names = [], [], []
    for i, raw in enumerate(raw_agents):
        name = f"A{i + 1}"
        if not isinstance(raw, dict):
            p.add(f"agents[{i}]", "must be a table", raw)
            models.append(None)
            agents.append(None)
            names.append(name)
            continue
        if "name" in raw:
            if is_agent_name(raw["name"]):
                name = raw["name"]
            else:
                p.add(f"agents[{i}].name", f"must be an agent name "
                      f"({NAME_RULE})", raw["name"])
        key = f"agents[{i}] ({name})"
        p.keys(raw, key, _AGENT)
        model, agent = _agent(p, raw, defaults, key, base_dir, sampling)
        models.append(model)
        agents.append(agent)
        names.append(name)
    twice = sorted({n for n in names if names.count(n) > 1})
    for n in twice:
        p.add("agents", "must have different names (`name`, A<k> when "
              "absent)", Found(f"{n!r} given to agents " + ", ".join(
                  f"[{i}]" for i, m in enumerate(names) if m == n)))
    return models, agents, names


def _agent(p, raw, defaults, key, base_dir, sampling):
    """``(model, Agent)`` of one ``[[agents]]`` table over the defaults
    (model None when unknown); a value taken from ``[defaults]`` is
    blamed on ``defaults.<key>``."""

    def where(k):
        return f"{key}.{k}" if k in raw else f"defaults.{k}"

    def get(k, default=MISSING):
        return raw[k] if k in raw else defaults.get(k, default)

    model = _model(p, get("model"), where("model"), key)
    n, m = (model.n, model.m) if model is not None else (None, None)
    for_model = f" for model {model.name!r} (n = {n}, m = {m})" \
        if model is not None else ""
    x0 = raw.get("x0", MISSING)
    if x0 is MISSING:
        p.add(f"{key}.x0", "is required: the initial state, a list of n*m "
              "numbers")
    elif not isinstance(x0, list):
        p.add(f"{key}.x0", "must be a list of n*m numbers", x0)
    elif p.numbers(f"{key}.x0", x0) and model is not None:
        size = _size(x0)
        if size != n * m:
            p.add(f"{key}.x0", f"must have n*m = {n * m} entries{for_model}",
                  Found(f"{size} entries" if size is not None
                        else "lists of different lengths"))
    C = get("C")
    if C is MISSING:
        p.add(f"{key}.C", "is required: a list of n gains C^1..C^n (each a "
              "number, a length-m list or an m x m array), here or in "
              "[defaults]")
    elif not isinstance(C, list) or not C:
        p.add(where("C"), "must be a list of n gains C^1..C^n (each a "
              "number, a length-m list or an m x m array)", C)
    elif p.numbers(where("C"), C) and model is not None:
        if len(C) != n:
            p.add(where("C"), f"must have n = {n} gains C^1..C^{n}"
                  f"{for_model}", C)
        else:
            for q, c in enumerate(C):
                _dims(p, as_matrix, c, m, f"{where('C')}[{q}]")
    tau = get("tau", _TAU)
    if p.numbers(where("tau"), tau) and model is not None:
        if isinstance(tau, list) and len(tau) != n - 1:
            p.add(where("tau"), f"must be a number or a list of n-1 = "
                  f"{n - 1} time constants (each a number or a length-{m} "
                  f"list){for_model}", tau)
        else:
            for q, t in enumerate(tau if isinstance(tau, list) else [tau]):
                _dims(p, as_vector, t, m, f"{where('tau')}[{q}]"
                      if isinstance(tau, list) else where("tau"),
                      positive=True)
    params = _params(p, get("params", {}), where("params"), model)
    gains = _ndo(p, get("ndo", None), where("ndo"), model, for_model)
    levels = _disturbance(p, get("disturbance", None), where("disturbance"),
                          model, for_model)
    Dhat0 = get("Dhat0", None)
    if Dhat0 is not None and p.numbers(where("Dhat0"), Dhat0) and \
            model is not None and _size(Dhat0) != n * m:
        p.add(where("Dhat0"), f"must hold n*m = {n * m} numbers (levels "
              f"1..{n}, {m} each){for_model}", Dhat0)
    plant = _fmu(get("fmu", None), where("fmu"), p, base_dir, sampling)
    u_max = get("u_max", None)
    if u_max is not None:       # masndo.protocols.saturation
        from masndo.protocols.saturation import u_max_trouble
        trouble = u_max_trouble(u_max, None if model is None else model.s)
        if trouble is not None:
            p.add(where("u_max"), trouble, u_max)
    extra = _gains(p, defaults.get("gains", {}), "defaults.gains")
    extra.update(_gains(p, raw.get("gains", {}), f"{key}.gains"))
    return model, Agent(model, x0, C, tau, gains, levels, params, Dhat0,
                        plant, u_max=u_max, gains=extra)


def _gain_names(p, data, protocol, leader, models, agents, names):
    """Every ``gains`` name (`_gains`) that is not a gain of the
    protocol's definition for the agent's model, and every value the
    gain's shape or rule refuses, as a problem at its key."""
    from masndo.errors import ProtocolError
    from masndo.protocols import get_protocol
    from masndo.protocols.params import coerce_gain
    try:            # the leader observer binds to the leader's exosystem
        spec = get_protocol(protocol).for_leader(leader)
    except ProtocolError as err:
        return p.add("leader.components", str(err))
    for i, (model, agent) in enumerate(zip(models, agents)):
        if model is None or agent is None or not agent.gains:
            continue
        raw = data["agents"][i]
        d = spec.definition(model, data.get("ndo", True) is not False)
        known = d.gains()
        for k, v in agent.gains.items():
            where = (f"agents[{i}] ({names[i]}).gains.{k}"
                     if k in raw.get("gains", {}) else
                     f"defaults.gains.{k}")
            if k not in known:
                p.add(where, f"must name a gain of protocol "
                      f"{protocol!r} for model {model.name!r}: "
                      f"{sorted(known)}", k)
                continue
            try:
                coerce_gain(d, k, v, "@")
            except ValueError as err:     # "`@` <rule>; found <value>"
                rule = str(err).replace("`@` ", "", 1).rsplit("; found",
                                                              1)[0]
                p.add(where, rule, v)


def _gains(p, table, where):
    """``gains = {name = value}`` (`masndo.Agent.gains`: the protocol's
    gains by name, a value a number or an array of numbers; the agent's
    table over ``[defaults]``'s); a gain an agent key holds (``C``,
    ``tau``, ``ndo``, ``Dhat0``, ``u_max``:
    `masndo.protocols.params.field_gain`) is refused here, the other
    names and shapes are checked against the protocol's gains when the
    network is built."""
    from masndo.protocols.params import field_gain
    if not isinstance(table, dict):
        p.add(where, "must be a table {gain name = value} (e.g. "
              "gains = { mu = 5.0 })", table)
        return {}
    out = {}
    for k, v in table.items():
        held = field_gain(k)
        if held is not None:
            p.add(f"{where}.{k}", f"names a gain the agent key `{held[1]}` "
                  f"holds; `gains` holds only the gains no agent key holds "
                  f"(such as the leader observer's mu), so that one value "
                  f"sits in one place", v,
                  fix=f"set `{held[1]}` (in the agent's table or "
                      f"[defaults]) instead")
        elif p.numbers(f"{where}.{k}", v):
            out[k] = v
    return out


def _model(p, name, where, key):
    from masndo.models import MODELS, get_model
    if name is MISSING:
        return p.add(f"{key}.model", "is required: a model name (see "
                     "`masndo models`), here or in [defaults]")
    if not isinstance(name, str) or name not in MODELS:
        return p.unknown(where, str(name), MODELS, name, what="model")
    return get_model(name)


def _size(v):
    """The number of entries of a (nested) list of numbers; None if the
    lists are ragged."""
    try:
        return np.array(v, dtype=float).size
    except ValueError:
        return None


def _dims(p, check, value, m, where, **kw):
    """`check` (`as_matrix`, `as_vector`) of `value`; its refusal is a
    problem at `where`."""
    try:
        return check(value, m, where, **kw)
    except DimensionError as exc:
        p.extend(exc.problems)
        return None


def _params(p, params, where, model):
    if not isinstance(params, dict):
        p.add(where, "must be a table of numbers {name = value}", params)
        return {}
    for k, v in params.items():
        if model is not None and k not in model.parameters:
            p.unknown(f"{where}.{k}", k, model.parameters, v,
                      what=f"parameter of model {model.name!r}")
        else:
            p.number(f"{where}.{k}", v)
    return params


def _ndo(p, ndo, where, model, for_model):
    """The NDO gains (`LinearGain`), or None (``P^q = x^q``)."""
    if ndo is None:
        return None
    if not isinstance(ndo, list):
        return p.add(where, "must be a list of n tables {L, p}", ndo)
    if model is not None and len(ndo) != model.n:
        p.add(where, f"must have n = {model.n} tables {{L, p}} (P^1..P^"
              f"{model.n}){for_model}", ndo)
    gains = []
    for q, g in enumerate(ndo):
        w = f"{where}[{q}]"
        if not isinstance(g, dict) or "L" not in g:
            p.add(w, "must be a table {L = ..., p = ...} (P = L x^q + p; p "
                  "optional)", g)
            continue
        p.keys(g, w, set(keys_of("ndo")))
        ok = p.numbers(f"{w}.L", g["L"])
        ok = p.numbers(f"{w}.p", g.get("p", 0.0)) and ok
        if ok and model is not None:
            L = _dims(p, as_matrix, g["L"], model.m, f"{w}.L",
                      positive_definite=False)
            off = _dims(p, as_vector, g.get("p", 0.0), model.m, f"{w}.p")
            if L is not None and off is not None:
                gains.append(LinearGain(L, off, m=model.m))
    return gains


def _disturbance(p, dist, where, model, for_model):
    if dist is None:
        return None
    if not isinstance(dist, list):
        return p.add(where, "must be a list of n levels, each a list of m "
                     "signals", dist)
    if model is not None and len(dist) != model.n:
        p.add(where, f"must have n = {model.n} levels (each a list of m = "
              f"{model.m} signals){for_model}", Found(f"{len(dist)} levels"))
    levels = []
    for q, lv in enumerate(dist):
        if not isinstance(lv, list):
            p.add(f"{where}[{q}]", "must be a list of m signals", lv)
            continue
        if model is not None and len(lv) != model.m:
            p.add(f"{where}[{q}]", f"must have m = {model.m} signals (one "
                  f"per output){for_model}", Found(f"{len(lv)} signals"))
        levels.append([_signal(p, c, f"{where}[{q}][{k}]")
                       for k, c in enumerate(lv)])
    return levels


def _graph(p, data, names):
    """The `Topology` of ``[graph]`` for the agents `names` (None if
    ``agents`` is not a list), its `Schedule` if it has ``[[graph.schedule]]``,
    or None."""
    if "graph" not in data:
        return p.add("graph", "is required (a table with adjacency and "
                     "pinning)")
    graph = p.table(data, "graph")
    p.keys(graph, "graph", _GRAPH)
    before = len(p)
    N = len(names) if names is not None else None
    listed = (f"{', '.join(names[:8])}{', ...' if N > 8 else ''}"
              if N else "")
    directed = graph.get("directed", False)
    if not isinstance(directed, bool):
        p.add("graph.directed", "must be true or false (true: a_ij > 0 "
              "means i receives from j, A need not be symmetric)", directed)
        directed = False
    schedule = graph.get("schedule", MISSING)
    if schedule is MISSING:
        for k in ("period", "window"):
            if k in graph:
                p.add(f"graph.{k}", "applies to a switching graph only (a "
                      "[[graph.schedule]] of graphs)", graph[k],
                      "add [[graph.schedule]] tables or remove the key")
    elif "adjacency" in graph:
        p.add("graph.adjacency", "must not be given with [[graph.schedule]] "
              "(each scheduled graph has its own adjacency)",
              Found("both"), "move it into a [[graph.schedule]] table")
    pin_rule = "a list of N weights h_i >= 0, one per agent"
    h = _graph_array(p, graph, "pinning", "graph.pinning", N, listed,
                     pin_rule, required=schedule is MISSING)
    gnames = graph.get("names")
    if gnames is not None and names is not None and gnames != names:
        p.add("graph.names", "must list the agents' names in order (the "
              f"[[agents]] are named {names[:20]})", gnames)
    if schedule is not MISSING:
        return _schedule(p, graph, schedule, h, names, N, listed, directed,
                         before)
    A = _graph_array(p, graph, "adjacency", "graph.adjacency", N, listed,
                     "an N x N array, one row and one column per agent")
    if len(p) > before or A is None or h is None:
        return None
    try:
        return Topology.from_graph(
            A, h, names, directed=directed,
            keys={"graph": "graph.adjacency", "pinning": "graph.pinning",
                  "names": "graph.names"})
    except GraphError as exc:
        p.extend(exc.problems)
        return None


def _graph_array(p, table, k, where, N, listed, rule, required=True):
    """The adjacency (``k = "adjacency"``, N x N) or the pinning (N
    weights) at ``table[k]`` as an array, or None with the problems
    added."""
    v = table.get(k, MISSING)
    if v is MISSING:
        if required:
            p.add(where, f"is required: {rule}")
        return None
    if not isinstance(v, list):
        return p.add(where, f"must be {rule}", v)
    if not p.numbers(where, v):
        return None
    a = np.array(v, dtype=float) if _size(v) is not None else None
    if k == "adjacency":
        if a is None or a.ndim != 2 or a.shape[0] != a.shape[1]:
            return p.add(where, "must be an N x N array, one row and one "
                         "column per agent", Found("rows of lengths " + str(
                             [len(r) if isinstance(r, list) else 1
                              for r in v])))
        if N and a.shape[0] != N:
            return p.add(where, f"must be {N} x {N}: one row and one column "
                         f"for each of the N = {N} agents ([[agents]] "
                         f"{listed})", Found(f"a {a.shape[0]} x "
                                             f"{a.shape[1]} array"))
    elif N and (a is None or a.shape != (N,)):
        return p.add(where, f"must have one weight h_i for each of the N = "
                     f"{N} agents ([[agents]] {listed})",
                     Found(f"{len(v)} entries"))
    return a


def _schedule(p, graph, schedule, h, names, N, listed, directed, before):
    """The `Schedule` of ``[[graph.schedule]]`` (`h`: the default pinning
    ``graph.pinning``, or None), or None with the problems added."""
    from masndo.loop.schedule import Schedule
    if not isinstance(schedule, list) or not schedule or not all(
            isinstance(e, dict) for e in schedule):
        return p.add("graph.schedule", "must be one or more "
                     "[[graph.schedule]] tables {start, adjacency, pinning}",
                     schedule)
    keyed = len(p)
    for k, item in enumerate(schedule):     # an unknown key hides nothing
        p.keys(item, f"graph.schedule[{k}]", _SCHEDULE)
    before += len(p) - keyed
    times, graphs, pins, pkeys = [], [], [], []
    for k, item in enumerate(schedule):
        where = f"graph.schedule[{k}]"
        t = item.get("start", MISSING)
        if t is MISSING:
            p.add(f"{where}.start", "is required (the switch instant in s; "
                  "0 for the first graph)")
        times.append(t)
        graphs.append(_graph_array(
            p, item, "adjacency", f"{where}.adjacency", N, listed,
            "an N x N array, one row and one column per agent"))
        own = "pinning" in item
        pins.append(_graph_array(
            p, item, "pinning", f"{where}.pinning", N, listed,
            "a list of N weights h_i >= 0, one per agent") if own else h)
        pkeys.append(f"{where}.pinning" if own else "graph.pinning")
        if not own and h is None and "pinning" not in graph:
            p.add(f"{where}.pinning", "is required (or graph.pinning, the "
                  "default of every scheduled graph): a list of N weights "
                  "h_i >= 0, one per agent")
    if len(p) > before or any(g is None for g in graphs) or \
            any(v is None for v in pins):
        return None
    try:
        return Schedule.from_graphs(
            times, graphs, pins, names, directed=directed,
            period=graph.get("period"), window=graph.get("window"),
            keys={"schedule": "graph.schedule", "period": "graph.period",
                  "window": "graph.window", "names": "graph.names",
                  "pinning": "graph.pinning", "pinnings": pkeys})
    except GraphError as exc:
        p.extend(exc.problems)
        return None


def _fmu(fmu, key, p, base_dir, sampling):
    """An agent's ``fmu`` key: None, a path (Model Exchange) or a table;
    returns the `Agent.plant` (a path or a `CoSimulationPlant`)."""
    if fmu is None:
        return None
    if isinstance(fmu, str):
        fmu = {"path": fmu}
    if not isinstance(fmu, dict):
        return p.add(key, "must be a path to an FMI 2.0 FMU (relative to "
                     "the scenario file) or a table {path, interface, "
                     "start_values}", fmu)
    p.keys(fmu, key, _FMU)
    path = fmu.get("path")
    if not isinstance(path, str) or not path:
        return p.add(f"{key}.path", "is required: the .fmu file, relative "
                     "to the scenario file", path if path is not None
                     else MISSING)
    path = str(Path(base_dir) / path)
    interface = fmu.get("interface", "model-exchange")
    if interface not in FMU_INTERFACES:
        return p.choice(f"{key}.interface", interface, FMU_INTERFACES)
    start = fmu.get("start_values", {})
    if not isinstance(start, dict):
        return p.add(f"{key}.start_values", "must be a table of numbers "
                     "{variable name = value}", start)
    if not all(is_number(v) for v in start.values()):
        return p.add(f"{key}.start_values", "must be a table of numbers "
                     "{variable name = value} (finite, not strings or "
                     "true/false)", start)
    if interface == "model-exchange":
        if start:
            p.add(f"{key}.start_values", "apply to the co-simulation "
                  "interface only", start, "export the Model Exchange FMU "
                  "with the values you need (masndo export-fmu --param)")
        return path
    if sampling is None:
        return p.add(f"{key}.interface", "\"co-simulation\" needs a "
                     "[sampling] table (step = h): a Co-Simulation FMU only "
                     "runs in the sampled loop", interface)
    from masndo.loop.sampled import CoSimulationPlant
    return CoSimulationPlant(path, start_values={
        k: float(v) for k, v in start.items()})


def _signal(p, c, key):
    """A `SumOfSinusoids` from a component: a list of terms, or a table
    ``{offset, terms}``."""
    offset, terms = 0.0, c
    if isinstance(c, dict):
        p.keys(c, key, set(keys_of("signal")))
        offset, terms = c.get("offset", 0.0), c.get("terms", [])
        offset = p.number(f"{key}.offset", offset)
    if not isinstance(terms, list):
        p.add(key, "must be a list of sinusoid terms {amplitude, "
              "frequency, phase, basis}", terms)
        return SumOfSinusoids()
    out = []
    for k, t in enumerate(terms):
        tk = f"{key}[{k}]"
        if not isinstance(t, dict):
            p.add(tk, "must be a table {amplitude, frequency, phase, basis}",
                  t)
            continue
        p.keys(t, tk, _TERM)
        values = [p.number(f"{tk}.{n}", t.get(n, default))
                  for n, default in (("amplitude", MISSING),
                                     ("frequency", MISSING), ("phase", 0.0))]
        basis = t.get("basis", "sin")
        if basis not in ("sin", "cos"):
            p.choice(f"{tk}.basis", basis, ("sin", "cos"))
        elif None not in values:
            amp, freq, phase = values
            shift = np.pi / 2 if basis == "cos" else 0.0
            out.append(Sinusoid(amp, freq, phase + shift))
    return SumOfSinusoids(out, offset or 0.0)
