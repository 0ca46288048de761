"""The sampled loop compiled: every sample step of `masndo.loop.sampled` as
generated numba code.

`CompiledSampledLoop(network, h, substeps)` runs the same samples as the
block path (`Network.sampled_loop(h, substeps)` simulated by
`masndo.simulate`), for networks of native plants with linear observer
gains (the networks `masndo.fast.fused.FusedLoop` takes) on a fixed
graph, with ideal or imperfect communication
(`masndo.loop.communication`).  At each sample ``t_k = k h``, as
python-control's discrete interconnect does:

1. every block's output at ``t_k`` from the states at ``t_k`` and the
   inputs at ``t_k``: the messages first, then the senders and channels
   (``channels``: the trigger, the delay queues, the seeded losses and
   noise of `masndo.loop.communication`, drawn for the whole run before it
   starts) give what each receiver reads, then each agent's straight-line
   code (`masndo.fast.compiled.program.GroupProgram`), the leader and the
   disturbances sampled at ``t_k`` (plus the loop's inputs ``U`` at
   ``t_k``);
2. every state updated from the inputs held at their ``t_k`` values
   (`masndo.blocks.discretize`): a linear block (the DSC filters) by its
   exact zero-order hold ``x_{k+1} = Ad x_k + Bd u_k`` (``Ad, Bd`` from
   ``control.sample_system(..., 'zoh')`` per agent, computed once in
   numpy; an affine term, as an observer's ``-L p`` on a linear model, is
   one more input held at 1), the observers and the plant by ``substeps``
   classical RK4 steps
   of ``h / substeps`` whose right-hand side reads the block's own states
   and the held inputs only (the plant's ``DeltaF`` follows its state, its
   input ``u`` and disturbance ``d`` are held).

The run starts from `CompiledSampledLoop.initial_state` (the fused loop's
consistent initial state, the receivers reading sample 0's noise when the
messages are noisy), or `X0` in the interconnect's order.

Each stateful block's update is printed here from the definition (its
derivative with its own states as the stage variables and every other
signal held); the program's common subexpressions over the whole agent
cannot serve, since they mix the held signals with the states.

The result is a `masndo.loop.simulate.SimulationResult` named as the
block path's (outputs, states in the interconnect's order, the senders'
and channels' included, inputs), with ``messages`` counted from the same
states; ``settings["engine"]`` is ``"compiled"``.  `unsupported` says what
this engine does not run (FMU or swapped plants, nonlinear observer
gains, models with events, a switching graph): `masndo.simulate` then
runs the blocks (the loop's ``engine`` "auto") or refuses ("fused").
"""

import time as _time

import numpy as np
import sympy as sp

from masndo.errors import SettingsError, SimulationError

__all__ = ["CompiledSampledLoop", "unsupported", "module_source"]


# -- what the engine runs ------------------------------------------------------

def unsupported(network, communication=None):
    """The reasons this engine cannot run `network` sampled with
    `communication` (empty if it can), each naming the agent or setting;
    every `Communication` is compiled, so only the network's own reasons
    appear."""
    from masndo.blocks.ndo import LinearGain
    from masndo.fast import compiled as _compiled
    out = []
    if not _compiled.available():
        out.append("numba does not import here")
    if getattr(network, "schedule", None) is not None:
        out.append("a switching graph runs on the block path only")
    for nm, ag in zip(network.names, network.agents):
        if ag.plant is not None:
            out.append(f"agent {nm} has a swapped plant (FMU or other "
                       f"system)")
        if network.use_ndo and not all(isinstance(g, LinearGain)
                                       for g in ag.ndo):
            out.append(f"agent {nm} has a nonlinear NDO gain")
        if ag.plant is None and ag.model.has_events:
            out.append(f"agent {nm}'s model {ag.model.name!r} has events "
                       f"(sign/Piecewise terms)")
    return out


# -- the updates of one group, from its definition ------------------------------

def _stage(prefix, r):
    return sp.Symbol(f"{prefix}_{r}", real=True)


class _Update:
    """One stateful block of a group: its state rows, and either its
    continuous ``(A, B)`` as expressions of the parameters (``zoh``) or
    its derivative over stage variables (``rk4``).

    Attributes
    ----------
    name : str
    kind : {'zoh', 'rk4'}
    rows : list of int
        Rows of the group's state block.
    stage : list of Symbol
        (rk4) the stage variables, one per row.
    exprs : list of Expr
        (rk4) the derivative, one per row, in the stage variables and
        held signals.
    inputs : list of Symbol
        (zoh) the held signals ``u`` of ``Bd u`` (the number 1 last for
        a block with an affine term: its column of ``B`` is that term).
    A, B : sympy.Matrix
        (zoh) the continuous matrices, in parameters only.
    """

    def __init__(self, name, kind, rows, stage=(), exprs=(), inputs=(),
                 A=None, B=None):
        self.name, self.kind, self.rows = name, kind, list(rows)
        self.stage, self.exprs = list(stage), list(exprs)
        self.inputs, self.A, self.B = list(inputs), A, B


def _constant(sym):
    """Parameters and graph constants: not signals."""
    name = str(sym)
    return name.startswith("p_") or name in ("deg_i", "h_i")


