"""Linearisation along trajectories (masndo.analysis.linearize) and the blocks'
Jacobians (masndo.blocks.jacobian).

Oracles: central differences of each block's own functions (property test
over random points), a linear system's own matrices, central differences
of the whole interconnect (python-control's evaluation), the nonlinear
difference of two tight simulations for the linear time-varying model, and
the native plant's SymPy Jacobian for an FMU's directional derivatives.
"""

import numpy as np
import pytest
import control as ct
from hypothesis import given, settings, strategies as st, HealthCheck

import masndo
from masndo.blocks.jacobian import (
    block_jacobian, central_difference_jacobian)
from masndo.analysis.linearize import Linearization, linearize_along, linearize_at

from helpers import ring_network

MODELS = ("paper", "arm", "flexible_joint", "overactuated")


def _ring(model, protocol="corrected", N=3):
    return ring_network(model, N=N, protocol=protocol)


@pytest.fixture(scope="module")
def loops():
    out = {}
    for model in MODELS:
        for protocol in ("corrected", "paper"):
            out[model, protocol] = _ring(model, protocol).closed_loop()
    return out


def _rel(a, b):
    scale = max(1.0, float(np.max(np.abs(b)))) if b.size else 1.0
    return float(np.max(np.abs(a - b))) / scale if a.size else 0.0


# ------------------------------------------------------ block Jacobians

