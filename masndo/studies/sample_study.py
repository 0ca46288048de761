"""How much tracking accuracy each communication step h costs.

`sample_study` runs a scenario's loop in sampled form (`masndo.loop.sampled`)
at each step h of a list, and the continuous loop once as the reference,
and writes into ``out_dir``::

    sample_study.csv    one row per h: status, the metrics.json keys, dt
    sample_study.md     the same table, and the verdict
    sample_study.json   rows, reference, verdict and settings
    sample_study.png    tracking and consensus errors against h
    runs/h=<h>/         each run's timeseries.csv and metrics.json

A run *tracks* when ``tracking_error_max_after`` (max |y_i - y_r| over
t >= t_after) is within `TRACKING_BAND` (1 %, the paper's band).  A run
whose state blows up is recorded as ``unstable`` with the time it blew up
(a result, not a crash), one that masndo refuses (a Co-Simulation FMU that
cannot take the step, say) as ``refused`` with the message.  The verdict
names, among the steps that ran, the largest h up to which every run
tracks and the smallest h at which one first does not; refused steps are
listed apart.

The continuous reference runs the scenario without ``[sampling]``, with
the native plant for every agent whose plant is a Co-Simulation FMU (which
has no continuous form).  Runs go to the worker processes of an embedded
Dask cluster (`masndo.studies.parallel.Cluster`), longest (smallest h)
first; the output directory is written whole at the end or not at all
(`masndo.outputs`).

A sampled run of native plants with linear observer gains (no swapped
plant) runs compiled (`masndo.fast.compiled.sampled`: the same samples as
the blocks, to rounding); any other on the python-control blocks.  The
table's ``engine`` column says which (``compiled`` or ``interconnect``).
"""

import csv
import json
import math
import os
import time

from masndo.blocks.discretize import _check_step, samples_per
from masndo.errors import MasndoError, ScenarioError, SettingsError
from masndo.loop.metrics import METRIC_KEYS, SETTLING_BAND
from masndo.outputs import OutputDirectory
from masndo.progress import Progress, say
from masndo.studies.parallel import Cluster, Job, check_workers

__all__ = ["sample_study", "TRACKING_BAND", "GENERATOR", "STATUSES"]

#: A run tracks if max |e| after t_after is within this band (1 %).
TRACKING_BAND = SETTLING_BAND

#: Marks a directory written by `sample_study` (so it may be replaced).
GENERATOR = "masndo sample-study"

#: A run's status: ``tracks``, ``does not track``, ``unstable``, ``refused``.
STATUSES = ("tracks", "does not track", "unstable", "refused")

_COLUMNS = ("h", "status") + METRIC_KEYS + ("blew_up_at_s", "dt",
                                            "elapsed_s", "engine", "message")


