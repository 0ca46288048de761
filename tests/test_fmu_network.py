"""The whole-network FMU (`masndo.fmu.export_network_fmu`): the closed loop
of a scenario printed to C from the protocol's definition.

Oracles: the interconnect's ``system.dynamics`` / ``system.output`` and
``ClosedLoop.initial_state`` (the python-control blocks), and
`masndo.simulate` of the same scenario.

- right-hand sides and outputs at random points: 1e-12 relative
  (``|a - b| <= 1e-12 (1 + |b|)``);
- Model Exchange, fmpy's CVode at ``relative_tolerance = 1e-12`` against
  masndo's DOP853 at ``rtol = 1e-12, atol = 1e-12``, 2 s of the paper
  scenario at 0.01 s: every output within 1e-6 (absolute; u reaches ~190);
- Co-Simulation at a 1 ms communication step, ``cs_step = 1e-3``: every
  output within 1.2 times the Richardson estimate of RK4's global error,
  ``16/15 max |y(h) - y(h/2)|`` (h = 1e-3; the estimate is ~4e-5 here,
  the loop's fastest mode being the filters' 1/tau = 50 1/s with C^1 =
  100), and that estimate below 1e-4;
- fmpy's `validate_fmu` returns nothing; the FMI Compliance Checker logs no
  [ERROR] or [FATAL] line (ME and CS).
"""

import numpy as np
import pytest

import masndo
from masndo.errors import FMUError
from masndo.fmu import export_network_fmu
from masndo.io.scenario import load_scenario, shipped_scenario

from fmu_fixtures import compliance_log, compliance_problems
from helpers import ModelExchange, fmu_states, network_fmu_errors, \
    random_points, relative_error as _close

fmpy = pytest.importorskip("fmpy")
from fmpy import read_model_description, simulate_fmu  # noqa: E402

H = 2.0          # the runs' horizon (s)


@pytest.fixture(scope="module")
def paper():
    return load_scenario(shipped_scenario("paper"))


@pytest.fixture(scope="module")
def paper_fmu(paper, tmp_path_factory):
    return export_network_fmu(paper, tmp_path_factory.mktemp("net") /
                              "paper.fmu")


@pytest.fixture(scope="module")
def paper_loop(paper):
    loop = paper.network.closed_loop()
    yield loop
    loop.close()


def _start(md):
    return {v.name: float(v.start) for v in md.modelVariables
            if v.start is not None}


def test_variables_follow_the_interconnect(paper_fmu, paper_loop):
    """States named and started as the interconnect's, outputs in the
    closed loop's layout (`Protocol.outputs`, then yr), inputs its
    disturbance channels."""
    md = read_model_description(paper_fmu)
    sysm = paper_loop.system
    assert sorted(fmu_states(md)) == sorted(sysm.state_labels)
    assert [v.name for v in md.modelVariables
            if v.causality == "output"] == list(sysm.output_labels)
    assert [v.name for v in md.modelVariables
            if v.causality == "input"] == list(sysm.input_labels)
    start = _start(md)
    X0 = paper_loop.initial_state()
    x0 = np.array([start[s] for s in sysm.state_labels])
    assert _close(x0, X0) < 1e-12
    assert start["A1_C1[0,0]"] == 100.0 and start["A4_L1[1,1]"] == 1.0
    assert start["A1_p1[0]"] == 0.3 and start["A1_c"] == 0.1
    assert start["leader.yr[1].phase[1]"] == pytest.approx(np.pi / 2)
    assert start["A2_disturbance.d1[0].amplitude[1]"] == 0.7
    deps = {o.variable.name: {d.name for d in o.dependencies}
            for o in md.outputs}
    assert deps["A1_y[0]"] == {"A1_plant_x1[0]"}
    assert deps["A3_D2[1]"] == {"A3_d2[1]"}     # the paper's DeltaF = 0
    assert deps["yr[0]"] == set()
    # A2's u reads its neighbours' v: their plants and level-1 NDOs
    assert {"A1_plant_x2[0]", "A3_ndo1_eta1[0]", "A2_filter1_abar1[0]"} \
        <= deps["A2_u[0]"]
    assert not any(d.startswith("A4_") for d in deps["A2_u[0]"])


