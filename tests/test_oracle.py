"""The interconnect against an independent, fused numpy implementation.

`FusedPaperLoop` is written from docs/theory.md and Table 1 of
the paper alone (it uses no masndo code, and not paper.toml): it
hand-writes F, G, the disturbances, the NDOs, the DSC filter and both
protocols' laws as one right-hand side over the stacked state
``(x1, x2, eta1, eta2, abar1)`` of the four agents.

Three comparisons:

1. the same equations: state derivative and outputs at random points,
   to rounding;
2. accuracy, with scipy's scaled error
   ``e = |y - y_ref| / (atol + rtol |y_ref|)``, RMS over all closed-loop
   outputs, at every output time, against the fused loop at rtol 1e-11/1e-12
   (DOP853): a tighter interconnect run (rtol 1e-9) over the transient has
   ``e < 5`` on the scenario's tolerance scale (rtol 1e-6, atol 1e-8);
3. the session's 20 s runs at rtol 1e-6 do not reach e < 5 against the
   tight oracle (measured ~1e3 on outputs, ~130 on states): RK45's global
   error is several times its local tolerance where states cross zero
   (atol 1e-8 is then the scale), and u, alpha^1 amplify state errors by
   up to C^1/tau = 5000.  The fused loop under the same solver has the same
   error, so the test bounds the interconnect's error by twice the fused
   loop's (in the corrected run the two trajectories agree to e ~ 3e-5).
"""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import masndo

# -- the paper's scenario, from docs/theory.md and Table 1 (not paper.toml) --

N, M = 4, 2
A_ADJ = np.array([[0, 1, 0, 0], [1, 0, 1, 0], [0, 1, 0, 1], [0, 0, 1, 0]],
                 dtype=float)
H_PIN = np.array([0.0, 1.0, 0.0, 0.0])
C1, C2, TAU = 100.0, 10.0, 0.02
# P_i^1 = l1_i x^1 + p1_i, P_i^2 = l2_i x^2
L1 = np.array([0.8, 1.0, 1.0, 1.0])
P1 = np.array([[0.3, 0.1], [0, 0], [0, 0], [0.3, 0.0]])
L2 = np.array([0.8, 1.0, 1.0, 1.0])
X0 = np.array([[0.4, 0.0, 0.3, 0.0], [0.3, 0.2, 0.0, 0.0],
               [0.3, 0.2, 0.5, 0.0], [0.3, 0.2, 0.2, 0.0]])


def disturbances(t):
    """Table 1: D^1 and D^2 of each agent, shape (N, M) each."""
    s, c = np.sin, np.cos
    D1 = np.array([[0.3 * c(0.5 * t), 0.1 * c(0.3 * t)],
                   [0.7 * s(0.1 * t), 0.5 * s(0.1 * t)],
                   [0.2 * s(0.2 * t), 0.5 * s(0.1 * t)],
                   [0.6 * c(0.3 * t), 0.2 * c(0.2 * t)]])
    D2 = np.array([[0.8 * s(0.5 * t), 0.1 * c(0.2 * t)],
                   [0.6 * s(0.5 * t), 0.5 * c(0.2 * t)],
                   [0.5 * s(0.2 * t), 0.3 * c(0.2 * t)],
                   [0.6 * s(0.7 * t), 0.3 * c(0.3 * t)]])
    return D1, D2


def leader(t):
    return (np.array([np.sin(0.5 * t), np.cos(0.5 * t)]),
            np.array([0.5 * np.cos(0.5 * t), -0.5 * np.sin(0.5 * t)]))


def F1(x1):
    """Rows are agents: F^1 = [x1 sin x1, x2] (components)."""
    return np.column_stack([x1[:, 0] * np.sin(x1[:, 0]), x1[:, 1]])


def F2(x1, x2):
    return np.column_stack([
        0.1 * x1[:, 0] * x2[:, 0] / (x1[:, 0] ** 2 + 1),
        x2[:, 1] * np.cos(x1[:, 0]) * np.sin(x2[:, 0])])


