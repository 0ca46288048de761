"""The figures of `masndo.io.plot`, inspected through their lines, axes and
labels (not merely saved): each line must carry the data of the signal it
claims to show."""

import ast
import copy
import os
import pathlib

import numpy as np
import pytest

import masndo
from masndo.io import plot

matplotlib = pytest.importorskip("matplotlib")
import matplotlib.pyplot as plt  # noqa: E402

ROOT = pathlib.Path(__file__).resolve().parents[1]
AGENTS = ["A1", "A2", "A3", "A4"]


def _short(use_ndo):
    sc = masndo.load_scenario("paper")
    data = copy.deepcopy(sc.source)
    data["simulation"].update(horizon=1.0, t_after=0.5)
    data["ndo"] = use_ndo
    return masndo.parse_scenario(data, origin="short")


@pytest.fixture(scope="module")
def runs():
    out = {}
    for use_ndo in (True, False):
        sc = _short(use_ndo)
        out[use_ndo] = masndo.simulate(sc.network, **sc.simulation)
    return out


@pytest.fixture(scope="module")
def run(runs):
    return runs[True]


@pytest.fixture(autouse=True)
def _close_figures():
    before = set(plt.get_fignums())
    yield
    for num in set(plt.get_fignums()) - before:
        plt.close(num)


def _labels(ax):
    return [ln.get_label() for ln in ax.get_lines()]


def _legend_texts(ax):
    leg = ax.get_legend()
    return [t.get_text() for t in leg.get_texts()] if leg else []


@pytest.mark.skipif(bool(os.environ.get("DISPLAY") or
                         os.environ.get("WAYLAND_DISPLAY") or
                         os.environ.get("MPLBACKEND")),
                    reason="a display (or MPLBACKEND) is set")
def test_backend_is_non_interactive_without_display():
    assert matplotlib.get_backend().lower() == "agg"


def test_fig2_outputs_vs_leader(run):
    h = plot.plot_outputs(run)
    assert h.axes.shape == (1, 2)
    assert "Fig. 2" in h.figure.get_suptitle()
    assert "corrected" in h.figure.get_suptitle()
    for l in range(2):
        ax = h.axes[0, l]
        assert _labels(ax) == AGENTS + ["leader $y_r$"]
        assert len(h.lines[0, l]) == 5
        for a, line in zip(AGENTS, h.lines[0, l]):
            np.testing.assert_array_equal(line.get_xdata(), run.time)
            np.testing.assert_array_equal(line.get_ydata(),
                                          run.agent_signal(a, "y")[l])
        np.testing.assert_array_equal(h.lines[0, l][-1].get_ydata(),
                                      run.signal(f"yr[{l}]"))
        assert ax.get_xlabel() == "t (s)"
        assert ax.get_ylabel() and ax.get_title()
    assert _legend_texts(h.axes[0, 0]) == AGENTS + ["leader $y_r$"]


@pytest.mark.parametrize("fn, base, band", [
    (plot.plot_tracking_errors, "e", 0.01),
    (plot.plot_consensus_errors, "z1", 0.01),
    (plot.plot_inputs, "u", 2.0),
])
def test_fig3_4_5_whole_run_and_after_t_after(run, fn, base, band):
    h = fn(run)
    assert h.axes.shape == (2, 2)
    after = run.time >= run.t_after
    for l in range(2):
        top, bottom = h.axes[0, l], h.axes[1, l]
        for a, line in zip(AGENTS, h.lines[0, l]):
            assert line.get_label() == a
            np.testing.assert_array_equal(line.get_ydata(),
                                          run.agent_signal(a, base)[l])
        for a, line in zip(AGENTS, h.lines[1, l]):
            np.testing.assert_array_equal(line.get_xdata(),
                                          run.time[after])
            np.testing.assert_array_equal(line.get_ydata(),
                                          run.agent_signal(a, base)[l][after])
        # the band, drawn only in the lower row
        levels = sorted(ln.get_ydata()[0] for ln in bottom.get_lines()
                        if ln not in h.lines[1, l])
        assert levels == [-band, band]
        assert len(top.get_lines()) == 4
        assert bottom.get_xlabel() == "t (s)"
        assert top.get_ylabel() and bottom.get_ylabel()
        assert f"t >= {run.t_after:g} s" in bottom.get_title()
    assert set(AGENTS) <= set(_legend_texts(h.axes[1, 0]))


def test_fig6_estimates_against_disturbances(run):
    h = plot.plot_disturbances(run)
    assert h.axes.shape == (4, 4)            # agents x (2 levels x 2 comps)
    cols = [(1, 0), (1, 1), (2, 0), (2, 1)]
    for r, a in enumerate(AGENTS):
        for c, (q, l) in enumerate(cols):
            D, Dh = h.lines[r, c]
            assert D.get_label() == f"$D^{q}_{{{l + 1}}}$"
            assert Dh.get_label() == rf"$\hat D^{q}_{{{l + 1}}}$"
            np.testing.assert_array_equal(D.get_ydata(),
                                          run.agent_signal(a, f"D{q}")[l])
            np.testing.assert_array_equal(
                Dh.get_ydata(), run.agent_signal(a, f"Dhat{q}")[l])
            assert a in h.axes[r, c].get_title()
    assert all(ax.get_xlabel() == "t (s)" for ax in h.axes[-1])


