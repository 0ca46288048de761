"""The ``leader_observer`` protocol (`masndo.protocols.leader_observer`)
and the leader's exosystem (`masndo.blocks.sources.exosystem`).

Oracles:

- the exosystem: ``Q expm(S t) v0`` against the sums of sinusoids written
  out with numpy (and ``Q S expm(S t) v0`` against their derivative);
- the observer's estimate error on the 2-agent chain leader -> A1 -> A2
  (a21 = h1 = a, h2 = 0): ``e1 = e^{St} e^{-mu a t} e1(0)``, ``e2 =
  e^{St} e^{-mu a t} (e2(0) + mu a t e1(0))``, against the simulated vhat
  (interconnect and fused, rtol 1e-11: within 1e-8), and the decay rate
  mu a read off |e1(t)| (``e^{St}`` is orthogonal);
- a second implementation written here: the whole leader-observer loop of
  a 3-agent paper-model network as one numpy right-hand side (solve_ivp,
  DOP853, rtol 1e-11) against masndo's interconnect and fused outputs
  (within 1e-7);
- the sampled loop's observer against the exact zero-order-hold recursion
  computed here with `scipy.linalg.expm` (1e-12);
- the linearisation's observer block against ``S - mu b I``;
- the network FMU's derivatives and outputs against the interconnect's,
  and the pinned agent's controller FMU against its blocks, at random
  points (1e-12 relative);
- the paper scenario: the observers' error against the network's closed
  form ``(e^{-mu (L + H) t} kron e^{S t}) E(0)`` (1e-8), and both protocols
  tracking within 1 % after 5 s.
"""

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.linalg import expm

import masndo
from masndo.blocks.ndo import LinearGain
from masndo.blocks.sources import (
    Sinusoid, SumOfSinusoids, exosystem, exosystem_states)
from masndo.errors import ProtocolError, ScenarioError, SettingsError
from masndo.fast.fused import FusedLoop
from masndo.protocols import LeaderObserver, get_protocol
from masndo.protocols.leader_observer import MU_DEFAULT

TIGHT = dict(method="DOP853", rtol=1e-11, atol=1e-12)

#: a leader with an offset, a phase, a w = 0 term and two frequencies
LEADER = [SumOfSinusoids([Sinusoid(1.0, 0.5, 0.3), Sinusoid(0.2, 0.0, 1.0)],
                         offset=0.2),
          SumOfSinusoids([Sinusoid(0.5, 0.8, -0.4), Sinusoid(0.3, -1.3)])]


def _sum(terms, offset, t, k=0):
    """``d^k/dt^k [offset + sum A sin(w t + ph)]`` written out."""
    out = offset * (k == 0) + 0.0 * t
    for A, w, ph in terms:
        out = out + A * w ** k * np.sin(w * t + ph + k * np.pi / 2)
    return out


def _states(result, label):
    """A state of a run over time, by label (``A1_exo_vhat[0]``)."""
    labels = list(result.response.state_labels)
    return result.response.states[labels.index(label)]


def _vhat(result, agent, k):
    return np.array([_states(result, f"{agent}_exo_vhat[{r}]")
                     for r in range(k)])


# -- the exosystem ------------------------------------------------------------

def test_exosystem_reproduces_the_sinusoids():
    S, Q, v0 = exosystem(LEADER)
    # sin and cos of 3 terms with w != 0, one constant (offset + w = 0 term)
    assert S.shape == (7, 7) and Q.shape == (2, 7)
    raw = [[(1.0, 0.5, 0.3), (0.2, 0.0, 1.0)], [(0.5, 0.8, -0.4),
                                                (0.3, -1.3, 0.0)]]
    offsets = [0.2, 0.0]
    states = exosystem_states(LEADER)
    for t in (0.0, 0.7, 3.1, 12.5):
        v = expm(S * t) @ v0
        for l in range(2):
            assert Q[l] @ v == pytest.approx(_sum(raw[l], offsets[l], t),
                                             abs=1e-13)
            assert Q[l] @ S @ v == pytest.approx(
                _sum(raw[l], offsets[l], t, 1), abs=1e-13)
        assert np.allclose([c(t) for c in states], v, rtol=0, atol=1e-13)


