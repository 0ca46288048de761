"""Dormand-Prince 5(4), compiled: scipy's RK45, step for step.

`dopri5` is the algorithm of `scipy.integrate.RK45` as `solve_ivp` runs
it, compiled with numba so the fused loop's evaluations are not dominated
by the solver's Python overhead: the same tableau, the same initial step
(`select_initial_step`), the same RMS error norm with ``scale = atol + rtol max(|y|, |y_new|)``, the same
step factors (safety 0.9, between 0.2 and 10, no growth right after a
rejection), the same minimum step (10 ulp of t) and the same quartic
dense output at the output times.  `tests/test_compiled.py` checks it
against `solve_ivp` on systems with known solutions and on the loop.

A state beyond `max_state` in magnitude stops the run (status 1) at the
crossing, located on the dense output by bisection (scipy's terminal
event, `masndo.fast.fused.FusedLoop.integrate`).  The watchdog of
`masndo.loop.simulate` (its module docstring) runs on the accepted steps:
the last `window` steps covering less than `min_span` seconds before the
end (status 2), or one step shorter than `ulps` units in the last place
of t (status 3), stops the run; neither changes a run it does not stop.
"""

import numpy as np
import numba as nb

__all__ = ["dopri5", "STATUS", "TABLEAU"]

STATUS = {0: "success", 1: "a state exceeded max_state",
          2: "the mean step of the last steps fell below the budget's",
          3: "a step collapsed to a few units in the last place of t",
          -1: "required step size is less than spacing between numbers"}

_C = np.array([0, 1 / 5, 3 / 10, 4 / 5, 8 / 9, 1])
_A = np.array([[0, 0, 0, 0, 0],
               [1 / 5, 0, 0, 0, 0],
               [3 / 40, 9 / 40, 0, 0, 0],
               [44 / 45, -56 / 15, 32 / 9, 0, 0],
               [19372 / 6561, -25360 / 2187, 64448 / 6561, -212 / 729, 0],
               [9017 / 3168, -355 / 33, 46732 / 5247, 49 / 176,
                -5103 / 18656]])
_B = np.array([35 / 384, 0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84])
_E = np.array([-71 / 57600, 0, 71 / 16695, -71 / 1920, 17253 / 339200,
               -22 / 525, 1 / 40])
_P = np.array([
    [1, -8048581381 / 2820520608, 8663915743 / 2820520608,
     -12715105075 / 11282082432],
    [0, 0, 0, 0],
    [0, 131558114200 / 32700410799, -68118460800 / 10900136933,
     87487479700 / 32700410799],
    [0, -1754552775 / 470086768, 14199869525 / 1410260304,
     -10690763975 / 1880347072],
    [0, 127303824393 / 49829197408, -318862633887 / 49829197408,
     701980252875 / 199316789632],
    [0, -282668133 / 205662961, 2019193451 / 616988883,
     -1453857185 / 822651844],
    [0, 40617522 / 29380423, -110615467 / 29380423, 69997945 / 29380423]])


TABLEAU = {"A": _A, "B": _B, "C": _C, "E": _E, "P": _P}


@nb.njit(cache=True)
def _rms(x):
    acc = 0.0
    for v in x:
        acc += v * v
    return np.sqrt(acc / x.size)


@nb.njit(cache=True)
def _dense(Q, y_old, h, x, out):
    """The quartic interpolant at ``x = (t - t_old)/h``: ``Q = K^T P``."""
    n = y_old.size
    p0 = x
    p1 = p0 * x
    p2 = p1 * x
    p3 = p2 * x
    for i in range(n):
        out[i] = y_old[i] + h * (Q[i, 0] * p0 + Q[i, 1] * p1 +
                                 Q[i, 2] * p2 + Q[i, 3] * p3)


@nb.njit(cache=True)
def _maxabs(y):
    m = 0.0
    for v in y:
        a = abs(v)
        if a > m or a != a:
            m = a if a == a else np.inf
    return m


