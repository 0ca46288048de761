"""The fused loop compiled: generated numba kernels and integrator.

`CompiledLoop(fused)` takes a `masndo.fast.fused.FusedLoop` and builds its
right-hand side and outputs as compiled code: numba kernels printed from
the groups' programs (`program`, generated from the protocol's
definition; `codegen`) and scipy's RK45 compiled (`dopri`).  The numbers
(gains, parameters, disturbances, graph) are arguments, so one structure
(the models, n, m, s, protocol, observer on or off) compiles once per
machine and serves every network and gain of that structure (numba's
on-disk cache).

`available()` says whether numba imports; `FusedLoop` falls back to its
numpy right-hand side and scipy's `solve_ivp` when it does not, or when
asked (``backend="numpy"``).
"""

import time as _time

import numpy as np

__all__ = ["CompiledLoop", "available", "PARALLEL_FROM_AGENTS"]

#: networks of this many agents or more run the kernels on numba's threads
#: (`CompiledLoop`'s ``parallel``); below, a thread launch per evaluation
#: would cost more than it saves
PARALLEL_FROM_AGENTS = 500


def available():
    """True when numba can be imported."""
    try:
        import numba
    except ImportError:
        return False
    return bool(numba.__version__)


def _pack(fused):
    """The arguments tuple of the generated ``rhs``: the message array,
    the CSR adjacency, deg and h per agent, the leader's arrays, then one
    tuple per group (index, offset, flat parameters (N, k), disturbance
    terms (N, nm, K) and offsets (N, nm), output indices (N, rows))."""
    A = fused.A
    com = (np.zeros((fused.nmsg, fused.N)), A.indptr.astype(np.int64),
           A.indices.astype(np.int64), A.data.astype(float),
           fused.deg.astype(float), fused.h.astype(float))
    positions = fused._output_positions()
    groups = []
    for g, off, pos in zip(fused.groups, fused._offsets, positions):
        groups.append((
            np.asarray(g.index, dtype=np.int64), np.int64(off),
            np.ascontiguousarray(g.P),
            np.ascontiguousarray(g.d_amp.transpose(2, 0, 1)),
            np.ascontiguousarray(g.d_freq.transpose(2, 0, 1)),
            np.ascontiguousarray(g.d_phase.transpose(2, 0, 1)),
            np.ascontiguousarray(g.d_offset.T),
            np.ascontiguousarray(pos.T.astype(np.int64))))
    lead = (np.ascontiguousarray(fused._lr), np.ascontiguousarray(fused._lw),
            np.ascontiguousarray(fused._lp),
            np.asarray(fused._lo, dtype=float))
    return (*com, *lead, *groups)


class CompiledLoop:
    """`fused`'s right-hand side, outputs and RK45 integration, compiled.

    ``compile_s`` is the wall time the first build took (code
    generation, import and numba compilation or cache load).  `parallel`
    (default: from `PARALLEL_FROM_AGENTS` agents) runs the kernels over
    chunks of agents on numba's threads (``NUMBA_NUM_THREADS``, all cores
    by default).
    """

    def __init__(self, fused, parallel=None):
        from kernels_issue16 import codegen
        t0 = _time.perf_counter()
        self.fused = fused
        if parallel is None:
            parallel = fused.N >= PARALLEL_FROM_AGENTS
        self.parallel = bool(parallel)
        self.source = codegen.module_source(
            [g.program for g in fused.groups], parallel=self.parallel)
        self.module = codegen.load_module(self.source)
        self.args = _pack(fused)
        self.ny = fused._yr_position + fused.m
        # compile (or load) now, so timings below are the kernels' own
        X = fused.initial_state()
        self.module.rhs(0.0, X, np.empty_like(X), self.args)
        self.module.outputs_at(np.zeros(1), X[:, None].copy(), self.ny,
                               fused._yr_position, self.args)
        self.module.integrate(self.args, X, np.zeros(1), 1e-9, 1e-3, 1e-6,
                              np.inf, 1, 0.0, 0.0)
        self.compile_s = _time.perf_counter() - t0

    def set_graph(self, data, deg, h):
        """Use other weights on the same CSR pattern, degrees and pinning
        weights (a switching topology's graph; the code is the same)."""
        a = self.args
        self.args = (a[0], a[1], a[2], np.ascontiguousarray(data, float),
                     np.ascontiguousarray(deg, float),
                     np.ascontiguousarray(h, float)) + tuple(a[6:])

    def rhs(self, t, X):
        """``dX/dt`` in the fused layout."""
        X = np.ascontiguousarray(X, dtype=float)
        out = np.empty_like(X)
        self.module.rhs(float(t), X, out, self.args)
        return out

    def outputs(self, t, X):
        """The interconnect's outputs at ``(t, X)``."""
        Y = np.empty(self.ny)
        self.module.outputs(float(t), np.ascontiguousarray(X, dtype=float),
                            Y, self.fused._yr_position, self.args)
        return Y

    def outputs_at(self, ts, Xs):
        """Outputs at many times: ``Xs`` (nstates, T) -> (ny, T)."""
        return self.module.outputs_at(
            np.ascontiguousarray(ts, dtype=float),
            np.ascontiguousarray(Xs, dtype=float), self.ny,
            self.fused._yr_position, self.args)

    def integrate(self, X0, t_eval, t_end, rtol, atol, max_state,
                  window=1, min_span=0.0, ulps=0.0):
        """Compiled RK45 (`dopri.dopri5`) with the watchdog's `window`,
        `min_span` and `ulps` (off by default): ``(status, t_stop, Y,
        nfev, nsteps, value)``."""
        status, t_stop, Y, nfev, nsteps, value = self.module.integrate(
            self.args, np.ascontiguousarray(X0, float),
            np.ascontiguousarray(t_eval, float), float(t_end), float(rtol),
            float(atol), float(max_state), int(window), float(min_span),
            float(ulps))
        return (int(status), float(t_stop), Y, int(nfev), int(nsteps),
                float(value))