def test_leader_block_publishes_the_exosystem_state():
    from masndo.blocks.sources import leader_block
    S, Q, v0 = exosystem(LEADER)
    blk = leader_block(LEADER, exosystem=True)
    y = blk.output(2.3, [], [])
    labels = list(blk.output_labels)
    v = np.array([y[labels.index(f"v0[{r}]")] for r in range(S.shape[0])])
    assert np.allclose(v, expm(S * 2.3) @ v0, rtol=0, atol=1e-13)
    assert "v0[0]" not in leader_block(LEADER).output_labels


# -- the 2-agent closed form ---------------------------------------------------

A_W, MU = 1.5, 2.0           # a21 = h1 = a; the observer gain


def _chain(protocol="leader_observer", leader=None, mu=MU):
    """leader -> A1 -> A2: A2 receives from A1 (a21 = a), A1 pinned (h1 =
    a), directed."""
    leader = leader or [SumOfSinusoids([Sinusoid(1.0, 0.5)]),
                        SumOfSinusoids([Sinusoid(0.5, 1.2, 0.4)],
                                       offset=0.3)]
    gains = {} if mu is None else {"mu": mu}
    agents = [masndo.Agent("paper", x0=[0.2, -0.1, 0.0, 0.1], C=[4.0, 4.0],
                           tau=0.05, gains=gains),
              masndo.Agent("paper", x0=[-0.3, 0.2, 0.1, 0.0], C=[4.0, 4.0],
                           tau=0.05, gains=gains)]
    A = np.array([[0.0, 0.0], [A_W, 0.0]])
    return masndo.Network(A, agents, leader, pinning=[A_W, 0.0],
                          protocol=protocol, directed=True)


@pytest.fixture(scope="module")
def chain():
    return _chain()


def _closed_form(net, t):
    S, _, v0 = exosystem(net.leader)
    rate = MU * A_W
    e10 = e20 = -v0                                  # vhat(0) = 0
    e1 = np.array([expm(S * s) @ e10 * np.exp(-rate * s) for s in t]).T
    e2 = np.array([expm(S * s) @ (e20 + rate * s * e10) * np.exp(-rate * s)
                   for s in t]).T
    v = np.array([expm(S * s) @ v0 for s in t]).T
    return e1, e2, v


@pytest.fixture(scope="module")
def chain_runs(chain):
    inter = masndo.simulate(chain, horizon=3.0, dt=0.05, **TIGHT)
    fused = FusedLoop(chain, backend="numpy").simulate(horizon=3.0, dt=0.05,
                                                       **TIGHT)
    return {"interconnect": inter, "fused": fused}


@pytest.mark.parametrize("engine", ["interconnect", "fused"])
def test_estimate_error_decays_as_the_closed_form(chain, chain_runs, engine):
    run = chain_runs[engine]
    k = chain.protocol_spec.order
    e1, e2, v = _closed_form(chain, run.time)
    assert np.max(np.abs(_vhat(run, "A1", k) - v - e1)) < 1e-8
    assert np.max(np.abs(_vhat(run, "A2", k) - v - e2)) < 1e-8
    # the rate mu a: |e1(t)| = e^{-mu a t} |e1(0)| (e^{St} orthogonal)
    n1 = np.linalg.norm(_vhat(run, "A1", k) - v, axis=0)
    slope = np.polyfit(run.time[:30], np.log(n1[:30]), 1)[0]
    assert slope == pytest.approx(-MU * A_W, rel=1e-6)
    # yhat = Q vhat is the published estimate
    _, Q, _ = exosystem(chain.leader)
    yhat = np.array([run.signal(f"A2_yhat[{l}]") for l in range(2)])
    assert np.allclose(yhat, Q @ _vhat(run, "A2", k), rtol=0, atol=1e-12)


