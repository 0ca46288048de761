"""Figures of a closed-loop run, after the paper's Figs. 2-7.

The only masndo module that imports matplotlib (the numerics never do).  On a
machine without a display it selects the non-interactive Agg backend.

Every function takes a `SimulationResult` (or any object with the same
``time``, ``labels``, ``agent_signal(agent, base)``, ``signal(label)`` and
``t_after``) and returns a `control.ControlPlot`, python-control's plot
handle: ``.figure``, ``.axes`` (2-D array of Axes) and ``.lines`` (an array of
the same shape, each entry the list of `Line2D` drawn in that Axes), so
callers and tests can inspect what was drawn.

=========================  ===================================================
`plot_outputs`             Fig. 2: outputs y_i against the leader's y_r
`plot_tracking_errors`     Fig. 3: e_i = y_i - y_r (full run, after t_after)
`plot_consensus_errors`    Fig. 4: z_i^1 (full run, after t_after)
`plot_inputs`              Fig. 5: u_i (full run, after t_after)
`plot_disturbances`        Fig. 6: Dhat_i^q against D_i^q
`plot_ndo_comparison`      Fig. 7: one agent's e and z^1, with vs without NDO
`plot_result`              writes the standard PNGs of one run
`plot_sample_study`        a sample study's errors against the step h
`plot_eigenvalues`         frozen-time eigenvalues along a trajectory
`plot_attenuation`         disturbance-to-error gain with and without NDO
`plot_comparison`          a comparison study's error and input curves
`plot_delay_margins`       its tracking error against the delay
`plot_trigger_savings`     its tracking and messages against the trigger
=========================  ===================================================

`plot_sample_study` takes the dict `masndo.studies.sample_study.sample_study`
returns (the content of ``sample_study.json``) instead of a run;
`plot_eigenvalues` a `masndo.analysis.linearize.Linearization`;
`plot_attenuation` a `masndo.analysis.trajectory.DisturbanceAttenuation`;
the comparison figures the dict `masndo.studies.compare.compare` returns.
"""

import math
import os
import re
import sys

import matplotlib
import matplotlib.ticker

if (sys.platform.startswith("linux") and not os.environ.get("DISPLAY")
        and not os.environ.get("WAYLAND_DISPLAY")
        and not os.environ.get("MPLBACKEND")
        and "ipykernel" not in sys.modules):
    matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import control as ct  # noqa: E402

from masndo.errors import SettingsTypeError, UnknownNameError  # noqa: E402

__all__ = ["plot_sample_study", "plot_eigenvalues", "plot_attenuation",
           "plot_outputs", "plot_tracking_errors", "plot_consensus_errors",
           "plot_inputs", "plot_disturbances", "plot_ndo_comparison",
           "plot_result", "plot_comparison", "plot_delay_margins",
           "plot_trigger_savings", "save_figure", "FIGURES", "DPI"]

#: Resolution of the PNGs written by `plot_result` and `save_figure`.
DPI = 150

#: File names of the standard figures, by paper figure number.
FIGURES = {
    2: "fig2_outputs.png",
    3: "fig3_tracking_errors.png",
    4: "fig4_consensus_errors.png",
    5: "fig5_inputs.png",
    6: "fig6_disturbance_estimates.png",
    7: "fig7_ndo_comparison_{agent}.png",
}

_AGENT_Y = re.compile(r"^(?P<agent>[A-Za-z][A-Za-z0-9]*)_y\[0\]$")


# -- public functions ---------------------------------------------------------

def plot_outputs(result, agents=None, title=None):
    """Paper Fig. 2: each agent's output against the leader's, per component.

    Parameters
    ----------
    result : SimulationResult
        The run.
    agents : sequence of str, optional
        Agents to draw (all by default).
    title : str, optional
        Figure title; a description of the run by default.

    Returns
    -------
    control.ControlPlot
        One row of m Axes (one per output component); in each, one line per
        agent (label ``A1``, ...) and the leader (label ``leader y_r``).
    """
    agents = _agents(result, agents)
    t = result.time
    yr = _leader(result)
    m = yr.shape[0]
    fig, axes = _figure(1, m, (5.2 * m, 4.2))
    lines = _empty(axes)
    for l in range(m):
        ax = axes[0, l]
        for a in agents:
            lines[0, l] += ax.plot(t, result.agent_signal(a, "y")[l],
                                   label=a, lw=1.3)
        lines[0, l] += ax.plot(t, yr[l], "k--", lw=1.6, label="leader $y_r$")
        ax.set_title(f"output component {l + 1}")
        ax.set_xlabel("t (s)")
        ax.set_ylabel(rf"$y_{{i,{l + 1}}}$,  $y_{{r,{l + 1}}}$")
        ax.grid(True, alpha=0.3)
    legends = _legends(axes[0, :1])
    fig.suptitle(title or f"Fig. 2 - outputs vs leader ({_describe(result)})")
    return ct.ControlPlot(lines, axes, fig, legends)


