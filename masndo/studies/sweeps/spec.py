"""Sweep files: a base scenario plus what varies, as a list of runs.

A sweep file (TOML)::

    [sweep]
    scenario = "paper"        # a shipped scenario, or a path (relative to
                              # this file) to a scenario file
    seed = 0                  # seeds the random draws
    draws = 20                # Monte Carlo draws per grid point ([random])
    engine = "auto"           # auto (default): the fused path wherever it
                              # applies, batched; interconnect; fused
    batch = 10                # runs per task (default 10)

    [simulation]              # overrides of the scenario's [simulation]
    horizon = 10.0

    [grid]                    # every combination
    "defaults.C.0" = [50.0, 100.0, 200.0]
    "defaults.tau" = { start = 0.01, stop = 0.05, num = 5 }

    [zip]                     # lists taken together (equal lengths)
    protocol = ["corrected", "paper"]
    ndo = [true, false]

    [random]                  # drawn for each of the `draws` runs
    "agents.*.disturbance.*.*.*.amplitude" = { scale = [0.8, 1.2] }
    "agents.*.disturbance.*.*.*.phase" = { shift = [-3.14159, 3.14159] }
    "agents.*.x0.*" = { perturb = 0.05 }
    "defaults.C.1" = { uniform = [5.0, 15.0] }

A parameter is a path into the scenario file's document, or a loop
parameter ``params.<name>`` (below).  A document path is table keys,
list indices, agent names under ``agents`` (``agents.A1.C.0``) and ``*``
for every element at that level.  A random value is drawn for every
element a path selects: ``uniform = [lo, hi]``, ``normal = [mean, std]``,
``choice = [...]`` replace the value; ``scale = [lo, hi]`` multiplies it
by U(lo, hi), ``shift = [lo, hi]`` adds U(lo, hi), ``perturb = std`` adds
N(0, std).

Grid and zip values are lists, or ranges: ``{start, stop, num}`` (evenly
spaced, both ends), ``{start, stop, num, log = true}`` (geometric), or
``{start, stop, step}`` (``start, start + step, ...`` up to ``stop``,
rounded to 12 digits; integers if start, stop and step are).  Paths must
be quoted in TOML (``"defaults.C.0" = [...]``); a value may appear once.
Any scenario value may be varied, ``defaults.u_max`` and the
``communication.*`` keys (delay, loss, trigger, ...) included; a path
``communication.<key>`` or ``defaults.<key>`` on a scenario without that
table gives each run's scenario the table with that key (the scenario's
own rules then apply: [communication] needs [sampling]).

A path ``params.<name>`` sets a python-control parameter of the run's
loop (`masndo.protocols.params`: a gain or model parameter by the loop's
names, ``params.C1`` for every agent, ``params.A2_tau1`` for one), not
the document: the run's document is unchanged and the values are passed
as ``params=`` to `masndo.Scenario.run` (or, for a fused batch, to
`masndo.fast.batch.simulate_batch` under its per-run names).  A matrix
gain takes a scalar (times I), a diagonal or a matrix, as elsewhere.  In
[random], ``uniform``, ``normal`` and ``choice`` draw one value; a bare
name takes it for every agent.  ``scale``, ``shift`` and ``perturb``
apply to the run's value of the parameter (the grid/zip value if the
sweep sets it, else the scenario's, `masndo.Network.parameter_values`):
a bare name draws ONE factor (or offset) for every agent, applied to
each agent's own value, so the run passes one value per agent
(``A1_C1``, ...); an offset is added to every entry of a vector and
times I to a matrix.  Unknown names are refused (with close matches)
before any run, and so are a bare and a per-agent name of one parameter
in one sweep, and a document path that sets the same gain or model
parameter (``defaults.C.0`` and ``params.C1``).

Runs are the grid's combinations times the zip's rows times the draws.
A run is identified by a hash of the base scenario's document, the
simulation overrides and its parameter values (and, for draws, the seed
and draw number, from which the drawn values follow), so the same sweep
file always means the same runs and a run's identity does not depend on
its position.  Each random path draws from its own stream, seeded by the
sweep's seed, the draw number and the path: the draws do not depend on
the order of ``[random]``, and draw k is the same at every grid point
(common random numbers, so metric-against-parameter comparisons are
fair).
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import itertools
import json
import math
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from masndo.errors import MasndoError, ScenarioError
from masndo.problems import MISSING, Problems, close_matches, is_number

if TYPE_CHECKING:
    from masndo.loop.network import Network

__all__ = ["Sweep", "Run", "load_sweep", "parse_sweep", "SweepError"]

_TOP = {"sweep", "simulation", "grid", "zip", "random"}
_SWEEP = {"scenario", "seed", "draws", "engine", "batch", "name"}
_DISTRIBUTIONS = {"uniform", "normal", "choice", "scale", "shift", "perturb"}
_RANGE_KEYS = {"start", "stop", "num", "step", "log"}
_ENGINES = ("auto", "interconnect", "fused")

#: Scenario tables a path ``<table>.<key>`` may set although the base
#: scenario has no such table (the run's scenario gets it, with that key;
#: the scenario parser then checks it, e.g. [communication] needs
#: [sampling]).
_NEW_TABLES = ("communication", "defaults")


class SweepError(ScenarioError):
    """A sweep file that cannot be run, with every problem listed."""


@dataclass(frozen=True)
class Run:
    """One run of a sweep: ``run_id`` (a stable hash), ``point`` (index of
    its grid/zip combination), ``draw`` (its Monte Carlo draw, 0 without
    draws), ``params`` (grid and zip values by path) and ``seed`` (the
    entropy its draws come from).

    `Sweep.runs` makes them; each parameter is the attribute of the same
    name.

    Parameters
    ----------
    run_id : str
        The run's identity: 16 hex digits of a hash of the base
        scenario, the simulation overrides, the engine, its parameter
        values and (with draws) the random table, seed and draw number.
    point : int
        The index of its grid/zip combination (`Sweep.points`).
    draw : int
        Its Monte Carlo draw (0 without ``[random]``).
    params : dict
        The grid and zip values by path (``{"params.C1": 20.0}``).
    seed : tuple of int, optional
        ``(sweep seed, draw)`` with ``[random]``, ``()`` without: with
        each random path's hash, the entropy of that path's draws.

    Raises
    ------
    SweepError
        `document`, `inputs`: if a path of `params` or of the sweep's
        ``[random]`` selects nothing in the sweep's base document (a run
        of another sweep; `parse_sweep` checks its own runs' paths).
    ScenarioError
        `inputs`: for a ``scale``, ``shift`` or ``perturb`` of a
        ``params.`` path, if the run's document is not a valid scenario
        (`Sweep.network`).

    Examples
    --------
    >>> from masndo.studies.sweeps import parse_sweep
    >>> sweep = parse_sweep({
    ...     "sweep": {"scenario": "paper", "seed": 0, "draws": 2},
    ...     "grid": {"params.C1": [20.0, 40.0]},
    ...     "random": {"agents.*.x0.0": {"perturb": 0.05}}})
    >>> run = sweep.runs()[1]
    >>> run.point, run.draw, run.params, run.seed
    (0, 1, {'params.C1': 20.0}, (0, 1))
    >>> len(run.run_id)
    16
    >>> doc, drawn, params = run.inputs(sweep)
    >>> params
    {'C1': 20.0}
    >>> [f"{v:.3g}" for v in drawn["agents.*.x0.0"]]
    ['0.367', '0.141', '0.398', '0.29']
    >>> [a["x0"][0] for a in doc["agents"]] == drawn["agents.*.x0.0"]
    True
    """

    run_id: str
    point: int
    draw: int
    params: dict[str, Any]
    seed: tuple[int, ...] = ()    # (sweep seed, draw): with each path's hash

    def _rng(self, path: str) -> np.random.Generator:
        # one stream per path: the draws do not depend on the order of
        # [random] or on the other paths; and not on the point, so every
        # grid point sees the same draws (common random numbers)
        return np.random.default_rng(np.random.SeedSequence(
            list(self.seed) + [int(_hash(path)[:12], 16)]))

    def document(self, sweep: Sweep
                 ) -> tuple[dict[str, Any], dict[str, list[Any]]]:
        """The run's scenario document, and what was drawn in it (path ->
        list of values); the ``params.`` paths are not the document's
        (`inputs`)."""
        doc = copy.deepcopy(sweep.base)
        doc.setdefault("simulation", {}).update(sweep.simulation)
        for path, value in self.params.items():
            if not is_loop_param(path):
                _assign(doc, path, value)
        drawn = {}
        for path, dist in sweep.random.items():
            if not is_loop_param(path):
                drawn[path] = _draw(doc, path, dist, self._rng(path))
        return doc, drawn

    def inputs(self, sweep: Sweep) -> tuple[dict[str, Any],
                                            dict[str, list[Any]],
                                            dict[str, Any]]:
        """``(document, drawn, params)``: `document` and its draws, with
        the ``params.`` paths' values and draws, and `params`, the
        python-control parameters of the run's loop (``{name: value}``,
        `masndo.protocols.params` names)."""
        doc, drawn = self.document(sweep)
        fixed = {path[len(PARAMS):]: v for path, v in self.params.items()
                 if is_loop_param(path)}
        params = dict(fixed)
        for path, dist in sweep.random.items():
            if not is_loop_param(path):
                continue
            name = path[len(PARAMS):]
            (kind, arg), = dist.items()
            rng = self._rng(path)
            if kind in ("uniform", "normal", "choice"):
                v = _sample(kind, arg, rng)
                params[name] = v
                drawn[path] = [v]
                continue
            r = float(rng.normal(0.0, arg)) if kind == "perturb" else \
                float(rng.uniform(arg[0], arg[1]))
            net = sweep.network(doc)
            values = []
            for i, agent, base in _targets(net, name):
                cur = np.asarray(net.parameter_values(i, fixed)[base],
                                 dtype=float)
                if kind == "scale":
                    new = cur * r
                else:                         # shift, perturb: r I
                    new = cur + (r * np.eye(len(cur)) if cur.ndim == 2
                                 else r)
                new = float(new) if new.ndim == 0 else new.tolist()
                params.pop(base, None)         # a grid value it varies
                params[f"{agent}_{base}"] = new
                values.append(new)
            drawn[path] = values
        return doc, drawn, params


@dataclass
class Sweep:
    """A parsed sweep file; `runs()` lists its runs.

    `parse_sweep` and `load_sweep` make it (checked); each parameter is
    the attribute of the same name.

    Parameters
    ----------
    base : dict
        The base scenario's document (its parsed TOML).
    base_dir : Path
        The folder the base scenario's relative paths are taken from.
    scenario : str
        The ``scenario`` of ``[sweep]``, as given.
    simulation : dict, optional
        The overrides of the scenario's ``[simulation]``.
    grid : dict, optional
        ``{path: [values]}``: every combination is run.
    zipped : dict, optional
        ``{path: [values]}`` of ``[zip]``: lists taken together.
    random : dict, optional
        ``{path: {distribution: argument}}`` of ``[random]``.
    seed : int, optional
        Seeds the random draws.
    draws : int, optional
        Monte Carlo draws per grid/zip point (with ``[random]``).
    engine : str, optional
        ``"auto"``, ``"interconnect"`` or ``"fused"``.
    batch : int, optional
        Runs per task (`masndo.studies.sweeps.plan_tasks`).
    name : str, optional
        The sweep's name in its report.
    origin : str, optional
        Where the sweep came from, for messages (the file's path).

    Raises
    ------
    ScenarioError
        `network`: if the document is not a valid scenario
        (`masndo.parse_scenario`, every problem listed) or its `Network`
        cannot be built.

    Examples
    --------
    >>> from masndo.studies.sweeps import parse_sweep
    >>> sweep = parse_sweep({
    ...     "sweep": {"scenario": "paper", "name": "gains"},
    ...     "simulation": {"horizon": 0.1, "t_after": 0.05},
    ...     "grid": {"params.C1": [20.0, 40.0], "defaults.tau": [0.01, 0.02]},
    ...     "zip": {"protocol": ["corrected", "paper"], "ndo": [True, False]}})
    >>> sweep.name, sweep.scenario, sweep.engine, sweep.batch
    ('gains', 'paper', 'auto', 10)
    >>> len(sweep.points()), len(sweep.runs())
    (8, 8)
    >>> sweep.points()[1]
    {'params.C1': 20.0, 'defaults.tau': 0.01, 'protocol': 'paper',
     'ndo': False}
    >>> sweep.parameter_names()
    ['params.C1', 'defaults.tau', 'protocol', 'ndo']
    >>> sweep.network(sweep.base).names
    ['A1', 'A2', 'A3', 'A4']
    """

    base: dict[str, Any]
    base_dir: Path
    scenario: str
    simulation: dict[str, Any] = field(default_factory=dict)
    grid: dict[str, list[Any]] = field(default_factory=dict)
    zipped: dict[str, list[Any]] = field(default_factory=dict)
    random: dict[str, dict[str, Any]] = field(default_factory=dict)
    seed: int = 0
    draws: int = 1
    engine: str = "auto"
    batch: int = 10
    name: str = "sweep"
    origin: str = "<sweep>"

    @property
    def key(self) -> str:
        """A hash of everything that defines the runs and their results
        (`batch` included: a fused batch's tolerances depend on its
        size, `masndo.fast.batch`)."""
        return _hash({"base": self.base, "simulation": self.simulation,
                      "grid": self.grid, "zip": self.zipped,
                      "random": self.random, "seed": self.seed,
                      "draws": self.draws, "engine": self.engine,
                      "batch": self.batch})[:16]

    def points(self) -> list[dict[str, Any]]:
        """The grid/zip combinations, each a dict path -> value."""
        names = list(self.grid)
        combos = list(itertools.product(*self.grid.values())) if names \
            else [()]
        zrows = list(zip(*self.zipped.values())) if self.zipped else [()]
        out = []
        for combo in combos:
            for row in zrows:
                p = dict(zip(names, combo))
                p.update(zip(self.zipped, row))
                out.append(p)
        return out

    def runs(self) -> list[Run]:
        """Every run, in order: points, then draws."""
        base = _hash({"base": self.base, "simulation": self.simulation,
                      "engine": self.engine})
        rand = _hash(self.random)
        out = []
        for k, p in enumerate(self.points()):
            for d in range(self.draws if self.random else 1):
                ident = {"base": base, "params": p}
                seed: tuple[int, ...] = ()
                if self.random:
                    ident.update(random=rand, seed=self.seed, draw=d)
                    seed = (self.seed, d)
                out.append(Run(_hash(ident)[:16], k, d, p, seed))
        return out

    def parameter_names(self) -> list[str]:
        """The grid's and the zip's paths, in that order."""
        return list(self.grid) + list(self.zipped)

    def network(self, doc: dict[str, Any]) -> Network:
        """The `masndo.Network` of a run's document, for the scenario's
        values of the loop parameters (the last few cached, by what those
        values depend on: draws of initial states or disturbances parse
        no new scenario)."""
        from masndo.io.scenario import parse_scenario
        cache = self.__dict__.setdefault("_networks", {})

        def values(table):
            return {k: v for k, v in table.items() if k in _VALUES} \
                if isinstance(table, dict) else table
        key = _hash({"protocol": doc.get("protocol"), "ndo": doc.get("ndo"),
                     "defaults": values(doc.get("defaults", {})),
                     "agents": [values(a) for a in doc.get("agents", [])]})
        if key not in cache:
            if len(cache) >= 16:
                cache.clear()
            cache[key] = parse_scenario(doc, origin=self.origin,
                                        base_dir=self.base_dir).network
        return cache[key]


#: the keys of a scenario's agent tables the loop parameters' values
#: come from (`Sweep.network`)
_VALUES = {"name", "model", "params", "C", "tau", "ndo", "Dhat0"}

#: the prefix of a sweep path that is a loop parameter, not the document's
PARAMS = "params."


def is_loop_param(path: str) -> bool:
    """True if sweep path `path` is a loop parameter (``params.C1``)."""
    return str(path).startswith(PARAMS)


def loop_param_names(net):
    """``(per-agent names, bare names)`` the loop of `net` takes (those
    with a value, `masndo.Network.parameter_values`)."""
    per, bare = [], []
    for i, agent in enumerate(net.names):
        for name in net.parameter_values(i):
            per.append(f"{agent}_{name}")
            if name not in bare:
                bare.append(name)
    return per, bare


def _targets(net, name):
    """``[(index, agent, bare name)]`` that loop parameter `name` (bare
    or ``<agent>_<name>``) sets in `net`."""
    out = []
    for i, agent in enumerate(net.names):
        have = net.parameter_values(i)
        if name in have:
            out.append((i, agent, name))
        elif name.startswith(f"{agent}_") and \
                name[len(agent) + 1:] in have:
            out.append((i, agent, name[len(agent) + 1:]))
    return out


def _sample(kind, arg, rng):
    """One value of ``uniform``, ``normal`` or ``choice``."""
    if kind == "uniform":
        return float(rng.uniform(arg[0], arg[1]))
    if kind == "normal":
        return float(rng.normal(arg[0], arg[1]))
    return copy.deepcopy(arg[int(rng.integers(len(arg)))])


def _hash(obj):
    return hashlib.sha256(json.dumps(obj, sort_keys=True,
                                     default=_jsonable).encode()).hexdigest()


def _jsonable(v):
    if isinstance(v, (np.floating, np.integer)):
        return v.item()
    if isinstance(v, np.ndarray):
        return v.tolist()
    raise TypeError(f"not serialisable: {v!r}")


def load_sweep(path: str | os.PathLike[str]) -> Sweep:
    """Read and check a sweep file; refuses it with every problem listed
    (before any run).

    Parameters
    ----------
    path : str or path-like
        The sweep file (TOML, module docstring); its ``scenario`` path is
        relative to the file's folder.

    Returns
    -------
    Sweep
        The checked sweep, its `origin` the path and its name the file's
        stem unless ``[sweep]`` names it.

    Raises
    ------
    SweepError
        If the file is missing, unreadable or not valid TOML, or lists
        every problem of its tables, paths and runs' scenarios
        (`parse_sweep`).

    Examples
    --------
    >>> from pathlib import Path
    >>> from masndo.studies.sweeps import load_sweep
    >>> _ = Path("taus.toml").write_text('''
    ... [sweep]
    ... scenario = "paper"
    ... [grid]
    ... "defaults.tau" = { start = 0.01, stop = 0.05, num = 3 }
    ... ''')
    >>> sweep = load_sweep("taus.toml")
    >>> sweep.name, sweep.grid
    ('taus', {'defaults.tau': [0.01, 0.03, 0.05]})
    >>> load_sweep("missing.toml")
    Traceback (most recent call last):
    ...
    masndo.studies.sweeps.spec.SweepError: missing.toml: no such sweep file
    """
    from masndo.io.scenario import read_toml
    data = read_toml(path, SweepError, "sweep file")
    return parse_sweep(data, origin=str(path), base_dir=Path(path).parent)


def parse_sweep(data: Mapping[str, Any], origin: str = "<sweep>",
                base_dir: str | os.PathLike[str] = ".") -> Sweep:
    """A `Sweep` from a parsed sweep file's dict.

    Every problem of the file is listed in one `SweepError`: those of each
    table, of each path (once, however many runs it is in) and of the
    runs' scenarios (each problem once, with the runs it is found in;
    the scenarios of the first `CHECK_POINTS` grid/zip points are
    parsed).

    Parameters
    ----------
    data : mapping
        The sweep file's tables (``sweep``, ``simulation``, ``grid``,
        ``zip``, ``random``; module docstring).
    origin : str, optional
        Where `data` came from, for messages; the sweep's name unless
        ``[sweep]`` names it is its stem.
    base_dir : str or path-like, optional
        The folder a ``scenario`` path is relative to (a shipped
        scenario's name is taken when no such file is there).

    Returns
    -------
    Sweep
        The checked sweep.

    Raises
    ------
    SweepError
        Listing every problem of the file.

    Examples
    --------
    >>> from masndo.studies.sweeps import parse_sweep
    >>> sweep = parse_sweep({"sweep": {"scenario": "paper"},
    ...                      "grid": {"params.C1": [20.0, 40.0]}})
    >>> [run.params for run in sweep.runs()]
    [{'params.C1': 20.0}, {'params.C1': 40.0}]
    >>> parse_sweep({"sweep": {"scenario": "paper"},
    ...              "grid": {"defaults.CC": [1.0]}})
    Traceback (most recent call last):
    ...
    masndo.studies.sweeps.spec.SweepError: <sweep>: invalid sweep file ...
      - in the run with {"defaults.CC": 1.0}, draw 0, the scenario: ...
    """
    from masndo.io.scenario import SHIPPED, read_toml, shipped_scenario
    p = Problems(origin, SweepError, "sweep file")
    for k in sorted(set(data) - _TOP):
        p.unknown(k, k, _TOP, what="table")
    head = p.table(data, "sweep")
    p.keys(head, "sweep", _SWEEP)
    base_dir = Path(base_dir)
    scen = head.get("scenario")
    base: Any = None              # a dict once read (else refused below)
    if not isinstance(scen, str) or not scen:
        p.add("sweep.scenario", "must name a shipped scenario or a scenario "
              "file", scen if scen is not None else MISSING,
              f"e.g. scenario = \"paper\" (shipped: {list(SHIPPED)})")
    else:
        path = base_dir / scen
        if scen in SHIPPED and not path.exists():
            path = shipped_scenario(scen)
        try:
            base = read_toml(path, SweepError, "scenario file")
            base_dir = Path(path).parent
        except SweepError as exc:
            p.add("sweep.scenario", f"must be a readable scenario file "
                  f"({exc})", scen, f"give a scenario file's path relative "
                  f"to the sweep file, or one of {list(SHIPPED)}")
    seed = p.integer("sweep.seed", head.get("seed", 0), 0, "e.g. seed = 0")
    draws = p.integer("sweep.draws", head.get("draws", 1), 1,
                      "e.g. draws = 20")
    if "name" in head and not isinstance(head["name"], str):
        p.add("sweep.name", "must be a string (the sweep's name in its "
              "report)", head["name"], "e.g. name = \"gains\"")
    engine = head.get("engine", "auto")
    if engine not in _ENGINES:
        p.choice("sweep.engine", engine, _ENGINES, "e.g. engine = \"fused\"")
    batch = p.integer("sweep.batch", head.get("batch", 10), 1,
                      "e.g. batch = 10")
    sim = p.table(data, "simulation")
    if not _plain(p, sim, "simulation"):
        sim = {}
    grid = _ranges(p.table(data, "grid"), "grid", p)
    zipped = _ranges(p.table(data, "zip"), "zip", p, unique=False)
    lengths = {len(v) for v in zipped.values()}
    if len(lengths) > 1:
        p.add("zip", "lists must have equal lengths",
              {k: len(v) for k, v in zipped.items()},
              "give every zip parameter as many values")
        zipped = {}
    elif zipped:
        rows = [_canonical(list(row)) for row in zip(*zipped.values())]
        if len(set(rows)) < len(rows):
            p.add("zip", "has repeated rows (they would be the same runs)",
                  sorted({r for r in rows if rows.count(r) > 1}),
                  "give each combination once")
    both = sorted(set(grid) & set(zipped))
    if both:
        p.add("zip", "must not vary a parameter of grid (vary it in grid "
              "or in zip, not both)", both, "keep it in one table")
    random = p.table(data, "random")
    random = {path: dist for path, dist in random.items()
              if _check_distribution(f"random.{path}", dist, p)}
    if not data.get("random") and draws is not None and draws != 1:
        p.add("sweep.draws", "must be 1 without [random] (draws repeat the "
              "random draws)", head.get("draws"),
              "add a [random] table, or remove draws")
    if data.get("random") and "draws" not in head:
        p.add("sweep.draws", "is required with [random]", MISSING,
              "say how many draws per point, e.g. draws = 20")
    sweep = Sweep(base=base, base_dir=base_dir, scenario=scen,
                  simulation=dict(sim), grid=grid, zipped=zipped,
                  random=dict(random), seed=seed or 0, draws=draws or 1,
                  engine=engine if engine in _ENGINES else "auto",
                  batch=batch or 1,
                  name=head["name"] if isinstance(head.get("name"), str)
                  else Path(origin).stem,
                  origin=origin)
    if base is not None:
        _check_paths(sweep, p)
    p.raise_if_any()
    return sweep


def _not_plain(v, where):
    """``[(where, value)]`` for each value in `v` (nested in lists and
    tables) that a scenario cannot hold: anything but a number, string,
    true/false, list or table (e.g. a TOML date)."""
    if isinstance(v, list):
        return [bad for k, e in enumerate(v)
                for bad in _not_plain(e, f"{where}[{k}]")]
    if isinstance(v, dict):
        return [bad for k, e in v.items()
                for bad in _not_plain(e, f"{where}.{k}")]
    if isinstance(v, (bool, int, float, str)):
        return []
    return [(where, v)]


def _plain(p, v, where):
    """True if `v` is `_not_plain` nowhere; else each value added to
    `p` as a problem."""
    bad = _not_plain(v, where)
    for at, value in bad:
        p.add(at, "must be a number, a string, true/false, a list or a "
              "table (a scenario holds no dates or times)", value,
              "write the value as a number or a string")
    return not bad


def _canonical(v):
    """`v` as JSON with numbers as floats (1 and 1.0 are one value)."""
    if isinstance(v, list):
        return json.dumps([float(e) if is_number(e) else e for e in v],
                          sort_keys=True)
    return json.dumps(float(v) if is_number(v) else v, sort_keys=True)


def _ranges(table, where, p, unique=True):
    out = {}
    for path, spec in table.items():
        key = f"{where}.{path}"
        if isinstance(spec, list):
            vals = spec
        elif isinstance(spec, dict) and not set(spec) & _RANGE_KEYS:
            p.add(key, "is a table, not values: an unquoted dotted path "
                  "makes nested tables", sorted(spec),
                  f"quote the path: \"{path}.{next(iter(spec), '...')}\" = "
                  f"[...]")
            continue
        elif isinstance(spec, dict):
            vals = _range(key, spec, p)
            if vals is None:
                continue
        else:
            p.add(key, "must be a list of values or a range table", spec,
                  "e.g. [1, 2, 3] or { start = 1, stop = 3, num = 3 }")
            continue
        if not vals:
            p.add(key, "must not be empty", spec, "give at least one value")
            continue
        if not _plain(p, vals, key):
            continue
        canon = [_canonical(v) for v in vals]
        if unique and len(set(canon)) < len(canon):
            dup = sorted({c for c in canon if canon.count(c) > 1})
            p.add(key, "has repeated values (they would be the same run)",
                  dup, "give each value once")
            continue
        out[path] = vals
    return out


_RANGE_EXAMPLE = "e.g. { start = 0.01, stop = 0.05, num = 5 }"


def _range(key, spec, p):
    keys = set(spec)
    if keys - _RANGE_KEYS or not {"start", "stop"} <= keys:
        return p.add(key, "must be a range: start and stop, and num or "
                     "step", spec, _RANGE_EXAMPLE)
    a = p.number(f"{key}.start", spec["start"], fix=_RANGE_EXAMPLE)
    b = p.number(f"{key}.stop", spec["stop"], fix=_RANGE_EXAMPLE)
    if a is None or b is None:
        return None
    a, b = spec["start"], spec["stop"]
    if ("num" in keys) == ("step" in keys):
        return p.add(key, "must give exactly one of num and step", spec,
                     "e.g. num = 5")
    if "num" in keys:
        n = p.integer(f"{key}.num", spec["num"], 1, "e.g. num = 5")
        if n is None:
            return None
        if n == 1 and a != b:
            return p.add(key, "must have start = stop with num = 1", spec,
                         "give num >= 2, or one value as a list")
        if not isinstance(spec.get("log", False), bool):
            return p.add(f"{key}.log", "must be true or false", spec["log"],
                         "e.g. log = true")
        if spec.get("log"):
            if a <= 0 or b <= 0:
                return p.add(key, "must have start, stop > 0 with log = "
                             "true", spec, "use positive ends or drop log")
            return [float(v) for v in np.geomspace(a, b, n)]
        return [float(v) for v in np.linspace(a, b, n)]
    step = spec["step"]
    if spec.get("log"):
        return p.add(key, "must not have log with step (log goes with num)",
                     spec, "e.g. { start = 0.01, stop = 1.0, num = 5, "
                     "log = true }")
    if not is_number(step) or step == 0 or (b - a) / step < 0:
        return p.add(f"{key}.step", "must be a finite number going from "
                     "start towards stop", step,
                     "e.g. step = 0.01 for start < stop")
    n = int(math.floor((b - a) / step * (1 + 1e-12))) + 1
    if all(isinstance(v, int) for v in (a, b, step)):
        return [a + k * step for k in range(n)]            # integers stay
    return [float(f"{a + k * step:.12g}") for k in range(n)]


def _check_distribution(key, dist, p):
    """True if `dist` is one valid distribution; else the problem added."""
    ok = isinstance(dist, dict) and len(dist) == 1 and \
        set(dist) <= _DISTRIBUTIONS
    if not ok:
        name = next(iter(dist)) if isinstance(dist, dict) and dist else None
        p.add(key, f"must be one distribution of {sorted(_DISTRIBUTIONS)}",
              dist, "e.g. { uniform = [0.5, 1.5] }",
              suggestions=close_matches(name, _DISTRIBUTIONS))
        return False
    (kind, arg), = dist.items()
    before = len(p)
    if kind == "choice":
        if not isinstance(arg, list) or not arg:
            p.add(f"{key}.choice", "must be a non-empty list", arg,
                  "e.g. { choice = [1, 2] }")
        else:
            _plain(p, arg, f"{key}.choice")
    elif kind == "perturb":
        # the one number check, with its fixes ("without quotes")
        p.number(f"{key}.perturb", arg, nonnegative=True,
                 fix="a standard deviation, e.g. { perturb = 0.05 }")
    elif not (isinstance(arg, list) and len(arg) == 2):
        p.add(f"{key}.{kind}", "must be two finite numbers", arg,
              f"e.g. {{ {kind} = [0.5, 1.5] }}")
    elif not all([p.number(f"{key}.{kind}[{i}]", v,
                           fix=f"e.g. {{ {kind} = [0.5, 1.5] }}") is not None
                  for i, v in enumerate(arg)]):
        pass
    elif kind == "normal" and arg[1] < 0:
        p.add(f"{key}.normal", "must be [mean, std] with std >= 0", arg,
              "e.g. { normal = [0.0, 0.1] }")
    elif kind != "normal" and arg[0] > arg[1]:
        p.add(f"{key}.{kind}", "must be [low, high] with low <= high", arg,
              "swap them")
    return len(p) == before


def _check_paths(sweep, p):
    """Add to `p`, before any run: a path that selects nothing in the base
    scenario; a random value drawn over a grid or zip value; scale, shift
    or perturb where there is no number; and each problem of the points'
    scenarios (every grid/zip point, up to `CHECK_POINTS`, at draw 0, the
    paths with a problem left out) or that the engine cannot run, once
    with the runs it is found in."""
    from masndo.io.scenario import parse_scenario, _fusable
    placed = []                       # (where.path, kind, locations)
    broken = {"grid": set(), "zip": set(), "random": set()}
    for where, table in (("grid", sweep.grid), ("zip", sweep.zipped),
                         ("random", sweep.random)):
        for path in table:
            if is_loop_param(path):
                continue                  # _check_loop_params
            try:
                found = _select(sweep.base, path, create=True, full=True)
            except SweepError as exc:
                p.add(f"{where}.{path}", exc.problems[0])
                broken[where].add(path)
                continue
            targets = [(parent, k) for parent, k, _ in found]
            locs = {loc for _, _, loc in found}
            kind = next(iter(table[path])) if where == "random" else None
            for other, okind, olocs in placed:
                if not _overlap(locs, olocs):
                    continue
                around = kind in ("scale", "shift", "perturb") and \
                    okind is None and all(any(_inside(a, b) for b in olocs)
                                          for a in locs & olocs or locs)
                if around:            # varies around a grid/zip value
                    continue
                p.add(f"{where}.{path}", f"and `{other}` set the same "
                      f"values (one path inside or equal to the other), so "
                      f"a row would show values the run did not use",
                      fix="vary each value in one place (scale, shift or "
                      "perturb may vary around a grid or zip value)")
                broken[where].add(path)
            placed.append((f"{where}.{path}", kind, locs))
            if where != "random":
                continue
            for parent, k in targets:
                present = isinstance(parent, list) or k in parent
                cur = parent[k] if present else None
                if kind == "scale" and not present:
                    p.add(f"random.{path}", f"scale needs a value to "
                          f"scale, and `{k}` is not set there",
                          fix="set it in the scenario or draw it with "
                          "uniform", suggestions=close_matches(
                              k, [str(x) for x in parent]))
                    broken[where].add(path)
                    break
                if kind in ("scale", "shift", "perturb") and present and \
                        not is_number(cur):
                    p.add(f"random.{path}", f"{kind} needs a number there",
                          cur, "select numbers (e.g. end the path with .* "
                          "for a list)")
                    broken[where].add(path)
                    break
    if any(is_loop_param(path) for table in (sweep.grid, sweep.zipped,
                                             sweep.random) for path in table):
        _check_loop_params(sweep, p, broken)
    good = dataclasses.replace(sweep, **{
        attr: {k: v for k, v in getattr(sweep, attr).items()
               if k not in broken[where]}
        for attr, where in (("grid", "grid"), ("zipped", "zip"),
                            ("random", "random"))})
    seen, checked = set(), []
    for run in good.runs():
        if run.point not in seen and len(checked) < CHECK_POINTS:
            seen.add(run.point)
            checked.append(run)
    found = {}                         # (where, rule) -> [problem, labels]
    for run in checked:
        label = json.dumps(run.params, default=str)
        try:
            doc, _, params = run.inputs(good)
            sc = parse_scenario(doc, origin=sweep.origin,
                                base_dir=sweep.base_dir)
            problems = _param_problems(sc.network, params)
            if good.engine == "fused" and (sc.sampling or not
                                           _fusable(sc.network)):
                problems = [
                    f"engine = \"fused\" runs native plants with linear NDO "
                    f"gains in the continuous loop, and this scenario has "
                    f"{'[sampling]' if sc.sampling else 'swapped plants or nonlinear NDO gains'}; "
                    f"use engine = \"auto\" or \"interconnect\""] + problems
        except MasndoError as exc:
            problems = getattr(exc, "problems", None) or [str(exc)]
        for prob in problems:
            group = (getattr(prob, "where", None), getattr(prob, "rule",
                                                             prob))
            found.setdefault(group, [prob, []])[1].append(label)
    for prob, labels in found.values():
        if len(labels) == len(checked) and len(checked) > 1:
            runs = f"every run ({len(labels)})"
        elif len(labels) == 1:
            runs = f"the run with {labels[0]}"
        else:
            runs = f"{len(labels)} runs, e.g. the run with {labels[0]}"
        p.add(None, f"in {runs}, draw 0, the scenario: {prob}")


def _param_problems(net, params):
    """The problems of loop parameters `params` in `net`'s loop (the
    values each agent takes), as strings."""
    from masndo.errors import SettingsError
    from masndo.protocols.params import check_params
    if not params:
        return []
    out = []
    try:
        check_params(net.names, [net.definition(i) for i in
                                 range(len(net.agents))], params)
        for i in range(len(net.agents)):
            try:
                net.parameter_values(i, params)
            except SettingsError as exc:
                out += list(exc.problems)        # "agent A1: ..."
    except SettingsError as exc:
        out += list(exc.problems)
    return out


def _chain(name):
    """Where loop parameter `name` (bare) is in an agent's table of a
    scenario document: keys, level indices (None: any index)."""
    import re
    m = re.fullmatch(r"(C|tau|L|p|Dhat0)(\d+)", name)
    if m is None:                              # a model parameter
        return ["params", name]
    key, q = m.group(1), int(m.group(2)) - 1
    if key in ("L", "p"):
        return ["ndo", q, key]
    return [key, None if key == "Dhat0" else q]


def _sets_param(path, agent, name):
    """True if document path `path` may set loop parameter `name` of
    `agent` (None: every agent): the path ends at or above its value in
    ``defaults`` or ``agents``, or selects it."""
    parts = _split(path)
    if not parts:
        return False
    if parts[0] == "defaults" or parts[0] == "*":
        rest = parts[1:]
    elif parts[0] == "agents":
        if len(parts) > 1 and agent is not None and parts[1] not in (
                "*", agent) and not parts[1].isdigit():
            return False
        rest = parts[2:]
    else:
        return False
    for key in _chain(name):
        if not rest:
            return True
        head, rest = rest[0], rest[1:]
        if head == "*" or key is None:
            continue
        if head != str(key):
            return False
    return True


def _check_loop_params(sweep, p, broken):
    """Add to `p` the problems of the ``params.`` paths (and mark them in
    `broken`): a name the base scenario's loop does not have (with close
    matches); a bare and a per-agent name of one parameter; a document
    path setting the same value; the same name set twice (other than
    scale, shift or perturb around a grid or zip value)."""
    from masndo.io.scenario import parse_scenario
    doc = copy.deepcopy(sweep.base)       # its loop: no [simulation]
    try:
        net = parse_scenario(doc, origin=sweep.origin,
                             base_dir=sweep.base_dir).network
        per, bare = loop_param_names(net)
    except MasndoError:
        return                           # the points' check reports it
    tables = (("grid", sweep.grid), ("zip", sweep.zipped),
              ("random", sweep.random))
    named = []                            # (where, path, agent, bare name)
    for where, table in tables:
        for path in table:
            if not is_loop_param(path):
                continue
            name = path[len(PARAMS):]
            if name in bare:
                named.append((where, path, None, name))
            elif name in per:
                agent, base = name.split("_", 1)
                named.append((where, path, agent, base))
            else:
                broken[where].add(path)
                p.add(f"{where}.{path}", f"is not a parameter of the loop "
                      f"of {sweep.scenario!r}: a loop parameter is "
                      f"`params.<name>`, a gain or model parameter for "
                      f"every agent ({', '.join(bare)}), or "
                      f"`params.<agent>_<name>` for one (e.g. "
                      f"`params.{per[0] if per else 'A1_C1'}`)", name,
                      "check the name (`masndo.Network.parameter_values`"
                      " lists an agent's)",
                      suggestions=close_matches(name, bare + per))
    for k, (where, path, agent, base) in enumerate(named):
        for where2, path2, agent2, base2 in named[k + 1:]:
            if base2 != base or (agent is not None and agent2 is not None
                                 and agent != agent2):
                continue
            around = path == path2 and where2 == "random" and \
                where != "random" and next(iter(sweep.random[path2])) in (
                    "scale", "shift", "perturb")
            if around:
                continue
            p.add(f"{where2}.{path2}", f"and `{where}.{path}` set the same "
                  f"loop parameter ({base} of "
                  f"{agent or agent2 or 'every agent'})",
                  fix="set it in one place, by one name (scale, shift or "
                  "perturb may vary around a grid or zip value of the "
                  "same path)")
            broken[where2].add(path2)
        for where2, table in tables:
            for path2 in table:
                if not is_loop_param(path2) and \
                        _sets_param(path2, agent, base):
                    p.add(f"{where}.{path}", f"and `{where2}.{path2}` set "
                          f"the same value ({base} of "
                          f"{agent or 'every agent'}: the document's, and "
                          f"the loop parameter over it), so a row would "
                          f"show a value the run did not use",
                          fix="vary it in one place: the document path or "
                          "the `params.` path")
                    broken[where].add(path)


#: grid/zip points whose scenario is parsed before a sweep starts
CHECK_POINTS = 256


def _inside(a, b):
    """Location `a` is `b` or inside it."""
    return a[:len(b)] == b


def _overlap(la, lb):
    return any(_inside(a, b) or _inside(b, a) for a in la for b in lb)


def _split(path):
    return [p for p in str(path).split(".") if p != ""]


def _agent_name(entry, i):
    """The name of the `i`-th ``[[agents]]`` entry: its ``name``, or
    ``A<i+1>`` without one, as the scenario parser names it (None for an
    entry that is not a table)."""
    return entry.get("name", f"A{i + 1}") if isinstance(entry, dict) \
        else None


def _where(doc, loc):
    """The concrete location `loc` (keys and indices) as a path, an agent
    by its name (``agents.A2``, `_agent_name`)."""
    parts = list(loc)
    if len(parts) >= 2 and parts[0] == "agents" and isinstance(parts[1], int):
        agents = doc.get("agents") if isinstance(doc, dict) else None
        if isinstance(agents, list) and parts[1] < len(agents):
            name = _agent_name(agents[parts[1]], parts[1])
            parts[1] = name if isinstance(name, str) else \
                _agent_name({}, parts[1])
    return ".".join(map(str, parts))


def _select(doc, path, create=False, full=False, make=False):
    """``[(container, key)]`` that `path` selects in `doc`; with
    `create`, a missing last key of a table is allowed (the scenario
    parser then decides whether it is valid), and so is a missing table
    of `_NEW_TABLES` in ``<table>.<key>`` (an empty table, put into `doc`
    with `make`).  With `full`, ``[(container, key, location)]``, the
    location the concrete path (a tuple of keys and indices)."""
    parts = _split(path)
    if not parts:
        raise SweepError("is an empty path")
    level = [(None, None, doc, ())]
    for depth, part in enumerate(parts):
        last = depth == len(parts) - 1
        nxt = []
        for _, _, node, loc in level:
            if isinstance(node, dict):
                if part == "*":
                    nxt += [(node, k, v, loc + (k,)) for k, v in node.items()]
                elif part in node:
                    nxt.append((node, part, node[part], loc + (part,)))
                elif last and create:
                    nxt.append((node, part, None, loc + (part,)))
                elif create and depth == 0 and len(parts) == 2 and \
                        part in _NEW_TABLES and parts[1] != "*":
                    table = {}
                    if make:
                        node[part] = table
                    nxt.append((node, part, table, loc + (part,)))
                else:
                    sugg = close_matches(part, node)
                    lacking = [_where(doc, lc) for _, _, nd, lc in level
                               if not (isinstance(nd, dict) and part in nd)]
                    if len(lacking) < len(level):     # a `*` met some
                        raise SweepError(
                            f"reaches only some of the {len(level)} "
                            f"entries `{'.'.join(parts[:depth])}` selects: "
                            f"no `{part}` in {', '.join(lacking[:10])}"
                            + (" ..." if len(lacking) > 10 else "")
                            + f" ({_where(doc, loc)} has {sorted(node)}); "
                            f"a path with `*` must exist in every entry it "
                            f"selects: give `{part}` to each of them, or "
                            f"name the entries instead of `*`")
                    raise SweepError(
                        f"selects nothing: no `{part}` in "
                        f"{'.'.join(parts[:depth]) or 'the scenario'} (it "
                        f"has {sorted(node)})"
                        + (f"; did you mean `{sugg[0]}`?" if sugg else "")
                        + "; check the path")
            elif isinstance(node, list):
                if part == "*":
                    nxt += [(node, i, v, loc + (i,))
                            for i, v in enumerate(node)]
                elif parts[depth - 1:depth] == ["agents"] and not \
                        part.lstrip("-").isdigit():
                    names = [_agent_name(v, i) for i, v in enumerate(node)]
                    hits = [(node, i, v, loc + (i,)) for i, v in enumerate(node)
                            if names[i] == part]
                    if not hits:
                        sugg = close_matches(part, [n for n in names if n])
                        raise SweepError(
                            f"selects nothing: no agent named `{part}` "
                            f"(agents: {names})"
                            + (f"; did you mean `{sugg[0]}`?" if sugg else "")
                            + "; check the path")
                    nxt += hits
                elif part.isdigit() and int(part) < len(node):
                    nxt.append((node, int(part), node[int(part)],
                                loc + (int(part),)))
                else:
                    raise SweepError(
                        f"selects nothing: `{part}` is not an index of "
                        f"{'.'.join(parts[:depth])} (a list of "
                        f"{len(node)}); use 0..{len(node) - 1} or *")
            else:
                raise SweepError(f"selects nothing: `{'.'.join(parts[:depth])}`"
                                 f" is a value, not a table or list; shorten "
                                 f"the path")
        level = nxt
    if not level:
        raise SweepError("selects nothing; check the path")
    if full:
        return [(parent, key, loc) for parent, key, _, loc in level]
    return [(parent, key) for parent, key, _, _ in level]


def _assign(doc, path, value):
    for parent, key in _select(doc, path, create=True, make=True):
        parent[key] = copy.deepcopy(value)


def _draw(doc, path, dist, rng):
    """Draw `dist` for every element `path` selects, in place; returns the
    values set."""
    (kind, arg), = dist.items()
    out = []
    for parent, key in _select(doc, path, create=True, make=True):
        cur = parent[key] if (isinstance(parent, list) or key in parent) \
            else 0.0
        if kind == "uniform":
            v = float(rng.uniform(arg[0], arg[1]))
        elif kind == "normal":
            v = float(rng.normal(arg[0], arg[1]))
        elif kind == "choice":
            v = copy.deepcopy(arg[int(rng.integers(len(arg)))])
        elif kind == "scale":
            v = float(cur) * float(rng.uniform(arg[0], arg[1]))
        elif kind == "shift":
            v = float(cur) + float(rng.uniform(arg[0], arg[1]))
        else:                                   # perturb
            v = float(cur) + float(rng.normal(0.0, arg))
        parent[key] = v
        out.append(v)
    return out
