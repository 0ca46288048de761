"""Problem collection (masndo.problems) and the checking of scenario and
sweep files through the command line: every problem of a file in one run,
each with its key, exit status 2, no traceback and no RuntimeWarning.

Oracles: the mistakes written into each file (each must be named, with the
value written there), `difflib` for the suggestions, and python-control's
own connection maps for the interconnect's size.
"""

import difflib
import math
import re
import warnings

import numpy as np
import pytest

from masndo.cli import main
from masndo.errors import MasndoError, ScenarioError
from masndo.problems import (
    MISSING, Found, Problem, Problems, is_number, show)
from masndo.io.scenario import shipped_scenario

PAPER = shipped_scenario("paper").read_text()


# -- the collector ------------------------------------------------------------

@pytest.mark.parametrize("value, expected", [
    (1, True), (2.5, True), (-0.0, True), (np.float64(3.0), True),
    (np.int64(4), True), (True, False), (False, False), ("1", False),
    ("0.02", False), (None, False), (math.inf, False), (-math.inf, False),
    (math.nan, False), (np.float64("inf"), False), ([1.0], False),
    (np.bool_(True), False),
])
def test_is_number(value, expected):
    assert is_number(value) is expected


def test_a_problem_is_written_in_one_format():
    p = Problem("agents[2] (A3).C", "must be a list", [1, "x"],
                fix="write numbers", suggestions=["C"])
    assert p == ("`agents[2] (A3).C` must be a list; found [1, 'x']; did you "
                 "mean `C`?; write numbers")
    assert (p.where, p.rule, p.found, p.fix, p.suggestions) == (
        "agents[2] (A3).C", "must be a list", [1, "x"], "write numbers",
        ["C"])
    assert Problem("graph.pinning", "is required") == \
        "`graph.pinning` is required"                    # nothing found
    assert Problem(None, "a sentence", Found("a 5 x 5 array")) == \
        "a sentence; found a 5 x 5 array"
    assert show(True) == "true" and show([False, math.inf]) == \
        "[false, inf]"
    assert show({"L": 1.0}) == "{L = 1.0}"
    long = show(list(range(1000)))
    assert len(long) <= 160 and long.endswith(" ...]")


@pytest.mark.parametrize("value, positive, says", [
    ("100", False, "must be a number, not a string; found '100'; write 100 "
                   "without quotes"),
    ("fast", False, "must be a number; found 'fast'"),
    (True, False, "must be a number, not true/false; found true"),
    (math.inf, False, "must be finite; found inf"),
    (math.nan, True, "must be finite and > 0; found nan"),
    (-1, True, "must be a number > 0; found -1"),
    (0.0, True, "must be a number > 0; found 0.0"),
    ("1ms", True, "must be a number > 0; found '1ms'"),
    (None, False, "must be a number; found None"),
])
def test_number_check_says_what_is_wrong(value, positive, says):
    p = Problems("f.toml")
    assert p.number("k", value, positive=positive) is None
    assert list(p) == [f"`k` {says}"] or list(p)[0].startswith(f"`k` {says}")


def test_numbers_name_each_bad_entry_and_accept_good_ones():
    p = Problems("f.toml")
    assert p.number("k", 3) == 3.0 and p.number("k", 2.5, positive=True) \
        == 2.5
    assert p.numbers("x0", [[1, 2], [3.5, 4]]) is True
    assert len(p) == 0
    assert p.numbers("x0", ["a", 0, [1, True], []]) is False
    wheres = [q.where for q in p]
    assert wheres == ["x0[0]", "x0[2][1]", "x0[3]"]
    assert p.items[2].rule == "must not be empty"


def test_unknown_names_get_difflib_suggestions():
    known = ["horizon", "dt", "method", "rtol", "atol", "t_after"]
    p = Problems("f.toml")
    for typo in ("horizn", "metod", "zzz"):
        p.unknown(f"simulation.{typo}", typo, known, 1.0)
    for prob, typo in zip(p, ("horizn", "metod", "zzz")):
        assert prob.suggestions == difflib.get_close_matches(
            typo, sorted(known), n=3, cutoff=0.6)
        assert prob.startswith(f"`simulation.{typo}` unknown key (known: "
                               f"atol, dt, horizon, method, rtol, t_after)")
    assert "did you mean `horizon`?" in p.items[0]
    assert "did you mean" not in p.items[2]
    p.choice("protocol", "papr", ["corrected", "paper"])
    assert p.items[-1].endswith("did you mean `paper`?")


