"""C99 of an agent's controller, printed from its protocol definition.

An `masndo.protocols.AgentDefinition` holds the blocks of one agent's
controller as SymPy expressions of the agent's symbols.  `agent_expressions`
resolves them, in `AgentDefinition.order`, into expressions of the
*primitives* only: the plant's states x^q, the controller's block states
(``eta1``, ``abar1``, in block order), the neighbours' aggregates ``sum_j
a_ij msg_j``, the leader's ``yr, dyr, ddyr``, the graph's ``deg, h``, the
gains and model parameters (in `masndo.protocols.parameter_entries` order)
and the plant's external disturbances d^q.  Every signal of the agent's
bus, the controller states' derivatives, the plant's right-hand side (with
u substituted) and the compound disturbances ``D^q = DeltaF^q + d^q``
follow.  `c_kernel` prints any of them, after common-subexpression
elimination, with SymPy's C99 printer (the printer of `masndo.fmu.codegen`)
into one straight-line C function reading the primitives from arrays (an
agent with `Agent.u_max` calls ``masndo_sat``, whose definition,
`masndo.protocols.saturation.C_HELPER`, the kernel carries)::

    xp   the plant's states, level by level        (n m)
    xc   the controller's states, in block order   (`AgentExpressions.nxc`)
    nbr  the neighbours' aggregates, message by message (`msg_layout`)
    lead yr, dyr, ddyr                             (3 m)
         then the exosystem state v0, if read       (k)
    g    deg, h                                    (2)
    p    gains and model parameters               (parameter_entries)
    dist the plant's external disturbances d^q    (n m)

Nothing of the controller is written by hand: `masndo.fmu.network_export`
wraps these kernels into the controller FMU and the whole-network FMU.
"""

import dataclasses
import functools

import numpy as np
import sympy as sp

from masndo.errors import FMUError
from masndo.fmu.codegen import _Printer
from masndo.protocols.base import LEADER_SIGNALS, parameter_entries
from masndo.protocols.saturation import C_HELPER, uses_saturation

__all__ = ["AgentExpressions", "agent_expressions", "c_kernel",
           "ARGUMENTS", "numeric_function"]

#: The kernels' array arguments, in order.
ARGUMENTS = ("xp", "xc", "nbr", "lead", "g", "p", "dist")


@dataclasses.dataclass
class AgentExpressions:
    """One agent's controller and plant as expressions of the primitives.

    Attributes
    ----------
    definition : AgentDefinition
    signals : dict
        ``{signal: (k, 1) Matrix}`` for every own signal (``x1 .. xn``,
        ``D1 .. Dn``, ``u`` and every block output).
    states : list of (block, state, Matrix of symbols, Matrix derivative)
        The controller's states, in block order.
    initial : list of Matrix
        Each state's value at t = 0 (`Block.initial`, zeros if not given),
        in the primitives (it may read other states: evaluate in rounds).
    plant_rhs : Matrix
        ``dx/dt`` of the plant, u substituted.
    msg_layout : list of (message, offset, size)
        The neighbours' aggregates in ``nbr``, in `Protocol.messages` order.
    arrays : dict
        ``{argument: list of symbols}``: what each array of `ARGUMENTS`
        holds, entry by entry.
    """

    definition: object
    signals: dict
    states: list
    initial: list
    plant_rhs: sp.Matrix
    msg_layout: list
    arrays: dict

    @property
    def nxc(self):
        """The number of controller states."""
        return len(self.arrays["xc"])

    @property
    def nmsg(self):
        """The number of message entries an agent publishes."""
        return len(self.arrays["nbr"])

    def messages(self):
        """The messages' expressions, stacked in `msg_layout` order."""
        return sp.Matrix.vstack(*[self.signals[name] for name, _, _ in
                                  self.msg_layout])

    def reads(self, exprs):
        """``[set of (array, index)]``: for each entry of the stacked
        Matrix `exprs`, the array entries (of `ARGUMENTS`) it reads (for
        the FMUs' ModelStructure dependencies)."""
        where = self._where()
        return [{where[s] for s in sp.sympify(e).free_symbols if s in where}
                for e in sp.Matrix(exprs)]

    def _where(self):
        if not hasattr(self, "_where_cache"):
            self._where_cache = {sym: (arr, i) for arr in ARGUMENTS
                                 for i, sym in enumerate(self.arrays[arr])}
        return self._where_cache

    def state_derivatives(self):
        return sp.Matrix.vstack(*[d for _, _, _, d in self.states]) \
            if self.states else sp.zeros(0, 1)

    def reads_leader(self, exprs):
        """The leader signals (of `LEADER_SIGNALS`) that `exprs` read."""
        info = self.definition.symbols.info
        free = set()
        for e in exprs:
            free |= sp.Matrix(e).free_symbols
        return [s for s in LEADER_SIGNALS if any(
            info.get(x) is not None and info[x].kind == "leader" and
            info[x].signal == s for x in free)]


def _own_symbols(a, name):
    if name == "u":
        return a.u
    return a._signals.get(("own", name))


