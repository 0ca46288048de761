"""The comparison study (`masndo.studies.compare`, ``masndo compare``).

Oracles: every row of the table against the same run made directly through
`masndo.simulate` (the loop built from the `Network` and a
`masndo.Communication`, not through the study's scenario edits); the
searches against monotone synthetic criteria whose answer is known; the
delay margin and the trigger savings found on a real loop against direct
runs on both sides of the answer.
"""

import copy
import csv
import dataclasses
import json
import math

import numpy as np
import pytest

import masndo
from masndo.cli import main
from masndo.errors import SettingsError
from masndo.io.scenario import parse_scenario
from masndo.studies import compare as cmp
from masndo.studies.compare import (
    LOG_RATIO, TRACKING_BAND, Variant, compare, largest_passing,
    largest_passing_log, leader_peak)

H = 0.005            # the sample step of the sampled cases
H_MARGIN = 0.002     # ... of the delay margin (3 samples: a bisection)
REL = 1e-12          # the same computation on both paths


@pytest.fixture(scope="module")
def two(paper_scenario):
    """The paper's agents A1 and A2 (A2 pinned) over 3 s, metrics from
    2 s: a loop small and short enough for many runs."""
    src = copy.deepcopy(paper_scenario.source)
    src["graph"] = {"adjacency": [[0, 1], [1, 0]], "pinning": [0, 1],
                    "names": ["A1", "A2"]}
    src["agents"] = src["agents"][:2]
    src["simulation"].update(horizon=3.0, t_after=2.0)
    return parse_scenario(src, origin="two")


@pytest.fixture
def in_process(monkeypatch):
    """Every job in this process (no Dask cluster)."""
    monkeypatch.setattr(cmp, "PARALLEL_FROM", 10 ** 6)


def _direct(sc, protocol, step=None, delay=0, trigger=None, u_max=None):
    """The run of one variant made directly: the network with the
    protocol (and agents with `u_max`), its loop, `masndo.simulate`."""
    net = sc.with_options(protocol=protocol, step=False).network
    if u_max is not None:
        net = net.with_agents([dataclasses.replace(a, u_max=u_max)
                               for a in net.agents])
    if step is None:
        return masndo.simulate(net, **sc.simulation)
    comm = masndo.Communication(delay=delay, trigger=trigger)
    with net.sampled_loop(step, communication=comm) as loop:
        return masndo.simulate(loop, **sc.simulation)


