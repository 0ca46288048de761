"""python-control blocks generated from a protocol's definition.

Every controller block of the interconnect (``A1_ndo1``, ``A1_filter1``,
``A1_law1``, ``A1_consensus``, ...) is generated here from one `Block` of
the agent's `masndo.protocols.AgentDefinition`, with the agent's
structural constants (its neighbours' weights ``a_ij`` in
`Topology.neighbours` order, its pinning ``h`` and degree ``deg``) as
runtime arguments:

* inputs in the order of ``Block.inputs``; a neighbours' aggregate
  ``sum_j a_ij v_j`` becomes one input vector per neighbour
  (``A2__v[0]``, `masndo.blocks.signals.neighbour_signal`) summed inside
  the block; a leader input is dropped when, after substituting ``h``, no
  output or derivative reads it (an unpinned agent reads no ``yr``);
* outputs in ``Block.outputs`` order, states in ``Block.states`` order,
  named ``sig[l]``;
* numeric functions from ``sympy.lambdify`` (``cse=True``) of the outputs
  and derivatives, the designed gains and model parameters as arguments,
  and the structural constants ``[deg, h, a_i1, ..]`` as a runtime
  argument (`structure_values`), so that one function serves every agent
  with the same definition, block, number of neighbours and pinning
  (pinned or not);
* exact Jacobians ``(A, B, C, D)`` lambdified from the SymPy Jacobians and
  attached with `masndo.blocks.jacobian.set_jacobian` (evaluated at the
  block's current parameter values,
  `masndo.control_adapter.current_params`);
* python-control ``params``: the block's defaults are its own agent-
  prefixed names (``A1_C1``); a value is resolved as the bare name
  (``C1``) if given, else the prefixed one (`masndo.protocols.params`),
  once per params dict (python-control hands one dict to every call of a
  run).

A linear block without parameters and with inputs (the consensus error,
the monitor) is a `control.StateSpace`; a linear block with parameters
(the DSC filter) is a `NonlinearIOSystem` marked ``linear``, which
`masndo.blocks.discretize` samples exactly (zero-order hold at its
parameter values).  An observer with a `NonlinearGain` (user callables)
has ``P`` and ``L`` as sympy ``implemented_function`` s (the user's
callables evaluated once per argument, not once per entry) and is
linearised by complex step (`mark_complex_step`).  The Jacobians of a
block that is not polynomial in its states and inputs (a law, an observer)
are derived on first use.
"""

import contextlib
import functools

import numpy as np
import sympy as sp
import control as ct
from sympy.utilities.lambdify import implemented_function

from masndo import control_adapter as _ct
from masndo.blocks.jacobian import mark_complex_step, set_jacobian
from masndo.blocks.signals import neighbour_signal

__all__ = ["generate_block", "agent_controller", "initial_function",
           "standalone_block", "ndo_design", "structure_values",
           "GeneratedBlock", "linear_matrices", "linear_offsets", "ActiveGraph",
           "SwitchingStructure"]


class _Resolver:
    """The flat parameter vector of one block for a python-control params
    dict, cached per dict object."""

    def __init__(self, definition, agent, defaults, entries):
        self.definition, self.agent = definition, agent
        self.defaults, self.entries = defaults, entries
        self.default = self._flat(defaults)
        self._dict, self._vec = None, self.default

    def _flat(self, values):
        from masndo.protocols.params import entry_value
        return np.array([entry_value(values, "model", name)
                         if kind == "model" else
                         entry_value(values, name, idx)
                         for kind, name, idx in self.entries], dtype=float)

    def __call__(self, params):
        if params is self._dict:
            return self._vec
        if not params:
            vec = self.default
        else:
            from masndo.protocols.params import agent_values
            vec = self._flat(agent_values(self.definition, self.agent,
                                          self.defaults, params,
                                          names=self.names))
        self._dict, self._vec = params, vec     # keeps the dict alive
        return vec

    @property
    def names(self):
        return sorted({name for _, name, _ in self.entries})


