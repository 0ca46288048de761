"""Reproduce the paper's simulation (Section 3) and judge its claims.

`reproduce` runs the shipped ``paper`` scenario with both protocols
(``corrected`` and ``paper``), each with and without the NDO -- four runs, in
parallel worker processes (`masndo.studies.parallel.Cluster`) -- and writes
into ``out_dir``::

    report.md, report.json           the claims, measured, with verdicts
    fig2_outputs.png ... fig7_*.png  the paper's Figs. 2-7 (corrected protocol)
    paper_fig*.png                   the key figures of the printed protocol
    runs/<protocol>/<ndo|no_ndo>/    timeseries.csv and metrics.json per run

Every verdict is computed from the measured numbers by the rules written in
the report (`CLAIMS`); nothing is hard-coded.  Everything is written to a
temporary directory beside ``out_dir`` and renamed into place at the end, so
an interrupted run leaves nothing half-written.
"""

import json
import os
import platform
import shutil
import time

import numpy as np

from masndo.errors import UnknownNameError
from masndo.outputs import OutputDirectory, OutputDirectoryError
from masndo.progress import Progress
from masndo.studies.parallel import Cluster, Job, check_workers

__all__ = ["reproduce", "OutputDirectoryError", "PROTOCOL_ORDER",
           "NDO_PEAK_FACTOR", "NDO_PEAK_TOLERANCE", "GENERATOR"]

#: The protocols compared, the default first.
PROTOCOL_ORDER = ("corrected", "paper")

#: The paper's claim 4: the NDO reduces the errors "about five times".
NDO_PEAK_FACTOR = 5.0

#: "About" five times: a measured ratio within [5 / 1.5, 5 * 1.5] counts.
NDO_PEAK_TOLERANCE = 1.5

#: Marks a directory written by `reproduce` (so it may be replaced).
GENERATOR = "masndo reproduce"

#: The agent of the paper's Fig. 7.
_FIG7_AGENT = "A1"

_RUNS = (("corrected", True), ("paper", True), ("corrected", False),
         ("paper", False))   # longest first, to balance two workers


def reproduce(out_dir, progress=True, workers=2, scenario="paper"):
    """Run the paper's scenario four ways and write figures and a report.

    Parameters
    ----------
    out_dir : str or path-like
        Directory to create.  It must not exist, be empty, or be the output
        of an earlier `reproduce` (which is then replaced).
    progress : bool
        Show progress on stderr (the runs, then the figures).
    workers : int
        Worker processes of the embedded Dask cluster that runs the four
        runs (2 on a 2-core machine).
    scenario : str or path-like
        The scenario (the shipped ``paper`` by default).  The claims judged
        are the paper's, so another scenario is for experiments only.

    Returns
    -------
    dict
        The content of ``report.json``.

    Raises
    ------
    OutputDirectoryError
        If ``out_dir`` exists and holds something else.
    SettingsError
        If `workers` is not an integer >= 1.
    """
    t_start = time.perf_counter()
    target = OutputDirectory(out_dir, GENERATOR, "report.json")
    check_workers(workers, "`workers`")
    tmp = target.partial()
    try:
        # load the scenario here first, so a bad file fails before any work
        from masndo.io.scenario import load_scenario
        sc = load_scenario(scenario)
        _refuse_outside_the_paper(sc)
        runs = _run_all(scenario, tmp, progress, workers)
        t_sim = time.perf_counter() - t_start
        figures = _figures(runs, tmp, progress)
        t_fig = time.perf_counter() - t_start
        report = _report(sc, runs, figures, scenario, workers, t_sim)
        report["timing"]["figures_done_s"] = round(t_fig, 2)
        report["timing"]["wall_time_s"] = round(
            time.perf_counter() - t_start, 2)
        with open(os.path.join(tmp, "report.json"), "w") as f:
            json.dump(report, f, indent=2)
        with open(os.path.join(tmp, "report.md"), "w") as f:
            f.write(_markdown(report))
        target.move_into_place(tmp)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return report