def group_updates(prog):
    """The `_Update` of every stateful block of `prog` (a `GroupProgram`):
    the plant first, then the controller's blocks in block order."""
    d = prog.definition
    a = d.symbols
    n, m = prog.n, prog.m
    model = a.model.symbolic
    x = [sp.Symbol(f"x_{r}", real=True) for r in range(prog.nplant)]
    sx = [_stage("sx", r) for r in range(prog.nplant)]
    to_stage = dict(zip(x, sx))
    u = prog.signals["u"]
    exprs = []
    for q in range(1, n + 1):
        nxt = sp.Matrix(x[q * m:(q + 1) * m] if q < n else u)
        rhs = sp.Matrix(model["F"][q - 1]).applyfunc(prog._sub) + \
            sp.Matrix(model["G"][q - 1]).applyfunc(prog._sub) * nxt
        for l in range(m):
            r = (q - 1) * m + l
            e = rhs[l] + prog._sub(model["DeltaF"][q - 1][l]) + prog.dist[r]
            exprs.append(e.xreplace(to_stage))
    out = [_Update("plant", "rk4", range(prog.nplant), sx, exprs)]
    r0 = prog.nplant
    for b in d.blocks:
        if not b.states:
            continue
        own = [sym for syms, _ in b.states.values() for sym in syms]
        rows = list(range(r0, r0 + len(own)))
        r0 += len(own)
        q = [sp.Symbol(f"q_{r - prog.nplant}", real=True) for r in rows]
        der = [prog._sub(e) for _, dv in b.states.values()
               for e in sp.Matrix(dv)]
        outs = [prog._sub(e) for M in b.outputs.values()
                for e in sp.Matrix(M)]
        published = {t for sig in b.outputs for t in prog.signals[sig]}
        if any(published & e.free_symbols for e in der):
            from masndo.errors import ProtocolError
            raise ProtocolError(
                f"block {b.name!r}: its state derivative reads its own "
                f"outputs; the compiled sampled loop needs it in the "
                f"block's states and inputs")
        held = sorted({s_ for e in der + outs for s_ in e.free_symbols
                       if s_ not in q and not _constant(s_)}, key=str)
        if _linear(der + outs, q + held):
            D = sp.Matrix(der)
            ins = [s_ for s_ in held if any(D.diff(s_))]
            B = D.jacobian(ins) if ins else sp.zeros(len(q), 0)
            # an affine term (e.g. an observer's -L p of a linear model)
            # is an input held at 1: exact under the hold as well
            c = D.xreplace({s_: 0 for s_ in q + held})
            if any(sp.simplify(e) != 0 for e in c):
                ins, B = ins + [sp.Integer(1)], B.row_join(c)
            out.append(_Update(b.name, "zoh", rows, inputs=ins,
                               A=D.jacobian(q), B=B))
        else:
            st = [_stage("sq", r - prog.nplant) for r in rows]
            sub = dict(zip(q, st))
            out.append(_Update(b.name, "rk4", rows, st,
                               [e.xreplace(sub) for e in der]))
    return out


def _linear(exprs, v):
    """As `masndo.blocks.generated.GeneratedBlock.linear`: affine in `v`
    with Jacobians free of `v` (so `masndo.blocks.discretize` samples the
    block exactly)."""
    if not all(e.is_polynomial(*v) for e in exprs):
        return False
    J = sp.Matrix(exprs).jacobian(v) if v else sp.zeros(0, 0)
    return not any(J.has(s_) for s_ in v)


def zoh_matrices(update, P, deg, hp, h):
    """``(Ad, Bd)`` of a ``zoh`` update for each agent, shapes (N, k, k)
    and (N, k, inputs): ``control.sample_system(ss(A, B, ..), h, 'zoh')``
    at each agent's parameters `P` (N, nparams), degree and pinning."""
    import control as ct
    psyms = [sp.Symbol(f"p_{k}", real=True) for k in range(P.shape[1])]
    args = psyms + [sp.Symbol("deg_i", real=True),
                    sp.Symbol("h_i", real=True)]
    fa = sp.lambdify(args, update.A, modules="numpy")
    fb = sp.lambdify(args, update.B, modules="numpy")
    k, nu = update.A.shape[0], update.B.shape[1]
    Ad = np.empty((P.shape[0], k, k))
    Bd = np.empty((P.shape[0], k, max(nu, 1)))
    done = {}                   # agents with the same values: once
    for j in range(P.shape[0]):
        vals = list(P[j]) + [deg[j], hp[j]]
        key = tuple(vals)
        if key in done:
            Ad[j], Bd[j] = Ad[done[key]], Bd[done[key]]
            continue
        done[key] = j
        A = np.asarray(fa(*vals), dtype=float).reshape(k, k)
        B = np.asarray(fb(*vals), dtype=float).reshape(k, nu)
        if nu:
            d = ct.sample_system(ct.ss(A, B, np.zeros((1, k)),
                                       np.zeros((1, nu))), h, method="zoh")
            Ad[j], Bd[j, :, :nu] = np.asarray(d.A), np.asarray(d.B)
        else:
            from scipy.linalg import expm
            Ad[j], Bd[j] = expm(A * h), 0.0
    return Ad, Bd