def _nonlinear_subs(a, q, gain):
    """``{symbol: expression}`` replacing the linear design ``L{q} x^q +
    p{q}`` by a `NonlinearGain`'s callables (sympy implemented functions
    of xbar^q)."""
    m = a.m
    xbar = list(a.xbar(q))
    G = a.gains
    if f"L{q}" not in G or f"p{q}" not in G:
        return {}
    L, p = G[f"L{q}"], G[f"p{q}"]
    P_of, L_of = _LastValue(gain.P), _LastValue(gain.L)

    def entry(kind, r, c=None):
        def f(*xs):
            if kind == "P":
                return P_of(xs)[r]
            return L_of(xs)[r, c]
        name = f"P{q}_{r}" if kind == "P" else f"L{q}_{r}_{c}"
        return implemented_function(sp.Function(name), f)(*xbar)

    Lf = sp.Matrix(m, m, lambda r, c: entry("L", r, c))
    Pf = sp.Matrix([entry("P", r) for r in range(m)])
    xq = a.x(q)
    subs = {L[r, c]: Lf[r, c] for r in range(m) for c in range(m)}
    LX = Lf * xq
    subs.update({p[r]: Pf[r] - LX[r] for r in range(m)})
    return subs


class _LastValue:
    """A user callable of ``xbar`` evaluated once per argument: the m (P)
    or m^2 (L) entry functions of one evaluation share its last value."""

    def __init__(self, fn):
        self.fn, self._key, self._value = fn, None, None

    def __call__(self, xs):
        key = tuple(xs)
        if self._key is None or key != self._key:
            self._value = self.fn(np.array(xs))
            self._key = key
        return self._value


def ndo_design(block, ndo_gains):
    """``(q, gain)`` if block `block` (a key such as ``ndo1``) is an
    observer whose design in `ndo_gains` (the agent's, level 1..n) is
    nonlinear, else None (`masndo.blocks.ndo.is_linear_gain`)."""
    from masndo.blocks.ndo import is_linear_gain
    if ndo_gains is None or not block.startswith("ndo"):
        return None
    q = int(block[3:])
    gain = ndo_gains[q - 1]
    return None if is_linear_gain(gain) else (q, gain)


def _structure(a, n_neighbours, pinned):
    """The structural constants of a generated block as runtime arguments:
    ``(subs, symbols, weights)``; `symbols` are ``[deg, h, w_0 ..]`` (the
    degree, the pinning weight, the neighbours' weights in
    `Topology.neighbours` order); ``h`` (and ``deg`` without neighbours)
    is substituted by 0 where it is 0, so an unpinned block reads no
    leader."""
    subs = {}
    if not pinned:
        subs[a.h] = sp.Integer(0)
    if not n_neighbours:
        subs[a.deg] = sp.Integer(0)
    w = [sp.Symbol(f"_w{k}", real=True) for k in range(n_neighbours)]
    return subs, [a.deg, a.h] + w, w


def structure_values(neighbours, h):
    """The runtime structural arguments ``[deg, h, a_i1 ..]`` of an agent
    with neighbour weights `neighbours` (``{name: a_ij}``) and pinning
    `h`."""
    w = [float(v) for v in neighbours.values()]
    return np.array([sum(w), float(h)] + w, dtype=float)


class ActiveGraph:
    """Which graph of a `masndo.loop.schedule.Schedule` the blocks of a
    switching network use at time t.

    By default the schedule's own, ``Schedule.index_at(t)``
    (right-continuous: from a switch instant on, the new graph).  The
    drivers that integrate segment by segment (`masndo.simulate`, the
    hybrid engine, the sampled loop) pin the segment they integrate
    (`segment`), so that the blocks keep its graph also at the segment's
    end point, where the solver evaluates the right-hand side and
    `index_at` would already give the next graph.  A run outside those
    drivers (``control.input_output_response`` called directly) has no
    event location at the switches: a solver step may cross one.
    """

    def __init__(self, schedule):
        self.schedule = schedule
        #: the pinned segment's graph index, or None (`index_at`)
        self.pinned = None
        self._t, self._index = None, 0

    def index(self, t):
        """The index of the graph the blocks use at `t`."""
        if self.pinned is not None:
            return self.pinned
        if t != self._t:
            self._t, self._index = t, self.schedule.index_at(t)
        return self._index

    @contextlib.contextmanager
    def segment(self, index):
        """Pin graph `index` (None: unpin) for the duration of the
        ``with`` block; the previous pin is restored after it."""
        old, self.pinned = self.pinned, (None if index is None
                                         else int(index))
        try:
            yield self
        finally:
            self.pinned = old


