"""Protocols and imperfect communication compared on one scenario.

`compare` runs a scenario once per *variant*, the product of a list of
protocols, of communication delays d (samples), of packet-loss
probabilities p, of event-trigger thresholds and of input bounds
``u_max``, and writes into ``out_dir``::

    compare.csv         one row per variant: status, the metrics, messages
    compare.md          the same table (and the margins and savings)
    compare.json        rows, margins, savings and settings
    compare.png         max_i |e_i(t)| and max_i |u_i(t)| of every variant
    delay_margin.png    with ``delay_margin=True``: tracking against d
    trigger_savings.png with ``trigger_savings=True``: tracking and
                        messages sent against the threshold

The metrics are those of every masndo run (`masndo.loop.metrics`, one
definition): ``tracking_error_max_after`` (max |y_i - y_r| over t >=
t_after), ``output_disagreement_max_after`` (the consensus column: max
|y_i - y_j| over t >= t_after, `masndo.loop.metrics.output_disagreement`,
the same quantity for every protocol), ``consensus_error_max_after`` (the
protocol's own consensus error z1: Eq. 2 for paper / corrected, the local
error x1 - yhat for leader_observer), ``settling_time_1pct`` and
``u_max_after``; the messages are ``result.messages`` of the sampled loop
(sent, possible, delivered) and ``continuous`` for a continuous run.  A
run *tracks* when ``tracking_error_max_after <= TRACKING_BAND * max|y_r|``
(1 % of the leader's peak over the run); a run that blows up is a result
(``unstable``, with the time), not an error.

Communication (a delay, a loss or a trigger threshold > 0) is a feature of
the sampled loop (`masndo.loop.communication.Communication`): those
variants need a sample step, the scenario's ``[sampling]`` step or
``step``; with ``step`` every variant runs sampled at it.  The variant's
delay, loss and trigger replace the scenario's ``[communication]`` keys of
the same names, its other keys (noise, ``trigger_rel``, ``seed``) are
kept.  A trigger threshold 0 means every sample is sent (no trigger).

Delay margin (``delay_margin=True``): per protocol, the largest delay d
(in samples, d h seconds) at which the scenario still tracks, by
`largest_passing` (doubling from d = 0, then bisection; the criterion is
assumed monotone in d), up to ``max_delay``.  Trigger savings
(``trigger_savings=True``): per protocol, the largest absolute threshold
that still tracks, by `largest_passing_log` (bisection on a log scale
between ``trigger_range``), and the messages sent there against those
possible.  Both run without loss.

Every variant's scenario is built and checked before the first run (an
unknown protocol, a bad value, a combination the loop does not support:
one error listing every problem).  With more than `PARALLEL_FROM` jobs the
runs go to the worker processes of an embedded Dask cluster
(`masndo.studies.parallel.Cluster`), each search as one job; the output
directory is written whole at the end or not at all (`masndo.outputs`).
"""

import copy
import csv
import inspect
import itertools
import json
import math
import os
import time
from dataclasses import asdict, dataclass

import numpy as np

from masndo.errors import MasndoError, SettingsError
from masndo.loop.metrics import SETTLING_BAND, output_disagreement
from masndo.outputs import OutputDirectory
from masndo.problems import Problems, close_matches, is_number
from masndo.progress import Progress, say
from masndo.studies.parallel import Cluster, Job, check_workers

__all__ = ["compare", "Variant", "make_variants", "parse_options",
           "run_variant", "tracks", "leader_peak", "largest_passing",
           "largest_passing_log", "TRACKING_BAND", "GENERATOR",
           "PARALLEL_FROM", "COLUMNS", "COMPARE_OPTIONS", "check_options",
           "markdown", "disagreement"]

#: A run tracks if max |e| after t_after is within this fraction of the
#: leader's peak max |y_r| (1 %, the paper's band).
TRACKING_BAND = SETTLING_BAND

#: Marks a directory written by `compare` (so it may be replaced).
GENERATOR = "masndo compare"

#: From this many jobs on, they run on an embedded Dask cluster; fewer run
#: one after the other in this process.
PARALLEL_FROM = 4

#: The default search range of the trigger threshold (absolute).
TRIGGER_RANGE = (1e-5, 1.0)

#: The default largest delay (samples) the margin search tries.
MAX_DELAY = 64

#: The largest ratio hi / lo at which the log-scale search stops.
LOG_RATIO = 1.25

#: The metrics of each row: ``output_disagreement_max_after`` is the
#: consensus column, max |y_i - y_j|
#: (`masndo.loop.metrics.output_disagreement`, the same for every protocol);
#: ``consensus_error_max_after`` the protocol's own consensus error z1.
_METRICS = ("tracking_error_max_after", "output_disagreement_max_after",
            "consensus_error_max_after", "settling_time_1pct", "u_max_after")

