"""``masndo sweep-report DIR``: what a control engineer looks at.

From ``DIR/results.csv`` it writes ``DIR/report/`` (whole or not at all):

- ``<metric>_vs_<parameter>.png`` for each swept parameter: the metric's
  median over everything else that varies (other parameters, Monte Carlo
  draws) against the parameter, with the 10-90 % band and the range, and
  the share of failed runs at each value;
- ``<metric>_map_<p1>__<p2>.png`` for each pair of numeric parameters: a
  heat map of the median over draws (and other parameters), cells with
  failed runs hatched and counted;
- ``<metric>_distribution.png``: the metric over all runs (histogram and
  empirical CDF), the figure of a Monte Carlo study with no grid;
- ``report.md`` and ``report.json``: counts, the best settings (grid/zip
  points ranked by their share of failed runs, then by the median metric
  over their draws, with the worst draw) and the first errors.

The numbers are computed here; the figures are drawn by `masndo.io.plot`.
"""

import json
import math
import os
import re
import shutil
from collections import defaultdict

import numpy as np

from masndo.loop.metrics import METRIC_KEYS
from masndo.studies.sweeps.spec import SweepError
from masndo.studies.sweeps.store import read_results

__all__ = ["write_report", "summarise"]


def _slug(text):
    return re.sub(r"[^A-Za-z0-9]+", "_", text).strip("_")


def summarise(rows, metric="tracking_error_max_after"):
    """Per grid/zip point: its parameters, runs, failures and the
    metric's median, worst and best over its draws (a finished run with
    no value, e.g. never settled, counts as the worst, +inf, and is
    counted in ``no_value``); sorted best first: by the share of failed
    runs, then by the median (points with no finished run last)."""
    params = sorted(k for k in (rows[0] if rows else {})
                    if k.startswith("param:"))
    points = defaultdict(list)
    for r in rows:
        points[r["point"]].append(r)
    out = []
    for pt, rs in points.items():
        # a finished run without a value (settling_time_1pct: never
        # settled) counts as the worst value, +inf
        vals = [r[metric] if isinstance(r[metric], float) and
                math.isfinite(r[metric]) else math.inf
                for r in rs if r["status"] == "done"]
        fin = lambda v: None if v is None or not math.isfinite(v) else v
        med = float(np.median(vals)) if vals else None
        out.append({
            "point": int(pt),
            "params": {p[6:]: rs[0][p] for p in params},
            "runs": len(rs), "failed": sum(r["status"] != "done" for r in rs),
            "no_value": sum(v == math.inf for v in vals),
            "median": fin(med),
            "worst": fin(float(np.max(vals))) if vals else None,
            "best": fin(float(np.min(vals))) if vals else None})
    out.sort(key=lambda s: (s["failed"] == s["runs"],
                            s["failed"] / s["runs"],
                            math.inf if s["median"] is None else s["median"]))
    return out


def write_report(out, metric="tracking_error_max_after", best=10):
    """Write ``out/report/``; returns its path."""
    from masndo.io.outdir import OutputDirectory
    if metric not in METRIC_KEYS:
        raise SweepError(f"--metric {metric!r}: not a metric; use one of "
                         f"{list(METRIC_KEYS)}")
    if not isinstance(best, int) or isinstance(best, bool) or best < 1:
        raise SweepError(f"--best {best!r}: must be an integer >= 1, e.g. "
                         f"--best 10")
    rows = read_results(out)
    if not rows:
        raise SweepError(f"{out}/results.csv has no runs yet; run "
                         f"`masndo sweep` first")
    params = [k[6:] for k in rows[0] if k.startswith("param:")]
    target = OutputDirectory(os.path.join(out, "report"),
                             "masndo sweep-report", "report.json")
    target.check()
    tmp = target.partial()
    try:
        figures = [_histogram(rows, metric, tmp)] if any(
            r["status"] == "done" for r in rows) else []
        for p in params:
            figures.append(_versus(rows, p, metric, tmp))
        numeric = [p for p in params if all(
            isinstance(r[f"param:{p}"], float) for r in rows)]
        for i, a in enumerate(numeric):
            for b in numeric[i + 1:]:
                figures.append(_heatmap(rows, a, b, metric, tmp))
        table = summarise(rows, metric)
        failed = [r for r in rows if r["status"] != "done"]
        summary = {
            "generator": "masndo sweep-report", "metric": metric,
            "runs": len(rows), "done": len(rows) - len(failed),
            "failed": len(failed), "parameters": params,
            "best": table[:best], "figures": [os.path.basename(f)
                                              for f in figures],
            "errors": [{"run_id": r["run_id"], "error": r["error"]}
                       for r in failed[:20]]}
        with open(os.path.join(tmp, "report.json"), "w") as f:
            json.dump(summary, f, indent=2)
        with open(os.path.join(tmp, "report.md"), "w") as f:
            f.write(_markdown(summary, table[:best]))
        target.move_into_place(tmp)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return target.path