@settings(max_examples=25, derandomize=True, database=None, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(seed=st.integers(0, 2 ** 32 - 1),
       case=st.sampled_from([(m, p) for m in MODELS
                             for p in ("corrected", "paper")]))
def test_block_jacobians_agree_with_central_differences(loops, seed, case):
    """Every block of every model's loop: its exact / complex-step
    Jacobians equal central differences of its own functions to 1e-6
    relative at a random point."""
    rng = np.random.default_rng(seed)
    loop = loops[case]
    for sys in loop.system.syslist:
        x = rng.normal(scale=0.5, size=sys.nstates)
        u = rng.normal(scale=0.5, size=sys.ninputs)
        t = rng.uniform(0.0, 10.0)
        *J, method = block_jacobian(sys, t, x, u)
        assert method != "central-difference", sys.name
        K = central_difference_jacobian(sys, t, x, u)
        for name, a, b in zip("ABCD", J, K):
            assert _rel(a, b) <= 1e-6, (sys.name, name, method, _rel(a, b))


def test_every_masndo_block_has_its_own_way(loops):
    methods = {}
    for loop in loops.values():
        for sys in loop.system.syslist:
            *_, how = block_jacobian(sys, 0.3, np.zeros(sys.nstates),
                                     0.1 * np.ones(sys.ninputs))
            methods.setdefault(sys.name.split("_", 1)[-1], set()).add(how)
    assert methods["plant"] == {"exact"}          # SymPy
    for blk in ("filter1", "consensus", "monitor", "ndo1", "ndo2", "law1",
                "law2"):
        assert methods[blk] == {"exact"}, blk     # generated from SymPy


def test_linear_block_gives_its_own_matrices():
    """A StateSpace wrapped as a NonlinearIOSystem (no closed-form Jacobian)
    returns its own A, B, C, D to 1e-10: its numpy code carries a complex
    step, verified against central differences."""
    rng = np.random.default_rng(7)
    A, B = rng.normal(size=(4, 4)), rng.normal(size=(4, 2))
    C, D = rng.normal(size=(3, 4)), rng.normal(size=(3, 2))
    wrapped = [
        ct.nlsys(ct.ss(A, B, C, D), name="converted"),
        ct.nlsys(lambda t, x, u, p: A @ x + B @ u,
                 lambda t, x, u, p: C @ x + D @ u, states=4, inputs=2,
                 outputs=3, name="mine"),
    ]
    for sys in wrapped:
        x, u = 10 * rng.normal(size=4), rng.normal(size=2)
        *J, method = block_jacobian(sys, 0.0, x, u)
        assert method == "complex-step"
        for a, b in zip(J, (A, B, C, D)):
            np.testing.assert_allclose(a, b, rtol=1e-10, atol=1e-10)
        lin = linearize_at(sys, 0.0, x, u)
        assert isinstance(lin, ct.StateSpace)
        np.testing.assert_allclose(lin.A, A, rtol=1e-10, atol=1e-10)


@pytest.mark.parametrize("marked", [True, False])
def test_complex_step_falls_back_when_a_block_casts_to_float(marked):
    """A block marked complex-step whose code drops the imaginary part is
    caught and differenced instead (and says so)."""
    from masndo.blocks.jacobian import mark_complex_step
    sys = ct.nlsys(
        lambda t, x, u, p: np.asarray(np.sin(x) + u, dtype=float), None,
        states=2, inputs=2, outputs=2, name="caster")
    if marked:
        mark_complex_step(sys)
    x, u = np.array([0.3, -0.2]), np.array([0.1, 0.4])
    *J, method = block_jacobian(sys, 0.0, x, u)
    assert method == "central-difference"
    np.testing.assert_allclose(J[0], np.diag(np.cos(x)), rtol=1e-8)
    if marked:                  # what was learnt is kept off the block
        from masndo.blocks.jacobian import jacobian_method
        from masndo.control_adapter import facts
        assert jacobian_method(sys) == "central-difference"
        assert facts(sys)["complex_step_checked"] is False
        assert not {"jacobian_method", "_complex_step_checked"} & set(
            vars(sys))


def test_a_checked_complex_step_is_checked_once():
    """A marked block whose complex step agrees with central differences
    is checked at its first Jacobian only: its update function runs
    nx + nu times for the complex step and 2 (nx + nu) more for the
    differences the first time, nx + nu times later."""
    from masndo.blocks.jacobian import mark_complex_step
    calls = [0]

    def upd(t, x, u, p):
        calls[0] += 1
        return np.sin(x) * u
    sys = mark_complex_step(ct.nlsys(upd, None, states=2, inputs=2,
                                     outputs=2, name="smooth"))
    x, u = np.array([0.3, -0.2]), np.array([0.5, 2.0])
    *J, method = block_jacobian(sys, 0.0, x, u)
    first = calls[0]
    *J2, method2 = block_jacobian(sys, 0.0, x, u)
    assert method == method2 == "complex-step"
    assert first == 4 + 2 * 4                # complex step + differences
    assert calls[0] - first == 4             # the complex step alone
    np.testing.assert_allclose(J2[0], np.diag(np.cos(x) * u), rtol=1e-12)


def test_a_silently_wrong_complex_step_is_caught():
    """abs() takes the modulus of a complex number, so the complex step of
    ``|x|`` is 0 with no error; the comparison with central differences
    rejects it."""
    sys = ct.nlsys(lambda t, x, u, p: np.abs(x) * u, None, states=2,
                   inputs=2, outputs=2, name="modulus")
    x, u = np.array([0.3, -0.2]), np.array([0.5, 2.0])
    *J, method = block_jacobian(sys, 0.0, x, u)
    assert method == "central-difference"
    np.testing.assert_allclose(J[0], np.diag(np.sign(x) * u), rtol=1e-8)


# ------------------------------------------------------ the closed loop

@pytest.fixture(scope="module")
def paper_run(paper_scenario):
    loop = paper_scenario.network.closed_loop()
    res = masndo.simulate(loop, horizon=5.0, dt=0.01, rtol=1e-10,
                          atol=1e-12, method="DOP853")
    yield loop, res
    loop.close()


def _whole_loop_cd(sysm, t, x, u):
    eps = np.finfo(float).eps ** (1 / 3)
    n = sysm.nstates
    A = np.zeros((n, n))
    for j in range(n):
        h = eps * max(1.0, abs(x[j]))
        xp, xm = x.copy(), x.copy()
        xp[j] += h
        xm[j] -= h
        A[:, j] = (sysm._rhs(t, xp, u) - sysm._rhs(t, xm, u)) / (xp[j] - xm[j])
    return A


def _whole_loop_cd_bcd(sysm, t, x, u):
    """B, C, D of the whole interconnect by central differences of
    python-control's own evaluation."""
    eps = np.finfo(float).eps ** (1 / 3)
    B = np.zeros((sysm.nstates, sysm.ninputs))
    D = np.zeros((sysm.noutputs, sysm.ninputs))
    C = np.zeros((sysm.noutputs, sysm.nstates))
    for j in range(sysm.ninputs):
        h = eps * max(1.0, abs(u[j]))
        up, um = u.copy(), u.copy()
        up[j] += h
        um[j] -= h
        B[:, j] = (sysm._rhs(t, x, up) - sysm._rhs(t, x, um)) / (2 * h)
        D[:, j] = (sysm._out(t, x, up) - sysm._out(t, x, um)) / (2 * h)
    for j in range(sysm.nstates):
        h = eps * max(1.0, abs(x[j]))
        xp, xm = x.copy(), x.copy()
        xp[j] += h
        xm[j] -= h
        C[:, j] = (sysm._out(t, xp, u) - sysm._out(t, xm, u)) / (2 * h)
    return B, C, D


def test_assembly_with_feedthrough_chain_gains_and_input_outputs():
    """A small interconnect exercising every term of the assembly: a chain
    of feedthrough blocks, connection gains other than 1, and an output
    taken from a block input (python-control's output_map P2 part)."""
    a = ct.nlsys(lambda t, x, u, p: -x + np.sin(u), lambda t, x, u, p:
                 np.array([x[0] ** 2 + u[0]]), states=1, inputs=["r"],
                 outputs=["y"], name="a")
    b = ct.nlsys(None, lambda t, x, u, p: np.array([np.tanh(u[0]) * 3.0]),
                 inputs=["w"], outputs=["v"], name="b")
    c = ct.nlsys(lambda t, x, u, p: u - x ** 3, lambda t, x, u, p: x * 1.5,
                 states=1, inputs=["q"], outputs=["z"], name="c")
    sysm = ct.interconnect(
        [a, b, c], connections=[["b.w", (("a", "y", 2.0))],
                                ["c.q", ("b", "v", -0.5)],
                                ["a.r", ("c", "z", 0.3)]],
        inplist=[["a.r"], ["c.q"]], inputs=["in1", "in2"],
        outlist=["c.z", "b.w", "a.r"], outputs=["o1", "o2", "o3"])
    x, u = np.array([0.4, -0.7]), np.array([0.2, 0.5])
    lin = linearize_at(sysm, 0.3, x, u)
    B, C, D = _whole_loop_cd_bcd(sysm, 0.3, x, u)
    A = _whole_loop_cd(sysm, 0.3, x, u)
    for got, want in ((lin.A, A), (lin.B, B), (lin.C, C), (lin.D, D)):
        np.testing.assert_allclose(got, want, rtol=1e-7, atol=1e-8)


def test_closed_loop_jacobian_is_the_interconnects(paper_run):
    """A(t_k) assembled from the blocks equals the central-difference
    linearisation of the whole interconnect, to 1e-6 relative."""
    loop, res = paper_run
    lin = linearize_along(loop, res, timepts=[0.0, 0.5, 1.7, 4.2])
    assert isinstance(lin, Linearization) and len(lin) == 4
    for k in range(4):
        A = _whole_loop_cd(loop.system, lin.times[k], lin.states[k],
                           lin.inputs[k])
        assert _rel(lin.A[k], A) <= 1e-6, (k, _rel(lin.A[k], A))
        B, C, D = _whole_loop_cd_bcd(loop.system, lin.times[k],
                                     lin.states[k], lin.inputs[k])
        for name, got, want in (("B", lin.B[k], B), ("C", lin.C[k], C),
                                ("D", lin.D[k], D)):
            assert _rel(got, want) <= 1e-6, (k, name, _rel(got, want))
    # a sequence of named StateSpace models
    ss = lin[2]
    assert isinstance(ss, ct.StateSpace)
    assert ss.input_labels == loop.system.input_labels
    assert ss.output_labels == loop.system.output_labels
    assert ss.state_labels == loop.system.state_labels
    assert "A1_y[0]" in ss.output_labels and "A1_d1[0]" in ss.input_labels
    np.testing.assert_array_equal(lin.B[2], ss.B)
    assert set(lin.methods.values()) == {"exact"}   # every block generated


def test_a_block_along_the_loops_trajectory(paper_run):
    """A block is linearised at its own state and the inputs the loop fed
    it: the same as `linearize_at` of the block at those values."""
    loop, res = paper_run
    lin = linearize_along("A2_ndo1", res, timepts=[1.0, 2.0])
    blk = loop.blocks["A2"]["ndo1"]
    assert lin.input_labels == list(blk.input_labels)
    k = list(res.time).index(2.0) if 2.0 in list(res.time) else None
    X = res.response.states[:, k]
    x_blk = X[loop.state_slice("A2", "ndo1")]
    np.testing.assert_allclose(lin.states[1], x_blk, rtol=0, atol=0)
    # the inputs are the loop's signals, as python-control computes them
    ulist, _ = loop.system._compute_static_io(2.0, X, res.response.inputs[
        :, k])
    kb = [s.name for s in loop.system.syslist].index("A2_ndo1")
    i0 = loop.system.input_offset[kb]
    np.testing.assert_allclose(lin.inputs[1], ulist[i0:i0 + blk.ninputs],
                               rtol=1e-13, atol=1e-15)
    ref = linearize_at(blk, 2.0, lin.states[1], lin.inputs[1])
    np.testing.assert_allclose(lin[1].A, ref.A, rtol=1e-14)
    assert lin.methods == {"A2_ndo1": "exact"}       # generated Jacobian


def test_one_agents_subsystem(paper_run):
    """An agent's subsystem (its blocks, neighbours' and leader's signals
    as inputs) linearised along the loop's run: its A is the loop's A
    restricted to the agent's states, and its B is the central difference
    of the subsystem's own right-hand side (python-control's evaluation)
    with respect to its inputs at the operating point."""
    loop, res = paper_run
    sub = loop.agent_subsystem("A2")
    assert "A1__x1[0]" in sub.input_labels and "yr[0]" in sub.input_labels
    lin_sub = linearize_along(sub, res, timepts=[0.7, 3.3])
    lin = linearize_along(loop, res, timepts=[0.7, 3.3])
    rows = np.concatenate([np.arange(loop.system.nstates)[
        loop.state_slice("A2", b)] for b in loop.blocks["A2"]])
    assert lin_sub.state_labels == [loop.system.state_labels[r]
                                    for r in rows]
    eps = np.finfo(float).eps ** (1 / 3)
    for k in range(2):
        np.testing.assert_allclose(lin_sub.A[k], lin.A[k][np.ix_(rows, rows)],
                                   rtol=1e-12, atol=1e-12)
        t, x, u = lin_sub.times[k], lin_sub.states[k], lin_sub.inputs[k]
        B = np.zeros_like(lin_sub.B[k])
        for j in range(u.size):
            h = eps * max(1.0, abs(u[j]))
            up, um = u.copy(), u.copy()
            up[j] += h
            um[j] -= h
            B[:, j] = (sub._rhs(t, x, up) - sub._rhs(t, x, um)) / (2 * h)
        assert _rel(lin_sub.B[k], B) <= 1e-6


def test_perturbation_through_the_time_varying_model(paper_run,
                                                     paper_scenario):
    """dx(0) of size 1e-4 propagated through the linear time-varying model
    stays within 1 % of the difference of two nonlinear simulations over
    5 s (both at rtol 1e-10)."""
    loop, res = paper_run
    lin = linearize_along(loop, res)              # every 0.01 s
    # between the points, the matrices are interpolated linearly
    k, s = 37, 0.3
    t = lin.times[k] + s * (lin.times[k + 1] - lin.times[k])
    A, B, C, D = lin.matrices_at(t)
    np.testing.assert_allclose(
        A, (1 - s) * lin.A[k] + s * lin.A[k + 1], rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(lin.matrices_at(t, "A")[0], A)
    np.testing.assert_array_equal(lin.matrices_at(t, "CD")[1], D)
    rng = np.random.default_rng(11)
    dx0 = rng.normal(size=loop.system.nstates)
    dx0 *= 1e-4 / np.linalg.norm(dx0)
    X0 = res.response.states[:, 0]
    pert = masndo.simulate(loop, horizon=5.0, dt=0.01, rtol=1e-10,
                           atol=1e-12, method="DOP853", X0=X0 + dx0)
    want = pert.response.states - res.response.states
    got = lin.simulate(dx0).states
    err = np.linalg.norm(got - want, axis=0) / np.linalg.norm(want, axis=0)
    print(f"LTV vs nonlinear difference: max relative error "
          f"{err.max():.3g}")
    assert err.max() <= 0.01


def test_bad_times_and_blocks(paper_run):
    loop, res = paper_run
    with pytest.raises(ValueError, match="t = 6 is outside the response"):
        linearize_along(loop, res, timepts=[6.0])
    with pytest.raises(KeyError, match="no block 'A9_plant'"):
        linearize_along("A9_plant", res)
    lin = linearize_along(loop, res, timepts=[1.0])
    with pytest.raises(ValueError, match="at least two"):
        lin.simulate(np.zeros(loop.system.nstates))


# ------------------------------------------------------ FMU plants

def test_fmu_plant_directional_derivatives_match_the_native_plant(
        tmp_path, paper_scenario):
    from masndo.fmu import FMUPlant, export_fmu
    path = export_fmu("paper", tmp_path / "paper.fmu")
    native = paper_scenario.network.agent_blocks(0)["plant"]
    rng = np.random.default_rng(5)
    with FMUPlant(path, name="fmu") as fmu:
        assert fmu.provides_directional_derivative
        for _ in range(5):
            x = rng.normal(size=native.nstates)
            u = rng.normal(size=native.ninputs)
            *Jf, how = block_jacobian(fmu, 0.2, x, u)
            *Jn, _ = block_jacobian(native, 0.2, x, u)
            assert how == "directional-derivative"
            # the FMU lists outputs x then D, as the native block
            assert list(fmu.output_labels) == list(native.output_labels)
            assert list(fmu.input_labels) == list(native.input_labels)
            for a, b in zip(Jf, Jn):
                assert _rel(a, b) <= 1e-8


# ------------------------------------------------------ analyses

def test_frozen_eigenvalues_are_the_state_space_poles(paper_run):
    from masndo.analysis.trajectory import frozen_eigenvalues
    loop, res = paper_run
    lin = linearize_along(loop, res, timepts=[0.5, 3.0])
    t, ev = frozen_eigenvalues(lin)
    assert ev.shape == (2, loop.system.nstates)
    for k in range(2):
        poles = np.sort_complex(lin[k].poles())     # python-control's
        np.testing.assert_allclose(np.sort_complex(ev[k]), poles,
                                   rtol=1e-9, atol=1e-9)
        assert np.all(np.diff(ev[k].real) <= 0)
    # the loop is contracting at these times: every frozen mode decays
    assert ev.real[:, 0].max() < 0


def test_disturbance_attenuation(paper_scenario):
    """The frozen models' singular values are those of C (jwI - A)^-1 B + D
    computed here, and the NDO lowers the gain from A1's disturbances to
    the tracking errors at the disturbances' frequencies (0.05-0.8 rad/s)
    by what a first-order observer of gain L predicts."""
    from masndo.analysis.trajectory import disturbance_attenuation
    omega = np.array([0.05, 0.1, 0.3, 0.5, 0.8, 5.0, 50.0])
    att = disturbance_attenuation(paper_scenario, "A1", 5.0, omega=omega)
    assert att.inputs == ["A1_d1[0]", "A1_d1[1]", "A1_d2[0]", "A1_d2[1]"]
    assert len(att.outputs) == 8 and att.outputs[0] == "A1_e[0]"
    for key, sigma in (("ndo", att.sigma_ndo), ("no_ndo", att.sigma_no_ndo)):
        sys = att.systems[key]
        A, B, C, D = (np.asarray(M) for M in (sys.A, sys.B, sys.C, sys.D))
        for w, s in zip(omega, sigma):
            G = C @ np.linalg.solve(1j * w * np.eye(A.shape[0]) - A, B) + D
            np.testing.assert_allclose(s, np.linalg.svd(G,
                                                        compute_uv=False)[0],
                                       rtol=1e-8)
    # A1's observers have L = 0.8 I: the estimation error of a
    # disturbance at w is jw / (jw + L) of it, so the NDO should divide the
    # error by |jw + L| / |w| = sqrt(1 + (L / w)^2), the analytic oracle
    low = omega <= 0.8
    want = np.sqrt(1.0 + (0.8 / omega[low]) ** 2)
    print("attenuation at", omega[low], "rad/s:", att.attenuation[low],
          "first-order observer:", want)
    np.testing.assert_allclose(att.attenuation[low], want, rtol=0.1)
    np.testing.assert_allclose(att.attenuation,
                               att.sigma_no_ndo / att.sigma_ndo)


def test_qr_exponents_are_the_multipliers():
    """The QR exponents equal log|eig(M)| of the monodromy product, also
    where one QR pass over one period would not (non-normal M)."""
    from masndo.analysis.trajectory import qr_exponents
    cases = [[np.array([[0.01, 100.0], [1e-4, 1.0]])],
             [np.array([[0.0, 1.0], [0.01, 0.0]])],
             [np.array([[0.5, 3.0], [0.0, 0.2]]),
              np.array([[0.9, 0.0], [2.0, 0.1]])]]
    for segs in cases:
        M = np.eye(2)
        for P in segs:
            M = P @ M
        want = np.sort(np.abs(np.linalg.eigvals(M)))[::-1]
        got = np.exp(qr_exponents(segs, 2.0, periods=40) * 2.0)
        np.testing.assert_allclose(got[0], want[0], rtol=1e-9)
        if want[1] > 1e-12:
            np.testing.assert_allclose(got[1], want[1], rtol=1e-6)


def test_incommensurate_forcing_has_no_period():
    from masndo.analysis.trajectory import common_period
    net = _ring("paper")
    net.leader[0] = masndo.blocks.SumOfSinusoids(
        [masndo.blocks.Sinusoid(1.0, 0.5), masndo.blocks.Sinusoid(0.1,
                                                                  np.sqrt(2))])
    with pytest.raises(ValueError, match="share no common period"):
        common_period(net)


def test_common_period(paper_scenario):
    from masndo.analysis.trajectory import common_period
    assert common_period(paper_scenario.network) == pytest.approx(20 * np.pi,
                                                                  rel=1e-12)
    net = _ring("paper")               # leader only, 0.5 rad/s
    assert common_period(net) == pytest.approx(4 * np.pi, rel=1e-12)


@pytest.mark.slow
def test_floquet_multipliers_of_the_paper_loop(paper_scenario):
    """The corrected protocol's paper loop settles onto a stable periodic
    orbit: every Floquet multiplier over one period (20 pi s) lies inside
    the unit circle, and the slowest Floquet exponent matches the decay of
    a small perturbation of the nonlinear loop.  On the fused path (its
    run, generated Jacobians and compiled right-hand side; the block path
    gives the same matrices, `test_floquet_of_a_fused_loop_is_the_
    interconnects`)."""
    from masndo.analysis.trajectory import (common_period, floquet,
                                            perturbation_decay)
    from masndo.fast.fused import FusedLoop
    net = paper_scenario.network
    T = common_period(net)
    t0 = 10.0
    horizon = 0.01 * np.ceil((t0 + T) / 0.01)        # a multiple of dt
    run = FusedLoop(net).simulate(horizon=horizon, dt=0.01)
    fl = floquet(run.loop, run, T, t0)
    rate, _, _ = perturbation_decay(run.loop, run, t0, t0 + 8.0)
    print(f"largest |Floquet multiplier| {fl.max_modulus:.4g}, exponent "
          f"{fl.exponent:.4g} 1/s; perturbation decay {rate:.4g} 1/s")
    assert fl.stable and np.all(np.abs(fl.multipliers) < 1.0)
    # the largest multiplier: from the QR exponents and from the
    # eigenvalues of the monodromy product, two computations that agree
    assert abs(fl.multipliers[0]) == pytest.approx(fl.max_modulus, rel=1e-3)
    assert fl.exponent == pytest.approx(rate, rel=0.1)


def test_floquet_of_a_fused_loop_is_the_interconnects(paper_run,
                                                      paper_scenario):
    """`floquet` of the FusedLoop along the interconnect's run is that of
    the ClosedLoop (over a stretch of the run standing in for a period):
    the same linearisations to 1e-10, so the same monodromy to the
    integration's tolerance (rtol 1e-9: a rounding-level change of A may
    change its steps)."""
    from masndo.analysis.trajectory import floquet
    from masndo.fast.fused import FusedLoop
    loop, res = paper_run
    fused = FusedLoop(paper_scenario.network)
    kw = dict(period=0.3, t0=1.0, step=0.05, segment=0.3, periods=2)
    got, want = floquet(fused, res, **kw), floquet(loop, res, **kw)
    scale = np.max(np.abs(want.monodromy))
    assert np.max(np.abs(got.monodromy - want.monodromy)) <= 1e-6 * scale
    # the leading exponents (the trailing ones of modes decaying by 1e-20
    # and more are at the level of rounding)
    np.testing.assert_allclose(got.exponents[:4], want.exponents[:4],
                               rtol=1e-6)


# ------------------------------------------------------ command line

def _cli(*args):
    import subprocess
    import sys
    return subprocess.run([sys.executable, "-m", "masndo", *args],
                          capture_output=True, text=True, timeout=300)


def test_cli_linearize(tmp_path, paper_scenario):
    out = tmp_path / "lin"
    r = _cli("linearize", "paper", "--times", "0:1:0.5", "--out", str(out),
             "--quiet")
    assert r.returncode == 0, r.stderr
    assert "3 linearisation(s) of the 40-state closed loop" in r.stdout
    assert sorted(p.name for p in out.iterdir()) == [
        "eigenvalues.png", "linearization.json", "linearization.npz"]
    data = np.load(out / "linearization.npz")
    assert data["A"].shape == (3, 40, 40)
    np.testing.assert_array_equal(data["times"], [0.0, 0.5, 1.0])
    assert list(data["input_labels"][:1]) == ["A1_d1[0]"]
    with paper_scenario.network.closed_loop() as loop:
        res = masndo.simulate(loop, horizon=1.0, dt=0.01, t_after=0.0)
        lin = linearize_along(loop, res, timepts=[0.5])
    np.testing.assert_allclose(data["A"][1], lin.A[0], rtol=1e-12,
                               atol=1e-12)


@pytest.mark.parametrize("times, says", [
    ("soon", "--times 'soon' must be numbers"),
    ("0:1:0", "STEP > 0"), ("-1,2", "times >= 0")])
def test_cli_linearize_bad_times(tmp_path, times, says):
    out = tmp_path / "lin"
    r = _cli("linearize", "paper", f"--times={times}", "--out", str(out))
    assert r.returncode == 2 and says in r.stderr, r.stderr
    assert not out.exists()


def test_loop_with_an_fmu_plant_is_linearised_by_its_derivatives(
        tmp_path, paper_scenario):
    """The closed loop with A2's plant an FMU: that block is linearised by
    fmi2GetDirectionalDerivative, and the loop's A(t_k) equals the native
    loop's to 1e-8."""
    from masndo.fmu import export_fmu
    path = export_fmu("paper", tmp_path / "paper.fmu")
    net = paper_scenario.network
    times = [0.3, 1.0]
    with net.with_plants({"A2": path}).closed_loop() as loop:
        res = masndo.simulate(loop, horizon=1.0, dt=0.01, t_after=0.5)
        lin_fmu = linearize_along(loop, res, timepts=times)
    with net.closed_loop() as loop:
        res = masndo.simulate(loop, horizon=1.0, dt=0.01, t_after=0.5)
        lin = linearize_along(loop, res, timepts=times)
    assert lin_fmu.methods["A2_plant"] == "directional-derivative"
    assert lin.methods["A2_plant"] == "exact"
    assert lin_fmu.state_labels == lin.state_labels
    for k in range(len(times)):
        assert _rel(lin_fmu.A[k], lin.A[k]) <= 1e-8


# ------------------------------------------- at non-default parameters

_P = {"C1": 5.0, "L1": 2.0, "c": 0.3, "A2_tau1": 0.03, "A3_p1": [0.2, -0.1]}


@pytest.fixture(scope="module")
def params_loop():
    loop = _ring("paper").closed_loop()
    yield loop
    loop.close()


def test_exact_jacobians_at_non_default_params(params_loop):
    """loop_jacobian(params=P) equals central differences of the whole
    interconnect at P (python-control's own evaluation), and differs from
    the Jacobian at the defaults."""
    from masndo.analysis.linearize import loop_jacobian
    from masndo.loop.closed_loop import set_params
    sysm = params_loop.system
    x = params_loop.initial_state(params=_P) + 0.05 * np.cos(
        np.arange(sysm.nstates))
    u = 0.1 * np.sin(np.arange(sysm.ninputs))
    A0 = loop_jacobian(sysm, 0.4, x, u, params={})[0]
    A, B, C, D, methods = loop_jacobian(sysm, 0.4, x, u, params=_P)
    assert set(methods.values()) == {"exact"}
    want = _whole_loop_cd(sysm, 0.4, x, u)
    assert _rel(A, want) <= 1e-6, _rel(A, want)
    Bw, Cw, Dw = _whole_loop_cd_bcd(sysm, 0.4, x, u)
    for got, w in ((B, Bw), (C, Cw), (D, Dw)):
        assert _rel(got, w) <= 1e-6
    assert np.max(np.abs(A - A0)) > 1.0       # the params matter
    set_params(sysm, None)


def test_linearize_along_a_run_with_params(params_loop):
    """A response simulated with params is linearised at those params
    (not at the loop's defaults), checked against central differences."""
    from masndo.loop.closed_loop import set_params
    sysm = params_loop.system
    res = masndo.simulate(params_loop, horizon=0.3, dt=0.05, params=_P)
    assert res.params == _P
    set_params(sysm, None)            # the loop is back at its defaults
    lin = linearize_along(params_loop, res, timepts=[0.1, 0.25])
    for k in range(2):
        A = _whole_loop_cd(sysm, lin.times[k], lin.states[k], lin.inputs[k])
        assert _rel(lin.A[k], A) <= 1e-6, (k, _rel(lin.A[k], A))
    block = linearize_along("A2_filter1", res, timepts=[0.1])
    tau = 0.03
    np.testing.assert_allclose(block.A[0], -np.eye(2) / tau, rtol=1e-12)
    set_params(sysm, None)
    lin0 = linearize_along(params_loop, res, timepts=[0.1], params={})
    assert np.max(np.abs(lin0.A[0] - lin.A[0])) > 1.0


def test_a_mistyped_param_is_refused_not_ignored(loops):
    from masndo.analysis.linearize import loop_jacobian
    from masndo.errors import SettingsError
    system = next(iter(loops.values())).system
    x = np.zeros(system.nstates)
    w = np.zeros(system.ninputs)
    with pytest.raises(SettingsError) as err:
        loop_jacobian(system, 0.0, x, w, params={"Cl": 5.0, "C1": 2.0,
                                                 "A1_C1": 3.0, "A1_tua1": 1})
    text = str(err.value)
    assert "'Cl' is not a parameter of system 'closed_loop'" in text
    assert "'A1_tua1' is not a parameter of system 'closed_loop' (did you " \
        "mean ['A1_tau1'" in text
    assert "'C1' (every agent) and ['A1_C1'] (one agent) are both given" \
        in text
    with pytest.raises(SettingsError, match="'tau' is not a parameter"):
        linearize_at(system, 0.0, x, w, params={"tau": 0.1})