#: The columns of ``compare.csv``.
COLUMNS = ("variant", "protocol", "delay", "loss", "trigger", "u_max",
           "loop", "status") + _METRICS + (
    "tracking_bound", "messages_sent", "messages_possible",
    "messages_delivered", "blew_up_at_s", "elapsed_s", "message")

#: Points kept of each run's error and input curves (for compare.png).
_CURVE_POINTS = 2000


@dataclass(frozen=True)
class Variant:
    """One run of a comparison.

    Parameters
    ----------
    protocol : str
        A registered protocol (`masndo.protocols.PROTOCOLS`).
    delay : int
        Samples of delay on every edge (>= 0).
    loss : float
        Probability in [0, 1) that a message is lost.
    trigger : float or None
        Absolute event-trigger threshold (> 0), or None: every sample is
        sent.
    u_max : float or None
        Input bound of every agent's every channel, or None: the
        scenario's.
    """

    protocol: str
    delay: int = 0
    loss: float = 0.0
    trigger: float | None = None
    u_max: float | None = None

    @property
    def communicates(self):
        """True if the variant needs imperfect communication (a delay, a
        loss or a trigger)."""
        return bool(self.delay or self.loss or self.trigger)

    @property
    def label(self):
        """``corrected, d = 2, p = 0.1, trigger 0.01, u_max 2``."""
        parts = [self.protocol]
        if self.delay:
            parts.append(f"d = {self.delay}")
        if self.loss:
            parts.append(f"p = {self.loss:g}")
        if self.trigger:
            parts.append(f"trigger {self.trigger:g}")
        if self.u_max is not None:
            parts.append(f"u_max {self.u_max:g}")
        return ", ".join(parts)

    @property
    def key(self):
        """A folder name: ``corrected_d2_p0.1_t0.01_u2``."""
        return "_".join([self.protocol] + [
            f"{k}{v:g}" for k, v in (("d", self.delay), ("p", self.loss),
                                      ("t", self.trigger or 0),
                                      ("u", self.u_max or 0)) if v])


# -- options ------------------------------------------------------------------

def parse_options(protocols, delays="0", loss="0", trigger="0", u_max=None,
                  step=None, horizon=None, max_delay=None):
    """The command line's comma-separated lists as values, every problem in
    one `SettingsError` (each named by its option).

    Parameters
    ----------
    protocols, delays, loss, trigger, u_max : str
        ``"corrected,leader_observer"``, ``"0,2,5"``, ``"0,0.1"``,
        ``"0,0.01"``, ``"none,2"`` (``none`` or ``inf``: no bound).
    step, horizon : float, optional
    max_delay : int, optional

    Returns
    -------
    dict
        ``protocols, delays, loss, trigger, u_max`` (lists) and ``step``,
        ``horizon``, ``max_delay``, checked by `check_options`.
    """
    p = Problems("masndo compare", SettingsError, what="options")
    out = {"protocols": [s.strip() for s in (protocols or "").split(",")
                         if s.strip()]}
    for key, option, text, kind in (
            ("delays", "--delays", delays, int),
            ("loss", "--loss", loss, float),
            ("trigger", "--trigger", trigger, float),
            ("u_max", "--u-max", u_max, float)):
        values = []
        for item in ([] if text is None else str(text).split(",")):
            item = item.strip()
            if not item:
                continue
            if key == "u_max" and item.lower() in ("none", "inf"):
                values.append(None)
                continue
            try:
                values.append(kind(item))
            except ValueError:
                p.add(option, f"must be {'integers' if kind is int else 'numbers'}"
                      f" separated by commas", item,
                      f"e.g. {option} {_EXAMPLES[key]}")
        out[key] = values or None
    out.update(step=step, horizon=horizon, max_delay=max_delay)
    check_options(p, options=COMPARE_OPTIONS, **out)
    p.raise_if_any(header=f"masndo compare: {len(p)} bad option"
                          f"{'s' if len(p) > 1 else ''}:")
    return out


_EXAMPLES = {"protocols": "corrected,leader_observer", "delays": "0,2,5",
             "loss": "0,0.1", "trigger": "0,0.01", "u_max": "none,2",
             "step": "0.001", "horizon": "20", "max_delay": "64"}

#: How `check_options` names each value: the Python keywords of `compare`.
_KEYWORDS = {k: k for k in _EXAMPLES}
#: The examples in Python.
_PY_EXAMPLES = {"protocols": "['corrected', 'leader_observer']",
                "delays": "[0, 2, 5]", "loss": "[0, 0.1]",
                "trigger": "[0, 0.01]", "u_max": "[None, 2]",
                "step": "0.001", "horizon": "20", "max_delay": "64"}


def _eg(names, key):
    """``e.g. --delays 0,2,5`` (command line) or ``e.g. delays=[0, 2,
    5]`` (Python), as `names` names the values."""
    if names[key].startswith("--"):
        return f"e.g. {names[key]} {_EXAMPLES[key]}"
    return f"e.g. {key}={_PY_EXAMPLES[key]}"
