"""The ensemble integrator (`masndo.fast.compiled.ensemble`) and the Monte
Carlo and sweeps on it.

Oracles: each run's single run (``FusedLoop(network).simulate`` of the
network `monte_carlo` builds for it, an independent route from the draws
to the loop), the random numbers drawn one call per number as
`monte_carlo` drew them before it drew arrays, and the sweep's rows run
one by one (`execute._one`).  The paper structure, 2 s horizons: one
compiled module for the whole file."""

import numpy as np
import pytest

from masndo.errors import SettingsError, SimulationError
from masndo.fast.batch import monte_carlo, run_monte_carlo
from masndo.fast.compiled import _pack
from masndo.fast.compiled.ensemble import Ensemble, simulate_ensemble
from masndo.fast.fused import FusedLoop
from masndo.loop.metrics import METRIC_KEYS

SIM = {"horizon": 2.0, "t_after": 1.0}
RUNS, SEED, GAIN = 8, 4, 0.1

#: gains that stop the loop's run on the watchdog (tests/test_blowup.py)
BLOW_UP = {"C1": 1e6, "C2": 1e6, "tau1": 1.0}


@pytest.fixture(scope="module")
def mc(paper_scenario):
    """The ensemble's Monte Carlo and `monte_carlo`'s networks, same
    seed."""
    res = run_monte_carlo(paper_scenario, RUNS, seed=SEED, gain=GAIN, **SIM)
    nets, draws = monte_carlo(paper_scenario, RUNS, seed=SEED, gain=GAIN)
    return res, nets, draws


@pytest.fixture(scope="module")
def singles(mc):
    """Each run of the Monte Carlo simulated alone from its network."""
    return [FusedLoop(net).simulate(**SIM) for net in mc[1]]


def _same_metrics(got, want):
    for k in METRIC_KEYS:
        if want[k] is None:
            assert got[k] is None, k
        else:
            assert got[k] == pytest.approx(want[k], rel=1e-12, abs=1e-15), k