def _refuse_outside_the_paper(sc):
    """Refuse (one `SettingsError` listing every item) a scenario the
    paper's claims are not about: a directed or switching graph, input
    saturation (``u_max``: claim 3, inputs within +-2, would hold by
    clipping) or imperfect communication (``[communication]``)."""
    from masndo.errors import SettingsError
    rule = ("reproduce judges the paper's claims, which are for a fixed "
            "undirected graph, unbounded inputs and ideal communication")
    fix = "remove it, or use masndo run, masndo check or masndo compare"
    found = []
    if sc.network.schedule is not None:
        found.append(("graph.schedule", "a switching graph"))
    elif sc.network.topology.directed:
        found.append(("graph.directed", "a directed graph"))
    src = sc.source or {}
    for i, (name, ag) in enumerate(zip(sc.network.names,
                                       sc.network.agents)):
        bound = ag.u_max
        if bound is None or not np.any(np.isfinite(bound)):
            continue                    # no bound, or inf: unbounded
        tables = src.get("agents") or []
        raw = tables[i] if i < len(tables) and isinstance(tables[i], dict) \
            else {}
        defaults = src.get("defaults") or {}
        where, value = (f"agents[{i}].u_max", raw["u_max"]) \
            if "u_max" in raw else ("defaults.u_max", defaults["u_max"]) \
            if "u_max" in defaults else (f"agent {name}: u_max",
                                         np.asarray(bound).tolist())
        if where not in [k for k, _ in found]:      # [defaults] once
            found.append((where, f"an input bound u_max = {value!r} "
                          f"(saturation)"))
    if sc.communication is not None or "communication" in src:
        found.append(("[communication]", "imperfect communication"))
    if found:
        raise SettingsError(
            [f"`{key}`: {rule}; {sc.name!r} has {what}; {fix}"
             for key, what in found],
            header=None if len(found) == 1 else
            f"`scenario`: {len(found)} settings outside the paper:")


# -- the runs -----------------------------------------------------------------

def _run_one(scenario, protocol, use_ndo, run_dir):
    """Worker: load the scenario, simulate, save; return the data needed
    for figures and the report (a picklable dict)."""
    from masndo.io.scenario import load_scenario
    t0 = time.perf_counter()
    sc = load_scenario(scenario).with_options(protocol=protocol,
                                              use_ndo=use_ndo)
    res = sc.run()
    res.save(run_dir)
    with open(os.path.join(run_dir, "metrics.json")) as f:
        metrics = json.load(f)
    return {"protocol": protocol, "use_ndo": use_ndo,
            "metrics": metrics, "t_after": res.t_after,
            "time": np.asarray(res.time), "labels": list(res.labels),
            "outputs": np.asarray(res.response.outputs),
            "wall_s": time.perf_counter() - t0, "pid": os.getpid()}


def _run_all(scenario, tmp, progress, workers):
    """The four runs on an embedded cluster of `workers` processes, as
    many at once as there are workers, longest first."""
    if isinstance(scenario, os.PathLike) or os.path.exists(str(scenario)):
        scenario = os.path.abspath(scenario)    # the same file on workers
    jobs = [Job(f"{p}/{_ndo_key(u)}", _run_one,
                (scenario, p, u, os.path.join(os.path.abspath(tmp), "runs",
                                              p, _ndo_key(u))))
            for p, u in _RUNS]
    runs = {}
    with Progress(len(jobs), "simulations", unit="run",
                  enabled=progress) as bar:
        bar.say(f"running {len(jobs)} simulations of {str(scenario)!r} on "
                f"{workers} worker process(es)")
        with Cluster(workers) as cluster:
            finished = cluster.run(jobs, limit=cluster.threads)
            bar.set_postfix_str(_running(cluster.running(), len(jobs)))
            for k, fin in enumerate(finished, 1):
                data = fin.result()
                runs[(data["protocol"], data["use_ndo"])] = _StoredRun(data)
                bar.say(f"  [{k}/{len(jobs)}] {fin.name} done "
                        f"({data['wall_s']:.1f} s)")
                bar.set_postfix_str(_running(cluster.running(),
                                             len(jobs) - k))
                bar.advance()
    return runs


