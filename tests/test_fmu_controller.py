"""One agent's controller as an FMU (`masndo.fmu.export_controller_fmu`,
``masndo export-fmu --controller``), printed from the protocol definition.

Oracles:

- the agent's python-control blocks interconnected on their own
  (`ClosedLoop.agent_subsystem`): at random states and inputs, the FMU's
  derivatives (fmi2GetDerivatives) and outputs (fmi2GetReal) equal the
  blocks' to 1e-12 relative (``|a - b| <= 1e-12 (1 + |b|)``), for a pinned
  agent of the corrected protocol (A2 of the paper scenario), an unpinned
  one (A1: its leader inputs must not matter) and the paper protocol;
- a closed-loop run: a two-agent network whose controllers are both the
  exported FMUs (Model Exchange, driven from the test) around the native
  plants (the model's compiled right-hand side), integrated by scipy's
  DOP853 at rtol = atol = 1e-11, against `masndo.simulate` of the same
  network at the same settings over 1 s: every output within 1e-7.
"""

import dataclasses

import numpy as np
import pytest

import masndo
from masndo.blocks import Sinusoid, SumOfSinusoids
from masndo.cli import main
from masndo.errors import FMUError
from masndo.fmu import export_controller_fmu
from masndo.io.scenario import load_scenario, shipped_scenario

from fmu_fixtures import compliance_log, compliance_problems
from helpers import ModelExchange as _ME, controller_fmu_point

fmpy = pytest.importorskip("fmpy")
from fmpy import read_model_description  # noqa: E402


@pytest.fixture(scope="module")
def paper():
    return load_scenario(shipped_scenario("paper"))


@pytest.fixture(scope="module")
def fmus(paper, tmp_path_factory):
    d = tmp_path_factory.mktemp("ctrl")
    out = {a: export_controller_fmu(paper, a, d / f"{a}.fmu")
           for a in ("A1", "A2")}
    sc = paper.with_options(protocol="paper")
    out["paper-A2"] = export_controller_fmu(sc, "A2", d / "paperA2.fmu")
    return out


@pytest.mark.parametrize("key, agent, protocol", [
    ("A2", "A2", "corrected"), ("A1", "A1", "corrected"),
    ("paper-A2", "A2", "paper")])
def test_matches_the_agents_blocks_at_random_points(paper, fmus, key, agent,
                                                    protocol):
    sc = paper if protocol == "corrected" else \
        paper.with_options(protocol="paper")
    rng = np.random.default_rng(7)

    def dropped(name):      # a leader input the blocks drop (unpinned A1)
        assert agent == "A1" and name[:-3] in ("yr", "dyr")
        return rng.normal()

    with sc.network.closed_loop() as loop, _ME(fmus[key]) as me:
        sub = loop.agent_subsystem(agent)
        for _ in range(5):
            t = rng.uniform(0, 10)
            x = rng.normal(scale=0.7, size=sub.nstates)
            u = rng.normal(scale=0.7, size=sub.ninputs)
            err, pairs = controller_fmu_point(me, sub, agent, t, x, u,
                                              other=dropped)
            assert err < 1e-12
            for name, (val, want) in pairs.items():
                assert abs(val - want) < 1e-12 * (1 + abs(want)), name


def test_variables(fmus):
    md = read_model_description(fmus["A2"])
    kinds = {}
    for v in md.modelVariables:
        kinds.setdefault(v.causality, []).append(v.name)
    assert kinds["input"] == [
        "x1[0]", "x1[1]", "x2[0]", "x2[1]", "A1__x1[0]", "A1__x1[1]",
        "A1__v[0]", "A1__v[1]", "A3__x1[0]", "A3__x1[1]", "A3__v[0]",
        "A3__v[1]", "yr[0]", "yr[1]", "dyr[0]", "dyr[1]"]
    assert kinds["output"] == [f"{s}[{l}]" for s in (
        "u", "v", "Dhat1", "Dhat2", "z1", "e", "alpha1", "z2")
        for l in (0, 1)]
    assert {"C1[0,0]", "tau1[1]", "L2[1,1]", "p1[0]", "c", "a_A1", "a_A3",
            "h", "cs_step"} <= set(kinds["parameter"])
    start = {v.name: v.start for v in md.modelVariables}
    assert float(start["h"]) == 1.0 and float(start["a_A3"]) == 1.0
    assert float(start["yr[1]"]) == 1.0          # cos(0)
    from fmpy.validation import validate_fmu
    assert validate_fmu(fmus["A2"]) == []
    # ModelStructure: the message v reads only the agent's own plant and
    # NDO (so a tool connecting controllers finds no algebraic loop), u
    # reads the neighbours' v and the leader
    deps = {o.variable.name: {d.name for d in o.dependencies}
            for o in md.outputs}
    # (x1[1] through the entry L1[0,1] of the NDO gain, a parameter)
    assert deps["v[0]"] == {"x1[0]", "x1[1]", "x2[0]", "A2_ndo1_eta1[0]"}
    assert deps["e[1]"] == {"x1[1]", "yr[1]"}
    assert {"A1__v[0]", "A3__v[0]", "dyr[0]", "A2_filter1_abar1[0]"} <= \
        deps["u[0]"]
    ders = {d.variable.name: {k.name for k in d.dependencies}
            for d in md.derivatives}
    assert {"x1[0]", "x1[1]", "x2[1]", "A2_ndo1_eta1[1]"} <= \
        ders["der(A2_ndo1_eta1[1])"]
    assert not any("__" in k or "yr" in k for k in
                   ders["der(A2_ndo1_eta1[1])"])