class SwitchingStructure:
    """The structural constants ``[deg, h, a_i1 ..]`` of one agent of a
    switching network as a function of time: one row per graph of the
    schedule over the union's neighbours (`Topology.neighbours` of
    ``Schedule.union``, weight 0 where graph s has no such edge), the row
    of the graph `ActiveGraph` says is active.

    Parameters
    ----------
    active : ActiveGraph
        The network's (shared by all its blocks).
    i : int
        The agent's index.
    """

    def __init__(self, active, i):
        sched = active.schedule
        union = sched.union
        self.active = active
        self.neighbours = union.neighbours(i)
        position = {nm: j for j, nm in enumerate(sched.names)}
        cols = [position[nm] for nm in self.neighbours]
        rows = [structure_values({nm: g.A[i, j] for nm, j in
                                  zip(self.neighbours, cols)}, g.h[i])
                for g in sched.graphs]
        #: (graphs, 2 + neighbours): deg, h, the weights, per graph
        self.table = np.array(rows, dtype=float).reshape(
            len(sched.graphs), 2 + len(cols))
        #: the union's pinning weight (pinned in some graph or not)
        self.h = float(union.h[i])

    def __call__(self, t):
        """The structural constants at `t` (a row of `table`)."""
        return self.table[self.active.index(t)]

    def at_index(self, s):
        """The structural constants of graph `s`."""
        return self.table[s]


def _flatten(mats):
    return [e for M in mats for e in sp.Matrix(M)]