def _running(names, left):
    """The bar's postfix: what runs now, and how many wait."""
    if not names:
        return ""
    queued = left - len(names)
    return (f"running {', '.join(names)}"
            + (f"; {queued} queued" if queued else ""))


class _StoredRun:
    """A run's outputs, with the interface `masndo.io.plot` reads."""

    def __init__(self, data):
        self.protocol = data["protocol"]
        self.use_ndo = data["use_ndo"]
        self.metrics = data["metrics"]
        self.t_after = data["t_after"]
        self.time = data["time"]
        self.labels = data["labels"]
        self.outputs = data["outputs"]
        self.wall_s = data["wall_s"]
        self._index = {lab: k for k, lab in enumerate(self.labels)}

    def signal(self, label):
        return self.outputs[self._index[label.replace(".", "_")]]

    def agent_signal(self, agent, base):
        rows = []
        while f"{agent}_{base}[{len(rows)}]" in self._index:
            rows.append(self._index[f"{agent}_{base}[{len(rows)}]"])
        if not rows:
            raise UnknownNameError(
                f"agent {agent!r} has no output {base!r} in this run (no "
                f"label {agent}_{base}[0]); its labels are like "
                f"{self.labels[:3]}")
        return self.outputs[rows]


def _ndo_key(use_ndo):
    return "ndo" if use_ndo else "no_ndo"


# -- figures ------------------------------------------------------------------

#: Figures `_figures` writes: Figs. 2-6 of the corrected protocol, Fig. 7
#: of each protocol, Figs. 2, 3 and 5 of the printed protocol.
_N_FIGURES = 5 + 2 + 3


def _figures(runs, out, progress=False):
    """Write the figures into `out`; ``{file name: what it shows}``."""
    from masndo.io import plot
    written = {}
    with Progress(_N_FIGURES, "figures", unit="figure",
                  enabled=progress) as bar:
        def saved(path):
            written[os.path.basename(path)] = what
            bar.advance()

        what = "corrected protocol, with NDO"
        plot.plot_result(runs[("corrected", True)], out, done=saved)
        fig7 = plot.FIGURES[7].format(agent=_FIG7_AGENT)
        for protocol, prefix in (("corrected", ""), ("paper", "paper_")):
            what = f"{protocol} protocol, with vs without NDO"
            h = plot.plot_ndo_comparison(runs[(protocol, True)],
                                         runs[(protocol, False)],
                                         _FIG7_AGENT)
            saved(plot.save_figure(h, os.path.join(out, prefix + fig7)))
        paper = runs[("paper", True)]
        what = "paper protocol (as printed), with NDO"
        for num, fn in ((2, plot.plot_outputs),
                        (3, plot.plot_tracking_errors),
                        (5, plot.plot_inputs)):
            name = "paper_" + plot.FIGURES[num]
            saved(plot.save_figure(fn(paper), os.path.join(out, name)))
    return written


# -- the report ---------------------------------------------------------------

def _peaks(run, agent, base, t_after):
    x = run.agent_signal(agent, base)
    after = run.time >= t_after
    return (float(np.abs(x[:, after]).max()), float(np.abs(x).max()))


def _ndo_ratio(runs, protocol, agent):
    w, wo = runs[(protocol, True)], runs[(protocol, False)]
    t_after = w.t_after
    out = {"agent": agent, "t_after": t_after}
    for base in ("e", "z1"):
        pw, pw_all = _peaks(w, agent, base, t_after)
        po, po_all = _peaks(wo, agent, base, t_after)
        xw, xo = w.agent_signal(agent, base), wo.agent_signal(agent, base)
        aw, ao = w.time >= t_after, wo.time >= t_after
        comp = []
        for l in range(xw.shape[0]):
            den = float(np.abs(xw[l, aw]).max())
            comp.append(float(np.abs(xo[l, ao]).max()) / den if den > 0
                        else None)
        out[base] = {
            "peak_with_ndo": pw, "peak_without_ndo": po,
            "ratio_per_component": comp,
            "ratio": po / pw if pw > 0 else None,
            "peak_with_ndo_whole_run": pw_all,
            "peak_without_ndo_whole_run": po_all,
            "ratio_whole_run": po_all / pw_all if pw_all > 0 else None,
        }
    return out