def test_compliance_checker(fmus):
    for kind in ("me", "cs"):
        log = compliance_log(fmus["A2"], kind, stop_time=0.2,
                             step_size=1e-3, log_level=3)
        if log is None:
            pytest.skip("FMI Compliance Checker not installed")
        assert compliance_problems(log) == []
        assert "\t0 Error(s)" in log


def _two_agents():
    leader = [SumOfSinusoids([Sinusoid(0.5, 0.5, 0.3 * l)])
              for l in range(2)]
    dist = [[SumOfSinusoids([Sinusoid(0.1, 0.3 + 0.1 * q, 0.2 * l)])
             for l in range(2)] for q in range(2)]
    agents = [masndo.Agent("paper", x0=x0, C=[10.0, 5.0], tau=0.05,
                           disturbance=dist)
              for x0 in ([0.2, -0.1, 0.0, 0.1], [-0.3, 0.2, 0.1, 0.0])]
    return masndo.Network([[0, 1.5], [1.5, 0]], agents, leader,
                          pinning=[1.0, 0.0])


@pytest.mark.slow
def test_controller_fmus_around_native_plants_reproduce_the_run(tmp_path):
    from scipy.integrate import solve_ivp
    net = _two_agents()
    T = 1.0
    ref = masndo.simulate(net, horizon=T, dt=0.01, method="DOP853",
                          rtol=1e-11, atol=1e-11)
    mes = [_ME(export_controller_fmu(net, a, tmp_path / f"{a}.fmu"), a)
           for a in net.names]
    cms = [ag.model.compile(ag.params) for ag in net.agents]
    nxp = 4
    nxc = [len(me.states) for me in mes]
    off = np.cumsum([0] + [nxp + k for k in nxc])

    def leader(t):
        return {f"{s}[{l}]": c.derivative(t, k)
                for k, s in enumerate(("yr", "dyr", "ddyr"))
                for l, c in enumerate(net.leader)}

    def split(X):
        return [(X[off[i]:off[i] + nxp], X[off[i] + nxp:off[i + 1]])
                for i in range(2)]

    def signals(t, X):
        parts = split(X)
        # the messages x1 and v: v is an output of each controller, which
        # reads the other's v -- no loop: v does not read the neighbours
        outs, dxs = [], []
        v = [np.zeros(2), np.zeros(2)]
        for sweep in range(2):
            outs, dxs = [], []
            for i, me in enumerate(mes):
                j = 1 - i
                xp, xc = parts[i]
                inp = {f"x{q + 1}[{l}]": xp[2 * q + l] for q in range(2)
                       for l in range(2)}
                nb = net.names[j]
                inp.update({f"{nb}__x1[{l}]": parts[j][0][l]
                            for l in range(2)})
                inp.update({f"{nb}__v[{l}]": v[j][l] for l in range(2)})
                inp.update({k: val for k, val in leader(t).items()
                            if k in me.vr})
                dxc, y = me.eval(t, xc, inp)
                outs.append(y)
                dxs.append(dxc)
            v = [np.array([o["v[0]"], o["v[1]"]]) for o in outs]
        return parts, outs, dxs

    def rhs(t, X):
        parts, outs, dxs = signals(t, X)
        dX = []
        for i, ag in enumerate(net.agents):
            u = np.array([outs[i]["u[0]"], outs[i]["u[1]"]])
            d = np.array([c(t) for lv in ag.disturbance for c in lv])
            dX += [cms[i].rhs(parts[i][0], u, d), dxs[i]]
        return np.concatenate(dX)

    X0 = np.concatenate([np.concatenate([np.asarray(ag.x0, float),
                                         [float(me.var[s].start)
                                          for s in me.states]])
                         for ag, me in zip(net.agents, mes)])
    try:
        sol = solve_ivp(rhs, (0, T), X0, method="DOP853", rtol=1e-11,
                        atol=1e-11, t_eval=ref.time)
        assert sol.success
        for i, a in enumerate(net.names):
            u_fmu = []
            for k in range(sol.t.size):
                _, outs, _ = signals(sol.t[k], sol.y[:, k])
                u_fmu.append([outs[i]["u[0]"], outs[i]["u[1]"],
                              outs[i]["e[0]"], outs[i]["e[1]"]])
            u_fmu = np.array(u_fmu).T
            u_ref = np.array([ref.signal(f"{a}_{s}") for s in
                              ("u[0]", "u[1]", "e[0]", "e[1]")])
            assert np.max(np.abs(u_fmu - u_ref)) < 1e-7
            y_ref = np.array([ref.signal(f"{a}_x1[{l}]") for l in range(2)])
            assert np.max(np.abs(sol.y[off[i]:off[i] + 2] - y_ref)) < 1e-7
    finally:
        for me in mes:
            me.close()