class GeneratedBlock:
    """The numeric functions of one generated block, shared by every agent
    with the same definition, block, number of neighbours and pinning
    (pinned or not); the structural constants (`structure_values`) are an
    argument of every function.

    Attributes
    ----------
    inputs, outputs, states : list of str
        Signal names (the neighbours' inputs by position ``#k`` until
        `labels` names them).
    entries : list of (kind, name, index)
        The parameter arguments, in `parameter_entries` order.
    linear : bool
        The Jacobians do not depend on states or inputs.
    constant : bool
        ... nor on parameters (a StateSpace).
    """

    def __init__(self, definition, block, n_neighbours, pinned,
                 nonlinear=None):
        a = definition.symbols
        blk = definition.block(block)
        self.definition, self.block = definition, blk
        subs, struct, wsyms = _structure(a, n_neighbours, pinned)
        if nonlinear is not None:
            q, gain = nonlinear
            subs.update(_nonlinear_subs(a, q, gain))
        outs = [sp.sympify(e).xreplace(subs) for e in
                _flatten(blk.outputs.values())]
        ders = [sp.sympify(e).xreplace(subs) for e in
                _flatten(d for _, d in blk.states.values())]
        states = blk.state_symbols()
        # inputs, the neighbours' aggregates expanded
        groups, nbr_subs = [], {}
        for vec in blk.inputs:
            info = a.info[vec[0]]
            if info.kind == "neighbours":
                agg = [sp.Integer(0)] * len(vec)
                for k, w in enumerate(wsyms):
                    syms = [sp.Symbol(f"nbr{k}_{info.signal}_{l}", real=True)
                            for l in range(len(vec))]
                    groups.append(("neighbour", (k, info.signal), syms))
                    agg = [agg[l] + w * syms[l] for l in range(len(vec))]
                nbr_subs.update({vec[l]: agg[l] for l in range(len(vec))})
            else:
                groups.append((info.kind, info.signal, list(vec)))
        outs = [e.xreplace(nbr_subs) for e in outs]
        ders = [e.xreplace(nbr_subs) for e in ders]
        used = set().union(*[e.free_symbols for e in outs + ders]) \
            if outs or ders else set()
        #: whether the outputs or derivatives read the structural constants
        #: (a switching network's block reads them at t)
        self.structural = bool(used & set(struct))
        #: the symbols the outputs read (for any weights: the direct
        #: feedthrough of a switching network's block, in every graph)
        self.output_reads = set().union(*[e.free_symbols for e in outs]) \
            if outs else set()
        ins, self._inputs = [], []
        for kind, sig, syms in groups:
            if kind == "leader" and not (set(syms) & used):
                continue
            ins += syms
            for l, sym in enumerate(syms):
                if kind == "neighbour":
                    self._inputs.append((kind, sig, l))
                else:
                    info = a.info[sym]
                    self._inputs.append((info.kind, info.signal,
                                         info.index))
        self.input_symbols, self.state_symbols = ins, states
        self.outputs = [f"{sig}[{l}]" for sig, M in blk.outputs.items()
                        for l in range(len(sp.Matrix(M)))]
        self.states = [f"{name}[{l}]" for name, (syms, _) in
                       blk.states.items() for l in range(len(syms))]
        # parameters: those of the expressions and of the initial values
        init = [sp.sympify(e).xreplace(subs)
                for e in _flatten(blk.initial.values())]
        pused = set(used)
        for e in init:
            pused |= e.free_symbols
        from masndo.protocols.base import parameter_entries
        self.entries, psyms = [], []
        for name, idx, sym in parameter_entries(definition):
            if sym in pused:
                kind = "model" if name == "model" else "gain"
                self.entries.append((kind, idx if kind == "model" else name,
                                     None if kind == "model" else idx))
                psyms.append(sym)
        self.param_symbols = psyms
        args = [states, ins, psyms, struct]
        self.nonlinear = nonlinear is not None
        self._outputs_fn = sp.lambdify(args, outs, modules="numpy", cse=True)
        self._derivs_fn = sp.lambdify(args, ders, modules="numpy", cse=True) \
            if ders else None
        nx, nu, ny = len(states), len(ins), len(outs)
        self.shape = (nx, nu, ny)
        self.linear = self.constant = False
        self._jac = None
        self._jac_args = (outs, ders, args)
        if not self.nonlinear:
            v = list(states) + list(ins)
            # affine in (x, u) implies polynomial: a block that is not
            # (the laws, the observers: the model's F, G) is nonlinear,
            # and its Jacobians are derived on first use only
            if all(e.is_polynomial(*v) for e in outs + ders):
                free = set().union(*[e.free_symbols for e in
                                     self._jacobian_exprs()]) \
                    if nx + ny else set()
                # the structural constants are fixed per agent
                self.linear = not (free & set(v))
                # an affine block (a constant term, e.g. an observer's
                # -L p of a model with a constant F) is a StateSpace only
                # if that term is zero for every parameter value
                zero = {sym: sp.S.Zero for sym in v}
                offset_free = all(sp.sympify(e).xreplace(zero).is_zero
                                  for e in outs + ders)
                self.constant = self.linear and offset_free and \
                    not (free & set(psyms))

    def _jacobian_exprs(self):
        if getattr(self, "_J", None) is None:
            outs, ders, args = self._jac_args
            states, ins = args[0], args[1]
            nx, nu, ny = len(states), len(ins), len(outs)
            J = []
            if nx:
                J += _flatten([sp.Matrix(ders).jacobian(states)])
            if nx and nu:
                J += _flatten([sp.Matrix(ders).jacobian(ins)])
            if ny and nx:
                J += _flatten([sp.Matrix(outs).jacobian(states)])
            if ny and nu:
                J += _flatten([sp.Matrix(outs).jacobian(ins)])
            self._J = J
        return self._J

    def _jacobian_function(self):
        """The lambdified Jacobians (derived on first use)."""
        if self._jac is None:
            self._jac = sp.lambdify(self._jac_args[2],
                                    self._jacobian_exprs(),
                                    modules="numpy", cse=True)
        return self._jac

    def output(self, x, u, p, s):
        """The outputs at ``(x, u)``, parameters `p` and structural
        constants `s` (`structure_values`)."""
        return _array(self._outputs_fn(x, u, p, s), self.shape[2])

    def derivative(self, x, u, p, s):
        """The state derivative (as `output`)."""
        return _array(self._derivs_fn(x, u, p, s), self.shape[0])

    def jacobian(self, x, u, p, s):
        """``(A, B, C, D)`` at ``(x, u)``, parameters `p` and structural
        constants `s`."""
        nx, nu, ny = self.shape
        if self.nonlinear:
            raise TypeError("a block with a NonlinearGain observer has no "
                            "exact Jacobian (it is linearised by complex "
                            "step)")
        flat = np.asarray(self._jacobian_function()(x, u, p, s),
                          dtype=float).reshape(-1)
        out, k = [], 0
        for r, c in ((nx, nx), (nx, nu), (ny, nx), (ny, nu)):
            if r and c:
                out.append(flat[k:k + r * c].reshape(r, c))
                k += r * c
            else:
                out.append(np.zeros((r, c)))
        return tuple(out)

    def input_labels(self, neighbour_names):
        """The input names, the neighbours' named; the leader's exosystem
        state is ``leader__v0[k]`` (the leader block's ``v0``, read as a
        node's signal: `ClosedLoop` resolves ``leader__``)."""
        out = []
        for kind, sig, l in self._inputs:
            if kind == "neighbour":
                k, name = sig
                out.append(f"{neighbour_signal(neighbour_names[k], name)}"
                           f"[{l}]")
            elif kind == "leader" and sig == "v0":
                out.append(f"{neighbour_signal('leader', sig)}[{l}]")
            else:
                out.append(f"{sig}[{l}]")
        return out