def plot_tracking_errors(result, agents=None, band=0.01, title=None):
    """Paper Fig. 3: tracking errors ``e_i = y_i - y_r``.

    Parameters
    ----------
    result : SimulationResult
    agents : sequence of str, optional
    band : float
        Half-width of the band drawn in the lower row (the paper's +-1 %).
    title : str, optional

    Returns
    -------
    control.ControlPlot
        Two rows of m Axes: the whole run, and ``t >= t_after`` with the band
        ``+-band``; one line per agent (label ``A1``, ...).
    """
    return _error_figure(result, "e", agents, band,
                         r"$e_{{i,{l}}} = y_{{i,{l}}} - y_{{r,{l}}}$",
                         title or f"Fig. 3 - tracking errors "
                                  f"({_describe(result)})",
                         band_label=f"$\\pm${100 * band:g} % band")


def plot_consensus_errors(result, agents=None, band=0.01, title=None):
    """Paper Fig. 4: consensus errors ``z_i^1`` (Eq. 2).

    Parameters and return value as for `plot_tracking_errors`.
    """
    return _error_figure(result, "z1", agents, band,
                         r"$z^1_{{i,{l}}}$",
                         title or f"Fig. 4 - consensus errors "
                                  f"({_describe(result)})",
                         band_label=f"$\\pm${100 * band:g} % band")


def plot_inputs(result, agents=None, band=2.0, title=None):
    """Paper Fig. 5: control inputs ``u_i``.

    Parameters
    ----------
    result : SimulationResult
    agents : sequence of str, optional
    band : float
        The bound drawn in the lower row (the paper's +-2).
    title : str, optional

    Returns
    -------
    control.ControlPlot
        Two rows of s Axes (one column per input): the whole run, and
        ``t >= t_after`` with ``+-band``.
    """
    return _error_figure(result, "u", agents, band, r"$u_{{i,{l}}}$",
                         title or f"Fig. 5 - control inputs "
                                  f"({_describe(result)})",
                         band_label=f"$\\pm${band:g}", what="input")


def plot_disturbances(result, agents=None, title=None):
    """Paper Fig. 6: NDO estimates ``Dhat_i^q`` against the compound
    disturbances ``D_i^q``.

    Parameters
    ----------
    result : SimulationResult
    agents : sequence of str, optional
    title : str, optional

    Returns
    -------
    control.ControlPlot
        One row per agent and one column per (level q, component l); in
        each Axes two lines, labelled ``D`` and ``Dhat``.
    """
    agents = _agents(result, agents)
    t = result.time
    cols = []
    for a in agents:
        for q in range(1, _order(result, a) + 1):
            for l in range(result.agent_signal(a, f"D{q}").shape[0]):
                if (q, l) not in cols:
                    cols.append((q, l))
    fig, axes = _figure(len(agents), len(cols),
                        (3.4 * len(cols), 2.4 * len(agents) + 0.8))
    lines = _empty(axes)
    for r, a in enumerate(agents):
        n = _order(result, a)
        for c, (q, l) in enumerate(cols):
            ax = axes[r, c]
            if q > n:
                ax.set_visible(False)
                continue
            D = result.agent_signal(a, f"D{q}")[l]
            Dh = result.agent_signal(a, f"Dhat{q}")[l]
            lines[r, c] += ax.plot(t, D, "k-", lw=1.5,
                                   label=rf"$D^{q}_{{{l + 1}}}$")
            lines[r, c] += ax.plot(t, Dh, "C3--", lw=1.4,
                                   label=rf"$\hat D^{q}_{{{l + 1}}}$")
            ax.set_title(f"{a}: level {q}, component {l + 1}", fontsize=9)
            ax.grid(True, alpha=0.3)
            if r == len(agents) - 1:
                ax.set_xlabel("t (s)")
            if c == 0:
                ax.set_ylabel("disturbance")
            ax.legend(fontsize=7, loc="best")
    fig.suptitle(title or f"Fig. 6 - NDO estimates vs compound disturbances"
                          f" ({_describe(result)})")
    legends = np.array([[ax.get_legend() for ax in row] for row in axes],
                       dtype=object)
    return ct.ControlPlot(lines, axes, fig, legends)