def _read_csv(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def _close(a, b):
    """`a` (a CSV cell or a number) equals `b` to `REL`; an empty cell
    stands for None (a run that never settles)."""
    if a == "" or a is None or b is None:
        return a in ("", None) and b is None
    return float(a) == pytest.approx(b, rel=REL, abs=1e-15)


# -- the table ------------------------------------------------------------

@pytest.mark.slow
def test_sampled_table_equals_direct_runs(two, tmp_path):
    """4 variants (through the Dask cluster): each row's metrics and
    messages are those of the same run made directly."""
    out = tmp_path / "cmp"
    study = compare(two, ["corrected", "leader_observer"], out,
                    delays=[0, 2], trigger=[0.02], step=H, workers=2,
                    progress=False)
    assert study["timing"]["jobs"] == 4 >= cmp.PARALLEL_FROM
    rows = _read_csv(out / "compare.csv")
    assert [r["variant"] for r in rows] == [r["variant"]
                                            for r in study["rows"]]
    assert len(rows) == 4
    for row in rows:
        trig = float(row["trigger"]) if row["trigger"] else None
        res = _direct(two, row["protocol"], H, int(row["delay"]), trig)
        m = res.metrics
        for k in ("tracking_error_max_after", "consensus_error_max_after",
                  "settling_time_1pct", "u_max_after"):
            assert _close(row[k], m[k]), (row["variant"], k)
        assert int(row["messages_sent"]) == res.messages["sent"]
        assert int(row["messages_possible"]) == res.messages["possible"]
        assert int(row["messages_delivered"]) == res.messages["delivered"]
        bound = TRACKING_BAND * max(np.abs(res.signal(f"yr[{q}]")).max()
                                    for q in range(2))
        assert row["status"] == ("tracks" if m["tracking_error_max_after"]
                                 <= bound else "does not track")
    # the trigger sends fewer messages than every sample
    sent = {r["variant"]: int(r["messages_sent"]) for r in rows}
    possible = int(rows[0]["messages_possible"])
    assert possible == 2 * round(two.simulation["horizon"] / H)
    assert 0 < sent["corrected, trigger 0.02"] < possible
    md = (out / "compare.md").read_text()
    assert f"{sent['corrected, trigger 0.02']} / {possible}" in md


def test_continuous_table_equals_direct_runs(two, tmp_path, in_process):
    out = tmp_path / "cmp"
    study = compare(two, ["corrected", "paper"], out, progress=False)
    rows = _read_csv(out / "compare.csv")
    assert [r["protocol"] for r in rows] == ["corrected", "paper"]
    for row, kept in zip(rows, study["rows"]):
        m = _direct(two, row["protocol"]).metrics
        for k in ("tracking_error_max_after", "consensus_error_max_after",
                  "settling_time_1pct", "u_max_after"):
            assert _close(row[k], m[k]), (row["variant"], k)
            assert _close(kept[k], m[k])
        assert row["messages_sent"] == "continuous"
        assert row["loop"] == "continuous"
    assert [r["status"] for r in rows] == ["tracks", "does not track"]
    data = json.loads((out / "compare.json").read_text())
    assert data["generator"] == cmp.GENERATOR
    assert all("curves" not in r for r in data["rows"])


# -- the searches (synthetic criteria) -------------------------------------

@pytest.mark.parametrize("limit", [1, 7, 16, 64])
def test_integer_search_finds_the_exact_margin(limit):
    for margin in list(range(0, limit + 3)) + [-1]:
        calls = []

        def passes(d):
            calls.append(d)
            return d <= margin

        d, bounded, seen = largest_passing(passes, 0, limit)
        if margin < 0:
            assert (d, bounded) == (None, False) and calls == [0]
            continue
        assert d == min(margin, limit)
        assert bounded == (margin >= limit)
        assert len(calls) == len(set(calls))            # each d once
        assert seen == {c: c <= margin for c in calls}
        if not bounded:                  # the neighbours were evaluated
            assert seen[d] and not seen[d + 1]
        assert len(calls) <= 2 * math.ceil(math.log2(limit + 1)) + 2


def test_integer_search_from_a_start():
    d, bounded, seen = largest_passing(lambda d: d <= 12, 5, 40)
    assert (d, bounded) == (12, False) and min(seen) == 5


@pytest.mark.parametrize("edge", [1.3e-5, 3.7e-4, 0.0123, 0.5])
def test_log_search_brackets_the_threshold(edge):
    x, seen = largest_passing_log(lambda x: x <= edge, 1e-5, 1.0)
    assert x <= edge and seen[x]
    failed = [v for v, ok in seen.items() if not ok]
    assert min(failed) > edge and min(failed) <= x * LOG_RATIO * (1 + 1e-12)
    assert len(seen) <= 2 + math.ceil(math.log2(math.log(1e5) /
                                                math.log(LOG_RATIO)))


def test_log_search_ends():
    assert largest_passing_log(lambda x: False, 1e-5, 1.0)[0] is None
    assert largest_passing_log(lambda x: True, 1e-5, 1.0)[0] == 1.0


# -- the searches on a real loop --------------------------------------------

@pytest.mark.slow
def test_delay_margin_and_trigger_savings_agree_with_direct_runs(
        two, tmp_path, in_process):
    study = compare(two, ["corrected"], tmp_path / "m", step=H_MARGIN,
                    delay_margin=True, progress=False)
    m, = study["delay_margins"]
    d = m["margin"]
    assert d is not None and d >= 1 and not m["bounded"]
    peak = None
    for delay, ok in ((d, True), (d + 1, False)):
        res = _direct(two, "corrected", H_MARGIN, delay)
        peak = leader_peak(res)
        assert (res.metrics["tracking_error_max_after"] <=
                TRACKING_BAND * peak) is ok, delay
    md = (tmp_path / "m" / "compare.md").read_text()
    assert "## Delay margins" in md and f"| corrected | {d} |" in md
    assert (tmp_path / "m" / "delay_margin.png").stat().st_size > 0
    study = compare(two, ["corrected"], tmp_path / "s", step=H,
                    trigger_savings=True, trigger_range=(1e-4, 0.3),
                    progress=False)
    s, = study["trigger_savings"]
    x = s["threshold"]
    assert x is not None
    res = _direct(two, "corrected", H, trigger=x)
    assert res.metrics["tracking_error_max_after"] <= TRACKING_BAND * peak
    assert (s["sent"], s["possible"]) == (res.messages["sent"],
                                          res.messages["possible"])
    assert s["saved"] == pytest.approx(1 - s["sent"] / s["possible"])
    assert s["saved"] > 0
    failed = [r["trigger"] for r in s["rows"] if r["status"] != "tracks"]
    assert failed and min(failed) <= x * LOG_RATIO * (1 + 1e-12)
    res = _direct(two, "corrected", H, trigger=min(failed))
    assert res.metrics["tracking_error_max_after"] > TRACKING_BAND * peak
    assert (tmp_path / "s" / "trigger_savings.png").stat().st_size > 0


# -- refusals ---------------------------------------------------------------

def test_cli_refuses_every_bad_option_at_once(tmp_path, capsys):
    out = tmp_path / "out"
    status = main(["compare", "paper", "--protocols",
                   "corrected,leader_obsrver", "--delays=-1,2",
                   "--loss", "1.0,0.2", "--trigger=-0.5", "--step", "0.001",
                   "--out", str(out), "--quiet"])
    err = capsys.readouterr().err
    assert status == 2
    assert "Traceback" not in err
    assert "4 bad options" in err
    for text in ("unknown protocol 'leader_obsrver'",
                 "did you mean `leader_observer`?",
                 "`--delays` every delay must be an integer >= 0",
                 "found [-1]",
                 "`--loss` every loss probability must be in [0, 1)",
                 "found [1.0]",
                 "`--trigger` every trigger threshold must be a number >= 0"):
        assert text in err, text
    assert not out.exists()


@pytest.mark.parametrize("argv, says", [
    (["--loss=-0.1"], "`--loss` every loss probability must be in [0, 1); "
                      "found [-0.1]"),
    (["--delays", "1.5"], "`--delays` must be integers separated by commas;"
                          " found '1.5'"),
    (["--protocols", "nope"], "unknown protocol 'nope' (known: corrected"),
    (["--delays", "2"], "`--step` is required: 1 variant(s) with a delay"),
    (["--delay-margin"], "`--step` is required: --delay-margin"),
    (["--step", "0.003"], "`--step` must divide the output step "
                          "simulation.dt = 0.01 s"),
    (["--u-max", "0"], "`--u-max` every input bound must be a number > 0"),
])
def test_cli_refusals(tmp_path, capsys, argv, says):
    out = tmp_path / "out"
    args = ["compare", "paper", "--protocols", "corrected", "--out",
            str(out), "--quiet"]
    status = main(args + argv)
    err = capsys.readouterr().err
    assert status == 2 and says in err, err
    assert err.startswith("masndo: error: ") and "Traceback" not in err
    assert not out.exists()


def test_python_api_names_the_keywords(two, tmp_path):
    with pytest.raises(SettingsError, match=r"`delays` every delay .*"
                                            r"found \[-2\]"):
        compare(two, ["corrected"], tmp_path / "x", delays=[-2], step=H)
    with pytest.raises(SettingsError, match=r"`step` is required"):
        compare(two, ["corrected"], tmp_path / "x", loss=[0.1])
    assert not (tmp_path / "x").exists()


# -- the command line's output ---------------------------------------------

def test_cli_writes_the_table_and_replaces_its_own_output(
        tmp_path, capsys, in_process):
    out = tmp_path / "out"
    argv = ["compare", "paper", "--protocols", "corrected,paper",
            "--step", "0.005", "--horizon", "3.2", "--out", str(out),
            "--quiet"]
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert "| corrected |" in text and "| paper |" in text
    names = {"compare.csv", "compare.md", "compare.json", "compare.png"}
    assert {p.name for p in out.iterdir()} == names
    rows = _read_csv(out / "compare.csv")
    assert [r["protocol"] for r in rows] == ["corrected", "paper"]
    assert json.loads((out / "compare.json").read_text())["horizon"] == 3.2
    assert main(argv) == 0                          # its own: replaced
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("mine")
    assert main(argv[:-3] + ["--out", str(foreign), "--quiet"]) == 2
    assert "refusing to replace it" in capsys.readouterr().err
    assert [p.name for p in foreign.iterdir()] == ["notes.txt"]


def test_variants_are_the_product():
    vs = cmp.make_variants(["a", "b"], [0, 3], [0.0, 0.1], [0, 0.01],
                           [None, 2.0])
    assert len(vs) == 32 and len({v.key for v in vs}) == 32
    assert vs[0] == Variant("a") and not vs[0].communicates
    assert Variant("a", trigger=0.01).communicates
    assert Variant("a", 3, 0.1, 0.01, 2.0).label == \
        "a, d = 3, p = 0.1, trigger 0.01, u_max 2"


def test_a_loop_that_blows_up_is_a_row(two, tmp_path, in_process):
    out = tmp_path / "cmp"
    study = compare(two, ["corrected"], out, delays=[0, 8], step=H,
                    progress=False)
    ok, blown = study["rows"]
    assert ok["status"] == "tracks" and blown["status"] == "unstable"
    with pytest.raises(masndo.SimulationError) as exc:
        _direct(two, "corrected", H, 8)
    assert blown["blew_up_at_s"] == exc.value.time
    assert blown["tracking_error_max_after"] is None
    assert f"unstable at t = {exc.value.time:.3g} s" in \
        (out / "compare.md").read_text()


def test_input_bound_variants_equal_direct_runs(two, tmp_path, in_process):
    out = tmp_path / "cmp"
    study = compare(two, ["corrected"], out, u_max=[None, 3.0], step=H,
                    progress=False)
    free, bounded = study["rows"]
    assert (free["u_max"], bounded["u_max"]) == (None, 3.0)
    for row, u in ((free, None), (bounded, 3.0)):
        res = _direct(two, "corrected", H, u_max=u)
        for k in ("tracking_error_max_after", "u_max_after"):
            assert _close(row[k], res.metrics[k]), (row["variant"], k)
    u_all = max(np.abs(res.agent_signal(a, "u")).max() for a in ("A1", "A2"))
    assert u_all <= 3.0 * (1 + 1e-12)
    assert free["curves"] and max(free["curves"]["u"]) > 3.0  # it bites


def test_cli_constants_equal_the_module():
    from masndo import cli
    assert cli.COMPARE_MAX_DELAY == cmp.MAX_DELAY
    assert set(cmp.COMPARE_OPTIONS) >= set(cmp._KEYWORDS)


def _pairwise(res, t_after):
    """max |y_i - y_j| over pairs, components and t >= t_after, from the
    run's outputs y (every pair written out)."""
    names = list(res.loop.network.names)
    y = {a: res.agent_signal(a, "y") for a in names}
    after = res.time >= t_after
    return max(np.abs(y[a] - y[b])[:, after].max()
               for a in names for b in names if a != b)


def test_output_disagreement_is_max_pairwise_difference():
    rng = np.random.default_rng(3)
    t = np.linspace(0.0, 1.0, 41)
    e = rng.normal(size=(4, 2, 41))
    after = t >= 0.5
    want = max(np.abs(e[i] - e[j])[:, after].max()
               for i in range(4) for j in range(4))
    from masndo.loop.metrics import output_disagreement
    assert output_disagreement(t, e, 0.5) == pytest.approx(want, rel=1e-15)
    with pytest.raises(SettingsError, match="beyond the horizon"):
        output_disagreement(t, e, 2.0)


def test_consensus_column_is_output_disagreement(two, tmp_path, in_process):
    """The consensus column is max |y_i - y_j| of the same run made
    directly, for the DSC protocols and the leader observer alike; the
    z1 column stays the protocol's own error (for leader_observer the
    local x1 - yhat, another quantity)."""
    out = tmp_path / "cmp"
    compare(two, ["corrected", "leader_observer"], out, progress=False)
    rows = _read_csv(out / "compare.csv")
    t_after = two.simulation["t_after"]
    for row in rows:
        res = _direct(two, row["protocol"])
        assert _close(row["output_disagreement_max_after"],
                      _pairwise(res, t_after)), row["variant"]
        assert _close(row["consensus_error_max_after"],
                      res.metrics["consensus_error_max_after"])
    lo = rows[1]
    assert abs(float(lo["output_disagreement_max_after"])
               - float(lo["consensus_error_max_after"])) > 1e-6
    md = (out / "compare.md").read_text()
    assert "consensus max abs(y_i - y_j)" in md
    assert "protocol's consensus error max abs(z1)" in md


def test_figures_draw_what_the_study_holds():
    """Synthetic study: a line per run that ran, in its protocol's style;
    the margins and the sent fractions as given (the figures live in
    `masndo.io.plot` with every other figure)."""
    from masndo.io import plot
    def row(protocol, delay=0, trigger=None, e=0.005, status="tracks"):
        return {"variant": f"{protocol} {delay} {trigger}",
                "protocol": protocol, "delay": delay, "loss": 0.0,
                "trigger": trigger, "u_max": None, "status": status,
                "tracking_error_max_after": e, "tracking_bound": 0.01,
                "messages_sent": 50, "messages_possible": 100,
                "curves": {"t": [0, 1, 2], "e": [1, 0.1, e],
                           "u": [3, 2, 1]}}
    rows = [row("corrected"), row("corrected", 2), row("leader_observer")]
    study = {"scenario": "s", "loop": "sampled h = 0.001 s", "t_after": 1.0,
             "band": 0.01, "step": 0.001, "rows": rows,
             "delay_margins": [{"protocol": "corrected", "margin": 2,
                                "bounded": False,
                                "rows": [row("corrected", d, e=0.004 * d)
                                         for d in (0, 1, 2, 4, 3)]}],
             "trigger_savings": [{"protocol": "corrected", "threshold": 0.01,
                                  "rows": [row("corrected", 0, x)
                                           for x in (1e-5, 0.01, 1.0)]}]}
    fig = plot.plot_comparison(study)
    ax_e, ax_u = fig.axes
    drawn = [ln for ln in ax_e.get_lines() if ln.get_label() in
             {r["variant"] for r in rows}]
    assert [ln.get_label() for ln in drawn] == [r["variant"] for r in rows]
    assert [ln.get_linestyle() for ln in drawn] == ["-", "-", "--"]
    assert len(ax_u.get_lines()) == 3
    ax, = plot.plot_delay_margins(study).axes
    data, = [ln for ln in ax.get_lines() if ln.get_label() == "corrected"]
    assert list(data.get_xdata()) == [0, 1, 2, 3, 4]      # sorted
    assert any(ln.get_label() == "corrected: margin d = 2"
               for ln in ax.get_lines())
    ax_e, ax_m = plot.plot_trigger_savings(study).axes
    sent, = [ln for ln in ax_m.get_lines() if ln.get_label() == "corrected"]
    assert list(sent.get_ydata()) == [0.5, 0.5, 0.5]


def test_a_problem_of_every_variant_is_named_once(tmp_path, capsys):
    status = main(["compare", "paper", "--protocols", "corrected,paper",
                   "--horizon", "2", "--out", str(tmp_path / "o"),
                   "--quiet"])
    err = capsys.readouterr().err
    assert status == 2
    assert err.count("`simulation.t_after` must be < `simulation.horizon` "
                     "= 2") == 1, err
    assert "1 problem before any run" in err
