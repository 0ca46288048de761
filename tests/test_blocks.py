"""Each block against an independent oracle.

The oracles are analytic solutions (the NDO's error equation, the filter's
first-order lag), identities of docs/theory.md checked at random points (the
corrected law's dz^1/dt, the paper law's Eqs. 11, 16, 26), the
pseudo-inverse identity of the s > m final law, and finite differences
(the leader's derivatives).

The test models below are defined here, once, by functions written against
a math library ``lib`` (sympy or numpy): masndo receives the sympy version
(and compiles it with lambdify), the tests evaluate the numpy version
directly.  They are not registered in `masndo.models.MODELS`.
"""

import numpy as np
import pytest
import sympy as sp
import control as ct
from scipy.linalg import expm

from masndo.blocks import (
    LinearGain, NonlinearGain, backstepping_law, consensus_block,
    corrected_first_law, disturbance_block, dsc_filter, leader_block,
    ndo_block, paper_first_law, plant_block, tracking_monitor,
    velocity_message)
from masndo.blocks.sources import Sinusoid, SumOfSinusoids
from masndo.models import StrictFeedbackModel

M = 2


# -- test models: n levels, m = 2, s inputs, state-dependent G ----------------

def _F(q, x, lib):
    xq = x[q - 1]
    return [-xq[0] + 0.5 * lib.sin(x[0][1]),
            -2 * xq[1] + 0.5 * lib.cos(xq[0])]


def _G(q, x, n, s, lib, const=False):
    xq = x[q - 1]
    if const:                     # constant G^q: inverted once by masndo
        if q < n or s == M:
            return [[2.0, 0.3], [-0.3, 1.5]]
        return [[1.0, 0.5, 0.2], [0.0, 1.0, 0.3]]
    if q < n or s == M:
        return [[2 + lib.sin(x[0][0]), 0.3],
                [-0.3, 1.5 + lib.cos(xq[1]) ** 2]]
    return [[1 + 0.5 * lib.sin(xq[0]) ** 2, 0.4, 0.2 * lib.sin(x[0][0])],
            [0.1, 1.0, lib.cos(xq[1])]]


def _dF(q, x, lib):
    xq = x[q - 1]
    return [0.2 * lib.sin(xq[0]) * x[0][1] / (1 + x[0][1] ** 2),
            0.1 * lib.cos(xq[1])]


def make_model(n, s, uncertain, const_G=False):
    """A StrictFeedbackModel instance (not registered)."""

    class TestModel(StrictFeedbackModel):
        name = f"test_n{n}_s{s}_{'u' if uncertain else 'c'}{const_G:d}"
        description = "a test model"
        parameters = {}

        def equations(self, x, p):
            xs = [list(xq) for xq in x]
            F = [sp.Matrix(_F(q, xs, sp)) for q in range(1, n + 1)]
            G = [sp.Matrix(_G(q, xs, n, s, sp, const_G))
                 for q in range(1, n + 1)]
            dF = ([sp.Matrix(_dF(q, xs, sp)) for q in range(1, n + 1)]
                  if uncertain else None)
            return F, G, dF

    TestModel.n, TestModel.m, TestModel.s = n, M, s
    return TestModel()