def _report(sc, runs, figures, scenario, workers, t_sim):
    from masndo import __version__
    from masndo.analysis.design import PAPER_LAMBDA_MAX_DELTA, check_design
    import control
    design = check_design(sc.network)
    ddict = design.to_dict()
    metrics = {p: {_ndo_key(u): runs[(p, u)].metrics for u in (True, False)}
               for p in PROTOCOL_ORDER}
    ratios = {p: _ndo_ratio(runs, p, _FIG7_AGENT) for p in PROTOCOL_ORDER}
    claims = _claims(design, metrics, ratios, PAPER_LAMBDA_MAX_DELTA)
    sim = dict(sc.simulation)
    return {
        "generator": GENERATOR,
        "masndo_version": __version__,
        "command": "masndo reproduce --out DIR",
        "scenario": str(scenario),
        "simulation": sim,
        "lambda_max_delta": design.lambda_max_delta,
        "lambda_max_L_plus_I": design.lambda_max_L_plus_I,
        "paper_lambda_max_delta": PAPER_LAMBDA_MAX_DELTA,
        "lambda_explanation": design.explanation,
        "design_check": ddict,
        "design_check_text": design.to_text(),
        "runs": metrics,
        "ndo_peak_ratio": ratios,
        "claims": claims,
        "figures": figures,
        "timing": {
            "workers": workers, "cpu_count": os.cpu_count(),
            "simulations_done_s": round(t_sim, 2),
            "run_wall_s": {f"{p}/{_ndo_key(u)}": round(runs[(p, u)].wall_s, 2)
                           for p, u in _RUNS},
        },
        "environment": {"python": platform.python_version(),
                        "control": control.__version__,
                        "numpy": np.__version__,
                        "platform": platform.platform()},
    }