def sample_study(scenario, steps, out_dir, plants=None, substeps=None,
                 horizon=None, workers=2, progress=True):
    """Run `scenario` sampled at each step of `steps`, and continuously.

    Parameters
    ----------
    scenario : Scenario, str or path-like
        A `masndo.io.scenario.Scenario`, a scenario file or a shipped name.
        The worker processes rebuild it from its file content
        (``Scenario.source``): change a scenario through `with_options` or
        its file, not by editing its `network`; swap plants with
        `plants`.
    steps : sequence of float
        The sample steps h (s), each > 0 and dividing the output step
        ``simulation.dt`` (or ``simulation.dt`` is raised to the next
        multiple of h for that run, which the table's ``dt`` reports).
    out_dir : str or path-like
        The directory to write; it must not exist, be empty, or hold an
        earlier sample study (which is replaced).
    plants : dict, optional
        ``{agent: plant}`` swapped in every sampled run, e.g.
        ``{"A1": CoSimulationPlant("paper.fmu")}``.
    substeps : int, optional
        RK4 steps per sample (default: the scenario's, else 1).
    horizon : float, optional
        Override ``simulation.horizon``.
    workers : int
        Worker processes of the embedded Dask cluster.
    progress : bool
        Show progress on stderr (a bar, and a line per finished run).

    Returns
    -------
    dict
        The content of ``sample_study.json``.
    """
    from masndo.io.scenario import Scenario, load_scenario
    t_start = time.perf_counter()
    sc = scenario if isinstance(scenario, Scenario) else \
        load_scenario(scenario)
    steps = _check_steps(steps)
    check_workers(workers, "`workers`")
    if horizon is not None:
        sc = _with_simulation(sc, horizon=horizon)
    plants = dict(plants or {})
    unknown = sorted(set(plants) - set(sc.network.names))
    if unknown:
        raise ScenarioError(f"`plants`: no agent(s) {unknown}; the agents "
                            f"are {sc.network.names}")
    if substeps is None:
        substeps = (sc.sampling or {}).get("substeps", 1)
    _check_step(steps[0], substeps, horizon=sc.simulation["horizon"],
                names={"h": "steps", "horizon": "simulation.horizon"})
    _check_plants(plants)
    for h in steps:
        dt = _output_step(h, sc.simulation["dt"])
        n = sc.simulation["horizon"] / dt
        if abs(n - round(n)) > 1e-9 * max(1.0, n):
            raise SettingsError(
                f"`steps`: h = {h:g} s needs the output step {dt:g} s (the "
                f"smallest multiple of h not below simulation.dt = "
                f"{sc.simulation['dt']:g}), which does not divide the "
                f"horizon {sc.simulation['horizon']:g} s; choose a step "
                f"that divides simulation.dt, or a horizon that is a "
                f"multiple of {dt:g} s")
    target = OutputDirectory(out_dir, GENERATOR, "sample_study.json")
    jobs = [("continuous", None)] + [("sampled", h) for h in steps]
    with target.writing() as tmp:
        rows, reference = _run_all(sc, jobs, plants, substeps, tmp, workers,
                                   progress)
        study = _study(sc, rows, reference, substeps, plants, workers,
                       time.perf_counter() - t_start)
        _write(study, tmp)
    say(progress, f"wrote {target.path} in "
                  f"{time.perf_counter() - t_start:.1f} s")
    return study


# -- the runs -----------------------------------------------------------------

def _check_steps(steps):
    try:
        steps = [float(h) for h in steps]
    except (TypeError, ValueError):
        raise SettingsError(f"`steps` must be a list of numbers (seconds), "
                            f"got {steps!r}; e.g. steps=[0.001, 0.005]") \
            from None
    bad = [h for h in steps if not (math.isfinite(h) and h > 0)]
    if not steps or bad:
        raise SettingsError(f"`steps` must be a non-empty list of numbers "
                            f"> 0, got {steps!r}; e.g. steps=[0.001, 0.005]")
    if len(set(steps)) != len(steps):
        raise SettingsError(f"`steps` lists a step twice: {steps!r}; give "
                            f"each step once")
    return sorted(steps)


def _check_plants(plants):
    """Refuse a plant that no run could use, before any run starts."""
    from masndo.fmu.archive import check_fmu
    from masndo.loop.sampled import CoSimulationPlant
    for agent, p in plants.items():
        if isinstance(p, CoSimulationPlant):
            check_fmu(p.path, "CoSimulation")
        elif isinstance(p, (str, os.PathLike)):
            check_fmu(p, "ModelExchange")


def _with_simulation(sc, **settings):
    from masndo.io.scenario import parse_scenario
    data = dict(sc.source)
    data["simulation"] = {**data.get("simulation", {}), **settings}
    return parse_scenario(data, origin=sc.name, base_dir=sc.base_dir)