def plot_ndo_comparison(with_ndo, without_ndo, agent="A1", title=None):
    """Paper Fig. 7: one agent's tracking and consensus errors with and
    without the NDO.

    Parameters
    ----------
    with_ndo, without_ndo : SimulationResult
        The same scenario run with and without the observer.
    agent : str
        The agent to compare (``A1`` as in the paper).
    title : str, optional

    Returns
    -------
    control.ControlPlot
        Four rows of m Axes: ``e`` over the run, ``e`` for t >= t_after,
        ``z^1`` over the run, ``z^1`` for t >= t_after; in each, two lines
        labelled ``with NDO`` and ``without NDO``.  The titles of the
        t >= t_after rows give the peak |.| over t >= t_after of each and
        their ratio (on a second line, so that they fit the figure).
    """
    _agents(with_ndo, [agent])
    _agents(without_ndo, [agent])
    t_after = with_ndo.t_after
    m = with_ndo.agent_signal(agent, "e").shape[0]
    fig, axes = _figure(4, m, (5.6 * m, 11.0))
    lines = _empty(axes)
    for k, (base, sym) in enumerate((("e", "e"), ("z1", "z^1"))):
        for l in range(m):
            for half, r in ((False, 2 * k), (True, 2 * k + 1)):
                ax = axes[r, l]
                peaks = []
                for res, lab, style in ((with_ndo, "with NDO", "C0-"),
                                        (without_ndo, "without NDO", "C3--")):
                    t = res.time
                    x = res.agent_signal(agent, base)[l]
                    sel = t >= t_after if half else slice(None)
                    lines[r, l] += ax.plot(t[sel], x[sel], style, lw=1.3,
                                           label=lab)
                    peaks.append(float(np.abs(x[t >= t_after]).max()))
                ax.grid(True, alpha=0.3)
                ax.set_ylabel(rf"${sym}_{{{l + 1}}}$ of {agent}")
                if half:
                    ratio = peaks[1] / peaks[0] if peaks[0] > 0 else np.inf
                    # two lines: one is wider than a column's Axes
                    ax.set_title(
                        f"{agent} ${sym}$ comp. {l + 1}, t >= {t_after:g} s\n"
                        f"peak |.| with {peaks[0]:.2e}, without "
                        f"{peaks[1]:.2e} (ratio {ratio:.2f})", fontsize=9)
                else:
                    ax.set_title(f"{agent} ${sym}$ component {l + 1}, whole "
                                 f"run", fontsize=9)
                if r == 3:
                    ax.set_xlabel("t (s)")
    legends = _legends(axes[0, :1])
    fig.suptitle(title or f"Fig. 7 - {agent}: errors with vs without NDO "
                          f"({_describe(with_ndo, ndo=False)})")
    return ct.ControlPlot(lines, axes, fig, legends)


def save_figure(handle, path, dpi=DPI, close=True):
    """Write a figure to ``path`` (PNG by extension) and close it.

    Parameters
    ----------
    handle : control.ControlPlot or matplotlib.figure.Figure
    path : str or path-like
    dpi : int
    close : bool
        Close the figure afterwards (figures are otherwise kept by pyplot).
    """
    fig = getattr(handle, "figure", handle)
    fig.savefig(os.fspath(path), dpi=dpi)
    if close:
        plt.close(fig)
    return os.fspath(path)


def plot_result(result, out_dir, prefix="", dpi=DPI, done=None):
    """Write the standard figures of one run (paper Figs. 2-6) as PNGs.

    Parameters
    ----------
    result : SimulationResult
    out_dir : str or path-like
        Directory to write into (created if needed).
    prefix : str
        Prepended to each file name (``paper_`` gives
        ``paper_fig2_outputs.png``).
    dpi : int
    done : callable, optional
        Called with each file's path once it is written (for progress).

    Returns
    -------
    list of str
        The paths written.
    """
    out_dir = os.fspath(out_dir)
    os.makedirs(out_dir, exist_ok=True)
    paths = []
    for num, fn in ((2, plot_outputs), (3, plot_tracking_errors),
                    (4, plot_consensus_errors), (5, plot_inputs),
                    (6, plot_disturbances)):
        path = os.path.join(out_dir, prefix + FIGURES[num])
        paths.append(save_figure(fn(result), path, dpi=dpi))
        if done is not None:
            done(path)
    return paths


