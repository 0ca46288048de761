"""``masndo sweep-report DIR``: what a control engineer looks at.

From ``DIR/results.csv`` it writes ``DIR/report/`` (whole or not at all):

- ``<metric>_vs_<parameter>.png`` for each swept parameter: the metric's
  median over everything else that varies (other numeric parameters,
  Monte Carlo draws) against the parameter, with the 10-90 % band and the
  range, and the share of failed runs at each value;
- ``<metric>_map_<p1>__<p2>.png`` for each pair of numeric parameters: a
  heat map of the median over draws (and other parameters), cells with
  failed runs hatched and counted;
- ``<metric>_distribution.png``: the metric over all runs (histogram and
  empirical CDF), the figure of a Monte Carlo study with no grid;
- ``report.md`` and ``report.json``: counts, the medians of each
  parameter's values, the best settings (grid/zip points ranked by their
  share of failed runs, then by the median metric over their draws, with
  the worst draw) and the first errors.

A categorical parameter (one whose values are not all numbers, such as
``protocol`` or ``ndo``) is never pooled: every figure and every median
table is split by the categorical parameters, one panel (one row) per
combination of their values that the sweep ran (`facets`).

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

__all__ = ["write_report", "summarise", "facets", "medians"]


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
    from masndo.outputs import OutputDirectory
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
        cats = categorical(rows)
        figures = [_histogram(rows, metric, tmp)] if any(
            r["status"] == "done" for r in rows) else []
        for p in params:
            figures.append(_versus(rows, p, metric, tmp))
        numeric = [p for p in params if p not in cats]
        for i, a in enumerate(numeric):
            for b in numeric[i + 1:]:
                figures.append(_heatmap(rows, a, b, metric, tmp))
        table = summarise(rows, metric)
        failed = [r for r in rows if r["status"] != "done"]
        summary = {
            "generator": "masndo sweep-report", "metric": metric,
            "runs": len(rows), "done": len(rows) - len(failed),
            "failed": len(failed), "parameters": params,
            "categorical": cats,
            "medians": {p: medians(rows, p, metric) for p in params},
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


def categorical(rows):
    """The parameters whose values are not all numbers (``protocol``,
    ``ndo``, ...), in the order of the columns."""
    params = [k[6:] for k in (rows[0] if rows else {})
              if k.startswith("param:")]
    return [p for p in params
            if not all(isinstance(r[f"param:{p}"], float) for r in rows)]


def facets(rows, by):
    """``[(facet, rows)]``: the rows split by the values of the
    parameters `by` (a facet is ``{parameter: value}``), one entry per
    combination the sweep ran, in the order of the values; ``[({},
    rows)]`` when `by` is empty."""
    groups = defaultdict(list)
    for r in rows:
        groups[tuple(r[f"param:{p}"] for p in by)].append(r)
    order = [{v: k for k, v in enumerate(_values(rows, p))} for p in by]
    keys = sorted(groups, key=lambda key: [o[v] for o, v in zip(order,
                                                                 key)])
    return [(dict(zip(by, key)), groups[key]) for key in keys]


def _facet_label(facet):
    return ", ".join(f"{p} = {v}" for p, v in facet.items())


def _finished(rs, metric):
    m = np.array([r[metric] for r in rs if r["status"] == "done" and
                  isinstance(r[metric], float)], float)
    return m[np.isfinite(m)]


def _stats(rs, metric):
    """The median, 10 and 90 % points, range and share of failed runs
    of `metric` over the runs `rs` (NaN where no run finished)."""
    m = _finished(rs, metric)
    out = {"runs": len(rs),
           "failed": sum(r["status"] != "done" for r in rs) / len(rs)}
    for k, f in (("median", np.median),
                 ("p10", lambda a: np.percentile(a, 10)),
                 ("p90", lambda a: np.percentile(a, 90)),
                 ("min", np.min), ("max", np.max)):
        out[k] = float(f(m)) if m.size else math.nan
    return out


def _by_value(rows, p, metric):
    """Per facet of the other categorical parameters: the values of `p`
    it ran and the `_stats` of `metric` at each, as lists."""
    out = []
    for facet, rs in facets(rows, [c for c in categorical(rows) if c != p]):
        vals = _values(rs, p)
        each = [_stats([r for r in rs if r[f"param:{p}"] == v], metric)
                for v in vals]
        out.append((facet, vals, {k: [e[k] for e in each]
                                  for k in each[0]}))
    return out


def medians(rows, p, metric="tracking_error_max_after"):
    """The median of `metric` at each value of parameter `p` (over the
    finished runs with a finite value), split by the other categorical
    parameters: ``[{"facet", "values", "median", "runs", "failed"}]``,
    one entry per facet (None where no run finished)."""
    fin = lambda v: None if not math.isfinite(v) else v
    return [{"facet": facet, "values": vals,
             "median": [fin(m) for m in st["median"]],
             "runs": st["runs"],
             "failed": [round(f * n) for f, n in zip(st["failed"],
                                                     st["runs"])]}
            for facet, vals, st in _by_value(rows, p, metric)]


def _versus(rows, p, metric, folder):
    from masndo.io.plot import save_figure
    path = os.path.join(folder, f"{_slug(metric)}_vs_{_slug(p)}.png")
    return save_figure(versus_figure(rows, p, metric), path)


def versus_figure(rows, p, metric):
    """The figure of `metric` against parameter `p`: one panel per facet
    of the other categorical parameters."""
    from masndo.io.plot import plot_sweep_versus
    panels = [(_facet_label(f), vals, st)
              for f, vals, st in _by_value(rows, p, metric)]
    return plot_sweep_versus(panels, p, metric)


def _heatmap(rows, a, b, metric, folder):
    from masndo.io.plot import save_figure
    path = os.path.join(folder, f"{_slug(metric)}_map_{_slug(a)}__"
                                f"{_slug(b)}.png")
    return save_figure(map_figure(rows, a, b, metric), path)


def map_figure(rows, a, b, metric):
    """The heat map of the median `metric` over parameters `a` and `b`:
    one panel per facet of the categorical parameters."""
    from masndo.io.plot import plot_sweep_map
    panels = []
    for facet, rs in facets(rows, categorical(rows)):
        va, vb = _values(rs, a), _values(rs, b)
        M = np.full((len(vb), len(va)), np.nan)
        F = np.zeros((len(vb), len(va)), int)
        for i, x in enumerate(va):
            for j, y in enumerate(vb):
                cell = [r for r in rs if r[f"param:{a}"] == x and
                        r[f"param:{b}"] == y]
                m = _finished(cell, metric)
                F[j, i] = sum(r["status"] != "done" for r in cell)
                if m.size:
                    M[j, i] = np.median(m)
        panels.append((_facet_label(facet), M, F, va, vb))
    return plot_sweep_map(panels, a, b, metric)


def _histogram(rows, metric, folder):
    from masndo.io.plot import plot_sweep_histogram, save_figure
    panels = [(_facet_label(f), _finished(rs, metric),
               sum(r["status"] != "done" for r in rs))
              for f, rs in facets(rows, categorical(rows))]
    path = os.path.join(folder, f"{_slug(metric)}_distribution.png")
    return save_figure(plot_sweep_histogram(panels, metric), path)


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
    lines += _median_tables(summary)
    lines += ["", "## Figures", ""]
    lines += [f"![{f}]({f})" for f in summary["figures"]]
    if summary["errors"]:
        lines += ["", "## Failed runs (first 20)", ""]
        lines += [f"- `{e['run_id']}`: {e['error']}"
                  for e in summary["errors"]]
    return "\n".join(lines) + "\n"


def _median_tables(summary):
    """``## Medians``: per parameter, one row per facet of the other
    categorical parameters, one column per value."""
    fmt = lambda v: "-" if v is None else (f"{v:.4g}" if isinstance(
        v, float) else str(v))
    lines = ["", f"## Median {summary['metric']} at each value", "",
             "Over the finished runs at that value (other numeric "
             "parameters and draws pooled); a run that failed is counted "
             "in brackets.  Never pooled over a categorical parameter: one "
             "row per combination of their values."]
    for p, entries in summary["medians"].items():
        by = list(entries[0]["facet"]) if entries else []
        vals = []
        for e in entries:
            vals += [v for v in e["values"] if v not in vals]
        lines += ["", f"### {p}", "",
                  "| " + " | ".join(by + [f"{p} = {fmt(v)}" for v in vals])
                  + " |", "|---" * (len(by) + len(vals)) + "|"]
        for e in entries:
            at = {v: (m, f) for v, m, f in zip(e["values"], e["median"],
                                                e["failed"])}
            cells = [fmt(e["facet"][c]) for c in by]
            for v in vals:
                if v not in at:
                    cells.append("")
                    continue
                m, f = at[v]
                cells.append(fmt(m) + (f" ({f} failed)" if f else ""))
            lines.append("| " + " | ".join(cells) + " |")
    return lines
