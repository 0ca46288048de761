"""Sweeps and Monte Carlo batches over the loop's python-control
parameters (``params.C1``, ``params.A2_tau1``; `masndo.protocols.params`):
the runs' metrics against the same runs through `Scenario.run(params=)`
and through an edited scenario document (an independent route), the
names refused before any run, the draws reproducible by seed."""

import copy
import hashlib
import json

import numpy as np
import pytest

import masndo
from masndo.fast.batch import batch_params, monte_carlo, simulate_batch
from masndo.io.scenario import parse_scenario
from masndo.studies.sweeps import parse_sweep
from masndo.studies.sweeps.execute import _spec, run_tasks
from masndo.studies.sweeps.spec import SweepError
from masndo.studies.sweeps.store import ResultStore, read_results

SIM = {"horizon": 0.5, "t_after": 0.2}
KEYS = ("tracking_error_max_after", "consensus_error_max_after",
        "u_max_after", "ndo_error_rms_after")


def _sweep(engine="interconnect", batch=2, **tables):
    data = {"sweep": {"scenario": "paper", "engine": engine,
                      "batch": batch},
            "simulation": dict(SIM)}
    if "random" in tables:
        data["sweep"].update(seed=tables.pop("seed", 0),
                             draws=tables.pop("draws", 2))
    data.update(tables)
    return parse_sweep(data, origin="gains.toml")


def _rows(sweep):
    _, rows, _ = run_tasks("t", [_spec(sweep, r, False)
                                 for r in sweep.runs()])
    return rows


def _document_with_C1(sweep, value):
    """The base scenario with ``defaults.C.0`` edited (C^1 = value I)."""
    doc = copy.deepcopy(sweep.base)
    doc["simulation"].update(SIM)
    doc["defaults"]["C"][0] = value
    return parse_scenario(doc, base_dir=sweep.base_dir)


@pytest.fixture(scope="module")
def base():
    sw = _sweep(grid={"params.C1": [50.0, 100.0]})
    return sw, parse_scenario(copy.deepcopy(sw.base),
                              base_dir=sw.base_dir)


@pytest.mark.slow
def test_a_grid_over_C1_is_scenario_run_with_params(base, tmp_path):
    """Interconnect: each row is `Scenario.run(params={"C1": v})` exactly,
    and the run with the document's C^1 edited to v (to 1e-12); the
    results table has the path as a parameter column."""
    sw, sc = base
    rows = _rows(sw)
    assert [r["params"] for r in rows] == [{"params.C1": 50.0},
                                           {"params.C1": 100.0}]
    for row, v in zip(rows, (50.0, 100.0)):
        assert row["status"] == "done" and row["engine"] == "interconnect"
        want = sc.run(engine="interconnect", params={"C1": v},
                      **SIM).metrics
        edited = _document_with_C1(sw, v).run(engine="interconnect").metrics
        for k in KEYS:
            assert row["metrics"][k] == want[k]
            assert row["metrics"][k] == pytest.approx(edited[k], rel=1e-12,
                                                      abs=1e-14)
    assert rows[0]["metrics"]["u_max_after"] != \
        rows[1]["metrics"]["u_max_after"]
    store = ResultStore(tmp_path / "out", sw)
    store.add("t", rows)
    store.write_csv()
    table = read_results(tmp_path / "out")
    assert [r["param:params.C1"] for r in table] == [50.0, 100.0]
    assert [r["u_max_after"] for r in table] == [
        r["metrics"]["u_max_after"] for r in rows]


@pytest.mark.slow
def test_a_grid_over_C1_on_a_fused_batch(base):
    """A fused task runs as an ensemble: the runs' metrics are those of
    the fused run alone with `params` (to 1e-12: each run has its own
    step control), and of a shared-step batch of the edited documents'
    networks (to the solver's tolerance)."""
    sw = _sweep(engine="fused", grid={"params.C1": [50.0, 100.0]})
    rows = _rows(sw)
    assert [r["engine"] for r in rows] == ["fused ensemble"] * 2
    nets = [_document_with_C1(sw, v).network for v in (50.0, 100.0)]
    edited = simulate_batch(nets, **SIM).metrics
    alone = [base[1].run(engine="fused", params={"C1": v}, **SIM).metrics
             for v in (50.0, 100.0)]
    for row, e, a in zip(rows, edited, alone):
        for k in KEYS:
            assert row["metrics"][k] == pytest.approx(a[k], rel=1e-12,
                                                      abs=1e-14)
            assert row["metrics"][k] == pytest.approx(e[k], rel=1e-4,
                                                      abs=1e-6)


