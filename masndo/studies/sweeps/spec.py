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

A parameter is a path into the scenario file's document: table keys,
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

import copy
import hashlib
import itertools
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from masndo.errors import MasndoError, ScenarioError

__all__ = ["Sweep", "Run", "load_sweep", "parse_sweep", "SweepError"]

_TOP = {"sweep", "simulation", "grid", "zip", "random"}
_SWEEP = {"scenario", "seed", "draws", "engine", "batch", "name"}
_DISTRIBUTIONS = {"uniform", "normal", "choice", "scale", "shift", "perturb"}
_RANGE_KEYS = {"start", "stop", "num", "step", "log"}
_ENGINES = ("auto", "interconnect", "fused")


class SweepError(ScenarioError):
    """A sweep file that cannot be run, with every problem listed."""


@dataclass(frozen=True)
class Run:
    """One run of a sweep: ``run_id`` (a stable hash), ``point`` (index of
    its grid/zip combination), ``draw`` (its Monte Carlo draw, 0 without
    draws), ``params`` (grid and zip values by path) and ``seed`` (the
    entropy its draws come from)."""

    run_id: str
    point: int
    draw: int
    params: dict
    seed: tuple = ()          # (sweep seed, draw): with each path's hash

    def document(self, sweep):
        """The run's scenario document, and what was drawn (path ->
        list of values)."""
        doc = copy.deepcopy(sweep.base)
        doc.setdefault("simulation", {}).update(sweep.simulation)
        for path, value in self.params.items():
            _assign(doc, path, value)
        drawn = {}
        for path, dist in sweep.random.items():
            # one stream per path: the draws do not depend on the order
            # of [random] or on the other paths; and not on the point, so
            # every grid point sees the same draws (common random numbers)
            rng = np.random.default_rng(np.random.SeedSequence(
                list(self.seed) + [int(_hash(path)[:12], 16)]))
            drawn[path] = _draw(doc, path, dist, rng)
        return doc, drawn


@dataclass
class Sweep:
    """A parsed sweep file; `runs()` lists its runs."""

    base: dict
    base_dir: Path
    scenario: str
    simulation: dict = field(default_factory=dict)
    grid: dict = field(default_factory=dict)
    zipped: dict = field(default_factory=dict)
    random: dict = field(default_factory=dict)
    seed: int = 0
    draws: int = 1
    engine: str = "auto"
    batch: int = 10
    name: str = "sweep"
    origin: str = "<sweep>"

    @property
    def key(self):
        """A hash of everything that defines the runs and their results
        (`batch` included: a fused batch's tolerances depend on its
        size, `masndo.fast.batch`)."""
        return _hash({"base": self.base, "simulation": self.simulation,
                      "grid": self.grid, "zip": self.zipped,
                      "random": self.random, "seed": self.seed,
                      "draws": self.draws, "engine": self.engine,
                      "batch": self.batch})[:16]

    def points(self):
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

    def runs(self):
        """Every run, in order: points, then draws."""
        base = _hash({"base": self.base, "simulation": self.simulation,
                      "engine": self.engine})
        rand = _hash(self.random)
        out = []
        for k, p in enumerate(self.points()):
            for d in range(self.draws if self.random else 1):
                ident = {"base": base, "params": p}
                seed = ()
                if self.random:
                    ident.update(random=rand, seed=self.seed, draw=d)
                    seed = (self.seed, d)
                out.append(Run(_hash(ident)[:16], k, d, p, seed))
        return out

    def parameter_names(self):
        return list(self.grid) + list(self.zipped)


def _hash(obj):
    return hashlib.sha256(json.dumps(obj, sort_keys=True,
                                     default=_jsonable).encode()).hexdigest()


def _jsonable(v):
    if isinstance(v, (np.floating, np.integer)):
        return v.item()
    if isinstance(v, np.ndarray):
        return v.tolist()
    raise TypeError(f"not serialisable: {v!r}")