def dopri5(rhs, args, y0, t_eval, t_end, rtol, atol, max_state, window,
           min_span, ulps):
    """Integrate ``y' = rhs(t, y, out, args)`` from ``t_eval[0]`` (the
    start; 0 if `t_eval` is empty) to `t_end`.

    A template, as the kernels' phases: `masndo.fast.compiled.codegen` compiles
    its text with ``rhs`` bound to a generated right-hand side
    (`codegen.integrator_source`), since numba's cache cannot key a
    function on another passed in as a value.

    `window`, `min_span` and `ulps` are the watchdog's (module
    docstring; ``min_span = 0`` and ``ulps = 0`` turn its rules off).

    Returns ``(status, t_stop, Y, nfev, nsteps, value)``: `Y` (n,
    len(t_eval)) the solution at the output times reached (those past
    ``t_stop`` stay NaN), `status` a key of `STATUS`, `value` the mean
    step of the last `window` steps (status 2) or the step that collapsed
    (status 3), else 0.
    """
    n = y0.size
    T = t_eval.size
    Y = np.full((n, T), np.nan)
    A, B, Cc, E, P = _A, _B, _C, _E, _P
    K = np.empty((7, n))
    y = y0.copy()
    ynew = np.empty(n)
    tmp = np.empty(n)
    Q = np.empty((n, 4))
    t = t_eval[0] if T else 0.0
    nfev = 0
    nsteps = 0
    ke = 0
    ring = np.zeros(max(window, 1))            # ends of the last steps
    while ke < T and t_eval[ke] <= t:          # output times at the start
        Y[:, ke] = y
        ke += 1
    rhs(t, y, K[0], args)
    nfev += 1
    # scipy's select_initial_step, order 4
    for i in range(n):
        tmp[i] = y[i] / (atol + abs(y[i]) * rtol)
    d0 = _rms(tmp)
    for i in range(n):
        tmp[i] = K[0, i] / (atol + abs(y[i]) * rtol)
    d1 = _rms(tmp)
    if d0 < 1e-5 or d1 < 1e-5:
        h0 = 1e-6
    else:
        h0 = 0.01 * d0 / d1
    h0 = min(h0, t_end - t)
    for i in range(n):
        ynew[i] = y[i] + h0 * K[0, i]
    rhs(t + h0, ynew, K[1], args)
    nfev += 1
    for i in range(n):
        tmp[i] = (K[1, i] - K[0, i]) / (atol + abs(y[i]) * rtol)
    d2 = _rms(tmp) / h0
    if d1 <= 1e-15 and d2 <= 1e-15:
        h1 = max(1e-6, h0 * 1e-3)
    else:
        h1 = (0.01 / max(d1, d2)) ** (1 / 5)
    h_abs = min(100 * h0, h1, t_end - t)
    while t < t_end:
        min_step = 10 * abs(np.nextafter(t, np.inf) - t)
        if h_abs < min_step:
            h_abs = min_step
        accepted = False
        rejected = False
        while not accepted:
            if h_abs < min_step:
                return -1, t, Y, nfev, nsteps, 0.0
            t_new = t + h_abs
            if t_new > t_end:
                t_new = t_end
            h = t_new - t
            h_abs = abs(h)
            for s in range(1, 6):
                for i in range(n):
                    acc = 0.0
                    for k in range(s):
                        acc += K[k, i] * A[s, k]
                    tmp[i] = y[i] + acc * h
                rhs(t + Cc[s] * h, tmp, K[s], args)
                nfev += 1
            for i in range(n):
                acc = 0.0
                for k in range(6):
                    acc += K[k, i] * B[k]
                ynew[i] = y[i] + h * acc
            rhs(t + h, ynew, K[6], args)
            nfev += 1
            for i in range(n):
                acc = 0.0
                for k in range(7):
                    acc += K[k, i] * E[k]
                tmp[i] = acc * h / (atol + max(abs(y[i]), abs(ynew[i])) *
                                    rtol)
            err = _rms(tmp)
            if err < 1:
                if err == 0:
                    factor = 10.0
                else:
                    factor = min(10.0, 0.9 * err ** -0.2)
                if rejected:
                    factor = min(1.0, factor)
                h_abs *= factor
                accepted = True
            else:
                # NaN compares false: scipy's max(0.2, nan) is 0.2
                f = 0.9 * err ** -0.2
                h_abs *= f if f > 0.2 else 0.2
                rejected = True
        nsteps += 1
        for i in range(n):
            for c in range(4):
                acc = 0.0
                for k in range(7):
                    acc += K[k, i] * P[k, c]
                Q[i, c] = acc
        t_old = t
        t = t_new
        blown = _maxabs(ynew) >= max_state
        t_stop = t
        if blown:                       # the crossing, on the interpolant
            lo, hi = 0.0, 1.0
            for _ in range(60):
                mid = 0.5 * (lo + hi)
                _dense(Q, y, h, mid, tmp)
                if _maxabs(tmp) >= max_state:
                    hi = mid
                else:
                    lo = mid
            t_stop = t_old + hi * h
        while ke < T and t_eval[ke] <= t_stop:
            if t_eval[ke] == t:
                Y[:, ke] = ynew
            else:
                _dense(Q, y, h, (t_eval[ke] - t_old) / h, tmp)
                Y[:, ke] = tmp
            ke += 1
        if blown:
            return 1, t_stop, Y, nfev, nsteps, 0.0
        if t < t_end:                   # the watchdog, on accepted steps
            if h < ulps * (np.nextafter(t, np.inf) - t):
                return 3, t, Y, nfev, nsteps, h
            slot = nsteps % ring.size
            if nsteps >= window and t - ring[slot] < min_span:
                return 2, t, Y, nfev, nsteps, (t - ring[slot]) / window
            ring[slot] = t
        y[:] = ynew
        K[0] = K[6]
    return 0, t, Y, nfev, nsteps, 0.0