def _claims(design, metrics, ratios, paper_lambda):
    """Each claim of docs/theory.md: the paper's value, the measured values
    and a verdict per protocol, all computed from the numbers."""
    R, NR, INC = "reproduced", "not reproduced", "the paper is inconsistent"
    out = []

    # 1 -- lambda_max(Delta)
    lam, lam_LI = design.lambda_max_delta, design.lambda_max_L_plus_I
    if abs(lam - paper_lambda) < 5e-4:
        v1 = R
    elif abs(lam_LI - paper_lambda) < 5e-4:
        v1 = INC
    else:
        v1 = NR
    out.append({
        "id": "1", "claim": "lambda_max(Delta) = 4.414, Delta = Ltilde^-1 "
                            "(Section 3)",
        "paper_value": paper_lambda,
        "rule": "reproduced if |lambda_max((L+H)^-1) - 4.414| < 5e-4; the "
                "paper is inconsistent if instead lambda_max(L + I) matches "
                "4.414 (its number is another matrix's eigenvalue)",
        "measured": {p: {"lambda_max_delta": lam,
                         "lambda_max_L_plus_I": lam_LI}
                     for p in PROTOCOL_ORDER},
        "verdict": {p: v1 for p in PROTOCOL_ORDER},
        "command": "masndo check paper",
        "note": "why the paper's number differs: see lambda_max(Delta) "
                "below (`lambda_explanation` in report.json)",
    })

    # 2 -- errors within +-1 % after about 3 s
    m2, v2 = {}, {}
    for p in PROTOCOL_ORDER:
        mm = metrics[p]["ndo"]
        m2[p] = {k: mm[k] for k in ("tracking_error_max_after",
                                    "consensus_error_max_after",
                                    "settling_time_1pct", "t_after")}
        ok = (mm["tracking_error_max_after"] <= 0.01
              and mm["consensus_error_max_after"] <= 0.01)
        v2[p] = R if ok else NR
    out.append({
        "id": "2", "claim": "after about 3 s the tracking and consensus "
                            "errors of all followers stay within +-1 % "
                            "(Figs. 3, 4)",
        "paper_value": {"band": 0.01, "t_after": 3.0},
        "rule": "with the NDO: reproduced if max |e_il(t)| <= 0.01 and max "
                "|z^1_il(t)| <= 0.01 over all agents i, components l and "
                "t >= t_after (3 s); 1 % is read as 0.01 absolute (the leader "
                "has unit amplitude)",
        "measured": m2, "verdict": v2,
        "command": "masndo simulate paper --out DIR --protocol P",
        "note": ("the printed protocol drives every y_i to 0, not y_r "
                 "(docs/theory.md), so its tracking error stays near 1"
                 if v2["paper"] == NR else ""),
    })

    # 3 -- inputs within +-2 after the transient
    m3, v3 = {}, {}
    for p in PROTOCOL_ORDER:
        mm = metrics[p]["ndo"]
        m3[p] = {"u_max_after": mm["u_max_after"], "t_after": mm["t_after"]}
        v3[p] = R if mm["u_max_after"] <= 2.0 else NR
    out.append({
        "id": "3", "claim": "after the initial transient the inputs stay "
                            "within +-2 (Fig. 5)",
        "paper_value": 2.0,
        "rule": "with the NDO: reproduced if max |u_ik(t)| <= 2 over all "
                "agents, inputs and t >= t_after (3 s)",
        "measured": m3, "verdict": v3,
        "command": "masndo simulate paper --out DIR --protocol P",
        "note": "",
    })

    # 4 -- NDO reduces the errors about five times at the peak
    lo = NDO_PEAK_FACTOR / NDO_PEAK_TOLERANCE
    hi = NDO_PEAK_FACTOR * NDO_PEAK_TOLERANCE
    m4, v4 = {}, {}
    for p in PROTOCOL_ORDER:
        r = ratios[p]
        m4[p] = {"ratio_e": r["e"]["ratio"], "ratio_z1": r["z1"]["ratio"],
                 "peak_e_with_ndo": r["e"]["peak_with_ndo"],
                 "peak_e_without_ndo": r["e"]["peak_without_ndo"],
                 "peak_z1_with_ndo": r["z1"]["peak_with_ndo"],
                 "peak_z1_without_ndo": r["z1"]["peak_without_ndo"],
                 "ratio_e_whole_run": r["e"]["ratio_whole_run"],
                 "ratio_z1_whole_run": r["z1"]["ratio_whole_run"]}
        ok = all(x is not None and lo <= x <= hi
                 for x in (r["e"]["ratio"], r["z1"]["ratio"]))
        v4[p] = R if ok else NR
    out.append({
        "id": "4", "claim": "the NDO reduces the tracking and consensus "
                            "errors about five times at the peak (Fig. 7, "
                            "A1)",
        "paper_value": NDO_PEAK_FACTOR,
        "rule": (f"peak = max over components l and t >= t_after (3 s) of "
                 f"|e_1l(t)| (resp. |z^1_1l(t)|) of agent {_FIG7_AGENT}; "
                 f"ratio = peak without NDO / peak with NDO; reproduced if "
                 f"both ratios lie in [{lo:.2f}, {hi:.2f}] (5 within a "
                 f"factor {NDO_PEAK_TOLERANCE:g}).  The transient t < 3 s is "
                 f"excluded: there the peak is set by the initial condition "
                 f"(e(0) = x(0) - y_r(0) is the same with and without NDO); "
                 f"the whole-run ratios are reported too"),
        "measured": m4, "verdict": v4,
        "command": "masndo simulate paper --out DIR --protocol P  and  "
                   "masndo simulate paper --out DIR2 --protocol P --no-ndo",
        "note": "",
    })

    # 5 -- Theorem 1's conditions for Table 1's design
    eq11 = [c for c in design.conditions if c["name"].startswith("Eq.11")]
    ndo = [c for c in design.conditions if "(NDO)" in c["name"]]
    kappa_ok = design.kappa > 0
    eq11_ok = all(c["holds"] for c in eq11)
    out.append({
        "id": "5a", "claim": "Table 1's C_i^1 satisfies the gain condition "
                             "of Eq. 11 (Section 3)",
        "paper_value": "holds",
        "rule": "reproduced if lambda_min(C_i^1) >= k_i/2 lambda_max(Delta) "
                "+ (lambda_bar_i^1 + 1)/2 for every agent, with k_i = 2 and "
                "lambda_max(Delta) = 1/lambda_min(L+H)",
        "measured": {p: {"lambda_min_C1": [c["value"] for c in eq11],
                         "threshold": [c["threshold"] for c in eq11],
                         "holds": eq11_ok} for p in PROTOCOL_ORDER},
        "verdict": {p: R if eq11_ok else NR for p in PROTOCOL_ORDER},
        "command": "masndo check paper",
        "note": "",
    })
    failing = sorted({f"{c['agent']} L^{c['level']} (lambda_min = "
                      f"{c['value']:g})" for c in ndo if not c["holds"]})
    out.append({
        "id": "5b", "claim": "Theorem 1 applies to the simulation: kappa > 0 "
                             "in Eq. 39 (lambda_min(L^q) > 1, 1/tau > 1, "
                             "lambda_min(C^q) > (lambda_bar^q+1)/2, "
                             "lambda_min(C^n) > 1/2, k > 0)",
        "paper_value": "kappa > 0",
        "rule": "reproduced if every term of kappa is > 0 for Table 1's "
                "design; the paper is inconsistent if its own design "
                "violates its theorem's condition",
        "measured": {p: {"kappa": design.kappa,
                         "failed": [f"{c['name']} [{c['agent']}, q="
                                    f"{c['level']}]: {c['value']:g} vs "
                                    f"{c['threshold']:g}"
                                    for c in design.failed()]}
                     for p in PROTOCOL_ORDER},
        "verdict": {p: R if kappa_ok else INC for p in PROTOCOL_ORDER},
        "command": "masndo check paper",
        "note": ("" if kappa_ok else
                 "Table 1's NDO gains L = 0.8 I (A1) and L = I (A2-A4) do not "
                 "satisfy lambda_min(L^q) > 1: " + "; ".join(failing)),
    })
    return out


