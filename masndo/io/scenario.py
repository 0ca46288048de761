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
solver keys are not used.

FMU plants.  An agent's ``fmu`` key swaps its plant for an FMI 2.0 FMU,
either a path (its Model Exchange interface) or a table ``{path = "...",
interface = "model-exchange" | "co-simulation", start_values = {...}}``;
paths are relative to the scenario file.  A Co-Simulation plant
(`masndo.loop.sampled.CoSimulationPlant`, its states started at the agent's
``x0``, ``start_values`` such as ``cs_step`` for an FMU exported by
masndo) needs ``[sampling]``.

`load_scenario` validates the whole file and raises one `ScenarioError`
listing every problem, each with its key, the rule and what was found.
"""

import copy
import math
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np

from masndo.blocks import LinearGain, PROTOCOLS, Sinusoid, SumOfSinusoids
from masndo.blocks.discretize import samples_per
from masndo.errors import MasndoError, ScenarioError
from masndo.loop.network import Agent, Network
from masndo.loop.simulate import SOLVER_METHODS

__all__ = ["Scenario", "load_scenario", "parse_scenario", "shipped_scenario",
           "SHIPPED"]

SHIPPED = ("paper",)

_TOP = {"name", "description", "protocol", "ndo", "graph", "leader",
        "simulation", "sampling", "defaults", "agents"}
_AGENT = {"name", "model", "params", "x0", "C", "tau", "ndo", "disturbance",
          "fmu",
          "Dhat0"}
_SIMULATION = {"horizon": 20.0, "dt": 0.01, "method": "RK45", "rtol": 1e-6,
               "atol": 1e-8, "t_after": 3.0}
_SAMPLING = {"step", "substeps"}
_FMU = {"path", "interface", "start_values"}
FMU_INTERFACES = ("model-exchange", "co-simulation")


@dataclass
class Scenario:
    """A validated scenario: the `Network` and the simulation settings."""

    name: str
    network: Network
    simulation: dict = field(default_factory=dict)
    description: str = ""
    source: dict = field(default_factory=dict, repr=False)
    base_dir: str = "."
    sampling: dict = None

    def with_options(self, protocol=None, use_ndo=None, step=None,
                     substeps=None):
        """The same scenario with another protocol, with/without NDO, or
        sampled at another step.

        Parameters
        ----------
        protocol : str, optional
        use_ndo : bool, optional
        step : float or False, optional
            ``sampling.step`` (the sampled loop at step h); False removes
            ``[sampling]`` (the continuous loop).
        substeps : int, optional
            ``sampling.substeps``.
        """
        data = copy.deepcopy(self.source)
        if protocol is not None:
            data["protocol"] = protocol
        if use_ndo is not None:
            data["ndo"] = bool(use_ndo)
        if step is False:
            data.pop("sampling", None)
        elif step is not None:
            data.setdefault("sampling", {})["step"] = step
        if substeps is not None:
            data.setdefault("sampling", {})["substeps"] = substeps
        return parse_scenario(data, origin=f"{self.name} (modified)",
                              base_dir=self.base_dir)

    def closed_loop(self):
        """The loop this scenario runs: ``network.sampled_loop(step,
        substeps)`` with ``[sampling]``, ``network.closed_loop()``
        without.  Close it after use (it may hold FMU plants)."""
        if self.sampling:
            return self.network.sampled_loop(self.sampling["step"],
                                             self.sampling["substeps"])
        return self.network.closed_loop()

    def run(self, progress=False, engine="auto", **settings):
        """Simulate the scenario's loop with its settings (`settings`
        override ``[simulation]`` keys) and release its FMU plants;
        returns the `SimulationResult`.

        `engine` is ``"interconnect"`` (the python-control blocks),
        ``"fused"`` (`masndo.fast.fused.FusedLoop`, one compiled right-hand
        side and integrator; native plants and linear NDO gains,
        continuous loops) or
        ``"auto"``: fused for networks of `FUSED_FROM_AGENTS` agents or
        more when it applies, the interconnect otherwise."""
        from masndo.loop.simulate import simulate
        unknown = sorted(set(settings) - set(_SIMULATION))
        if unknown:
            raise ScenarioError(f"Scenario.run: unknown setting(s) {unknown}"
                                f"; known: {sorted(_SIMULATION)}")
        if engine not in ENGINES:
            raise ScenarioError(f"Scenario.run: `engine` must be one of "
                                f"{list(ENGINES)}, not {engine!r}")
        if engine == "auto":
            engine = "fused" if (self.network.topology.N >= FUSED_FROM_AGENTS
                                 and not self.sampling
                                 and _fusable(self.network)) \
                else "interconnect"
        if engine == "fused":
            if self.sampling:
                raise ScenarioError("the fused engine runs the continuous "
                                    "loop; remove [sampling] or use "
                                    "engine='interconnect'")
            from masndo.fast.fused import FusedLoop
            try:
                fused = FusedLoop(self.network)
            except ValueError as exc:
                raise ScenarioError(str(exc)) from None
            sim = {**self.simulation, **settings}
            return fused.simulate(**sim)
        with self.closed_loop() as loop:
            return simulate(loop, **{**self.simulation, **settings},
                            progress=progress)


#: The simulation engines of `Scenario.run`.
ENGINES = ("auto", "interconnect", "fused")

#: `Scenario.run(engine="auto")` fuses networks of this many agents or more.
FUSED_FROM_AGENTS = 200


def _fusable(network):
    from masndo.blocks import LinearGain
    return all(a.plant is None and (not network.use_ndo or all(
        isinstance(g, LinearGain) for g in a.ndo)) for a in network.agents)


def shipped_scenario(name="paper"):
    """Path of a scenario shipped with masndo."""
    if name not in SHIPPED:
        raise ScenarioError(f"no shipped scenario {name!r}; shipped: "
                            f"{list(SHIPPED)}")
    return resources.files("masndo.scenarios") / f"{name}.toml"


def load_scenario(path):
    """Read and validate a scenario file (or a shipped scenario's name)."""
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


def parse_scenario(data, origin="<scenario>", base_dir="."):
    """Validate a scenario given as a dict (the parsed TOML); relative FMU
    paths (an agent's ``fmu`` key) are taken from `base_dir`."""
    p = _Problems()
    if not isinstance(data, dict):
        raise ScenarioError(f"{origin}: a scenario must be a table")
    for k in sorted(set(data) - _TOP):
        p.add(k, f"unknown key (known: {sorted(_TOP)})", data[k])
    protocol = data.get("protocol", "corrected")
    if protocol not in PROTOCOLS:
        p.add("protocol", f"must be one of {list(PROTOCOLS)}", protocol)
    use_ndo = data.get("ndo", True)
    if not isinstance(use_ndo, bool):
        p.add("ndo", "must be true or false", use_ndo)
    graph = p.table(data, "graph", required=True)
    adjacency = graph.get("adjacency")
    if adjacency is None:
        p.add("graph.adjacency", "is required (an N x N array)", None)
    pinning = graph.get("pinning")
    if pinning is None:
        p.add("graph.pinning", "is required (one weight h_i per agent)", None)
    for k in sorted(set(graph) - {"adjacency", "pinning", "names"}):
        p.add(f"graph.{k}", "unknown key (known: adjacency, pinning, names)",
              graph[k])
    leader = p.table(data, "leader", required=True)
    comps = leader.get("components")
    if not isinstance(comps, list) or not comps:
        p.add("leader.components", "must be a non-empty list, one signal "
              "per output component", comps)
        comps = []
    leader_sig = [p.signal(c, f"leader.components[{l}]")
                  for l, c in enumerate(comps)]
    sim = dict(_SIMULATION)
    simt = p.table(data, "simulation")
    for k, v in simt.items():
        if k not in _SIMULATION:
            p.add(f"simulation.{k}", f"unknown key (known: "
                  f"{sorted(_SIMULATION)})", v)
        elif k == "method":
            if v not in SOLVER_METHODS:
                p.add("simulation.method", f"must be one of "
                      f"{list(SOLVER_METHODS)}", v)
            sim[k] = v
        elif not _is_number(v) or v <= 0:
            p.add(f"simulation.{k}", "must be a number > 0", v)
        else:
            sim[k] = float(v)
    if _is_number(sim["dt"]) and _is_number(sim["horizon"]):
        if sim["dt"] > sim["horizon"]:
            p.add("simulation.dt", f"must not exceed simulation.horizon = "
                  f"{sim['horizon']}", sim["dt"])
        if sim["t_after"] >= sim["horizon"]:
            p.add("simulation.t_after", f"must be < simulation.horizon = "
                  f"{sim['horizon']}", sim["t_after"])
    sampling = _sampling(p.table(data, "sampling"), sim, p) \
        if "sampling" in data else None
    defaults = p.table(data, "defaults")
    for k in sorted(set(defaults) - (_AGENT - {"name", "x0"})):
        p.add(f"defaults.{k}", f"unknown key (known: "
              f"{sorted(_AGENT - {'name', 'x0'})})", defaults[k])
    agents_raw = data.get("agents")
    if not isinstance(agents_raw, list) or not agents_raw:
        p.add("agents", "must be a non-empty array of tables ([[agents]])",
              agents_raw)
        agents_raw = []
    agents, names = [], []
    for i, raw in enumerate(agents_raw):
        key = f"agents[{i}]"
        if not isinstance(raw, dict):
            p.add(key, "must be a table", raw)
            continue
        for k in sorted(set(raw) - _AGENT):
            p.add(f"{key}.{k}", f"unknown key (known: {sorted(_AGENT)})",
                  raw[k])
        merged = {**defaults, **raw}
        names.append(raw.get("name", f"A{i + 1}"))
        agents.append(_agent(merged, key, p, base_dir, sampling))
    gnames = graph.get("names")
    if gnames is not None and gnames != names:
        p.add("graph.names", f"must list the agents in order; the agents "
              f"are named {names}", gnames)
    p.raise_if_any(origin)
    try:
        network = Network(adjacency, agents, leader_sig, pinning=pinning,
                          names=names, protocol=protocol, use_ndo=use_ndo)
    except MasndoError as exc:
        raise ScenarioError([str(exc)], header=f"{origin}:") from None
    return Scenario(name=data.get("name", Path(origin).stem),
                    network=network, simulation=sim,
                    description=data.get("description", ""), source=data,
                    base_dir=str(base_dir), sampling=sampling)


def _sampling(table, sim, p):
    """The ``[sampling]`` table: ``{"step": h, "substeps": k}``."""
    for k in sorted(set(table) - _SAMPLING):
        p.add(f"sampling.{k}", f"unknown key (known: {sorted(_SAMPLING)})",
              table[k])
    step = table.get("step")
    if step is None:
        p.add("sampling.step", "is required in [sampling]: the sample step "
              "h in seconds (remove [sampling] for the continuous loop)",
              None)
        step = None
    elif not _is_number(step) or step <= 0:
        p.add("sampling.step", "must be a number > 0 (seconds)", step)
        step = None
    substeps = table.get("substeps", 1)
    if isinstance(substeps, bool) or not isinstance(substeps, int) or \
            substeps < 1:
        p.add("sampling.substeps", "must be an integer >= 1 (RK4 steps per "
              "sample)", substeps)
        substeps = 1
    if step is None:
        return {"step": None, "substeps": substeps}
    step = float(step)
    if _is_number(sim["dt"]) and samples_per(sim["dt"], step) is None:
        p.add("sampling.step", f"must divide simulation.dt = "
              f"{sim['dt']:g} (outputs exist at the samples only); e.g. "
              f"step = {sim['dt'] / math.ceil(sim['dt'] / step):g} or "
              f"simulation.dt = {step * math.ceil(sim['dt'] / step):g}",
              step)
    if _is_number(sim["horizon"]) and step > sim["horizon"]:
        p.add("sampling.step", f"must not exceed simulation.horizon = "
              f"{sim['horizon']:g}", step)
    return {"step": step, "substeps": substeps}


def _agent(raw, key, p, base_dir, sampling=None):
    model = raw.get("model")
    if not isinstance(model, str):
        p.add(f"{key}.model", "is required (a model name, see `masndo "
              "models`)", model)
    x0 = raw.get("x0")
    if not _is_numeric_list(x0):
        p.add(f"{key}.x0", "is required: a list of n*m numbers", x0)
    C = raw.get("C")
    if not isinstance(C, list) or not C:
        p.add(f"{key}.C", "is required: a list of n gains C^1..C^n (each a "
              "number, a length-m list or an m x m array)", C)
    ndo = raw.get("ndo")
    gains = None
    if ndo is not None:
        if not isinstance(ndo, list):
            p.add(f"{key}.ndo", "must be a list of n tables {L, p}", ndo)
        else:
            gains = []
            for q, g in enumerate(ndo):
                if not isinstance(g, dict) or "L" not in g or \
                        set(g) - {"L", "p"}:
                    p.add(f"{key}.ndo[{q}]", "must be a table {L = ..., "
                          "p = ...} (P = L x^q + p; p optional)", g)
                    continue
                gains.append(g)
    dist = raw.get("disturbance")
    levels = None
    if dist is not None:
        if not isinstance(dist, list):
            p.add(f"{key}.disturbance", "must be a list of n levels, each a "
                  "list of m signals", dist)
        else:
            levels = []
            for q, lv in enumerate(dist):
                if not isinstance(lv, list):
                    p.add(f"{key}.disturbance[{q}]", "must be a list of m "
                          "signals", lv)
                    continue
                levels.append([p.signal(c, f"{key}.disturbance[{q}][{l}]")
                               for l, c in enumerate(lv)])
    params = raw.get("params", {})
    if not isinstance(params, dict) or not all(
            _is_number(v) for v in params.values()):
        p.add(f"{key}.params", "must be a table of numbers", params)
        params = {}
    fmu = _fmu(raw.get("fmu"), f"{key}.fmu", p, base_dir, sampling)
    return _LazyAgent(model, x0, C, raw.get("tau", 0.02), gains, levels,
                      params, raw.get("Dhat0"), key, fmu)


def _fmu(fmu, key, p, base_dir, sampling):
    """An agent's ``fmu`` key: None, a path (Model Exchange) or a table;
    returns the `Agent.plant` (a path or a `CoSimulationPlant`)."""
    if fmu is None:
        return None
    if isinstance(fmu, str):
        fmu = {"path": fmu}
    if not isinstance(fmu, dict):
        p.add(key, "must be a path to an FMI 2.0 FMU (relative to the "
              "scenario file) or a table {path, interface, start_values}",
              fmu)
        return None
    for k in sorted(set(fmu) - _FMU):
        p.add(f"{key}.{k}", f"unknown key (known: {sorted(_FMU)})", fmu[k])
    path = fmu.get("path")
    if not isinstance(path, str) or not path:
        p.add(f"{key}.path", "is required: the .fmu file, relative to the "
              "scenario file", path)
        return None
    path = str(Path(base_dir) / path)
    interface = fmu.get("interface", "model-exchange")
    if interface not in FMU_INTERFACES:
        p.add(f"{key}.interface", f"must be one of {list(FMU_INTERFACES)}",
              interface)
        return None
    start = fmu.get("start_values", {})
    if not isinstance(start, dict) or not all(
            _is_number(v) for v in start.values()):
        p.add(f"{key}.start_values", "must be a table of numbers "
              "{variable name = value}", start)
        return None
    if interface == "model-exchange":
        if start:
            p.add(f"{key}.start_values", "apply to the co-simulation "
                  "interface only; export the Model Exchange FMU with the "
                  "values you need (masndo export-fmu --param)", start)
        return path
    if sampling is None:
        p.add(f"{key}.interface", "\"co-simulation\" needs a [sampling] table"
              " (step = h): a Co-Simulation FMU only runs in the sampled "
              "loop", interface)
        return None
    from masndo.loop.sampled import CoSimulationPlant
    return CoSimulationPlant(path, start_values={
        k: float(v) for k, v in start.items()})


class _LazyAgent(Agent):
    """An `Agent` whose NDO gains are built once the model's m is known, so
    dimension errors name the scenario key."""

    def __init__(self, model, x0, C, tau, gains, levels, params, Dhat0, key,
                 fmu=None):
        super().__init__(model, x0, C, tau, None, levels, params, Dhat0, fmu)
        self._gains, self._key = gains, key

    def resolved(self, name):
        from masndo.models import get_model
        try:
            m = get_model(self.model).m
        except MasndoError as exc:
            raise ScenarioError(f"`{self._key}.model`: {exc}") from None
        if self._gains is not None:
            try:
                self.ndo = [LinearGain(g["L"], g.get("p", 0.0), m=m)
                            for g in self._gains]
            except (MasndoError, ValueError) as exc:
                raise ScenarioError(f"{self._key}.ndo: {exc}") from None
        try:
            return super().resolved(name)
        except MasndoError as exc:
            raise ScenarioError(f"{self._key} ({name}): {exc}") from None


class _Problems:
    def __init__(self):
        self.items = []

    def add(self, key, rule, found):
        self.items.append(f"`{key}` {rule}; found {found!r}")

    def table(self, data, key, required=False):
        v = data.get(key)
        if v is None:
            if required:
                self.add(key, "is required (a table)", None)
            return {}
        if not isinstance(v, dict):
            self.add(key, "must be a table", v)
            return {}
        return v

    def signal(self, c, key):
        offset, terms = 0.0, c
        if isinstance(c, dict):
            extra = set(c) - {"offset", "terms"}
            if extra:
                self.add(key, "a signal table has only `offset` and `terms`",
                         sorted(extra))
            offset, terms = c.get("offset", 0.0), c.get("terms", [])
            if not _is_number(offset):
                self.add(f"{key}.offset", "must be a number", offset)
                offset = 0.0
        if not isinstance(terms, list):
            self.add(key, "must be a list of sinusoid terms {amplitude, "
                     "frequency, phase, basis}", terms)
            return SumOfSinusoids()
        out = []
        for k, t in enumerate(terms):
            tk = f"{key}[{k}]"
            if not isinstance(t, dict):
                self.add(tk, "must be a table {amplitude, frequency, phase, "
                         "basis}", t)
                continue
            extra = set(t) - {"amplitude", "frequency", "phase", "basis"}
            if extra:
                self.add(tk, "unknown key(s); a term has amplitude, "
                         "frequency, phase, basis", sorted(extra))
            amp, freq = t.get("amplitude"), t.get("frequency")
            phase, basis = t.get("phase", 0.0), t.get("basis", "sin")
            bad = [n for n, v in (("amplitude", amp), ("frequency", freq),
                                  ("phase", phase)) if not _is_number(v)]
            for n in bad:
                self.add(f"{tk}.{n}", "must be a finite number", t.get(n))
            if basis not in ("sin", "cos"):
                self.add(f"{tk}.basis", 'must be "sin" or "cos"', basis)
            if bad or basis not in ("sin", "cos"):
                continue
            shift = np.pi / 2 if basis == "cos" else 0.0
            out.append(Sinusoid(float(amp), float(freq), float(phase) + shift))
        return SumOfSinusoids(out, float(offset))

    def raise_if_any(self, origin):
        if self.items:
            raise ScenarioError(self.items, header=f"{origin}: invalid "
                                f"scenario ({len(self.items)} problem(s)):")


def _is_number(v):
    return isinstance(v, (int, float)) and not isinstance(v, bool) and \
        np.isfinite(v)


def _is_numeric_list(v):
    return isinstance(v, list) and len(v) > 0 and all(_is_number(e) for e in v)
