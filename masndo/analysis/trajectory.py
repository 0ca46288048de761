"""Analyses built on the linearisation along a trajectory.

- `frozen_eigenvalues`: eigenvalues of A(t_k) along a run (frozen time).
- `disturbance_attenuation`: the frequency response from one agent's
  disturbance inputs to every agent's tracking error at a frozen operating
  point, with and without the NDO (python-control's
  `singular_values_response`), and the attenuation the NDO buys.
- `common_period`, `floquet`: the loop forced by sums of sinusoids is
  periodic with the least common period of its leader and disturbances;
  the monodromy matrix over one period along the settled trajectory and
  its Floquet multipliers say whether that periodic orbit is locally
  exponentially stable.  `perturbation_decay` measures the decay of a
  small perturbation of the nonlinear loop, to compare with them.

`floquet` and `perturbation_decay` refuse a loop with event sources that
switch (`masndo.events.switches`: a model with ``sign``/``Piecewise``
terms, an FMU with events), before any work; `masndo.simulate` and, at
times between events, `linearize_along` handle such loops.
"""

import math
from dataclasses import dataclass, field
from fractions import Fraction

import numpy as np
import control as ct
from scipy.integrate import solve_ivp

from masndo.blocks.signals import closed_loop_label, vec
from masndo.analysis.linearize import linearize_along
from masndo.errors import SettingsError, SimulationError, UnknownNameError
from masndo.fast.threads import blas_threads

__all__ = ["frozen_eigenvalues", "disturbance_attenuation",
           "DisturbanceAttenuation", "common_period", "floquet",
           "FloquetResult", "qr_exponents", "perturbation_decay"]


@blas_threads(1)        # small dense matrices: one BLAS thread
def frozen_eigenvalues(lin):
    """``(times, eigenvalues)`` of a `Linearization`: the eigenvalues of
    each A(t_k), shape (K, n), sorted by decreasing real part."""
    return lin.times, lin.eigenvalues()


# -- frequency response ------------------------------------------------------

@dataclass
class DisturbanceAttenuation:
    """The disturbance-to-tracking-error response with and without NDO.

    Attributes
    ----------
    omega : array
        Frequencies (rad/s).
    sigma_ndo, sigma_no_ndo : array (len(omega),)
        Largest singular value of the transfer matrix from the agent's
        disturbance inputs to all agents' tracking errors.
    attenuation : array
        ``sigma_no_ndo / sigma_ndo``: how much the NDO reduces the gain.
    systems : dict
        ``{"ndo": StateSpace, "no_ndo": StateSpace}``, the frozen
        input-output models (named inputs and outputs).
    agent, time, inputs, outputs
    """

    omega: np.ndarray
    sigma_ndo: np.ndarray
    sigma_no_ndo: np.ndarray
    attenuation: np.ndarray
    systems: dict = field(repr=False)
    agent: str = ""
    time: float = 0.0
    inputs: list = field(default_factory=list)
    outputs: list = field(default_factory=list)


