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

__all__ = ["dopri5", "scratch", "STATUS", "TABLEAU"]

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


# (``_nrt=False``, numba's private option for kernels that allocate
# nothing, is not in numba's type stubs: hence the ``type: ignore``)
@nb.njit(cache=True, _nrt=False)  # type: ignore[call-overload]
def _rms(x):
    acc = 0.0
    for v in x:
        acc += v * v
    return np.sqrt(acc / x.size)


@nb.njit(cache=True, _nrt=False)  # type: ignore[call-overload]
def _dense(Q, y_old, h, x, out):
    """The quartic interpolant at ``x = (t - t_old)/h``: ``Q = (K^T P)^T``
    (4, n), `_interpolant`."""
    n = y_old.size
    p0 = x
    p1 = p0 * x
    p2 = p1 * x
    p3 = p2 * x
    for i in range(n):
        out[i] = y_old[i] + h * (Q[0, i] * p0 + Q[1, i] * p1 +
                                 Q[2, i] * p2 + Q[3, i] * p3)


@nb.njit(cache=True, _nrt=False)  # type: ignore[call-overload]
def _copy(a, out):
    """``out[:] = a`` for vectors of one size (no broadcasting code)."""
    for i in range(a.size):
        out[i] = a[i]


# The vector work of a step, written out per element with the tableau's
# numbers as constants (`_stage_at`, `_error_at`, `_interpolant_at`, inlined
# into their loops): straight-line code per element, no inner loop over k.
# Every sum starts from 0.0 and adds the rows of K in order of k, as a loop
# over k per element does (the arithmetic of scipy's RK45, bit for bit that
# of the loops these replace).

@nb.njit(inline="always")
def _stage_at(s, K, y, h, i):
    """Element i of stage s's argument ``y + (sum_{k<s} K[k] A[s, k]) h``
    (1 <= s <= 5) or, with s = 6, of ``y_new = y + h sum_{k<6} K[k]
    B[k]``."""
    if s == 1:
        acc = 0.0 + K[0, i] * _A[1, 0]
        return y[i] + acc * h
    if s == 2:
        acc = 0.0 + K[0, i] * _A[2, 0]
        acc += K[1, i] * _A[2, 1]
        return y[i] + acc * h
    if s == 3:
        acc = 0.0 + K[0, i] * _A[3, 0]
        acc += K[1, i] * _A[3, 1]
        acc += K[2, i] * _A[3, 2]
        return y[i] + acc * h
    if s == 4:
        acc = 0.0 + K[0, i] * _A[4, 0]
        acc += K[1, i] * _A[4, 1]
        acc += K[2, i] * _A[4, 2]
        acc += K[3, i] * _A[4, 3]
        return y[i] + acc * h
    if s == 5:
        acc = 0.0 + K[0, i] * _A[5, 0]
        acc += K[1, i] * _A[5, 1]
        acc += K[2, i] * _A[5, 2]
        acc += K[3, i] * _A[5, 3]
        acc += K[4, i] * _A[5, 4]
        return y[i] + acc * h
    acc = 0.0 + K[0, i] * _B[0]
    acc += K[1, i] * _B[1]
    acc += K[2, i] * _B[2]
    acc += K[3, i] * _B[3]
    acc += K[4, i] * _B[4]
    acc += K[5, i] * _B[5]
    return y[i] + h * acc


@nb.njit(inline="always")
def _sum7(K, i, c):
    """``sum_k K[k, i] c[k]`` over the seven stages, from 0.0 in order of
    k (`c` a tuple of the seven coefficients)."""
    acc = 0.0 + K[0, i] * c[0]
    acc += K[1, i] * c[1]
    acc += K[2, i] * c[2]
    acc += K[3, i] * c[3]
    acc += K[4, i] * c[4]
    acc += K[5, i] * c[5]
    acc += K[6, i] * c[6]
    return acc


@nb.njit(inline="always")
def _error_at(K, y, ynew, h, atol, rtol, i):
    """Element i of ``h (sum_k K[k] E[k]) / (atol + rtol max(|y|,
    |y_new|))``, the error estimate scaled as scipy's norm scales it."""
    e = (_E[0], _E[1], _E[2], _E[3], _E[4], _E[5], _E[6])
    return _sum7(K, i, e) * h / (atol + max(abs(y[i]), abs(ynew[i])) * rtol)