def test_only_pinned_agents_read_the_leader(chain):
    """The observer of the pinned A1 reads v0 (``leader__v0[k]``); no
    block of A2 but its monitor (the experimenter's tap e = y - y_r)
    reads the leader, and no block reads dy_r or ddy_r."""
    blocks = chain.blocks()
    for agent, pinned in (("A1", True), ("A2", False)):
        for name, sys in blocks[agent].items():
            ins = list(sys.input_labels)
            assert not any(s.startswith(("dyr", "ddyr")) for s in ins)
            reads = any(s.startswith(("yr", "leader__")) for s in ins)
            if name == "monitor":
                assert reads
            elif name == "exo" and pinned:
                assert "leader__v0[0]" in ins
            else:
                assert not reads, (agent, name, ins)
    assert "A1__vhat[0]" in blocks["A2"]["exo"].input_labels


# -- a second implementation: the whole loop in numpy ----------------------------

def _three_agents():
    A = np.array([[0, 1, 0], [1, 0, 2.0], [0, 2.0, 0]])
    h = np.array([1.0, 0.0, 0.5])
    x0s = [[0.3, -0.2, 0.1, 0.0], [-0.1, 0.4, 0.0, 0.2],
           [0.2, 0.1, -0.3, 0.1]]
    mus = [3.0, 2.0, 4.0]
    dist = [[SumOfSinusoids([Sinusoid(0.3, 0.5)]),
             SumOfSinusoids([Sinusoid(0.1, 0.3, 0.2)])],
            [SumOfSinusoids([Sinusoid(0.2, 0.7, 1.0)]),
             SumOfSinusoids((), offset=0.1)]]
    agents = [masndo.Agent("paper", x0=x0s[i], C=[4.0, [3.0, 5.0]],
                           tau=0.05, disturbance=dist, gains={"mu": mus[i]},
                           ndo=[LinearGain(2.0, p=[0.1, 0.0], m=2),
                                LinearGain(1.5, m=2)])
              for i in range(3)]
    net = masndo.Network(A, agents, LEADER, pinning=h,
                         protocol="leader_observer")
    return net, A, h, x0s, mus, dist


