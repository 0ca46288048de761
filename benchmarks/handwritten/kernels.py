"""The fused loop's compiled right-hand side: numba kernels over agents.

Written once by hand; the model-specific part, a function
``level(q, row, xbar, P, j, F, G, dF)`` that writes ``F^q, G^q, DeltaF^q``
of agent ``j`` (parameters ``P[j]``) into row `row` of ``F, G, dF``, is generated from the model's SymPy definition
(`masndo.fast.compiled.codegen`) and passed in as a compiled function.  The
equations are those of `masndo.fast.fused` (its module docstring), evaluated
agent by agent instead of vectorised over agents:

* `phase1` stores every agent's ``x^1`` and, for the corrected protocol,
  ``v = F^1 + G^1 x^2 + Dhat^1`` (what its neighbours read);
* `phase2` forms ``z^1`` and the neighbour feed from the CSR adjacency,
  runs the levels (NDO outputs, laws, filters, plant) and writes the
  derivative, and, when asked, the interconnect's outputs.

The state layout is `FusedLoop`'s: a group's block holds plant, eta and
abar rows, each row all the group's agents (``X[off + r*N + j]``).

Group tuple ``g`` (built by `masndo.fast.compiled.pack`): ``index`` (N,)
global agent indices, ``off`` the block's offset, ``dims`` = (n, m, s,
use_ndo, corrected, K), then agent-major parameters ``P`` (N, k), ``C``
(N, n, m, m), ``tau`` (N, n-1 | 1, m), ``L`` (N, n, m, m), ``pp`` (N, n, m),
disturbance terms ``damp, dfreq, dphase`` (N, nm, K) and ``doff`` (N, nm),
``Ginv`` (N, n, w, m) the inverses of constant ``G^q`` with ``gconst`` (n,)
flagging them, and ``pos`` (N, rows) the agent's output indices.
"""

import numpy as np
import numba as nb

__all__ = ["leader", "phase1", "phase2", "NCHUNK"]

#: agents are processed in this many chunks, each with its own scratch
#: arrays: in parallel (numba threads) in a module compiled with
#: ``parallel=True``, where `codegen` sets it; 1 (one serial pass) here
NCHUNK = 1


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
def _solve(G, q, cols, m, r, out):
    """``out[q] = G[q]^-1 r`` for square ``G[q, :m, :m]``, or
    ``G[q]^T (G[q] G[q]^T)^-1 r`` for ``G[q, :m, :cols]`` with cols > m;
    Gaussian elimination with partial pivoting on a copy."""
    M = np.empty((m, m))
    y = np.empty(m)
    for a in range(m):
        y[a] = r[a]
        for c in range(m):
            if cols == m:
                M[a, c] = G[q, a, c]
            else:
                acc = 0.0
                for k in range(cols):
                    acc += G[q, a, k] * G[q, c, k]
                M[a, c] = acc
    for c in range(m):
        piv = c
        for a in range(c + 1, m):
            if abs(M[a, c]) > abs(M[piv, c]):
                piv = a
        if piv != c:
            for k in range(m):
                M[c, k], M[piv, k] = M[piv, k], M[c, k]
            y[c], y[piv] = y[piv], y[c]
        for a in range(c + 1, m):
            f = M[a, c] / M[c, c]
            for k in range(c, m):
                M[a, k] -= f * M[c, k]
            y[a] -= f * y[c]
    for c in range(m - 1, -1, -1):
        acc = y[c]
        for k in range(c + 1, m):
            acc -= M[c, k] * y[k]
        y[c] = acc / M[c, c]
    if cols == m:
        for a in range(m):
            out[q, a] = y[a]
    else:
        for k in range(cols):
            acc = 0.0
            for a in range(m):
                acc += G[q, a, k] * y[a]
            out[q, k] = acc


@nb.njit(cache=True)
def _apply_inverse(gconst, Ginv, j, q, G, cols, m, r, out):
    """``out[q] = (G^q)^-1 r`` (``(G^n)^+ r``), from the stored inverse
    when ``G^q`` is constant."""
    if gconst[q]:
        for k in range(cols):
            acc = 0.0
            for a in range(m):
                acc += Ginv[j, q, k, a] * r[a]
            out[q, k] = acc
    else:
        _solve(G, q, cols, m, r, out)