@nb.njit(inline="always")
def _interpolant_at(K, Q, i):
    """Column i of the dense output's coefficients ``Q = (K^T P)^T`` (4,
    n): the seven stages read once for the four coefficients."""
    for c in range(4):
        Q[c, i] = _sum7(K, i, (_P[0, c], _P[1, c], _P[2, c], _P[3, c],
                               _P[4, c], _P[5, c], _P[6, c]))


# The step's vector work over all elements: in one thread (`_stage`,
# `_scaled_error`, `_interpolant`: every serial module's, and the runs of
# an ensemble, which are its threads), or, in a threaded module, over the
# elements on numba's threads from `THREADED_FROM` elements (`_stage_wide`
# ...; each element's arithmetic the same, so the numbers are the same bit
# for bit).  The serial stage loops over the elements once per stage, s a
# constant in each loop (so the compiler vectorises it); the threaded one
# is one ``prange`` over the elements (a ``prange`` over blocks, each a
# loop over its elements, was measured slower than one thread).

#: the threaded module's vector work runs on numba's threads from this
#: many elements: the first size measured at which two threads beat one on the
#: project's 2-core machine (`benchmarks/bench_kernel.py --vector`, a
#: step's vector work both ways side by side; `docs/guide/performance.md`)
THREADED_FROM = 10_000


@nb.njit(cache=True, _nrt=False)  # type: ignore[call-overload]
def _stage(s, K, y, h, out):
    """Stage s's argument (`_stage_at`) into `out`, in one thread."""
    n = y.size
    if s == 1:
        for i in range(n):
            out[i] = _stage_at(1, K, y, h, i)
    elif s == 2:
        for i in range(n):
            out[i] = _stage_at(2, K, y, h, i)
    elif s == 3:
        for i in range(n):
            out[i] = _stage_at(3, K, y, h, i)
    elif s == 4:
        for i in range(n):
            out[i] = _stage_at(4, K, y, h, i)
    elif s == 5:
        for i in range(n):
            out[i] = _stage_at(5, K, y, h, i)
    else:
        for i in range(n):
            out[i] = _stage_at(6, K, y, h, i)


@nb.njit(cache=True, _nrt=False)  # type: ignore[call-overload]
def _scaled_error(K, y, ynew, h, atol, rtol, out):
    for i in range(y.size):
        out[i] = _error_at(K, y, ynew, h, atol, rtol, i)


@nb.njit(cache=True, _nrt=False)  # type: ignore[call-overload]
def _interpolant(K, Q):
    for i in range(K.shape[1]):
        _interpolant_at(K, Q, i)


@nb.njit(cache=True, parallel=True)
def _stage_threads(s, K, y, h, out):
    for i in nb.prange(y.size):
        out[i] = _stage_at(s, K, y, h, i)


@nb.njit(cache=True, parallel=True)
def _error_threads(K, y, ynew, h, atol, rtol, out):
    for i in nb.prange(y.size):
        out[i] = _error_at(K, y, ynew, h, atol, rtol, i)


@nb.njit(cache=True, parallel=True)
def _interpolant_threads(K, Q):
    for i in nb.prange(K.shape[1]):
        _interpolant_at(K, Q, i)


@nb.njit(cache=True)
def _stage_wide(s, K, y, h, out):
    if y.size >= THREADED_FROM:
        _stage_threads(s, K, y, h, out)
    else:
        _stage(s, K, y, h, out)


@nb.njit(cache=True)
def _error_wide(K, y, ynew, h, atol, rtol, out):
    if y.size >= THREADED_FROM:
        _error_threads(K, y, ynew, h, atol, rtol, out)
    else:
        _scaled_error(K, y, ynew, h, atol, rtol, out)


@nb.njit(cache=True)
def _interpolant_wide(K, Q):
    if K.shape[1] >= THREADED_FROM:
        _interpolant_threads(K, Q)
    else:
        _interpolant(K, Q)


@nb.njit(cache=True, _nrt=False)  # type: ignore[call-overload]
def _maxabs(y):
    m = 0.0
    for v in y:
        a = abs(v)
        if a > m or a != a:
            m = a if a == a else np.inf
    return m


@nb.njit(cache=True)
def scratch(n, window):
    """`dopri5`'s vectors for a run of `n` states: ``(K (7, n), y, y_new,
    tmp, Q (4, n), ring (max(window, 1),) of zeros)``; the caller writes
    the initial state into `y`."""
    return (np.empty((7, n)), np.empty(n), np.empty(n), np.empty(n),
            np.empty((4, n)), np.zeros(max(window, 1)))


