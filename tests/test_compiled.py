"""The compiled fast path (masndo.fast.compiled): the integrator and the cache.

Oracles: analytic solutions, and scipy's `solve_ivp` RK45, of which
`dopri5` is the same algorithm (same steps, same evaluations, results to
rounding).  The kernels themselves are checked against the interconnect
and the numpy backend in `test_fused.py`.
"""

import re

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import masndo
from masndo.fast.compiled import codegen
from masndo.fast.fused import FusedLoop

#: the watchdog off: a window of 1 step, no minimum span, no ulps bound
OFF = (1, 0.0, 0.0)

_TEST_RHS = '''
@nb.njit(cache=True)
def rhs(t, x, out, args):
    kind, M = args
    n = x.size
    if kind == 0:                       # x' = M x + sin(t) (linear)
        for i in range(n):
            acc = math.sin(t)
            for j in range(n):
                acc += M[i, j] * x[j]
            out[i] = acc
    elif kind == 1:                     # x' = x^2: blows up at 1 / x0
        out[0] = x[0] * x[0]
    else:                               # NaN from t = 0.5 on
        out[0] = -x[0] if t < 0.5 else math.nan
'''


@pytest.fixture(scope="module")
def test_module(tmp_path_factory):
    src = "\n".join(['import math', 'import numpy as np',
                     'import numba as nb', codegen.INTEGRATOR_IMPORTS,
                     codegen.ONE_LAYOUT, _TEST_RHS, '',
                     codegen.integrator_source()])
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("MASNDO_CACHE_DIR", str(tmp_path_factory.mktemp("nb")))
        return codegen.load_module(src)


def _scipy(M, x0, t_eval, rtol, atol):
    return solve_ivp(lambda t, x: M @ x + np.sin(t), (0, t_eval[-1]), x0,
                     method="RK45", t_eval=t_eval, rtol=rtol, atol=atol)


@pytest.mark.parametrize("rtol", [1e-4, 1e-6, 1e-9])
def test_dopri5_is_scipys_rk45(test_module, rtol):
    """Same evaluations and the same solution, at the output times, as
    scipy's RK45 (the dense output included), on a stiff-ish 12-state
    linear system."""
    rng = np.random.default_rng(3)
    n = 12
    M = -np.diag(rng.uniform(0.5, 20.0, n)) + rng.normal(scale=0.5,
                                                         size=(n, n))
    x0 = rng.normal(size=n)
    t_eval = np.linspace(0.0, 7.0, 701)
    atol = rtol * 1e-2
    status, t_stop, Y, nfev, _, _ = test_module.integrate(
        (0, M), x0, t_eval, 7.0, rtol, atol, np.inf, *OFF)
    ref = _scipy(M, x0, t_eval, rtol, atol)
    assert status == 0 and t_stop == 7.0
    assert nfev == ref.nfev
    np.testing.assert_allclose(Y, ref.y, rtol=1e-10, atol=1e-12)


def test_dopri5_meets_its_tolerance_against_the_analytic_solution(
        test_module):
    """x' = M x + sin t has x(t) = e^{Mt}(x0 - b) + a sin t + b cos t,
    the particular solution's ``(a, b)`` from ``p' = M p + sin t``; the
    error is within a small multiple of the tolerance."""
    from scipy.linalg import expm, solve
    M = np.array([[-1.0, 2.0], [-2.0, -1.0]])
    I = np.eye(2)
    # p = a sin t + b cos t in p' = M p + sin t (1, 1): the sin terms give
    # M a + b = -1, the cos terms M b - a = 0
    K = np.block([[M, I], [-I, M]])
    ab = solve(K, np.concatenate([-np.ones(2), np.zeros(2)]))
    a, b = ab[:2], ab[2:]
    x0 = np.array([1.0, -0.5])
    t_eval = np.linspace(0.0, 10.0, 101)
    exact = np.column_stack([expm(M * t) @ (x0 - b) + a * np.sin(t) +
                             b * np.cos(t) for t in t_eval])
    for rtol in (1e-6, 1e-10):
        _, _, Y, _, _, _ = test_module.integrate(
            (0, M), x0, t_eval, 10.0, rtol, rtol * 1e-2, np.inf, *OFF)
        err = np.max(np.abs(Y - exact) / (rtol * 1e-2 + rtol * np.abs(exact)))
        assert err < 50, (rtol, err)