def phase1(level, X, com, g):
    """Store ``x^1`` (and ``v`` for the corrected protocol) of the group's
    agents in ``com[0]``, ``com[1]`` (m, N_total)."""
    x1, v = com[0], com[1]
    index, off, dims, P, L, pp = g[0], g[1], g[2], g[3], g[6], g[7]
    n, m, s, use_ndo, corrected = dims[0], dims[1], dims[2], dims[3], dims[4]
    N = index.size
    nm = n * m
    nch = min(NCHUNK, N) if N > 0 else 1
    for ch in nb.prange(nch):          # agents in chunks
        j0 = ch * N // nch
        j1 = (ch + 1) * N // nch
        xb = np.empty(nm)
        F = np.empty((1, m))
        G = np.empty((1, m, max(m, s)))
        dF = np.empty((1, m))
        for j in range(j0, j1):
            i = index[j]
            for r in range(2 * m):
                xb[r] = X[off + r * N + j]
            for l in range(m):
                x1[l, i] = xb[l]
            if not corrected:
                continue
            level(1, 0, xb, P, j, F, G, dF)
            for l in range(m):
                acc = F[0, l]
                for c in range(m):
                    acc += G[0, l, c] * xb[m + c]
                if use_ndo:
                    acc += X[off + (nm + l) * N + j] + pp[j, 0, l]
                    for c in range(m):
                        acc += L[j, 0, l, c] * xb[c]
                v[l, i] = acc