def plot_sample_study(study, title=None):
    """Tracking and consensus errors against the sample step h (log-log).

    One line per metric (``tracking_error_max_after``,
    ``consensus_error_max_after``) over the steps where the loop ran; the
    continuous reference as a dashed line of the same colour; the 1 %
    band dotted; steps where the loop blew up marked with a red x at the
    top and their time; the region from the first step that does not track
    shaded.

    Parameters
    ----------
    study : dict
        As returned by `masndo.studies.sample_study.sample_study`.
    title : str, optional
    """
    rows, ref, verdict = study["rows"], study["reference"], study["verdict"]
    fig, axes = _figure(1, 1, (9.5, 4.6))
    ax = axes[0, 0]
    lines = _empty(axes)
    keys = (("tracking_error_max_after", "tracking error max|e|", "C0", "o"),
            ("consensus_error_max_after", "consensus error max|z1|", "C1",
             "s"))
    ran = [r for r in rows if r.get("tracking_error_max_after") is not None]
    values = [r[k] for r in ran for k, *_ in keys] + \
        [ref[k] for k, *_ in keys if ref and ref.get(k) is not None]
    top = max(values + [verdict["band"]]) * 3.0
    for key, label, color, marker in keys:
        hs = [r["h"] for r in ran]
        lines[0, 0] += ax.loglog(hs, [r[key] for r in ran], marker=marker,
                                 color=color, lw=1.5, label=label)
        if ref and ref.get(key) is not None:
            lines[0, 0].append(ax.axhline(ref[key], color=color, ls="--",
                                          lw=1.0, label=f"{label}, "
                                          f"continuous loop"))
    lines[0, 0].append(ax.axhline(verdict["band"], color="k", ls=":", lw=1.2,
                                  label=f"{verdict['band']:.0%} band"))
    bad = [r for r in rows if r["status"] in ("unstable", "refused")]
    if bad:
        lines[0, 0] += ax.plot([r["h"] for r in bad], [top] * len(bad),
                               "x", color="r", ms=9, mew=2,
                               label="unstable / refused")
        for r in bad:
            note = r["status"] if r.get("blew_up_at_s") is None else \
                f"blew up at {r['blew_up_at_s']:.3g} s"
            ax.annotate(note, (r["h"], top), textcoords="offset points",
                        xytext=(0, -14), ha="center", fontsize=7, color="r")
    hs_all = [r["h"] for r in rows]
    if verdict["fails_from_h"] is not None:
        lo = verdict["tracks_up_to_h"] or verdict["fails_from_h"]
        split = math.sqrt(lo * verdict["fails_from_h"]) \
            if verdict["tracks_up_to_h"] else verdict["fails_from_h"] / 1.2
        ax.axvspan(split, max(hs_all) * 1.5, color="r", alpha=0.08,
                   label="does not track within the band")
    ax.set_xlim(min(hs_all) / 1.5, max(hs_all) * 1.5)
    ax.set_ylim(top=top * 1.6)
    ax.set_xticks(hs_all, [f"{h:g}" for h in hs_all])
    ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
    ax.set_xlabel("sample step h (s)")
    ax.set_ylabel(f"max over t >= {study['t_after']:g} s")
    ax.grid(True, which="both", alpha=0.3)
    legends = np.array([ax.legend(fontsize=7, loc="center left",
                                  bbox_to_anchor=(1.02, 0.5))], dtype=object)
    ax.set_title(title or f"scenario {study['scenario']!r}: "
                          f"{verdict['text']}", fontsize=9)
    return ct.ControlPlot(lines, axes, fig, legends)


def plot_eigenvalues(lin, title=None):
    """Frozen-time eigenvalues of A(t_k) along a trajectory: the real parts
    of all eigenvalues against t (top, symmetric-log scale) and the
    largest real part (bottom).

    Parameters
    ----------
    lin : masndo.analysis.linearize.Linearization
    """
    ev = lin.eigenvalues()
    t = lin.times
    fig, axes = _figure(2, 1, (8.0, 6.4))
    lines = _empty(axes)
    ax = axes[0, 0]
    lines[0, 0] += ax.plot(np.repeat(t, ev.shape[1]), ev.real.ravel(), ".",
                           ms=2, color="C0", label="Re(lambda_i(A(t)))")
    ax.set_yscale("symlog", linthresh=1.0)
    ax.set_ylabel("Re(lambda)")
    ax.set_title("frozen-time eigenvalues of the closed loop")
    ax.grid(True, alpha=0.3)
    ax = axes[1, 0]
    lines[1, 0] += ax.plot(t, ev.real[:, 0], color="C3", lw=1.5,
                           label="max Re(lambda)")
    lines[1, 0].append(ax.axhline(0.0, color="k", lw=0.8, ls=":"))
    ax.set_xlabel("t (s)")
    ax.set_ylabel("max Re(lambda)")
    ax.grid(True, alpha=0.3)
    legends = _legends(axes[:, 0])
    fig.suptitle(title or f"{lin.system.name}: {len(t)} linearisations, "
                          f"{ev.shape[1]} states")
    return ct.ControlPlot(lines, axes, fig, legends)