def test_dopri5_stops_where_a_state_crosses_max_state(test_module):
    """x' = x^2, x(0) = 1: x = 1/(1 - t) reaches 1e6 at t = 1 - 1e-6."""
    t_eval = np.linspace(0.0, 2.0, 21)
    status, t_stop, Y, _, _, _ = test_module.integrate(
        (1, np.zeros((1, 1))), np.ones(1), t_eval, 2.0, 1e-8, 1e-10, 1e6,
        *OFF)
    assert status == 1
    assert t_stop == pytest.approx(1 - 1e-6, rel=1e-7)
    reached = t_eval <= t_stop
    np.testing.assert_allclose(Y[0, reached], 1 / (1 - t_eval[reached]),
                               rtol=1e-6)
    assert np.all(np.isnan(Y[:, ~reached]))


def test_dopri5_reports_a_step_too_small_on_nan(test_module):
    status, t_stop, _, _, _, _ = test_module.integrate(
        (2, np.zeros((1, 1))), np.ones(1), np.linspace(0, 1, 11), 1.0, 1e-6,
        1e-8, 1e6, *OFF)
    assert status == -1 and 0.4 < t_stop <= 0.5


def test_dopri5_watchdog_pace_rule(test_module):
    """x' = -k x with k = 1e6: RK45's stability bound keeps its steps near
    3.3 / k (scipy's RK45 takes the same steps), so 100 steps cover about
    3.3e-4 s.  A budget allowing a mean step of 1e-3 s over windows of 100
    steps stops the run at the 100th step, at the time scipy's RK45 ends
    its 100th step (to rounding)."""
    M = -1e6 * np.eye(1)
    t_eval = np.linspace(0.0, 1.0, 11)
    status, t_stop, _, nfev, nsteps, mean = test_module.integrate(
        (0, M), np.ones(1), t_eval, 1.0, 1e-6, 1e-8, np.inf, 100, 0.1, 0.0)
    ts = []
    solve_ivp(lambda t, x: M @ x + np.sin(t), (0, 1.0), np.ones(1),
              rtol=1e-6, atol=1e-8,
              events=lambda t, x: ts.append(t) or 1.0)
    ts = np.array(ts)                   # the start, then each step's end
    assert status == 2 and nsteps == 100
    assert t_stop == pytest.approx(ts[100], rel=1e-9)
    assert mean == pytest.approx((ts[100] - ts[0]) / 100, rel=1e-9)
    assert 0.5 * 3.3e-6 < mean < 2 * 3.3e-6
    # off, the same system runs to the end
    status, t_stop, Y, nfev_off, _, _ = test_module.integrate(
        (0, M), np.ones(1), t_eval, 0.01, 1e-6, 1e-8, np.inf, *OFF)
    assert status == 0 and nfev_off > nfev


def test_dopri5_watchdog_collapse_rule(test_module):
    """x' = x^2 from 1 (x = 1/(1 - t)) with no max_state: the steps
    shrink towards t = 1 until one is under the given units in the last
    place of t (status 3), before the solver's own limit of 10 (status
    -1); the collapsed step is returned and is below that bound."""
    t_eval = np.linspace(0.0, 2.0, 21)
    ulps = 1e6
    status, t_stop, _, _, _, step = test_module.integrate(
        (1, np.zeros((1, 1))), np.ones(1), t_eval, 2.0, 1e-8, 1e-10, np.inf,
        1, 0.0, ulps)
    assert status == 3
    assert 0 < step < ulps * np.spacing(t_stop)
    assert t_stop == pytest.approx(1.0, abs=1e-3)
    status_off, _, _, _, _, _ = test_module.integrate(
        (1, np.zeros((1, 1))), np.ones(1), t_eval, 2.0, 1e-8, 1e-10, np.inf,
        *OFF)
    assert status_off == -1


def test_blow_ups_are_reported_at_the_same_time_on_both_backends(
        paper_scenario):
    """max |X(0)| is 20.2 in the paper loop (observer states): a limit of
    21 is crossed upwards at the same time on both backends (scipy's
    terminal event, the compiled bisection); a limit below |X(0)| is
    refused at t = 0."""
    from masndo.errors import SimulationError
    times = {}
    for backend in ("numba", "numpy"):
        fused = FusedLoop(paper_scenario.network, backend=backend)
        with pytest.raises(SimulationError, match="blew up at t = .* s") as e:
            fused.simulate(horizon=2.0, t_after=1.0, max_state=21.0)
        times[backend] = e.value.time
        with pytest.raises(SimulationError, match="starts beyond max_state"):
            fused.simulate(horizon=2.0, t_after=1.0, max_state=1.5)
    assert 0 < times["numba"] < 2.0
    assert times["numba"] == pytest.approx(times["numpy"], rel=1e-8)


