"""The fused loop's exact Jacobian, generated from the same programs as its
right-hand side.

Agent i of a fused loop is ``x_i' = f_i(x_i, agg_i, y_r(t), d_i(t), p_i)``
with the neighbours' aggregate ``agg_i = sum_j a_ij msg_j(x_j, d_j)``
(`masndo.fast.compiled.program`), and its outputs ``y_i = g_i(...)`` of
the same arguments.  So the loop's Jacobians are

    A = blockdiag(df_i/dx_i) + (df_i/dagg_i) a_ij (dmsg_j/dx_j)
    B = blockdiag(df_i/dd_i) + (df_i/dagg_i) a_ij (dmsg_j/dd_j)
    C = blockdiag(dg_i/dx_i) + (dg_i/dagg_i) a_ij (dmsg_j/dx_j)
    D = blockdiag(dg_i/dd_i) + (dg_i/dagg_i) a_ij (dmsg_j/dd_j)

where the inputs ``d`` are the interconnect's ``<agent>_d{q}[l]``
(additive disturbance channels: the fused loop's own disturbances plus
these).  `JacobianProgram` differentiates a `GroupProgram`'s straight-line
lines in forward mode (one tangent line per nonzero partial, so no
expression swell; `SaturationSlope` is the saturation's derivative, 0/1
as `masndo.protocols.saturation` defines) and prints per-agent kernels
(numba, or numpy vectorised over points and agents for
``backend="numpy"``) that give each agent's blocks at many points in one
call.  `FusedJacobian` assembles them, with numpy over the graph's edges,
into dense ``(T, n, n)`` stacks, or scipy CSR matrices for large loops
(`SPARSE_FROM_AGENTS`), in the fused layout (`FusedLoop.state_labels`) or
the interconnect's order (`interconnect_labels`), for the graph active at
each time of a switching loop.

The leader signals and disturbances are evaluated in Python at each time
and passed in, so a generated module holds only the printed programs
(`module_source`) and needs no other masndo source.
"""

import weakref
from typing import TYPE_CHECKING, Any

import numpy as np
import scipy.sparse as sps
import sympy as sp

from masndo.blocks.signals import closed_loop_label, vec
from masndo.errors import DimensionError

if TYPE_CHECKING:
    from masndo.fast.fused import FusedLoop

__all__ = ["JacobianProgram", "FusedJacobian", "fused_jacobian",
           "jacobian_program", "module_source", "SPARSE_FROM_AGENTS"]

#: loops of more agents get scipy CSR matrices (`FusedJacobian.matrices`
#: with ``sparse=None``); below, dense arrays
SPARSE_FROM_AGENTS = 200

#: the independent variables of an agent: its state rows ("x"), the
#: neighbours' aggregates ("n") and the disturbance channels ("d")
_KINDS = {"state": "x", "nbr": "n", "dist": "d"}

#: the blocks per group: (name, sink set, variable kind)
BLOCKS = (("Fx", "f", "x"), ("Fn", "f", "n"), ("Fd", "f", "d"),
          ("Mx", "m", "x"), ("Md", "m", "d"),
          ("Yx", "y", "x"), ("Yn", "y", "n"), ("Yd", "y", "d"))