def test_batch_params_are_the_per_run_names(base):
    net = base[1].network
    got = batch_params([net, net], [{"C1": 5.0}, {"A2_tau1": 0.03,
                                                   "c": 0.2}])
    want = {f"R0A{i}_C1": 5.0 for i in range(1, 5)}
    want.update({"R1A2_tau1": 0.03}, **{f"R1A{i}_c": 0.2
                                        for i in range(1, 5)})
    assert got == want
    with pytest.raises(masndo.errors.SettingsError) as err:
        batch_params([net, net, net], [{"C9": 1.0}, {"A7_C1": 1.0},
                                       {"C1": 1.0, "A2_C1": 2.0}])
    probs = err.value.problems
    assert len(probs) == 3
    assert probs[0].startswith("run 0: 'C9' is not a parameter of this loop")
    assert probs[1].startswith("run 1: 'A7_C1' is not a parameter of this "
                               "loop")
    assert probs[2] == ("run 2: 'C1' (every agent) and ['A2_C1'] (one agent) "
                        "are both given; give one of the two")


def test_unknown_and_conflicting_names_are_refused_before_any_run():
    with pytest.raises(SweepError) as err:
        _sweep(grid={"params.C3": [1.0, 2.0], "params.A9_tau1": [0.1],
                     "params.A1_C2": [3.0], "defaults.C.1": [4.0]},
               zip={"params.C2": [5.0]},
               random={"params.Tau1": {"uniform": [0.01, 0.02]}})
    probs = err.value.problems
    text = str(err.value)
    assert text.startswith("gains.toml: invalid sweep file (6 problems)")
    assert len(probs) == 6
    assert probs[0].startswith("`grid.params.C3` is not a parameter of the "
                               "loop of 'paper'")
    assert "did you mean `C1` or `C2`?" in probs[0]
    assert probs[1].startswith("`grid.params.A9_tau1` is not a parameter")
    assert "did you mean `A1_tau1`" in probs[1]
    assert probs[2].startswith("`random.params.Tau1` is not a parameter")
    assert "did you mean `tau1`?" in probs[2]
    # A1's C2 by two names; and the document's C^2 under both
    assert probs[3] == (
        "`zip.params.C2` and `grid.params.A1_C2` set the same loop "
        "parameter (C2 of A1); set it in one place, by one name (scale, "
        "shift or perturb may vary around a grid or zip value of the same "
        "path)")
    assert probs[4].startswith("`grid.params.A1_C2` and `grid.defaults.C.1`"
                               " set the same value (C2 of A1: the "
                               "document's, and the loop parameter over it)")
    assert probs[5].startswith("`zip.params.C2` and `grid.defaults.C.1` set "
                               "the same value (C2 of every agent")


def test_bad_values_are_refused_before_any_run():
    with pytest.raises(SweepError) as err:
        _sweep(grid={"params.tau1": [0.02, -0.01],
                     "params.A3_C1": [[1.0, 2.0, 3.0]]})
    probs = err.value.problems
    assert str(err.value).startswith("gains.toml: invalid sweep file (5 "
                                     "problems)")
    assert probs[0] == (
        "in every run (2), draw 0, the scenario: agent A3: "
        "`params['A3_C1']` must be a scalar, a length-2 vector or a (2, 2) "
        "matrix, not of shape (3,); found [1.0, 2.0, 3.0]")
    for k, agent in enumerate(("A1", "A2", "A3", "A4"), start=1):
        assert probs[k].endswith(f"agent {agent}: `params['tau1']` must be "
                                 f"> 0 (every entry); found -0.01")
        assert '"params.tau1": -0.01' in probs[k]


def _stream(seed, draw, path):
    """The draws of `path` (the documented seeding: sweep seed, draw, a
    hash of the path)."""
    h = hashlib.sha256(json.dumps(path, sort_keys=True).encode())
    return np.random.default_rng(np.random.SeedSequence(
        [seed, draw, int(h.hexdigest()[:12], 16)]))


def test_random_params_are_reproducible_by_seed():
    rnd = {"params.c": {"scale": [0.5, 1.5]},
           "params.A2_tau1": {"uniform": [0.01, 0.03]},
           "params.C1": {"shift": [-5.0, 5.0]}}
    grid = {"params.C1": [50.0, 100.0]}
    a = _sweep(grid=grid, random=copy.deepcopy(rnd), seed=7, draws=2)
    b = _sweep(grid=grid, random=copy.deepcopy(rnd), seed=7, draws=2)
    c = _sweep(grid=grid, random=copy.deepcopy(rnd), seed=8, draws=2)
    ins = [r.inputs(a)[1:] for r in a.runs()]
    assert ins == [r.inputs(b)[1:] for r in b.runs()]
    assert [r.run_id for r in a.runs()] == [r.run_id for r in b.runs()]
    assert ins != [r.inputs(c)[1:] for r in c.runs()]
    assert {r.run_id for r in a.runs()}.isdisjoint(r.run_id
                                                   for r in c.runs())
    for run, (drawn, params) in zip(a.runs(), ins):
        c0 = 0.1 * _stream(7, run.draw, "params.c").uniform(0.5, 1.5)
        tau = _stream(7, run.draw, "params.A2_tau1").uniform(0.01, 0.03)
        s = _stream(7, run.draw, "params.C1").uniform(-5.0, 5.0)
        C1 = run.params["params.C1"] + s
        assert drawn["params.c"] == pytest.approx([c0] * 4, rel=1e-15)
        assert drawn["params.A2_tau1"] == [tau]
        assert params["A2_tau1"] == tau
        for i in range(1, 5):
            assert params[f"A{i}_c"] == pytest.approx(c0, rel=1e-15)
            np.testing.assert_allclose(params[f"A{i}_C1"],
                                       [[C1, 0.0], [0.0, C1]], rtol=1e-15)
        assert "C1" not in params and "c" not in params
    # common random numbers: draw k is the same at every grid point
    assert ins[0][0]["params.c"] == ins[2][0]["params.c"]