def _array(vals, size):
    out = np.array(vals)
    if out.dtype.kind != "c":
        out = out.astype(float, copy=False)
    return out.reshape(size)


@functools.lru_cache(maxsize=4096)
def _generated(definition, block, n_neighbours, pinned, nonlinear):
    return GeneratedBlock(definition, block, n_neighbours, pinned, nonlinear)


def generate_block(definition, block, agent, neighbours, h, defaults,
                   name=None, ndo_gain=None, structure=None):
    """The python-control system of block `block` of one agent.

    Parameters
    ----------
    definition : AgentDefinition
    block : str
        The block key (``ndo1``, ``law1``, ...).
    agent : str
        The agent's name (prefix of its parameter names).
    neighbours : dict
        ``{neighbour name: a_ij}`` in `Topology.neighbours` order.
    h : float
        The agent's pinning weight.
    defaults : dict
        ``{name: value}`` of the agent's gains and model parameters
        (`masndo.protocols.params.default_values`).
    name : str, optional
        The system's name (``<agent>_<block>`` by default).
    ndo_gain : (q, NonlinearGain), optional
        A nonlinear observer design for block ``ndo{q}``.
    structure : SwitchingStructure, optional
        The structural constants as a function of time (a switching
        network: `neighbours` and `h` are then the union's); a block that
        reads them is a `NonlinearIOSystem` taking them at each call's t.

    Returns
    -------
    control.StateSpace or control.NonlinearIOSystem
    """
    g = _generated(definition, block, len(neighbours), float(h) != 0.0,
                   None if ndo_gain is None else tuple(ndo_gain))
    st = structure_values(neighbours, h)
    name = name or f"{agent}_{block}"
    inputs = g.input_labels(list(neighbours))
    res = _Resolver(definition, agent, defaults, g.entries)
    if structure is not None and g.structural:
        return _switching_block(g, res, structure, defaults, agent, name,
                                inputs)
    if g.constant and g.shape[1]:
        A, B, C, D = g.jacobian(np.zeros(g.shape[0]), np.zeros(g.shape[1]),
                                res.default, st)
        return ct.ss(A, B, C, D, inputs=inputs, outputs=g.outputs,
                     states=g.states or None, name=name)
    params = {f"{agent}_{nm}": defaults[nm] for nm in res.names}

    def outfcn(t, x, u, params):
        return g.output(x, u, res(params), st)

    def derivative(t, x, u, params):
        return g.derivative(x, u, res(params), st)

    updfcn = derivative if g.shape[0] else None

    sys = ct.nlsys(updfcn, outfcn, inputs=inputs, outputs=g.outputs,
                   states=g.states or None, name=name, params=params)
    if g.nonlinear:
        return mark_complex_step(sys)

    def jacobian(t, x, u):
        """Exact, from the protocol's SymPy definition, at the block's
        current parameter values (python-control's, set by a run or
        `masndo.control_adapter.update_params`)."""
        return g.jacobian(x, u, res(_ct.current_params(sys)), st)

    set_jacobian(sys, jacobian)
    if g.linear:
        zx, zu = np.zeros(g.shape[0]), np.zeros(g.shape[1])
        _ct.facts(sys)["linear"] = lambda params: g.jacobian(
            zx, zu, res(params), st)
        _ct.facts(sys)["offset"] = lambda params: (
            g.derivative(zx, zu, res(params), st) if g.shape[0] else
            np.zeros(0), g.output(zx, zu, res(params), st))
    return sys


