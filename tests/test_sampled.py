"""The sampled networked loop (masndo.loop.sampled): blocks discretised at step h,
its convergence to the continuous loop, and plants swapped in it (native,
Model Exchange FMU over each step, Co-Simulation FMU, mixed)."""

import re

import numpy as np
import control as ct
import pytest

import masndo
from masndo.blocks.discretize import SampledBlock, discretize
from masndo.errors import SimulationError
from masndo.fmu import FMUSlave, export_fmu
from masndo.loop.sampled import CoSimulationPlant

H = 1e-3                        # the swap tests' step
SWAP_HORIZON = 0.1              # 100 samples
SAME_TOL = 1e-12                # same RK4 in native, ME and CS plants
_D = re.compile(r"_D\d+\[")     # compound disturbance outputs


@pytest.fixture(scope="module")
def network():
    return masndo.load_scenario("paper").network


@pytest.fixture(scope="module")
def paper_fmu(tmp_path_factory):
    """The paper plant exported once, Co-Simulation RK4 sub-step = H."""
    return export_fmu("paper", tmp_path_factory.mktemp("sampled")
                      / "paper.fmu", cs_step=H)


@pytest.fixture(scope="module")
def native_run(network):
    with network.sampled_loop(H) as loop:
        return masndo.simulate(loop, horizon=SWAP_HORIZON, dt=H,
                               t_after=SWAP_HORIZON / 2)


def _y(res, names):
    return np.vstack([res.agent_signal(a, "y") for a in names])


def _max_diff(a, b, skip_D=False):
    """Largest ``|a - b| / (1 + |b|)`` over every output (but the compound
    disturbances D, which a Co-Simulation block reads one sample late); the
    inputs u reach 40, so round-off differences scale with them."""
    rows = [k for k, lab in enumerate(a.labels)
            if not (skip_D and _D.search(lab))]
    assert a.labels == b.labels
    ya, yb = a.response.outputs[rows], b.response.outputs[rows]
    return np.max(np.abs(ya - yb) / (1.0 + np.abs(yb)))


# ----------------------------------------------------------- discretize

def test_linear_block_is_sampled_exactly(network):
    """The generated filter (a NonlinearIOSystem with parameters) is
    sampled exactly: the zero-order hold of the closed-form filter
    ``tau dabar/dt = alpha - abar`` at the agent's tau."""
    flt = network.agent_blocks(0)["filter1"]
    d = discretize(flt, 0.004)
    inv = np.diag(1.0 / network.agents[0].tau[0])
    m = inv.shape[0]
    ref = ct.sample_system(ct.ss(-inv, inv, np.vstack([np.eye(m), -inv]),
                                 np.vstack([np.zeros((m, m)), inv])),
                           0.004, method="zoh")
    assert d.dt == 0.004
    for a, b in zip((d.A, d.B, d.C, d.D), (ref.A, ref.B, ref.C, ref.D)):
        np.testing.assert_array_equal(a, b)
    rng = np.random.default_rng(1)
    x, u = rng.normal(size=m), rng.normal(size=m)
    np.testing.assert_allclose(d.dynamics(0.0, x, u),
                               ref.A @ x + ref.B @ u, rtol=1e-14)
    # at other parameters: the hold of the filter with that tau
    ref2 = ct.sample_system(ct.ss(-4 * np.eye(m), 4 * np.eye(m),
                                  np.vstack([np.eye(m), -4 * np.eye(m)]),
                                  np.vstack([np.zeros((m, m)),
                                             4 * np.eye(m)])),
                            0.004, method="zoh")
    np.testing.assert_allclose(d.dynamics(0.0, x, u, params={"tau1": 0.25}),
                               ref2.A @ x + ref2.B @ u, rtol=1e-14)
    np.testing.assert_allclose(d.output(0.0, x, u, params={"tau1": 0.25}),
                               ref2.C @ x + ref2.D @ u, rtol=1e-14)
    assert (d.name, d.input_labels, d.output_labels, d.state_labels) == (
        flt.name, flt.input_labels, flt.output_labels, flt.state_labels)


def test_static_blocks_keep_their_output_function(network):
    blocks = network.agent_blocks(1)
    cons = discretize(blocks["consensus"], 0.002)
    assert cons.dt == 0.002 and cons.nstates == 0
    np.testing.assert_array_equal(cons.D, blocks["consensus"].D)
    dist = discretize(blocks["disturbance"], 0.002)
    assert dist.dt == 0.002 and dist.nstates == 0
    for t in (0.0, 0.37, 1.5):          # a source sampled at t_k
        np.testing.assert_array_equal(
            dist.output(t, [], []), blocks["disturbance"].output(t, [], []))


@pytest.mark.parametrize("block,substeps", [("plant", 1), ("plant", 3),
                                            ("ndo2", 2)])