def _values(rows, p):
    return sorted({r[f"param:{p}"] for r in rows},
                  key=lambda v: (not isinstance(v, float),
                                 v if isinstance(v, float) else str(v)))


def _finished(rs, metric):
    m = np.array([r[metric] for r in rs if r["status"] == "done" and
                  isinstance(r[metric], float)], float)
    return m[np.isfinite(m)]


def _versus(rows, p, metric, folder):
    from masndo.io.plot import plot_sweep_versus, save_figure
    vals = _values(rows, p)
    stats = {k: [] for k in ("median", "p10", "p90", "min", "max",
                             "failed")}
    for v in vals:
        rs = [r for r in rows if r[f"param:{p}"] == v]
        m = _finished(rs, metric)
        stats["failed"].append(sum(r["status"] != "done" for r in rs) /
                               len(rs))
        for k, f in (("median", np.median), ("p10", lambda a: np.percentile(
                a, 10)), ("p90", lambda a: np.percentile(a, 90)),
                     ("min", np.min), ("max", np.max)):
            stats[k].append(float(f(m)) if m.size else np.nan)
    path = os.path.join(folder, f"{_slug(metric)}_vs_{_slug(p)}.png")
    return save_figure(plot_sweep_versus(vals, stats, p, metric), path)


def _heatmap(rows, a, b, metric, folder):
    from masndo.io.plot import plot_sweep_map, save_figure
    va, vb = _values(rows, a), _values(rows, b)
    M = np.full((len(vb), len(va)), np.nan)
    F = np.zeros((len(vb), len(va)), int)
    for i, x in enumerate(va):
        for j, y in enumerate(vb):
            rs = [r for r in rows if r[f"param:{a}"] == x and
                  r[f"param:{b}"] == y]
            m = _finished(rs, metric)
            F[j, i] = sum(r["status"] != "done" for r in rs)
            if m.size:
                M[j, i] = np.median(m)
    path = os.path.join(folder, f"{_slug(metric)}_map_{_slug(a)}__"
                                f"{_slug(b)}.png")
    return save_figure(plot_sweep_map(M, F, va, vb, a, b, metric), path)


def _histogram(rows, metric, folder):
    from masndo.io.plot import plot_sweep_histogram, save_figure
    m = _finished(rows, metric)
    failed = sum(r["status"] != "done" for r in rows)
    path = os.path.join(folder, f"{_slug(metric)}_distribution.png")
    return save_figure(plot_sweep_histogram(m, failed, metric), path)


def _markdown(summary, table):
    lines = [f"# Sweep report: {summary['metric']}", "",
             f"{summary['runs']} runs: {summary['done']} done, "
             f"{summary['failed']} failed.", "",
             f"## Best settings (median {summary['metric']} over the "
             f"draws at each setting)", ""]
    ps = summary["parameters"]
    lines.append("| rank | " + " | ".join(ps) +
                 " | median | worst | runs | failed |")
    lines.append("|---" * (len(ps) + 5) + "|")
    fmt = lambda v: "-" if v is None else (f"{v:.4g}" if isinstance(
        v, float) else str(v))
    for k, s in enumerate(table, 1):
        lines.append(f"| {k} | " + " | ".join(fmt(s["params"][p])
                                               for p in ps) +
                     f" | {fmt(s['median'])} | {fmt(s['worst'])} | "
                     f"{s['runs']} | {s['failed']} |")
    lines += ["", "## Figures", ""]
    lines += [f"![{f}]({f})" for f in summary["figures"]]
    if summary["errors"]:
        lines += ["", "## Failed runs (first 20)", ""]
        lines += [f"- `{e['run_id']}`: {e['error']}"
                  for e in summary["errors"]]
    return "\n".join(lines) + "\n"
