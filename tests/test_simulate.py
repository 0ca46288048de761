"""Simulation: blow-ups end with an error naming the time; saving writes
timeseries.csv and metrics.json, all or nothing; the metrics agree with a
direct numpy computation from the saved CSV."""

import json
import os

import numpy as np
import pytest
import sympy as sp

import masndo
from masndo import SimulationError
from masndo.errors import DimensionError, SettingsError
from masndo.blocks import SumOfSinusoids
from masndo.models import StrictFeedbackModel


class CubicUncertainty(StrictFeedbackModel):
    """n = 2, m = s = 1, nominal F = 0, G = 1, and an unmodelled
    DeltaF^1 = k (x^1)^3 that no controller sees (not registered)."""

    name = "cubic_test"
    n, m, s = 2, 1, 1
    description = "x' = k x^3 + x2, x2' = u"
    parameters = {"k": 5.0}

    def equations(self, x, p):
        z = sp.Matrix([0])
        return ([z, z], [sp.eye(1), sp.eye(1)],
                [sp.Matrix([p["k"] * x[0][0] ** 3]), z])


def cubic_network(x0=2.0, k=5.0):
    agent = masndo.Agent(CubicUncertainty(), x0=[x0, 0.0], C=[1.0, 1.0],
                         params={"k": k})
    return masndo.Network([[0.0]], [agent], [SumOfSinusoids()],
                          pinning=[1.0])


# -- blow-up ------------------------------------------------------------------

@pytest.mark.parametrize("max_state", [1e6, 1e300])
def test_finite_time_blow_up_raises_naming_the_time(max_state):
    """dx/dt = 5 x^3 from x(0) = 2 escapes at t* = 1 / (2 * 5 * 2^2) =
    0.025 s (the bounded control terms barely matter in 25 ms).  With the
    default max_state the watch stops the run; with max_state = 1e300 the
    solver fails first; either way the error names the time."""
    with pytest.raises(SimulationError) as info:
        masndo.simulate(cubic_network(), horizon=1.0, dt=0.01,
                        max_state=max_state)
    err = info.value
    assert isinstance(err, RuntimeError)
    assert err.time == pytest.approx(0.025, abs=1e-3)
    assert f"t = {err.time:.6g} s" in str(err)


def test_a_stable_run_of_the_same_model_does_not_raise():
    """The same loop from a small x(0) is fine: the error above is the
    blow-up, not the model."""
    r = masndo.simulate(cubic_network(x0=0.05, k=0.5), horizon=0.5, dt=0.05,
                        t_after=0.2)
    assert np.all(np.isfinite(np.asarray(r.response.outputs)))
    assert r.time[-1] == 0.5


@pytest.mark.parametrize("kw, match", [
    (dict(method="Euler"), "method"),
    (dict(dt=2.0, horizon=1.0), "dt"),
    (dict(rtol=0.0), "rtol"),
    (dict(horizon=float("nan")), "horizon"),
])
def test_bad_simulation_settings_are_refused(kw, match):
    with pytest.raises(SettingsError, match=match):
        masndo.simulate(cubic_network(), **kw)


def test_every_bad_setting_is_listed_at_once():
    """One error names each bad setting (not the first only); numeric
    strings and booleans are not numbers."""
    with pytest.raises(SettingsError) as info:
        masndo.simulate(cubic_network(), horizon="20", dt=True, method="X",
                        rtol=-1.0, atol=float("inf"), t_after=-1.0,
                        max_state=0.0, max_steps=2.5, progress="yes")
    assert isinstance(info.value, ValueError)
    assert len(info.value.problems) == 9
    # one format (masndo.problems): `<name>` <rule>; found <as written>
    for name, given in [("horizon", "'20'"), ("dt", "true"),
                        ("method", "'X'"), ("rtol", "-1.0"),
                        ("atol", "inf"), ("t_after", "-1.0"),
                        ("max_state", "0.0"), ("max_steps", "2.5"),
                        ("progress", "'yes'")]:
        assert sum(p.startswith(f"`{name}` ") and f"; found {given}" in p
                   for p in info.value.problems) == 1, name
    text = str(info.value)
    assert "`horizon` must be a number > 0, not a string; found '20'; " \
        "write 20 without quotes" in text
    assert "`t_after` must be a number >= 0; found -1.0" in text
    assert "got " not in text