def plot_attenuation(att, title=None):
    """The largest singular value from one agent's disturbances to all
    agents' tracking errors, with and without the NDO (top), and their
    ratio, the attenuation the NDO buys (bottom).

    Parameters
    ----------
    att : masndo.analysis.trajectory.DisturbanceAttenuation
    """
    fig, axes = _figure(2, 1, (8.0, 6.4))
    lines = _empty(axes)
    ax = axes[0, 0]
    lines[0, 0] += ax.loglog(att.omega, att.sigma_no_ndo, color="C1",
                             label="without NDO")
    lines[0, 0] += ax.loglog(att.omega, att.sigma_ndo, color="C0",
                             label="with NDO")
    ax.set_ylabel("max singular value")
    ax.set_title(f"{att.agent}'s disturbances -> every agent's e, frozen at "
                 f"t = {att.time:g} s")
    ax.grid(True, which="both", alpha=0.3)
    ax = axes[1, 0]
    lines[1, 0] += ax.semilogx(att.omega, att.attenuation, color="C2",
                               label="without / with NDO")
    lines[1, 0].append(ax.axhline(1.0, color="k", lw=0.8, ls=":"))
    ax.set_xlabel("frequency (rad/s)")
    ax.set_ylabel("attenuation")
    ax.grid(True, which="both", alpha=0.3)
    legends = _legends(axes[:, 0])
    fig.suptitle(title or "disturbance attenuation of the NDO")
    return ct.ControlPlot(lines, axes, fig, legends)


# -- helpers ------------------------------------------------------------------

def _error_figure(result, base, agents, band, ylabel, title, band_label,
                  what="component"):
    agents = _agents(result, agents)
    t = result.time
    t_after = result.t_after
    ncomp = max(result.agent_signal(a, base).shape[0] for a in agents)
    fig, axes = _figure(2, ncomp, (5.2 * ncomp, 7.4))
    lines = _empty(axes)
    after = t >= t_after
    for l in range(ncomp):
        for r in range(2):
            ax = axes[r, l]
            sel = after if r == 1 else slice(None)
            for a in agents:
                x = result.agent_signal(a, base)
                if l < x.shape[0]:
                    lines[r, l] += ax.plot(t[sel], x[l][sel], lw=1.2, label=a)
            if r == 1:
                ax.axhline(band, color="k", ls=":", lw=1.2, label=band_label)
                ax.axhline(-band, color="k", ls=":", lw=1.2)
                ax.set_title(f"{what} {l + 1}, t >= {t_after:g} s")
                ax.set_xlabel("t (s)")
            else:
                ax.set_title(f"{what} {l + 1}, whole run")
            ax.set_ylabel(ylabel.format(l=l + 1))
            ax.grid(True, alpha=0.3)
    legends = _legends(axes[:, :1].ravel())
    fig.suptitle(title)
    return ct.ControlPlot(lines, axes, fig, legends)


def _figure(nrows, ncols, figsize):
    fig = plt.figure(figsize=figsize, layout="constrained")
    axes = fig.subplots(nrows, ncols, squeeze=False)
    return fig, axes


def _empty(axes):
    lines = np.empty(axes.shape, dtype=object)
    for idx in np.ndindex(axes.shape):
        lines[idx] = []
    return lines


def _legends(axes):
    legs = [ax.legend(fontsize=8, loc="best") for ax in axes]
    return np.array(legs, dtype=object)


def _agent_names(result):
    return [m["agent"] for m in map(_AGENT_Y.match, result.labels) if m]


def _agents(result, agents):
    names = _agent_names(result)
    if not names:
        raise SettingsTypeError(
            f"`result`: a {type(result).__name__} with no agent outputs (no "
            f"label like 'A1_y[0]' among {list(result.labels)[:3]}); pass "
            f"the SimulationResult of a closed-loop run")
    if agents is None:
        return names
    agents = [agents] if isinstance(agents, str) else list(agents)
    unknown = [a for a in agents if a not in names]
    if unknown:
        raise UnknownNameError(f"`agents`: {unknown} are not agents of this "
                               f"run; its agents are {names}")
    return agents


def _order(result, agent):
    n = 0
    while f"{agent}_x{n + 1}[0]" in result.labels:
        n += 1
    return n