def disturbance_attenuation(scenario, agent, time, omega=None, levels=None,
                            horizon=None, progress=False):
    """The frequency response from `agent`'s disturbances to the tracking
    errors of every agent, at the operating point of time `time`, with and
    without the NDO.

    Each configuration is simulated (the scenario's settings, up to
    `time`), linearised there, and reduced to the inputs ``<agent>.d<q>[l]``
    and outputs ``<i>.e[l]``.

    Parameters
    ----------
    scenario : Scenario
    agent : str
    time : float
        The frozen time t_k (s).
    omega : array, optional
        Frequencies (rad/s); default ``logspace(-2, 3, 200)``.
    levels : sequence of int, optional
        The disturbance levels q whose inputs are used (default: all).
    """
    from masndo.loop.simulate import simulate
    net = scenario.network
    if agent not in net.names:
        raise UnknownNameError(f"no agent {agent!r}; the agents are "
                               f"{net.names}")
    n = net.agents[net.names.index(agent)].model.n
    levels = list(range(1, n + 1)) if levels is None else list(levels)
    bad = [q for q in levels if not 1 <= q <= n]
    if bad:
        raise SettingsError(f"`levels` {bad}: agent {agent} has levels "
                            f"1..{n}")
    omega = np.logspace(-2, 3, 200) if omega is None else np.asarray(omega)
    sim = dict(scenario.simulation)
    sim["horizon"] = horizon or max(time, sim["dt"])
    inputs = [closed_loop_label(agent, v) for q in levels
              for v in vec(f"d{q}", net.m)]
    outputs = [closed_loop_label(a, v) for a in net.names
               for v in vec("e", net.m)]
    systems, sigma = {}, {}
    for key, use_ndo in (("ndo", True), ("no_ndo", False)):
        sc = scenario.with_options(use_ndo=use_ndo)
        with sc.network.closed_loop() as loop:
            res = simulate(loop, progress=progress, **sim)
            lin = linearize_along(loop, res, timepts=[time])
        full = lin[0]
        iu = [full.input_labels.index(s) for s in inputs]
        iy = [full.output_labels.index(s) for s in outputs]
        sub = ct.ss(full.A, full.B[:, iu], full.C[iy, :], full.D[np.ix_(iy, iu)],
                    inputs=inputs, outputs=outputs,
                    states=full.state_labels, name=f"{agent}_d_to_e_{key}")
        systems[key] = sub
        sv = ct.singular_values_response(sub, omega)
        sigma[key] = np.asarray(sv.magnitude)[0].reshape(-1, len(omega))[0]
    return DisturbanceAttenuation(
        omega=omega, sigma_ndo=sigma["ndo"], sigma_no_ndo=sigma["no_ndo"],
        attenuation=sigma["no_ndo"] / sigma["ndo"], systems=systems,
        agent=agent, time=float(time), inputs=inputs, outputs=outputs)


# -- periodic orbit ------------------------------------------------------------