#: ... and on the command line (``masndo compare``).
COMPARE_OPTIONS = {"protocols": "--protocols", "delays": "--delays",
                   "loss": "--loss", "trigger": "--trigger",
                   "u_max": "--u-max", "step": "--step",
                   "horizon": "--horizon", "max_delay": "--max-delay",
                   "out": "--out", "delay_margin": "--delay-margin",
                   "trigger_savings": "--trigger-savings",
                   "t_after": "--t-after"}


def check_options(p, protocols, delays=None, loss=None, trigger=None,
                  u_max=None, step=None, horizon=None, max_delay=None,
                  options=None):
    """Add to `p` (a `masndo.problems.Problems`) every problem of the
    values of a comparison; `options` names them (``{"delays":
    "--delays", ...}``; default: the keywords of `compare`)."""
    from masndo.protocols import PROTOCOLS as registered
    names = options or _KEYWORDS
    known = sorted(registered)
    if not protocols:
        p.add(names["protocols"], "must name one protocol or more",
              fix=_eg(names, "protocols"))
    for name in protocols or ():
        if name not in registered:
            p.add(names["protocols"], f"unknown protocol {name!r} (known: "
                  f"{', '.join(known)})",
                  suggestions=close_matches(name, known))
    if protocols and len(set(protocols)) != len(protocols):
        p.add(names["protocols"], "names a protocol twice", list(protocols),
              "give each protocol once")
    given = {"delays": delays, "loss": loss, "trigger": trigger,
             "u_max": u_max}
    for key, rule, ok in (
            ("delays", "every delay must be an integer >= 0 (samples)",
             lambda v: isinstance(v, (int, np.integer))
             and not isinstance(v, bool) and v >= 0),
            ("loss", "every loss probability must be in [0, 1)",
             lambda v: is_number(v) and 0 <= v < 1),
            ("trigger", "every trigger threshold must be a number >= 0 "
             "(0: every sample is sent)",
             lambda v: v is None or (is_number(v) and v >= 0)),
            ("u_max", "every input bound must be a number > 0 (or none)",
             lambda v: v is None or (isinstance(v, (int, float))
                                     and not isinstance(v, bool) and v > 0
                                     and not math.isnan(v)))):
        values = given[key]
        if values is None:
            continue
        bad = [v for v in values if not ok(v)]
        if bad:
            p.add(names[key], rule, bad,
                  _eg(names, key))
        if len(set(map(repr, values))) != len(values):
            p.add(names[key], "lists a value twice", list(values),
                  "give each value once")
    for key, value in (("step", step), ("horizon", horizon)):
        if value is not None:
            p.number(names[key], value, positive=True,
                     fix=f"seconds, {_eg(names, key)}")
    if max_delay is not None and not (
            isinstance(max_delay, (int, np.integer)) and max_delay >= 1):
        p.add(names["max_delay"], "must be an integer >= 1 (samples)",
              max_delay, _eg(names, "max_delay"))


def make_variants(protocols, delays=None, loss=None, trigger=None,
                  u_max=None):
    """The product of the lists, protocol first (a list None or empty: the
    default ``[0]``, ``[0.0]``, ``[None]``, ``[None]``); a trigger
    threshold 0 becomes None (every sample sent)."""
    lists = (list(protocols), list(delays or [0]), list(loss or [0.0]),
             [t or None for t in (trigger or [None])],
             list(u_max or [None]))
    return [Variant(pr, int(d), float(p), None if t is None else float(t),
                    None if u is None else float(u))
            for pr, d, p, t, u in itertools.product(*lists)]


# -- one run ------------------------------------------------------------------

def _scenario_data(source, variant, step=None, substeps=None, horizon=None,
                   t_after=None):
    """``(scenario data, communication dict or None)`` of `variant`: the
    scenario's data with the protocol, sampling, horizon and input bound
    set, and its ``[communication]`` table taken out (and the variant's
    delay, loss and trigger put in)."""
    data = copy.deepcopy(source)
    data["protocol"] = variant.protocol
    if horizon is not None:
        data.setdefault("simulation", {})["horizon"] = horizon
    if t_after is not None:
        data.setdefault("simulation", {})["t_after"] = t_after
    if step is not None:
        data.setdefault("sampling", {})["step"] = step
    if substeps is not None:
        data.setdefault("sampling", {})["substeps"] = substeps
    if variant.u_max is not None:
        for agent in data.get("agents", ()):
            agent["u_max"] = variant.u_max
    comm = data.pop("communication", None)
    if comm is not None or variant.communicates:
        comm = dict(comm or {})
        comm.update(delay=variant.delay, loss=variant.loss,
                    trigger=variant.trigger)
    return data, comm


