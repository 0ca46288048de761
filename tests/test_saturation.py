"""Input saturation ``|u_k| <= u_max_k`` (`masndo.Agent.u_max`,
`masndo.protocols.saturation`).

Oracle: `ClippedLoop`, a numpy closed-loop right-hand side written here
from the corrected protocol's equations
(``docs/guide/defining-protocols.md``) and the ``paper`` model's F, G (no masndo code), for two agents (A1 pinned, A1 --
A2), with the plant input ``u = clip(u_raw, -u_max, u_max)`` per channel;
the last observer reads the clipped u.  A1 saturates channel 0 at 1.0 and
leaves channel 1 unbounded (inf); A2 has no saturation (another group in
the fused path).

- interconnect, fused numpy and fused numba, DOP853 at rtol 1e-10,
  against the oracle at rtol 1e-12 over 2 s: every ``y``, ``u`` within
  1e-6 (absolute; u ~ 1);
- the network FMU (fmpy, CVode at 1e-12) against the oracle: 1e-6;
- A1's controller FMU against its python-control blocks at random points
  (1e-12 relative), channel 0 saturated at some;
- the generated law block's exact Jacobian against central differences
  (step 1e-6) at points away from the bound: the saturated channel's row
  is exactly 0, the unsaturated one agrees to 1e-6;
- `linearize_along` (exact Jacobians) against central differences,
  saturated and not (1e-6 relative);
- the sampled loop (h = 1 ms): the logged u is the clipped law of the
  logged signals (1e-9), and y follows the clipped oracle to the sampling
  error (< 0.02), five times closer than the unclipped loop;
- refusals: u_max <= 0, NaN, the wrong length, non-numeric (Agent and
  scenario, every problem named), ``A1_umax`` through params;
- the paper scenario (0.5 s): unsaturated max |u| > 2 (the paper's claim of
  inputs within +-2 does not hold for this scenario), with u_max = 2 the
  applied |u| <= 2 with the bound reached.
"""

import copy

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import masndo
from masndo.blocks import Sinusoid, SumOfSinusoids
from masndo.errors import DimensionError, MasndoError

N, M = 2, 2
A_ADJ = np.array([[0.0, 1.0], [1.0, 0.0]])
H_PIN = np.array([1.0, 0.0])
C1, C2, TAU, CPAR = 20.0, 5.0, 0.05, 0.1
X0 = np.array([[0.4, -0.2, 0.3, 0.0], [-0.3, 0.2, 0.0, 0.1]])
UMAX = np.array([[1.0, np.inf], [np.inf, np.inf]])   # A2: no saturation
H = 2.0


def d2(t):
    """The level-2 external disturbance of each agent, (N, M)."""
    return np.array([[0.5 * np.sin(0.7 * t), 0.2 * np.cos(0.3 * t)],
                     [0.3 * np.cos(0.5 * t), 0.0]])