def _numpy_reference(A, h, x0s, mus, dist, horizon, dt):
    """The leader-observer loop of docs/guide/defining-protocols.md written
    out: per agent x1, x2, eta1, eta2, vhat, abar1 (paper model, G = I, c = 0.1)."""
    S, Q, v0 = exosystem(LEADER)
    k, N, c, tau = S.shape[0], 3, 0.1, 0.05
    C1, C2 = 4.0 * np.eye(2), np.diag([3.0, 5.0])
    L1, p1, L2, p2 = 2.0 * np.eye(2), np.array([0.1, 0.0]), 1.5 * np.eye(2), \
        np.zeros(2)
    nx = 10 + k
    dterms = [[(t.amplitude, t.frequency, t.phase) for t in c_.terms]
              for lv in dist for c_ in lv]
    doffs = [c_.offset for lv in dist for c_ in lv]
    states = exosystem_states(LEADER)

    def F1(x1):
        return np.array([x1[0] * np.sin(x1[0]), x1[1]])

    def F2(x1, x2):
        return np.array([c * x1[0] * x2[0] / (x1[0] ** 2 + 1),
                         x2[1] * np.cos(x1[0]) * np.sin(x2[0])])

    def split(X, i):
        z = X[i * nx:(i + 1) * nx]
        return z[0:2], z[2:4], z[4:6], z[6:8], z[8:8 + k], z[8 + k:10 + k]

    def laws(X, i, t):
        x1, x2, eta1, eta2, vh, abar = split(X, i)
        D1 = eta1 + L1 @ x1 + p1
        D2 = eta2 + L2 @ x2 + p2
        z1 = x1 - Q @ vh
        alpha = -F1(x1) - D1 + Q @ S @ vh - C1 @ z1
        dabar = (alpha - abar) / tau
        u = -C2 @ (x2 - abar) - z1 - F2(x1, x2) - D2 + dabar
        return D1, D2, alpha, dabar, u

    def rhs(t, X):
        v = np.array([s_(t) for s_ in states])
        d = np.array([_sum(dterms[r], doffs[r], t) for r in range(4)])
        out = np.empty_like(X)
        for i in range(N):
            x1, x2, eta1, eta2, vh, abar = split(X, i)
            D1, D2, alpha, dabar, u = laws(X, i, t)
            cons = sum(A[i, j] * (split(X, j)[4] - vh) for j in range(N))
            out[i * nx:(i + 1) * nx] = np.concatenate([
                F1(x1) + x2 + d[:2], F2(x1, x2) + u + d[2:],
                -L1 @ eta1 - L1 @ (L1 @ x1 + p1 + F1(x1) + x2),
                -L2 @ eta2 - L2 @ (L2 @ x2 + p2 + F2(x1, x2) + u),
                S @ vh + mus[i] * (cons + h[i] * (v - vh)), dabar])
        return out

    X0 = np.zeros(N * nx)
    for i in range(N):
        x1, x2 = np.array(x0s[i][:2]), np.array(x0s[i][2:])
        X0[i * nx:i * nx + 8] = np.concatenate([
            x1, x2, -(L1 @ x1 + p1), -(L2 @ x2 + p2)])
    for i in range(N):                    # abar1(0) = alpha1(0)
        X0[i * nx + 8 + k:(i + 1) * nx] = laws(X0, i, 0.0)[2]
    t = np.arange(0.0, horizon + dt / 2, dt)
    sol = solve_ivp(rhs, (0.0, horizon), X0, t_eval=t, **TIGHT)
    ys, us, yhats = [], [], []
    for kk in range(t.size):
        X = sol.y[:, kk]
        for i in range(N):
            ys.append(split(X, i)[0])
            us.append(laws(X, i, t[kk])[4])
            yhats.append(Q @ split(X, i)[4])
    shape = (t.size, N, 2)
    return (np.array(ys).reshape(shape), np.array(us).reshape(shape),
            np.array(yhats).reshape(shape))


def _outputs(run, base):
    return np.array([[run.signal(f"A{i + 1}_{base}[{l}]") for l in range(2)]
                     for i in range(3)]).transpose(2, 0, 1)


@pytest.fixture(scope="module")
def three():
    net, A, h, x0s, mus, dist = _three_agents()
    ref = _numpy_reference(A, h, x0s, mus, dist, 2.0, 0.05)
    return net, ref


@pytest.mark.parametrize("engine", ["interconnect", "fused"])
def test_loop_matches_a_numpy_implementation(three, engine):
    net, (y, u, yhat) = three
    if engine == "fused":
        run = FusedLoop(net, backend="numpy").simulate(horizon=2.0, dt=0.05,
                                                       **TIGHT)
    else:
        run = masndo.simulate(net, horizon=2.0, dt=0.05, **TIGHT)
    assert np.max(np.abs(_outputs(run, "y") - y)) < 1e-7
    assert np.max(np.abs(_outputs(run, "yhat") - yhat)) < 1e-7
    assert np.max(np.abs(_outputs(run, "u") - u)) < 1e-6 * (
        1 + np.max(np.abs(u)))


@pytest.mark.slow
def test_numba_kernels_match_the_numpy_implementation(three):
    pytest.importorskip("numba")
    net, (y, u, yhat) = three
    run = FusedLoop(net, backend="numba").simulate(horizon=2.0, dt=0.05,
                                                   rtol=1e-11, atol=1e-12)
    assert np.max(np.abs(_outputs(run, "y") - y)) < 1e-7
    assert np.max(np.abs(_outputs(run, "yhat") - yhat)) < 1e-7


# -- sampled loop and linearisation ---------------------------------------------