def test_backends_agree_over_the_paper_run(paper_scenario):
    """The compiled backend and numpy with solve_ivp: same evaluations,
    same outputs to 1e-9 (rounding, through 9,000 evaluations)."""
    kw = dict(horizon=20.0, dt=0.01, rtol=1e-6, atol=1e-8, t_after=3.0)
    a = FusedLoop(paper_scenario.network, backend="numba").simulate(**kw)
    b = FusedLoop(paper_scenario.network, backend="numpy").simulate(**kw)
    assert a.settings["rhs_evaluations"] == b.settings["rhs_evaluations"]
    assert a.settings["backend"] == "numba" and b.settings["backend"] == \
        "numpy"
    np.testing.assert_allclose(a.response.outputs, b.response.outputs,
                               rtol=1e-9, atol=1e-9)
    for k in a.metrics:
        if isinstance(a.metrics[k], float):
            assert a.metrics[k] == pytest.approx(b.metrics[k], rel=1e-7)


def test_other_methods_use_the_compiled_rhs_through_solve_ivp(
        paper_scenario):
    kw = dict(horizon=2.0, dt=0.01, rtol=1e-8, atol=1e-10, t_after=1.0,
              method="DOP853")
    a = FusedLoop(paper_scenario.network, backend="numba").simulate(**kw)
    b = FusedLoop(paper_scenario.network, backend="numpy").simulate(**kw)
    assert a.settings["rhs_evaluations"] == b.settings["rhs_evaluations"]
    np.testing.assert_allclose(a.response.outputs, b.response.outputs,
                               rtol=1e-9, atol=1e-10)


def test_generated_modules_are_named_by_their_source(tmp_path, monkeypatch,
                                                    paper_scenario):
    import sys
    from masndo.fast import compiled as _compiled
    monkeypatch.setenv("MASNDO_CACHE_DIR", str(tmp_path))
    fused = FusedLoop(paper_scenario.network, backend="numpy")
    src = codegen.module_source([g.program for g in fused.groups]) + \
        f"\n# {tmp_path}\n"                                # not loaded yet
    mod = codegen.load_module(src)
    path = mod.__file__
    assert path.startswith(str(tmp_path))
    assert codegen.load_module(src) is mod
    other = codegen.load_module(src + "\n# changed\n")
    assert other is not mod and other.__file__ != path
    # a new process finds the file and imports it as it is ...
    import os
    stamp = os.stat(path).st_mtime_ns
    del sys.modules[mod.__name__]
    again = codegen.load_module(src)
    assert again.__file__ == path and os.stat(path).st_mtime_ns == stamp
    # ... and a damaged file of that name is written anew
    del sys.modules[mod.__name__]
    with open(path, "w") as fh:
        fh.write(src[:100])
    fixed = codegen.load_module(src)
    with open(fixed.__file__) as fh:
        assert fh.read() == src
    assert sorted(p.name for p in tmp_path.iterdir()
                  if not p.name.startswith("__pycache__")) == sorted(
        os.path.basename(f) for f in (path, other.__file__))  # no temporary
    # the first pass writes every agent's messages (x1 and v = F^1 + G^1
    # x^2 + Dhat^1), as the numpy printing of the same program does, and
    # as the model's F^1, G^1 and the observer's Dhat^1 = eta^1 + L x^1 + p
    # give them (independent of the program)
    rng = np.random.default_rng(5)
    X = rng.normal(scale=0.3, size=fused.nstates)
    args = _compiled._pack(fused)
    lead = fused.leader_signals(0.7)
    work = fixed.workspace(args, X.size)
    Z = np.empty_like(X)                    # the kernels' layout
    fixed.to_kernel(X, Z, args)
    back = np.empty_like(X)
    fixed.to_fused(Z, back, args)
    np.testing.assert_array_equal(back, X)
    fixed.evaluate(0.7, Z, np.empty_like(X), np.empty(0), work)
    msg = work[1].T                          # msg[i, :]: agent i's
    want, _ = fused._messages(X, lead)
    np.testing.assert_allclose(msg, want, rtol=1e-14, atol=1e-15)
    net = paper_scenario.network
    pos = {lab: k for k, lab in enumerate(fused.state_labels)}
    for i, name in enumerate(net.names):
        ag = net.agents[i]
        cm = ag.model.compile(ag.params)
        x = np.array([X[pos[f"{name}_plant_x{q}[{l}]"]] for q in (1, 2)
                      for l in (0, 1)])
        eta = np.array([X[pos[f"{name}_ndo1_eta1[{l}]"]] for l in (0, 1)])
        g = ag.ndo[0]
        Dhat = eta + g.L_matrix @ x[:2] + g.p
        v = cm.F(1, x[:2]) + cm.G(1, x[:2]) @ x[2:] + Dhat
        np.testing.assert_allclose(msg[:2, i], x[:2], rtol=0, atol=0)
        np.testing.assert_allclose(msg[2:, i], v, rtol=1e-13,
                                   atol=1e-14)


