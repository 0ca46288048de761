"""One agent's controller and plant as straight-line code, from the
protocol's definition.

`GroupProgram(definition)` turns a `masndo.protocols.AgentDefinition`
(one model, protocol and observer setting: one group of the fused loop)
into the assignments a kernel runs per agent, common subexpressions
eliminated over the whole agent (`sympy.cse`) and emitted in an order in
which each is computed after what it reads:

* the symbols an agent reads are renamed to the kernel's loads: plant
  states ``x_r`` and controller states ``q_r`` (rows of the group's state
  block: plant rows ``x^1 .. x^n``, then every block state in block
  order), parameters ``p_k`` (the flat `parameter_entries` order),
  neighbours' aggregates ``nb_r`` (rows of the message array), leader
  signals ``ld_k_l``, the graph's ``deg_i``, ``h_i`` and the
  disturbances ``d_r``;
* the targets are every block output of `AgentDefinition.order`, the
  compound disturbances ``D^q = DeltaF^q + d^q`` and the plant's
  ``dx^q/dt = F^q + G^q x^{q+1} + DeltaF^q + d^q`` (``x^{n+1} = u``, the
  model's definition), the controller states' derivatives, the messages
  (`Protocol.messages`), the outputs (`Protocol.outputs`) and the
  states' initial values (`Block.initial`).

`lines(sinks)` gives the statements computing `sinks` (each line
``(name, expression)``); printers (`masndo.fast.compiled.codegen` for
numba, `masndo.fast.fused` for numpy) print them.  Nothing here imports
numba.
"""

import sympy as sp

from masndo.errors import ProtocolError
from masndo.protocols.base import LEADER_SIGNALS, parameter_entries

__all__ = ["GroupProgram", "state_rows"]


def state_rows(definition):
    """The group's controller state rows: ``[(block, state, l, symbol)]``
    in block order (after the plant's ``n m`` rows)."""
    out = []
    for b in definition.blocks:
        for name, (syms, _) in b.states.items():
            for l, sym in enumerate(syms):
                out.append((b.name, name, l, sym))
    return out