def load_sweep(path):
    """Read and check a sweep file; refuses it with every problem listed
    (before any run)."""
    from masndo.io.scenario import read_toml
    data = read_toml(path, SweepError, "sweep file")
    return parse_sweep(data, origin=str(path), base_dir=Path(path).parent)


def parse_sweep(data, origin="<sweep>", base_dir="."):
    """A `Sweep` from a parsed sweep file's dict."""
    from masndo.io.scenario import SHIPPED, read_toml, shipped_scenario
    problems = []

    def bad(key, rule, found, fix):
        problems.append(f"`{key}`: {rule}, got {found!r}; {fix}")

    for k in sorted(set(data) - _TOP):
        bad(k, f"unknown table (known: {sorted(_TOP)})", k,
            "remove it or fix its name")
    head = data.get("sweep", {})
    for k in sorted(set(head) - _SWEEP):
        bad(f"sweep.{k}", f"unknown key (known: {sorted(_SWEEP)})", k,
            "remove it or fix its name")
    base_dir = Path(base_dir)
    scen = head.get("scenario")
    base = None
    if not isinstance(scen, str) or not scen:
        bad("sweep.scenario", "must name a shipped scenario or a scenario "
            "file", scen, f"e.g. scenario = \"paper\" (shipped: "
            f"{list(SHIPPED)})")
    else:
        path = base_dir / scen
        if scen in SHIPPED and not path.exists():
            path = shipped_scenario(scen)
        try:
            base = read_toml(path, SweepError, "scenario file")
            base_dir = Path(path).parent
        except SweepError as exc:
            bad("sweep.scenario", str(exc), scen,
                f"give a scenario file's path relative to the sweep file, "
                f"or one of {list(SHIPPED)}")
    seed = head.get("seed", 0)
    if not isinstance(seed, int) or isinstance(seed, bool) or seed < 0:
        bad("sweep.seed", "must be an integer >= 0", seed, "e.g. seed = 0")
    draws = head.get("draws", 1)
    if not isinstance(draws, int) or isinstance(draws, bool) or draws < 1:
        bad("sweep.draws", "must be an integer >= 1", draws,
            "e.g. draws = 20")
    engine = head.get("engine", "auto")
    if engine not in _ENGINES:
        bad("sweep.engine", f"must be one of {list(_ENGINES)}", engine,
            "e.g. engine = \"fused\"")
    batch = head.get("batch", 10)
    if not isinstance(batch, int) or isinstance(batch, bool) or batch < 1:
        bad("sweep.batch", "must be an integer >= 1", batch, "e.g. batch = 10")
    sim = data.get("simulation", {})
    if not isinstance(sim, dict):
        bad("simulation", "must be a table", sim, "e.g. [simulation]")
        sim = {}
    grid = _ranges(data.get("grid", {}), "grid", bad)
    zipped = _ranges(data.get("zip", {}), "zip", bad, unique=False)
    lengths = {len(v) for v in zipped.values()}
    if len(lengths) > 1:
        bad("zip", "lists must have equal lengths",
            {k: len(v) for k, v in zipped.items()},
            "give every zip parameter as many values")
    elif zipped:
        rows = [json.dumps([float(v) if _is_num(v) else v for v in row],
                           sort_keys=True) for row in zip(*zipped.values())]
        if len(set(rows)) < len(rows):
            bad("zip", "has repeated rows (they would be the same runs)",
                sorted({r for r in rows if rows.count(r) > 1}),
                "give each combination once")
    both = sorted(set(grid) & set(zipped))
    if both:
        bad("zip", "a parameter may vary in grid or zip, not both", both,
            "keep it in one table")
    random = data.get("random", {})
    if not isinstance(random, dict):
        bad("random", "must be a table", random, "e.g. [random]")
        random = {}
    for path, dist in random.items():
        _check_distribution(f"random.{path}", dist, bad)
    if not random and head.get("draws", 1) != 1:
        bad("sweep.draws", "draws more than once only with [random]",
            head.get("draws"), "add a [random] table, or remove draws")
    if random and "draws" not in head:
        bad("sweep.draws", "is required with [random]", None,
            "say how many draws per point, e.g. draws = 20")
    if problems:
        raise SweepError(problems, header=f"{origin}:")
    sweep = Sweep(base=base, base_dir=base_dir, scenario=scen,
                  simulation=dict(sim), grid=grid, zipped=zipped,
                  random=dict(random), seed=seed, draws=draws,
                  engine=engine, batch=batch,
                  name=str(head.get("name", Path(origin).stem)),
                  origin=origin)
    _check_paths(sweep, origin)
    return sweep