def test_problems_are_raised_once_each_and_all_together():
    class MyError(ScenarioError):
        pass
    p = Problems("f.toml", MyError, "sweep file")
    p.raise_if_any()                                   # none: nothing
    p.add("a", "must be x", 1)
    p.add("a", "must be x", 1)                         # the same: once
    p.add("b", "is required")
    p.extend(["a plain sentence", Problem("c", "must be y", MISSING)])
    with pytest.raises(MyError) as info:
        p.raise_if_any()
    assert info.value.problems == ["`a` must be x; found 1",
                                   "`b` is required", "a plain sentence",
                                   "`c` must be y"]
    assert str(info.value).splitlines()[0] == \
        "f.toml: invalid sweep file (4 problems):"
    assert isinstance(info.value, ValueError)
    p = Problems("g.toml")
    p.add("x", "must be z", 2)
    with pytest.raises(ScenarioError, match=r"^g.toml: invalid scenario "
                       r"\(1 problem\):\n  - `x` must be z; found 2$"):
        p.raise_if_any()


def test_one_number_check_and_one_collector_in_scenario_and_sweeps():
    """The scenario and sweep checkers use the collector; neither keeps a
    number check or problem list of its own."""
    import inspect
    import masndo.io.scenario as scenario
    import masndo.studies.sweeps.spec as spec
    for mod in (scenario, spec):
        src = inspect.getsource(mod)
        assert "Problems(" in src
        for old in ("def _is_number", "def _is_num", "class _Problems",
                    "def bad(", "isinstance(v, (int, float))"):
            assert old not in src, (mod.__name__, old)


# -- through the command line -------------------------------------------------

def _scenario(tmp_path, *edits, name="bad.toml", text=PAPER):
    for old, new in edits:
        assert old in text, old
        text = text.replace(old, new, 1)
    path = tmp_path / name
    path.write_text(text)
    return path