def test_the_entry_points_take_one_set_of_keywords():
    """simulate, FusedLoop.simulate, simulate_batch and Scenario.run (its
    keywords, through SIMULATION_DEFAULTS) take the same simulation
    keywords with the same defaults."""
    import inspect
    from masndo.fast.batch import simulate_batch
    from masndo.fast.fused import FusedLoop
    from masndo.loop.simulate import SIMULATION_DEFAULTS, check_settings

    def defaults(fn, skip=()):
        return {k: p.default for k, p in
                inspect.signature(fn).parameters.items()
                if p.default is not inspect.Parameter.empty
                and k not in skip}
    # every entry point also takes `params` (the loop's gains and model
    # parameters by python-control's names), default None
    entry_points = {"simulate": (masndo.simulate, ()),
                    "FusedLoop.simulate": (FusedLoop.simulate, ()),
                    "simulate_batch": (simulate_batch,
                                       ("draws", "per_run_tolerance")),
                    "Scenario.run": (masndo.Scenario.run, ())}
    for name, (fn, extra) in entry_points.items():
        assert inspect.signature(fn).parameters["params"].default is None, \
            name
    for name in ("simulate", "FusedLoop.simulate", "simulate_batch"):
        fn, extra = entry_points[name]
        assert defaults(fn, skip=extra + ("params",)) == \
            SIMULATION_DEFAULTS, name
    assert set(inspect.signature(FusedLoop).parameters) >= {"params"}
    checked = defaults(check_settings)
    assert checked == {k: v for k, v in SIMULATION_DEFAULTS.items()
                       if k not in ("X0", "U")}
    assert inspect.signature(masndo.Scenario.run).parameters[
        "progress"].default is False


def test_entry_points_refuse_what_they_cannot_honour(paper_scenario):
    from masndo.fast.batch import simulate_batch
    from masndo.fast.fused import FusedLoop
    with pytest.raises(SettingsError, match="FusedLoop.simulate cannot "
                       "honour `U`: the fused loop has no inputs"):
        FusedLoop(paper_scenario.network).simulate(horizon=0.1, U=1.0)
    with pytest.raises(SettingsError, match="simulate_batch cannot honour "
                       "`X0`, `U`"):
        simulate_batch([paper_scenario.network], horizon=0.1, X0=[0.0],
                       U=[1.0])
    with pytest.raises(SettingsError, match="needs.*engine|give engine="):
        paper_scenario.run(X0=np.zeros(3))
    with pytest.raises(SettingsError, match="unknown setting.*'h'"):
        paper_scenario.run(h=0.1)
    with pytest.raises(SettingsError, match="`max_steps`"):
        paper_scenario.run(engine="fused", max_steps=-1)


@pytest.mark.parametrize("X0", [np.zeros(3), [0.1, 0, 0, np.nan, 0]],
                         ids=["short", "nan"])
def test_a_bad_initial_state_is_refused(X0):
    """python-control pads a short initial state with zeros; simulate must
    refuse it (this loop has 5 states: x^1, x^2, eta^1, eta^2, abar^1)."""
    loop = cubic_network().closed_loop()
    assert loop.system.nstates == 5
    with pytest.raises(DimensionError, match="`X0`"):
        masndo.simulate(loop, horizon=0.1, dt=0.05, t_after=0.05, X0=X0)


# -- saving -------------------------------------------------------------------

COLUMNS = ["t", "A1.y[0]", "A1.x2[1]", "A1.u[0]", "A1.Dhat1[0]", "A1.D1[0]",
           "A1.z1[0]", "A1.e[0]", "yr[0]"]


def read_csv(path):
    with open(path) as f:
        header = f.readline().strip().split(",")
    data = np.loadtxt(path, delimiter=",", skiprows=1)
    return header, data


