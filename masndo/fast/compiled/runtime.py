"""The hand-written parts of the compiled fused loop that are not the
protocol's: the leader's sums of sinusoids (the generated kernels'
templates in `masndo.fast.compiled.codegen` hold the graph's CSR loop,
the disturbances' sums and the state and output indexing), and the
metrics' reducer `accumulate`, a template printed into each module."""

import numpy as np
import numba as nb

__all__ = ["leader", "nanmax", "accumulate"]


@nb.njit(cache=True)
def leader(t, lr, lw, lp, lo):
    """The leader's ``(y_r, dy_r, ddy_r)``, (3, m): sums of sinusoids with
    amplitudes ``lr`` (3, m, K) (already times ``w^k``), frequencies ``lw``
    (m, K) and phases ``lp`` (3, m, K) (shifted by ``k pi/2``)."""
    m, K = lw.shape
    out = np.empty((3, m))
    for j in range(3):
        for l in range(m):
            acc = 0.0
            for k in range(K):
                acc += lr[j, l, k] * np.sin(lw[l, k] * t + lp[j, l, k])
            out[j, l] = acc
    for l in range(m):
        out[0, l] += lo[l]
    return out


@nb.njit(cache=True)
def nanmax(a, b):
    """``np.maximum(a, b)`` of two floats: NaN if either is NaN."""
    return b if b > a or b != b else a


def accumulate(outputs, sink, k, t, x, work):
    """The ``emit`` of ``integrate_metrics`` (`masndo.fast.compiled.dopri.dopri5`):
    the metrics' accumulators per agent updated with the outputs at output
    time ``t`` (index `k` of the call's output times).

    A template: `masndo.fast.compiled.codegen` prints its text with
    ``outputs`` bound to the module's.  ``sink = (Y, ny, t_after, band,
    k0, rows, acc)``: `Y` (ny,) scratch for the agents' outputs (`ny` of
    them: the leader's y_r is not needed), `rows` the output indices
    ``(e, z1, u, D, Dhat)`` (N, k) of `masndo.fast.compiled.metric_rows`
    (-1: none), `acc` ``(e_max, z_max, u_max, sq, count, last_out)`` (N,)
    updated in place as `masndo.fast.batch` accumulates them: maxima of
    ``|e|``, ``|z1|``, ``|u|`` over components and times ``t >=
    t_after``, the sum of ``(D - Dhat)^2`` over those times and its number
    of terms, and the last output index ``k0 + k`` at which ``max |e| >
    band`` (over every time)."""
    Y, ny, t_after, band, k0, rows, acc = sink
    re, rz, ru, rd, rdh = rows
    e_max, z_max, u_max, sq, count, last_out = acc
    outputs(t, x, Y, ny, work)
    after = t >= t_after
    for i in range(re.shape[0]):
        e = 0.0
        for c in range(re.shape[1]):
            if re[i, c] >= 0:
                e = nanmax(e, abs(Y[re[i, c]]))
        if e > band and k0 + k > last_out[i]:
            last_out[i] = k0 + k
        if not after:
            continue
        e_max[i] = nanmax(e_max[i], e)
        for c in range(rz.shape[1]):
            if rz[i, c] >= 0:
                z_max[i] = nanmax(z_max[i], abs(Y[rz[i, c]]))
        for c in range(ru.shape[1]):
            if ru[i, c] >= 0:
                u_max[i] = nanmax(u_max[i], abs(Y[ru[i, c]]))
        for c in range(rd.shape[1]):
            if rd[i, c] >= 0:
                err = Y[rd[i, c]] - Y[rdh[i, c]]
                sq[i] += err * err
                count[i] += 1.0