def _build(source, base_dir, name, variant, step=None, substeps=None,
           horizon=None, seed=None, t_after=None):
    """``(Scenario, Communication or None)`` of `variant`."""
    from masndo.io.scenario import parse_scenario
    data, comm = _scenario_data(source, variant, step, substeps, horizon,
                                t_after)
    sc = parse_scenario(data, origin=f"{name} [{variant.label}]",
                        base_dir=base_dir)
    if comm is not None:
        from masndo.loop.communication import Communication
        if seed is not None:
            comm["seed"] = seed
        if isinstance(comm.get("delay"), list):
            comm["delay"] = np.asarray(comm["delay"])
        comm = Communication(**comm)
    return sc, comm


def run_variant(scenario, variant, step=None, substeps=None, horizon=None,
                seed=None, t_after=None):
    """One variant of `scenario` run in this process.

    Parameters
    ----------
    scenario : Scenario, str or path-like
    variant : Variant
    step, substeps, horizon, t_after : optional
        The sample step (s) and RK4 substeps (the sampled loop; default:
        the scenario's ``[sampling]``, if any), the horizon (s) and the
        start of the metrics' window (s).
    seed : int, optional
        The seed of the communication's losses and noise.

    Returns
    -------
    SimulationResult
        With ``result.messages`` for a sampled run.
    """
    sc = _scenario(scenario)
    sc, comm = _build(sc.source, sc.base_dir, sc.name, variant, step,
                      substeps, horizon, seed, t_after)
    return _simulate(sc, comm)


def _simulate(sc, comm):
    from masndo.loop.simulate import simulate
    if not sc.sampling:
        return sc.run()
    kw = {} if comm is None else {"communication": comm}
    with sc.network.sampled_loop(sc.sampling["step"],
                                 sc.sampling["substeps"], **kw) as loop:
        return simulate(loop, **sc.simulation)


def leader_peak(result):
    """max |y_r| over the run's output times and components (the leader's
    ``yr`` outputs)."""
    rows = [lab for lab in result.labels if lab.startswith("yr[")]
    if not rows:
        raise SettingsError("the result has no leader outputs `yr[k]`; "
                            "the tracking band is relative to max |y_r|")
    return float(max(np.abs(result.signal(lab)).max() for lab in rows))


def disagreement(result):
    """max |y_i - y_j| over t >= t_after
    (`masndo.loop.metrics.output_disagreement`) of a run."""
    e = np.stack([result.agent_signal(a, "e")
                  for a in result.loop.network.names])
    return output_disagreement(result.time, e, result.metrics["t_after"])


def tracks(result, band=TRACKING_BAND):
    """True if ``tracking_error_max_after <= band * max |y_r|``."""
    return result.metrics["tracking_error_max_after"] <= \
        band * leader_peak(result)


def _row(variant, sc, res=None, error=None, elapsed=None, curves=False):
    """A table row (a picklable dict) of one run or its failure."""
    row = {"variant": variant.label, **asdict(variant),
           "loop": (f"sampled h = {sc.sampling['step']:g} s" if sc.sampling
                    else "continuous"),
           "message": "", "blew_up_at_s": None}
    if res is not None:
        row.update({k: res.metrics[k] for k in _METRICS
                    if k in res.metrics})
        row["output_disagreement_max_after"] = disagreement(res)
        row["tracking_bound"] = TRACKING_BAND * leader_peak(res)
        row["status"] = "tracks" if res.metrics[
            "tracking_error_max_after"] <= row["tracking_bound"] \
            else "does not track"
        msgs = getattr(res, "messages", None)
        if not sc.sampling:
            row.update(messages_sent="continuous", messages_possible=None,
                       messages_delivered=None)
        else:
            msgs = msgs or {}
            row.update(messages_sent=msgs.get("sent"),
                       messages_possible=msgs.get("possible"),
                       messages_delivered=msgs.get("delivered"))
        if curves:
            row["curves"] = _curves(res)
    else:
        from masndo.errors import SimulationError
        row.update({k: None for k in _METRICS + (
            "tracking_bound", "messages_sent", "messages_possible",
            "messages_delivered")})
        row["status"] = ("unstable" if isinstance(error, SimulationError)
                         else "refused")
        row["message"] = str(error).splitlines()[0][:300]
        row["blew_up_at_s"] = getattr(error, "time", None)
    row["elapsed_s"] = None if elapsed is None else round(elapsed, 3)
    return row