def phase2(level, t, X, out, Y, com, g, lead):
    """The group's derivative into ``out`` (fused layout) and, if ``Y`` is
    not empty, its outputs into ``Y`` at the indices ``pos``."""
    x1, v, indptr, indices, data, deg, h, b = (com[0], com[1], com[2],
                                               com[3], com[4], com[5],
                                               com[6], com[7])
    index, off, dims, P, C, tau, L, pp = (g[0], g[1], g[2], g[3], g[4], g[5],
                                          g[6], g[7])
    damp, dfreq, dphase, doff = g[8], g[9], g[10], g[11]
    Ginv, gconst, pos = g[12], g[13], g[14]
    n, m, s, use_ndo, corrected, K = (dims[0], dims[1], dims[2], dims[3],
                                      dims[4], dims[5])
    N = index.size
    nm = n * m
    w = max(m, s)
    eta0 = nm                        # first eta row, then the filters
    ab0 = nm + (nm if use_ndo else 0)
    yr, dyr = lead[0], lead[1]
    nch = min(NCHUNK, N) if N > 0 else 1
    for ch in nb.prange(nch):          # agents in chunks
        j0 = ch * N // nch
        j1 = (ch + 1) * N // nch
        xb = np.empty(nm)
        F = np.empty((n, m))
        G = np.empty((n, m, w))
        dF = np.empty((n, m))
        Dhat = np.zeros((n, m))
        alpha = np.empty((n, w))             # alpha^1..alpha^{n-1}, then u
        z = np.empty((n, m))
        dab = np.empty((n, m))
        cvec = np.empty(m)
        r = np.empty(m)
        inner = np.empty(m)
        d = np.empty(nm)
        want_y = Y.size > 0
        for j in range(j0, j1):
            i = index[j]
            for k in range(nm):
                xb[k] = X[off + k * N + j]
            for q in range(n):
                level(q + 1, q, xb, P, j, F, G, dF)
                if use_ndo:
                    for l in range(m):
                        acc = X[off + (eta0 + q * m + l) * N + j] + pp[j, q, l]
                        for c in range(m):
                            acc += L[j, q, l, c] * xb[q * m + c]
                        Dhat[q, l] = acc
            # consensus error and level 1
            for l in range(m):
                acc = deg[i] * x1[l, i] + h[i] * (x1[l, i] - yr[l])
                for k in range(indptr[i], indptr[i + 1]):
                    acc -= data[k] * x1[l, indices[k]]
                z[0, l] = acc
            if corrected:
                for l in range(m):
                    feed = h[i] * dyr[l]
                    for k in range(indptr[i], indptr[i + 1]):
                        feed += data[k] * v[l, indices[k]]
                    cz = 0.0
                    for c in range(m):
                        cz += C[j, 0, l, c] * z[0, c]
                    r[l] = -F[0, l] - Dhat[0, l] + (feed - cz) / b[i]
                for c in range(m):
                    acc = 0.0
                    for l in range(m):
                        acc += G[0, l, c] * z[0, l]
                    cvec[c] = b[i] * acc
            else:
                for l in range(m):
                    inner[l] = z[0, l] + h[i] * yr[l]          # w
                for l in range(m):
                    acc = F[0, l] + Dhat[0, l]
                    for c in range(m):
                        acc += C[j, 0, l, c] * inner[c]
                    r[l] = -acc
                for c in range(m):
                    acc = 0.0
                    for l in range(m):
                        acc += G[0, l, c] * inner[l]
                    cvec[c] = acc
            _apply_inverse(gconst, Ginv, j, 0, G, m, m, r, alpha)
            # levels 2..n: filters, surfaces, virtual laws and the control
            for q in range(1, n):
                for l in range(m):
                    abar = X[off + (ab0 + (q - 1) * m + l) * N + j]
                    dab[q - 1, l] = (alpha[q - 1, l] - abar) / tau[j, q - 1, l]
                    z[q, l] = xb[q * m + l] - abar
                for l in range(m):
                    acc = -cvec[l] - F[q, l] - Dhat[q, l] + dab[q - 1, l]
                    for c in range(m):
                        acc -= C[j, q, l, c] * z[q, c]
                    r[l] = acc
                if q < n - 1:
                    _apply_inverse(gconst, Ginv, j, q, G, m, m, r, alpha)
                    for c in range(m):
                        acc = 0.0
                        for l in range(m):
                            acc += G[q, l, c] * z[q, l]
                        cvec[c] = acc
                else:
                    _apply_inverse(gconst, Ginv, j, q, G, s, m, r, alpha)
            # disturbances, plant, observers, filters
            for k in range(nm):
                acc = doff[j, k]
                for kk in range(K):
                    acc += damp[j, k, kk] * np.sin(dfreq[j, k, kk] * t +
                                                   dphase[j, k, kk])
                d[k] = acc
            for q in range(n):
                cols = m if q < n - 1 else s
                for l in range(m):
                    gn = 0.0
                    for c in range(cols):
                        nxt = xb[(q + 1) * m + c] if q < n - 1 else \
                            alpha[n - 1, c]
                        gn += G[q, l, c] * nxt
                    out[off + (q * m + l) * N + j] = (F[q, l] + gn + dF[q, l] +
                                                      d[q * m + l])
                    if use_ndo:
                        acc = pp[j, q, l] + F[q, l] + gn + \
                            X[off + (eta0 + q * m + l) * N + j]
                        for c in range(m):
                            acc += L[j, q, l, c] * xb[q * m + c]
                        inner[l] = acc
                if use_ndo:
                    for l in range(m):
                        acc = 0.0
                        for c in range(m):
                            acc -= L[j, q, l, c] * inner[c]
                        out[off + (eta0 + q * m + l) * N + j] = acc
            for q in range(n - 1):
                for l in range(m):
                    out[off + (ab0 + q * m + l) * N + j] = dab[q, l]
            if not want_y:
                continue
            # outputs: y, x^1..x^n, u, Dhat^1..n, D^1..n, z1, e, alpha, z^2..n
            k = 0
            for l in range(m):
                Y[pos[j, k]] = xb[l]
                k += 1
            for l in range(nm):
                Y[pos[j, k]] = xb[l]
                k += 1
            for c in range(s):
                Y[pos[j, k]] = alpha[n - 1, c]
                k += 1
            for q in range(n):
                for l in range(m):
                    Y[pos[j, k]] = Dhat[q, l]
                    k += 1
            for q in range(n):
                for l in range(m):
                    Y[pos[j, k]] = dF[q, l] + d[q * m + l]
                    k += 1
            for l in range(m):
                Y[pos[j, k]] = z[0, l]
                k += 1
            for l in range(m):
                Y[pos[j, k]] = xb[l] - yr[l]
                k += 1
            for q in range(n - 1):
                for l in range(m):
                    Y[pos[j, k]] = alpha[q, l]
                    k += 1
            for q in range(1, n):
                for l in range(m):
                    Y[pos[j, k]] = z[q, l]
                    k += 1