def test_cache_dir_falls_back_when_not_writable(tmp_path, monkeypatch):
    import os
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    monkeypatch.setenv("MASNDO_CACHE_DIR", str(blocker / "sub"))
    folder = codegen.cache_dir()
    assert folder != blocker / "sub" and "masndo" in folder.name
    assert folder.is_dir() and folder.stat().st_uid == os.getuid()
    assert not folder.stat().st_mode & 0o077       # private: imported from
    probe = folder / "probe"
    probe.write_text("x")
    probe.unlink()


def test_bad_backend_is_refused(paper_scenario):
    with pytest.raises(ValueError, match="`backend` must be one of"):
        FusedLoop(paper_scenario.network, backend="cuda")


def test_parallel_kernels_are_the_serial_ones(paper_scenario):
    """The threaded kernels (chunks of agents, `PARALLEL_FROM_AGENTS`)
    compute the serial ones' numbers exactly: each agent's arithmetic is
    the same, only the order of agents over threads differs."""
    from masndo.fast.compiled import CompiledLoop
    from helpers import ring_network
    fused = FusedLoop(ring_network("paper", N=130, seed=4, disturbance=True))
    serial = CompiledLoop(fused, parallel=False)
    threaded = CompiledLoop(fused, parallel=True)
    assert threaded.module is not serial.module
    rng = np.random.default_rng(8)
    for _ in range(3):
        X = rng.normal(scale=0.3, size=fused.nstates)
        t = rng.uniform(0, 5)
        np.testing.assert_array_equal(threaded.rhs(t, X), serial.rhs(t, X))
        np.testing.assert_array_equal(threaded.outputs(t, X),
                                      serial.outputs(t, X))


def _synthetic_model():
    """n = 3, m = 3, s = 4: G^1 and G^3 depend on the state, G^2 on the
    parameters only; model uncertainty at levels 2 and 3."""
    import sympy as sp
    from masndo.models import StrictFeedbackModel

    class Synthetic(StrictFeedbackModel):
        name = "synthetic_test"
        n, m, s = 3, 3, 4
        description = "test model"
        citation = "none"
        parameters = {"a": 0.5, "b": 0.2, "k": 1.0}

        def equations(self, x, p):
            x1, x2, x3 = x
            F1 = sp.Matrix([p["a"] * sp.sin(x1[1]), x1[0] * x1[2] / 10,
                            sp.cos(x1[0]) - 1])
            G1 = sp.eye(3) + p["b"] * sp.diag(sp.sin(x1[0]), 0,
                                              sp.cos(x1[1])) / 2
            F2 = sp.Matrix([x2[0] * x1[1], -x2[1], x2[2] * sp.sin(x1[2])])
            G2 = p["k"] * sp.Matrix([[1, 0.2, 0], [0, 1, 0.1],
                                     [0.1, 0, 1]])
            F3 = sp.Matrix([-x3[0], x3[1] * x2[0] / 10, sp.sin(x3[2])])
            G3 = sp.Matrix([[1 + x1[0] ** 2 / 10, 0.2, 0, 0.1],
                            [0, 1, 0.3 * sp.sin(x2[1]), 0],
                            [0.1, 0, 1, 0.5]])
            dF = [sp.zeros(3, 1), sp.Matrix([x2[0] ** 2 / 10, 0, 0]),
                  sp.Matrix([0, sp.sin(x3[0]) / 20, 0])]
            return [F1, F2, F3], [G1, G2, G3], dF
    return Synthetic()