class GroupProgram:
    """The straight-line program of one group (module docstring).

    Attributes
    ----------
    n, m, s : int
    nplant : int
        Plant rows (``n m``).
    states : list
        `state_rows` of the definition.
    nstates : int
        Rows of the group's state block (plant and controller).
    messages : list of (name, row offset, size)
        The message rows.
    nmsg : int
    outputs : list of (label, size)
        One agent's outputs (`Protocol.outputs`).
    nparams : int
        Length of an agent's flat parameter vector.
    derivative : list of Symbol
        The derivative sinks, one per state row.
    message_sinks, output_sinks : list of Symbol
    initial_sinks : list of (row, Symbol)
        The controller state rows that have an initial value.
    """

    def __init__(self, definition, messages=None):
        d = definition
        a = d.symbols
        n, m, s = d.n, d.m, d.s
        self.n, self.m, self.s = n, m, s
        self.definition = d
        protocol = d.protocol
        rename = {}
        self.nplant = n * m
        for q in range(1, n + 1):
            for l, sym in enumerate(a.x(q)):
                rename[sym] = sp.Symbol(f"x_{(q - 1) * m + l}", real=True)
        self.states = state_rows(d)
        for r, (_, _, _, sym) in enumerate(self.states):
            rename[sym] = sp.Symbol(f"q_{r}", real=True)
        self.nstates = self.nplant + len(self.states)
        self.entries = parameter_entries(d)
        self.nparams = len(self.entries)
        for k, (_, _, sym) in enumerate(self.entries):
            rename[sym] = sp.Symbol(f"p_{k}", real=True)
        # message rows: every group of a loop must agree (`messages`)
        if messages is None:
            messages, off = [], 0
            for name in protocol.messages:
                size = sp.Matrix(self._message_expr(name)).rows
                messages.append((name, off, size))
                off += size
        self.messages = list(messages)
        self.nmsg = sum(k for _, _, k in self.messages)
        moff = {name: (off, size) for name, off, size in self.messages}
        self.graph = {"deg": sp.Symbol("deg_i", real=True),
                      "h": sp.Symbol("h_i", real=True)}
        for sym, info in a.info.items():
            if info.kind == "neighbours":
                off, size = moff[info.signal]
                rename[sym] = sp.Symbol(f"nb_{off + info.index}", real=True)
            elif info.kind == "leader":
                k = LEADER_SIGNALS.index(info.signal)
                rename[sym] = sp.Symbol(f"ld_{k}_{info.index}", real=True)
            elif info.kind == "graph":
                rename[sym] = self.graph[info.signal]
        self.dist = [sp.Symbol(f"d_{r}", real=True) for r in range(n * m)]
        self._rename = rename
        nodes = {}                       # target symbol -> expression

        def own(name, size):
            vec = a.signal(name, size) if name not in ("u",) else a.u
            return [self._own(name, l, sym) for l, sym in enumerate(vec)]

        self.signals = {}                # own signal -> [target symbols]
        for q in range(1, n + 1):
            self.signals[f"x{q}"] = [rename[sym] for sym in a.x(q)]
        sym_F, sym_G = a.model.symbolic["F"], a.model.symbolic["G"]
        sym_dF = a.model.symbolic["DeltaF"]
        for q in range(1, n + 1):
            Dq = own(f"D{q}", m)
            self.signals[f"D{q}"] = Dq
            for l in range(m):
                nodes[Dq[l]] = self._sub(sym_dF[q - 1][l]) + \
                    self.dist[(q - 1) * m + l]
        for bname, sig in d.order:
            expr = sp.Matrix(d.block(bname).outputs[sig])
            targets = own(sig, expr.rows)
            self.signals[sig] = targets
            for l, t in enumerate(targets):
                nodes[t] = self._sub(expr[l])
        # the plant: x^q' = F^q + G^q x^{q+1} + DeltaF^q + d^q
        self.derivative = []
        sinks = {}
        u = self.signals.get("u")
        if u is None or len(u) != s:
            raise ProtocolError(f"protocol {protocol.name!r}: no block "
                                f"publishes the plant input 'u' ({s} "
                                f"components)")
        for q in range(1, n + 1):
            nxt = sp.Matrix(self.signals[f"x{q + 1}"] if q < n else u)
            rhs = sp.Matrix(sym_F[q - 1]).applyfunc(self._sub) + \
                sp.Matrix(sym_G[q - 1]).applyfunc(self._sub) * nxt + \
                sp.Matrix(self.signals[f"D{q}"])
            for l in range(m):
                k = sp.Symbol(f"dx_{(q - 1) * m + l}", real=True)
                sinks[k] = rhs[l]
                self.derivative.append(k)
        r = self.nplant
        for b in d.blocks:
            for name, (syms, deriv) in b.states.items():
                deriv = sp.Matrix(deriv)
                for l in range(len(syms)):
                    k = sp.Symbol(f"dx_{r}", real=True)
                    sinks[k] = self._sub(deriv[l])
                    self.derivative.append(k)
                    r += 1
        self.message_sinks = []
        for name, off, size in self.messages:
            expr = sp.Matrix(self._message_expr(name))
            if expr.rows != size:
                raise ProtocolError(
                    f"protocol {protocol.name!r}: message {name!r} has "
                    f"{expr.rows} components for model {d.model.name!r} "
                    f"and {size} in another group of the loop")
            vals = self.signals[name]
            for l in range(size):
                k = sp.Symbol(f"msg_{off + l}", real=True)
                sinks[k] = vals[l]
                self.message_sinks.append(k)
        self.outputs = []
        self.output_sinks = []
        for label, sig, size in protocol.outputs(n, m, s):
            self.outputs.append((label, size))
            vals = self.signals.get(sig)
            if vals is None or len(vals) != size:
                raise ProtocolError(
                    f"protocol {protocol.name!r}: output {label!r} reads "
                    f"signal {sig!r} of {size} components, which no block "
                    f"publishes with that size")
            for l in range(size):
                k = sp.Symbol(f"y_{len(self.output_sinks)}", real=True)
                sinks[k] = vals[l]
                self.output_sinks.append(k)
        self.initial_sinks = []
        for r, (bname, name, l, _) in enumerate(self.states):
            init = d.block(bname).initial.get(name)
            if init is None:
                continue
            k = sp.Symbol(f"x0_{r}", real=True)
            sinks[k] = self._sub(sp.Matrix(init)[l])
            self.initial_sinks.append((self.nplant + r, k))
        # one elimination of common subexpressions over the whole agent
        keys = list(nodes) + list(sinks)
        exprs = [nodes[k] for k in nodes] + [sinks[k] for k in sinks]
        reps, reduced = sp.cse(exprs, symbols=sp.numbered_symbols("w_"))
        self.nodes = dict(reps)
        self.nodes.update(zip(keys, reduced))
        self.inputs = {sym for e in self.nodes.values()
                       for sym in e.free_symbols} - set(self.nodes)

    # -- helpers ----------------------------------------------------------

    def _own(self, name, l, sym):
        key = sp.Symbol(f"s_{name}_{l}", real=True)
        self._rename[sym] = key
        return key

    def _sub(self, expr):
        return sp.sympify(expr).xreplace(self._rename)

    def _message_expr(self, name):
        d = self.definition
        if d.publisher.get(name) == "plant":
            q = int(name[1:]) if name[0] == "x" else None
            return d.symbols.x(q) if q is not None else d.symbols.D(
                int(name[1:]))
        return d.expression(name)

    def lines(self, sinks, done=None):
        """``[(name, expression)]`` computing `sinks` (symbols), each line
        after what it reads; names in `done` (a set, updated) are not
        computed again.  Input symbols are not lines (`inputs`)."""
        done = set() if done is None else done
        out = []

        def visit(sym):
            stack = [(sym, False)]
            while stack:
                node, expanded = stack.pop()
                if node in done or node not in self.nodes:
                    continue
                if expanded:
                    done.add(node)
                    out.append((node, self.nodes[node]))
                    continue
                stack.append((node, True))
                deps = sorted((f for f in self.nodes[node].free_symbols
                               if f in self.nodes and f not in done),
                              key=str, reverse=True)
                stack += [(f, False) for f in deps]

        for sym in sinks:
            visit(sym)
        return out

    def decode_inputs(self, used):
        """The input symbols `used`, decoded, in one fixed order: ``[(name,
        kind, index)]`` with kind ``"state"`` (index: the row of the
        group's state block), ``"param"`` (the flat parameter), ``"nbr"``
        (the aggregate's entry), ``"lead"`` (``(k, l)``: y_r^(k), entry
        l; the exosystem state's entry l is ``(0, m + l)``), ``"deg"``, ``"h"`` (index None) or ``"dist"`` (the disturbance
        row).  Each printer maps the kinds to its own loads."""
        simple = {"p": "param", "nb": "nbr", "d": "dist"}
        out = []
        for sym in sorted(used, key=lambda s_: (str(s_).split("_")[0],
                                                [int(v) for v in str(
                                                    s_).split("_")[1:]
                                                 if v.isdigit()])):
            name = str(sym)
            kind, _, rest = name.partition("_")
            if kind in ("x", "q"):
                out.append((name, "state", int(rest) +
                            (self.nplant if kind == "q" else 0)))
            elif kind in simple:
                out.append((name, simple[kind], int(rest)))
            elif kind == "ld":
                k, l = (int(v) for v in rest.split("_"))
                # the exosystem state v0 rides in row 0 after y_r's m
                # entries (`FusedLoop._leader_arrays`)
                out.append((name, "lead", (0, self.m + l) if
                            LEADER_SIGNALS[k] == "v0" else (k, l)))
            elif name in ("deg_i", "h_i"):
                out.append((name, name[:-2], None))
            else:
                raise AssertionError(f"unknown input {name}")
        return out

    @staticmethod
    def reads(lines, extra=()):
        """The input symbols `lines` (and expressions `extra`) read."""
        names = {name for name, _ in lines}
        used = set()
        for _, e in list(lines) + [(None, e) for e in extra]:
            used |= e.free_symbols
        return used - names