def test_nonlinear_block_is_one_rk4_step(network, block, substeps):
    sys = network.agent_blocks(0)[block]
    h, t = 0.004, 0.3
    rng = np.random.default_rng(1)
    x = rng.normal(size=sys.nstates)
    u = rng.normal(size=sys.ninputs)
    d = discretize(sys, h, substeps=substeps)
    assert isinstance(d, SampledBlock) and d.dt == h
    assert d.state_labels == sys.state_labels

    f = lambda s, z: sys.dynamics(s, z, u)          # noqa: E731  u held
    xr, dt = x.copy(), h / substeps
    for k in range(substeps):
        s = t + k * dt
        k1 = f(s, xr)
        k2 = f(s + dt / 2, xr + dt / 2 * k1)
        k3 = f(s + dt / 2, xr + dt / 2 * k2)
        k4 = f(s + dt, xr + dt * k3)
        xr = xr + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    np.testing.assert_allclose(d.dynamics(t, x, u), xr, rtol=0, atol=1e-14)
    np.testing.assert_array_equal(d.output(t, x, u), sys.output(t, x, u))


def test_bad_step_refused(network):
    with pytest.raises(ValueError, match="`h` must be a finite number > 0"):
        network.sampled_loop(0.0)
    with pytest.raises(ValueError, match="`substeps` must be an integer"):
        network.sampled_loop(1e-3, substeps=1.5)


# ----------------------------------------------------------- the sampled loop

def test_sampled_loop_has_the_continuous_signals(network):
    with network.closed_loop() as cont, network.sampled_loop(H) as samp:
        assert samp.system.dt == H and ct.isctime(cont.system)
        assert samp.system.output_labels == cont.system.output_labels
        assert samp.system.input_labels == cont.system.input_labels
        assert samp.system.state_labels == cont.system.state_labels
        # the filters' ZOH keeps their state, so the initial state is equal
        np.testing.assert_array_equal(samp.initial_state(),
                                      cont.initial_state())


def test_output_step_must_be_a_multiple_of_h(network):
    with network.sampled_loop(0.004) as loop:
        with pytest.raises(ValueError, match="multiple of the sampled "
                                             "loop's step h = 0.004"):
            masndo.simulate(loop, horizon=0.1, dt=0.01, t_after=0.05)


def test_blow_up_is_an_error_naming_the_time(network):
    with network.sampled_loop(0.05) as loop:       # h C^1 = 5: unstable
        with pytest.raises(SimulationError, match="blew up at t = ") as exc:
            masndo.simulate(loop, horizon=20.0, dt=0.05, t_after=1.0)
    assert 0.0 < exc.value.time < 20.0


def test_sampled_loop_tracks_like_the_continuous_one(network):
    """h = 1 ms over 2 s: after 1 s the tracking errors e = y - y_r are
    small and those of the continuous loop to within the O(h) sampling error
    (measured: max |e_h - e| = 0.033, about 33 h; at 1-2 s the sampled
    loop's |e| is about 1.7 times the continuous one's, both settling)."""
    T, t_after = 2.0, 1.0
    cont = masndo.simulate(network, horizon=T, dt=0.01, t_after=t_after)
    with network.sampled_loop(H) as loop:
        samp = masndo.simulate(loop, horizon=T, dt=0.01, t_after=t_after)
    after = samp.time >= t_after
    for a in network.names:
        e_s = samp.agent_signal(a, "e")[:, after]
        e_c = cont.agent_signal(a, "e")[:, after]
        assert np.max(np.abs(e_s)) < 0.1             # from 0.4 at t = 0
        assert np.max(np.abs(e_s)) < 2 * np.max(np.abs(e_c))
        assert np.max(np.abs(e_s - e_c)) < 40 * H     # the O(h) error
    np.testing.assert_allclose(samp.metrics["ndo_error_rms_after"],
                               cont.metrics["ndo_error_rms_after"], rtol=0.01)
    assert set(samp.metrics) == set(cont.metrics)