@functools.lru_cache(maxsize=64)
def agent_expressions(definition):
    """The `AgentExpressions` of `definition` (cached)."""
    d, a = definition, definition.symbols
    model = d.model
    n = d.n
    if model.has_events:
        raise FMUError(f"model {model.name!r} has events (sign, Abs, Min, "
                       f"Max or Piecewise in DeltaF): the controller and "
                       f"network FMUs have no event handling; use a model "
                       f"without events")
    xs, us, ds, _ = model.symbols
    dist = [s for dq in ds for s in dq]
    env = {}
    signals = {}
    for q in range(1, n + 1):
        signals[f"x{q}"] = sp.Matrix(a.x(q))
        Dq = sp.Matrix(model.symbolic["DeltaF"][q - 1]) + sp.Matrix(ds[q - 1])
        signals[f"D{q}"] = Dq
        own = _own_symbols(a, f"D{q}")
        if own is not None:
            env.update(dict(zip(own, Dq)))
    for bname, sig in d.order:
        expr = sp.Matrix(d.block(bname).outputs[sig]).xreplace(env)
        signals[sig] = expr
        own = _own_symbols(a, sig)
        if own is not None:
            env.update(dict(zip(own, expr)))
    states, initial = [], []
    for b in d.blocks:
        for sname, (syms, deriv) in b.states.items():
            syms = sp.Matrix(syms)
            states.append((b.name, sname, syms,
                           sp.Matrix(deriv).xreplace(env)))
            init = b.initial.get(sname)
            initial.append(sp.zeros(syms.rows, 1) if init is None else
                           sp.Matrix(init).xreplace(env))
    u = signals.get("u")
    if u is None:
        raise FMUError(f"protocol {d.protocol.name!r}: no block publishes "
                       f"'u', the plant's input")
    plant_rhs = sp.Matrix(model.symbolic["rhs"]).xreplace(
        dict(zip(list(us), list(u))))
    msg_layout, nbr, off = [], [], 0
    for name in d.protocol.messages:
        size = signals[name].rows
        msg_layout.append((name, off, size))
        key = ("neighbours", name)
        vec = a._signals.get(key)
        if vec is None:                   # a message no one aggregates
            vec = [sp.Symbol(f"nbr_unused_{name}_{l}", real=True)
                   for l in range(size)]
        nbr += list(vec)
        off += size
    lead = []
    for name in LEADER_SIGNALS:     # unregistered stand-ins for unread ones
        vec = a._signals.get(("leader", name))
        if name == "v0":            # the exosystem state: only if read
            lead += list(vec) if vec is not None else []
            continue
        lead += list(vec) if vec is not None else [
            sp.Symbol(f"leader_unused_{name}_{l}", real=True)
            for l in range(d.m)]
    arrays = {
        "xp": [s for xq in xs for s in xq],
        "xc": [s for _, _, syms, _ in states for s in syms],
        "nbr": nbr,
        "lead": lead,
        "g": [a.deg, a.h],
        "p": [sym for _, _, sym in parameter_entries(d)],
        "dist": dist,
    }
    return AgentExpressions(d, signals, states, initial, plant_rhs,
                            msg_layout, arrays)


def c_kernel(ex, name, outputs, substitute=None, doc=""):
    """A ``static void`` C function `name` evaluating `outputs`.

    Parameters
    ----------
    ex : AgentExpressions
    name : str
    outputs : list of (str, Matrix)
        ``(array, expressions)``: each Matrix is written entry by entry to
        the output array argument of that name (``double *array``).
    substitute : dict, optional
        ``{symbol: expression}`` applied first (the controller FMU
        replaces ``deg`` and the aggregates by sums over its inputs).
    doc : str
        The function's comment.

    Returns
    -------
    str
        The C text; its arguments are the arrays of `ARGUMENTS`, in that
        order (``const double *``), then the output arrays in the order
        they first appear in `outputs`.
    """
    rename, reads = {}, []
    for arr in ARGUMENTS:
        for i, sym in enumerate(ex.arrays[arr]):
            rename[sym] = sp.Symbol(f"{arr}_{i}", real=True)
    exprs, targets = [], []
    for arr, mat in outputs:
        for i, e in enumerate(sp.Matrix(mat)):
            if substitute:
                e = e.xreplace(substitute)
            exprs.append(sp.sympify(e).xreplace(rename))
            targets.append(f"{arr}[{i}]")
    temps, reduced = sp.cse(exprs, symbols=sp.numbered_symbols("t"),
                            optimizations="basic")
    used = set()
    for e in [t[1] for t in temps] + list(reduced):
        used |= e.free_symbols
    printer = _Printer()
    args, unused = [], []
    for arr in ARGUMENTS:
        locs = [sp.Symbol(f"{arr}_{i}", real=True)
                for i in range(len(ex.arrays[arr]))]
        args.append(f"const double *{arr}")
        if any(s in used for s in locs):
            reads.append((arr, locs))
        else:
            unused.append(arr)
    outs = []
    for arr, _ in outputs:
        if arr not in outs:
            outs.append(arr)
    sig = ", ".join(args + [f"double *{o}" for o in outs])
    lines = [f"/* {doc} */", f"static void {name}({sig})", "{"]
    if uses_saturation(exprs):          # `Agent.u_max`: masndo_sat()
        lines = [C_HELPER] + lines
    for arr, locs in reads:
        for i, s in enumerate(locs):
            if s in used:
                lines.append(f"    const double {s} = {arr}[{i}];")
    for arr in unused:
        lines.append(f"    (void){arr};")
    for sym, expr in temps:
        lines.append(f"    const double {sym} = {printer.doprint(expr)};")
    for tgt, e in zip(targets, reduced):
        lines.append(f"    {tgt} = {printer.doprint(sp.sympify(e))};")
    lines.append("}\n")
    return "\n".join(lines)


def numeric_function(ex, exprs):
    """A numpy function ``f(xp, xc, nbr, lead, g, p, dist) -> (k,) array``
    of the stacked Matrix `exprs` (for start values computed at export
    time)."""
    args = [list(ex.arrays[a]) for a in ARGUMENTS]
    mat = sp.Matrix(exprs)
    f = sp.lambdify(args, list(mat), modules="numpy", cse=True)

    def call(*vals):
        return np.array([float(v) for v in f(*vals)], dtype=float)

    return call