class FusedPaperLoop:
    """The whole closed loop as one numpy right-hand side (G^1 = G^2 = I)."""

    def __init__(self, protocol, use_ndo):
        self.protocol, self.use_ndo = protocol, use_ndo
        self.b = A_ADJ.sum(axis=1) + H_PIN

    def unpack(self, X):
        S = X.reshape(N, 5, M)
        return S[:, 0], S[:, 1], S[:, 2], S[:, 3], S[:, 4]

    def signals(self, t, X):
        x1, x2, eta1, eta2, abar = self.unpack(X)
        yr, dyr = leader(t)
        D1, D2 = disturbances(t)
        Pv1 = L1[:, None] * x1 + P1
        Pv2 = L2[:, None] * x2
        if self.use_ndo:
            Dh1, Dh2 = eta1 + Pv1, eta2 + Pv2
        else:
            Dh1, Dh2 = np.zeros_like(x1), np.zeros_like(x2)
        f1, f2 = F1(x1), F2(x1, x2)
        # Eq. (2): z1_i = sum_j a_ij (x1_i - x1_j) + h_i (x1_i - yr)
        z1 = (A_ADJ.sum(1)[:, None] * x1 - A_ADJ @ x1
              + H_PIN[:, None] * (x1 - yr))
        if self.protocol == "corrected":
            v = f1 + x2 + Dh1
            alpha1 = -f1 - Dh1 + (A_ADJ @ v + H_PIN[:, None] * dyr
                                  - C1 * z1) / self.b[:, None]
            c1 = self.b[:, None] * z1
        else:
            w = z1 + H_PIN[:, None] * yr            # z^1 + varpi
            alpha1 = -(C1 * w + f1 + Dh1)           # Eq. (11)
            c1 = w                                  # (G^1)^T (z^1 + varpi)
        dabar = (alpha1 - abar) / TAU               # Eq. (5)
        z2 = x2 - abar
        u = -C2 * z2 - c1 - f2 - Dh2 + dabar        # Eq. (16)/(26), G^2 = I
        return dict(x1=x1, x2=x2, eta1=eta1, eta2=eta2, abar=abar, yr=yr,
                    D1=D1, D2=D2, Dhat1=Dh1, Dhat2=Dh2, f1=f1, f2=f2,
                    Pv1=Pv1, Pv2=Pv2, z1=z1, z2=z2, alpha1=alpha1,
                    dabar=dabar, u=u)

    def rhs(self, t, X):
        s = self.signals(t, X)
        dx1 = s["f1"] + s["x2"] + s["D1"]
        dx2 = s["f2"] + s["u"] + s["D2"]
        if self.use_ndo:
            deta1 = -L1[:, None] * (s["eta1"] + s["Pv1"] + s["f1"] + s["x2"])
            deta2 = -L2[:, None] * (s["eta2"] + s["Pv2"] + s["f2"] + s["u"])
        else:
            deta1 = deta2 = np.zeros((N, M))
        return np.stack([dx1, dx2, deta1, deta2, s["dabar"]],
                        axis=1).reshape(-1)

    def initial_state(self):
        X = np.zeros((N, 5, M))
        X[:, 0], X[:, 1] = X0[:, :2], X0[:, 2:]
        X[:, 2] = -(L1[:, None] * X[:, 0] + P1)     # Dhat^1(0) = 0
        X[:, 3] = -(L2[:, None] * X[:, 1])          # Dhat^2(0) = 0
        X = X.reshape(-1)
        # abar(0) = alpha(0): alpha^1 does not depend on abar
        X.reshape(N, 5, M)[:, 4] = self.signals(0.0, X)["alpha1"]
        return X

    def outputs(self, t, X):
        """The closed-loop outputs, by python-control label."""
        s = self.signals(t, X)
        out = {}
        for i in range(N):
            a = f"A{i + 1}"
            for base, val in (("y", s["x1"]), ("x1", s["x1"]),
                              ("x2", s["x2"]), ("u", s["u"]),
                              ("Dhat1", s["Dhat1"]), ("Dhat2", s["Dhat2"]),
                              ("D1", s["D1"]), ("D2", s["D2"]),
                              ("z1", s["z1"]), ("e", s["x1"] - s["yr"]),
                              ("alpha1", s["alpha1"]), ("z2", s["z2"])):
                for l in range(M):
                    out[f"{a}_{base}[{l}]"] = val[i, l]
        for l in range(M):
            out[f"yr[{l}]"] = s["yr"][l]
        return out

    def solve(self, times, method="DOP853", rtol=1e-12, atol=1e-14):
        sol = solve_ivp(self.rhs, (times[0], times[-1]),
                        self.initial_state(), method=method,
                        t_eval=times, rtol=rtol, atol=atol)
        assert sol.success, sol.message
        return sol