# -- printing ------------------------------------------------------------------

_LOADS = {"state": "X[off + {} * N + j]", "param": "P[j, {}]",
          "nbr": "agg[{}]", "lead": "lead[{}, {}]", "deg": "deg[i]",
          "h": "h[i]", "dist": "dist[{}]"}


def _code(expr):
    from masndo.fast.compiled.codegen import _code as code
    return code(expr)


def _loads(prog, used, pad):
    out = []
    for name, kind, idx in prog.decode_inputs(used):
        args = idx if isinstance(idx, tuple) else (idx,)
        out.append(f"{pad}{name} = {_LOADS[kind].format(*args)}")
    return out


def _inputs(prog, syms):
    """The input symbols among `syms` (loads, not nodes nor stages)."""
    keep = set()
    for s_ in syms:
        name = str(s_)
        if s_ in prog.nodes:
            continue
        if name.split("_")[0] in ("x", "q", "p", "nb", "d", "ld") or \
                name in ("deg_i", "h_i"):
            keep.add(s_)
    return keep


def _rk4(u, k, pad):
    """The RK4 substeps of update `u` (its rows ``y``), as
    `masndo.blocks.discretize.rk4_step` computes them."""
    reps, red = sp.cse(u.exprs, symbols=sp.numbered_symbols(f"c{k}_"))
    rows = range(len(u.rows))
    y = [f"y{k}_{r}" for r in rows]
    src = [f"{pad}{y[r]} = X[off + {u.rows[r]} * N + j]" for r in rows]
    src.append(f"{pad}for _s in range(substeps):")
    p2 = pad + "    "
    starts = [None, "{y} + hd / 2 * {k}", "{y} + hd / 2 * {k}",
              "{y} + hd * {k}"]
    for st in range(4):
        for r in rows:
            val = y[r] if st == 0 else starts[st].format(
                y=y[r], k=f"k{st}_{k}_{r}")
            src.append(f"{p2}{u.stage[r]} = {val}")
        src += [f"{p2}{name} = {_code(e)}" for name, e in reps]
        src += [f"{p2}k{st + 1}_{k}_{r} = {_code(red[r])}" for r in rows]
    for r in rows:
        src.append(f"{p2}{y[r]} = {y[r]} + hd / 6 * (k1_{k}_{r} + 2 * "
                   f"k2_{k}_{r} + 2 * k3_{k}_{r} + k4_{k}_{r})")
    src += [f"{pad}Xn[off + {u.rows[r]} * N + j] = {y[r]}" for r in rows]
    return src


def _zoh(u, z, pad):
    """``x_{k+1} = Ad x_k + Bd u_k`` of update `u`, its matrices the z-th
    pair of the group's tuple."""
    src = []
    A, B = f"g[{_FIXED + 2 * z}]", f"g[{_FIXED + 2 * z + 1}]"
    n = len(u.rows)
    for a in range(n):
        terms = [f"{A}[j, {a}, {c}] * X[off + {u.rows[c]} * N + j]"
                 for c in range(n)]
        terms += [f"{B}[j, {a}, {c}] * {s_}" for c, s_ in
                  enumerate(u.inputs)]
        src.append(f"{pad}Xn[off + {u.rows[a]} * N + j] = " +
                   " + ".join(terms))
    return src


#: entries of a group's tuple before its zero-order-hold matrices
_FIXED = 9