def dopri5(rhs, emit, stage, scaled_error, interpolant, args, t_eval, t_end,
           rtol, atol, max_state, window, min_span, ulps, sink, x_end, work,
           K, y, ynew, tmp, Q, ring):
    """Integrate ``y' = rhs(t, y, out, work)`` from ``t_eval[0]`` (the
    start; 0 if `t_eval` is empty) to `t_end`, from the state in `y`,
    handing the solution at each output time to ``emit(sink, k,
    t_eval[k], y, work)``.

    A template, as the kernels' phases: `masndo.fast.compiled.codegen`
    compiles its text with ``rhs`` and ``emit`` bound to module functions
    and the vector work (``stage``, ``scaled_error``, ``interpolant``) to
    this module's serial or threaded helpers (`codegen.integrator_source`),
    since numba's cache cannot key a function on another passed in as a
    value (one compiled function per entry point).  Every specialisation runs the same arithmetic, so the
    steps and states do not depend on `emit`: ``integrate`` stores the
    states (its ``_store``), ``integrate_metrics`` reduces the outputs to the
    metrics' accumulators (`masndo.fast.compiled.runtime.accumulate`).

    It allocates nothing: the entry point passes the workspace `work`
    (the module's ``workspace(args, n)``) and the vectors of `scratch`
    (`y` holding the initial state), so the template compiles without
    numba's reference counting, whose atomic increments and decrements
    of every array it hands down would cost more than the step's
    arithmetic on a small loop.

    `window`, `min_span` and `ulps` are the watchdog's (module
    docstring; ``min_span = 0`` and ``ulps = 0`` turn its rules off).

    Returns ``(status, t_stop, nfev, nsteps, value)`` and writes the
    state at ``t_stop`` into `x_end` (n,): `status` a key of `STATUS`,
    `value` the mean step of the last `window` steps (status 2) or the
    step that collapsed (status 3), else 0.  Output times past ``t_stop``
    are not emitted.
    """
    n = y.size
    T = t_eval.size
    Cc = _C
    t = t_eval[0] if T else 0.0
    nfev = 0
    nsteps = 0
    ke = 0
    # ring: the ends of the last steps
    while ke < T and t_eval[ke] <= t:          # output times at the start
        emit(sink, ke, t_eval[ke], y, work)
        ke += 1
    # scipy's select_initial_step, order 4: f(t, y), then f at t + h0
    # (one call of rhs in the text, so that its inlined code is not
    # repeated)
    h0 = d0 = d1 = 0.0
    for st in range(2):
        if st == 1:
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
        rhs(t + h0 if st == 1 else t, ynew if st == 1 else y, K[st], work)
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
                _copy(y, x_end)
                return -1, t, nfev, nsteps, 0.0
            t_new = t + h_abs
            if t_new > t_end:
                t_new = t_end
            h = t_new - t
            h_abs = abs(h)
            for s in range(1, 7):       # the stages, then f(t + h, y_new)
                stage(s, K, y, h, tmp if s < 6 else ynew)
                rhs(t + Cc[s] * h if s < 6 else t + h, tmp if s < 6 else ynew,
                    K[s], work)
                nfev += 1
            scaled_error(K, y, ynew, h, atol, rtol, tmp)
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
        t_old = t
        t = t_new
        blown = _maxabs(ynew) >= max_state
        t_stop = t
        if blown or (ke < T and t_eval[ke] < t):
            # the dense output is needed: an output time inside the step,
            # or the crossing (steps without either skip it)
            interpolant(K, Q)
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
            if t_eval[ke] != t:
                _dense(Q, y, h, (t_eval[ke] - t_old) / h, tmp)
            emit(sink, ke, t_eval[ke], ynew if t_eval[ke] == t else tmp,
                 work)
            ke += 1
        if blown:
            _dense(Q, y, h, hi, x_end)
            return 1, t_stop, nfev, nsteps, 0.0
        if t < t_end:                   # the watchdog, on accepted steps
            if h < ulps * (np.nextafter(t, np.inf) - t):
                _copy(ynew, x_end)
                return 3, t, nfev, nsteps, h
            slot = nsteps % ring.size
            if nsteps >= window and t - ring[slot] < min_span:
                _copy(ynew, x_end)
                return 2, t, nfev, nsteps, (t - ring[slot]) / window
            ring[slot] = t
        y, ynew = ynew, y               # the new state is the step's start
        _copy(K[6], K[0])
    _copy(y, x_end)
    return 0, t, nfev, nsteps, 0.0