class JacobianProgram:
    """The forward-mode derivative of one `GroupProgram`.

    Attributes
    ----------
    program : GroupProgram
    lines : list of (Symbol, Expr)
        The values (every sink's lines) then the tangent lines, each
        after what it reads.
    entries : dict
        ``{block: [(row, col, expr)]}`` for the `BLOCKS` ("Fx": d dx_row /
        d x_col ...), nonzero entries only, `expr` a symbol of `lines` or
        a number.
    sizes : dict
        ``{"x": state rows, "n": message rows, "d": disturbance rows,
        "f": state rows, "m": message rows, "y": output rows}``.
    """

    def __init__(self, program):
        prog = self.program = program
        sinks = {"f": list(prog.derivative), "m": list(prog.message_sinks),
                 "y": list(prog.output_sinks)}
        self.sizes = {"x": prog.nstates, "n": prog.nmsg,
                      "d": prog.nplant, "f": prog.nstates,
                      "m": prog.nmsg, "y": len(prog.output_sinks)}
        values = prog.lines(sinks["m"] + sinks["f"] + sinks["y"])
        tangent = {}                      # symbol -> {(kind, col): expr}
        used = prog.reads(values)
        by_name = {str(s_): s_ for s_ in used}
        for name, kind, idx in prog.decode_inputs(used):
            if kind in _KINDS:
                tangent[by_name[name]] = {(_KINDS[kind], idx): sp.Integer(1)}
        lines = list(values)
        for name, expr in values:
            acc = {}
            for s in sorted(expr.free_symbols, key=str):
                ts = tangent.get(s)
                if not ts:
                    continue
                part = sp.diff(expr, s)
                if part == 0:
                    continue
                if not part.is_Atom and len(ts) > 1:   # computed once
                    sym = sp.Symbol(f"pd_{name}__{s}", real=True)
                    lines.append((sym, part))
                    part = sym
                for var, dv in ts.items():
                    acc[var] = acc.get(var, sp.Integer(0)) + part * dv
            own = {}
            for (kind, col), e in sorted(acc.items()):
                if e == 0:
                    continue
                if not e.is_Atom:
                    sym = sp.Symbol(f"td_{name}__{kind}{col}", real=True)
                    lines.append((sym, e))
                    e = sym
                own[kind, col] = e
            tangent[name] = own
        self.lines = lines
        self.entries = {}
        for block, of, kind in BLOCKS:
            self.entries[block] = [
                (r, col, e) for r, s_ in enumerate(sinks[of])
                for (k, col), e in sorted(tangent.get(s_, {}).items())
                if k == kind]
        self.message_lines = prog.lines(sinks["m"])
        self.outputs = sinks["y"]
        self._numpy = None

    def pattern(self, block):
        """The structural nonzeros of `block` (`BLOCKS`), bool (rows,
        cols)."""
        _, of, kind = next(b for b in BLOCKS if b[0] == block)
        out = np.zeros((self.sizes[of], self.sizes[kind]), dtype=bool)
        for r, c, _ in self.entries[block]:
            out[r, c] = True
        return out

    @property
    def numpy(self):
        """``(msg, local)`` of `numpy_source`, built on first use."""
        if self._numpy is None:
            ns = {}
            exec(compile(self.numpy_source(), "<masndo.fast.compiled."
                         "jacobian generated>", "exec"), ns)
            self._numpy = (ns["msg"], ns["local"])
        return self._numpy

    # -- printing -------------------------------------------------------------

    def numba_source(self, k):
        """``msg_{k}`` and ``local_{k}`` of group `k` as numba kernels
        (`module_source`)."""
        from masndo.fast.compiled.codegen import _code
        prog = self.program
        head = ["    T = Xs.shape[0]", "    for p in range(T):",
                "        for j in range(N):"]
        src = ["@nb.njit(cache=True)",
               f"def msg_{k}(Xs, leads, dists, deg, h, P, off, N, index, "
               f"msg):",
               f'    """Group {k}: the messages msg[p, :, index[j]] of its '
               f'agents at the points p."""'] + head
        used = prog.reads(self.message_lines,
                          [prog.nodes[s_] for s_ in prog.message_sinks])
        src += self._numba_loads(used)
        src += [f"            {n_} = {_code(e)}"
                for n_, e in self.message_lines]
        for r, s_ in enumerate(prog.message_sinks):
            src.append(f"            msg[p, {r}, index[j]] = "
                       f"{_code(prog.nodes[s_])}")
        names = ", ".join(b for b, _, _ in BLOCKS)
        src += ["", "", "@nb.njit(cache=True)",
                f"def local_{k}(Xs, leads, dists, agg, deg, h, P, off, N, "
                f"{names}, Yv):",
                f'    """Group {k}: each agent\'s Jacobian blocks (zeros '
                f'in, nonzeros written) and output values at the points '
                f'p."""'] + head
        src += self._numba_loads(prog.reads(self.lines))
        src += [f"            {n_} = {_code(e)}" for n_, e in self.lines]
        for block, _, _ in BLOCKS:
            for r, c, e in self.entries[block]:
                src.append(f"            {block}[p, j, {r}, {c}] = "
                           f"{_code(e)}")
        for r, s_ in enumerate(self.outputs):
            src.append(f"            Yv[p, j, {r}] = {s_}")
        return "\n".join(src) + "\n"

    def _numba_loads(self, used):
        fmt = {"state": "Xs[p, off + {} * N + j]", "param": "P[j, {}]",
               "nbr": "agg[p, {}, j]", "lead": "leads[p, {}, {}]",
               "deg": "deg[j]", "h": "h[j]", "dist": "dists[p, {}, j]"}
        return _loads(self.program, used, fmt, 12)

    def numpy_source(self):
        """``msg(...)`` and ``local(...)`` (the arguments of the numba
        kernels) as numpy code vectorised over the points and the group's
        agents (arrays (T, N))."""
        from masndo.fast.fused import _np_code
        prog = self.program
        src = ["import numpy", "", "",
               "def msg(Xs, leads, dists, deg, h, P, off, N, index, msg):"]
        used = prog.reads(self.message_lines,
                          [prog.nodes[s_] for s_ in prog.message_sinks])
        src += self._numpy_loads(used)
        src += [f"    {n_} = {_np_code(e)}" for n_, e in self.message_lines]
        for r, s_ in enumerate(prog.message_sinks):
            src.append(f"    msg[:, {r}, index] = "
                       f"{_np_code(prog.nodes[s_])}")
        names = ", ".join(b for b, _, _ in BLOCKS)
        src += ["", "", f"def local(Xs, leads, dists, agg, deg, h, P, off, "
                f"N, {names}, Yv):"]
        src += self._numpy_loads(prog.reads(self.lines))
        src += [f"    {n_} = {_np_code(e)}" for n_, e in self.lines]
        for block, _, _ in BLOCKS:
            for r, c, e in self.entries[block]:
                src.append(f"    {block}[:, :, {r}, {c}] = {_np_code(e)}")
        for r, s_ in enumerate(self.outputs):
            src.append(f"    Yv[:, :, {r}] = {s_}")
        return "\n".join(src) + "\n"

    def _numpy_loads(self, used):
        fmt = {"state": "Xs[:, off + {0} * N:off + {0} * N + N]",
               "param": "P[:, {}]", "nbr": "agg[:, {}, :]",
               "lead": "leads[:, {}, {}, None]", "deg": "deg", "h": "h",
               "dist": "dists[:, {}, :]"}
        return _loads(self.program, used, fmt, 4)