def test_derivatives_and_outputs_at_random_points(paper_fmu, paper_loop):
    sysm = paper_loop.system
    rng = np.random.default_rng(3)
    with ModelExchange(paper_fmu) as me:
        for t, x, u in random_points(paper_loop, rng, 6):
            assert max(network_fmu_errors(me, sysm, t, x, u)) < 1e-12


def test_a_gain_set_through_fmi_changes_the_loop(paper, paper_fmu):
    """fmi2SetReal on A1's C^1 entries gives the derivatives of the
    network whose agent A1 has C^1 = 50 I (rebuilt natively)."""
    net = paper.network
    agents = list(net.agents)
    import dataclasses
    agents[0] = dataclasses.replace(agents[0], C=[50.0, agents[0].C[1]])
    other = net.with_agents(agents)
    start = {"A1_C1[0,0]": 50.0, "A1_C1[1,1]": 50.0}
    with other.closed_loop() as loop, paper.network.closed_loop() as base, \
            ModelExchange(paper_fmu, start=start) as me:
        sysm = loop.system
        x = loop.initial_state() + 0.1
        u = np.zeros(sysm.ninputs)
        assert network_fmu_errors(me, sysm, 0.7, x, u)[0] < 1e-12
        # the gain matters
        assert network_fmu_errors(me, base.system, 0.7, x, u)[0] > 1e-3


@pytest.fixture(scope="module")
def paper_run(paper):
    return masndo.simulate(paper.network, horizon=H, dt=0.01,
                           method="DOP853", rtol=1e-12, atol=1e-12)


@pytest.mark.slow
def test_model_exchange_matches_simulate(paper_fmu, paper_run):
    labels = paper_run.labels
    r = simulate_fmu(paper_fmu, fmi_type="ModelExchange", solver="CVode",
                     relative_tolerance=1e-12, stop_time=H,
                     output_interval=0.01, output=labels)
    assert np.allclose(r["time"], paper_run.time, rtol=0, atol=1e-12)
    F = np.array([r[lab] for lab in labels])
    assert np.max(np.abs(F - paper_run.response.outputs)) < 1e-6


@pytest.mark.slow
def test_co_simulation_within_the_rk4_error(paper_fmu, paper_run):
    labels = paper_run.labels
    runs = [simulate_fmu(paper_fmu, fmi_type="CoSimulation", stop_time=H,
                         output_interval=1e-3, output=labels,
                         start_values={"cs_step": h}) for h in (1e-3, 5e-4)]
    every = np.arange(0, len(runs[0]), 10)          # the 0.01 s grid
    assert np.allclose(runs[0]["time"][every], paper_run.time, atol=1e-9)
    F, F2 = (np.array([r[lab][every] for lab in labels]) for r in runs)
    estimate = 16.0 / 15.0 * np.max(np.abs(F - F2))
    assert estimate < 1e-4
    assert np.max(np.abs(F - paper_run.response.outputs)) <= 1.2 * estimate


def test_validate_and_compliance_checker(paper_fmu):
    from fmpy.validation import validate_fmu
    assert validate_fmu(paper_fmu) == []
    for kind in ("me", "cs"):
        log = compliance_log(paper_fmu, kind, stop_time=0.5,
                             step_size=1e-3, log_level=3)
        if log is None:
            pytest.skip("FMI Compliance Checker not installed")
        assert compliance_problems(log) == []
        assert "\t0 Error(s)" in log and "FMU check summary" in log