def test_fig7_with_and_without_ndo(runs):
    w, wo = runs[True], runs[False]
    h = plot.plot_ndo_comparison(w, wo, "A1")
    assert h.axes.shape == (4, 2)
    after = w.time >= w.t_after
    for r, base in enumerate(("e", "e", "z1", "z1")):
        for l in range(2):
            lw, lwo = h.lines[r, l]
            assert (lw.get_label(), lwo.get_label()) == ("with NDO",
                                                         "without NDO")
            sel = after if r % 2 else slice(None)
            np.testing.assert_array_equal(
                lw.get_ydata(), w.agent_signal("A1", base)[l][sel])
            np.testing.assert_array_equal(
                lwo.get_ydata(), wo.agent_signal("A1", base)[l][sel])
            if r % 2:
                pw = np.abs(w.agent_signal("A1", base)[l][after]).max()
                po = np.abs(wo.agent_signal("A1", base)[l][after]).max()
                assert f"ratio {po / pw:.2f}" in h.axes[r, l].get_title()
    assert "A1" in h.figure.get_suptitle()
    assert h.axes[3, 0].get_xlabel() == "t (s)"
    assert _legend_texts(h.axes[0, 0]) == ["with NDO", "without NDO"]


def test_agent_subset_and_unknown_agent(run):
    from masndo.errors import SettingsTypeError, UnknownNameError
    h = plot.plot_tracking_errors(run, agents=["A2"])
    assert [ln.get_label() for ln in h.lines[0, 0]] == ["A2"]
    with pytest.raises(UnknownNameError, match=r"`agents`: \['A9'\] are not "
                       r"agents of this run; its agents are \['A1', 'A2', "
                       r"'A3', 'A4'\]"):
        plot.plot_outputs(run, agents=["A9"])
    with pytest.raises(SettingsTypeError, match=r"`result`: a _NoOutputs "
                       r"with no agent outputs \(no label like 'A1_y\[0\]' "
                       r"among \['yr\[0\]'\]\)"):
        plot.plot_outputs(_NoOutputs())


class _NoOutputs:
    labels = ["yr[0]"]


@pytest.mark.parametrize("make", [
    lambda runs: plot.plot_outputs(runs[True]),
    lambda runs: plot.plot_tracking_errors(runs[True]),
    lambda runs: plot.plot_consensus_errors(runs[True]),
    lambda runs: plot.plot_inputs(runs[True]),
    lambda runs: plot.plot_disturbances(runs[True]),
    lambda runs: plot.plot_ndo_comparison(runs[True], runs[False], "A1"),
], ids=["fig2", "fig3", "fig4", "fig5", "fig6", "fig7"])
def test_titles_fit_inside_the_figure(runs, make):
    """Drawn, every title (of each Axes, and the figure's) lies inside
    the figure: none is cut off at an edge (Fig. 7's long titles were)."""
    h = make(runs)
    fig = h.figure
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    box = fig.bbox
    titles = [ax.title for ax in fig.axes if ax.get_visible()] + \
        [fig._suptitle]
    for t in titles:
        if not t.get_text():
            continue
        ext = t.get_window_extent(renderer)
        assert (ext.x0 >= box.x0 and ext.x1 <= box.x1 and ext.y0 >= box.y0
                and ext.y1 <= box.y1), (t.get_text(), ext, box)


def test_plot_result_writes_legible_pngs(run, tmp_path):
    before = set(plt.get_fignums())
    done = []
    paths = plot.plot_result(run, tmp_path,
                             done=lambda p: done.append((p, os.path.getsize(
                                 p))))                  # called once written
    assert [pathlib.Path(p).name for p in paths] == [
        plot.FIGURES[k] for k in (2, 3, 4, 5, 6)]
    assert [p for p, _ in done] == paths and all(n > 0 for _, n in done)
    for p in paths:
        img = matplotlib.image.imread(p)
        # 150 dpi: every figure is at least ~1000 x 600 pixels
        assert img.shape[0] >= 600 and img.shape[1] >= 1000
        assert img[..., :3].std() > 0.05            # not a blank canvas
    assert set(plt.get_fignums()) == before         # figures were closed


def test_only_plot_imports_matplotlib():
    offenders = []
    for folder in ("masndo", "blocks", "models"):
        for path in (ROOT / folder).rglob("*.py"):
            if path.name == "plot.py" and folder == "masndo":
                continue
            tree = ast.parse(path.read_text())
            for node in ast.walk(tree):
                names = []
                if isinstance(node, ast.Import):
                    names = [a.name for a in node.names]
                elif isinstance(node, ast.ImportFrom) and node.module:
                    names = [node.module]
                if any(n.split(".")[0] == "matplotlib" for n in names):
                    offenders.append(str(path.relative_to(ROOT)))
    assert offenders == []