# -- markdown -----------------------------------------------------------------

def _fmt(v):
    if v is None:
        return "never"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, list):
        return "[" + ", ".join(_fmt(x) for x in v) + "]"
    if isinstance(v, dict):
        return ", ".join(f"{k} = {_fmt(x)}" for k, x in v.items())
    return str(v)


def _measured_text(measured):
    return "; ".join(f"{k} = {_fmt(v)}" for k, v in measured.items()
                     if k not in ("t_after", "failed"))


def _markdown(rep):
    t = rep["timing"]
    L = [
        "# Reproduction of Jin, Chen, Li, Shi (2023), Section 3",
        "",
        f"Generated by `{rep['command']}` (masndo {rep['masndo_version']}), "
        f"scenario `{rep['scenario']}`: both protocols (`corrected`, the "
        f"default, and `paper`, Eqs. 11-26 as printed), each with and "
        f"without the NDO.  Simulation: horizon "
        f"{rep['simulation']['horizon']:g} s, output step "
        f"{rep['simulation']['dt']:g} s, {rep['simulation']['method']}, "
        f"rtol {rep['simulation']['rtol']:g}, atol "
        f"{rep['simulation']['atol']:g}; metrics after t_after = "
        f"{rep['simulation']['t_after']:g} s.",
        "",
        f"Wall time: **{t['wall_time_s']:.1f} s** on {t['cpu_count']} CPU(s) "
        f"with {t['workers']} worker process(es) (simulations done at "
        f"{t['simulations_done_s']:.1f} s; single runs: "
        + ", ".join(f"{k} {v:.1f} s" for k, v in t["run_wall_s"].items())
        + ").",
        "",
        "## Claims",
        "",
        "| # | claim | paper | protocol | measured | verdict |",
        "|---|---|---|---|---|---|",
    ]
    for c in rep["claims"]:
        for k, p in enumerate(PROTOCOL_ORDER):
            L.append(f"| {c['id'] if k == 0 else ''} | "
                     f"{c['claim'] if k == 0 else ''} | "
                     f"{_fmt(c['paper_value']) if k == 0 else ''} | {p} | "
                     f"{_measured_text(c['measured'][p])} | "
                     f"**{c['verdict'][p]}** |")
    L += ["", "### How each verdict is decided", ""]
    for c in rep["claims"]:
        L.append(f"- **{c['id']}.** {c['rule']}.  Reproduce with "
                 f"`{c['command']}`.")
        if c["note"]:
            L.append(f"  {c['note']}")
    L += ["", "## lambda_max(Delta)", "",
          f"- lambda_max(Delta) = 1/lambda_min(L + H) = "
          f"**{rep['lambda_max_delta']:.4f}**",
          f"- lambda_max(L + I) = **{rep['lambda_max_L_plus_I']:.4f}** "
          f"(the paper prints {rep['paper_lambda_max_delta']})",
          "", rep["lambda_explanation"], ""]
    r4 = rep["ndo_peak_ratio"]
    L += ["## NDO peak ratio (claim 4), agent A1", "",
          "| protocol | signal | peak with NDO | peak without NDO | ratio "
          "(t >= t_after) | per component | ratio (whole run) |",
          "|---|---|---|---|---|---|---|"]
    for p in PROTOCOL_ORDER:
        for base in ("e", "z1"):
            d = r4[p][base]
            L.append(f"| {p} | {base} | {_fmt(d['peak_with_ndo'])} | "
                     f"{_fmt(d['peak_without_ndo'])} | {_fmt(d['ratio'])} | "
                     f"{_fmt(d['ratio_per_component'])} | "
                     f"{_fmt(d['ratio_whole_run'])} |")
    L += ["", "## Metrics of the four runs", "",
          "(the keys of each run's `metrics.json`; files under "
          "`runs/<protocol>/<ndo|no_ndo>/`)", "",
          "| protocol | NDO | tracking max | consensus max | settling 1 % "
          "(s) | u max | NDO error RMS |",
          "|---|---|---|---|---|---|---|"]
    for p in PROTOCOL_ORDER:
        for key in ("ndo", "no_ndo"):
            m = rep["runs"][p][key]
            L.append(f"| {p} | {key} | {_fmt(m['tracking_error_max_after'])}"
                     f" | {_fmt(m['consensus_error_max_after'])} | "
                     f"{_fmt(m['settling_time_1pct'])} | "
                     f"{_fmt(m['u_max_after'])} | "
                     f"{_fmt(m['ndo_error_rms_after'])} |")
    L += ["", "## Design check (Eq. 11, Theorem 1)", ""]
    L += _design_markdown(rep["design_check"])
    L += ["", "## Figures", ""]
    for name, what in rep["figures"].items():
        L += [f"### {name} ({what})", "", f"![{name}]({name})", ""]
    return "\n".join(L) + "\n"