class ClippedLoop:
    """The 2-agent loop, state (N, 5, M): x1, x2, eta1, eta2, abar1;
    the plant input clipped at `umax` (N, M)."""

    b = A_ADJ.sum(axis=1) + H_PIN

    def __init__(self, umax=UMAX):
        self.umax = umax

    @staticmethod
    def leader(t):
        return (np.array([np.sin(0.5 * t), np.cos(0.5 * t)]),
                np.array([0.5 * np.cos(0.5 * t), -0.5 * np.sin(0.5 * t)]))

    def signals(self, t, X):
        S = X.reshape(N, 5, M)
        x1, x2, eta1, eta2, abar = S[:, 0], S[:, 1], S[:, 2], S[:, 3], \
            S[:, 4]
        yr, dyr = self.leader(t)
        f1 = np.column_stack([x1[:, 0] * np.sin(x1[:, 0]), x1[:, 1]])
        f2 = np.column_stack([
            CPAR * x1[:, 0] * x2[:, 0] / (x1[:, 0] ** 2 + 1),
            x2[:, 1] * np.cos(x1[:, 0]) * np.sin(x2[:, 0])])
        Dh1, Dh2 = eta1 + x1, eta2 + x2              # P = x, L = I
        z1 = (A_ADJ.sum(1)[:, None] * x1 - A_ADJ @ x1 +
              H_PIN[:, None] * (x1 - yr))
        v = f1 + x2 + Dh1
        alpha1 = -f1 - Dh1 + (A_ADJ @ v + H_PIN[:, None] * dyr -
                              C1 * z1) / self.b[:, None]
        c1 = self.b[:, None] * z1
        dabar = (alpha1 - abar) / TAU
        raw = -C2 * (x2 - abar) - c1 - f2 - Dh2 + dabar
        u = np.clip(raw, -self.umax, self.umax)
        return dict(x1=x1, x2=x2, eta1=eta1, eta2=eta2, f1=f1, f2=f2,
                    alpha1=alpha1, dabar=dabar, u=u, raw=raw)

    def rhs(self, t, X):
        s = self.signals(t, X)
        dx1 = s["f1"] + s["x2"]
        dx2 = s["f2"] + s["u"] + d2(t)
        deta1 = -(s["eta1"] + s["x1"] + s["f1"] + s["x2"])
        deta2 = -(s["eta2"] + s["x2"] + s["f2"] + s["u"])
        return np.stack([dx1, dx2, deta1, deta2, s["dabar"]],
                        axis=1).reshape(-1)

    def initial_state(self):
        X = np.zeros((N, 5, M))
        X[:, 0], X[:, 1] = X0[:, :2], X0[:, 2:]
        X[:, 2], X[:, 3] = -X[:, 0], -X[:, 1]        # Dhat(0) = 0
        X = X.reshape(-1)
        X.reshape(N, 5, M)[:, 4] = self.signals(0.0, X)["alpha1"]
        return X

    def outputs(self, times, rtol=1e-12, atol=1e-13):
        sol = solve_ivp(self.rhs, (0, times[-1]), self.initial_state(),
                        method="DOP853", t_eval=times, rtol=rtol,
                        atol=atol)
        assert sol.success
        out = {}
        for k, t in enumerate(times):
            s = self.signals(t, sol.y[:, k])
            for i in range(N):
                for l in range(M):
                    out.setdefault(f"A{i + 1}_y[{l}]", []).append(
                        s["x1"][i, l])
                    out.setdefault(f"A{i + 1}_u[{l}]", []).append(
                        s["u"][i, l])
                    out.setdefault(f"A{i + 1}_raw[{l}]", []).append(
                        s["raw"][i, l])
        return {k: np.array(v) for k, v in out.items()}


def network(u_max=UMAX):
    leader = [SumOfSinusoids([Sinusoid(1.0, 0.5)]),
              SumOfSinusoids([Sinusoid(1.0, 0.5, np.pi / 2)])]
    agents = []
    for i in range(N):
        dist = [[SumOfSinusoids(), SumOfSinusoids()],
                [SumOfSinusoids([Sinusoid(0.5, 0.7)] if i == 0 else
                                [Sinusoid(0.3, 0.5, np.pi / 2)]),
                 SumOfSinusoids([Sinusoid(0.2, 0.3, np.pi / 2)] if i == 0
                                else [])]]
        um = None if np.all(np.isinf(u_max[i])) else list(u_max[i])
        agents.append(masndo.Agent("paper", x0=X0[i], C=[C1, C2], tau=TAU,
                                   disturbance=dist, u_max=um))
    return masndo.Network(A_ADJ, agents, leader, pinning=H_PIN)


TIMES = np.linspace(0.0, H, 201)
LABELS = [f"A{i}_{s}[{l}]" for i in (1, 2) for s in ("y", "u")
          for l in range(M)]


@pytest.fixture(scope="module")
def oracle():
    return ClippedLoop().outputs(TIMES)


@pytest.fixture(scope="module")
def net():
    return network()


def _worst(result, oracle):
    return max(np.max(np.abs(result.signal(lab) - oracle[lab]))
               for lab in LABELS)


def test_oracle_saturates(oracle):
    """The case exercises the bound: A1's channel 0 is clipped for part of
    the run (its raw input beyond 1) and inside for the rest."""
    raw = oracle["A1_raw[0]"]
    assert np.any(np.abs(raw) > 1.2) and np.any(np.abs(raw) < 0.8)
    assert np.max(np.abs(oracle["A1_u[0]"])) == 1.0
    assert np.max(np.abs(oracle["A1_u[1]"])) > 1.0      # unbounded channel