def group_source(prog, updates, k):
    """The numba kernels of group `k`: ``sphase1_k`` (the messages at
    ``t_k``) and ``sstep_k`` (the outputs at ``t_k`` and the next
    state)."""
    deco = "@nb.njit(cache=True)"
    l1 = prog.lines(prog.message_sinks)
    used1 = prog.reads(l1, [prog.nodes[s_] for s_ in prog.message_sinks])
    src = [deco, f"def sphase1_{k}(X, msg, deg, h, lead, g):",
           f'    """Group {k}: every agent\'s messages at t_k."""',
           "    index, off, P = g[0], g[1], g[2]",
           "    N = index.size",
           "    for j in range(N):",
           "        i = index[j]"]
    src += _loads(prog, used1, " " * 8)
    src += [f"        {name} = {_code(e)}" for name, e in l1]
    for r, s_ in enumerate(prog.message_sinks):
        src.append(f"        msg[{r}, i] = {_code(prog.nodes[s_])}")
    src += ["", ""]
    # the held signals the updates read, then the outputs
    stages = {s_ for u in updates for s_ in u.stage}
    free = set()
    for u in updates:
        for e in u.exprs:
            free |= e.free_symbols
        free |= set(u.inputs)
        free |= set(u.A.free_symbols if u.A is not None else ())
    free -= stages
    held = sorted((s_ for s_ in free if s_ in prog.nodes), key=str)
    done = set()
    l2 = prog.lines(held, done)
    l3 = prog.lines(prog.output_sinks, done)
    zoh_rows = [r for u in updates if u.kind == "zoh" for r in u.rows]
    used2 = _inputs(prog, prog.reads(l2, list(free)) | {
        sp.Symbol(f"q_{r - prog.nplant}", real=True) for r in zoh_rows})
    used3 = _inputs(prog, prog.reads(
        l3, [prog.nodes[s_] for s_ in prog.output_sinks])) - used2
    nm = prog.nplant
    src += [deco,
            f"def sstep_{k}(t, X, Xn, Y, want_y, msg, recv, indptr, data, "
            f"deg, h, lead, uk, hd, substeps, g):",
            f'    """Group {k}: the outputs at t_k into Y[pos[j]] (if '
            f'want_y) and the states at t_k+1 into Xn."""',
            "    index, off, P, damp, dfreq, dphase, doff, pos, uoff = (",
            "        g[0], g[1], g[2], g[3], g[4], g[5], g[6], g[7], g[8])",
            "    N = index.size",
            "    K = damp.shape[2]",
            "    R = msg.shape[0]",
            "    agg = np.empty(max(R, 1))",
            f"    dist = np.empty({max(nm, 1)})",
            "    for j in range(N):",
            "        i = index[j]",
            "        for r in range(R):",
            "            agg[r] = 0.0",
            "        # sum_j a_ij msg_j as received (`channels`)",
            "        for kk in range(indptr[i], indptr[i + 1]):",
            "            wt = data[kk]",
            "            for r in range(R):",
            "                agg[r] += wt * recv[r, kk]",
            "        # the disturbances at t_k and the loop's inputs",
            f"        for r in range({nm}):",
            "            acc = doff[j, r]",
            "            for kk in range(K):",
            "                acc += damp[j, r, kk] * np.sin(",
            "                    dfreq[j, r, kk] * t + dphase[j, r, kk])",
            "            dist[r] = acc + uk[uoff[j] + r]"]
    pad = " " * 8
    src += _loads(prog, used2, pad)
    src += [f"{pad}{name} = {_code(e)}" for name, e in l2]
    z = 0
    for b, u in enumerate(updates):
        src.append(f"{pad}# {u.name}: " + (
            "exact zero-order hold" if u.kind == "zoh" else
            "RK4 substeps, inputs held"))
        if u.kind == "zoh":
            src += _zoh(u, z, pad)
            z += 1
        else:
            src += _rk4(u, b, pad)
    src += [f"{pad}if not want_y:", f"{pad}    continue"]
    src += _loads(prog, used3, pad)
    src += [f"{pad}{name} = {_code(e)}" for name, e in l3]
    for r, s_ in enumerate(prog.output_sinks):
        src.append(f"{pad}Y[pos[j, {r}]] = {_code(prog.nodes[s_])}")
    return "\n".join(src) + "\n"


#: The senders and channels of `masndo.loop.communication` at sample k
#: (the same rules as its blocks; `Z` their states in the interconnect's
#: layout, `recv[:, kk]` what the receiver of CSR entry kk reads).
CHANNELS = '''@nb.njit(cache=True)
def channels(k, msg, recv, Z, Zn, comm):
    """Senders and channels at sample k: what each receiver reads into
    recv, their next states into Zn."""
    (s_agent, s_M, s_rows, s_off, trig, rel, e_kk, e_s, e_off, e_d,
     lost, noise, tx, fire) = comm
    has_trig = trig >= 0.0
    lossy = lost.shape[0] > 0
    noisy = noise.shape[0] > 0
    for js in range(s_agent.size):
        a = s_agent[js]
        M = s_M[js]
        o = s_off[js]
        send = True
        if has_trig and k > 0:
            dmax = 0.0
            mmax = 0.0
            for c in range(M):
                v = msg[s_rows[js, c], a]
                dmax = max(dmax, abs(v - Z[o + c]))
                mmax = max(mmax, abs(v))
            send = dmax > trig + rel * mmax
        for c in range(M):
            tx[js, c] = msg[s_rows[js, c], a] if send else Z[o + c]
        fire[js] = 1.0 if send else 0.0
        if has_trig:
            for c in range(M):
                Zn[o + c] = tx[js, c]
            Zn[o + M] = Z[o + M] + fire[js]
    r = np.empty(max(s_rows.shape[1], 1))
    for e in range(e_kk.size):
        js = e_s[e]
        M = s_M[js]
        d = e_d[e]
        o = e_off[e]
        H0 = o + d * (M + 1)
        got = 0.0
        if k == 0:
            for c in range(M):
                r[c] = tx[js, c]
            got = 1.0 if d == 0 else 0.0
        else:
            flag = fire[js] if d == 0 else Z[o + M]
            if flag > 0.5 and not (lossy and lost[e, k]):
                for c in range(M):
                    r[c] = tx[js, c] if d == 0 else Z[o + c]
                got = 1.0
            else:
                for c in range(M):
                    r[c] = Z[H0 + c]
        kk = e_kk[e]
        for c in range(M):
            if noisy:
                recv[s_rows[js, c], kk] = r[c] + noise[e, k, c]
            else:
                recv[s_rows[js, c], kk] = r[c]
        if d > 0:
            W = M + 1
            for q in range(d - 1):
                for c in range(W):
                    if k == 0:
                        Zn[o + q * W + c] = tx[js, c] if c < M else 0.0
                    else:
                        Zn[o + q * W + c] = Z[o + (q + 1) * W + c]
            for c in range(M):
                Zn[o + (d - 1) * W + c] = tx[js, c]
            Zn[o + (d - 1) * W + M] = fire[js]
        for c in range(M):
            Zn[H0 + c] = r[c]
        Zn[H0 + M] = Z[H0 + M] + got
'''