@pytest.mark.parametrize("protocol, use_ndo", [("corrected", True),
                                               ("paper", True),
                                               ("corrected", False)])
def test_kernels_on_a_model_no_shipped_one_reaches(protocol, use_ndo):
    """m = 3, s = 4 > m with a state-dependent G^n, state-dependent G^1,
    full (non-diagonal) C and L with p != 0, per-agent parameters and
    filter constants, multi-term disturbances with offsets, a weighted
    graph and two pinning weights: compiled = numpy = interconnect."""
    from masndo.blocks.ndo import LinearGain
    from masndo.blocks.sources import Sinusoid, SumOfSinusoids
    model = _synthetic_model()
    rng = np.random.default_rng(11)
    N, m = 4, 3

    def spd():
        B = rng.normal(scale=0.3, size=(m, m))
        return 2.0 * np.eye(m) + B @ B.T

    agents = []
    for i in range(N):
        dist = [[SumOfSinusoids([Sinusoid(0.1, 0.3 + 0.1 * q, 0.2 * l),
                                 Sinusoid(0.05, 1.1, 0.7)], offset=0.02 * l)
                 for l in range(m)] for q in range(3)]
        agents.append(masndo.Agent(
            model, x0=list(rng.normal(scale=0.2, size=9)),
            C=[spd() for _ in range(3)],
            tau=[list(rng.uniform(0.01, 0.03, m)) for _ in range(2)],
            ndo=[LinearGain(spd(), p=rng.normal(scale=0.1, size=m))
                 for _ in range(3)],
            disturbance=dist,
            params={"a": rng.uniform(0.4, 0.6), "k": rng.uniform(0.9, 1.1)},
            Dhat0=[rng.normal(scale=0.1, size=m) for _ in range(3)]))
    A = np.zeros((N, N))
    for i in range(N):
        A[i, (i + 1) % N] = A[(i + 1) % N, i] = 0.5 + 0.25 * i
    leader = [SumOfSinusoids([Sinusoid(0.5, 0.5, 0.3 * l)], offset=0.1)
              for l in range(m)]
    net = masndo.Network(A, agents, leader, pinning=[1.0, 0, 0.5, 0],
                         protocol=protocol, use_ndo=use_ndo)
    numba_loop = FusedLoop(net, backend="numba")
    numpy_loop = FusedLoop(net, backend="numpy")
    with net.closed_loop() as loop:
        sysm = loop.system
        perm = [numba_loop.state_labels.index(s) for s in sysm.state_labels]
        np.testing.assert_allclose(numba_loop.initial_state()[perm],
                                   loop.initial_state(), rtol=1e-12,
                                   atol=1e-12)
        for _ in range(3):
            X = rng.normal(scale=0.3, size=sysm.nstates)
            t = rng.uniform(0.0, 10.0)
            Xf = np.empty_like(X)
            Xf[perm] = X
            U = np.zeros(sysm.ninputs)
            want = sysm.dynamics(t, X, U)
            got = numba_loop.rhs(t, Xf)
            np.testing.assert_allclose(got[perm], want, rtol=1e-10,
                                       atol=1e-12 * np.abs(want).max())
            np.testing.assert_allclose(got, numpy_loop.rhs(t, Xf),
                                       rtol=1e-13, atol=1e-14)
            want = sysm.output(t, X, U)
            np.testing.assert_allclose(numba_loop.outputs(t, Xf), want,
                                       rtol=1e-10,
                                       atol=1e-12 * np.abs(want).max())


@pytest.fixture(scope="module")
def paper_compiled(paper_scenario):
    """The paper loop on the compiled backend, and its 20 s run stored
    (`integrate`) at the scenario's output times."""
    fused = FusedLoop(paper_scenario.network, backend="numba")
    comp = fused.compiled
    t_eval = np.linspace(0.0, 20.0, 2001)
    run = comp.integrate(fused.initial_state(), t_eval, 20.0, 1e-6, 1e-8,
                         1e6, *OFF)
    return fused, comp, t_eval, run