def test_refuses_an_unknown_agent_and_a_nonlinear_ndo(paper, tmp_path):
    with pytest.raises(FMUError, match=r"no agent 'A9'; the agents are"):
        export_controller_fmu(paper, "A9", tmp_path / "x.fmu")
    from masndo.blocks.ndo import NonlinearGain
    agents = list(paper.network.agents)
    gain = NonlinearGain(lambda xb: xb[-2:], lambda xb: np.eye(2), 2)
    agents[1] = dataclasses.replace(agents[1], ndo=[gain, gain])
    bad = paper.network.with_agents(agents)
    with pytest.raises(FMUError, match=r"agent A2: the NDO gains of levels "
                                       r"\[1, 2\] are nonlinear"):
        export_controller_fmu(bad, "A2", tmp_path / "x.fmu")
    assert not (tmp_path / "x.fmu").exists()


@pytest.mark.slow
def test_cli(tmp_path, capsys):
    out = tmp_path / "A3.fmu"
    assert main(["export-fmu", "--controller", "paper", "--agent", "A3",
                 "--out", str(out)]) == 0
    assert "controller of agent A3" in capsys.readouterr().out
    md = read_model_description(str(out))
    names = [v.name for v in md.modelVariables if v.causality == "input"]
    assert "A2__v[0]" in names and "A4__x1[1]" in names
    assert "yr[0]" in names          # h is a parameter here (0 for A3)


@pytest.mark.parametrize("argv, names", [
    (["paper", "--network", "paper"], ["exactly one of MODEL",
                                       "MODEL, --network"]),
    (["--controller", "paper"], ["--controller needs --agent"]),
    (["--network", "paper", "--agent", "A1"], ["--agent is used only"]),
    (["--network", "paper", "--cs-step", "-1"],
     ["`--cs-step` must be finite and > 0"]),
    (["--controller", "paper", "--agent", "A9"],
     ["no agent 'A9'; the agents are ['A1', 'A2', 'A3', 'A4']"]),
])
def test_cli_refuses_bad_combinations(tmp_path, capsys, argv, names):
    status = main(["export-fmu", *argv, "--out", str(tmp_path / "x.fmu")])
    err = capsys.readouterr().err
    assert status == 2
    for n in names:
        assert n in err
    assert not (tmp_path / "x.fmu").exists()


def _whole(start, name, changes):
    """The gain `name` as a nested list: the FMU's start values of its
    entries (``name[r,c]`` / ``name[k]``) with `changes` applied."""
    entries = {}
    for key, val in {**start, **changes}.items():
        if key.startswith(name + "["):
            entries[tuple(int(v) for v in
                          key[len(name) + 1:-1].split(","))] = float(val)
    shape = tuple(max(ix[d] for ix in entries) + 1
                  for d in range(len(next(iter(entries)))))
    a = np.zeros(shape)
    for ix, val in entries.items():
        a[ix] = val
    return a.tolist()


def test_initial_states_follow_the_parameters(paper, fmus):
    """A2's controller states after fmi2ExitInitializationMode, with its
    gains, an L entry, a Dhat0 entry and a model parameter set before,
    equal `ClosedLoop.initial_state(params=...)` with the same values
    (A2's own parameters only: its neighbours' message inputs keep their
    start values); a state set through fmi2SetReal keeps its value."""
    changes = {"C1[0,0]": 5.0, "C1[1,1]": 5.0, "L1[0,0]": 3.0,
               "Dhat01[0]": 0.5, "tau1[0]": 0.02, "tau1[1]": 0.02,
               "p1[1]": 0.2, "c": 0.3}
    start = {v.name: v.start for v in
             read_model_description(fmus["A2"]).modelVariables
             if v.start is not None}
    params = {f"A2_{g}": _whole(start, g, changes)
              for g in ("C1", "L1", "Dhat01", "tau1", "p1")}
    params["A2_c"] = 0.3
    loop = paper.network.closed_loop()
    try:
        X0 = dict(zip(loop.system.state_labels,
                      loop.initial_state(params=params)))
        X0_default = dict(zip(loop.system.state_labels,
                              loop.initial_state()))
    finally:
        loop.close()
    for extra, kept in (({}, None), ({"A2_filter1_abar1[0]": -0.25},
                                     "A2_filter1_abar1[0]")):
        me = _ME(fmus["A2"], start={**changes, **extra})
        try:
            got = dict(zip(me.states, me.fmu.getReal(
                [me.vr[s] for s in me.states])))
        finally:
            me.close()
        for s, val in got.items():
            if s == kept:
                assert val == -0.25
            else:
                assert abs(val - X0[s]) <= 1e-12 * (1 + abs(X0[s])), s
    assert abs(X0["A2_ndo1_eta1[0]"] - X0_default["A2_ndo1_eta1[0]"]) > 0.05
    assert {me.var[s].initial for s in me.states} == {"approx"}