def test_refuses_what_it_cannot_represent(paper, tmp_path):
    """Every problem in one FMUError: an FMU plant and a nonlinear NDO."""
    from masndo.blocks.ndo import NonlinearGain
    net = paper.network
    agents = list(net.agents)
    import dataclasses
    gain = NonlinearGain(lambda xb: xb[-2:], lambda xb: np.eye(2), 2)
    agents[2] = dataclasses.replace(agents[2], ndo=[gain, agents[2].ndo[1]])
    agents[3] = dataclasses.replace(agents[3], plant="some_plant.fmu")
    bad = net.with_agents(agents)
    out = tmp_path / "bad.fmu"
    with pytest.raises(FMUError) as err:
        export_network_fmu(bad, out)
    msg = str(err.value)
    assert "agent A3: the NDO gains of levels [1] are nonlinear" in msg
    assert "agent A4: its plant is an FMU" in msg
    assert not out.exists()


def test_refuses_models_with_events(tmp_path):
    sc = load_scenario(shipped_scenario("coulomb_arms"))
    with pytest.raises(FMUError, match="has events"):
        export_network_fmu(sc, tmp_path / "c.fmu")
    assert not (tmp_path / "c.fmu").exists()


# -- a ring of 100 agents, from a scenario file written here ------------------

RING = 100


def _ring_toml(N):
    """A ring of N agents of the paper model, A1 pinned, every agent with a
    disturbance of its own frequency at level 1 and one at level 2."""
    rng = np.random.default_rng(1)
    rows = []
    for i in range(N):
        row = [0] * N
        row[(i + 1) % N] = row[(i - 1) % N] = 1
        rows.append("  [" + ", ".join(map(str, row)) + "],")
    lines = ['name = "ring"', 'protocol = "corrected"', "ndo = true", "",
             "[graph]", "adjacency = [", *rows, "]",
             "pinning = [" + ", ".join(["1"] + ["0"] * (N - 1)) + "]", "",
             "[leader]", "components = [",
             "  [{ amplitude = 1.0, frequency = 0.5 }],",
             '  [{ amplitude = 1.0, frequency = 0.5, basis = "cos" }],', "]",
             "", "[simulation]", "horizon = 1.0", "dt = 0.01",
             "t_after = 0.5", "", "[defaults]", 'model = "paper"',
             "C = [20.0, 10.0]", "tau = 0.05", ""]
    for i in range(N):
        x0 = ", ".join(f"{v:.6f}" for v in rng.normal(scale=0.3, size=4))
        lines += ["[[agents]]", f'name = "A{i + 1}"', f"x0 = [{x0}]",
                  f"disturbance = [[[{{ amplitude = 0.2, frequency = "
                  f"{0.1 + 0.01 * i:.3f} }}], []], [[], [{{ amplitude = 0.3,"
                  f' frequency = 0.4, basis = "cos" }}]]]', ""]
    return "\n".join(lines)


@pytest.fixture(scope="module")
def ring(tmp_path_factory):
    d = tmp_path_factory.mktemp("ring")
    path = d / "ring.toml"
    path.write_text(_ring_toml(RING))
    sc = load_scenario(path)
    fmu = export_network_fmu(sc, d / "ring.fmu")
    ref = sc.run(engine="fused", horizon=1.0, dt=0.01, method="DOP853",
                 rtol=1e-12, atol=1e-12)
    return sc, fmu, ref


@pytest.mark.slow
def test_ring_of_100_model_exchange_and_co_simulation(ring):
    """The same bounds as the paper scenario's, over 1 s, against the
    fused engine of `masndo.simulate` (the interconnect of 100 agents is
    the same loop, three orders of magnitude slower to run)."""
    sc, fmu, ref = ring
    labels = ref.labels
    assert len(labels) == RING * 24 + 2
    r = simulate_fmu(fmu, fmi_type="ModelExchange", solver="CVode",
                     relative_tolerance=1e-12, stop_time=1.0,
                     output_interval=0.01, output=labels)
    F = np.array([r[lab] for lab in labels])
    assert np.max(np.abs(F - ref.response.outputs)) < 1e-6
    runs = [simulate_fmu(fmu, fmi_type="CoSimulation", stop_time=1.0,
                         output_interval=1e-3, output=labels,
                         start_values={"cs_step": h}) for h in (1e-3, 5e-4)]
    every = np.arange(0, len(runs[0]), 10)
    F, F2 = (np.array([r[lab][every] for lab in labels]) for r in runs)
    estimate = 16.0 / 15.0 * np.max(np.abs(F - F2))
    assert estimate < 1e-4
    assert np.max(np.abs(F - ref.response.outputs)) <= 1.2 * estimate