def _design_markdown(d):
    """The design check as markdown: kappa, the bounds lambda_bar, the
    table of conditions and their notes (lambda_max(Delta) and its
    explanation have their own section)."""
    conds = d["conditions"]
    failed = sum(not c["holds"] for c in conds)
    L = [f"Protocol `{d['protocol']}`, NDO {'on' if d['use_ndo'] else 'off'}"
         f"; the conditions are those of the paper's proof (written for its "
         f"printed protocol).  kappa = **{_fmt(d['kappa'])}**; {failed} of "
         f"{len(conds)} conditions do not hold.", "",
         "lambda_bar (upper bound of lambda_max(G G^T)): " + "; ".join(
             f"{lb['agent']} q={lb['level']}: {_fmt(lb['value'])} "
             f"({lb['method']})" for lb in d["lambda_bar"]) + ".", "",
         "lmin, lmax: smallest, largest eigenvalue; lbar: lambda_bar.", "",
         "| condition | agent | q | value | threshold | holds |",
         "|---|---|---|---|---|---|"]
    for c in conds:
        L.append(f"| {c['name']} | {c['agent'] or '-'} | "
                 f"{'-' if c['level'] is None else c['level']} | "
                 f"{_fmt(c['value'])} | {_fmt(c['threshold'])} | "
                 f"{'yes' if c['holds'] else '**no**'} |")
    notes = {}
    for c in conds:
        if c.get("note"):
            notes.setdefault(c["name"], c["note"])
    if notes:
        L += ["", "Notes:", ""]
        L += [f"- {name}: {note}" for name, note in notes.items()]
    return L