def test_the_identity_hash_includes_the_values():
    ids = {v: _sweep(grid={"params.C1": [v]}).runs()[0].run_id
           for v in (50.0, 60.0)}
    assert ids[50.0] != ids[60.0]
    assert _sweep(grid={"params.C1": [50.0]}).runs()[0].run_id == ids[50.0]
    assert _sweep(grid={"params.A1_C1": [50.0]}).runs()[0].run_id not in \
        ids.values()
    one = _sweep(grid={"params.C1": [50.0]})
    doc, _ = one.runs()[0].document(one)
    assert doc["defaults"]["C"] == one.base["defaults"]["C"]   # unchanged


def test_monte_carlo_names_its_gain_draws(base):
    sc = base[1]
    nets, draws = monte_carlo(sc, 2, seed=3, gain=0.1)
    for net, d in zip(nets, draws):
        assert sorted(d["gain"]) == sorted(
            f"A{i}_C{q}" for i in range(1, 5) for q in (1, 2))
        for i, name in enumerate(net.names):
            got = net.parameter_values(i)
            want = sc.network.parameter_values(i)
            for q in (1, 2):
                f = d["gain"][f"{name}_C{q}"]
                assert 0.9 <= f <= 1.1
                np.testing.assert_array_equal(got[f"C{q}"],
                                              want[f"C{q}"] * f)
    # the numbers of the draws are those of the documented stream: per
    # run and agent, amplitude and phase factors, x0, then the gains
    rng = np.random.default_rng(3)
    for ag in sc.network.agents:
        for level in ag.disturbance:
            for sig in level:
                rng.uniform(-1, 1, size=2 * len(sig.terms))
        rng.normal(size=ag.x0.size)
        g = 1 + 0.1 * rng.uniform(-1, 1, size=len(ag.C))
    assert [draws[0]["gain"]["A4_C1"], draws[0]["gain"]["A4_C2"]] == \
        g.tolist()


def test_a_sweep_varies_u_max_and_communication(tmp_path):
    """A grid over ``defaults.u_max`` and ``communication.delay`` on a
    sampled scenario without a [communication] table: each run is the
    scenario with those values written in by hand, run directly (the
    same metrics bit for bit; bounded inputs, the delay changes the run);
    without [sampling] the table is refused before any run."""
    import re
    from masndo.studies.sweeps import load_sweep
    text = re.sub(r"(?m)^horizon = .*$", "horizon = 0.2",
                  _paper_toml().read_text())
    text = re.sub(r"(?m)^t_after = .*$", "t_after = 0.1", text)
    (tmp_path / "sc.toml").write_text(text + "\n[sampling]\nstep = 0.005\n")
    (tmp_path / "plain.toml").write_text(text)
    grid = ('[grid]\n"defaults.u_max" = [1.0, 2.0]\n'
            '"communication.delay" = [0, 2]\n')
    (tmp_path / "sw.toml").write_text(
        f'[sweep]\nscenario = "sc.toml"\n\n{grid}')
    sw = load_sweep(tmp_path / "sw.toml")
    rows = {tuple(r["params"].values()): r for r in _rows(sw)}
    assert len(rows) == 4 and all(r["status"] == "done"
                                  for r in rows.values())
    base = _toml_load(tmp_path / "sc.toml")
    for (u_max, d), row in rows.items():
        doc = copy.deepcopy(base)
        doc["defaults"]["u_max"] = u_max
        doc["communication"] = {"delay": d}
        sc = parse_scenario(doc, base_dir=tmp_path)
        assert sc.communication.delay == d
        assert all(list(a.u_max) == [u_max, u_max]
                   for a in sc.network.agents)
        want = sc.run().metrics
        for k in KEYS:
            assert row["metrics"][k] == want[k], (u_max, d, k)
        assert row["metrics"]["u_max_after"] <= u_max
    for u_max in (1.0, 2.0):        # z1 reads the delayed neighbours
        assert abs(rows[(u_max, 0)]["metrics"]["consensus_error_max_after"]
                   - rows[(u_max, 2)]["metrics"][
                       "consensus_error_max_after"]) > 1e-6
    (tmp_path / "sw.toml").write_text(
        f'[sweep]\nscenario = "plain.toml"\n\n{grid}')
    with pytest.raises(SweepError, match=r"needs a \[sampling\] table"):
        load_sweep(tmp_path / "sw.toml")


def _paper_toml():
    from pathlib import Path
    return Path(masndo.__file__).resolve().parent / "scenarios" / \
        "paper.toml"


def _toml_load(path):
    import tomllib
    with open(path, "rb") as f:
        return tomllib.load(f)