def test_sampled_loop_converges_to_the_continuous_loop_at_order_one(network):
    """As h -> 0 the sampled loop approaches the continuous loop (reference:
    solve_ivp at rtol 1e-9) with max |y_h - y| ~ C h.

    Each block's own step is exact (ZOH of the linear filters) or RK4 (local
    error O(h^5)), but between blocks the signals are held at their sample
    values over each step: the zero-order hold makes the loop's right-hand
    side O(h) wrong over the step, so the loop's global error is first order
    whatever the blocks' method.  The observed order must be close to 1.
    """
    T = 0.5
    ref = masndo.simulate(network, horizon=T, dt=0.004, rtol=1e-9,
                          atol=1e-11, t_after=T / 2)
    y_ref = _y(ref, network.names)
    steps = [0.004, 0.002, 0.001, 0.0005]
    err = []
    for h in steps:
        with network.sampled_loop(h) as loop:
            res = masndo.simulate(loop, horizon=T, dt=0.004, t_after=T / 2)
        np.testing.assert_allclose(res.time, ref.time, rtol=0, atol=1e-12)
        err.append(np.max(np.abs(_y(res, network.names) - y_ref)))
    err = np.array(err)
    orders = np.log2(err[:-1] / err[1:])
    fit = np.polyfit(np.log(steps), np.log(err), 1)[0]
    print(f"max |dy|: {err}; pairwise orders {orders}; fitted {fit:.3f}")
    assert np.all(np.diff(err) < 0)                 # shrinks with h
    # measured: orders 1.27, 1.12, 1.06 (h = 4 ms is not yet asymptotic),
    # fitted 1.15; max |dy| = 0.229, 0.095, 0.044, 0.021
    assert np.all((orders > 0.8) & (orders < 1.4)), orders
    assert 0.8 < orders[-1] < 1.3 and 0.8 < fit < 1.3
    assert err[-1] < 0.05


# ----------------------------------------------------------- swapped plants

def test_me_fmu_plants_equal_native_plants(network, paper_fmu, native_run):
    """Every plant the exported Model Exchange FMU, RK4 over each step
    through its update function: the native sampled loop to 1e-12."""
    net = network.with_plants({a: paper_fmu for a in network.names})
    with net.sampled_loop(H) as loop:
        res = masndo.simulate(loop, horizon=SWAP_HORIZON, dt=H,
                              t_after=SWAP_HORIZON / 2)
    assert _max_diff(res, native_run) < SAME_TOL


def test_cs_fmu_plants_equal_native_plants(network, paper_fmu, native_run):
    """Every plant the FMU in Co-Simulation (cs_step = h: one internal RK4
    step per sample, as the native plant's): the native sampled loop to
    ~1e-12 in every output but D (read one sample late by the slave); a
    second run from the initial state gives the same result."""
    net = network.with_plants({a: CoSimulationPlant(paper_fmu)
                               for a in network.names})
    with net.sampled_loop(H) as loop:
        assert all(isinstance(loop.blocks[a]["plant"], FMUSlave)
                   for a in net.names)
        runs = [masndo.simulate(loop, horizon=SWAP_HORIZON, dt=H,
                                t_after=SWAP_HORIZON / 2) for _ in range(2)]
    assert _max_diff(runs[0], native_run, skip_D=True) < SAME_TOL
    np.testing.assert_array_equal(runs[0].response.outputs,
                                  runs[1].response.outputs)


def test_cs_substeps_match_native_substeps(network, paper_fmu):
    """h = 2 ms with 2 RK4 sub-steps in the native blocks and cs_step =
    h / 2 in the FMU: equal to ~1e-12."""
    h, T = 0.002, 0.05
    net = network.with_plants({"A3": CoSimulationPlant(
        paper_fmu, start_values={"cs_step": h / 2})})
    with network.sampled_loop(h, substeps=2) as loop:
        nat = masndo.simulate(loop, horizon=T, dt=h, t_after=T / 2)
    with net.sampled_loop(h, substeps=2) as loop:
        cs = masndo.simulate(loop, horizon=T, dt=h, t_after=T / 2)
    assert _max_diff(cs, nat, skip_D=True) < SAME_TOL


def test_native_me_and_cs_plants_mixed(network, paper_fmu, native_run):
    """A1 native, A2 Model Exchange, A3 Co-Simulation (spec), A4 an
    FMUSlave given directly: the native sampled loop to ~1e-12."""
    x0 = network.agents[3].x0
    start = {f"x{q}[{l}]": float(x0[(q - 1) * 2 + l])
             for q in (1, 2) for l in (0, 1)}
    with FMUSlave(paper_fmu, H, "mine", start_values=start) as mine:
        net = network.with_plants({"A2": paper_fmu,
                                   "A3": CoSimulationPlant(paper_fmu),
                                   "A4": mine})
        with net.sampled_loop(H) as loop:
            res = masndo.simulate(loop, horizon=SWAP_HORIZON, dt=H,
                                  t_after=SWAP_HORIZON / 2)
            kinds = {a: type(loop.blocks[a]["plant"]).__name__
                     for a in net.names}
        assert mine.closed is False          # the loop used its own copy
    assert kinds == {"A1": "SampledBlock", "A2": "SampledBlock",
                     "A3": "FMUSlave", "A4": "FMUSlave"}
    assert loop.blocks["A2"]["plant"].closed     # released with the loop
    assert _max_diff(res, native_run, skip_D=True) < SAME_TOL