@pytest.mark.slow
def test_ring_of_100_validates(ring):
    from fmpy.validation import validate_fmu
    _, fmu, _ = ring
    assert validate_fmu(fmu) == []
    for kind in ("me", "cs"):
        log = compliance_log(fmu, kind, stop_time=0.1, step_size=1e-3,
                             log_level=3)
        if log is None:
            pytest.skip("FMI Compliance Checker not installed")
        assert compliance_problems(log) == []
        assert "\t0 Error(s)" in log


def test_params_give_the_start_values_and_are_checked(paper, tmp_path):
    """python-control's parameter names (`masndo.protocols.params`) set
    the exported start values; unknown names and a bare name given with
    a per-agent one are refused together, before compiling."""
    from masndo.errors import SettingsError
    from masndo.fmu.network_export import _network_spec
    V, _ = _network_spec(paper.network, 1e-3, {"C2": 7.0, "A3_c": 0.4})
    start = {name: s for name, s, _ in V.items["p"]}
    assert [start[f"A{i}_C2[0,0]"] for i in range(1, 5)] == [7.0] * 4
    assert start["A3_c"] == 0.4 and start["A2_c"] == 0.1
    assert start["A1_C1[1,1]"] == 100.0
    with pytest.raises(SettingsError) as err:
        export_network_fmu(paper, tmp_path / "p.fmu",
                           params={"nope": 1.0, "C1": 3.0, "A1_C1": 4.0})
    msg = str(err.value)
    assert "'nope' is not a parameter of this loop" in msg
    assert "'C1' (every agent) and ['A1_C1'] (one agent)" in msg
    assert not (tmp_path / "p.fmu").exists()


@pytest.mark.slow
@pytest.mark.parametrize("model, protocol, use_ndo", [
    ("arm", "corrected", True), ("flexible_joint", "paper", False),
    ("overactuated", "corrected", True), ("paper", "paper", False)])
def test_every_shipped_model_and_protocol(tmp_path, model, protocol,
                                          use_ndo):
    """Rings of 3 (tests/helpers.py) of every shipped model without events
    (n = 3 for flexible_joint, s > m for overactuated), both protocols,
    with and without NDO: start values, right-hand sides and outputs at
    random points against the interconnect, 1e-12 relative."""
    from helpers import ring_network
    net = ring_network(model, N=3, protocol=protocol, disturbance=True,
                       use_ndo=use_ndo)
    path = export_network_fmu(net, tmp_path / f"{model}.fmu")
    rng = np.random.default_rng(5)
    with net.closed_loop() as loop, ModelExchange(path) as me:
        sysm = loop.system
        X0 = loop.initial_state()
        start = _start(me.md)
        assert _close(np.array([start[s] for s in sysm.state_labels]),
                      X0) < 1e-12
        for t, x, u in random_points(loop, rng, 3, scale=0.3):
            assert max(network_fmu_errors(me, sysm, t, x, u)) < 1e-12


@pytest.mark.slow
def test_cli_exports_the_network(tmp_path, capsys, paper_loop):
    from masndo.cli import main
    out = tmp_path / "loop.fmu"
    assert main(["export-fmu", "--network", "paper", "--out", str(out),
                 "--cs-step", "5e-4"]) == 0
    assert "closed loop of scenario 'paper'" in capsys.readouterr().out
    md = read_model_description(str(out))
    assert [v.name for v in md.modelVariables if v.causality == "output"] \
        == list(paper_loop.system.output_labels)
    assert float(_start(md)["cs_step"]) == 5e-4


def _cubic_protocol():
    """A user-defined protocol: the corrected one with a cubic term added
    to its first-level law, ``alpha1 - z1^3 / 2`` (entry-wise)."""
    from masndo.protocols import Corrected

    class CubicFirstLevel(Corrected):
        name = "test_fmu_cubic_first_level"

        def first_level(self, a):
            blk = super().first_level(a)
            z1 = a.signal("z1")
            blk.outputs["alpha1"] = blk.outputs["alpha1"] - \
                z1.applyfunc(lambda z: z ** 3) / 2
            return blk

    return CubicFirstLevel()