def test_sampled_observer_is_the_exact_zero_order_hold(chain):
    """vhat_{k+1} = Ad vhat_k + Bd (mu a_ij vhat_j,k + mu h v0(t_k)) with
    (Ad, Bd) from expm of the augmented matrix [[S - mu b I, I], [0, 0]] h:
    the neighbours' vhat and v0 held over a sample."""
    step = 0.05
    run = masndo.simulate(chain.sampled_loop(step), horizon=1.0, dt=step)
    S, _, v0 = exosystem(chain.leader)
    k = S.shape[0]

    def zoh(b):
        M = np.zeros((2 * k, 2 * k))
        M[:k, :k] = S - MU * b * np.eye(k)
        M[:k, k:] = np.eye(k)
        E = expm(M * step)
        return E[:k, :k], E[:k, k:]

    (A1d, B1d), (A2d, B2d) = zoh(A_W), zoh(A_W)
    v1, v2 = np.zeros(k), np.zeros(k)
    states = exosystem_states(chain.leader)
    ref1, ref2 = [v1], [v2]
    for tk in run.time[:-1]:
        vk = np.array([c(tk) for c in states])
        v1, v2 = (A1d @ v1 + B1d @ (MU * A_W * vk),
                  A2d @ v2 + B2d @ (MU * A_W * v1))
        ref1.append(v1)
        ref2.append(v2)
    assert np.max(np.abs(_vhat(run, "A1", k) - np.array(ref1).T)) < 1e-12
    assert np.max(np.abs(_vhat(run, "A2", k) - np.array(ref2).T)) < 1e-12


def test_linearisation_of_the_observer(chain, chain_runs):
    from masndo.analysis.linearize import linearize_along
    loop = chain.closed_loop()
    run = masndo.simulate(loop, horizon=0.2, dt=0.1)
    lin = linearize_along(loop, run, [0.1])
    S, _, _ = exosystem(chain.leader)
    k = S.shape[0]
    labels = list(loop.system.state_labels)
    r1 = [labels.index(f"A1_exo_vhat[{r}]") for r in range(k)]
    r2 = [labels.index(f"A2_exo_vhat[{r}]") for r in range(k)]
    Alin = lin.A[0]
    assert np.allclose(Alin[np.ix_(r1, r1)], S - MU * A_W * np.eye(k),
                       rtol=0, atol=1e-14)
    assert np.allclose(Alin[np.ix_(r2, r2)], S - MU * A_W * np.eye(k),
                       rtol=0, atol=1e-14)
    assert np.allclose(Alin[np.ix_(r2, r1)], MU * A_W * np.eye(k),
                       rtol=0, atol=1e-14)
    assert np.allclose(Alin[np.ix_(r1, r2)], 0.0, rtol=0, atol=0)
    loop.close()


# -- the network FMU ------------------------------------------------------------

def test_network_fmu_matches_the_interconnect(chain, tmp_path):
    pytest.importorskip("fmpy")
    from fmpy.validation import validate_fmu
    from helpers import ModelExchange, network_fmu_errors, random_points
    from masndo.fmu import export_network_fmu
    path = export_network_fmu(chain, tmp_path / "lo.fmu")
    assert validate_fmu(str(path)) == []
    rng = np.random.default_rng(5)
    with chain.closed_loop() as loop, ModelExchange(path) as me:
        for t, x, u in random_points(loop, rng, 4):
            assert max(network_fmu_errors(me, loop.system, t, x, u)) < 1e-12