def _leader(result):
    m = 0
    while f"yr[{m}]" in result.labels:
        m += 1
    return np.array([result.signal(f"yr[{k}]") for k in range(m)])


def _describe(result, ndo=True):
    net = getattr(getattr(result, "loop", None), "network", None)
    protocol = getattr(net, "protocol", getattr(result, "protocol", None))
    use_ndo = getattr(net, "use_ndo", getattr(result, "use_ndo", None))
    parts = []
    if protocol is not None:
        parts.append(f"protocol '{protocol}'")
    if ndo and use_ndo is not None:
        parts.append("with NDO" if use_ndo else "without NDO")
    return ", ".join(parts) if parts else "closed-loop run"


# -- sweeps (masndo.studies.sweeps.report computes the numbers) ---------------

def _panel_grid(n, width, height):
    """A figure of `n` panels, at most three a row; the unused Axes of the
    last row hidden.  Returns ``(figure, [Axes] * n)``."""
    ncols = min(3, max(n, 1))
    nrows = -(-max(n, 1) // ncols)
    fig, axes = _figure(nrows, ncols, (width * ncols, height * nrows))
    flat = list(axes.ravel())
    for ax in flat[n:]:
        ax.set_visible(False)
    return fig, flat[:max(n, 1)]


def _panel_title(ax, text, facet):
    ax.set_title(f"{facet}\n{text}" if facet else text, fontsize=9)


def plot_sweep_versus(panels, parameter, metric):
    """A metric against one swept parameter, one panel per facet.

    Parameters
    ----------
    panels : list of (str, list, dict)
        Per facet (a combination of the categorical parameters' values):
        its label (empty for none), the parameter's values and `stats`,
        which has, per value, the ``median``, the ``p10``/``p90`` band and
        the ``min``/``max`` range over everything else that varies, and
        the ``failed`` share, marked in red.
    parameter, metric : str

    Returns
    -------
    matplotlib.figure.Figure
        Its visible Axes are the panels, in order; in each, the line
        labelled ``median`` carries the medians.
    """
    fig, axes = _panel_grid(len(panels), 6.0, 4.2)
    for ax, (facet, values, stats) in zip(axes, panels):
        _versus_panel(ax, values, stats, parameter, metric)
        _panel_title(ax, f"{metric} against {parameter}", facet)
    return fig


def _versus_panel(ax, values, stats, parameter, metric):
    numeric = all(isinstance(v, float) for v in values)
    xs = np.array(values, float) if numeric else np.arange(len(values))
    ax.fill_between(xs, stats["min"], stats["max"], color="C0", alpha=0.12,
                    label="range")
    ax.fill_between(xs, stats["p10"], stats["p90"], color="C0", alpha=0.3,
                    label="10-90 %")
    ax.plot(xs, stats["median"], "o-", color="C0", label="median")
    top = np.nanmax(stats["max"]) if np.any(np.isfinite(stats["max"])) \
        else 1.0
    failed = np.asarray(stats["failed"])
    if np.any(failed > 0):
        ax.plot(xs[failed > 0], [top] * int(np.sum(failed > 0)), "rx", ms=9,
                label="failed runs at this value")
        for x, f in zip(xs, failed):
            if f > 0:
                ax.annotate(f"{100 * f:.0f} % failed", (x, top), color="r",
                            textcoords="offset points", xytext=(4, 4),
                            fontsize=8)
    lo = np.asarray(stats["min"], float)
    hi = np.asarray(stats["max"], float)
    ok = np.isfinite(lo) & np.isfinite(hi)
    if ok.any() and lo[ok].min() > 0 and hi[ok].max() > 100 * lo[ok].min():
        ax.set_yscale("log")
    if not numeric:
        ax.set_xticks(xs, [str(v) for v in values])
    ax.set_xlabel(parameter)
    ax.set_ylabel(metric)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)