@pytest.mark.slow
def test_a_user_defined_protocol_exports_with_no_other_code(paper,
                                                             tmp_path):
    """The network FMU of a protocol defined in the test: its right-hand
    side at random points equals the interconnect's (blocks generated from
    the same definition by masndo.blocks.generated, a numpy printer)."""
    net = paper.network
    variant = masndo.Network(net.topology, net.agents, net.leader,
                             protocol=_cubic_protocol())
    path = export_network_fmu(variant, tmp_path / "variant.fmu")
    rng = np.random.default_rng(11)
    with variant.closed_loop() as loop, paper.network.closed_loop() as base, \
            ModelExchange(path) as me:
        for t, x, u in random_points(loop, rng, 3, u_scale=0):
            assert network_fmu_errors(me, loop.system, t, x, u)[0] < 1e-12
            # the cubic term matters
            assert network_fmu_errors(me, base.system, t, x, u)[0] > 1e-6


# -- start values computed from the parameters (Block.initial) -----------------

#: Start values through FMI (entries) and the same as masndo params: a gain
#: for every agent (C^1), an L entry, a Dhat0 entry, tau, p and a model
#: parameter.
_FMI_START = {**{f"A{i}_C1[{k},{k}]": 5.0 for i in (1, 2, 3)
                 for k in (0, 1)},
              "A2_L1[0,0]": 3.0, "A1_Dhat01[0]": 0.5, "A3_c": 0.3,
              "A2_tau1[0]": 0.02, "A2_tau1[1]": 0.02, "A2_p1[1]": 0.2}


def _masndo_params(start):
    """`_FMI_START` as python-control params: whole gains, the entries not
    set at the FMU's start values."""
    out = {"C1": 5.0, "A3_c": 0.3, "A2_tau1": 0.02}
    for name, k in (("A2_L1", (0, 0)), ("A1_Dhat01", (0,)),
                    ("A2_p1", (1,))):
        entries = {tuple(int(v) for v in key[len(name) + 1:-1].split(",")):
                   val for key, val in start.items()
                   if key.startswith(name + "[")}
        shape = tuple(max(ix[d] for ix in entries) + 1
                      for d in range(len(k)))
        a = np.zeros(shape)
        for ix, val in entries.items():
            a[ix] = val
        a[k] = _FMI_START[f"{name}[{','.join(map(str, k))}]"]
        out[name] = a.tolist()
    return out


@pytest.fixture(scope="module")
def ring3(tmp_path_factory):
    from helpers import ring_network
    net = ring_network("paper", N=3, disturbance=True)
    fmu = export_network_fmu(net, tmp_path_factory.mktemp("ring3") /
                             "ring3.fmu")
    loop = net.closed_loop()
    yield loop, fmu, _masndo_params(_start(read_model_description(fmu)))
    loop.close()


def _initialized_states(path, start):
    with ModelExchange(path, start=start) as me:
        return dict(zip(me.states, me.fmu.getReal([me.vr[s]
                                                    for s in me.states])))