def common_period(network, max_denominator=1000):
    """The least common period (s) of the leader's and every agent's
    disturbance sinusoids: ``2 pi / gcd(frequencies)``, the frequencies
    taken as fractions (``Fraction.limit_denominator``); None if no
    signal oscillates."""
    freqs = []
    signals = list(network.leader)
    for ag in network.agents:
        for level in ag.disturbance or []:
            signals += list(level)
    for sig in signals:
        freqs += [abs(t.frequency) for t in sig.terms
                  if t.frequency != 0 and t.amplitude != 0]
    if not freqs:
        return None
    fr = [Fraction(f).limit_denominator(max_denominator) for f in freqs]
    num = 0
    den = 1
    for f in fr:
        den = den * f.denominator // math.gcd(den, f.denominator)
    for f in fr:
        num = math.gcd(num, f.numerator * (den // f.denominator))
    g = num / den                                  # gcd of the frequencies
    T = 2.0 * np.pi / g
    off = [f for f in freqs if abs(f * T / (2 * np.pi) -
                                   round(f * T / (2 * np.pi))) > 1e-9]
    if off:
        raise SettingsError(f"the forcing frequencies {sorted(set(freqs))} "
                         f"rad/s share no common period (e.g. {off[0]} is "
                         f"not a rational multiple of the others within "
                         f"denominator {max_denominator}); the loop is not "
                         f"periodic, so it has no Floquet multipliers")
    return T


@dataclass
class FloquetResult:
    """The monodromy matrix of the periodic orbit and its multipliers.

    Attributes
    ----------
    period : float
    t0 : float
        Start of the period on the trajectory.
    monodromy : array (n, n)
        The product of the segments' transition matrices.
    multipliers : array (n,)
        Eigenvalues of `monodromy`, by decreasing modulus.  Moduli far
        below the largest one are at the level of rounding: use
        `exponents` for the spectrum.
    exponents : array (n,)
        Floquet (Lyapunov) exponents ``log|mu_i| / period`` (1/s), by the
        QR method iterated over repeated periods, decreasing.
    max_modulus : float
        ``exp(period * exponents[0])``, the largest multiplier's modulus.
    exponent : float
        ``exponents[0]``: the slowest rate of decay (1/s).
    stable : bool
        All multipliers inside the unit circle (``exponent < 0``).
    """

    period: float
    t0: float
    monodromy: np.ndarray = field(repr=False)
    multipliers: np.ndarray = field(repr=False)
    exponents: np.ndarray = field(repr=False)
    max_modulus: float = 0.0
    exponent: float = 0.0
    stable: bool = False


@blas_threads(1)        # small dense matrices: one BLAS thread
def floquet(loop, result, period, t0, step=0.05, segment=1.0, rtol=1e-9,
            atol=1e-12, periods=20):
    """The monodromy matrix over ``[t0, t0 + period]`` along `result`.

    The closed loop is linearised at ``t0, t0 + step, ...`` (exact
    Jacobians: the blocks' for a `ClosedLoop`, the generated ones of a
    `masndo.fast.fused.FusedLoop`, the same matrices to 1e-10), and
    ``Phi' = A(t) Phi`` is integrated from the identity over each
    `segment` seconds, A linear in t between the linearisation times
    (`Linearization.matrices_at`).  The monodromy matrix is the product of the
    segments' transition matrices.  The exponents come from the QR method
    iterated over `periods` repetitions of the period (``Phi_j Q_{j-1} =
    Q_j R_j``; the average of log|diag R| per period over the second half
    converges to log|mu_i|), which keeps decays of 1e-20 and more over a
    period resolved where the eigenvalues of the product lose them.

    Parameters
    ----------
    loop : ClosedLoop or FusedLoop
    result : SimulationResult
        A run of `loop` (or of the same network on the other path)
        covering ``[t0, t0 + period]``, settled by t0.
    period : float
        The orbit's period (`common_period`).
    t0 : float
    step : float
        Spacing of the linearisation times (s).
    segment : float
        Length of the integration segments (s).
    periods : int
        Repetitions of the period in the QR iteration.

    Raises
    ------
    masndo.errors.SettingsError
        If the loop has event sources that switch (`_refuse_switching`).
    """
    _refuse_switching(
        "floquet", loop,
        "the monodromy matrix is built from the linearisation between the "
        "switchings and has no jump (saltation) terms at them, so its "
        "multipliers would not be those of the orbit")
    if hasattr(loop, "system") and ct.isdtime(loop.system, strict=True):
        raise SettingsError("floquet integrates a continuous-time loop; "
                            "this loop is sampled: use "
                            "network.closed_loop()")
    if result.time[-1] < t0 + period - 1e-9:
        raise SettingsError(f"the run ends at t = {result.time[-1]:g} s, "
                            f"before t0 + period = {t0 + period:g} s; "
                            f"simulate longer")
    K = int(math.ceil(period / step))
    times = np.linspace(t0, t0 + period, K + 1)
    lin = linearize_along(loop, result, timepts=times)
    n = lin.A.shape[1]

    def rhs(t, phi):            # A linear in t between the t_k
        A, = lin.matrices_at(t, "A")
        return (A @ phi.reshape(n, n)).reshape(-1)

    J = max(1, int(math.ceil(period / segment)))
    edges = np.linspace(t0, t0 + period, J + 1)
    M, segments = np.eye(n), []
    for a, b in zip(edges[:-1], edges[1:]):
        sol = solve_ivp(rhs, (a, b), np.eye(n).reshape(-1), method="DOP853",
                        rtol=rtol, atol=atol)
        if not sol.success:
            raise SimulationError(f"monodromy integration failed on "
                                  f"[{a:g}, {b:g}]: {sol.message}", time=a)
        Phi = sol.y[:, -1].reshape(n, n)
        segments.append(Phi)
        M = Phi @ M
    exponents = qr_exponents(segments, period, periods)
    mu = np.linalg.eigvals(M)
    mu = mu[np.argsort(-np.abs(mu))]
    top = float(exponents[0])
    return FloquetResult(period=float(period), t0=float(t0), monodromy=M,
                         multipliers=mu, exponents=exponents,
                         max_modulus=math.exp(period * top), exponent=top,
                         stable=bool(top < 0.0))


@blas_threads(1)        # small dense matrices: one BLAS thread
def qr_exponents(segments, period, periods=20):
    """Floquet exponents ``log|mu_i| / period`` (decreasing) of the
    periodic linear system whose transition matrices over the consecutive
    segments of one period are `segments`, by the QR method iterated over
    `periods` periods: ``Phi_j Q_{j-1} = Q_j R_j``, and the mean of
    ``log|diag R|`` per period over the second half of the iteration."""
    n = segments[0].shape[0]
    Q, logs = np.eye(n), np.zeros(n)
    keep = periods - periods // 2
    with np.errstate(divide="ignore"):
        for p in range(periods):
            last = np.zeros(n)
            for Phi in segments:
                Q, R = np.linalg.qr(Phi @ Q)
                last += np.log(np.abs(np.diag(R)))
            if p >= periods // 2:       # after the iteration's transient
                logs += last
    return np.sort(logs / (keep * period))[::-1]


def perturbation_decay(loop, result, t0, t1, size=1e-4, seed=0, rtol=1e-9,
                       atol=1e-12, method="DOP853"):
    """The decay rate (1/s) of a small perturbation of the nonlinear loop:
    the state at t0 is perturbed by a random vector of norm `size`, both
    runs go on to t1, and the rate is the least-squares slope of
    ``log |dx(t)|`` over the second half of ``[t0, t1]``.

    `loop` is a `ClosedLoop` (its runs through the interconnect) or a
    `masndo.fast.fused.FusedLoop` (its runs: `method` on the compiled
    right-hand side, from the state of `result` found by its labels; the
    perturbation is drawn in the order of `result`'s states either way).

    Raises
    ------
    masndo.errors.SettingsError
        If the loop has event sources that switch (`_refuse_switching`),
        or is a switching `FusedLoop`.
    """
    if _is_fused(loop):
        return _fused_decay(loop, result, t0, t1, size, seed, rtol, atol,
                            method)
    _refuse_switching(
        "perturbation_decay", loop,
        "its runs evaluate the loop through a time-shifted copy that hides "
        "the event sources from the event-aware driver, so their "
        "switchings would be integrated over as if the loop were smooth")
    t = np.asarray(result.time)
    k0 = int(np.argmin(np.abs(t - t0)))
    X0 = np.asarray(result.response.states[:, k0])
    rng = np.random.default_rng(seed)
    dx = rng.normal(size=X0.size)
    dx *= size / np.linalg.norm(dx)
    dt = t[1] - t[0]
    span = t1 - t[k0]
    kw = dict(horizon=span, dt=dt, rtol=rtol, atol=atol, method=method,
              t_after=0.0)
    base = _shifted(loop, X0, t[k0], kw)
    pert = _shifted(loop, X0 + dx, t[k0], kw)
    d = np.linalg.norm(pert - base, axis=0)
    times = np.linspace(0.0, span, d.size)
    half = times >= span / 2
    slope = np.polyfit(times[half], np.log(d[half]), 1)[0]
    return float(slope), times + t[k0], d


def _is_fused(loop):
    from masndo.fast.fused import FusedLoop
    return isinstance(loop, FusedLoop)


def _fused_decay(fused, result, t0, t1, size, seed, rtol, atol, method):
    """`perturbation_decay` on a `FusedLoop`: both runs by `method` on its
    right-hand side, from t_k0 (the rhs takes t: no shift needed)."""
    from masndo.analysis.linearize import _same_params
    from masndo.fast.fused import FusedLoop
    from masndo.loop.simulate import output_times
    params = getattr(result, "params", None) or {}
    if not _same_params(params, fused._params):    # the run's, as
        fused = FusedLoop(fused.network, fused.backend, params)  # linearize
    if fused.schedule is not None:
        raise SettingsError(
            "perturbation_decay: a switching FusedLoop's runs would step "
            "across its switches; give its ClosedLoop (network."
            "closed_loop()), whose runs cut at them")
    t = np.asarray(result.time)
    k0 = int(np.argmin(np.abs(t - t0)))
    labels = list(result.response.state_labels)
    X0 = np.asarray(result.response.states[:, k0])
    rng = np.random.default_rng(seed)
    dx = rng.normal(size=X0.size)
    dx *= size / np.linalg.norm(dx)
    where = {lab: k for k, lab in enumerate(labels)}
    order = [where[lab] for lab in fused.state_labels]
    span = t1 - t[k0]
    times = output_times(span, t[1] - t[0])
    runs = []
    for x in (X0, X0 + dx):
        sol = solve_ivp(fused.rhs, (t[k0], t[k0] + times[-1]), x[order],
                        method=method, t_eval=t[k0] + times, rtol=rtol,
                        atol=atol)
        if not sol.success:
            raise SimulationError(f"perturbation_decay: the run from t = "
                                  f"{t[k0]:g} s failed: {sol.message}",
                                  time=float(sol.t[-1]))
        runs.append(sol.y)
    d = np.linalg.norm(runs[1] - runs[0], axis=0)
    half = times >= span / 2
    slope = np.polyfit(times[half], np.log(d[half]), 1)[0]
    return float(slope), times + t[k0], d


def _refuse_switching(what, loop, why):
    """Refuse `loop` for analysis `what` if it has event sources that
    switch (`masndo.events.switches`), naming them and their agents, with
    `why` the analysis cannot handle them."""
    from masndo.events import event_sources, switches
    from masndo.loop.simulate import agent_lookup
    if _is_fused(loop):         # the fused path refuses models with events
        return
    system = getattr(loop, "system", loop)
    blocks = [b for _, b in event_sources(system) if switches(b)]
    if not blocks:
        return
    agent_of = agent_lookup(loop)
    names = ", ".join(b.name + (f" (agent {agent_of(b.name)})"
                                if agent_of(b.name) else "")
                      for b in blocks)
    raise SettingsError(
        f"{what}: the loop has event sources whose discrete state switches "
        f"(block(s) {names}); {what} cannot handle them: {why}.  What "
        f"still works on this loop: masndo.simulate (the event-aware "
        f"driver, every event recorded in the result) and, at times "
        f"between events, masndo.analysis.linearize.linearize_along")


def _shifted(loop, X0, t_start, kw):
    """States of `loop` from X0 at time `t_start` (the loop is
    time-varying, so time is shifted through its inputs' clock)."""
    from masndo.loop.simulate import simulate
    shifted = _TimeShift(loop.system, t_start)
    res = simulate(_Wrapped(shifted, loop), X0=X0, **kw)
    return np.asarray(res.response.states)


class _TimeShift(ct.NonlinearIOSystem):
    """`sysm` seen from time `t_start` on (evaluated in one pass)."""

    def __init__(self, sysm, t_start):
        from masndo.loop.onepass import OnePass
        fast = OnePass(sysm)
        self._t0 = float(t_start)
        super().__init__(
            lambda t, x, u, p: fast.update(t + self._t0, x, u),
            lambda t, x, u, p: fast.output(t + self._t0, x, u),
            inputs=list(sysm.input_labels), outputs=list(sysm.output_labels),
            states=list(sysm.state_labels), name=sysm.name)


class _Wrapped:
    """Enough of a `ClosedLoop` for `masndo.simulate`."""

    def __init__(self, system, loop):
        self.system, self.network = system, loop.network