def _run(capsys, *argv):
    """`main(argv)` with warnings recorded: (status, stderr, problem
    lines)."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        status = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    assert not [w for w in caught if issubclass(w.category, RuntimeWarning)]
    assert "Traceback" not in out + err
    assert out == ""
    return status, err, [line[4:] for line in err.splitlines()
                         if line.startswith("  - ")]


def _keys(lines):
    return [line.split("`")[1] for line in lines]


def test_four_mistakes_are_reported_in_one_run(tmp_path, capsys):
    path = _scenario(
        tmp_path,
        ('C = [100.0, 10.0]', 'C = ["100", 10.0]'),
        ("t_after = 3.0", "t_after = 3.0\nhorizn = 5.0"),
        ('x0 = [0.3, 0.2, 0.5, 0.0]', 'x0 = ["a", 0.2, 0.5, 0.0]'),
        ("[0, 1, 0, 1],\n  [0, 0, 1, 0],", "[0, 1, 0, -1],\n  [0, 0, 1, 0],"),
        ('name = "A2"\n', 'name = "A2"\nmodel = "papr"\n'))
    status, err, lines = _run(capsys, "check", path)
    assert status == 2
    assert err.startswith(f"masndo: error: {path}: invalid scenario (6 "
                          f"problems):")
    assert _keys(lines) == ["simulation.horizn", "defaults.C[0]",
                            "agents[1] (A2).model", "agents[2] (A3).x0[0]",
                            "graph.adjacency", "graph.adjacency"]
    assert "did you mean `horizon`?" in lines[0]
    assert "found '100'; write 100 without quotes" in lines[1]
    assert "did you mean `paper`?" in lines[2]
    assert "a[A3, A4] = -1" in lines[4] and ">= 0" in lines[4]
    out = tmp_path / "out"
    status, err2, lines2 = _run(capsys, "simulate", path, "--out", out)
    assert status == 2 and lines2 == lines and not out.exists()


@pytest.mark.parametrize("edits, key, says", [
    ([('C = [100.0, 10.0]', 'C = ["100", 10.0]')], "defaults.C[0]",
     "must be a number, not a string; found '100'"),
    ([("tau = 0.02 ", 'tau = "0.02" ')], "defaults.tau",
     "must be a number, not a string; found '0.02'"),
    ([('C = [100.0, 10.0]', 'C = [true, 10.0]')], "defaults.C[0]",
     "must be a number, not true/false; found true"),
    ([('x0 = [0.4, 0.0, 0.3, 0.0]', 'x0 = ["a", 0.0, 0.3, 0.0]')],
     "agents[0] (A1).x0[0]", "must be a number; found 'a'"),
    ([('C = [100.0, 10.0]', 'C = [inf, 10.0]')], "defaults.C[0]",
     "must be finite; found inf"),
    ([('C = [100.0, 10.0]', 'C = [100.0]')], "defaults.C",
     "must have n = 2 gains C^1..C^2 for model 'paper' (n = 2, m = 2); "
     "found [100.0]"),
    ([("tau = 0.02 ", "tau = -0.02 ")], "defaults.tau",
     "must be > 0 (every entry); found -0.02"),
    ([('C = [100.0, 10.0]', 'C = [[[1.0, 2.0], [3.0, 1.0]], 10.0]')],
     "defaults.C[0]", "must be symmetric"),
    ([('model = "paper"', 'model = "papr"')], "defaults.model",
     "unknown model (known: arm, arm_coulomb, flexible_joint, hard_stop, "
     "overactuated, paper); "
     "found 'papr'; did you mean `paper`?"),
])
def test_one_value_one_problem_with_its_key(tmp_path, capsys, edits, key,
                                           says):
    """Numeric strings and booleans are refused; a value taken from
    [defaults] is blamed on defaults.<key> once (not on each agent); an
    infinite gain is refused as not finite, without a NaN or a
    RuntimeWarning."""
    status, err, lines = _run(capsys, "check", _scenario(tmp_path, *edits))
    assert status == 2
    assert lines == [f"`{key}` {says}"] or (
        len(lines) == 1 and lines[0].startswith(f"`{key}` {says}"))
    assert "agents[" not in err or key.startswith("agents[")
    assert "required" not in err and "nan" not in err.lower()


def test_an_infinite_gain_in_the_python_api_is_refused_as_given():
    from masndo.blocks.gains import as_matrix, as_vector
    from masndo.errors import DimensionError
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(DimensionError, match=r"^`C` must be finite; "
                           r"found inf$"):
            as_matrix(math.inf, 2, "C")
        with pytest.raises(DimensionError, match=r"must be a scalar, a "
                           r"length-2 vector or a \(2, 2\) matrix of "
                           r"numbers; found \['100', 10.0\]"):
            as_matrix(["100", 10.0], 2, "C")
        with pytest.raises(DimensionError, match=r"found \[True, 0.02\]"):
            as_vector([True, 0.02], 2, "tau")
        np.testing.assert_array_equal(as_matrix(np.float64(2.0), 2, "C"),
                                      2 * np.eye(2))


def test_adjacency_size_is_named_against_the_agents(tmp_path, capsys):
    five = ("adjacency = [\n  [0, 1, 0, 0, 0],\n  [1, 0, 1, 0, 0],\n"
            "  [0, 1, 0, 1, 0],\n  [0, 0, 1, 0, 1],\n  [0, 0, 0, 1, 0],\n]")
    text = re.sub(r"adjacency = \[.*?\n\]", five, PAPER, flags=re.S)
    status, err, lines = _run(capsys, "check",
                              _scenario(tmp_path, text=text))
    assert status == 2
    assert lines == ["`graph.adjacency` must be 4 x 4: one row and one "
                     "column for each of the N = 4 agents ([[agents]] A1, "
                     "A2, A3, A4); found a 5 x 5 array"]


def test_graph_messages_use_the_agents_names(tmp_path, capsys):
    edits = [(f'name = "A{k}"', f'name = "{nm}"')
             for k, nm in zip(range(1, 5), "PQRS")]
    edits += [('names = ["A1", "A2", "A3", "A4"]',
               'names = ["P", "Q", "R", "S"]'),
              ("[0, 1, 0, 1],\n  [0, 0, 1, 0],",
               "[0, 1, 0, 2],\n  [0, 0, 1, 0],"),
              ("pinning = [0, 1, 0, 0]", "pinning = [0, 1, 0, 0, 1]")]
    status, err, lines = _run(capsys, "check", _scenario(tmp_path, *edits))
    assert status == 2
    assert lines == ["`graph.pinning` must have one weight h_i for each of "
                     "the N = 4 agents ([[agents]] P, Q, R, S); found 5 "
                     "entries"]
    edits[-1] = ("pinning = [0, 1, 0, 0]", "pinning = [0, 1, 0, 0]")
    status, err, lines = _run(capsys, "check", _scenario(tmp_path, *edits))
    assert status == 2
    assert lines == ["`graph.adjacency` must be symmetric (an undirected "
                     "graph); found a[R, S] = 2 but a[S, R] = 1"]
    edits[-2] = ("[0, 1, 0, 1],\n  [0, 0, 1, 0],",
                 "[0, 1, 0, 0],\n  [0, 0, 0, 0],")          # S cut off
    status, err, lines = _run(capsys, "check", _scenario(tmp_path, *edits))
    assert status == 2 and len(lines) == 1
    assert lines[0].startswith("`graph.pinning` must pin an agent in every "
                               "connected part") and "['S']" in lines[0]


def test_unknown_keys_get_did_you_mean(tmp_path, capsys):
    path = _scenario(tmp_path,
                     ('protocol = "corrected"', 'protocl = "corrected"'),
                     ('x0 = [0.4, 0.0, 0.3, 0.0]',
                      'x0 = [0.4, 0.0, 0.3, 0.0]\ntua = 0.03'),
                     ("pinning = [0, 1, 0, 0]",
                      "pinning = [0, 1, 0, 0]\npining = 1"))
    status, err, lines = _run(capsys, "check", path)
    assert status == 2
    assert _keys(lines) == ["protocl", "agents[0] (A1).tua", "graph.pining"]
    assert [re.search(r"did you mean `(\w+)`", ln).group(1)
            for ln in lines] == ["protocol", "tau", "pinning"]


def test_every_section_is_checked_on_its_own(tmp_path, capsys):
    """A broken [leader], [[agents]] table and [sampling] do not hide the
    problems of the other sections."""
    path = _scenario(
        tmp_path,
        ('components = [', 'components = 3\nold = ['),
        ('[simulation]\nhorizon = 20.0', '[simulation]\nhorizon = -1'),
        ('ndo = [{ L = 0.8, p = [0.3, 0.1] }, { L = 0.8 }]',
         'ndo = [{ L = 0.8, p = [0.3, 0.1] }, { L = "big" }]'),
        ('[[agents]]\nname = "A4"', '[sampling]\nstep = 0.0\n\n'
                                    '[[agents]]\nname = "A4"'))
    status, err, lines = _run(capsys, "check", path)
    assert status == 2
    assert _keys(lines) == ["leader.old", "leader.components",
                            "simulation.horizon", "sampling.step",
                            "agents[0] (A1).ndo[1].L"]


def test_a_sweep_with_a_typo_reports_it_once_and_the_next_problem(
        tmp_path, capsys):
    taus = ", ".join(f"{0.01 + 0.001 * k:.3f}" for k in range(20))
    sweep = tmp_path / "sweep.toml"
    sweep.write_text(
        '[sweep]\nscenario = "paper"\nengine = "fusd"\n\n[grid]\n'
        f'"defaults.Cx" = [1.0, 2.0, 3.0]\n"defaults.tau" = [{taus}]\n'
        '"protocol" = ["corrected", "papr"]\n')
    status, err, lines = _run(capsys, "sweep", sweep, "--out",
                              tmp_path / "out")
    assert status == 2
    assert err.startswith(f"masndo: error: {sweep}: invalid sweep file (3 "
                          f"problems):")
    assert len(lines) == 3
    assert lines[0].startswith("`sweep.engine` must be one of ['auto', "
                               "'interconnect', 'fused']; found 'fusd'")
    assert lines[1].startswith("in every run (120), draw 0, the scenario: "
                               "`defaults.Cx` unknown key")
    assert "did you mean `C`?" in lines[1]
    assert lines[2].startswith("in 60 runs, e.g. the run with ")
    assert "`protocol` must be one of ['corrected', 'leader_observer', " \
        "'paper']; found 'papr'" in lines[2]
    assert err.count("`defaults.Cx` unknown key") == 1
    assert not (tmp_path / "out").exists()


def test_a_bad_path_does_not_hide_the_runs_problems(tmp_path, capsys):
    sweep = tmp_path / "sweep.toml"
    sweep.write_text(
        '[sweep]\nscenario = "paper"\ndraws = 2\n\n[grid]\n'
        '"defaults.tau" = [0.02, "0.03"]\n\n[random]\n'
        '"agents.*.x00.*" = { perturb = 0.1 }\n')
    status, err, lines = _run(capsys, "sweep", sweep, "--out",
                              tmp_path / "out")
    assert status == 2 and len(lines) == 2
    assert lines[0] == ("`random.agents.*.x00.*` selects nothing: no `x00` "
                        "in agents.* (it has ['disturbance', 'name', 'ndo', "
                        "'x0']); did you mean `x0`?; check the path")
    assert lines[1] == ('in the run with {"defaults.tau": "0.03"}, draw 0, '
                        "the scenario: `defaults.tau` must be a number, not "
                        "a string; found '0.03'; write 0.03 without quotes")


# -- the interconnect's size, before anything is built ------------------------

@pytest.mark.parametrize("model", ["paper", "arm", "flexible_joint",
                                   "overactuated"])
@pytest.mark.parametrize("protocol", ["corrected", "paper"])
def test_interconnect_size_from_the_sizes_alone(model, protocol):
    """`interconnect_bytes` of the sizes is the size of the maps
    python-control builds, exactly."""
    import masndo
    from masndo.blocks import SumOfSinusoids
    from masndo.loop.closed_loop import interconnect_bytes
    from masndo.models import get_model
    md = get_model(model)
    A = np.zeros((4, 4))
    for i, j in ((0, 1), (1, 2), (2, 3), (0, 2)):
        A[i, j] = A[j, i] = 1.0
    net = masndo.Network(
        A, [masndo.Agent(model, np.zeros(md.n * md.m), [1.0] * md.n)
            for _ in range(4)], [SumOfSinusoids()] * md.m,
        pinning=[1.0, 0, 0, 2.0], protocol=protocol)
    with net.closed_loop() as loop:
        s = loop.system
        actual = 8 * (s.connect_map.size + s.input_map.size +
                      s.output_map.size)
    assert interconnect_bytes(N=4, m=md.m, n=md.n, s=md.s, edges=4,
                              pinned=2, protocol=protocol) == actual
    assert net.interconnect_bytes() == actual
    # a directed graph: each arc is one neighbour input (A3 <- A1 dropped)
    A[2, 0] = 0.0
    net = masndo.Network(A, net.agents, net.leader, pinning=[1.0, 0, 0, 2.0],
                         protocol=protocol, directed=True)
    with net.closed_loop() as loop:
        s = loop.system
        actual = 8 * (s.connect_map.size + s.input_map.size +
                      s.output_map.size)
    assert net.interconnect_bytes() == actual


def _ring_scenario(tmp_path, N):
    rows = []
    for i in range(N):
        row = [0] * N
        row[(i + 1) % N] = row[(i - 1) % N] = 1
        rows.append("  [" + ", ".join(map(str, row)) + "],")
    pin = ", ".join("1" if i == 0 else "0" for i in range(N))
    agents = "".join(f"\n[[agents]]\nx0 = [0.1, 0.0, 0.0, 0.0]\n"
                     for _ in range(N))
    text = (f'protocol = "corrected"\n\n[graph]\nadjacency = [\n'
            + "\n".join(rows) + f"\n]\npinning = [{pin}]\n\n[leader]\n"
            "components = [\n  [{ amplitude = 1.0, frequency = 0.5 }],\n"
            "  [{ amplitude = 1.0, frequency = 0.5, basis = \"cos\" }],\n"
            "]\n\n[simulation]\nhorizon = 1.0\nt_after = 0.5\n\n[defaults]\n"
            'model = "paper"\nC = [100.0, 10.0]\n' + agents)
    path = tmp_path / f"ring{N}.toml"
    path.write_text(text)
    return path


def test_too_large_an_interconnect_is_refused_before_the_network_is_built(
        tmp_path, capsys, monkeypatch):
    import masndo.io.scenario as scenario
    import masndo.loop.closed_loop as closed_loop
    from masndo.errors import ResourceError
    N = 200
    path = _ring_scenario(tmp_path, N)
    need = closed_loop.interconnect_bytes(N=N, m=2, n=2, s=2, edges=N,
                                          pinned=1)
    monkeypatch.setattr(closed_loop, "_available_bytes", lambda: need // 3)

    def no_network(*args, **kwargs):
        raise AssertionError("the Network was built")

    monkeypatch.setattr(scenario, "Network", no_network)
    sc = scenario.load_scenario(path)
    assert sc.sizes == {"N": N, "m": 2, "n": [2] * N, "s": [2] * N,
                        "edges": N, "pinned": 1, "protocol": "corrected",
                        "directed": False}
    with pytest.raises(ResourceError, match=rf"the interconnect of {N} "
                       rf"agents would need about {need / 1e9:.1f} GB"):
        sc.run(engine="interconnect")
    assert isinstance(ResourceError("x"), (MasndoError, MemoryError))
    out = tmp_path / "out"
    status, err, _ = _run(capsys, "simulate", path, "--engine",
                          "interconnect", "--out", out)
    assert status == 2
    assert err.startswith(f"masndo: error: the interconnect of {N} agents "
                          f"would need about {need / 1e9:.1f} GB")
    assert "--engine fused" in err and not out.exists()


# -- after review: one collector below every layer, the same rules ---------

def test_the_collector_is_a_foundation_importing_only_the_errors():
    """masndo.problems sits below every layer (as masndo.errors does): it
    imports nothing of masndo but masndo.errors."""
    import subprocess
    import sys
    code = ("import sys, masndo.problems; print(sorted(m for m in "
            "sys.modules if m == 'masndo' or m.startswith('masndo.')))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True,
                       text=True, timeout=120, check=True)
    assert r.stdout.split() == ["['masndo',", "'masndo.errors',",
                                "'masndo.problems']"]


@pytest.mark.parametrize("name, known, expected", [
    ("xo", ["x0", "C", "tau"], ["x0"]),          # one character changed
    ("c", ["C", "x0"], ["C"]),                    # case only
    ("ta", ["tau", "C"], ["tau"]),                # one character missing
    ("uat", ["tau", "C"], []),                    # two edits: none
    ("x", ["C", "n"], []),                        # one letter: case only
    ("tua", ["tau", "C"], ["tau"]),               # two letters swapped
])
def test_suggestions_work_for_short_names(name, known, expected):
    from masndo.problems import close_matches
    assert close_matches(name, known) == expected


def test_a_missing_number_is_required_not_must_be_a_number():
    p = Problems()
    assert p.number("a.frequency", MISSING) is None
    assert p.number("b", MISSING, positive=True) is None
    assert p.integer("c", MISSING, 1) is None
    assert list(p) == ["`a.frequency` is required (a number)",
                       "`b` is required (a number > 0)",
                       "`c` is required (an integer >= 1)"]


def test_dates_are_shown_as_toml_writes_them():
    import datetime
    assert show(datetime.date(1979, 5, 27)) == "1979-05-27"
    assert show([datetime.datetime(1979, 5, 27, 7, 32), 0.02]) == \
        "[1979-05-27T07:32:00, 0.02]"
    assert show({"at": datetime.time(7, 32)}) == "{at = 07:32:00}"


def test_a_leader_term_without_frequency_says_it_is_required(tmp_path,
                                                             capsys):
    path = _scenario(tmp_path, ("{ amplitude = 1.0, frequency = 0.5 }",
                                "{ amplitude = 1.0 }"))
    status, err, lines = _run(capsys, "check", path)
    assert status == 2
    assert "`leader.components[0][0].frequency` is required (a number)" \
        in err
    assert "must be a number" not in err


def test_xo_for_x0_gets_did_you_mean(tmp_path, capsys):
    path = _scenario(tmp_path, ("x0 = [0.4, 0.0, 0.3, 0.0]",
                                "xo = [0.4, 0.0, 0.3, 0.0]"))
    status, err, lines = _run(capsys, "check", path)
    assert status == 2
    unknown = [ln for ln in lines if ln.startswith("`agents[0] (A1).xo`")]
    assert len(unknown) == 1 and "did you mean `x0`?" in unknown[0]


@pytest.mark.parametrize("edits, says", [
    # the rules of every simulation entry point, named by the file's key
    ([("dt = 0.01", "dt = 0.03")],
     ["`simulation.dt` must divide `simulation.horizon` = 20", "found 0.03"]),
    ([("t_after = 3.0", "t_after = -1.0")],
     ["`simulation.t_after` must be a number >= 0; found -1.0"]),
    ([("method = \"RK45\"", "method = \"rk45\"")],
     ["`simulation.method` must be one of", "did you mean `RK45`?"]),
    ([("rtol = 1e-6", "rtol = \"1e-6\"")],
     ["`simulation.rtol` must be a number > 0, not a string",
      "write 1e-6 without quotes"]),
])
def test_simulation_section_has_the_rules_of_simulate(tmp_path, capsys,
                                                      edits, says):
    path = _scenario(tmp_path, *edits)
    status, err, lines = _run(capsys, "check", path)
    assert status == 2 and len(lines) == 1, err
    for s in says:
        assert s in err, (s, err)
    assert str(path) in err


def test_simulation_rules_are_those_of_check_settings():
    """The same values give the same rule from check_settings (Python
    names) and from a scenario (``simulation.`` keys)."""
    from masndo.errors import SettingsError
    from masndo.io.scenario import parse_scenario
    from masndo.loop.simulate import check_settings
    import tomllib
    bad = {"dt": 0.03, "t_after": -2.0, "atol": math.inf}
    with pytest.raises(SettingsError) as py:
        check_settings(**bad)
    data = tomllib.loads(PAPER)
    data["simulation"].update(bad)
    with pytest.raises(ScenarioError) as sc:
        parse_scenario(data, origin="f.toml")
    assert len(py.value.problems) == len(sc.value.problems) == 3
    assert sorted(p.replace("simulation.", "") for p in sc.value.problems) \
        == sorted(py.value.problems)


def test_an_output_grid_too_large_is_refused_before_allocating(tmp_path,
                                                               capsys):
    from masndo.errors import ResourceError
    from masndo.loop.simulate import MAX_OUTPUT_TIMES, check_settings
    with pytest.raises(ResourceError) as info:
        check_settings(horizon=1e9, dt=1e-10)
    assert isinstance(info.value, MemoryError)
    msg = str(info.value)
    assert f"{1e9 / 1e-10 + 1:.3g} output times" in msg
    assert f"MAX_OUTPUT_TIMES = {MAX_OUTPUT_TIMES:g}" in msg
    assert "raise `dt` to at least" in msg
    # just at the limit passes: horizon / dt + 1 == MAX_OUTPUT_TIMES
    check_settings(horizon=float(MAX_OUTPUT_TIMES - 1), dt=1.0, t_after=0.0)
    path = _scenario(tmp_path, ("horizon = 20.0", "horizon = 1e9"),
                     ("dt = 0.01", "dt = 1e-10"))
    for cmd in (["check", path], ["simulate", path, "--out",
                                  tmp_path / "out"]):
        status, err, lines = _run(capsys, *cmd)
        assert status == 2
        assert "`simulation.dt` = 1e-10 with `simulation.horizon` = 1e+09"\
            in err and "MAX_OUTPUT_TIMES" in err
    assert not (tmp_path / "out").exists()


def test_a_sample_step_too_small_is_refused_in_the_scenario(tmp_path,
                                                            capsys):
    from masndo.blocks.discretize import MAX_SAMPLES
    path = _scenario(tmp_path, ("[defaults]", "[sampling]\nstep = 1e-9\n\n"
                                "[defaults]"))
    status, err, lines = _run(capsys, "check", path)
    assert status == 2 and len(lines) == 1, err
    assert lines[0].startswith("`sampling.step` = 1e-09 s over "
                               "`simulation.horizon` = 20 s")
    assert f"{20 / 1e-9 + 1:.3g} samples" in lines[0]
    assert f"MAX_SAMPLES = {MAX_SAMPLES:g}" in lines[0]