def _loads(program, used, fmt, indent):
    """Lines loading the input symbols `used`
    (`GroupProgram.decode_inputs`), each kind by its format in `fmt`."""
    out = []
    for name, kind, idx in program.decode_inputs(used):
        args = idx if isinstance(idx, tuple) else (idx,)
        out.append(f"{' ' * indent}{name} = {fmt[kind].format(*args)}")
    return out


#: the `JacobianProgram` of each (definition, message layout)
_PROGRAMS: "dict[tuple[Any, tuple[Any, ...]], JacobianProgram]" = {}


def jacobian_program(program):
    """The `JacobianProgram` of `program`, built once per definition and
    message layout (definitions are cached, `Protocol.definition`)."""
    key = (program.definition, tuple(program.messages))
    jp = _PROGRAMS.get(key)
    if jp is None:
        jp = _PROGRAMS[key] = JacobianProgram(program)
    return jp


#: the dense assembly on the numba backend (`FusedJacobian.matrices`),
#: printed into every module (so its text is in the module's hash)
ASSEMBLY = """
@nb.njit(cache=True)
def add_own(M, R, C, V):
    \"\"\"M[p, R[j, r], C[j, c]] += V[p, j, r, c]: the agents' own
    blocks.\"\"\"
    T, N, nr, nc = V.shape
    for p in range(T):
        for j in range(N):
            for r in range(nr):
                for c in range(nc):
                    M[p, R[j, r], C[j, c]] += V[p, j, r, c]


@nb.njit(cache=True)
def add_coupled(M, R, C, L, W, ia, jb, w):
    \"\"\"M[p, R[i, r], C[j, c]] += w_e sum_k L[p, i, r, k] W[p, j, k, c]
    over the edges e = (ia[e], jb[e]): the coupling through the
    neighbours' messages.\"\"\"
    T, _, nr, nk = L.shape
    nc = W.shape[3]
    for p in range(T):
        for e in range(ia.size):
            i, j, we = ia[e], jb[e], w[e]
            for r in range(nr):
                for k in range(nk):
                    a = we * L[p, i, r, k]
                    if a == 0.0:
                        continue
                    for c in range(nc):
                        M[p, R[i, r], C[j, c]] += a * W[p, j, k, c]
"""