def test_network_fmu_exosystem_parameters_are_constants(tmp_path):
    """The leader parameters the compiled exosystem S depends on (every
    frequency; the offset and w = 0 amplitudes of a component without a
    constant state) are constants in the network FMU (local, variability
    constant): fmpy refuses to set them, the other leader parameters stay
    settable (a changed amplitude gives the interconnect of that leader:
    the exosystem state v0 follows it), and the FMU passes fmpy's
    validation and the FMI Compliance Checker."""
    pytest.importorskip("fmpy")
    from fmpy import read_model_description, simulate_fmu
    from fmpy.validation import validate_fmu
    from fmu_fixtures import compliance_log, compliance_problems
    from helpers import ModelExchange, network_fmu_errors, random_points
    from masndo.fmu import export_network_fmu
    # component 0: an offset, a w = 0 term (a constant state); component
    # 1: no constant state
    leader = [SumOfSinusoids([Sinusoid(1.0, 0.5, 0.3),
                              Sinusoid(0.2, 0.0, 1.0)], offset=0.2),
              SumOfSinusoids([Sinusoid(0.5, 1.2, 0.4),
                              Sinusoid(0.0, 0.0, 0.0)])]
    net = _chain(leader=leader)
    path = export_network_fmu(net, tmp_path / "lo.fmu")
    assert validate_fmu(str(path)) == []
    for kind in ("me", "cs"):
        log = compliance_log(path, kind, stop_time=1.0)
        if log is not None:
            assert compliance_problems(log) == []
    md = read_model_description(path)
    var = {v.name: v for v in md.modelVariables}
    constant = {"leader.yr[0].frequency[1]", "leader.yr[0].frequency[2]",
                "leader.yr[1].frequency[1]", "leader.yr[1].frequency[2]",
                "leader.yr[1].offset", "leader.yr[1].amplitude[2]"}
    leader_vars = {n for n in var if n.startswith("leader.")}
    assert {n for n in leader_vars if var[n].variability == "constant"} \
        == constant
    for n in constant:
        assert (var[n].causality, var[n].initial) == ("local", "exact")
    for n in leader_vars - constant:
        assert (var[n].causality, var[n].variability) == ("parameter",
                                                          "fixed")
    for n in sorted(constant):
        with pytest.raises(Exception, match="could not be set"):
            simulate_fmu(str(path), stop_time=0.01,
                         start_values={n: float(var[n].start) + 0.5})
    # a settable leader parameter: the loop of that leader
    other = _chain(leader=[SumOfSinusoids(
        [Sinusoid(0.6, 0.5, 0.3), Sinusoid(0.2, 0.0, 1.0)], offset=-0.1),
        leader[1]])
    rng = np.random.default_rng(2)
    start = {"leader.yr[0].amplitude[1]": 0.6, "leader.yr[0].offset": -0.1}
    with other.closed_loop() as loop, ModelExchange(path, start=start) as me:
        for t, x, u in random_points(loop, rng, 3):
            assert max(network_fmu_errors(me, loop.system, t, x, u)) < 1e-12


def test_controller_fmu_matches_the_agents_blocks(chain, tmp_path):
    """The pinned A1's controller FMU (inputs its plant's states, yr and
    the leader's v0[k]) against its blocks interconnected
    (`ClosedLoop.agent_subsystem`, which reads ``leader__v0[k]``)."""
    pytest.importorskip("fmpy")
    from helpers import ModelExchange, controller_fmu_point
    from masndo.fmu import export_controller_fmu
    path = export_controller_fmu(chain, "A1", tmp_path / "c1.fmu")
    k = chain.protocol_spec.order
    rng = np.random.default_rng(11)
    with chain.closed_loop() as loop, ModelExchange(path) as me:
        assert [nm for nm in me.inputs if nm.startswith("v0")] == \
            [f"v0[{r}]" for r in range(k)]
        sub = loop.agent_subsystem("A1")
        for _ in range(4):
            t = rng.uniform(0, 10)
            x = rng.normal(scale=0.7, size=sub.nstates)
            u = rng.normal(scale=0.7, size=sub.ninputs)
            err, pairs = controller_fmu_point(me, sub, "A1", t, x, u)
            assert err < 1e-12
            for nm, (val, want) in pairs.items():
                assert abs(val - want) < 1e-12 * (1 + abs(want)), nm


# -- tracking on the paper scenario ---------------------------------------------