def plot_sweep_map(panels, xname, yname, metric):
    """Heat maps of the median `metric`, one panel per facet.

    Parameters
    ----------
    panels : list of (str, ndarray, ndarray, list, list)
        Per facet: its label, ``M`` (``M[j, i]`` the median at
        ``xvalues[i]``, ``yvalues[j]``), the counts of failed runs in the
        same layout (those cells are hatched red with their count),
        ``xvalues`` and ``yvalues``.  One colour scale for all panels.
    xname, yname, metric : str
    """
    from matplotlib.colors import LogNorm, Normalize
    fig, axes = _panel_grid(len(panels), 6.0, 4.6)
    finite = np.concatenate([M[np.isfinite(M)] for _, M, *_ in panels])
    norm = None
    if finite.size:
        lo, hi = finite.min(), finite.max()
        norm = LogNorm(vmin=lo, vmax=hi) if lo > 0 and hi > 10 * lo else \
            Normalize(vmin=lo, vmax=hi)
    for ax, (facet, M, failed, xvalues, yvalues) in zip(axes, panels):
        im = ax.imshow(np.ma.masked_invalid(M), origin="lower",
                       aspect="auto", cmap="viridis", norm=norm)
        for j in range(M.shape[0]):
            for i in range(M.shape[1]):
                if failed[j, i]:
                    ax.add_patch(plt.Rectangle((i - 0.5, j - 0.5), 1, 1,
                                               fill=False, hatch="xx",
                                               edgecolor="red", lw=0))
                    ax.text(i, j, f"{failed[j, i]} failed", ha="center",
                            va="center", color="red", fontsize=7)
        ax.set_xticks(range(len(xvalues)), [f"{v:.3g}" for v in xvalues])
        ax.set_yticks(range(len(yvalues)), [f"{v:.3g}" for v in yvalues])
        ax.set_xlabel(xname)
        ax.set_ylabel(yname)
        _panel_title(ax, f"{metric} (red: failed runs)", facet)
    fig.colorbar(im, ax=axes, label=f"median {metric}")
    return fig