def test_discrete_plant_must_start_at_x0_and_have_step_h(network, paper_fmu):
    with FMUSlave(paper_fmu, H, "wrong_x0") as slave:
        net = network.with_plants({"A1": slave})
        with pytest.raises(ValueError, match="not the agent's x0"):
            net.sampled_loop(H)
    with FMUSlave(paper_fmu, 2 * H, "wrong_dt") as slave:
        net = network.with_plants({"A1": slave})
        with pytest.raises(ValueError, match="not the loop's step h"):
            net.sampled_loop(H)


# ------------------------------------------ the paper's scenario, in full

@pytest.mark.slow
def test_paper_scenario_with_cs_fmu_plants(paper_scenario, paper_fmu,
                                           run_corrected_ndo):
    """The paper's scenario, 20 s, every plant the exported FMU in
    Co-Simulation at h = 1 ms (its RK4 sub-step 1 ms): the native sampled
    loop (the same RK4) to 1e-9, and the continuous loop within the
    method's error estimate.  The loop is first order in h, so Richardson's
    estimate of the error at h is |y(2h) - y(h)|; the error against the
    continuous loop (rtol 1e-6, whose own error is ~1e-7 here) must lie
    within [0.5, 1] of it."""
    net = paper_scenario.network
    sim = dict(paper_scenario.simulation)
    cs = net.with_plants({a: CoSimulationPlant(paper_fmu) for a in net.names})
    with cs.sampled_loop(H) as loop:
        assert all(type(loop.blocks[a]["plant"]).__name__ == "FMUSlave"
                   for a in net.names)
        r_cs = masndo.simulate(loop, horizon=sim["horizon"], dt=sim["dt"])
    with net.sampled_loop(H) as loop:
        r_h = masndo.simulate(loop, horizon=sim["horizon"], dt=sim["dt"])
    with net.sampled_loop(2 * H) as loop:
        r_2h = masndo.simulate(loop, horizon=sim["horizon"], dt=sim["dt"])
    names = net.names
    assert np.max(np.abs(_y(r_cs, names) - _y(r_h, names))) <= 1e-9
    assert _max_diff(r_cs, r_h, skip_D=True) <= 1e-9
    estimate = np.max(np.abs(_y(r_2h, names) - _y(r_h, names)))
    error = np.max(np.abs(_y(r_cs, names) - _y(run_corrected_ndo, names)))
    print(f"h = 1 ms: max|y_cs - y_continuous| = {error:.4g}, Richardson "
          f"estimate |y(2h) - y(h)| = {estimate:.4g}")
    assert 0.5 * estimate <= error <= estimate
    # and it tracks as the continuous loop does
    assert r_cs.metrics["tracking_error_max_after"] <= 0.01


def test_affine_linear_block_keeps_its_constant_term(network):
    """An observer of a linear model level with a non-zero ``p`` is linear
    in its state and inputs but has a constant term (``-L p``): sampled, it
    is the exact hold of the affine block (against solve_ivp of the
    continuous block with the inputs held), and its output keeps the
    constant too."""
    from scipy.integrate import solve_ivp
    from masndo.blocks import LinearGain, Sinusoid, SumOfSinusoids
    from masndo.blocks.discretize import SampledLinear
    from masndo.blocks.generated import linear_matrices, linear_offsets
    m = 2
    dist = [[SumOfSinusoids([Sinusoid(0.1, 1.0, 0.0)]) for _ in range(m)]
            for _ in range(2)]
    ag = masndo.Agent("overactuated", x0=[0.1, -0.2, 0.05, 0.3],
                      C=[4.0, 5.0], tau=[0.02],
                      ndo=[LinearGain(np.eye(m), [0.3, -0.2]),
                           LinearGain(1.5 * np.eye(m), [0.4, 0.7])],
                      disturbance=dist)
    net = masndo.Network([[0.0]], [ag], network.leader, pinning=[1.0])
    blk = net.agent_blocks(0)["ndo2"]
    assert linear_matrices(blk) is not None
    c, e = linear_offsets(blk)
    assert np.any(c) or np.any(e)           # the case of the bug
    h = 0.004
    d = discretize(blk, h)
    assert isinstance(d, SampledLinear)
    rng = np.random.default_rng(3)
    x = rng.normal(size=blk.nstates)
    u = rng.normal(size=blk.ninputs)
    ref = solve_ivp(lambda t, z: blk.dynamics(t, z, u), (0.0, h), x,
                    method="DOP853", rtol=1e-13, atol=1e-14).y[:, -1]
    np.testing.assert_allclose(d.dynamics(0.0, x, u), ref, rtol=0,
                               atol=1e-12 * (1 + np.abs(ref).max()))
    np.testing.assert_allclose(d.output(0.0, x, u), blk.output(0.0, x, u),
                               rtol=1e-13, atol=1e-13)