@pytest.mark.slow
def test_paper_scenario_tracks_with_either_protocol():
    """6 s of the paper scenario (fused, numpy): after 5 s both protocols
    track within 1 % of |y_r| = 1.  The leader observer's estimate error
    is the network's closed form: with an undirected graph, ``E(t) =
    (e^{-mu (L + H) t} kron e^{S t}) E(0)``, E the agents' vhat_i - v0
    stacked (``I kron S`` and ``(L + H) kron I`` commute)."""
    sc = masndo.load_scenario("paper")
    out = {}
    for proto in ("corrected", "leader_observer"):
        net = sc.with_options(protocol=proto).network
        run = FusedLoop(net, backend="numpy").simulate(
            horizon=6.0, dt=0.05, rtol=1e-10, atol=1e-12)
        after = run.time >= 5.0
        e = np.array([run.agent_signal(a, "e") for a in net.names])
        out[proto] = np.max(np.abs(e[:, :, after]))
    top = net.topology
    M = np.diag(top.A.sum(axis=1)) - top.A + np.diag(top.h)
    S, _, v0 = exosystem(net.leader)
    k, mu = S.shape[0], MU_DEFAULT
    E0 = np.tile(-v0, 4)
    for j, t in enumerate(run.time):
        ref = np.kron(expm(-mu * M * t), expm(S * t)) @ E0
        v = expm(S * t) @ v0
        got = np.concatenate([_vhat(run, a, k)[:, j] - v
                              for a in net.names])
        assert np.max(np.abs(got - ref)) < 1e-8
    assert out["corrected"] < 1e-2
    assert out["leader_observer"] < 1e-2


# -- the definition and its refusals ------------------------------------------

def test_bound_protocol_keys_on_the_exosystem(chain):
    spec = chain.protocol_spec
    again = get_protocol("leader_observer").for_leader(chain.leader)
    assert again == spec and hash(again) == hash(spec)
    model = chain.agents[0].model
    assert again.definition(model) is spec.definition(model)
    other = get_protocol("leader_observer").for_leader(LEADER)
    assert other != spec
    assert other.definition(model) is not spec.definition(model)
    with pytest.raises(ProtocolError, match="not bound to a leader"):
        LeaderObserver().definition(model)
    with pytest.raises(ProtocolError, match="zero"):
        _chain(leader=[SumOfSinusoids(), SumOfSinusoids()])


def test_gains_and_mu(chain):
    assert chain.parameter_values(0)["mu"] == pytest.approx([MU])
    assert chain.parameter_values(0, {"A1_mu": 7.0})["mu"] == \
        pytest.approx([7.0])
    assert "A2_mu" in chain.closed_loop().params
    default = _chain(mu=None)
    assert default.parameter_values(1)["mu"][0] > 0
    with pytest.raises(SettingsError) as err:
        agents = [masndo.Agent("paper", x0=[0] * 4, C=[4.0, 4.0],
                               gains={"nu": 1.0, "mu": -2.0})] * 2
        masndo.Network(np.array([[0, 0], [1.0, 0]]), agents, LEADER,
                       pinning=[1, 0], protocol="leader_observer",
                       directed=True)
    text = str(err.value)
    assert "gains['nu']" in text and "no gain 'nu'" in text
    assert "gains['mu']" in text and "> 0" in text
    with pytest.raises(SettingsError, match="must be > 0"):
        masndo.simulate(chain, horizon=0.1, params={"mu": 0.0})