class _Channels:
    """The senders and channels of `communication` on `network` for a run
    of `samples` + 1 samples (`masndo.loop.communication`): the argument
    tuple of ``channels``, the labels of their states per agent (the
    interconnect's) and the message counts of a run.

    The edges are the pairs (receiver i, sender j != i) of i's
    neighbours, for a receiver whose blocks read neighbour signals; a
    sender's message is every signal a receiver reads from it, in
    `masndo.loop.communication.message_edges` order.  Without
    communication (or an ideal one) there are none."""

    def __init__(self, network, communication, fused, h, samples):
        from masndo.blocks.signals import block_name
        from masndo.loop.communication import (loss_draws, noise_sequence,
                                               _signal_key)
        names = list(network.names)
        N = len(names)
        reads, offsets = {}, {}
        for g in fused.groups:
            d = g.program.definition
            sigs = set()
            for b in d.blocks:
                for vec in b.inputs:
                    info = d.symbols.info[vec[0]]
                    if info.kind == "neighbours":
                        sigs |= {f"{info.signal}[{l}]"
                                 for l in range(len(vec))}
            for i in g.index:
                reads[int(i)] = sigs
            for name, off, size in g.program.messages:
                offsets[name] = off
        top = network.topology
        edges = sorted((i, names.index(nm)) for i in range(N)
                       for nm in top.neighbours(i)
                       if nm != names[i] and reads[i])
        messages = {}
        for i, j in edges:
            messages.setdefault(j, set()).update(reads[i])
        messages = {j: sorted(v, key=_signal_key)
                    for j, v in messages.items()}
        self.edges, self.messages = edges, messages
        self.ideal = communication is None or communication.ideal
        self.labels = {nm: [] for nm in names}
        self.senders = sorted(messages)
        self.trigger = not self.ideal and communication.trigger is not None
        if self.ideal:
            self.comm = _empty_comm()
            self.nz = 0
            self.sender_state, self.channel_state = {}, []
            return
        c = communication
        D = c.delays(top)
        Mmax = max(len(v) for v in messages.values())
        sidx = {j: k for k, j in enumerate(self.senders)}
        rows = np.zeros((len(self.senders), Mmax), dtype=np.int64)
        for j, k in sidx.items():
            for col, sig in enumerate(messages[j]):
                base, l = sig[:-1].split("[")
                rows[k, col] = offsets[base] + int(l)
        # the states, agent by agent: its sender, then its channels
        z = 0
        s_off = np.full(len(self.senders), -1, dtype=np.int64)
        e_off = np.zeros(len(edges), dtype=np.int64)
        self.sender_state, self.channel_state = {}, []
        for i, name in enumerate(names):
            if i in sidx and self.trigger:
                M = len(messages[i])
                s_off[sidx[i]] = z
                blk = block_name(name, "sender")
                self.labels[name] += [f"{blk}_m_last[{k}]" for k in
                                      range(M)] + [f"{blk}_sent[0]"]
                self.sender_state[name] = z + M
                z += M + 1
            for e, (r_, j) in enumerate(edges):
                if r_ != i:
                    continue
                msg, dly = messages[j], int(D[i, j])
                blk = block_name(name, f"channel_{names[j]}")
                states = [f"q{q}_{lab}" for q in range(dly)
                          for lab in [*msg, "sent[0]"]] + \
                    [f"held_{lab}" for lab in msg] + ["delivered[0]"]
                self.labels[name] += [f"{blk}_{st}" for st in states]
                e_off[e] = z
                z += len(states)
                self.channel_state.append(z - 1)
        self.nz = z
        A = fused.A
        pos = {}
        for i in range(N):
            for kk in range(A.indptr[i], A.indptr[i + 1]):
                pos[(i, int(A.indices[kk]))] = kk
        K = samples + 1
        lost = np.zeros((len(edges) if c.loss > 0 else 0, K), dtype=bool)
        noise = np.zeros((len(edges) if c.noise > 0 else 0, K, Mmax))
        for e, (i, j) in enumerate(edges):
            M = len(messages[j])
            if c.loss > 0:
                lost[e] = loss_draws(c.seed, i, j, K) < c.loss
            if c.noise > 0:
                noise[e, :, :M] = noise_sequence(
                    c.seed, i, j, K, M, c.noise, c.noise_bandwidth, h)
        self.comm = (
            np.array(self.senders, dtype=np.int64),
            np.array([len(messages[j]) for j in self.senders],
                     dtype=np.int64), rows, s_off,
            float(c.trigger) if self.trigger else -1.0,
            float(c.trigger_rel),
            np.array([pos[e] for e in edges], dtype=np.int64),
            np.array([sidx[j] for _, j in edges], dtype=np.int64), e_off,
            np.array([int(D[i, j]) for i, j in edges], dtype=np.int64),
            lost, noise, np.zeros((len(self.senders), Mmax)),
            np.zeros(len(self.senders)))

    def noise_at_start(self, fused):
        """The noise the receivers add to the aggregates ``sum_j a_ij
        msg_j`` at sample 0, (messages, N); None without noise."""
        if self.ideal or self.comm[11].shape[0] == 0:
            return None
        rows, e_kk, e_s, noise = (self.comm[2], self.comm[6], self.comm[7],
                                  self.comm[11])
        out = np.zeros((fused.nmsg, fused.N))
        M = self.comm[1]
        for e, (i, _) in enumerate(self.edges):
            w = fused.A.data[e_kk[e]]
            js = e_s[e]
            for c in range(M[js]):
                out[rows[js, c], i] += w * noise[e, 0, c]
        return out

    def message_counts(self, network, z, samples):
        """`masndo.loop.communication.message_counts` from the channels'
        states `z` after `samples` sample steps."""
        names = list(network.names)
        by_agent = {nm: 0 for nm in names}
        for j in self.senders:
            nm = names[j]
            by_agent[nm] = int(round(z[self.sender_state[nm]])) if \
                self.trigger else int(samples)
        delivered = len(self.edges) * int(samples) if self.ideal else \
            sum(int(round(z[k])) for k in self.channel_state)
        return {"sent": sum(by_agent.values()),
                "possible": len(self.senders) * int(samples),
                "delivered": delivered, "by_agent": by_agent,
                "edges": len(self.edges), "samples": int(samples)}