def state_labels():
    """The interconnect's label of each entry of the fused state."""
    blocks = {"x1": "plant_x1", "x2": "plant_x2", "eta1": "ndo1_eta1",
              "eta2": "ndo2_eta2", "abar": "filter1_abar1"}
    return [f"A{i + 1}_{blocks[b]}[{l}]" for i in range(N)
            for b in ("x1", "x2", "eta1", "eta2", "abar") for l in range(M)]


def to_fused(sysm, X):
    """A closed-loop state of the interconnect as a fused state (the eta
    entries stay 0 when the loop has no observer states)."""
    idx = {lab: k for k, lab in enumerate(sysm.state_labels)}
    return np.array([X[idx[lab]] if lab in idx else 0.0
                     for lab in state_labels()])


def reference_outputs(oracle, labels, times, states):
    out = np.empty((len(labels), len(times)))
    for k, t in enumerate(times):
        o = oracle.outputs(t, states[:, k])
        out[:, k] = [o[lab] for lab in labels]
    return out


def scaled_error(y, ref, rtol, atol):
    """RMS over outputs of |y - y_ref| / (atol + rtol |y_ref|), per time."""
    e = np.abs(np.asarray(y) - ref) / (atol + rtol * np.abs(ref))
    return np.sqrt(np.mean(e ** 2, axis=0))


CONFIGS = [("corrected", True), ("corrected", False), ("paper", True),
           ("paper", False)]


@pytest.mark.parametrize("protocol, use_ndo", CONFIGS)
def test_same_equations_at_random_points(paper_scenario, protocol, use_ndo):
    """The interconnect's state derivative and outputs are the fused
    loop's, at random states and times (to rounding)."""
    cl = paper_scenario.with_options(protocol=protocol, use_ndo=use_ndo) \
        .network.closed_loop()
    sysm, oracle = cl.system, FusedPaperLoop(protocol, use_ndo)
    labels = state_labels()
    keep = [labels.index(lab) for lab in sysm.state_labels]
    rng = np.random.default_rng(1)
    for _ in range(5):
        t = rng.uniform(0, 20)
        X = rng.normal(scale=2.0, size=sysm.nstates)
        Xf = to_fused(sysm, X)
        U = np.zeros(sysm.ninputs)
        want_dx = oracle.rhs(t, Xf)[keep]
        np.testing.assert_allclose(sysm.dynamics(t, X, U), want_dx,
                                   rtol=1e-12, atol=1e-12 * abs(want_dx).max())
        out = oracle.outputs(t, Xf)
        want_y = np.array([out[lab] for lab in sysm.output_labels])
        np.testing.assert_allclose(sysm.output(t, X, U), want_y,
                                   rtol=1e-12, atol=1e-12 * abs(want_y).max())


@pytest.mark.parametrize("protocol", ["corrected", "paper"])
def test_initial_state_is_the_oracles(paper_scenario, protocol):
    """Both start from the same consistent state (Dhat(0) = 0,
    abar(0) = alpha(0))."""
    cl = paper_scenario.with_options(protocol=protocol).network.closed_loop()
    oracle = FusedPaperLoop(protocol, True)
    np.testing.assert_allclose(to_fused(cl.system, cl.initial_state()),
                               oracle.initial_state(), rtol=1e-14,
                               atol=1e-14)