def _switching_block(g, res, structure, defaults, agent, name, inputs):
    """`generate_block` of a block that reads the structural constants of
    a switching network: `structure` (a `SwitchingStructure`) gives them
    at each call's t, in the functions and in the exact Jacobian; no
    linear fact (its matrices change at the switches)."""
    params = {f"{agent}_{nm}": defaults[nm] for nm in res.names}

    def outfcn(t, x, u, params):
        return g.output(x, u, res(params), structure(t))

    def derivative(t, x, u, params):
        return g.derivative(x, u, res(params), structure(t))

    sys = ct.nlsys(derivative if g.shape[0] else None, outfcn,
                   inputs=inputs, outputs=g.outputs,
                   states=g.states or None, name=name, params=params)
    # declared, not probed: a probe at one t sees one graph's edges only
    sys.direct_feedthrough = {lab for lab, sym in zip(inputs, g.input_symbols)
                              if sym in g.output_reads}
    if g.nonlinear:
        return mark_complex_step(sys)

    def jacobian(t, x, u):
        """Exact, from the protocol's SymPy definition, at the block's
        current parameter values and the graph active at `t`."""
        return g.jacobian(x, u, res(_ct.current_params(sys)), structure(t))

    set_jacobian(sys, jacobian)
    return sys


def standalone_block(protocol, compiled_model, block, values,
                     neighbours=None, h=0.0, name=None, ndo_gain=None):
    """One block generated on its own (outside a `Network`): block
    `block` of `protocol`'s definition for the model of `compiled_model`
    (a `CompiledModel`, whose parameter values are the defaults), with the
    gains `values` (``{name: array}``), neighbours ``{name: a_ij}`` and
    pinning `h`; the agent prefix is empty (parameters ``_C1``)."""
    from masndo.protocols import get_protocol
    model = compiled_model.model
    d = get_protocol(protocol).definition(model, True)
    defaults = dict(compiled_model.params)
    m = model.m
    gains = d.gains()
    for gname, G in gains.items():          # unused gains: any value
        defaults[gname] = np.zeros(G.shape if G.cols > 1 else (m,))
    defaults.update(_checked_block_input(d, block, name or block, values,
                                         neighbours, h, gains, m))
    return generate_block(d, block, "", dict(neighbours or {}), h, defaults,
                          name=name or block, ndo_gain=ndo_gain)


def _checked_block_input(definition, block, name, values, neighbours, h,
                         gains, m):
    """`values` coerced to the gains' shapes, after checking `block`,
    `values`, `neighbours` and `h` for `standalone_block`: every problem
    is raised at once (`DimensionError`), each naming its argument."""
    from masndo.blocks.gains import as_matrix, as_vector
    from masndo.errors import DimensionError
    from masndo.problems import Problems
    p = Problems(f"block {name!r}", error=DimensionError, what="arguments")
    blocks = [b.name for b in definition.blocks]
    model = definition.model
    if block not in blocks:
        p.add("q" if block[-1:].isdigit() else "block",
              f"the model {model.name!r} (n = {model.n}) has no block "
              f"{block!r}; its blocks are {blocks}", block,
              "a level between 1 and n (a filter: 1 to n - 1)")
    out = {}
    for gname, value in values.items():
        G = gains.get(gname)
        try:
            if G is not None and G.cols > 1:
                out[gname] = as_matrix(value, m, gname.lstrip("_"),
                                       positive_definite=False)
            elif G is not None:
                out[gname] = as_vector(value, m, gname.lstrip("_"))
            else:
                out[gname] = value
        except DimensionError as e:
            p.add(None, str(e))
    for j, (other, a) in enumerate(dict(neighbours or {}).items()):
        if not isinstance(other, str) or not other:
            p.add(f"neighbours (entry {j})", "a neighbour is named by its "
                  "agent's name, a non-empty str", other)
        p.number(f"neighbours[{other!r}]", a, positive=True,
                 fix="a weight a_ij > 0 (leave out an agent it does not "
                     "receive from)")
    p.number("h", h, nonnegative=True,
             fix="the pinning weight, >= 0 (0: not pinned)")
    p.raise_if_any()
    return out


def linear_matrices(sys, params=None):
    """``(A, B, C, D)`` of a generated linear block (one with parameters:
    the DSC filter) at python-control parameters `params` (its defaults
    if None), or None for any other block.  The block is affine:
    ``dx/dt = A x + B u + c``, ``y = C x + D u + e`` (`linear_offsets`)."""
    fn = _ct.fact(sys, "linear")
    if not callable(fn):
        return None
    return fn(params)