def _initial_state(fused, noise):
    """`FusedLoop.initial_state` with the receivers' aggregates read
    with `noise` added (`_Channels.noise_at_start`)."""
    f = fused
    X = np.zeros(f.nstates)
    for g, o in zip(f.groups, f._offsets):
        plant = np.stack([f.network.agents[i].x0 for i in g.index]).T
        X[o:o + g.program.nplant * g.N] = plant.reshape(-1)
    lead = f.leader_signals(0.0)
    passes = 2 + max(len(g.program.initial_sinks) for g in f.groups)
    for _ in range(passes):
        _, agg = f._messages(X, lead)
        agg = agg + noise
        new = X.copy()
        for g, o in zip(f.groups, f._offsets):
            idx = g.index
            g.numpy.initial(X, o, g.N, new, agg[:, idx], g.disturbance(0.0),
                            f.deg[idx], f.h[idx], lead, g.PT)
        if np.array_equal(new, X):
            return X
        X = new
    raise SimulationError("the initial values of the block states did not "
                          "settle (`FusedLoop.initial_state`)")


def _empty_comm():
    """The ``channels`` arguments of ideal messages (no sender, no
    channel)."""
    i0 = np.zeros(0, dtype=np.int64)
    return (i0, i0, np.zeros((0, 1), dtype=np.int64), i0, -1.0, 0.0, i0,
            i0, i0, i0, np.zeros((0, 1), dtype=bool), np.zeros((0, 1, 1)),
            np.zeros((0, 1)), np.zeros(0))


def module_source(programs, updates):
    """The module of a sampled loop whose groups have `programs` and
    `updates` (`group_updates`): the kernels of every group and
    ``run(args, X0, tk, U, every, ny, yr_at, max_state, hd, substeps, Ys,
    Xs) -> (status, k)``, every sample of the run (status 1: the state at
    sample k is non-finite or beyond `max_state`; 0: all ran)."""
    parts = ['"""Generated by masndo.fast.compiled.sampled: do not edit."""',
             "import math", "", "import numpy as np", "import numba as nb",
             "", "from masndo.fast.compiled.runtime import leader", "", "",
             CHANNELS, ""]
    for k, (prog, ups) in enumerate(zip(programs, updates)):
        parts += [group_source(prog, ups, k), ""]
    G = len(programs)
    groups = ", ".join(f"g{k}" for k in range(G))
    body = ["@nb.njit(cache=True)",
            "def run(args, X0, tk, U, every, ny, yr_at, max_state, hd, "
            "substeps, Ys, Xs, comm, Z0, Zs):",
            f"    msg, indptr, indices, data, deg, h, lr, lw, lp, lo, "
            f"{groups}{',' if G == 1 else ''} = args",
            "    X = X0.copy()",
            "    Xn = np.empty_like(X)",
            "    Z = Z0.copy()",
            "    Zn = Z0.copy()",
            "    recv = np.empty((msg.shape[0], indices.size))",
            "    Y = np.empty(ny)",
            "    for k in range(tk.size):",
            "        t = tk[k]",
            "        for r in range(X.size):",
            "            if not (np.isfinite(X[r]) and "
            "abs(X[r]) <= max_state):",
            "                return 1, k",
            "        for r in range(Z.size):",
            "            if not (np.isfinite(Z[r]) and "
            "abs(Z[r]) <= max_state):",
            "                return 1, k",
            "        lead = leader(t, lr, lw, lp, lo)"]
    body += [f"        sphase1_{k}(X, msg, deg, h, lead, g{k})"
             for k in range(G)]
    body += ["        want_y = k % every == 0",
             "        uk = U[:, k]"]
    body += ["        for kk in range(indices.size):   # ideal messages",
             "            for r in range(msg.shape[0]):",
             "                recv[r, kk] = msg[r, indices[kk]]",
             "        channels(k, msg, recv, Z, Zn, comm)"]
    body += [f"        sstep_{k}(t, X, Xn, Y, want_y, msg, recv, indptr, "
             f"data, deg, h, lead, uk, hd, substeps, g{k})"
             for k in range(G)]
    body += ["        if want_y:",
             "            for l in range(ny - yr_at):      # y_r (not v0)",
             "                Y[yr_at + l] = lead[0, l]",
             "            c = k // every",
             "            Ys[:, c] = Y",
             "            Xs[:, c] = X",
             "            Zs[:, c] = Z",
             "        X, Xn = Xn, X",
             "        Z, Zn = Zn, Z",
             "    return 0, tk.size"]
    return "\n".join(parts + body) + "\n"