def test_interconnect_matches_the_clipped_oracle(net, oracle):
    r = masndo.simulate(net, horizon=H, dt=0.01, method="DOP853",
                        rtol=1e-10, atol=1e-12)
    assert np.allclose(r.time, TIMES)
    assert _worst(r, oracle) < 1e-6
    assert np.max(np.abs(r.signal("A1_u[0]"))) <= 1.0


@pytest.mark.parametrize("backend", [
    "numpy", pytest.param("numba", marks=pytest.mark.slow)])
def test_fused_matches_the_clipped_oracle(net, oracle, backend):
    from masndo.fast.fused import FusedLoop
    loop = FusedLoop(net, backend=backend)
    assert len(loop.groups) == 2          # A1 saturated, A2 not
    r = loop.simulate(horizon=H, dt=0.01, method="DOP853", rtol=1e-10,
                      atol=1e-12)
    assert _worst(r, oracle) < 1e-6


def test_network_fmu_matches_the_clipped_oracle(net, oracle, tmp_path):
    pytest.importorskip("fmpy")
    from fmpy import simulate_fmu
    from masndo.fmu import export_network_fmu
    fmu = export_network_fmu(net, tmp_path / "sat.fmu")
    r = simulate_fmu(fmu, fmi_type="ModelExchange", solver="CVode",
                     relative_tolerance=1e-12, stop_time=H,
                     output_interval=0.01, output=LABELS)
    assert max(np.max(np.abs(r[lab] - oracle[lab])) for lab in LABELS) \
        < 1e-6


def test_controller_fmu_matches_the_agents_blocks(net, tmp_path):
    """A1's controller FMU against its python-control blocks
    (`ClosedLoop.agent_subsystem`) at random states and inputs, channel 0
    saturated at some: derivatives and outputs to 1e-12 relative."""
    pytest.importorskip("fmpy")
    from helpers import ModelExchange, controller_fmu_point
    from masndo.fmu import export_controller_fmu
    path = export_controller_fmu(net, "A1", tmp_path / "A1.fmu")
    rng = np.random.default_rng(5)
    saturated = expected = 0
    bound = float(net.agents[0].u_max[0])     # A1's channel 0
    with net.closed_loop() as loop, ModelExchange(path, "sat") as me:
        sub = loop.agent_subsystem("A1")
        for k in range(8):
            t = rng.uniform(0, 5)
            scale = 0.7 if k % 2 else 1e-3     # saturated, or not
            x = rng.normal(scale=scale, size=sub.nstates)
            u = rng.normal(scale=scale, size=sub.ninputs)
            err, pairs = controller_fmu_point(me, sub, "A1", t, x, u)
            assert err < 1e-12
            for name, (val, want) in pairs.items():
                assert abs(val - want) <= 1e-12 * (1 + abs(want)), name
            expected += abs(pairs["u[0]"][1]) >= bound  # the blocks' clip
            saturated += abs(pairs["u[0]"][0]) == bound
    assert saturated == expected        # clipped where the blocks clip