def _ranges(table, where, bad, unique=True):
    if not isinstance(table, dict):
        bad(where, "must be a table of parameter = values", table,
            f"e.g. [{where}] \"defaults.tau\" = [0.01, 0.02]")
        return {}
    out = {}
    for path, spec in table.items():
        key = f"{where}.{path}"
        if isinstance(spec, list):
            vals = spec
        elif isinstance(spec, dict) and not set(spec) & _RANGE_KEYS:
            bad(key, "is a table, not values: an unquoted dotted path "
                "makes nested tables", sorted(spec),
                f"quote the path: \"{path}.{next(iter(spec), '...')}\" = "
                f"[...]")
            continue
        elif isinstance(spec, dict):
            vals = _range(key, spec, bad)
            if vals is None:
                continue
        else:
            bad(key, "must be a list of values or a range table", spec,
                "e.g. [1, 2, 3] or { start = 1, stop = 3, num = 3 }")
            continue
        if not vals:
            bad(key, "is empty", spec, "give at least one value")
            continue
        canon = [json.dumps(float(v) if _is_num(v) else v, sort_keys=True)
                 for v in vals]
        if unique and len(set(canon)) < len(canon):
            dup = sorted({c for c in canon if canon.count(c) > 1})
            bad(key, "has repeated values (they would be the same run)",
                dup, "give each value once")
            continue
        out[path] = vals
    return out


def _is_num(v):
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _range(key, spec, bad):
    keys = set(spec)
    num = lambda v: isinstance(v, (int, float)) and not isinstance(v, bool)
    if keys - {"start", "stop", "num", "step", "log"} or not {"start",
                                                              "stop"} <= keys:
        bad(key, "a range needs start and stop, and num or step", spec,
            "e.g. { start = 0.01, stop = 0.05, num = 5 }")
        return None
    a, b = spec["start"], spec["stop"]
    if not (num(a) and num(b)):
        bad(key, "start and stop must be numbers", spec,
            "e.g. { start = 0.01, stop = 0.05, num = 5 }")
        return None
    if ("num" in keys) == ("step" in keys):
        bad(key, "give exactly one of num and step", spec,
            "e.g. num = 5")
        return None
    if "num" in keys:
        n = spec["num"]
        if not isinstance(n, int) or isinstance(n, bool) or n < 1:
            bad(key, "num must be an integer >= 1", n, "e.g. num = 5")
            return None
        if n == 1 and a != b:
            bad(key, "num = 1 needs start = stop", spec,
                "give num >= 2, or one value as a list")
            return None
        if not isinstance(spec.get("log", False), bool):
            bad(key, "log must be true or false", spec["log"],
                "e.g. log = true")
            return None
        if spec.get("log"):
            if a <= 0 or b <= 0:
                bad(key, "a log range needs start, stop > 0", spec,
                    "use positive ends or drop log")
                return None
            return [float(v) for v in np.geomspace(a, b, n)]
        return [float(v) for v in np.linspace(a, b, n)]
    step = spec["step"]
    if spec.get("log"):
        bad(key, "log goes with num, not step", spec,
            "e.g. { start = 0.01, stop = 1.0, num = 5, log = true }")
        return None
    if not num(step) or step == 0 or (b - a) / step < 0:
        bad(key, "step must be a number going from start towards stop",
            step, "e.g. step = 0.01 for start < stop")
        return None
    n = int(math.floor((b - a) / step * (1 + 1e-12))) + 1
    if all(isinstance(v, int) for v in (a, b, step)):
        return [a + k * step for k in range(n)]            # integers stay
    return [float(f"{a + k * step:.12g}") for k in range(n)]