def _run_one(source, base_dir, name, kind, h, plants, substeps, run_dir):
    """Worker: one run; returns its row (a picklable dict)."""
    from masndo.loop.sampled import is_sampled_plant
    from masndo.io.scenario import parse_scenario
    from masndo.loop.simulate import simulate
    t0 = time.perf_counter()
    row = {"h": h, "message": "", "blew_up_at_s": None}
    sim = {}
    try:
        sc = parse_scenario(source, origin=name, base_dir=base_dir)
        sim = dict(sc.simulation)
        if kind == "continuous":
            own = {a: None for a, ag in zip(sc.network.names,
                                            sc.network.agents)
                   if is_sampled_plant(ag.plant)}
            swap = {a: (None if is_sampled_plant(p) else p)
                    for a, p in plants.items()}
            res = simulate(sc.network.with_plants({**own, **swap}), **sim)
        else:
            sim["dt"] = _output_step(h, sim["dt"])
            net = sc.network.with_plants(plants) if plants else sc.network
            res = _sampled_run(net, h, substeps, sim)
        row["engine"] = res.settings.get("engine", "interconnect")
        res.save(run_dir)
        row.update({k: res.metrics[k] for k in METRIC_KEYS})
        ok = res.metrics["tracking_error_max_after"] <= TRACKING_BAND
        row["status"] = "tracks" if ok else "does not track"
    except (MasndoError, ValueError) as exc:
        from masndo.errors import SimulationError
        row.update({k: None for k in METRIC_KEYS})
        row["status"] = ("unstable" if isinstance(exc, SimulationError)
                         else "refused")
        row["message"] = str(exc).splitlines()[0][:300]
        row["blew_up_at_s"] = getattr(exc, "time", None)
    row["dt"] = sim.get("dt")
    row["elapsed_s"] = round(time.perf_counter() - t0, 3)
    return kind, row


def _sampled_run(net, h, substeps, sim):
    """One sampled run: compiled where that engine applies
    (`masndo.loop.sampled.sampled_engine` on ``auto``, whatever the
    horizon), else on the blocks."""
    from masndo.loop.sampled import sampled_engine
    from masndo.loop.simulate import simulate
    with net.sampled_loop(h, substeps) as loop:
        compiled = sampled_engine(loop, "auto", horizon=None)
        if compiled is not None:
            return compiled.simulate(**sim)
        loop.engine = "interconnect"        # not asked again
        return simulate(loop, **sim)


def _output_step(h, dt):
    """`dt` if h divides it, else the smallest multiple of h above it."""
    if samples_per(dt, h) is not None:
        return dt
    return h * math.ceil(dt / h)


def _run_all(sc, jobs, plants, substeps, tmp, workers, progress):
    """The runs on an embedded cluster of `workers` processes, in the
    order of `jobs`; ``(rows by h, the continuous reference's row)``."""
    rows, reference = [], None
    work = [Job("continuous" if h is None else f"h = {h:g} s", _run_one,
                (sc.source, sc.base_dir, sc.name, kind, h, plants, substeps,
                 os.path.join(os.path.abspath(tmp), "runs", _run_key(h))))
            for kind, h in jobs]
    with Progress(len(work), "sample study", unit="run",
                  enabled=progress) as bar:
        bar.say(f"sample study of {sc.name!r}: {len(jobs) - 1} step(s) and "
                f"the continuous reference, {workers} worker(s)")
        with Cluster(workers) as cluster:
            for k, fin in enumerate(cluster.run(work), 1):
                kind, row = fin.result()
                if kind == "continuous":
                    reference = row
                else:
                    rows.append(row)
                bar.say(f"  [{k}/{len(work)}] {fin.name}: {row['status']} "
                        f"({row['elapsed_s']:.1f} s)")
                bar.advance()
    rows.sort(key=lambda r: r["h"])
    return rows, reference


def _run_key(h):
    return "continuous" if h is None else f"h={h!r}"


# -- the verdict and the files -----------------------------------------------

def _verdict(rows):
    """Among the steps that ran (not refused), the largest h up to which
    every run tracks, and the first h (increasing) at which one does not."""
    last_ok, first_bad = None, None
    for r in rows:
        if r["status"] == "refused":
            continue
        if r["status"] == "tracks":
            last_ok = r["h"]
        else:
            first_bad = r["h"]
            break
    refused = [r["h"] for r in rows if r["status"] == "refused"]
    band = f"{TRACKING_BAND:.0%}"
    if last_ok is None and first_bad is None:
        text = "no step ran (every step was refused)"
    elif first_bad is None:
        text = (f"the loop tracks within {band} at every step that ran "
                f"(up to h = {last_ok:g} s)")
    elif last_ok is None:
        text = (f"the loop does not track within {band} even at the "
                f"smallest step that ran, h = {first_bad:g} s")
    else:
        text = (f"the loop tracks within {band} up to h = {last_ok:g} s "
                f"and first fails at h = {first_bad:g} s")
    if refused:
        text += "; refused: h = " + ", ".join(f"{h:g}" for h in refused) + \
            " s"
    return {"tracks_up_to_h": last_ok, "fails_from_h": first_bad,
            "refused_h": refused, "band": TRACKING_BAND, "text": text}