def linear_offsets(sys, params=None):
    """``(c, e)``, the constant terms of a generated linear block's
    derivative and output (`linear_matrices`) at `params`: zero unless
    its equations have a constant term (e.g. an observer's ``-L p`` of a
    model with a constant F^q)."""
    return _ct.fact(sys, "offset")(params)


def agent_controller(definition, agent, neighbours, h, defaults,
                     ndo_gains=None, structure=None):
    """Every controller block of one agent: ``{block key: system}`` in the
    definition's block order.  `ndo_gains` lists the agent's observer
    designs (level 1..n); a `NonlinearGain` among them is generated through
    implemented functions.  `structure` (a `SwitchingStructure`): a
    switching network's agent, `neighbours` and `h` the union's."""
    out = {}
    for blk in definition.blocks:
        ng = ndo_design(blk.name, ndo_gains) if blk.states else None
        out[blk.name] = generate_block(definition, blk.name, agent,
                                       neighbours, h, defaults,
                                       ndo_gain=ng, structure=structure)
    return out


class _Initial:
    """A block's initial state as a function of the agent's signals."""

    def __init__(self, definition, block, n_neighbours, pinned,
                 nonlinear=None):
        a = definition.symbols
        blk = definition.block(block)
        subs, struct, _ = _structure(a, n_neighbours, pinned)
        struct = struct[:2]                 # deg, h (no neighbour reads)
        if nonlinear is not None:
            subs.update(_nonlinear_subs(a, *nonlinear))
        exprs = []
        for sname, (syms, _) in blk.states.items():
            e = blk.initial.get(sname)
            e = sp.zeros(len(syms), 1) if e is None else sp.Matrix(e)
            exprs += [sp.sympify(v).xreplace(subs) for v in e]
        free = set().union(*[e.free_symbols for e in exprs]) if exprs \
            else set()
        from masndo.protocols.base import parameter_entries
        self.entries, psyms = [], []
        for name, idx, sym in parameter_entries(definition):
            if sym in free:
                kind = "model" if name == "model" else "gain"
                self.entries.append((kind, idx if kind == "model" else name,
                                     None if kind == "model" else idx))
                psyms.append(sym)
        sig = sorted((s for s in free if s not in set(psyms) | set(struct)),
                     key=str)
        self.signals = []
        for s in sig:
            info = a.info[s]
            if info.kind in ("neighbours",):
                from masndo.errors import ProtocolError
                raise ProtocolError(f"block {block!r}: an initial value may "
                                    f"not read the neighbours")
            self.signals.append((info.kind, info.signal, info.index))
        #: whether the value reads bus signals other than the plant's
        self.reads_bus = any(k in ("own", "state") for k, _, _ in
                             self.signals)
        self._fn = sp.lambdify([sig, psyms, struct], exprs,
                               modules="numpy", cse=True)
        self.size = len(exprs)

    def __call__(self, signals, p, s):
        return _array(self._fn(signals, p, s), self.size)


class _AgentInitial:
    """`_Initial` with one agent's structural constants bound."""

    def __init__(self, init, s):
        self._init, self._s = init, s[:2]
        self.entries, self.signals = init.entries, init.signals
        self.reads_bus, self.size = init.reads_bus, init.size

    def __call__(self, signals, p):
        return self._init(signals, p, self._s)


@functools.lru_cache(maxsize=4096)
def _initial(definition, block, n_neighbours, pinned, nonlinear):
    return _Initial(definition, block, n_neighbours, pinned, nonlinear)


def initial_function(definition, block, neighbours, h, ndo_gain=None,
                     values=None):
    """The initial state of `block` of an agent (None if it has no
    states): an object with ``signals`` (the ``(kind, signal, index)`` it
    reads: ``plant``/``own`` bus signals, ``leader``, ``state``),
    ``entries`` (its parameters) and ``__call__(signal values, p)``.
    `values` (``[deg, h, ..]``) gives the structural constants when they
    are not those of `neighbours` and `h` (a switching network: the
    graph active at the start, `neighbours` and `h` the union's)."""
    if not definition.block(block).states:
        return None
    init = _initial(definition, block, len(neighbours), float(h) != 0.0,
                    None if ndo_gain is None else tuple(ndo_gain))
    return _AgentInitial(init, structure_values(neighbours, h)
                         if values is None else np.asarray(values, float))