def module_source(jprograms):
    """The numba module of a loop's groups' `JacobianProgram` (in
    `FusedLoop.groups` order): ``msg_k`` and ``local_k`` per group, and
    the dense assembly (`ASSEMBLY`)."""
    parts = ['"""Generated by masndo.fast.compiled.jacobian: do not '
             'edit."""', "import math", "", "import numpy as np",
             "import numba as nb", "", ""]
    for k, jp in enumerate(jprograms):
        parts += [jp.numba_source(k), ""]
    return "\n".join(parts + [ASSEMBLY]) + "\n"


class FusedJacobian:
    """The Jacobians of a `FusedLoop` (module docstring), on its backend.

    Attributes
    ----------
    fused : FusedLoop
    programs : list of JacobianProgram
    state_labels : list of str
        The interconnect's state order (agent by agent, each agent's rows
        as the fused layout's); ``order="interconnect"`` in `matrices`.
    input_labels : list of str
        The interconnect's inputs ``<agent>_d{q}[l]``.
    output_labels : list of str
        `FusedLoop.output_labels`.
    """

    def __init__(self, fused):
        self.fused = fused
        self.programs = [jacobian_program(g.program) for g in fused.groups]
        self.backend = fused.backend
        if self.backend == "numba":
            from masndo.fast.compiled.codegen import load_module
            self.module = load_module(module_source(self.programs))
            self._kernels = [(getattr(self.module, f"msg_{k}"),
                              getattr(self.module, f"local_{k}"))
                             for k in range(len(self.programs))]
        else:
            self._kernels = [jp.numpy for jp in self.programs]
        net = fused.network
        positions = fused._output_positions()
        self.ny = fused._yr_position + fused.m
        self.nu = 0
        # per agent: first row in the interconnect's state and input order
        xstart, ustart = {}, {}
        nx = 0
        group_of = {}
        for g in fused.groups:
            for j, i in enumerate(g.index):
                group_of[int(i)] = (g, j)
        self.state_labels, self.input_labels = [], []
        for i, name in enumerate(net.names):
            g, _ = group_of[i]
            xstart[i], ustart[i] = nx, self.nu
            nx += g.program.nstates
            self.nu += g.program.nplant
            self.state_labels += [f"{name}_{r}" for r in g.rows]
            self.input_labels += [closed_loop_label(name, v)
                                  for q in range(1, g.n + 1)
                                  for v in vec(f"d{q}", g.m)]
        self.nx = nx
        self.output_labels = fused.output_labels()
        self._index = []
        for g, off, pos in zip(fused.groups, fused._offsets, positions):
            ns, nm = g.program.nstates, g.program.nplant
            j = np.arange(g.N)
            fused_x = off + np.arange(ns)[None, :] * g.N + j[:, None]
            ic_x = np.array([xstart[int(i)] for i in g.index])[:, None] + \
                np.arange(ns)[None, :]
            u = np.array([ustart[int(i)] for i in g.index])[:, None] + \
                np.arange(nm)[None, :]
            self._index.append({"fused": fused_x, "interconnect": ic_x,
                                "u": u, "y": np.ascontiguousarray(pos.T)})
        # the interconnect's order of the fused layout's rows
        self.permutation = np.empty(self.nx, dtype=np.int64)
        for ix in self._index:
            self.permutation[ix["interconnect"].ravel()] = \
                ix["fused"].ravel()

    # -- the per-agent blocks ------------------------------------------------

    def blocks(self, ts, Xs, U=None):
        """Each group's per-agent blocks at the points ``(ts[p], Xs[p])``
        (fused layout, (T, nstates)), with the interconnect's inputs `U`
        (T, nu) added to the disturbances (zero by default), on the graph
        in use: ``[{block: (T, N, rows, cols), "Yv": (T, N, outputs)}]``
        and the leader signals (T, 3, k)."""
        fused = self.fused
        ts = np.ascontiguousarray(ts, dtype=float)
        Xs = np.ascontiguousarray(Xs, dtype=float)
        T = ts.size
        leads = np.ascontiguousarray(
            np.array([fused.leader_signals(t) for t in ts]).reshape(
                T, 3, -1))
        dists = []
        for g, ix in zip(fused.groups, self._index):
            d = np.array([g.disturbance(t) for t in ts]).reshape(
                T, g.program.nplant, g.N)
            if U is not None:
                d = d + np.asarray(U, dtype=float)[:, ix["u"].T]
            dists.append(np.ascontiguousarray(d))
        msg = np.zeros((T, fused.nmsg, fused.N))
        for (kmsg, _), g, off, d in zip(self._kernels, fused.groups,
                                        fused._offsets, dists):
            idx = np.asarray(g.index, dtype=np.int64)
            kmsg(Xs, leads, d, fused.deg[idx].astype(float),
                 fused.h[idx].astype(float), g.P, np.int64(off),
                 np.int64(g.N), idx, msg)
        # agg_i = sum_j a_ij msg_j at every point
        flat = msg.reshape(T * fused.nmsg, fused.N)
        agg = np.asarray((fused.A @ flat.T).T).reshape(T, fused.nmsg,
                                                        fused.N)
        out = []
        for (_, klocal), g, off, d, jp in zip(
                self._kernels, fused.groups, fused._offsets, dists,
                self.programs):
            idx = np.asarray(g.index, dtype=np.int64)
            sz = jp.sizes
            arrays = {b: np.zeros((T, g.N, sz[of], sz[kind]))
                      for b, of, kind in BLOCKS}
            arrays["Yv"] = np.zeros((T, g.N, sz["y"]))
            klocal(Xs, leads, d, np.ascontiguousarray(agg[:, :, idx]),
                   fused.deg[idx].astype(float), fused.h[idx].astype(float),
                   g.P, np.int64(off), np.int64(g.N),
                   *(arrays[b] for b, _, _ in BLOCKS), arrays["Yv"])
            out.append(arrays)
        return out, leads

    # -- assembly -------------------------------------------------------------

    def matrices(self, ts, Xs, U=None, order="fused", sparse=None,
                 graph=None, which="ABCD"):
        """``(A, B, C, D, Y)`` at the points ``(ts[p], Xs[p])``.

        Parameters
        ----------
        ts : array (T,)
        Xs : array (T, nstates)
            States in the fused layout.
        U : array (T, nu), optional
            The interconnect's inputs (`input_labels`), zero by default.
        order : {"fused", "interconnect"}
            The state order of A, B's rows and C's columns.
        sparse : bool, optional
            scipy CSR matrices (lists of T) instead of dense stacks; by
            default from `SPARSE_FROM_AGENTS` agents.
        graph : array of int (T,), optional
            A switching loop's graph at each point (the schedule's at
            each t by default, `Schedule.index_at`; a pinned
            `FusedLoop.segment`'s if one is in force).
        which : str
            The matrices to assemble (the others are None).

        Returns
        -------
        A, B, C, D : arrays (T, n, n), (T, n, nu), (T, ny, n), (T, ny, nu)
            Or lists of CSR matrices (`sparse`); None if not in `which`.
        Y : array (T, ny)
            The outputs at the points (`output_labels`).
        """
        fused = self.fused
        ts = np.atleast_1d(np.asarray(ts, dtype=float))
        Xs = np.asarray(Xs, dtype=float)
        if Xs.size != ts.size * fused.nstates or ts.ndim != 1:
            raise DimensionError(
                f"the states must be {ts.size} x {fused.nstates} numbers "
                f"(one state of the fused layout, `state_labels`, per "
                f"time), got shape {Xs.shape}")
        Xs = Xs.reshape(ts.size, fused.nstates)
        if sparse is None:
            sparse = fused.N > SPARSE_FROM_AGENTS
        if fused.schedule is None:
            return self._assemble(ts, Xs, U, order, sparse, which)
        if graph is None:
            pinned = fused._pinned
            graph = np.array([pinned if pinned is not None else
                              fused.schedule.index_at(t) for t in ts])
        graph = np.asarray(graph, dtype=int)
        parts = {}
        for gi in np.unique(graph):
            k = np.flatnonzero(graph == gi)
            with fused.segment(gi):
                parts[gi] = (k, self._assemble(
                    ts[k], Xs[k], None if U is None else
                    np.asarray(U)[k], order, sparse, which))
        res = [None] * 4
        Y = np.zeros((ts.size, self.ny))
        for k, mats in parts.values():
            for i, M in enumerate(mats[:4]):
                if M is None:
                    continue
                if res[i] is None:
                    res[i] = [None] * ts.size if sparse else np.zeros(
                        (ts.size,) + M.shape[1:])
                if sparse:
                    for a, b in zip(k, M):
                        res[i][a] = b
                else:
                    res[i][k] = M
            Y[k] = mats[4]
        return (*res, Y)

    def _assemble(self, ts, Xs, U, order, sparse, which="ABCD"):
        fused = self.fused
        T = ts.size
        blocks, leads = self.blocks(ts, Xs, U)
        rows = {"f": [ix[order] for ix in self._index],
                "x": [ix[order] for ix in self._index],
                "d": [ix["u"] for ix in self._index],
                "y": [ix["y"] for ix in self._index]}
        shapes = {"A": (self.nx, self.nx), "B": (self.nx, self.nu),
                  "C": (self.ny, self.nx), "D": (self.ny, self.nu)}
        # each matrix: its own blocks, and the coupling (left block, right
        # block) through the neighbours' messages
        terms = {"A": ("Fx", "Fn", "Mx"), "B": ("Fd", "Fn", "Md"),
                 "C": ("Yx", "Yn", "Mx"), "D": ("Yd", "Yn", "Md")}
        edges = self._edges()
        out = []
        for m in "ABCD":
            if m not in which:
                out.append(None)
                continue
            own, lb, rb = terms[m]
            r_of = "f" if m in "AB" else "y"
            c_of = "x" if m in "AC" else "d"
            if sparse or self.backend != "numba":
                pieces = []               # (rows, cols, values, pattern)
                for gk, jp in enumerate(self.programs):
                    pieces.append((rows[r_of][gk][:, :, None],
                                   rows[c_of][gk][:, None, :],
                                   blocks[gk][own], jp.pattern(own)))
                for ga, gb, ia, jb, w in edges:
                    val = (blocks[ga][lb][:, ia] * w[None, :, None, None]) \
                        @ blocks[gb][rb][:, jb]
                    pattern = (self.programs[ga].pattern(lb).astype(int) @
                               self.programs[gb].pattern(rb)) > 0
                    pieces.append((rows[r_of][ga][ia][:, :, None],
                                   rows[c_of][gb][jb][:, None, :], val,
                                   pattern))
                out.append(_sparse(pieces, T, shapes[m]) if sparse else
                           _dense(pieces, T, shapes[m]))
                continue
            M = np.zeros((T,) + shapes[m])
            for gk in range(len(fused.groups)):
                self.module.add_own(M, rows[r_of][gk], rows[c_of][gk],
                                    blocks[gk][own])
            for ga, gb, ia, jb, w in edges:
                self.module.add_coupled(M, rows[r_of][ga], rows[c_of][gb],
                                        blocks[ga][lb], blocks[gb][rb], ia,
                                        jb, w)
            out.append(M)
        Y = np.zeros((T, self.ny))
        for gk, ix in enumerate(self._index):
            Y[:, ix["y"]] = blocks[gk]["Yv"]
        Y[:, fused._yr_position:] = leads[:, 0, :fused.m]
        return (*out, Y)

    def _edges(self):
        """The graph's edges in use, by pair of groups: ``[(group a,
        group b, local agent of a, local agent of b, a_ij)]``."""
        fused = self.fused
        where = np.zeros((2, fused.N), dtype=np.int64)
        for gk, g in enumerate(fused.groups):
            where[0, g.index] = gk
            where[1, g.index] = np.arange(g.N)
        A = fused.A                       # the union's pattern: weight 0
        erow = np.repeat(np.arange(fused.N), np.diff(A.indptr))  # where a
        keep = A.data != 0                # graph has no such edge
        erow, ecol = erow[keep], A.indices[keep]
        ew = A.data[keep].astype(float)
        out = []
        G = len(fused.groups)
        for ga in range(G):
            for gb in range(G):
                sel = (where[0, erow] == ga) & (where[0, ecol] == gb)
                if np.any(sel):
                    out.append((ga, gb, where[1, erow[sel]],
                                where[1, ecol[sel]],
                                np.ascontiguousarray(ew[sel])))
        return out


