"""The hand-written parts of the compiled fused loop that are not the
protocol's: the leader's sums of sinusoids (the generated kernels'
templates in `masndo.fast.compiled.codegen` hold the graph's CSR loop,
the disturbances' sums and the state and output indexing)."""

import numpy as np
import numba as nb

__all__ = ["leader"]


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