def test_law_jacobian_is_zero_outside_the_bound(net):
    """The exact Jacobian of A1's law2 (the block publishing u) against
    central differences of its output, at random points where channel 0's
    unsaturated law (the same block without u_max) is beyond the bound and
    inside it (not within 1e-3 of the corner): the saturated row is
    exactly 0, the unsaturated rows are the unsaturated block's."""
    from masndo.blocks.generated import _Resolver, _generated
    from masndo.protocols.params import default_values
    d = net.definition(0)
    d0 = net.protocol_spec.definition(d.model, True, saturate=False)
    g, g0 = (_generated(x, "law2", 1, True, None) for x in (d, d0))
    defaults = default_values(net.protocol_spec, net.agents[0], True, "A1")
    p, p0 = (_Resolver(x, "A1", defaults, y.entries).default
             for x, y in ((d, g), (d0, g0)))
    st = np.array([1.0, 1.0, 1.0])
    ui = g.outputs.index("u[0]")
    x = np.zeros(0)
    rng = np.random.default_rng(3)
    seen = {"out": 0, "in": 0}
    for _ in range(200):
        u = rng.normal(scale=1.5, size=g.shape[1])
        raw = g0.output(x, u, p0, st)[ui]
        if abs(abs(raw) - 1.0) < 1e-3:
            continue
        kind = "in" if abs(raw) < 1.0 else "out"
        if seen[kind] >= 3:
            continue
        seen[kind] += 1
        D, D0 = g.jacobian(x, u, p, st)[3], g0.jacobian(x, u, p0, st)[3]
        fd = np.empty_like(D)
        for k in range(u.size):
            e = np.zeros(u.size)
            e[k] = 1e-6
            fd[:, k] = (g.output(x, u + e, p, st) -
                        g.output(x, u - e, p, st)) / 2e-6
        assert np.allclose(D, fd, rtol=0, atol=1e-6)
        rows = [r for r in range(D.shape[0]) if r != ui]
        assert np.array_equal(D[rows], D0[rows])
        if kind == "out":
            assert np.all(D[ui] == 0.0) and np.any(D0[ui] != 0.0)
        else:
            assert np.array_equal(D[ui], D0[ui])
    assert seen == {"out": 3, "in": 3}


def test_linearize_along_matches_central_differences(net):
    """`linearize_along` with the exact Jacobians against central
    differences of the loop, at times with A1's channel 0 saturated (0,
    0.3 s) and inside the bound (0.9 s)."""
    from masndo.analysis.linearize import linearize_along
    with net.closed_loop() as loop:
        r = masndo.simulate(loop, horizon=1.0, dt=0.01)
        ts = [0.0, 0.3, 0.9]
        u0 = np.abs(r.signal("A1_u[0]"))[[0, 30, 90]]
        assert np.all(u0[:2] == 1.0) and u0[2] < 0.9
        exact = linearize_along(loop, r, ts)
        cd = linearize_along(loop, r, ts, method="central-difference")
    for k in range(len(ts)):
        A, Acd = np.asarray(exact.A[k]), np.asarray(cd.A[k])
        assert np.max(np.abs(A - Acd)) < 1e-6 * max(1.0, np.abs(Acd).max())


def _raw_input(r, agent, b):
    """The unsaturated law ``u_raw = -C2 z2 - b z1 - F2 - Dhat2 +
    (alpha1 - abar1) / tau`` (abar1 = x2 - z2) from a run's logged
    signals."""
    sig = {k: r.agent_signal(agent, k) for k in
           ("x1", "x2", "z1", "z2", "Dhat2", "alpha1")}
    x1, x2 = sig["x1"], sig["x2"]
    f2 = np.array([CPAR * x1[0] * x2[0] / (x1[0] ** 2 + 1),
                   x2[1] * np.cos(x1[0]) * np.sin(x2[0])])
    return (-C2 * sig["z2"] - b * sig["z1"] - f2 - sig["Dhat2"] +
            (sig["alpha1"] - (x2 - sig["z2"])) / TAU)


def test_sampled_loop_saturates(net, oracle):
    """The sampled loop (h = 1 ms): the logged u is the clipped law of the
    logged signals at every output time; the outputs follow the clipped
    oracle to the sampling error (measured 1.1e-2 on y), which the
    unclipped loop misses by far more."""
    r = masndo.simulate(net.sampled_loop(1e-3), horizon=H, dt=0.01)
    for i, b in enumerate(ClippedLoop.b):
        raw = _raw_input(r, f"A{i + 1}", b)
        u = r.agent_signal(f"A{i + 1}", "u")
        want = np.clip(raw, -UMAX[i][:, None], UMAX[i][:, None])
        assert np.allclose(u, want, rtol=1e-9, atol=1e-9)
    assert np.max(np.abs(r.signal("A1_u[0]"))) == 1.0
    free = ClippedLoop(np.full((N, M), np.inf)).outputs(TIMES)
    ys = [f"A{i}_y[{l}]" for i in (1, 2) for l in range(M)]
    err = max(np.max(np.abs(r.signal(k) - oracle[k])) for k in ys)
    off = max(np.max(np.abs(free[k] - oracle[k])) for k in ys)
    assert err < 0.02 and off > 5 * err