@pytest.mark.slow
@pytest.mark.parametrize("fixture, protocol, use_ndo", [
    ("run_corrected_ndo", "corrected", True),
    ("run_corrected_no_ndo", "corrected", False),
    ("run_paper_ndo", "paper", True),
])
def test_20s_run_is_as_accurate_as_the_fused_loop_under_the_same_solver(
        request, fixture, protocol, use_ndo):
    """The session's 20 s runs (rtol 1e-6, atol 1e-8) against the tight
    oracle (DOP853, rtol 1e-11): their scaled error is no more than twice
    that of the fused loop integrated by the same method at the same
    tolerances (a different ODE would be off by orders of magnitude).
    Where rounding makes the two step sequences part (paper protocol, no
    NDO) the trajectories differ by the solver's global error, so the
    bound is on accuracy, not on identity."""
    result = request.getfixturevalue(fixture)
    st = result.settings
    oracle = FusedPaperLoop(protocol, use_ndo)
    tight = oracle.solve(result.time, rtol=1e-11, atol=1e-13)
    same = oracle.solve(result.time, method=st["method"], rtol=st["rtol"],
                        atol=st["atol"])
    ref = reference_outputs(oracle, result.labels, tight.t, tight.y)
    fused = reference_outputs(oracle, result.labels, same.t, same.y)
    e_ic = scaled_error(result.response.outputs, ref, st["rtol"], st["atol"])
    e_fu = scaled_error(fused, ref, st["rtol"], st["atol"])
    e_dual = scaled_error(result.response.outputs, fused, st["rtol"],
                          st["atol"])
    print(f"\n{protocol}, ndo={use_ndo}: scaled error vs tight oracle: "
          f"interconnect {e_ic.max():.3g}, fused under {st['method']} "
          f"{e_fu.max():.3g}; interconnect vs fused {e_dual.max():.3g}")
    assert e_ic.max() <= 2 * e_fu.max(), (
        f"the interconnect's scaled error {e_ic.max():.3g} (at t = "
        f"{result.time[np.argmax(e_ic)]:.3f} s) exceeds twice the fused "
        f"loop's {e_fu.max():.3g} under the same solver")


@pytest.mark.slow
@pytest.mark.parametrize("protocol", ["corrected", "paper"])
def test_tight_run_matches_the_tight_oracle(paper_scenario, protocol):
    """Accuracy against the reference solution: an interconnect run at
    rtol 1e-9 (atol 1e-11) over the transient (1.5 s) is within e < 5 of
    the fused loop at rtol 1e-12, scaled by the scenario's tolerances
    (rtol 1e-6, atol 1e-8), every output at every output time.

    A 20 s run at rtol 1e-6 itself does not reach e < 5 against the tight
    oracle (RK45's global error is a few times its local tolerance on the
    states, and u, alpha^1, z^2 amplify state errors by up to C^1/tau), so
    the tolerance scale is the scenario's, the run is tighter."""
    sc = paper_scenario.with_options(protocol=protocol)
    rtol, atol = sc.simulation["rtol"], sc.simulation["atol"]
    result = masndo.simulate(sc.network, horizon=1.5, dt=0.01, rtol=1e-9,
                             atol=1e-11, t_after=1.0)
    oracle = FusedPaperLoop(protocol, True)
    sol = oracle.solve(result.time, rtol=1e-12, atol=1e-14)
    ref = reference_outputs(oracle, result.labels, sol.t, sol.y)
    e = scaled_error(result.response.outputs, ref, rtol, atol)
    print(f"\n{protocol}: tight run vs tight oracle, max scaled error "
          f"{e.max():.3g} (rtol {rtol}, atol {atol})")
    assert e.max() < 5, (
        f"scaled error {e.max():.3g} at t = "
        f"{result.time[np.argmax(e)]:.3f} s")