def _accumulators_from_outputs(fused, t, Y, t_after, band):
    """The metrics' accumulators per agent from the stored outputs, by the
    output labels (``<agent>_e[l]`` ...), as `masndo.fast.batch` computes
    them."""
    labels = fused.output_labels()
    names = fused.network.names
    after = t >= t_after

    def rows(name, base):
        pattern = re.compile(rf"{name}_{base}\d*\[\d+\]$" if base[0] == "D"
                             else rf"{name}_{base}\[\d+\]$")
        return [k for k, lab in enumerate(labels) if pattern.match(lab)]
    acc = {k: [] for k in ("e_max", "z_max", "u_max", "sq", "count",
                           "last_out")}
    for name in names:
        e = np.abs(Y[rows(name, "e")]).max(axis=0)
        late = np.nonzero(e > band)[0]
        acc["last_out"].append(late.max() if late.size else -1)
        acc["e_max"].append(e[after].max())
        acc["z_max"].append(np.abs(Y[rows(name, "z1")][:, after]).max())
        acc["u_max"].append(np.abs(Y[rows(name, "u")][:, after]).max())
        err = Y[rows(name, "D")][:, after] - Y[rows(name, "Dhat")][:, after]
        acc["sq"].append(np.sum(err ** 2))
        acc["count"].append(err.size)
    return {k: np.array(v) for k, v in acc.items()}


def test_integrate_metrics_reduces_integrates_run(paper_compiled):
    """`integrate_metrics` takes `integrate`'s steps bit for bit (nfev,
    steps, final state) and its accumulators are those of the outputs of
    the stored run (`outputs_at`), from the output labels: maxima and the
    last index outside the band exactly, the sum of squares to
    rounding."""
    from masndo.fast.compiled import metric_rows
    from masndo.loop.metrics import SETTLING_BAND
    fused, comp, t_eval, run = paper_compiled
    status, t_stop, Y, nfev, nsteps, _ = run
    got = comp.integrate_metrics(fused.initial_state(), t_eval, 20.0, 1e-6,
                                 1e-8, 1e6, *OFF, 3.0, metric_rows(fused))
    assert got[:4] == (status, t_stop, nfev, nsteps) == (0, 20.0, nfev,
                                                         nsteps)
    np.testing.assert_array_equal(got[5], Y[:, -1])
    want = _accumulators_from_outputs(fused, t_eval,
                                      comp.outputs_at(t_eval, Y), 3.0,
                                      SETTLING_BAND)
    acc = got[6]
    for k in ("e_max", "z_max", "u_max", "count", "last_out"):
        np.testing.assert_array_equal(acc[k], want[k], err_msg=k)
    assert acc["last_out"].dtype == np.int64
    assert np.all(want["last_out"] > 0) and np.all(want["count"] > 0)
    np.testing.assert_allclose(acc["sq"], want["sq"], rtol=1e-12, atol=0)
    # two segments, the accumulators carried over, are the one run
    half = 1001
    first = comp.integrate_metrics(fused.initial_state(), t_eval[:half],
                                   10.0, 1e-6, 1e-8, 1e6, *OFF, 3.0,
                                   metric_rows(fused))
    second = comp.integrate_metrics(first[5], t_eval[half - 1:], 20.0, 1e-6,
                                    1e-8, 1e6, *OFF, 3.0, metric_rows(fused),
                                    acc=first[6], k0=half - 1)
    assert second[0] == 0 and second[6] is first[6]
    np.testing.assert_array_equal(second[6]["last_out"], want["last_out"])
    np.testing.assert_allclose(second[6]["e_max"], want["e_max"], rtol=1e-6)
    # t = 10, the first segment's end and the second's start, counted
    # in both: the stored run's accumulators plus that one time's
    Y = comp.outputs_at(t_eval, run[2])
    once = _accumulators_from_outputs(fused, t_eval[half - 1:half],
                                      Y[:, half - 1:half], 3.0,
                                      SETTLING_BAND)
    np.testing.assert_array_equal(second[6]["count"],
                                  want["count"] + once["count"])
    # the restart at t = 10 takes other steps: the maxima after it agree
    # to the solver's tolerance (measured: z_max 2e-7, u_max 1.1e-5, the
    # gains times the states' error), the sum of squares to 4e-15
    np.testing.assert_allclose(second[6]["z_max"], want["z_max"],
                               rtol=1e-6, atol=0)
    np.testing.assert_allclose(second[6]["u_max"], want["u_max"],
                               rtol=1e-4, atol=0)
    np.testing.assert_allclose(second[6]["sq"], want["sq"] + once["sq"],
                               rtol=1e-10, atol=0)


