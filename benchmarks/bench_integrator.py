"""The measurement behind the fast path's next step: a compiled integrator.

scipy's `solve_ivp` costs about 6-8 us per right-hand-side evaluation by
itself (`masndo bench` prints it), which alone exceeds the fast-path issue's
0.1 s for the paper scenario's ~9,300 evaluations.  This script runs the
same Dormand-Prince 5(4) scheme as scipy's RK45 (same tableau, error norm
and step control) compiled with numba, against scipy's RK45, on one
40-state linear system (the paper loop's size) over 20 s at rtol 1e-6, and
prints both times, evaluation counts and the difference of the results.

Needs numba (``pip install numba``; not a masndo dependency yet).

    python benchmarks/bench_integrator.py
"""

import sys
import time

import numpy as np
from scipy.integrate import solve_ivp

try:
    import numba as nb
except ImportError:
    sys.exit("this benchmark needs numba: pip install numba")
# Dormand-Prince 5(4), as scipy's RK45
C = np.array([0, 1 / 5, 3 / 10, 4 / 5, 8 / 9, 1])
A = np.array([[0, 0, 0, 0, 0],
              [1 / 5, 0, 0, 0, 0],
              [3 / 40, 9 / 40, 0, 0, 0],
              [44 / 45, -56 / 15, 32 / 9, 0, 0],
              [19372 / 6561, -25360 / 2187, 64448 / 6561, -212 / 729, 0],
              [9017 / 3168, -355 / 33, 46732 / 5247, 49 / 176,
               -5103 / 18656]])
B = np.array([35 / 384, 0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84])
E = np.array([-71 / 57600, 0, 71 / 16695, -71 / 1920, 17253 / 339200,
              -22 / 525, 1 / 40])          # B - B_hat, with the FSAL stage


@nb.njit
def rhs(t, x, M, out):
    """The test system: ``x' = M x + sin(t)``."""
    n = x.size
    for i in range(n):
        s = 0.0
        for j in range(n):
            s += M[i, j] * x[j]
        out[i] = s + np.sin(t)


@nb.njit
def integrate(x0, t_end, M, rtol, atol, h0):
    """Dormand-Prince 5(4) with scipy's RMS error norm and step factors
    (safety 0.9, between 0.2 and 10); returns the end state and the number
    of evaluations."""
    n = x0.size
    K = np.zeros((7, n))
    y = x0.copy()
    t, h, nfev = 0.0, h0, 0
    rhs(t, y, M, K[0])
    nfev += 1
    ynew, tmp = np.empty(n), np.empty(n)
    while t < t_end:
        h = min(h, t_end - t)
        for s in range(1, 6):
            for i in range(n):
                acc = y[i]
                for j in range(s):
                    acc += h * A[s, j] * K[j, i]
                tmp[i] = acc
            rhs(t + C[s] * h, tmp, M, K[s])
            nfev += 1
        for i in range(n):
            acc = y[i]
            for j in range(6):
                acc += h * B[j] * K[j, i]
            ynew[i] = acc
        rhs(t + h, ynew, M, K[6])
        nfev += 1
        err = 0.0
        for i in range(n):
            e = 0.0
            for j in range(7):
                e += E[j] * K[j, i]
            scale = atol + rtol * max(abs(y[i]), abs(ynew[i]))
            err += (h * e / scale) ** 2
        err = np.sqrt(err / n)
        if err <= 1.0:
            t += h
            y[:] = ynew
            K[0] = K[6]
            fac = 10.0 if err == 0 else min(10.0, 0.9 * err ** -0.2)
        else:
            fac = max(0.2, 0.9 * err ** -0.2)
        h *= fac
    return y, nfev


def main():
    n = 40
    rng = np.random.default_rng(0)
    M = -50.0 * np.eye(n) + rng.normal(scale=0.5, size=(n, n))
    x0 = np.ones(n)
    integrate(x0, 1.0, M, 1e-6, 1e-8, 1e-3)          # compile first
    t0 = time.perf_counter()
    y, nfev = integrate(x0, 20.0, M, 1e-6, 1e-8, 1e-3)
    t_nb = time.perf_counter() - t0
    t0 = time.perf_counter()
    sol = solve_ivp(lambda t, x: M @ x + np.sin(t), (0, 20), x0, rtol=1e-6,
                    atol=1e-8)
    t_sp = time.perf_counter() - t0
    print(f"{'integrator':<28}{'time (s)':>10}{'evals':>8}{'us/eval':>9}")
    print(f"{'numba Dormand-Prince':<28}{t_nb:>10.4f}{nfev:>8d}"
          f"{1e6 * t_nb / nfev:>9.2f}")
    print(f"{'scipy solve_ivp RK45':<28}{t_sp:>10.4f}{sol.nfev:>8d}"
          f"{1e6 * t_sp / sol.nfev:>9.2f}")
    print(f"scipy / numba: {t_sp / t_nb:.1f}x; max |y_end difference|: "
          f"{np.max(np.abs(sol.y[:, -1] - y)):.2e}")


if __name__ == "__main__":
    main()