# -- the engine ----------------------------------------------------------------

class CompiledSampledLoop:
    """The sampled loop of `network` at step `h` as one compiled run.

    Parameters
    ----------
    network : Network
        Native plants, linear NDO gains, a fixed graph (`unsupported`).
    h : float
        The sample step (s), > 0.
    substeps : int
        RK4 steps per sample in the observers and the plant (>= 1).
    communication : Communication, optional
        The messages' delays, losses, noise and trigger
        (`masndo.loop.communication`); None: ideal.
    params : dict, optional
        Gains and model parameters by python-control's names, as
        `masndo.simulate`'s.

    Attributes
    ----------
    network : Network
    h : float
    substeps : int
    fused : masndo.fast.fused.FusedLoop
        The groups, parameters, disturbances and layout the kernels read.
    state_labels : list of str
        The interconnect's state names, in its order (the block path's
        ``loop.system.state_labels``).
    input_labels : list of str
        The loop's inputs ``<agent>_d{q}[l]``.
    compile_s : float
        The wall time of the first build (code generation, import, numba
        compilation or cache load).

    Raises
    ------
    SettingsError
        For a network or communication this engine does not run, listing
        every reason.
    """

    def __init__(self, network, h, substeps=1, communication=None,
                 params=None):
        from masndo.blocks.discretize import _check_step
        from masndo.blocks.signals import closed_loop_label
        from masndo.fast.compiled import codegen
        from masndo.fast.fused import FusedLoop
        h, substeps = _check_step(h, substeps)
        problems = unsupported(network, communication)
        if problems:
            raise SettingsError(
                "the compiled sampled loop runs native plants with linear "
                "NDO gains on a fixed graph: " +
                "; ".join(problems) + ".  Use the block path "
                "(loop.engine = 'interconnect', or 'auto')")
        from masndo.loop.communication import checked_communication
        checked_communication(communication, network, h)
        t0 = _time.perf_counter()
        self.network, self.h, self.substeps = network, h, substeps
        self.communication = communication
        self.params = dict(params) if params else None
        fused = self.fused = FusedLoop(network, backend="numba",
                                       params=params)
        self.updates = [group_updates(g.program) for g in fused.groups]
        self.source = module_source([g.program for g in fused.groups],
                                    self.updates)
        self.module = codegen.load_module(self.source)
        # the interconnect's layout: agent by agent, plant then blocks,
        # then its sender and channels (`_Channels`)
        chan = _Channels(network, communication, fused, h, 0)
        self.nz = chan.nz
        self._noise0 = chan.noise_at_start(fused)
        index = {lab: r for r, lab in enumerate(fused.state_labels)}
        index.update({lab: fused.nstates + z for z, lab in enumerate(
            lab for nm in network.names for lab in chan.labels[nm])})
        self.state_labels, self.input_labels, uoff = [], [], {}
        k = 0
        for i, name in enumerate(network.names):
            g = next(g for g in fused.groups if i in set(g.index))
            self.state_labels += [f"{name}_{row}" for row in g.rows] + \
                chan.labels[name]
            uoff[i] = k
            n, m = g.n, g.m
            self.input_labels += [closed_loop_label(name, f"d{q}[{l}]")
                                  for q in range(1, n + 1) for l in range(m)]
            k += n * m
        self.perm = np.array([index[lab] for lab in self.state_labels],
                             dtype=np.int64)
        self.args = self._pack(uoff)
        # compile (or load) now, so that a run's time is the kernels' own
        ny = fused._yr_position + fused.m
        X = fused.initial_state()
        self.module.run(self.args, X, np.zeros(1), np.zeros((k, 1)), 1, ny,
                        fused._yr_position, np.inf, h, 1, np.empty((ny, 1)),
                        np.empty((X.size, 1)), chan.comm, np.zeros(chan.nz),
                        np.empty((chan.nz, 1)))
        self.compile_s = _time.perf_counter() - t0

    def _pack(self, uoff):
        """`masndo.fast.compiled._pack`'s arguments, each group's tuple
        extended by its agents' input offsets and hold matrices."""
        from masndo.fast.compiled import _pack
        f = self.fused

        def extra(k, g):
            mats = []
            for u in self.updates[k]:
                if u.kind == "zoh":
                    mats += list(zoh_matrices(u, g.P, f.deg[g.index],
                                              f.h[g.index], self.h))
            return (np.array([uoff[i] for i in g.index], dtype=np.int64),
                    *[np.ascontiguousarray(M) for M in mats])
        return _pack(f, extra)

    def initial_state(self):
        """The consistent initial state in the interconnect's order
        (`masndo.fast.fused.FusedLoop.initial_state`; with noisy
        messages, the block path's: the receivers read the messages of
        sample 0 with their noise; the senders' and channels' states
        zero)."""
        f = self.fused
        X = f.initial_state() if self._noise0 is None else \
            _initial_state(f, self._noise0)
        return np.concatenate([X, np.zeros(self.nz)])[self.perm]

    def output_labels(self):
        """The interconnect's output labels."""
        return self.fused.output_labels()

    def simulate(self, horizon=20.0, dt=0.01, method="RK45", rtol=1e-6,
                 atol=1e-8, t_after=3.0, X0=None, U=None, max_state=1e6,
                 max_steps=None, progress=False, params=None, loop=None):
        """Run the samples and return a `SimulationResult` as the block
        path's (`masndo.loop.simulate.simulate` of the sampled loop).

        The keywords are `masndo.simulate`'s (`method`, `rtol`, `atol`
        and `max_steps` unused, as for the block path); `X0` in the
        interconnect's order (`state_labels`).  `loop`, the block path's
        `ClosedLoop` when `masndo.simulate` was given one, is the
        result's ``loop`` (this object otherwise).  `params` must be those
        this loop was built with."""
        from masndo.loop import simulate as _sim
        import control as ct
        if params and params != self.params:
            return CompiledSampledLoop(
                self.network, self.h, self.substeps, self.communication,
                params).simulate(horizon, dt, method, rtol, atol, t_after,
                                 X0, U, max_state, max_steps, progress,
                                 None, loop)
        s = _sim.check_settings(horizon=horizon, dt=dt, t_after=t_after,
                                max_state=max_state, progress=progress)
        timepts = _sim.output_times(s["horizon"], s["dt"])
        h = self.h
        every, K, tk = _sim.sample_grid(timepts, h)
        dt, horizon = timepts[1] - timepts[0], timepts[-1]
        nu = len(self.input_labels)
        u = _sim._sampled_inputs(0.0 if U is None else U, timepts, tk, nu)
        X0 = self.initial_state() if X0 is None else \
            np.asarray(X0, dtype=float)
        if X0.shape != (len(self.perm),) or not np.all(np.isfinite(X0)):
            from masndo.errors import DimensionError
            raise DimensionError(
                f"`X0` must be the full closed-loop state, {len(self.perm)} "
                f"finite numbers in the interconnect's order "
                f"(`state_labels`), got shape {X0.shape}; start from "
                f"loop.initial_state() and change the entries you need")
        full = np.empty_like(X0)
        full[self.perm] = X0
        f = self.fused
        Xf, Z0 = full[:f.nstates].copy(), full[f.nstates:].copy()
        ny = f._yr_position + f.m
        T = len(timepts)
        Ys = np.full((ny, T), np.nan)
        Xs = np.full((Xf.size, T), np.nan)
        Zs = np.full((Z0.size, T), np.nan)
        chan = _Channels(self.network, self.communication, f, h, K)
        t_start = _time.perf_counter()
        status, k = self.module.run(
            self.args, Xf, tk, np.ascontiguousarray(u), int(every), ny,
            f._yr_position, float(s["max_state"]), h / self.substeps,
            int(self.substeps), Ys, Xs, chan.comm, Z0, Zs)
        elapsed = _time.perf_counter() - t_start
        if status == 1:
            raise SimulationError(
                f"the sampled loop blew up at t = {tk[k]:.6g} s (a state is "
                f"non-finite or exceeded max_state = {s['max_state']:g} in "
                f"magnitude); try a smaller step h (now {h:g} s), check "
                f"the gains, the graph and the protocol", time=float(tk[k]))
        if not np.all(np.isfinite(Ys)):
            c = int(np.argmax(~np.all(np.isfinite(Ys), axis=0)))
            raise SimulationError(
                f"the sampled loop has non-finite outputs at t = "
                f"{timepts[c]:.6g} s; try a smaller step h (now {h:g} s)",
                time=float(timepts[c]))
        sel = slice(None, None, every)
        resp = ct.TimeResponseData(
            tk[sel], Ys, np.vstack([Xs, Zs])[self.perm], u[:, sel],
            issiso=False,
            output_labels=self.output_labels(),
            input_labels=self.input_labels,
            state_labels=self.state_labels, sysname="closed_loop",
            title="Input/output response for closed_loop")
        settings = dict(horizon=float(horizon), dt=float(dt),
                        method="sampled", h=h, substeps=self.substeps,
                        elapsed_s=elapsed, engine="compiled")
        return _sim.SimulationResult(
            resp, self if loop is None else loop, t_after=s["t_after"],
            settings=settings, params=self.params,
            messages=chan.message_counts(self.network, Zs[:, -1], K))