def test_scipy_methods_set_threads_once_per_run(paper_compiled,
                                                monkeypatch):
    """On the compiled right-hand side, scipy's methods choose and set
    numba's threads once around `solve_ivp` (`CompiledLoop.run_threads`),
    not per evaluation; `rhs` called alone still sets them, and the
    derivative is the one computed without threads."""
    from helpers import spy_numba_threads
    fused, comp, _, _ = paper_compiled
    X = fused.initial_state()
    ref = comp.rhs(0.3, X)
    used = spy_numba_threads(monkeypatch)
    monkeypatch.setattr(comp, "parallel", True)   # as a threaded module
    sol, calls, _ = fused.integrate(horizon=0.2, dt=0.1, method="RK23")
    assert calls > 10 and used == [comp.threads]
    used.clear()
    np.testing.assert_array_equal(comp.rhs(0.3, X), ref)
    assert used == [comp.threads] and not comp._held


def test_compiled_kernels_divide_as_ieee_754_does():
    """A division by zero in a model gives inf in the compiled right-hand
    side, as in the numpy one (numba's ``error_model="numpy"``: no test
    and branch per division), not a ZeroDivisionError from inside the
    kernel."""
    import sympy as sp
    from masndo.blocks.sources import Sinusoid, SumOfSinusoids
    from masndo.models import StrictFeedbackModel

    class Reciprocal(StrictFeedbackModel):
        name = "reciprocal_test"
        n, m, s = 2, 1, 1
        description = "test model: F^1 = a / x^1"
        citation = "none"
        parameters = {"a": 0.1}

        def equations(self, x, p):
            return ([sp.Matrix([p["a"] / x[0][0]]), sp.Matrix([0])],
                    [sp.eye(1), sp.eye(1)], [sp.zeros(1, 1), sp.zeros(1, 1)])

    agents = [masndo.Agent(Reciprocal(), C=[2.0, 2.0], tau=[0.02],
                           x0=[0.5, 0.0]) for _ in range(2)]
    net = masndo.Network(np.array([[0, 1.0], [1.0, 0]]), agents,
                         [SumOfSinusoids([Sinusoid(1.0, 0.5, 0.0)])],
                         pinning=[1.0, 0])
    compiled = FusedLoop(net, backend="numba")
    X = compiled.initial_state()
    X[compiled.state_labels.index("A1_plant_x1[0]")] = 0.0
    got = compiled.rhs(0.3, X)
    with np.errstate(divide="ignore", invalid="ignore"):
        want = FusedLoop(net, backend="numpy").rhs(0.3, X)
    assert np.isinf(got).any()
    np.testing.assert_array_equal(got, want)


def test_threaded_vector_work_is_the_serial_one_bit_for_bit():
    """The step's vector work of a threaded module (`dopri._stage_wide`
    and the others, on numba's threads from `dopri.THREADED_FROM`
    elements) computes each element as the serial helpers do: the same
    numbers exactly, on a vector past the threshold of an odd size (the
    threads' shares unequal)."""
    from masndo.fast.compiled import dopri
    rng = np.random.default_rng(21)
    n = dopri.THREADED_FROM + 1001
    K = rng.normal(size=(7, n))
    y, ynew = rng.normal(size=n), rng.normal(size=n)
    for s in range(1, 7):
        a, b = np.empty(n), np.empty(n)
        dopri._stage_wide(s, K, y, 0.013, a)
        dopri._stage(s, K, y, 0.013, b)
        np.testing.assert_array_equal(a, b)
        # against the tableau directly, as scipy's step combines it
        coef = dopri._A[s, :s] if s < 6 else dopri._B
        want = y + (K[:s].T @ coef) * 0.013
        np.testing.assert_allclose(a, want, rtol=1e-13, atol=1e-15)
    a, b = np.empty(n), np.empty(n)
    dopri._error_wide(K, y, ynew, 0.013, 1e-8, 1e-6, a)
    dopri._scaled_error(K, y, ynew, 0.013, 1e-8, 1e-6, b)
    np.testing.assert_array_equal(a, b)
    Qa, Qb = np.empty((4, n)), np.empty((4, n))
    dopri._interpolant_wide(K, Qa)
    dopri._interpolant(K, Qb)
    np.testing.assert_array_equal(Qa, Qb)
    np.testing.assert_allclose(Qa, (K.T @ dopri._P).T, rtol=1e-12,
                               atol=1e-13)