def plot_sweep_histogram(panels, metric):
    """The distribution of `metric` over a sweep's runs (a Monte Carlo
    study with nothing on a grid): histogram and empirical CDF, a pair of
    panels per facet.

    Parameters
    ----------
    panels : list of (str, array, int)
        Per facet: its label, the finished runs' values and the number of
        failed runs (not shown).
    metric : str
    """
    n = len(panels)
    fig, axes = _figure(n, 2, (9.0, 3.6 * n))
    for (a1, a2), (facet, values, failed) in zip(axes, panels):
        v = np.sort(np.asarray(values, float))
        a1.hist(v, bins=max(5, min(40, v.size // 3)), color="C0", alpha=0.7)
        a1.set_xlabel(metric)
        a1.set_ylabel("runs")
        a2.step(v, np.arange(1, v.size + 1) / max(v.size, 1), where="post")
        a2.set_xlabel(metric)
        a2.set_ylabel("share of runs <= value")
        a2.grid(alpha=0.3)
        _panel_title(a1, f"{metric} over {v.size} runs"
                     + (f" ({failed} failed, not shown)" if failed else ""),
                     facet)
    return fig


# -- the comparison study (masndo.studies.compare) ---------------------------

def plot_comparison(study):
    """A comparison study's curves: max_i |e_i(t)| (log) and max_i |u_i(t)|
    of every variant that ran, the tracking band dotted.

    Parameters
    ----------
    study : dict
        What `masndo.studies.compare.compare` returns (rows with their
        ``curves``).

    Returns
    -------
    matplotlib.figure.Figure
        Axes: the errors, the inputs; one line per variant, labelled with
        the variant, in its protocol's line style.
    """
    fig, (ax_e, ax_u) = plt.subplots(2, 1, figsize=(11.5, 7.0), sharex=True)
    # one line style per protocol, one colour per communication and bound
    styles = {}
    colours = {}
    cmap = plt.get_cmap("tab20" if len(study["rows"]) > 20 else "tab10")
    for r in study["rows"]:
        c = r.get("curves")
        if not c:
            continue
        style = styles.setdefault(r["protocol"],
                                  ("-", "--", ":", "-.")[len(styles) % 4])
        which = (r["delay"], r["loss"], r["trigger"], r["u_max"])
        colour = colours.setdefault(which, cmap(len(colours) % cmap.N))
        ax_e.semilogy(c["t"], np.maximum(c["e"], 1e-12), lw=1.0, ls=style,
                      color=colour, label=r["variant"])
        ax_u.semilogy(c["t"], np.maximum(c["u"], 1e-12), lw=0.8, ls=style,
                      color=colour)
    bounds = [r["tracking_bound"] for r in study["rows"]
              if r.get("tracking_bound") is not None]
    if bounds:
        ax_e.axhline(max(bounds), color="k", ls=":", lw=1.2,
                     label=f"{study['band']:.0%} of max |y_r|")
    ax_e.axvline(study["t_after"], color="0.6", ls="--", lw=0.8)
    ax_e.set_ylabel("max_i |e_i(t)|")
    ax_u.set_ylabel("max_i |u_i(t)|")
    ax_u.set_xlabel("t (s)")
    for ax in (ax_e, ax_u):
        ax.grid(True, which="both", alpha=0.3)
    ax_e.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    ax_e.set_title(f"scenario {study['scenario']!r}, {study['loop']}",
                   fontsize=9)
    fig.tight_layout()
    return fig


def plot_delay_margins(study):
    """A comparison study's delay margins: the tracking error against the
    delay d (samples) per protocol, the band dotted, each margin marked.

    Parameters
    ----------
    study : dict
        What `masndo.studies.compare.compare` returns with
        ``delay_margin=True``.

    Returns
    -------
    matplotlib.figure.Figure
    """
    fig, ax = plt.subplots(figsize=(9.5, 4.6))
    top = 1.0
    for m in study["delay_margins"]:
        ran = [r for r in m["rows"] if r["tracking_error_max_after"]
               is not None]
        top = max([top] + [r["tracking_error_max_after"] for r in ran])
    for m in study["delay_margins"]:
        ran = sorted((r for r in m["rows"]
                      if r["tracking_error_max_after"] is not None),
                     key=lambda r: r["delay"])
        line, = ax.semilogy([r["delay"] for r in ran],
                            [r["tracking_error_max_after"] for r in ran],
                            "o-", lw=1.2, label=m["protocol"])
        bad = [r["delay"] for r in m["rows"] if r["status"] == "unstable"]
        if bad:
            ax.plot(bad, [top * 2] * len(bad), "x", color=line.get_color(),
                    ms=9, mew=2, label=f"{m['protocol']}: unstable")
        if m["margin"] is not None:
            ax.axvline(m["margin"], color=line.get_color(), ls="--", lw=1.0,
                       label=f"{m['protocol']}: margin d = {m['margin']}"
                             f"{' or more' if m['bounded'] else ''}")
    bounds = [r["tracking_bound"] for m in study["delay_margins"]
              for r in m["rows"] if r.get("tracking_bound") is not None]
    if bounds:
        ax.axhline(max(bounds), color="k", ls=":", lw=1.2,
                   label=f"{study['band']:.0%} of max |y_r|")
    ax.xaxis.set_major_locator(matplotlib.ticker.MaxNLocator(integer=True))
    ax.set_xlabel(f"delay d (samples of h = {study['step']:g} s)")
    ax.set_ylabel(f"max |e| over t >= {study['t_after']:g} s")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    ax.set_title(f"delay margins on scenario {study['scenario']!r}",
                 fontsize=9)
    fig.tight_layout()
    return fig


def plot_trigger_savings(study):
    """A comparison study's trigger savings: per protocol, against the
    trigger threshold (log), the tracking error (left) and the fraction of
    messages sent (right).

    Parameters
    ----------
    study : dict
        What `masndo.studies.compare.compare` returns with
        ``trigger_savings=True``.

    Returns
    -------
    matplotlib.figure.Figure
    """
    fig, (ax_e, ax_m) = plt.subplots(1, 2, figsize=(10.5, 4.4))
    for s in study["trigger_savings"]:
        ran = sorted((r for r in s["rows"]
                      if r["tracking_error_max_after"] is not None),
                     key=lambda r: r["trigger"])
        line, = ax_e.loglog([r["trigger"] for r in ran],
                            [r["tracking_error_max_after"] for r in ran],
                            "o-", lw=1.0, label=s["protocol"])
        sent = [r for r in ran if r.get("messages_possible")]
        ax_m.semilogx([r["trigger"] for r in sent],
                      [r["messages_sent"] / r["messages_possible"]
                       for r in sent], "o-", lw=1.0, color=line.get_color(),
                      label=s["protocol"])
        if s["threshold"] is not None:
            for ax in (ax_e, ax_m):
                ax.axvline(s["threshold"], color=line.get_color(), ls="--",
                           lw=1.0)
    bounds = [r["tracking_bound"] for s in study["trigger_savings"]
              for r in s["rows"] if r.get("tracking_bound") is not None]
    if bounds:
        ax_e.axhline(max(bounds), color="k", ls=":", lw=1.2,
                     label=f"{study['band']:.0%} of max |y_r|")
    ax_e.set_xlabel("trigger threshold")
    ax_e.set_ylabel(f"max |e| over t >= {study['t_after']:g} s")
    ax_m.set_xlabel("trigger threshold")
    ax_m.set_ylabel("messages sent / possible")
    ax_m.set_ylim(0, 1.05)
    for ax in (ax_e, ax_m):
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle(f"event-triggered messages on scenario "
                 f"{study['scenario']!r} (dashed: the largest threshold "
                 f"that tracks)", fontsize=9)
    fig.tight_layout()
    return fig