def _curves(res):
    """max over agents and components of |e|(t) and |u|(t), thinned."""
    net = res.loop.network
    e = np.vstack([np.abs(res.agent_signal(a, "e")) for a in net.names])
    u = np.vstack([np.abs(res.agent_signal(a, "u")) for a in net.names])
    step = max(1, len(res.time) // _CURVE_POINTS)
    return {"t": res.time[::step].tolist(),
            "e": e.max(axis=0)[::step].tolist(),
            "u": u.max(axis=0)[::step].tolist()}


def _run_job(source, base_dir, name, variant, step, substeps, horizon, seed,
             t_after=None, curves=True):
    """Worker: one variant; returns its row."""
    t0 = time.perf_counter()
    sc, comm = _build(source, base_dir, name, variant, step, substeps,
                      horizon, seed, t_after)
    try:
        res = _simulate(sc, comm)
    except (MasndoError, ValueError) as exc:
        return _row(variant, sc, error=exc,
                    elapsed=time.perf_counter() - t0)
    return _row(variant, sc, res, elapsed=time.perf_counter() - t0,
                curves=curves)


# -- the searches -------------------------------------------------------------

def largest_passing(passes, start=0, limit=MAX_DELAY):
    """The largest integer d in [start, limit] with ``passes(d)``, for a
    criterion that holds up to some d and fails from the next one on.

    Tries `start`, then start + 1, start + 2, start + 4, ... (doubling up
    to `limit`) until one fails, then bisects between the last that
    passed and the first that failed; each d is evaluated once.

    Parameters
    ----------
    passes : callable
        ``passes(d) -> bool``.
    start, limit : int

    Returns
    -------
    d : int or None
        None if `start` fails.
    bounded : bool
        True if `limit` passed (the true margin is `limit` or more).
    evaluated : dict
        ``{d: bool}`` of every d evaluated.
    """
    seen = {}

    def ok(d):
        if d not in seen:
            seen[d] = bool(passes(d))
        return seen[d]

    if not ok(start):
        return None, False, seen
    lo, hi, jump = start, None, 1
    while hi is None:
        d = min(start + jump, limit)
        if ok(d):
            lo = d
            if d >= limit:
                return lo, True, seen
            jump *= 2
        else:
            hi = d
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if ok(mid):
            lo = mid
        else:
            hi = mid
    return lo, False, seen


def largest_passing_log(passes, lo, hi, ratio=LOG_RATIO):
    """The largest x in [lo, hi] with ``passes(x)`` to within a factor
    `ratio`, by bisection on a log scale (the criterion holds below some
    x and fails above).

    Returns
    -------
    x : float or None
        A value that passed, with the smallest value found to fail at most
        ``ratio * x``; `hi` if `hi` passes; None if `lo` fails.
    evaluated : dict
        ``{x: bool}`` of every value evaluated.
    """
    seen = {}

    def ok(x):
        seen[x] = bool(passes(x))
        return seen[x]

    if not ok(lo):
        return None, seen
    if ok(hi):
        return hi, seen
    while hi / lo > ratio:
        mid = math.sqrt(lo * hi)
        if ok(mid):
            lo = mid
        else:
            hi = mid
    return lo, seen


def _search_runs(variant, source, base_dir, name, step, substeps, horizon,
                 seed, t_after):
    """``(passes, rows)`` of a search: ``passes(x)`` runs the variant
    ``variant(x)`` (`_run_job`, no curves), keeps its row in ``rows[x]``
    and says whether it tracks."""
    rows = {}

    def passes(x):
        rows[x] = _run_job(source, base_dir, name, variant(x), step,
                           substeps, horizon, seed, t_after, curves=False)
        return rows[x]["status"] == "tracks"

    return passes, rows


def _margin_job(source, base_dir, name, protocol, step, substeps, horizon,
                seed, t_after, max_delay, u_max):
    """Worker: the delay margin of `protocol`; ``{"protocol", "margin",
    "bounded", "h", "rows"}``."""
    passes, rows = _search_runs(
        lambda d: Variant(protocol, delay=d, u_max=u_max), source, base_dir,
        name, step, substeps, horizon, seed, t_after)
    d, bounded, _ = largest_passing(passes, 0, max_delay)
    return {"protocol": protocol, "margin": d, "bounded": bounded,
            "rows": [rows[k] for k in sorted(rows)]}


def _savings_job(source, base_dir, name, protocol, step, substeps, horizon,
                 seed, t_after, trigger_range, u_max):
    """Worker: the trigger savings of `protocol`."""
    passes, rows = _search_runs(
        lambda x: Variant(protocol, trigger=x, u_max=u_max), source,
        base_dir, name, step, substeps, horizon, seed, t_after)
    x, _ = largest_passing_log(passes, *trigger_range)
    out = {"protocol": protocol, "threshold": x,
           "rows": [rows[k] for k in sorted(rows)]}
    if x is not None:
        best = rows[x]
        sent, possible = best["messages_sent"], best["messages_possible"]
        out.update(sent=sent, possible=possible,
                   saved=None if not possible else 1.0 - sent / possible,
                   tracking_error_max_after=best[
                       "tracking_error_max_after"])
    return out


# -- the study ----------------------------------------------------------------

def _scenario(scenario):
    from masndo.io.scenario import Scenario, load_scenario
    return scenario if isinstance(scenario, Scenario) else \
        load_scenario(scenario)


def compare(scenario, protocols, out_dir, delays=None, loss=None,
            trigger=None, u_max=None, step=None, substeps=None,
            horizon=None, t_after=None, delay_margin=False, trigger_savings=False,
            max_delay=MAX_DELAY, trigger_range=TRIGGER_RANGE, seed=None,
            workers=2, progress=True, options=None):
    """Run every variant of `scenario` and write the comparison.

    Parameters
    ----------
    scenario : Scenario, str or path-like
        A `masndo.io.scenario.Scenario`, a scenario file or a shipped
        name; the runs rebuild it from its file content
        (``Scenario.source``).
    protocols : sequence of str
        Registered protocol names.
    out_dir : str or path-like
        The directory to write; it must not exist, be empty, or hold an
        earlier comparison (which is replaced).
    delays : sequence of int, optional
        Delays in samples (default ``[0]``).
    loss : sequence of float, optional
        Loss probabilities in [0, 1) (default ``[0]``).
    trigger : sequence of float, optional
        Absolute trigger thresholds >= 0 (default ``[0]``: no trigger).
    u_max : sequence of float or None, optional
        Input bounds > 0 (None: the scenario's; default ``[None]``).
    step : float, optional
        Run every variant sampled at this step (s); default: the
        scenario's ``[sampling]`` (required for communication variants,
        the delay margin and the trigger savings).
    substeps : int, optional
        RK4 steps per sample (default: the scenario's, else 1).
    horizon : float, optional
        Override ``simulation.horizon``.
    t_after : float, optional
        Override ``simulation.t_after`` (the start of the metrics' window).
    delay_margin, trigger_savings : bool
        Also search, per protocol, the delay margin and the largest
        trigger threshold that tracks (module docstring).
    max_delay : int
        The largest delay (samples) the margin search tries.
    trigger_range : (float, float)
        The thresholds between which the savings search bisects.
    seed : int, optional
        The seed of losses and noise (default: the scenario's
        ``[communication]`` seed, else 0).
    workers : int
        Worker processes of the embedded Dask cluster (used from
        `PARALLEL_FROM` jobs on).
    progress : bool
        Show progress on stderr.
    options : dict, optional
        How messages name the values (``{"delays": "--delays", ...}``).

    Returns
    -------
    dict
        The content of ``compare.json``.

    Raises
    ------
    SettingsError, ScenarioError
        Before any run: every bad value, and every variant the loop
        cannot run (one error listing them).
    """
    t_start = time.perf_counter()
    sc = _scenario(scenario)
    names = options or _KEYWORDS
    p = Problems("compare", SettingsError, what="comparison")
    protocols = list(protocols or [])
    check_options(p, protocols, delays, loss, trigger, u_max, step, horizon,
                  max_delay, options=names)
    if t_after is not None:
        p.number(names.get("t_after", "t_after"), t_after, nonnegative=True,
                 fix="seconds")
    check_workers(workers, "--workers" if options else "`workers`")
    lo, hi = (tuple(trigger_range) + (None, None))[:2]
    if not (is_number(lo) and is_number(hi) and 0 < lo < hi) or \
            len(trigger_range) != 2:
        p.add("trigger_range", "must be two numbers 0 < lo < hi",
              list(trigger_range), "e.g. trigger_range=(1e-5, 1.0)")
    p.raise_if_any(header=f"compare: {len(p)} bad value"
                          f"{'s' if len(p) > 1 else ''}:")
    variants = make_variants(protocols, delays, loss, trigger, u_max)
    sampled = step is not None or bool(sc.sampling)
    _check_variants(p, sc, variants, sampled, step, substeps, horizon, seed,
                    t_after, delay_margin, trigger_savings, names)
    p.raise_if_any(header=f"compare: {len(p)} problem"
                          f"{'s' if len(p) > 1 else ''} before any run:")
    target = OutputDirectory(out_dir, GENERATOR, "compare.json",
                             what=names.get("out", "`out_dir`"))
    bound = (u_max or [None])[0] if u_max and len(u_max) == 1 else None
    args = (sc.source, sc.base_dir, sc.name)
    jobs = []
    if delay_margin:
        jobs += [Job(f"delay margin of {pr}", _margin_job,
                     args + (pr, step, substeps, horizon, seed, t_after,
                             max_delay, bound)) for pr in protocols]
    if trigger_savings:
        jobs += [Job(f"trigger savings of {pr}", _savings_job,
                     args + (pr, step, substeps, horizon, seed, t_after,
                             tuple(trigger_range), bound))
                 for pr in protocols]
    jobs += [Job(v.label, _run_job, args + (v, step, substeps, horizon,
                                           seed, t_after))
             for v in variants]
    results = _run_all(jobs, workers, progress, sc.name)
    rows = [results[v.label] for v in variants]
    study = {
        "generator": GENERATOR, "scenario": sc.name,
        "loop": rows[0]["loop"],
        "horizon": horizon or sc.simulation["horizon"],
        "t_after": sc.simulation["t_after"] if t_after is None
        else t_after,
        "step": step or (sc.sampling or {}).get("step"),
        "band": TRACKING_BAND,
        "rows": rows,
        "delay_margins": [results[f"delay margin of {pr}"]
                          for pr in protocols] if delay_margin else None,
        "trigger_savings": [results[f"trigger savings of {pr}"]
                            for pr in protocols] if trigger_savings
        else None,
        "seed": seed,
        "timing": {"wall_time_s": round(time.perf_counter() - t_start, 2),
                   "workers": workers if len(jobs) >= PARALLEL_FROM else 0,
                   "jobs": len(jobs)},
    }
    with target.writing() as tmp:
        _write(study, tmp)
    say(progress, f"wrote {target.path} in "
                  f"{time.perf_counter() - t_start:.1f} s")
    return study


def _check_variants(p, sc, variants, sampled, step, substeps, horizon, seed,
                    t_after, delay_margin, trigger_savings, names):
    """Every variant's scenario built and its communication checked, in
    this process, before any run; problems added to `p`."""
    needs = [v for v in variants if v.communicates]
    if (needs or delay_margin or trigger_savings) and not sampled:
        what = []
        if needs:
            what.append(f"{len(needs)} variant(s) with a delay, a loss or "
                        f"a trigger (e.g. {needs[0].label})")
        if delay_margin:
            what.append(names.get("delay_margin", "delay_margin=True"))
        if trigger_savings:
            what.append(names.get("trigger_savings", "trigger_savings=True"))
        what = ", ".join(what)
        p.add(names["step"], f"is required: {what} run(s) on the sampled "
              f"loop and scenario {sc.name!r} has no [sampling]",
              fix=f"give a sample step, {_eg(names, 'step')}")
        return
    if needs or delay_margin or trigger_savings:
        from masndo.loop.network import Network
        if "communication" not in inspect.signature(
                Network.sampled_loop).parameters:
            p.add(None, "this masndo's sampled loop has no imperfect "
                  "communication (Network.sampled_loop(h, communication=...)"
                  "); run the variants without delay, loss and trigger")
            return
    if any(v.u_max is not None for v in variants):
        from masndo.loop.network import Agent
        if "u_max" not in inspect.signature(Agent).parameters:
            p.add(names["u_max"], "needs input saturation (Agent.u_max), "
                  "which this masndo does not have")
            return
    if step is not None and "dt" in sc.simulation:
        from masndo.blocks.discretize import samples_per
        if samples_per(sc.simulation["dt"], step) is None:
            p.add(names["step"], f"must divide the output step "
                  f"simulation.dt = {sc.simulation['dt']:g} s of scenario "
                  f"{sc.name!r}", step, "e.g. a step of dt / 10")
            return
    found = {}                  # problem -> the variants that have it
    for v in variants:
        try:
            vsc, comm = _build(sc.source, sc.base_dir, sc.name, v, step,
                               substeps, horizon, seed, t_after)
            if comm is not None:
                comm.check(vsc.network)
            vsc.network             # the network built: graph, agents
        except MasndoError as exc:
            for prob in getattr(exc, "problems", None) or [str(exc)]:
                found.setdefault(str(prob), []).append(v.label)
    for prob, which in found.items():
        p.add(None, prob + ("" if len(which) == len(variants) else
                            f" (variant{'s' if len(which) > 1 else ''} "
                            f"{'; '.join(which)})"))


def _run_all(jobs, workers, progress, name):
    """``{job name: value}``: the jobs in this process (fewer than
    `PARALLEL_FROM`) or on an embedded cluster of `workers` processes."""
    out = {}
    with Progress(len(jobs), "compare", unit="run", enabled=progress) as bar:
        parallel = len(jobs) >= PARALLEL_FROM
        bar.say(f"comparison on {name!r}: {len(jobs)} job(s)"
                + (f", {workers} worker(s)" if parallel else ""))

        def record(k, job_name, value):
            out[job_name] = value
            status = value.get("status") if "status" in value else \
                _search_note(value)
            bar.say(f"  [{k}/{len(jobs)}] {job_name}: {status}")
            bar.advance()

        if not parallel:
            for k, job in enumerate(jobs, 1):
                record(k, job.name, job.fn(*job.args))
            return out
        with Cluster(workers) as cluster:
            for k, fin in enumerate(cluster.run(jobs, limit=cluster.threads),
                                    1):
                record(k, fin.name, fin.result())
    return out


def _search_note(value):
    if "margin" in value:
        d = value["margin"]
        return ("does not track at d = 0" if d is None else
                f"margin d = {d}{' or more' if value['bounded'] else ''}")
    x = value["threshold"]
    return ("does not track at the smallest threshold" if x is None else
            f"threshold {x:.3g}, saved {_percent(value.get('saved'))}")


def _percent(v):
    return "-" if v is None else f"{100 * v:.1f} %"


# -- the files ----------------------------------------------------------------

def _write(study, tmp):
    with open(os.path.join(tmp, "compare.csv"), "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(COLUMNS)
        for r in study["rows"]:
            w.writerow(["" if r.get(c) is None else r.get(c)
                        for c in COLUMNS])
    with open(os.path.join(tmp, "compare.md"), "w") as f:
        f.write(markdown(study))
    from masndo.io.plot import (
        plot_comparison, plot_delay_margins, plot_trigger_savings,
        save_figure)
    save_figure(plot_comparison(study), os.path.join(tmp, "compare.png"))
    if study["delay_margins"]:
        save_figure(plot_delay_margins(study),
                    os.path.join(tmp, "delay_margin.png"))
    if study["trigger_savings"]:
        save_figure(plot_trigger_savings(study),
                    os.path.join(tmp, "trigger_savings.png"))
    kept = dict(study, rows=[{k: v for k, v in r.items() if k != "curves"}
                             for r in study["rows"]])
    with open(os.path.join(tmp, "compare.json"), "w") as f:
        json.dump(kept, f, indent=2)


def _fmt(v):
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def markdown(study):
    """``compare.md``: the table, the delay margins and the savings."""
    lines = [f"# Comparison on scenario `{study['scenario']}`", "",
             f"Loop {study['loop']}, horizon {study['horizon']:g} s, metrics "
             f"after t = {study['t_after']:g} s; a run tracks when max |e| "
             f"after t_after <= {study['band']:.0%} of max |y_r|.", "",
             "| variant | status | tracking max abs(e) | consensus max "
             "abs(y_i - y_j) | protocol's consensus error max abs(z1) | "
             "settling 1 % (s) | max abs(u) after t_after | "
             "messages sent | "
             "delivered |", "|---|---|---|---|---|---|---|---|---|"]
    for r in study["rows"]:
        status = r["status"]
        if r.get("blew_up_at_s") is not None:
            status += f" at t = {r['blew_up_at_s']:.3g} s"
        sent = r.get("messages_sent")
        if isinstance(sent, int) and r.get("messages_possible"):
            sent = f"{sent} / {r['messages_possible']}"
        settle = "never" if r["status"] in ("tracks", "does not track") \
            and r["settling_time_1pct"] is None else \
            _fmt(r["settling_time_1pct"])
        lines.append(f"| {r['variant']} | {status} | " + " | ".join(
            _fmt(r[k]) for k in ("tracking_error_max_after",
                                 "output_disagreement_max_after",
                                 "consensus_error_max_after")) +
            f" | {settle} | {_fmt(r['u_max_after'])} | {_fmt(sent)} | "
            f"{_fmt(r.get('messages_delivered'))} |")
    if study["delay_margins"]:
        h = study["step"]
        lines += ["", "## Delay margins", "",
                  "The largest delay d (samples of h = "
                  f"{h:g} s) at which the loop still tracks within "
                  f"{study['band']:.0%} (doubling, then bisection).", "",
                  "| protocol | margin d | margin (s) | delays tried |",
                  "|---|---|---|---|"]
        for m in study["delay_margins"]:
            d = m["margin"]
            text = "does not track at d = 0" if d is None else \
                f"{d}{' or more' if m['bounded'] else ''}"
            secs = "-" if d is None else f"{d * h:g}"
            tried = ", ".join(f"{r['delay']} ({'ok' if r['status'] == 'tracks' else r['status']})"
                              for r in m["rows"])
            lines.append(f"| {m['protocol']} | {text} | {secs} | {tried} |")
    if study["trigger_savings"]:
        lines += ["", "## Event-triggered messages at 1 % tracking", "",
                  "The largest absolute threshold that still tracks "
                  f"(log-scale bisection to a factor {LOG_RATIO:g}) and the "
                  "messages sent there.", "",
                  "| protocol | threshold | tracking max abs(e) | sent / "
                  "possible | saved |", "|---|---|---|---|---|"]
        for s in study["trigger_savings"]:
            if s["threshold"] is None:
                lines.append(f"| {s['protocol']} | none tracks | - | - | - |")
                continue
            lines.append(
                f"| {s['protocol']} | {s['threshold']:.3g} | "
                f"{_fmt(s.get('tracking_error_max_after'))} | "
                f"{_fmt(s.get('sent'))} / {_fmt(s.get('possible'))} | "
                f"{_percent(s.get('saved'))} |")
    lines += ["", f"{study['timing']['jobs']} job(s) in "
                  f"{study['timing']['wall_time_s']:.1f} s.", ""]
    return "\n".join(lines)
