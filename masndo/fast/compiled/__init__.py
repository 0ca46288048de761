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

import contextlib
import time as _time

import numpy as np

# the accumulators of ``integrate_metrics``, in the order of its `acc`
from masndo.loop.metrics import ACCUMULATORS

__all__ = ["CompiledLoop", "available", "metric_rows",
           "PARALLEL_FROM_AGENTS"]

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


def _pack(fused, extra=None):
    """The arguments tuple of the generated ``rhs``: a message array
    (nmsg, N) (the generated kernels use their own, from ``workspace``,
    so one tuple may serve several threads; kept for code that reads
    it), the CSR adjacency (indptr, indices, data), deg and h per agent,
    the leader's arrays (amplitudes (3, m, K), frequencies (m, K), phases
    (3, m, K), offsets (m,)), then one tuple per group (index, offset,
    flat parameters (N, k), disturbance amplitudes, frequencies and
    phases (N, nm, K) and offsets (N, nm), output indices (N, rows)).
    The generated code only reads it.  `extra(k, group)`, if given,
    returns arrays appended to group k's tuple (the compiled sampled
    loop's hold matrices, `masndo.fast.compiled.sampled`)."""
    A = fused.A
    com = (np.zeros((fused.nmsg, fused.N)), A.indptr.astype(np.int64),
           A.indices.astype(np.int64), A.data.astype(float),
           fused.deg.astype(float), fused.h.astype(float))
    positions = fused._output_positions()
    groups = []
    for k, (g, off, pos) in enumerate(zip(fused.groups, fused._offsets,
                                          positions)):
        groups.append((
            np.asarray(g.index, dtype=np.int64), np.int64(off),
            np.ascontiguousarray(g.P),
            np.ascontiguousarray(g.d_amp.transpose(2, 0, 1)),
            np.ascontiguousarray(g.d_freq.transpose(2, 0, 1)),
            np.ascontiguousarray(g.d_phase.transpose(2, 0, 1)),
            np.ascontiguousarray(g.d_offset.T),
            np.ascontiguousarray(pos.T.astype(np.int64)),
            *(extra(k, g) if extra is not None else ())))
    lead = (np.ascontiguousarray(fused._lr), np.ascontiguousarray(fused._lw),
            np.ascontiguousarray(fused._lp),
            np.asarray(fused._lo, dtype=float))
    return (*com, *lead, *groups)


#: the outputs the metrics read (`metric_rows`), in the order of
#: ``integrate_metrics``'s `rows`
METRIC_OUTPUTS = ("e", "z1", "u", "D", "Dhat")



def metric_rows(fused):
    """The output indices the metrics read, per agent: for each of
    `METRIC_OUTPUTS` an int64 array (N, k) of indices into the loop's
    outputs vector, agents in global order, -1 where an agent has fewer
    components than another group's; ``"D"`` and ``"Dhat"`` hold every
    level's in the same order (paired column by column).  The labels are
    the protocol's (`masndo.protocols.Protocol.outputs`): ``e``, ``z1``,
    ``u``, ``D<q>`` and ``Dhat<q>``."""
    per_group = []
    for g, pos in zip(fused.groups, fused._output_positions()):
        rows, k = {}, 0
        for base, size in g.program.outputs:
            key = base.rstrip("0123456789") if base[:1] == "D" else base
            rows.setdefault(key, []).extend(range(k, k + size))
            k += size
        per_group.append((g, pos, rows))
    out = {}
    for key in METRIC_OUTPUTS:
        width = max(len(rows.get(key, ())) for _, _, rows in per_group)
        R = np.full((fused.N, width), -1, dtype=np.int64)
        for g, pos, rows in per_group:
            sel = rows.get(key, [])
            R[np.asarray(g.index), :len(sel)] = pos[sel].T
        out[key] = R
    return out