def _check_distribution(key, dist, bad):
    ok = isinstance(dist, dict) and len(dist) == 1 and \
        set(dist) <= _DISTRIBUTIONS
    if not ok:
        bad(key, f"must be one distribution of {sorted(_DISTRIBUTIONS)}",
            dist, "e.g. { uniform = [0.5, 1.5] }")
        return
    (kind, arg), = dist.items()
    num = lambda v: isinstance(v, (int, float)) and not isinstance(v, bool)
    if kind == "choice":
        if not isinstance(arg, list) or not arg:
            bad(key, "choice needs a non-empty list", arg,
                "e.g. { choice = [1, 2] }")
    elif kind == "perturb":
        if not num(arg) or arg < 0:
            bad(key, "perturb needs a standard deviation >= 0", arg,
                "e.g. { perturb = 0.05 }")
    else:
        if not (isinstance(arg, list) and len(arg) == 2 and
                all(num(v) for v in arg)):
            bad(key, f"{kind} needs two numbers", arg,
                f"e.g. {{ {kind} = [0.5, 1.5] }}")
        elif kind == "normal" and arg[1] < 0:
            bad(key, "normal needs [mean, std] with std >= 0", arg,
                "e.g. { normal = [0.0, 0.1] }")
        elif kind != "normal" and arg[0] > arg[1]:
            bad(key, f"{kind} needs [low, high] with low <= high", arg,
                "swap them")


def _check_paths(sweep, origin):
    """Refuse, before any run: a path that selects nothing in the base
    scenario; a random value drawn over a grid or zip value; scale, shift
    or perturb where there is no number; and a point whose scenario does
    not parse (every grid/zip point, up to `CHECK_POINTS`, at draw 0) or
    that the engine cannot run."""
    from masndo.io.scenario import parse_scenario, _fusable
    problems = []
    placed = []                       # (where.path, kind, locations)
    for where, table in (("grid", sweep.grid), ("zip", sweep.zipped),
                         ("random", sweep.random)):
        for path in table:
            try:
                found = _select(sweep.base, path, create=True, full=True)
            except KeyError as exc:
                problems.append(f"`{where}.{path}`: {exc.args[0]}")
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
                problems.append(
                    f"`{where}.{path}` and `{other}` set the same values "
                    f"(one path inside or equal to the other), so a row "
                    f"would show values the run did not use; vary each "
                    f"value in one place (scale, shift or perturb may vary "
                    f"around a grid or zip value)")
            placed.append((f"{where}.{path}", kind, locs))
            if where != "random":
                continue
            for parent, k in targets:
                present = isinstance(parent, list) or k in parent
                cur = parent[k] if present else None
                if kind == "scale" and not present:
                    problems.append(
                        f"`random.{path}`: scale needs a value to scale, "
                        f"and `{k}` is not set there; set it in the "
                        f"scenario or draw it with uniform")
                    break
                if kind in ("scale", "shift", "perturb") and present and \
                        not _is_num(cur):
                    problems.append(
                        f"`random.{path}`: {kind} needs a number there, "
                        f"got {cur!r}; select numbers (e.g. end the path "
                        f"with .* for a list)")
                    break
    if problems:
        raise SweepError(problems, header=f"{origin}:")
    runs = sweep.runs()
    seen, checked = set(), []
    for run in runs:
        if run.point not in seen and len(checked) < CHECK_POINTS:
            seen.add(run.point)
            checked.append(run)
    for run in checked:
        label = json.dumps(run.params, default=str)
        try:
            doc, _ = run.document(sweep)
            sc = parse_scenario(doc, origin=f"{origin} (the run with "
                                f"{label})", base_dir=sweep.base_dir)
        except (KeyError, TypeError, ValueError, MasndoError) as exc:
            text = exc.args[0] if isinstance(exc, KeyError) else str(exc)
            problems.append(f"the run with {label}, draw 0: {text}")
            continue
        if sweep.engine == "fused" and (sc.sampling or not
                                        _fusable(sc.network)):
            problems.append(
                f"the run with {label}: engine = \"fused\" runs native "
                f"plants with linear NDO gains in the continuous loop, and "
                f"this scenario has "
                f"{'[sampling]' if sc.sampling else 'swapped plants or nonlinear NDO gains'}; "
                f"use engine = \"auto\" or \"interconnect\"")
    if problems:
        raise SweepError(
            problems, header=f"{origin}: runs whose scenario is not valid "
            f"(a parameter path the scenario does not know, or a value of "
            f"the wrong type or shape):")