def test_save_writes_timeseries_and_metrics(short_run, tmp_path):
    r = short_run
    out = r.save(tmp_path / "run")
    assert sorted(os.listdir(out)) == ["metrics.json", "timeseries.csv"]
    header, data = read_csv(os.path.join(out, "timeseries.csv"))
    for col in COLUMNS:
        assert col in header, col
    assert header[0] == "t" and len(set(header)) == len(header)
    assert data.shape == (len(r.time), len(header))
    np.testing.assert_allclose(data[:, 0], r.time, rtol=1e-10)
    k = header.index("A3.x2[1]")
    np.testing.assert_allclose(data[:, k], np.asarray(r.signal("A3_x2[1]")),
                               rtol=1e-9, atol=1e-12)
    with open(os.path.join(out, "metrics.json")) as f:
        metrics = json.load(f)
    for key in ("tracking_error_max_after", "consensus_error_max_after",
                "settling_time_1pct", "u_max_after", "ndo_error_rms_after",
                "t_after"):
        assert key in metrics, key
    assert metrics["t_after"] == 3.0


def test_metrics_agree_with_numpy_from_the_csv(short_run, tmp_path):
    r = short_run
    out = r.save(tmp_path / "run")
    header, data = read_csv(os.path.join(out, "timeseries.csv"))
    with open(os.path.join(out, "metrics.json")) as f:
        metrics = json.load(f)
    t = data[:, 0]
    cols = lambda pred: data[:, [k for k, h in enumerate(header)   # noqa
                                 if pred(h)]]
    agents = ["A1", "A2", "A3", "A4"]
    e = cols(lambda h: any(h.startswith(f"{a}.e[") for a in agents))
    z = cols(lambda h: any(h.startswith(f"{a}.z1[") for a in agents))
    u = cols(lambda h: any(h.startswith(f"{a}.u[") for a in agents))
    assert e.shape[1] == z.shape[1] == u.shape[1] == 8
    err = np.hstack([
        data[:, header.index(f"{a}.D{q}[{l}]")]
        [:, None] - data[:, header.index(f"{a}.Dhat{q}[{l}]")][:, None]
        for a in agents for q in (1, 2) for l in (0, 1)])
    after = t >= 3.0
    # settling: the earliest output time after which every |e_il| <= 0.01
    settle = None
    for k in range(len(t) - 1, -1, -1):
        if np.any(np.abs(e[k]) > 0.01):
            break
        settle = t[k]
    want = {
        "tracking_error_max_after": np.abs(e[after]).max(),
        "consensus_error_max_after": np.abs(z[after]).max(),
        "u_max_after": np.abs(u[after]).max(),
        "ndo_error_rms_after": np.sqrt(np.mean(err[after] ** 2)),
    }
    for key, val in want.items():
        assert metrics[key] == pytest.approx(val, rel=1e-7), key
    assert metrics["settling_time_1pct"] == pytest.approx(settle, abs=1e-9)
    assert 0 < settle < 3.0


def test_a_failed_save_leaves_nothing(tmp_path):
    r = masndo.simulate(cubic_network(x0=0.05, k=0.5), horizon=0.2, dt=0.05,
                        t_after=0.1)
    target = tmp_path / "run"
    with pytest.raises(TypeError):             # not JSON serialisable
        r.save(target, extra_metrics={"bad": object()})
    assert not target.exists()
    assert os.listdir(tmp_path) == []          # no temporary directory left


def test_a_failed_save_keeps_the_previous_run(tmp_path):
    r = masndo.simulate(cubic_network(x0=0.05, k=0.5), horizon=0.2, dt=0.05,
                        t_after=0.1)
    target = r.save(tmp_path / "run")
    before = {n: open(os.path.join(target, n)).read()
              for n in os.listdir(target)}
    with pytest.raises(TypeError):
        r.save(target, extra_metrics={"bad": {1, 2}})
    after = {n: open(os.path.join(target, n)).read()
             for n in os.listdir(target)}
    assert after == before
    assert sorted(os.listdir(tmp_path)) == ["run"]