class CompiledLoop:
    """`fused`'s right-hand side, outputs and RK45 integration, compiled.

    ``compile_s`` is the wall time the first build took (code
    generation, import and numba compilation or cache load).  `parallel`
    (default: from `PARALLEL_FROM_AGENTS` agents, on a machine with more
    than one usable core) runs the kernels over chunks of agents on
    numba's threads; ``threads`` is how many, chosen by
    `masndo.fast.threads.kernel_threads` from the cores free when the
    loop is built and again at each `integrate` (a run), never per
    evaluation (1 on a busy machine: the threaded code then runs in the
    calling thread).
    """

    def __init__(self, fused, parallel=None):
        from masndo.fast import threads
        from masndo.fast.compiled import codegen
        t0 = _time.perf_counter()
        self.fused = fused
        # explicit parallel=True: threads from any size
        self._serial_below = 1 if parallel else PARALLEL_FROM_AGENTS
        if parallel is None:
            parallel = threads.max_threads(fused.N, PARALLEL_FROM_AGENTS) > 1
        self.parallel = bool(parallel)
        self.threads = 1
        self._held = False                      # inside `run_threads`
        self._choose_threads()
        self.source = codegen.module_source(
            [g.program for g in fused.groups], parallel=self.parallel)
        self.module = codegen.load_module(self.source)
        self.args = _pack(fused)
        self.ny = fused._yr_position + fused.m
        # compile (or load) now what a run calls, so timings below are the
        # kernels' own; rhs and outputs compile on their first call (numba
        # compiles each entry point with its own copy of the kernels)
        X = fused.initial_state()
        self.module.outputs_at(np.zeros(1), X[None, :].copy(), self.ny,
                               fused._yr_position, self.args)
        self.module.integrate(self.args, X, np.zeros(1), 1e-9, 1e-3, 1e-6,
                              np.inf, 1, 0.0, 0.0)
        self.compile_s = _time.perf_counter() - t0

    def _choose_threads(self):
        """``threads`` for the next calls: the cores free now (once per
        run, `masndo.fast.threads.kernel_threads`); 1 for serial code.
        Inside `run_threads` the count is kept."""
        if self.parallel and not self._held:
            from masndo.fast import threads
            self.threads = threads.kernel_threads(self.fused.N,
                                                  self._serial_below)
        return self.threads

    def _threaded(self):
        """numba's threads set to ``threads`` around a call of parallel
        code; nothing for serial code, or inside `run_threads` (already
        set)."""
        if not self.parallel or self._held:
            return contextlib.nullcontext()
        from masndo.fast import threads
        return threads.numba_threads(self.threads)

    @contextlib.contextmanager
    def run_threads(self):
        """numba's threads chosen once (`_choose_threads`) and set for the
        block: a run of many calls (scipy's `solve_ivp` on `rhs`) then
        neither chooses nor sets them per call."""
        if self._held:
            yield
            return
        self._choose_threads()
        with self._threaded():
            self._held = True
            try:
                yield
            finally:
                self._held = False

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
        with self._threaded():
            self.module.rhs(float(t), X, out, self.args)
        return out

    def outputs(self, t, X):
        """The interconnect's outputs at ``(t, X)``."""
        Y = np.empty(self.ny)
        with self._threaded():
            self.module.outputs(float(t), np.ascontiguousarray(X,
                                                               dtype=float),
                                Y, self.fused._yr_position, self.args)
        return Y

    def outputs_at(self, ts, Xs):
        """Outputs at many times: ``Xs`` (nstates, T) -> (ny, T) (the
        transpose of a (T, ny) array: the compiled loop reads one time's
        states and writes its outputs contiguously; `integrate`'s states
        are such a transpose, read without a copy)."""
        XsT = np.ascontiguousarray(np.asarray(Xs, dtype=float).T)
        with self._threaded():
            return self.module.outputs_at(
                np.ascontiguousarray(ts, dtype=float), XsT, self.ny,
                self.fused._yr_position, self.args).T

    def integrate(self, X0, t_eval, t_end, rtol, atol, max_state,
                  window=1, min_span=0.0, ulps=0.0):
        """Compiled RK45 (`dopri.dopri5`) with the watchdog's `window`,
        `min_span` and `ulps` (off by default): ``(status, t_stop, Y,
        nfev, nsteps, value)``, `Y` (nstates, T) the transpose of the
        (T, nstates) array the run stored (one output time contiguous)."""
        self._choose_threads()                  # once per run
        with self._threaded():
            status, t_stop, Y, nfev, nsteps, value = self.module.integrate(
                self.args, np.ascontiguousarray(X0, float),
                np.ascontiguousarray(t_eval, float), float(t_end),
                float(rtol), float(atol), float(max_state), int(window),
                float(min_span), float(ulps))
        return (int(status), float(t_stop), Y, int(nfev), int(nsteps),
                float(value))

    def integrate_metrics(self, X0, t_eval, t_end, rtol, atol, max_state,
                          window, min_span, ulps, t_after, rows, acc=None,
                          k0=0):
        """`integrate`'s run (the same steps and states), reduced at the
        output times to the metrics' accumulators instead of stored
        (``integrate_metrics`` of `codegen.metrics_source`).

        `rows` is `metric_rows` of the loop.  Returns ``(status, t_stop,
        nfev, nsteps, value, x_end, acc)``: `x_end` the state at t_stop,
        `acc` a dict of per-agent arrays (N,): ``e_max``, ``z_max``,
        ``u_max`` (maxima of ``|e|``, ``|z1|``, ``|u|`` over components
        and output times ``t >= t_after``), ``sq`` (the sum of ``(D -
        Dhat)^2`` over those times) and ``count`` (its number of terms),
        ``last_out`` (int64: the last output index with ``max |e| >
        SETTLING_BAND``, over every time; -1 if none).  A given `acc`
        (such a dict) is updated in place, `t_eval[0]` being output
        index `k0` of the run (a run integrated in segments)."""
        from masndo.loop.metrics import SETTLING_BAND, accumulators
        if acc is None:
            acc = accumulators(self.fused.N)
        x0 = np.ascontiguousarray(X0, float)
        x_end = np.empty_like(x0)
        self._choose_threads()                  # once per run
        with self._threaded():
            status, t_stop, nfev, nsteps, value = \
                self.module.integrate_metrics(
                    self.args, x0, np.ascontiguousarray(t_eval, float),
                    float(t_end), float(rtol), float(atol),
                    float(max_state), int(window), float(min_span),
                    float(ulps), float(t_after), float(SETTLING_BAND),
                    int(self.fused._yr_position), int(k0),
                    tuple(np.ascontiguousarray(rows[k], dtype=np.int64)
                          for k in METRIC_OUTPUTS),
                    tuple(acc[k] for k in ACCUMULATORS), x_end)
        return (int(status), float(t_stop), int(nfev), int(nsteps),
                float(value), x_end, acc)