def _draws_one_by_one(scenario, runs, seed, amplitude=0.2, phase=np.pi,
                      x0=0.05, gain=0.0):
    """`monte_carlo`'s numbers as it drew them before: one call per
    number, in its loop order."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(runs):
        per = []
        for ag in scenario.network.agents:
            amp, ph = [], []
            for level in ag.disturbance:
                for sig in level:
                    for t in sig.terms:
                        amp.append(t.amplitude * (1 + amplitude *
                                                  rng.uniform(-1, 1)))
                        ph.append(t.phase + phase * rng.uniform(-1, 1))
            dx = x0 * rng.normal(size=ag.x0.size)
            g = 1 + gain * rng.uniform(-1, 1, size=len(ag.C))
            per.append((amp, ph, dx, g))
        out.append(per)
    return out


def test_the_draws_are_those_drawn_one_number_at_a_time(paper_scenario, mc):
    """Same seed, same numbers: the networks' disturbances, initial states
    and gains, and the draws' records of the ensemble and of
    `monte_carlo`."""
    res, nets, draws = mc
    assert res.draws == draws
    ref = _draws_one_by_one(paper_scenario, RUNS, SEED, gain=GAIN)
    for r, (net, per) in enumerate(zip(nets, ref)):
        assert draws[r]["run"] == r
        for i, (ag, base, (amp, ph, dx, g)) in enumerate(zip(
                net.agents, paper_scenario.network.agents, per)):
            terms = [t for lv in ag.disturbance for sig in lv
                     for t in sig.terms]
            assert [t.amplitude for t in terms] == amp
            assert [t.phase for t in terms] == ph
            assert np.array_equal(ag.x0, base.x0 + dx)
            assert draws[r]["x0"][i] == dx.tolist()
            for q, (c, c0) in enumerate(zip(ag.C, base.C)):
                assert np.array_equal(c, c0 * g[q])
                assert draws[r]["gain"][f"A{i + 1}_C{q + 1}"] == g[q]


def test_each_run_is_its_single_run(mc, singles):
    """Metrics to 1e-12 (they are the same steps: the final states, the
    evaluation and step counts are equal exactly), the runs' numbers
    derived from the draws (checked there against run 0's network)."""
    res, nets, _ = mc
    assert res.settings["engine"] == "fused ensemble"
    assert res.settings["derived_from"] == "draws"
    assert res.status == ["done"] * RUNS and res.errors == [None] * RUNS
    for r, single in enumerate(singles):
        _same_metrics(res.metrics[r], single.metrics)
        assert res.metrics[r]["t_after"] == SIM["t_after"]
        np.testing.assert_allclose(res.final_states[r],
                                   single.response.states[:, -1],
                                   rtol=1e-12, atol=1e-14)
        assert res.nfev[r] == single.settings["rhs_evaluations"]
        assert res.steps[r] == single.settings["steps"]
        assert res.t_stop[r] == SIM["horizon"]
    # the runs differ: each has its own draws (and its own step sizes)
    assert len(set(res.nfev.tolist())) > 1
    assert res.settings["rhs_evaluations"] == res.nfev.sum()


def test_the_derived_arguments_are_the_networks_loops(mc):
    """Every run's arguments and initial state derived from the draws on
    one loop are those of the loop of its network, exactly."""
    from masndo.fast.batch import _drawn_runs, _draw
    res, nets, _ = mc
    from masndo import load_scenario
    sc = load_scenario("paper")
    ens = Ensemble(FusedLoop(sc.network))
    args, X0s, _ = _drawn_runs(ens, sc.network, _draw(
        sc.network, RUNS, SEED, 0.2, np.pi, 0.05, GAIN), 0.2, np.pi)
    for r, net in enumerate(nets):
        f = FusedLoop(net)
        assert np.array_equal(X0s[r], f.initial_state())
        ref = _pack(f)
        assert args[r][0] is not args[0][0] or r == 0   # own scratch
        for a, b in zip(_flat(args[r][1:]), _flat(ref[1:])):
            assert a.shape == b.shape and np.array_equal(a, b)


def _flat(t):
    out = []
    for v in t:
        out += _flat(v) if isinstance(v, tuple) else [np.asarray(v)]
    return out


def test_threads_do_not_change_a_run(paper_scenario, mc):
    """The same runs on one and on two threads: equal bit for bit."""
    res = mc[0]
    two = run_monte_carlo(paper_scenario, RUNS, seed=SEED, gain=GAIN,
                          threads=2, **SIM)
    one = run_monte_carlo(paper_scenario, RUNS, seed=SEED, gain=GAIN,
                          threads=1, **SIM)
    assert (one.settings["threads"], two.settings["threads"]) == (1, 2)
    for other in (one, two):
        assert np.array_equal(other.final_states, res.final_states)
        assert other.metrics == res.metrics


def test_a_failing_run_reports_its_own_error(paper_scenario, singles, mc):
    """Run 1 has gains the watchdog stops; it fails with the error its
    single run raises (its name for the loop's), at the same time, and the
    runs around it are their single runs."""
    net = mc[1][0]
    loops = [FusedLoop(net), FusedLoop(net, params=BLOW_UP), FusedLoop(net)]
    res = simulate_ensemble(loops, **SIM)
    assert res.status == ["done", "failed", "done"]
    assert res.failed() == [1]
    with pytest.raises(SimulationError) as alone:
        FusedLoop(net, params=BLOW_UP).simulate(**SIM)
    err = res.errors[1]
    assert isinstance(err, SimulationError)
    assert str(err) == str(alone.value).replace("the closed loop", "run 1")
    assert err.time == alone.value.time and 0 < err.time < SIM["horizon"]
    assert res.t_stop[1] == err.time
    assert all(v is None for k, v in res.metrics[1].items() if k in
               METRIC_KEYS)
    assert np.isnan(res.column("tracking_error_max_after")[1])
    for r in (0, 2):
        assert res.errors[r] is None
        _same_metrics(res.metrics[r], singles[0].metrics)
    # a run that starts beyond max_state is refused before its first step
    far = FusedLoop(net.with_agents([a if i else _moved(a) for i, a in
                                     enumerate(net.agents)]))
    res = simulate_ensemble([loops[0], far], **SIM)
    assert res.status == ["done", "failed"]
    assert "run 1 starts beyond max_state" in str(res.errors[1])
    assert res.nfev[1] == 0


def _moved(agent):
    import dataclasses
    return dataclasses.replace(agent, x0=agent.x0 + 5e6)


def test_loops_of_two_structures_run_as_two_ensembles(mc, singles):
    """A ring of 6 paper followers between two paper loops: the same
    module, another state layout; grouped, each run its single run, in
    the given order."""
    from masndo.fast.generators import large_network
    ring = large_network(6, graph="ring", seed=0, pinned_agents=2,
                         spacing="even")
    loops = [FusedLoop(mc[1][0]), FusedLoop(ring), FusedLoop(mc[1][1])]
    res = simulate_ensemble(loops, **SIM)
    assert res.settings["structures"] == 2 and len(res) == 3
    alone = FusedLoop(ring).simulate(**SIM)
    for r, want in ((0, singles[0]), (1, alone), (2, singles[1])):
        _same_metrics(res.metrics[r], want.metrics)
        assert np.array_equal(res.final_states[r],
                              want.response.states[:, -1])
        assert res.nfev[r] == want.settings["rhs_evaluations"]
    assert res.settings["rhs_evaluations"] == res.nfev.sum()


def test_what_cannot_be_an_ensemble_is_refused(paper_scenario):
    """Another method, the numpy backend, a switching graph: refused
    before the first step, naming the rule (`simulate_batch` runs them)."""
    net = paper_scenario.network
    ens = Ensemble(FusedLoop(net))
    X0 = ens.fused.initial_state()[None]
    with pytest.raises(SettingsError, match="compiled RK45.*simulate_batch"):
        ens.simulate([_pack(ens.fused)], X0, method="DOP853", **SIM)
    with pytest.raises(SettingsError, match="'numpy' backend"):
        simulate_ensemble([FusedLoop(net, backend="numpy")], **SIM)
    from masndo.loop.schedule import Schedule
    A = net.topology.A
    sched = Schedule.from_graphs([0.0, 1.0], [A, A],
                                 pinning=[net.topology.h, net.topology.h],
                                 names=net.names)
    switching = net.__class__(sched, net.agents, net.leader,
                              protocol=net.protocol_spec,
                              use_ndo=net.use_ndo)
    with pytest.raises(SettingsError, match="switching graph"):
        Ensemble(FusedLoop(switching))
    with pytest.raises(SettingsError, match="empty"):
        simulate_ensemble([])


def test_a_sweep_task_on_the_fused_path_gives_the_single_runs_rows(
        tmp_path):
    """A task of a sweep of gains (and a run that starts beyond
    max_state): one ensemble, whose rows are the rows of the runs one by
    one (`execute._one`), errors included."""
    from masndo.studies.sweeps import parse_sweep
    from masndo.studies.sweeps.execute import _one, _spec, run_tasks
    sw = parse_sweep({
        "sweep": {"scenario": "paper", "engine": "fused", "batch": 3},
        "simulation": dict(SIM),
        "grid": {"params.C1": [60.0, 100.0]},
        "zip": {"agents.A3.x0.1": [0.2, 5e6]}}, origin="gains.toml")
    specs = [_spec(sw, r, False) for r in sw.runs()]
    assert len(specs) == 4
    _, rows, _ = run_tasks("t", specs)
    assert {r["engine"] for r in rows} == {"fused ensemble"}
    for row, spec in zip(rows, specs):
        alone, _ = _one(spec)
        assert row["status"] == alone["status"]
        assert row["error"] == alone["error"]
        assert row["metrics"].keys() == alone["metrics"].keys()
        if row["status"] == "done":
            _same_metrics(row["metrics"], alone["metrics"])
    assert [r["status"] for r in rows].count("failed") == 2


def test_a_sampled_sweep_task_runs_one_by_one(tmp_path):
    """A task of engine "fused" on a [sampling] scenario (the sweep file
    refuses it, a spec built by hand does not): the task is not a
    (continuous) ensemble; its rows are the runs alone (`execute._one`,
    the sampled loop)."""
    from pathlib import Path
    import masndo
    from masndo.studies.sweeps import load_sweep
    from masndo.studies.sweeps.execute import _one, _spec, run_tasks
    paper = Path(masndo.__file__).resolve().parent / "scenarios" / \
        "paper.toml"
    (tmp_path / "sc.toml").write_text(
        paper.read_text() + "\n[sampling]\nstep = 0.01\n")
    (tmp_path / "sw.toml").write_text(
        '[sweep]\nscenario = "sc.toml"\nbatch = 2\n'
        '[simulation]\nhorizon = 0.3\nt_after = 0.1\n'
        '[grid]\n"params.C1" = [60.0, 100.0]\n')
    sw = load_sweep(tmp_path / "sw.toml")
    specs = [dict(_spec(sw, r, False), engine="fused") for r in sw.runs()]
    assert len(specs) == 2
    _, rows, _ = run_tasks("t", specs)
    assert "fused ensemble" not in {r["engine"] for r in rows}
    for row, spec in zip(rows, specs):
        alone, _ = _one(spec)
        assert row["status"] == alone["status"] == "done"
        assert row["engine"] == alone["engine"]
        assert row["metrics"] == alone["metrics"]


def test_a_sampled_monte_carlo_is_refused(paper_scenario):
    """run_monte_carlo is the continuous loop's: [sampling] and
    [communication] are refused before the first step, by name."""
    sampled = paper_scenario.with_options(step=0.01)
    with pytest.raises(SettingsError, match=r"\[sampling\] table.*remove"):
        run_monte_carlo(sampled, 2, seed=SEED, **SIM)
    delayed = paper_scenario.with_options(step=0.01,
                                          communication={"delay": 1})
    with pytest.raises(SettingsError,
                       match=r"\[sampling\] and a \[communication\]"):
        run_monte_carlo(delayed, 2, seed=SEED, **SIM)


@pytest.mark.parametrize("params", [{"C1": 80.0}, {"A2_C2": 30.0}])
def test_a_monte_carlo_with_params_is_each_run_with_them(paper_scenario,
                                                         mc, params):
    """``params`` on the ensemble and on the fused batch (method DOP853):
    each run's metrics are its network's loop with those params alone."""
    nets = mc[1][:2]
    res = run_monte_carlo(paper_scenario, 2, seed=SEED, gain=GAIN,
                          params=params, **SIM)
    bat = run_monte_carlo(paper_scenario, 2, seed=SEED, gain=GAIN,
                          params=params, method="DOP853", rtol=1e-9,
                          atol=1e-11, **SIM)
    assert res.settings["engine"] == "fused ensemble"
    assert bat.settings["engine"] == "fused batch"
    for r, net in enumerate(nets):
        want = FusedLoop(net, params=params).simulate(**SIM)
        _same_metrics(res.metrics[r], want.metrics)
        tight = FusedLoop(net, params=params).simulate(
            method="DOP853", rtol=1e-9, atol=1e-11, **SIM)
        for k in ("tracking_error_max_after", "ndo_error_rms_after"):
            assert bat.metrics[r][k] == pytest.approx(tight.metrics[k],
                                                      rel=1e-5), k
    plain = run_monte_carlo(paper_scenario, 2, seed=SEED, gain=GAIN, **SIM)
    assert res.metrics[0]["tracking_error_max_after"] != \
        plain.metrics[0]["tracking_error_max_after"]


def test_a_nan_initial_state_is_refused_as_the_run_alone(paper_scenario):
    """A NaN in a run's initial state: the single run's DimensionError,
    naming the run, before the first step; the threads reported are the
    ones that ran (never more than the runs)."""
    from masndo.errors import DimensionError
    ens = Ensemble(FusedLoop(paper_scenario.network))
    X0 = ens.fused.initial_state()
    bad = X0.copy()
    bad[3] = np.nan
    with pytest.raises(DimensionError) as alone:
        ens.fused.simulate(X0=bad, **SIM)
    args = [_pack(ens.fused)] * 2
    with pytest.raises(DimensionError) as got:
        ens.simulate(args, np.stack([X0, bad]), names=["a", "b"], **SIM)
    assert str(got.value) == f"b: {alone.value}"
    one = ens.simulate(args[:1], X0[None], threads=64, horizon=0.1,
                       t_after=0.0)
    assert one.settings["threads"] == 1