def test_controller_starts_are_computed_from_the_parameters(ring3):
    """After fmi2ExitInitializationMode the controller states equal
    `ClosedLoop.initial_state(params=...)` for the parameters set before
    (a gain of every agent, an L entry, a Dhat0 entry, tau, p, a model
    parameter); a controller state set through fmi2SetReal keeps its
    value; the modelDescription declares the computed starts approx."""
    loop, fmu, params = ring3
    X0 = dict(zip(loop.system.state_labels,
                  loop.initial_state(params=params)))
    X0_default = dict(zip(loop.system.state_labels, loop.initial_state()))
    got = _initialized_states(fmu, _FMI_START)
    assert got.keys() == X0.keys()
    assert max(abs(got[k] - X0[k]) / (1 + abs(X0[k])) for k in X0) < 1e-12
    # the parameters matter: A1's eta1 moves by Dhat01 = 0.5
    assert abs(X0["A1_ndo1_eta1[0]"] - X0_default["A1_ndo1_eta1[0]"]
               - 0.5) < 1e-12
    assert max(abs(_initialized_states(fmu, {})[k] - X0_default[k])
               for k in X0) < 1e-12
    kept = _initialized_states(fmu, {**_FMI_START,
                                     "A2_ndo1_eta1[1]": 0.123})
    assert kept["A2_ndo1_eta1[1]"] == 0.123
    assert kept["A3_ndo1_eta1[0]"] == pytest.approx(X0["A3_ndo1_eta1[0]"],
                                                    rel=1e-12, abs=1e-12)
    md = read_model_description(fmu)
    initial = {v.name: v.initial for v in md.modelVariables
               if v.name in fmu_states(md)}
    assert {k for k, v in initial.items() if v == "exact"} == \
        {k for k in X0 if "_plant_" in k}
    assert {k for k, v in initial.items() if v == "approx"} == \
        {k for k in X0 if "_plant_" not in k}
    unknowns = {u.variable.name for u in md.initialUnknowns}
    assert {k for k in X0 if "_plant_" not in k} <= unknowns


@pytest.mark.slow
def test_model_exchange_with_start_values_matches_simulate_with_params(
        ring3):
    """0.5 s of Model Exchange (CVode, rtol 1e-12) with the parameters set
    as start values against ``masndo.simulate(..., params=...)`` (DOP853,
    1e-12): every output within 1e-6; at the export's defaults the two
    differ (the parameters matter)."""
    loop, fmu, params = ring3
    ref = masndo.simulate(loop, horizon=0.5, dt=0.01, method="DOP853",
                          rtol=1e-12, atol=1e-12, params=params)
    labels = ref.labels

    def run(start):
        r = simulate_fmu(fmu, fmi_type="ModelExchange", solver="CVode",
                         relative_tolerance=1e-12, stop_time=0.5,
                         output_interval=0.01, output=labels,
                         start_values=start)
        return np.array([r[lab] for lab in labels])

    assert np.max(np.abs(run(_FMI_START) - ref.response.outputs)) < 1e-6
    assert np.max(np.abs(run({}) - ref.response.outputs)) > 1e-2


# -- [sampling] ----------------------------------------------------------------

def test_a_sampled_scenario_is_refused_unless_continuous(paper, tmp_path):
    from masndo.fmu.network_export import _network
    sampled = paper.with_options(step=0.01)
    for export in (lambda: export_network_fmu(sampled, tmp_path / "s.fmu"),
                   lambda: masndo.fmu.export_controller_fmu(
                       sampled, "A2", tmp_path / "s.fmu")):
        with pytest.raises(FMUError) as err:
            export()
        msg = str(err.value)
        assert "the scenario has [sampling] step h = 0.01 s" in msg
        assert "the FMU is the continuous loop" in msg
        assert "remove [sampling]" in msg and "continuous=True" in msg
    assert not (tmp_path / "s.fmu").exists()
    assert _network(sampled, continuous=True) is sampled.network
    assert _network(paper) is paper.network


def test_cli_refuses_a_sampled_scenario_without_continuous(tmp_path,
                                                           capsys):
    from masndo.cli import main
    src = tmp_path / "sampled.toml"
    text = open(shipped_scenario("paper")).read()
    src.write_text(text + "\n[sampling]\nstep = 0.01\n")
    assert load_scenario(src).sampling["step"] == 0.01
    out = tmp_path / "s.fmu"
    assert main(["export-fmu", "--network", str(src), "--out",
                 str(out)]) != 0
    err = capsys.readouterr().err
    assert "[sampling] step h = 0.01 s" in err and "--continuous" in err
    assert not out.exists()
    assert main(["export-fmu", "paper", "--continuous", "--out",
                 str(out)]) != 0
    assert "--continuous is used only with --network or --controller" in \
        capsys.readouterr().err