#: grid/zip points whose scenario is parsed before a sweep starts
CHECK_POINTS = 256


def _inside(a, b):
    """Location `a` is `b` or inside it."""
    return a[:len(b)] == b


def _overlap(la, lb):
    return any(_inside(a, b) or _inside(b, a) for a in la for b in lb)


def _split(path):
    return [p for p in str(path).split(".") if p != ""]


def _select(doc, path, create=False, full=False):
    """``[(container, key)]`` that `path` selects in `doc`; with
    `create`, a missing last key of a table is allowed (the scenario
    parser then decides whether it is valid).  With `full`, ``[(container,
    key, location)]``, the location the concrete path (a tuple of keys and
    indices)."""
    parts = _split(path)
    if not parts:
        raise KeyError("an empty path")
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
                else:
                    raise KeyError(
                        f"no `{part}` in {'.'.join(parts[:depth]) or 'the scenario'} "
                        f"(it has {sorted(node)}); check the path")
            elif isinstance(node, list):
                if part == "*":
                    nxt += [(node, i, v, loc + (i,))
                            for i, v in enumerate(node)]
                elif parts[depth - 1:depth] == ["agents"] and not \
                        part.lstrip("-").isdigit():
                    # an agent without a name is A<k+1>, as the scenario
                    # parser names it
                    names = [v.get("name", f"A{i + 1}") if isinstance(
                        v, dict) else None for i, v in enumerate(node)]
                    hits = [(node, i, v, loc + (i,)) for i, v in enumerate(node)
                            if names[i] == part]
                    if not hits:
                        raise KeyError(f"no agent named `{part}` (agents: "
                                       f"{names}); check the path")
                    nxt += hits
                elif part.isdigit() and int(part) < len(node):
                    nxt.append((node, int(part), node[int(part)],
                                loc + (int(part),)))
                else:
                    raise KeyError(
                        f"`{part}` is not an index of "
                        f"{'.'.join(parts[:depth])} (a list of "
                        f"{len(node)}); use 0..{len(node) - 1} or *")
            else:
                raise KeyError(f"`{'.'.join(parts[:depth])}` is a value, "
                               f"not a table or list; shorten the path")
        level = nxt
    if not level:
        raise KeyError("selects nothing; check the path")
    if full:
        return [(parent, key, loc) for parent, key, _, loc in level]
    return [(parent, key) for parent, key, _, _ in level]


def _assign(doc, path, value):
    for parent, key in _select(doc, path, create=True):
        parent[key] = copy.deepcopy(value)


def _draw(doc, path, dist, rng):
    """Draw `dist` for every element `path` selects, in place; returns the
    values set."""
    (kind, arg), = dist.items()
    out = []
    for parent, key in _select(doc, path, create=True):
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