def _dense(pieces, T, shape):
    M = np.zeros((T,) + shape)
    for R, C, V, _ in pieces:       # no two entries of a piece share a
        M[:, R, C] += V             # place
    return M


def _sparse(pieces, T, shape):
    """CSR matrices of the pieces' structural nonzeros (their programs'
    `JacobianProgram.pattern`: the same pattern at every point)."""
    sel = [np.broadcast_to(P, V.shape[1:]) for _, _, V, P in pieces]
    r = np.concatenate([np.broadcast_to(R, V.shape[1:])[s]
                        for (R, _, V, _), s in zip(pieces, sel)])
    c = np.concatenate([np.broadcast_to(C, V.shape[1:])[s]
                        for (_, C, V, _), s in zip(pieces, sel)])
    return [sps.csr_matrix((np.concatenate(
        [V[p][s] for (_, _, V, _), s in zip(pieces, sel)]), (r, c)),
        shape=shape) for p in range(T)]


#: the `FusedJacobian` of each fused loop, kept with it
_LOOPS: "weakref.WeakKeyDictionary[FusedLoop, FusedJacobian]" = \
    weakref.WeakKeyDictionary()


def fused_jacobian(fused):
    """The `FusedJacobian` of `fused`, built on first use and kept with
    it."""
    fj = _LOOPS.get(fused)
    if fj is None:
        fj = _LOOPS[fused] = FusedJacobian(fused)
    return fj