def test_agent_gains_refuse_field_gains_and_apply_mu():
    """`Agent.gains` holds only the gains no Agent field holds: C1, tau1,
    L1, p1, Dhat01 and umax are refused in one error naming each item, the
    rule and the field to set (so `monte_carlo` and `check_design`, which
    read the fields, see the loop's gains); the leader observer's own
    ``mu`` is applied: the blocks' parameters are those of
    ``params={"A1_mu": 3.0}`` on the default loop."""
    import dataclasses
    from helpers import ring_network
    net = ring_network("paper", N=3)
    ags = list(net.agents)
    held = {"C1": 50.0, "tau1": 0.1, "L1": 2.0, "p1": [0.0, 0.0],
            "Dhat01": [0.0, 0.0], "umax": 2.0}
    fields = {"C1": "C", "tau1": "tau", "L1": "ndo", "p1": "ndo",
              "Dhat01": "Dhat0", "umax": "u_max"}
    with pytest.raises(SettingsError) as err:
        net.with_agents([dataclasses.replace(ags[0], gains=held)] + ags[1:])
    problems = err.value.problems
    assert len(problems) == len(held)
    for name, field in fields.items():
        line = next(p for p in problems if f"gains[{name!r}]" in p)
        assert "agent A1" in line and f"set `Agent.{field}`" in line
        assert "no Agent field holds" in line
    lo = ring_network("paper", N=3, protocol="leader_observer")
    ags = list(lo.agents)
    via_gains = lo.with_agents([dataclasses.replace(
        ags[0], gains={"mu": 3.0})] + ags[1:])
    assert via_gains.parameter_values(0)["mu"] == pytest.approx([3.0])
    assert lo.parameter_values(0)["mu"] == pytest.approx([MU_DEFAULT])
    x = via_gains.closed_loop()
    y = lo.closed_loop()
    want = dict(y.params, A1_mu=np.array([3.0]))
    assert set(x.params) == set(want)
    assert all(np.array_equal(x.params[k], want[k]) for k in want)
    x.close()
    y.close()


def test_scenario_gains_key():
    from masndo.io.scenario import parse_scenario, read_toml, \
        shipped_scenario
    data = read_toml(shipped_scenario("paper"))
    data["protocol"] = "leader_observer"
    data["defaults"]["gains"] = {"mu": 5.0}
    data["agents"][1]["gains"] = {"mu": 8.0}
    net = parse_scenario(data).network
    assert [float(net.parameter_values(i)["mu"][0]) for i in range(4)] == \
        [5.0, 8.0, 5.0, 5.0]
    data["agents"][0]["gains"] = {"nu": 1.0, "mu": -1.0}
    with pytest.raises(ScenarioError) as err:
        parse_scenario(data)
    text = str(err.value)
    assert "agents[0] (A1).gains.nu" in text and "agents[0] (A1).gains.mu" \
        in text
    # a gain an agent key holds is refused at its key, with the key to set
    data["agents"][0]["gains"] = {"mu": 3.0}
    data["defaults"]["gains"] = {"C1": 50.0, "tau1": 0.1, "Dhat02": 0.0}
    with pytest.raises(ScenarioError) as err:
        parse_scenario(data)
    problems = [p for p in err.value.problems if "gains" in p]
    assert len(problems) == 3
    for name, key in (("C1", "C"), ("tau1", "tau"), ("Dhat02", "Dhat0")):
        line = next(p for p in problems if f"`defaults.gains.{name}`" in p)
        assert f"the agent key `{key}` holds" in line
        assert f"set `{key}` (in the agent's table or [defaults])" in line


def test_monte_carlo_gain_draws_reach_the_loop():
    """With ``gains = {mu = ...}`` (no field-backed gain in `gains`),
    `monte_carlo`'s gain draws are the loop's: run r's C1 (the blocks'
    parameter values) is the scenario's C1 times the drawn factor, and mu
    stays the scenario's."""
    from masndo.fast.batch import monte_carlo
    from masndo.io.scenario import parse_scenario, read_toml, \
        shipped_scenario
    data = read_toml(shipped_scenario("paper"))
    data["protocol"] = "leader_observer"
    data["defaults"]["gains"] = {"mu": 4.0}
    sc = parse_scenario(data)
    base = sc.network
    nets, draws = monte_carlo(sc, 2, seed=5, gain=0.5)
    factors = set()
    for net, drawn in zip(nets, draws):
        for i, name in enumerate(net.names):
            for q in (1, 2):
                f = drawn["gain"][f"{name}_C{q}"]
                factors.add(f)
                want = f * base.parameter_values(i)[f"C{q}"]
                assert np.allclose(net.parameter_values(i)[f"C{q}"], want,
                                   rtol=1e-15, atol=0)
            assert net.parameter_values(i)["mu"] == pytest.approx([4.0])
    assert len(factors) == 2 * 2 * len(base.names) and 1.0 not in factors