class Numeric:
    """The same model evaluated directly in numpy (the oracle)."""

    def __init__(self, n, s, uncertain, const_G=False):
        self.n, self.s, self.uncertain, self.const = n, s, uncertain, const_G

    def levels(self, xbar):
        return [xbar[k * M:(k + 1) * M] for k in range(len(xbar) // M)]

    def F(self, q, xbar):
        return np.array(_F(q, self.levels(xbar), np), dtype=float)

    def G(self, q, xbar):
        return np.array(_G(q, self.levels(xbar), self.n, self.s, np,
                           self.const), dtype=float)

    def dF(self, q, xbar):
        if not self.uncertain:
            return np.zeros(M)
        return np.array(_dF(q, self.levels(xbar), np), dtype=float)


MODELS = {key: (make_model(*key), Numeric(*key)) for key in
          [(2, 3, True), (2, 3, False), (3, 2, True), (2, 2, True),
           (2, 3, True, True), (3, 2, True, True)]}


def out(sys, u, t=0.0, x=None):
    """A block's output at inputs ``u`` (a static block has no state)."""
    x = np.zeros(sys.nstates) if x is None else x
    return np.asarray(sys.output(t, x, np.asarray(u, dtype=float)))


def spd(rng, k=M):
    B = rng.normal(size=(k, k))
    return B @ B.T + k * np.eye(k)


def source(name, signals, labels):
    """A static block publishing ``signals(t) -> array`` (the tests' own,
    not masndo's sources)."""
    return ct.nlsys(None, lambda t, x, u, p: np.asarray(signals(t), float),
                    inputs=0, outputs=labels, name=name)


def vec(name, k):
    return [f"{name}[{i}]" for i in range(k)]


# -- plant --------------------------------------------------------------------

@pytest.mark.parametrize("key", [(2, 3, True), (3, 2, True)])
def test_plant_rhs_and_D_is_DeltaF_plus_d(key):
    model, num = MODELS[key]
    n, s = model.n, model.s
    plant = plant_block(model, "plant")
    rng = np.random.default_rng(0)
    for _ in range(5):
        x, uu, d = (rng.normal(size=n * M), rng.normal(size=s),
                    rng.normal(size=n * M))
        U = np.concatenate([uu, d])
        nxt = [x[q * M:(q + 1) * M] for q in range(1, n)] + [uu]
        want_dx = np.concatenate([
            num.F(q, x[:q * M]) + num.G(q, x[:q * M]) @ nxt[q - 1]
            + num.dF(q, x[:q * M]) + d[(q - 1) * M:q * M]
            for q in range(1, n + 1)])
        np.testing.assert_allclose(plant.dynamics(0.0, x, U), want_dx,
                                   rtol=1e-13, atol=1e-13)
        want_D = np.concatenate([num.dF(q, x[:q * M]) + d[(q - 1) * M:q * M]
                                 for q in range(1, n + 1)])
        y = out(plant, U, x=x)
        np.testing.assert_allclose(y[:n * M], x, rtol=0, atol=0)
        np.testing.assert_allclose(y[n * M:], want_D, rtol=1e-13,
                                   atol=1e-13)
        assert np.any(np.abs(want_D - d) > 1e-3)   # DeltaF is not zero


# -- NDO ----------------------------------------------------------------------

def _ndo_loop(model, gains, u_of_t, d_of_t):
    """Plant + one NDO per level; u and d come from the tests' sources."""
    n, s = model.n, model.s
    plant = plant_block(model, "plant")
    cm = model.compile()
    ndos = [ndo_block(cm, q, gains[q - 1], f"ndo{q}") for q in range(1, n + 1)]
    srcs = [source("usrc", u_of_t, vec("u", s)),
            source("dsrc", d_of_t,
                   [v for q in range(1, n + 1) for v in vec(f"d{q}", M)])]
    outs = [v for q in range(1, n + 1) for v in vec(f"D{q}", M)]
    outs += [v for q in range(1, n + 1) for v in vec(f"Dhat{q}", M)]
    sysm = ct.interconnect([plant] + ndos + srcs, inputs=[], outputs=outs,
                           name="ndo_test")
    return sysm, plant, ndos


def _ndo_initial(sysm, model, gains, x0):
    X0 = np.zeros(sysm.nstates)
    X0[:model.n * M] = x0
    for q in range(1, model.n + 1):
        k = model.n * M + (q - 1) * M
        X0[k:k + M] = -gains[q - 1].P(x0[:q * M])   # eta(0) = 0 - P
    return X0


def _scaled(err, ref, rtol, atol):
    return np.abs(err) / (atol + rtol * np.abs(ref))


def test_ndo_recovers_a_constant_disturbance_at_rate_L():
    """Eq. (28) with dD/dt = 0: Dtilde(t) = expm(-L t) Dtilde(0), for a
    non-symmetric L^1 and a scalar L^2 (G state dependent, s = 3)."""
    model, _ = MODELS[(2, 3, False)]
    L1 = np.array([[1.2, 0.4], [-0.1, 0.7]])
    gains = [LinearGain(L1, [0.3, -0.2]), LinearGain(2.5, 0.1, m=M)]
    d = np.array([0.4, -0.3, 0.8, 0.2])
    sysm, _, _ = _ndo_loop(model, gains, lambda t: [0.3 * np.sin(t), 0.2,
                                                    -0.1 * np.cos(2 * t)],
                           lambda t: d)
    x0 = np.array([0.3, -0.2, 0.1, 0.5])
    T = np.linspace(0, 4, 81)
    rtol, atol = 1e-9, 1e-11
    r = ct.input_output_response(sysm, T, 0, _ndo_initial(sysm, model, gains,
                                                          x0),
                                 solve_ivp_kwargs=dict(rtol=rtol, atol=atol))
    y = np.asarray(r.outputs)
    Dt = y[:4] - y[4:]
    np.testing.assert_allclose(Dt[:, 0], d, rtol=0, atol=1e-15)  # Dhat(0)=0
    ref1 = np.array([expm(-L1 * t) @ d[:2] for t in T]).T
    ref2 = d[2:, None] * np.exp(-2.5 * T)
    ref = np.vstack([ref1, ref2])
    # Dhat = eta + P is a difference of O(|x|) = O(1) terms, so the error
    # scale is max(|Dtilde|, 1), not |Dtilde| as Dtilde decays
    e = _scaled(Dt - ref, np.maximum(np.abs(ref), 1.0), rtol, atol)
    assert np.sqrt(np.mean(e ** 2, axis=0)).max() < 5
    assert np.all(np.abs(Dt[:, -1]) < np.abs(d) * np.exp(-0.5 * 4) + 1e-6)


def test_ndo_tracks_a_sinusoid_as_the_first_order_response():
    """Eq. (28) with D = A sin(w t + phi) and L = l I: per component,
    Dtilde(t) = e^{-lt} Dtilde(0) + A w [l cos(wt+phi) + w sin(wt+phi)
    - e^{-lt} (l cos phi + w sin phi)] / (l^2 + w^2)."""
    model, _ = MODELS[(2, 3, False)]
    ls = (1.5, 0.8)
    gains = [LinearGain(ls[0], m=M), LinearGain(ls[1], [0.2, 0.1], m=M)]
    A = np.array([0.3, 0.7, 0.5, 0.2])
    w = np.array([0.5, 2.0, 1.0, 3.0])
    ph = np.array([0.4, 1.2, -0.3, 0.0])
    sysm, _, _ = _ndo_loop(model, gains,
                           lambda t: [0.2 * np.cos(t), 0.1, 0.3 * np.sin(t)],
                           lambda t: A * np.sin(w * t + ph))
    x0 = np.array([0.1, 0.2, -0.3, 0.4])
    T = np.linspace(0, 6, 121)
    rtol, atol = 1e-9, 1e-11
    r = ct.input_output_response(sysm, T, 0, _ndo_initial(sysm, model, gains,
                                                          x0),
                                 solve_ivp_kwargs=dict(rtol=rtol, atol=atol))
    y = np.asarray(r.outputs)
    Dt = y[:4] - y[4:]
    l = np.repeat(ls, M)[:, None]
    tt = T[None, :]
    W, P, AA = w[:, None], ph[:, None], A[:, None]
    ref = (np.exp(-l * tt) * AA * np.sin(P)
           + AA * W * (l * np.cos(W * tt + P) + W * np.sin(W * tt + P)
                       - np.exp(-l * tt) * (l * np.cos(P) + W * np.sin(P)))
           / (l ** 2 + W ** 2))
    e = _scaled(Dt - ref, np.maximum(np.abs(ref), 1.0), rtol, atol)
    assert np.sqrt(np.mean(e ** 2, axis=0)).max() < 5


@pytest.mark.parametrize("key", [(2, 3, True), (3, 2, True)])
def test_ndo_error_equation_at_random_points(key):
    """dDhat/dt = L (D - Dhat) (Eq. 28 rearranged: dDtilde/dt = dD/dt -
    L Dtilde) for every level, with a linear and a nonlinear P, evaluated
    from the NDO's and the plant's right-hand sides."""
    model, num = MODELS[key]
    n, s = model.n, model.s
    cm = model.compile()
    plant = plant_block(model, "plant")
    lin = LinearGain([[1.0, 0.3], [0.2, 2.0]], [0.1, 0.0])
    nonlin = NonlinearGain(
        lambda xb: xb[-M:] + 0.3 * np.sin(xb[-M:]) ** 2 * xb[-M:],
        lambda xb: np.diag(1 + 0.3 * (np.sin(xb[-M:]) ** 2
                                      + 2 * np.sin(xb[-M:])
                                      * np.cos(xb[-M:]) * xb[-M:])), M)
    rng = np.random.default_rng(5)
    for gain in (lin, nonlin):
        for q in range(1, n + 1):
            ndo = ndo_block(cm, q, gain, f"ndo{q}")
            for _ in range(4):
                x, uu, d = (rng.normal(size=n * M), rng.normal(size=s),
                            rng.normal(size=n * M))
                eta = rng.normal(size=M)
                xbar = x[:q * M]
                nxt = x[q * M:(q + 1) * M] if q < n else uu
                inp = np.concatenate([xbar, nxt])
                Dhat = out(ndo, inp, x=eta)
                dx = plant.dynamics(0.0, x, np.concatenate([uu, d]))
                dxq = dx[(q - 1) * M:q * M]
                # dDhat/dt = deta/dt + dP/dx^q dx^q/dt (P depends on x^q)
                dDhat = ndo.dynamics(0.0, eta, inp) + gain.L(xbar) @ dxq
                D = num.dF(q, xbar) + d[(q - 1) * M:q * M]
                np.testing.assert_allclose(dDhat, gain.L(xbar) @ (D - Dhat),
                                           rtol=1e-11, atol=1e-11)


def test_nonlinear_gain_is_called_once_per_evaluation():
    """An observer with a NonlinearGain evaluates the user's P and L once
    each per output or derivative call (not once per entry), and still
    gives Dhat = eta + P(xbar) (the closed form)."""
    model, _ = MODELS[(2, 3, True)]
    cm = model.compile()
    calls = {"P": 0, "L": 0}

    def P(xb):
        calls["P"] += 1
        return xb[-M:] + 0.3 * np.sin(xb[-M:])

    def L(xb):
        calls["L"] += 1
        return np.diag(1 + 0.3 * np.cos(xb[-M:]))

    ndo = ndo_block(cm, 2, NonlinearGain(P, L, M), "ndo2")
    rng = np.random.default_rng(8)
    for _ in range(3):
        eta, inp = rng.normal(size=M), rng.normal(size=ndo.ninputs)
        calls.update(P=0, L=0)
        y = out(ndo, inp, x=eta)
        assert calls["P"] == 1 and calls["L"] <= 1, calls
        xbar = inp[:2 * M]
        np.testing.assert_allclose(y, eta + P(xbar), rtol=1e-14, atol=1e-14)
        calls.update(P=0, L=0)
        ndo.dynamics(0.0, eta, inp + 0.1)
        assert calls["P"] <= 1 and calls["L"] <= 1, calls


@pytest.mark.parametrize("m", [1, 3])
def test_model_free_blocks_build_for_any_m(m):
    """The filter (at a level no shipped model has), the consensus error
    and the monitor are generated for any m, against their closed forms:
    dabar/dt = (alpha - abar)/tau, z1 = sum_j a_ij (x1 - x1_j) + h (x1 -
    yr), e = y - yr."""
    rng = np.random.default_rng(m)
    tau = rng.uniform(0.01, 0.1, size=m)
    filt = dsc_filter(6, m, tau, "filter6")
    assert filt.input_labels == vec("alpha6", m)
    assert filt.state_labels == vec("abar6", m)
    abar, alpha = rng.normal(size=m), rng.normal(size=m)
    np.testing.assert_allclose(filt.dynamics(0.0, abar, alpha),
                               (alpha - abar) / tau, rtol=1e-14)
    np.testing.assert_allclose(filt.output(0.0, abar, alpha),
                               np.concatenate([abar, (alpha - abar) / tau]),
                               rtol=1e-14)
    nb = {"A2": 1.5, "A7": 0.25}
    cons = consensus_block(m, nb, 0.6, "consensus")
    assert cons.input_labels == vec("x1", m) + vec("A2__x1", m) + \
        vec("A7__x1", m) + vec("yr", m)
    x1, xa, xb, yr = (rng.normal(size=m) for _ in range(4))
    np.testing.assert_allclose(
        cons.output(0.0, [], np.concatenate([x1, xa, xb, yr])),
        1.5 * (x1 - xa) + 0.25 * (x1 - xb) + 0.6 * (x1 - yr), rtol=1e-13,
        atol=1e-14)
    assert consensus_block(m, nb, 0.0).input_labels == vec("x1", m) + \
        vec("A2__x1", m) + vec("A7__x1", m)
    mon = tracking_monitor(m)
    y, r = rng.normal(size=m), rng.normal(size=m)
    np.testing.assert_allclose(mon.output(0.0, [], np.concatenate([y, r])),
                               y - r, rtol=1e-14, atol=1e-14)


# -- DSC filter ---------------------------------------------------------------

def _filter_response(tau, alpha_of_t, abar0, T, rtol=1e-10, atol=1e-12):
    filt = dsc_filter(1, M, tau, "filter1")
    src = source("asrc", alpha_of_t, vec("alpha1", M))
    sysm = ct.interconnect([filt, src], inputs=[],
                           outputs=vec("alpha1", M) + vec("abar1", M)
                           + vec("dabar1", M), name="filter_test")
    r = ct.input_output_response(sysm, T, 0, abar0,
                                 solve_ivp_kwargs=dict(rtol=rtol, atol=atol))
    y = np.asarray(r.outputs)
    return y[:M], y[M:2 * M], y[2 * M:]


def test_filter_step_response_is_the_first_order_lag():
    tau = np.array([0.02, 0.05])
    step, abar0 = np.array([1.5, -0.7]), np.array([0.2, 0.4])
    T = np.linspace(0, 0.3, 301)
    rtol, atol = 1e-10, 1e-12
    alpha, abar, dabar = _filter_response(tau, lambda t: step, abar0, T,
                                          rtol, atol)
    ref = step[:, None] + (abar0 - step)[:, None] * np.exp(
        -T[None, :] / tau[:, None])
    dref = (step - abar0)[:, None] / tau[:, None] * np.exp(
        -T[None, :] / tau[:, None])
    assert np.sqrt(np.mean(_scaled(abar - ref, ref, rtol, atol) ** 2,
                           axis=0)).max() < 5
    np.testing.assert_allclose(dabar, (alpha - abar) / tau[:, None],
                               rtol=1e-14, atol=1e-14)
    # dabar = (alpha - abar)/tau carries abar's error divided by tau
    e = _scaled((dabar - dref) * tau[:, None], np.maximum(np.abs(ref), 1.0),
                rtol, atol)
    assert np.sqrt(np.mean(e ** 2, axis=0)).max() < 5


def test_filter_sine_response_is_the_first_order_lag():
    """alpha = sin(w t), abar(0) = 0: abar = [sin wt - w tau cos wt
    + w tau e^{-t/tau}] / (1 + (w tau)^2)."""
    tau = np.array([0.02, 0.1])
    w = np.array([5.0, 3.0])
    T = np.linspace(0, 1.0, 201)
    rtol, atol = 1e-10, 1e-12
    alpha, abar, dabar = _filter_response(tau, lambda t: np.sin(w * t),
                                          np.zeros(M), T, rtol, atol)
    W, TA, tt = w[:, None], tau[:, None], T[None, :]
    ref = (np.sin(W * tt) - W * TA * np.cos(W * tt)
           + W * TA * np.exp(-tt / TA)) / (1 + (W * TA) ** 2)
    dref = (W * np.cos(W * tt) + W ** 2 * TA * np.sin(W * tt)
            - W * np.exp(-tt / TA)) / (1 + (W * TA) ** 2)
    e = _scaled(abar - ref, np.maximum(np.abs(ref), 1.0), rtol, atol)
    assert np.sqrt(np.mean(e ** 2, axis=0)).max() < 5
    np.testing.assert_allclose(dabar, (alpha - abar) / TA, rtol=1e-13,
                               atol=1e-13)
    e = _scaled((dabar - dref) * TA, np.maximum(np.abs(ref), 1.0), rtol,
                atol)
    assert np.sqrt(np.mean(e ** 2, axis=0)).max() < 5


def test_filter_refuses_a_non_positive_time_constant():
    with pytest.raises(ValueError, match="> 0"):
        dsc_filter(1, M, [0.02, 0.0])


# -- the corrected first-level law --------------------------------------------

@pytest.mark.parametrize("exact", [True, False],
                         ids=["Dhat=D", "any Dhat"])
@pytest.mark.parametrize("h", [0.0, 0.7])
def test_corrected_law_gives_the_error_dynamics_of_protocols_md(exact, h):
    """dz_i^1/dt = -C^1 z_i^1 + b_i G_i^1 (z_i^2 + eps_i^1)
    + b_i Dtilde_i^1 - sum_j a_ij Dtilde_j^1, eps = abar^1 - alpha^1,
    computed from the plants' derivatives (agent i and two neighbours of
    different models)."""
    rng = np.random.default_rng(11 + int(10 * h) + exact)
    agents = {"A1": MODELS[(2, 3, True)], "A2": MODELS[(3, 2, True)],
              "A3": MODELS[(2, 2, True)]}
    weights = {"A2": 0.6, "A3": 1.4}            # neighbours of A1
    b = sum(weights.values()) + h
    C1 = spd(rng)
    state = {}
    for name, (model, num) in agents.items():
        n, s = model.n, model.s
        x = rng.normal(size=n * M)
        uu, d = rng.normal(size=s), rng.normal(size=n * M)
        D1 = num.dF(1, x[:M]) + d[:M]
        Dhat1 = D1 if exact else D1 + rng.normal(size=M)
        dx = plant_block(model, "plant").dynamics(0.0, x,
                                                  np.concatenate([uu, d]))
        state[name] = dict(x=x, D1=D1, Dhat1=Dhat1, dx1=dx[:M])
    yr, dyr = rng.normal(size=M), rng.normal(size=M)
    model, num = agents["A1"]
    me = state["A1"]
    x1, x2 = me["x"][:M], me["x"][M:2 * M]
    # z1 from the consensus block, v_j from the neighbours' message blocks
    cons = consensus_block(M, weights, h, "consensus")
    z1 = out(cons, np.concatenate(
        [x1] + [state[j]["x"][:M] for j in weights]
        + ([yr] if h > 0 else [])))
    v = {}
    for j in weights:
        mj = agents[j][0]
        v[j] = out(velocity_message(mj.compile(), "message"), np.concatenate(
            [state[j]["x"][:M], state[j]["x"][M:2 * M], state[j]["Dhat1"]]))
    law = corrected_first_law(model.compile(), C1, weights, h, "law1")
    y = out(law, np.concatenate([x1, me["Dhat1"], z1]
                                + [v[j] for j in weights]
                                + ([dyr] if h > 0 else [])))
    alpha1, c1 = y[:M], y[M:]
    abar = alpha1 + 0.1 * rng.normal(size=M)           # filter state
    z2, eps = x2 - abar, abar - alpha1
    dz1 = b * me["dx1"] - sum(a * state[j]["dx1"]
                              for j, a in weights.items()) - h * dyr
    G1 = num.G(1, x1)
    Dt = {k: st["D1"] - st["Dhat1"] for k, st in state.items()}
    want = (-C1 @ z1 + b * G1 @ (z2 + eps) + b * Dt["A1"]
            - sum(a * Dt[j] for j, a in weights.items()))
    np.testing.assert_allclose(dz1, want, rtol=1e-11, atol=1e-11)
    np.testing.assert_allclose(c1, b * G1.T @ z1, rtol=1e-13, atol=1e-13)
    # and z1 is Eq. (2)
    want_z1 = sum(a * (x1 - state[j]["x"][:M]) for j, a in weights.items()) \
        + h * (x1 - yr)
    np.testing.assert_allclose(z1, want_z1, rtol=1e-14, atol=1e-14)


# -- the paper's law, Eqs. (11), (16), (26) -----------------------------------

@pytest.mark.parametrize("h", [0.0, 1.0])
@pytest.mark.parametrize("key", [(2, 3, True), (3, 2, True),
                                 (2, 3, True, True), (3, 2, True, True)])
def test_paper_law_is_eqs_11_16_26_as_printed(key, h):
    model, num = MODELS[key]
    n, s = model.n, model.s
    cm = model.compile()
    rng = np.random.default_rng(7 + n + int(h))
    C = [spd(rng) for _ in range(n)]
    x = rng.normal(size=n * M)
    xs = [x[:q * M] for q in range(1, n + 1)]
    z1, yr = rng.normal(size=M), rng.normal(size=M)
    Dhat = [rng.normal(size=M) for _ in range(n)]
    abar = [rng.normal(size=M) for _ in range(n - 1)]
    dabar = [rng.normal(size=M) for _ in range(n - 1)]
    law1 = paper_first_law(cm, C[0], h, "law1")
    y = out(law1, np.concatenate([x[:M], Dhat[0], z1]
                                 + ([yr] if h > 0 else [])))
    alpha1, c1 = y[:M], y[M:]
    varpi = h * yr
    G = [num.G(q, xs[q - 1]) for q in range(1, n + 1)]
    F = [num.F(q, xs[q - 1]) for q in range(1, n + 1)]
    # Eq. (11)
    want1 = -np.linalg.inv(G[0]) @ (C[0] @ (z1 + varpi) + F[0] + Dhat[0])
    np.testing.assert_allclose(alpha1, want1, rtol=1e-12, atol=1e-12)
    cprev = c1
    for q in range(2, n + 1):
        lawq = backstepping_law(cm, q, C[q - 1], f"law{q}")
        y = out(lawq, np.concatenate([xs[q - 1], abar[q - 2], dabar[q - 2],
                                      Dhat[q - 1], cprev]))
        zq = x[(q - 1) * M:q * M] - abar[q - 2]
        # w^{q-1}: z^1 + varpi after level 1 (Eq. 16), z^{q-1} after that
        w = z1 + varpi if q == 2 else x[(q - 2) * M:(q - 1) * M] - abar[q - 3]
        bracket = (C[q - 1] @ zq + G[q - 2].T @ w + F[q - 1] - dabar[q - 2]
                   + Dhat[q - 1])
        if q < n:
            want = -np.linalg.inv(G[q - 1]) @ bracket      # Eq. (16)/(21)
        else:                                              # Eq. (26), fixed
            Gn = G[n - 1]
            want = -Gn.T @ np.linalg.inv(Gn @ Gn.T) @ bracket
        k = s if q == n else M
        np.testing.assert_allclose(y[:k], want, rtol=1e-11, atol=1e-11)
        np.testing.assert_allclose(y[k:k + M], zq, rtol=1e-14, atol=1e-14)
        if q < n:
            cprev = y[k + M:]
            np.testing.assert_allclose(cprev, G[q - 1].T @ zq, rtol=1e-13,
                                       atol=1e-13)


@pytest.mark.parametrize("key", [(2, 3, True), (2, 3, True, True)],
                         ids=["G(x)", "constant G"])
def test_final_law_with_more_inputs_than_outputs(key):
    """s = 3 > m = 2: G^n u equals the bracket, and u is the minimum-norm
    solution (in the row space of G^n)."""
    model, num = MODELS[key]
    cm = model.compile()
    rng = np.random.default_rng(2)
    C2 = spd(rng)
    law = backstepping_law(cm, 2, C2, "law2")
    for _ in range(5):
        x = rng.normal(size=2 * M)
        abar, dabar, Dhat, c1 = rng.normal(size=(4, M))
        y = out(law, np.concatenate([x, abar, dabar, Dhat, c1]))
        u = y[:3]
        G2 = num.G(2, x)
        assert G2.shape == (2, 3)
        bracket = -C2 @ (x[M:] - abar) - c1 - num.F(2, x) - Dhat + dabar
        np.testing.assert_allclose(G2 @ u, bracket, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(u, np.linalg.pinv(G2) @ bracket,
                                   rtol=1e-10, atol=1e-12)


# -- sources ------------------------------------------------------------------

def test_leader_derivatives_match_finite_differences():
    comps = [SumOfSinusoids([Sinusoid(1.0, 0.5), Sinusoid(0.3, 2.0, 0.4)],
                            offset=0.2),
             SumOfSinusoids([Sinusoid.cos(1.0, 0.5)])]
    lead = leader_block(comps, "leader")
    assert lead.output_labels == (vec("yr", 2) + vec("dyr", 2)
                                  + vec("ddyr", 2))
    for t in (0.0, 0.7, 5.3, 13.1):
        hstep = np.finfo(float).eps ** (1 / 3) * max(1.0, abs(t))
        y = lambda tt: out(lead, [], t=tt)      # noqa: E731
        y0, yp, ym = y(t), y(t + hstep), y(t - hstep)
        np.testing.assert_allclose(y0[0], np.sin(0.5 * t) + 0.3 * np.sin(
            2 * t + 0.4) + 0.2, rtol=1e-14, atol=1e-14)
        np.testing.assert_allclose(y0[1], np.cos(0.5 * t), atol=1e-14)
        fd = (yp - ym) / (2 * hstep)
        np.testing.assert_allclose(y0[2:4], fd[0:2], atol=1e-8)
        np.testing.assert_allclose(y0[4:6], fd[2:4], atol=1e-8)


def test_disturbance_block_outputs_the_sums_of_sinusoids():
    levels = [[SumOfSinusoids([Sinusoid(0.3, 0.5, np.pi / 2)]),
               SumOfSinusoids([], offset=-0.4)],
              [SumOfSinusoids([Sinusoid(0.8, 0.5), Sinusoid(0.1, 3.0)]),
               SumOfSinusoids()]]
    blk = disturbance_block(levels, "disturbance")
    for t in (0.0, 2.2, 9.0):
        np.testing.assert_allclose(
            out(blk, [], t=t),
            [0.3 * np.cos(0.5 * t), -0.4,
             0.8 * np.sin(0.5 * t) + 0.1 * np.sin(3 * t), 0.0],
            rtol=1e-14, atol=1e-15)