def test_umax_param_changes_the_bound(net):
    """``A1_umax`` through python-control's params: a tighter bound is
    the applied one (inf leaves the channel unbounded)."""
    r = masndo.simulate(net, horizon=0.5, dt=0.01,
                        params={"A1_umax": [0.5, np.inf]})
    assert np.max(np.abs(r.signal("A1_u[0]"))) == 0.5
    assert np.max(np.abs(r.signal("A1_u[1]"))) > 0.5


@pytest.mark.parametrize("bad", [0.0, -1.0, [1.0, 0.0], [1.0, np.nan],
                                 [1.0, 2.0, 3.0], "2", [True, 1.0],
                                 [[1.0, 2.0]]])
def test_agent_refuses_bad_u_max(bad):
    with pytest.raises(DimensionError, match=r"agent A1: u_max.*> 0"):
        masndo.Agent("paper", x0=X0[0], C=[C1, C2],
                     u_max=bad).resolved("A1")


def test_params_refuse_bad_umax(net):
    with pytest.raises(MasndoError, match=r"A1_umax.*> 0"):
        masndo.simulate(net, horizon=0.1, params={"A1_umax": [-1.0, 1.0]})
    with pytest.raises(MasndoError, match=r"A2_umax"):
        masndo.simulate(net, horizon=0.1, params={"A2_umax": 1.0})


def test_scenario_u_max_and_its_refusals():
    from masndo.io.scenario import load_scenario, parse_scenario
    data = copy.deepcopy(load_scenario("paper").source)
    data["defaults"]["u_max"] = 2.0
    data["agents"][2]["u_max"] = [1.0, float("inf")]
    sc = parse_scenario(data)
    assert [list(a.u_max) for a in sc.network.agents] == \
        [[2.0, 2.0], [2.0, 2.0], [1.0, np.inf], [2.0, 2.0]]
    data["defaults"]["u_max"] = -2.0
    data["agents"][1]["u_max"] = [1.0, 2.0, 3.0]
    data["agents"][2]["u_max"] = "big"
    with pytest.raises(MasndoError) as err:
        parse_scenario(data)
    text = str(err.value)
    for where, found in (("defaults.u_max", "-2.0"),
                         ("agents[1] (A2).u_max", "[1.0, 2.0, 3.0]"),
                         ("agents[2] (A3).u_max", "'big'")):
        assert f"`{where}` must be a number (every input channel) or 2 " \
            f"numbers (one per input channel), each > 0" in text
        assert f"found {found}" in text
    assert "not of shape (3,)" in text


def test_user_protocol_may_not_saturate():
    """The saturation is the generator's: a protocol's own blocks using
    it are refused like any switching function."""
    from masndo.errors import ProtocolError
    from masndo.protocols import Corrected
    from masndo.protocols.saturation import saturate

    class Clipped(Corrected):
        name = "clipped_test"

        def level(self, a, q):
            blk = super().level(a, q)
            if q == a.n:
                blk.outputs["u"] = saturate(blk.outputs["u"],
                                            [1.0] * a.s)
            return blk

    from masndo.models import get_model
    with pytest.raises(ProtocolError, match="Saturation.*Agent.u_max"):
        Clipped().definition(get_model("paper"))


@pytest.fixture(scope="module")
def paper_runs():
    from masndo.io.scenario import load_scenario, parse_scenario
    sc = load_scenario("paper")
    data = copy.deepcopy(sc.source)
    data["defaults"]["u_max"] = 2.0
    sat = parse_scenario(data)
    return (sc.run(engine="interconnect", horizon=0.5),
            sat.run(engine="interconnect", horizon=0.5), sat)


def test_paper_claim_inputs_within_2(paper_runs):
    free, sat, _ = paper_runs
    names = free.loop.network.names

    def umax(r):
        return max(np.abs(r.agent_signal(a, "u")).max() for a in names)

    assert umax(free) > 2.0           # the claim fails without saturation
    assert umax(sat) == 2.0           # reached, never exceeded