def _study(sc, rows, reference, substeps, plants, workers, wall):
    return {
        "generator": GENERATOR,
        "scenario": sc.name,
        "protocol": sc.network.protocol,
        "ndo": sc.network.use_ndo,
        "horizon": sc.simulation["horizon"],
        "t_after": sc.simulation["t_after"],
        "substeps": substeps,
        "plants": {a: _describe_plant(p) for a, p in plants.items()},
        "rows": rows,
        "reference": reference,
        "verdict": _verdict(rows),
        "timing": {"wall_time_s": round(wall, 2), "workers": workers},
        "command": "masndo sample-study SCENARIO --steps H1,H2,... "
                   "--out DIR",
    }


def _describe_plant(p):
    from masndo.loop.sampled import CoSimulationPlant
    if isinstance(p, CoSimulationPlant):
        return f"co-simulation FMU {os.path.basename(os.fspath(p.path))}"
    if p is None:
        return "native"
    if isinstance(p, (str, os.PathLike)):
        return f"model-exchange FMU {os.path.basename(os.fspath(p))}"
    return getattr(p, "name", type(p).__name__)


def _write(study, tmp):
    with open(os.path.join(tmp, "sample_study.csv"), "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(_COLUMNS)
        for r in [dict(study["reference"], h="continuous")] + study["rows"]:
            w.writerow(["" if r.get(c) is None else r.get(c)
                        for c in _COLUMNS])
    with open(os.path.join(tmp, "sample_study.md"), "w") as f:
        f.write(_markdown(study))
    from masndo.io.plot import plot_sample_study, save_figure
    save_figure(plot_sample_study(study),
                os.path.join(tmp, "sample_study.png"))
    with open(os.path.join(tmp, "sample_study.json"), "w") as f:
        json.dump(study, f, indent=2)


def _markdown(study):
    def fmt(v):
        if v is None:
            return "-"
        return f"{v:.4g}" if isinstance(v, float) else str(v)

    keys = ("tracking_error_max_after", "consensus_error_max_after",
            "settling_time_1pct", "u_max_after")
    lines = [f"# Sample study: scenario `{study['scenario']}`", "",
             f"Protocol `{study['protocol']}`, NDO "
             f"{'on' if study['ndo'] else 'off'}, horizon "
             f"{study['horizon']:g} s, metrics after t = "
             f"{study['t_after']:g} s, {study['substeps']} RK4 substep(s) "
             f"per sample.", ""]
    if study["plants"]:
        lines += ["Plants swapped in the sampled runs: " + ", ".join(
            f"{a}: {d}" for a, d in study["plants"].items()) + ".", ""]
    lines += [f"**Verdict:** {study['verdict']['text']}.", "",
              "| h (s) | status | " + " | ".join(keys) +
              " | output dt (s) | run (s) |",
              "|---" * (len(keys) + 4) + "|"]
    for r in [dict(study["reference"], h="continuous")] + study["rows"]:
        status = r["status"]
        if status == "unstable" and r.get("blew_up_at_s") is not None:
            status += f" at t = {r['blew_up_at_s']:.3g} s"
        lines.append(f"| {fmt(r['h'])} | {status} | " + " | ".join(
            fmt(r[k]) for k in keys) +
            f" | {fmt(r.get('dt'))} | {fmt(r['elapsed_s'])} |")
    refused = [r for r in study["rows"] if r["status"] == "refused"]
    for r in refused:
        lines += ["", f"h = {r['h']:g} s refused: {r['message']}"]
    lines += ["", f"Written by `{study['command']}` in "
                  f"{study['timing']['wall_time_s']:.1f} s.", ""]
    return "\n".join(lines)

