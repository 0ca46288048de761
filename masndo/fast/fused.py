"""The fused fast path: the whole closed loop as one right-hand side.

`FusedLoop(network)` builds, from the same `Network` that
`Network.closed_loop` interconnects, one right-hand side that evaluates
all agents at once.  Agents are grouped by model; each group's code is
generated from the protocol's definition (`Network.definition`, a
`masndo.protocols.AgentDefinition`) as straight-line code per agent
(`masndo.fast.compiled.program`): the controller's blocks in
``AgentDefinition.order``, the plant's right-hand side (the model's
definition), the derivatives and the outputs in the `Protocol.outputs`
layout.  One evaluation has two passes: every agent's messages
(`Protocol.messages`, which may not read the neighbours), then each
agent's aggregates ``sum_j a_ij msg_j`` (the graph coupling, a sparse
operator outside the generated code) and its straight-line code.  It
integrates with scipy's `solve_ivp` (or the compiled RK45) and returns a
`SimulationResult` with the interconnect's signal names (``A1_y[0]``
...), so metrics, plots, reports and saving work on either path;
`FusedLoop.simulate_metrics` runs the same steps and keeps only the
metrics (a `MetricsResult`, its memory a few states whatever the
horizon: for large networks).

Gains and model parameters are numbers per agent, a flat array in
`masndo.protocols.parameter_entries` order, set by python-control's
names (`params`: ``A1_C1``, or ``C1`` for every agent;
`masndo.protocols.params`): a new value needs no new code.

Only native plants with `LinearGain` observers are fused; a network with
FMU or other swapped plants, nonlinear observer gains, or a model with
events (``model.has_events``: ``sign``/``Piecewise`` terms, which need the
event-aware drivers) is refused with a message pointing to the
interconnect path.

Two backends print the same generated program.  ``"numba"`` (the default
when numba imports) is `masndo.fast.compiled`: numba kernels, one
straight-line pass per agent, and scipy's RK45 compiled (`masndo bench`
measures both backends).  ``"numpy"`` prints the same statements as numpy
code vectorised over a group's agents, with scipy's `solve_ivp`; it runs
where numba does not import and computes the initial state.  Both run
the watchdog of `masndo.loop.simulate` (a blow-up or a collapsing step
size stops the run with a `SimulationError`).  The compiled kernels run
on numba's threads from `masndo.fast.compiled.PARALLEL_FROM_AGENTS`
agents on.
"""

from __future__ import annotations

import contextlib
import functools
import time as _time
import types
import warnings
from collections.abc import Iterator, Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt
import scipy.sparse as sps
import sympy as sp
import control as ct
from scipy.integrate import solve_ivp

from masndo.blocks.ndo import LinearGain
from masndo.blocks.signals import closed_loop_label, vec
from masndo.errors import DimensionError, SettingsError, SimulationError
from masndo.progress import Progress
from masndo.loop.schedule import switch_settings
from masndo.loop.simulate import SimulationResult

if TYPE_CHECKING:
    from masndo.fast.compiled import CompiledLoop
    from masndo.loop.network import Network
    from masndo.protocols.base import Protocol

__all__ = ["FusedLoop", "FusedResult", "MetricsResult", "BACKENDS",
           "agent_outputs"]

#: The values of the ``backend`` argument of `FusedLoop`: ``"numba"``
#: (the compiled kernels), ``"numpy"`` (vectorised numpy) and ``"auto"``
#: (numba when it imports).
BACKENDS = ("auto", "numba", "numpy")
STATUS_OK = "The solver successfully reached the end of the integration " \
    "interval."


# -- the generated program printed as numpy, vectorised over agents -------------

def _np_code(expr):
    from sympy.printing.numpy import NumPyPrinter
    expr = sp.sympify(expr)
    if expr.is_number:
        return repr(float(expr.evalf(17)))
    return NumPyPrinter().doprint(expr)


def _np_loads(prog, used):
    """Lines loading the input symbols `used` for every agent of a group at
    once (`GroupProgram.decode_inputs`; rows of N agents)."""
    src = {"state": "X[off + {0} * N:off + {0} * N + N]", "param": "P[{}]",
           "nbr": "agg[{}]", "lead": "lead[{}, {}]", "deg": "deg",
           "h": "h", "dist": "dist[{}]"}
    out = []
    for name, kind, idx in prog.decode_inputs(used):
        args = idx if isinstance(idx, tuple) else (idx,)
        out.append(f"    {name} = {src[kind].format(*args)}")
    return out


def numpy_source(prog):
    """The numpy printing of a `GroupProgram`: ``phase1(X, off, N, msg,
    index, deg, h, lead, P)``, ``phase2(t, X, off, N, out, Y, pos, agg,
    dist, deg, h, lead, P)`` (``Y`` None: no outputs) and ``initial(X,
    off, N, X0, agg, dist, deg, h, lead, P)``, every array a group's
    agents along its last axis (``P`` (k, N), ``agg`` (rows, N))."""
    src = ["import numpy", "", "",
           "def phase1(X, off, N, msg, index, deg, h, lead, P):"]
    l1 = prog.lines(prog.message_sinks)
    src += _np_loads(prog, prog.reads(l1, [prog.nodes[s_] for s_ in
                                           prog.message_sinks]))
    src += [f"    {n_} = {_np_code(e)}" for n_, e in l1]
    for r, s_ in enumerate(prog.message_sinks):
        src.append(f"    msg[{r}, index] = {_np_code(prog.nodes[s_])}")
    src += ["", "", "def phase2(t, X, off, N, out, Y, pos, agg, dist, deg, "
            "h, lead, P):"]
    done = set()
    l2 = prog.lines(prog.derivative, done)
    l3 = prog.lines(prog.output_sinks, done)
    used2 = prog.reads(l2, [prog.nodes[s_] for s_ in prog.derivative])
    used3 = prog.reads(l3, [prog.nodes[s_] for s_ in prog.output_sinks]) \
        - used2 - {n_ for n_, _ in l2}
    src += _np_loads(prog, used2)
    src += [f"    {n_} = {_np_code(e)}" for n_, e in l2]
    for r, s_ in enumerate(prog.derivative):
        src.append(f"    out[off + {r} * N:off + {r + 1} * N] = "
                   f"{_np_code(prog.nodes[s_])}")
    src += ["    if Y is None:", "        return"]
    src += _np_loads(prog, used3)
    src += [f"    {n_} = {_np_code(e)}" for n_, e in l3]
    for r, s_ in enumerate(prog.output_sinks):
        src.append(f"    Y[pos[{r}]] = {_np_code(prog.nodes[s_])}")
    src += ["", "", "def initial(X, off, N, X0, agg, dist, deg, h, lead, P):"]
    sinks = [s_ for _, s_ in prog.initial_sinks]
    l4 = prog.lines(sinks)
    src += _np_loads(prog, prog.reads(l4, [prog.nodes[s_] for s_ in sinks]))
    src += [f"    {n_} = {_np_code(e)}" for n_, e in l4]
    for r, s_ in prog.initial_sinks:
        src.append(f"    X0[off + {r} * N:off + {r + 1} * N] = "
                   f"{_np_code(prog.nodes[s_])}")
    src.append("    return")
    return "\n".join(src) + "\n"


def _numpy_module(prog):
    src = numpy_source(prog)
    ns = {}
    exec(compile(src, "<masndo.fast.fused generated>", "exec"), ns)
    return types.SimpleNamespace(source=src, **{k: ns[k] for k in (
        "phase1", "phase2", "initial")})


# -- one group of agents of the same model --------------------------------------

def _flat_parameters(network, index, definition, params, k):
    """The flat parameters (N, k) of agents `index` (one `definition`):
    each row `masndo.protocols.params.flat_values` of the agent's
    `Network.parameter_values`, read with the definition's
    `parameter_entries` layout worked out once (a gain's entries are its
    value's, row-major: one ravel per gain) rather than per entry."""
    from masndo.protocols.base import parameter_entries
    from masndo.protocols.params import flat_values
    entries = parameter_entries(definition)
    plan, pos = [], 0                 # (gain name or None, its size)
    while pos < len(entries):
        name = entries[pos][0]
        if name == "model":
            plan.append((None, entries[pos][1]))
            pos += 1
            continue
        size = sum(1 for e in entries[pos:] if e[0] == name)
        plan.append((name, size))
        pos += size
    P = np.empty((len(index), k))
    model_cols = [c for c, e in enumerate(entries) if e[0] == "model"]
    model_names = [entries[c][1] for c in model_cols]
    same_gains = {}                  # `_gain_key` -> a row with those gains
    shortcut = not params and _shipped_gains(network.protocol_spec) and \
        not set(model_names) & set(definition.gains())
    for j, i in enumerate(index):
        agent = network.agents[i]
        key = _gain_key(agent) if shortcut else None
        if key is not None and key in same_gains:
            P[j] = same_gains[key]
            mv = agent.model.parameter_values(agent.params)
            P[j, model_cols] = [float(mv[nm]) for nm in model_names]
            continue
        values = network.parameter_values(i, params)
        row = []
        for name, size in plan:
            if name is None:
                row.append(float(values[size]))
                continue
            v = np.asarray(values[name], dtype=float).reshape(-1)
            if v.size == size:
                row.extend(v.tolist())
            elif v.size == 1:              # a scalar for every entry
                row.extend([float(v[0])] * size)
            else:                          # not a ravel: entry by entry
                row = None
                break
        P[j] = row if row is not None else flat_values(definition, values)
        if key is not None:
            same_gains[key] = P[j].copy()
    return P


def _shipped_gains(protocol):
    """Whether `protocol`'s gains come from a shipped `gain_values`
    (`masndo.protocols`), which reads an agent's ``C``, ``tau``, ``ndo``
    and ``Dhat0`` only (with ``u_max`` and ``gains``, `_gain_key`)."""
    return type(protocol).gain_values.__module__.startswith(
        "masndo.protocols.")


def _gain_key(agent):
    """What a shipped protocol's gain values of resolved `agent` are read
    from, hashable (values as bytes); None for an agent with `Agent.gains`
    or an observer gain that is not linear (read per agent)."""
    if agent.gains:
        return None
    ndo = []
    for g in agent.ndo or []:
        if not hasattr(g, "L_matrix"):
            return None
        ndo.append((np.asarray(g.L_matrix, float).tobytes(),
                    np.asarray(g.p, float).tobytes()))

    def raw(v):
        return None if v is None else np.asarray(v, float).tobytes()
    return (id(agent.model), tuple(raw(c) for c in agent.C),
            tuple(raw(t) for t in agent.tau), tuple(ndo), raw(agent.Dhat0),
            raw(agent.u_max))



class _Group:
    """Agents of one model: their generated program, flat parameters (N,
    k), disturbances and the rows of their state block."""

    def __init__(self, network, index, messages, params):
        from masndo.fast.compiled.program import GroupProgram
        self.index = np.asarray(index)            # agent indices in network
        self.N = len(index)
        agents = [network.agents[i] for i in index]
        self.model = agents[0].model
        definition = network.definition(index[0])
        self.program = GroupProgram(definition, messages)
        n, m, s = self.model.n, self.model.m, self.model.s
        self.n, self.m, self.s = n, m, s
        self.use_ndo = network.use_ndo
        self.P = _flat_parameters(network, index, definition, params,
                                  self.program.nparams)
        self.PT = np.ascontiguousarray(self.P.T)
        self._numpy = None
        # the disturbances: sums of sinusoids, padded to one term count;
        # gathered into flat lists and scattered once (one agent's Python
        # is a few attribute reads)
        terms = [[sig for lv in a.disturbance for sig in lv] for a in agents]
        K = max([len(sig.terms) for ts in terms for sig in ts] + [1])
        nm = n * m
        self.d_amp = np.zeros((nm, K, self.N))
        self.d_freq = np.zeros((nm, K, self.N))
        self.d_phase = np.zeros((nm, K, self.N))
        self.d_offset = np.array([[sig.offset for sig in ts] for ts in terms],
                                 dtype=float).reshape(self.N, nm).T.copy()
        where, vals = [], []
        for i, ts in enumerate(terms):
            for r, sig in enumerate(ts):
                for k, t in enumerate(sig.terms):
                    where.append((r, k, i))
                    vals.append((t.amplitude, t.frequency, t.phase))
        if where:
            r_, k_, i_ = np.array(where, dtype=np.int64).T
            vals = np.array(vals, dtype=float)
            self.d_amp[r_, k_, i_] = vals[:, 0]
            self.d_freq[r_, k_, i_] = vals[:, 1]
            self.d_phase[r_, k_, i_] = vals[:, 2]
        self.rows = ([f"plant_x{q}[{l}]" for q in range(1, n + 1)
                      for l in range(m)] +
                     [f"{b}_{st}[{l}]" for b, st, l, _ in
                      self.program.states])
        self.nstates = self.program.nstates * self.N

    @property
    def numpy(self):
        """The program printed as numpy (`numpy_source`), built on first
        use."""
        if self._numpy is None:
            self._numpy = _numpy_module(self.program)
        return self._numpy

    def disturbance(self, t):
        return (self.d_amp * np.sin(self.d_freq * t + self.d_phase)).sum(
            axis=1) + self.d_offset


def _failed(what, t, message):
    return SimulationError(f"the solver failed at t = {t:.6g} s for {what}: "
                           f"{message}", time=t)


def agent_outputs(n: int, m: int, s: int,
                  protocol: str | Protocol | type[Protocol] = "corrected"
                  ) -> list[tuple[str, int]]:
    """One agent's outputs as ``[(label, size)]``, the protocol's layout.

    The layout is `masndo.protocols.Protocol.outputs`: ``y``, ``x1`` to
    ``xn``, ``u``, ``Dhat1`` to ``Dhatn``, ``D1`` to ``Dn``, ``z1``,
    ``e``, ``alpha1`` to ``alpha{n-1}`` and ``z2`` to ``zn`` for the
    shipped protocols.  `FusedLoop.output_labels`, its output positions
    and the batch metrics all follow it.

    Parameters
    ----------
    n : int
        The model's order (its number of levels, ``x1`` to ``xn``).
    m : int
        The size of each level's state (and of the output ``y``).
    s : int
        The model's number of inputs (the size of ``u``).
    protocol : str, Protocol or Protocol subclass, optional
        A registered protocol's name (`masndo.protocols.PROTOCOLS`) or a
        protocol (`masndo.protocols.get_protocol`); ``"corrected"`` by
        default.

    Returns
    -------
    list of (str, int)
        Each output signal's label and size, in the layout's order.

    Raises
    ------
    ProtocolError
        If `protocol` is neither a registered name nor a protocol.

    Examples
    --------
    >>> from masndo.fast.fused import agent_outputs
    >>> agent_outputs(2, 1, 1)[:5]
    [('y', 1), ('x1', 1), ('x2', 1), ('u', 1), ('Dhat1', 1)]
    >>> [label for label, _ in agent_outputs(2, 2, 2)]
    ... # doctest: +NORMALIZE_WHITESPACE
    ['y', 'x1', 'x2', 'u', 'Dhat1', 'Dhat2', 'D1', 'D2', 'z1', 'e',
     'alpha1', 'z2']
    """
    from masndo.protocols import get_protocol
    return [(label, size) for label, _, size in
            get_protocol(protocol).outputs(n, m, s)]


# -- the fused loop ------------------------------------------------------------

class FusedLoop:
    """The closed loop of `network` as one generated right-hand side.

    ``output_labels()`` gives the interconnect's output names in its order
    (``A1_y[0]`` ...).

    Parameters
    ----------
    network : Network
        The network whose closed loop is fused (`Network.closed_loop`
        interconnects the same loop): native plants with `LinearGain`
        observers, models without events.
    backend : str, optional
        ``"numba"`` or ``"numpy"`` (module docstring); ``"auto"`` (the
        default) is numba when it imports.  The compiled code is built on
        first use (`compiled`).
    params : mapping of str to array_like, optional
        Gains and model parameters by python-control's names (``A1_C1``
        for one agent, ``C1`` for all; `masndo.protocols.params`),
        replacing the agents' values.

    Attributes
    ----------
    network : Network
        The network given.
    backend : str
        The backend in use, ``"numba"`` or ``"numpy"``.
    N : int
        The number of agents.
    nstates : int
        The number of states of the fused loop.
    state_labels : list of str
        The fused layout's state names (``A1_plant_x1[0]`` ...), those of
        the interconnect in another order.
    params : dict
        Every parameter of the loop, ``{A1_C1: value, ...}`` (the values
        in use).

    Raises
    ------
    SettingsError
        If `backend` is not one of `BACKENDS` or is ``"numba"`` where numba
        does not import, if a name of `params` is not a parameter of the
        loop, or if the network is off the fused path (an FMU or other
        swapped plant, a nonlinear NDO gain, a model with events; the
        message points to the interconnect).

    Examples
    --------
    >>> import masndo
    >>> from masndo.fast.fused import FusedLoop
    >>> loop = FusedLoop(masndo.load_scenario("paper").network)
    >>> loop.N, loop.nstates
    (4, 40)
    >>> loop.state_labels[:2]
    ['A1_plant_x1[0]', 'A2_plant_x1[0]']
    >>> loop.output_labels()[:3]
    ['A1_y[0]', 'A1_y[1]', 'A1_x1[0]']
    >>> result = loop.simulate(horizon=0.1, t_after=0.05)
    >>> print(f"{result.metrics['tracking_error_max_after']:.3g}")
    0.713
    """

    def __init__(self, network: Network, backend: str = "auto",
                 params: Mapping[str, npt.ArrayLike] | None = None) -> None:
        from masndo.loop.sampled import is_sampled_plant
        from masndo.fast import compiled as _compiled
        from masndo.protocols.params import check_params
        if backend not in BACKENDS:
            raise SettingsError(f"`backend` must be one of {list(BACKENDS)},"
                                f" got {backend!r}")
        if backend == "auto":
            backend = "numba" if _compiled.available() else "numpy"
        elif backend == "numba" and not _compiled.available():
            raise SettingsError("`backend`='numba' needs numba, which does "
                                "not import here; install it (pip install "
                                "numba) or use backend='numpy'")
        self.backend = backend
        self._compiled: CompiledLoop | None = None
        if params:                  # (no definition list per agent else)
            check_params(network.names, [network.definition(i) for i in
                                         range(len(network.agents))], params)
        problems = []
        ag: Any                    # a resolved `Agent`: a model, gains
        for nm, ag in zip(network.names, network.agents):
            if ag.plant is not None or is_sampled_plant(ag.plant):
                problems.append(f"agent {nm} has a swapped plant")
            if network.use_ndo and not all(isinstance(g, LinearGain)
                                           for g in ag.ndo):
                problems.append(f"agent {nm} has a nonlinear NDO gain")
        events: dict[str, list[str]] = {}
        for nm, ag in zip(network.names, network.agents):
            if ag.plant is None and ag.model.has_events:
                events.setdefault(ag.model.name, []).append(nm)
        for model_name, names in events.items():
            problems.append(
                f"agent{'s' if len(names) > 1 else ''} {', '.join(names)} "
                f"ha{'ve' if len(names) > 1 else 's'} model {model_name!r}, "
                f"whose sign/Abs/Min/Max/Piecewise terms are events the "
                f"fused path does not locate (the interconnect's hybrid "
                f"driver does)")
        if problems:
            raise SettingsError(
                "the fused path simulates native plants with linear NDO "
                "gains only: " + "; ".join(problems) + ".  Use the "
                "interconnect (engine='interconnect', network.closed_loop())")
        self.network = network
        self._params = dict(params or {})
        top = network.topology
        self.N, self.m = top.N, network.m
        self.protocol, self.use_ndo = network.protocol, network.use_ndo
        self.protocol_spec = network.protocol_spec
        A = top.A if sps.issparse(top.A) else sps.csr_matrix(top.A)
        self.A = sps.csr_matrix(A, dtype=float)
        self.deg = np.asarray(self.A.sum(axis=1)).ravel()
        self.h = np.asarray(top.h, dtype=float)
        self.b = self.deg + self.h
        #: the switching topology (`masndo.loop.schedule.Schedule`) or None;
        #: `A` holds the union's edges, the weights, `deg` and `h` those of
        #: the graph in use (`use_graph`)
        self.schedule = getattr(network, "schedule", None)
        self._graph: int | None = None
        self._pinned: int | None = None
        if self.schedule is not None:
            self._graphs = [self._graph_arrays(g)
                            for g in self.schedule.graphs]
            self.use_graph(self.schedule.index_at(0.0))
        groups: dict[tuple[Any, ...], list[int]] = {}
        keys: dict[int, tuple[Any, ...]] = {}
        for i, ag in enumerate(network.agents):
            key = keys.get(id(ag.model))
            if key is None:      # one group per distinct definition
                key = keys[id(ag.model)] = (
                    type(ag.model), ag.model.name,
                    sp.srepr(ag.model.symbolic["rhs"]))
            # a saturated input is another definition (`Agent.u_max`)
            groups.setdefault(key + (ag.u_max is not None,), []).append(i)
        self.groups = []
        offset = 0
        self._offsets = []
        messages = None
        from masndo.loop.network import gc_paused
        for name, idx in groups.items():
            with gc_paused():
                g = _Group(network, idx, messages, self._params)
            messages = g.program.messages
            self.groups.append(g)
            self._offsets.append(offset)
            offset += g.nstates
        self.messages = messages
        self.nmsg = self.groups[0].program.nmsg
        self.nstates = offset
        self.leader = network.leader
        self._leader_arrays()

    @property
    def params(self) -> dict[str, Any]:
        """``{<agent>_<name>: value}`` of every gain and model parameter
        (python-control's names, `masndo.protocols.params`), the values in
        use."""
        net = self.network
        out = {}
        for i, name in enumerate(net.names):
            for key, v in net.parameter_values(i, self._params).items():
                out[f"{name}_{key}"] = v
        return out

    # -- a switching topology ----------------------------------------------

    def _graph_arrays(self, graph):
        """``(data, deg, h)`` of `graph` (a `Topology`) on the union's
        pattern `A` (weight 0 where it has no such edge)."""
        A = self.A
        rows = np.repeat(np.arange(self.N), np.diff(A.indptr))
        G = graph.A
        data = np.asarray(G[rows, A.indices], dtype=float).ravel() if \
            sps.issparse(G) else np.asarray(G, dtype=float)[rows, A.indices]
        deg = np.bincount(rows, weights=data, minlength=self.N)
        return data, deg, np.asarray(graph.h, dtype=float)

    def use_graph(self, index: int) -> None:
        """Use graph `index` of the schedule (the weights of `A`, `deg`,
        `h`, and the compiled code's arguments) from now on."""
        if index == self._graph:
            return
        data, deg, h = self._graphs[index]
        A = self.A
        self.A = sps.csr_matrix((data, A.indices, A.indptr), shape=A.shape)
        self.deg, self.h = deg, h
        self.b = deg + h
        self._graph = index
        if self._compiled is not None:
            self._compiled.set_graph(self.A.data, deg, h)

    def _select(self, t):
        """A switching loop evaluated at `t`: the graph of the pinned
        segment, else the schedule's at `t` (`Schedule.index_at`)."""
        if self.schedule is not None:
            self.use_graph(self._pinned if self._pinned is not None
                           else self.schedule.index_at(t))

    @contextlib.contextmanager
    def segment(self, index: int) -> Iterator[FusedLoop]:
        """Pin graph `index` for the duration of the ``with`` block (as
        `masndo.blocks.generated.ActiveGraph.segment`)."""
        old, self._pinned = self._pinned, int(index)
        self.use_graph(index)
        try:
            yield self
        finally:
            self._pinned = old

    # -- signals -----------------------------------------------------------

    def _leader_arrays(self):
        """The leader's sums of sinusoids as arrays (`leader_signals`); an
        exosystem state v0 an agent reads
        (`masndo.blocks.sources.exosystem_states`) rides along as k more
        components after y_r's m, whose derivative rows are zero."""
        comps = list(self.leader)
        ders = [3] * len(comps)
        if self.network.reads_exosystem:
            from masndo.blocks.sources import exosystem_states
            states = exosystem_states(self.leader)
            comps += states
            ders += [1] * len(states)
        m = len(comps)
        K = max([len(c.terms) for c in comps] + [1])
        self._lr = np.zeros((3, m, K))                  # amplitude * w^k
        self._lw = np.zeros((m, K))
        self._lp = np.zeros((3, m, K))
        self._lo = np.array([c.offset for c in comps])
        for l, c in enumerate(comps):
            for k, t in enumerate(c.terms):
                for j in range(ders[l]):
                    self._lr[j, l, k] = t.amplitude * t.frequency ** j
                    self._lp[j, l, k] = t.phase + j * np.pi / 2
                self._lw[l, k] = t.frequency

    def leader_signals(self, t: float) -> npt.NDArray[np.float64]:
        """``(yr, dyr, ddyr)``, (3, m); with an exosystem state (an agent
        reads it), (3, m + k), v0 in row 0 after y_r (`_leader_arrays`)."""
        out = np.sum(self._lr * np.sin(self._lw * t + self._lp), axis=-1)
        out[0] += self._lo
        return out

    def _messages(self, X, lead):
        """Every agent's messages (rows, N) and their aggregates ``sum_j
        a_ij msg_j`` (the numpy program's first pass)."""
        msg = np.empty((self.nmsg, self.N))
        for g, o in zip(self.groups, self._offsets):
            idx = g.index
            g.numpy.phase1(X, o, g.N, msg, idx, self.deg[idx], self.h[idx],
                           lead, g.PT)
        return msg, np.asarray((self.A @ msg.T).T)

    def _numpy_eval(self, t, X, Y=None):
        X = np.asarray(X, dtype=float)
        lead = self.leader_signals(t)
        _, agg = self._messages(X, lead)
        out = np.empty(self.nstates)
        pos = self._output_positions() if Y is not None else [None] * len(
            self.groups)
        for g, o, p in zip(self.groups, self._offsets, pos):
            idx = g.index
            g.numpy.phase2(t, X, o, g.N, out, Y, p, agg[:, idx],
                           g.disturbance(t), self.deg[idx], self.h[idx],
                           lead, g.PT)
        return out, lead

    @property
    def compiled(self) -> CompiledLoop | None:
        """The `masndo.fast.compiled.CompiledLoop` of this loop (numba
        backend), built on first use; None on the numpy backend."""
        if self.backend != "numba":
            return None
        if self._compiled is None:
            from masndo.fast.compiled import CompiledLoop
            self._compiled = CompiledLoop(self)
        return self._compiled

    def rhs(self, t: float, X: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """``dX/dt`` at ``(t, X)`` (on the backend; a switching loop with
        the graph active at `t`)."""
        self._select(t)
        comp = self.compiled               # None on the numpy backend
        if comp is not None:
            return comp.rhs(t, X)
        return self._numpy_eval(t, X)[0]

    def jacobian(self, t: float, X: npt.ArrayLike,
                 sparse: bool | None = None
                 ) -> npt.NDArray[np.float64] | sps.csr_matrix:
        """The exact ``d rhs / dX`` at ``(t, X)``, (nstates, nstates) in
        the fused layout (`state_labels`), generated from the same
        programs as `rhs` (`masndo.fast.compiled.jacobian`; a switching
        loop with the graph active at `t`).  `sparse`: a scipy CSR matrix
        (default from `masndo.fast.compiled.jacobian.SPARSE_FROM_AGENTS`
        agents)."""
        from masndo.fast.compiled.jacobian import fused_jacobian
        return fused_jacobian(self).matrices(t, X, sparse=sparse,
                                             which="A")[0][0]

    def output_jacobian(self, t: float, X: npt.ArrayLike,
                        sparse: bool | None = None
                        ) -> npt.NDArray[np.float64] | sps.csr_matrix:
        """The exact ``d outputs / dX`` at ``(t, X)``, (outputs, nstates):
        rows in `output_labels` order, columns in the fused layout (as
        `jacobian`)."""
        from masndo.fast.compiled.jacobian import fused_jacobian
        return fused_jacobian(self).matrices(t, X, sparse=sparse,
                                             which="C")[2][0]

    # -- states and outputs in the interconnect's names ---------------------

    @property
    def state_labels(self) -> list[str]:
        """The fused layout's state names (``A1_plant_x1[0]`` ...), group
        by group, row by row, agent by agent."""
        labels: list[Any] = [None] * self.nstates
        for g, o in zip(self.groups, self._offsets):
            names = [self.network.names[i] for i in g.index]
            N = g.N
            for r, row in enumerate(g.rows):
                for j in range(N):
                    labels[o + r * N + j] = f"{names[j]}_{row}"
        return labels

    def initial_state(self, x0: Sequence[npt.ArrayLike] | None = None
                      ) -> npt.NDArray[np.float64]:
        """The interconnect's consistent initial state, in this layout:
        plants at x0, every block state at its `Block.initial` value
        (``eta(0) = Dhat0 - P(x0)``, filters at ``abar^q(0) =
        alpha^q(0)``), evaluated in block order: the definition's initial
        values are evaluated again until no state changes (one pass per
        state that starts at a value depending on another).  `x0` (one
        array per agent, in agent order; each its `Agent.x0`'s shape)
        replaces the agents' plant states (an ensemble's run,
        `masndo.fast.compiled.ensemble`)."""
        X = np.zeros(self.nstates)
        self._select(0.0)
        if x0 is None:
            x0 = [a.x0 for a in self.network.agents]
        for g, o in zip(self.groups, self._offsets):
            plant = np.stack([x0[i] for i in g.index]).T       # (nm, N)
            X[o:o + g.program.nplant * g.N] = plant.reshape(-1)
        lead = self.leader_signals(0.0)
        passes = 2 + max(len(g.program.initial_sinks) for g in self.groups)
        for _ in range(passes):
            _, agg = self._messages(X, lead)
            new = X.copy()
            for g, o in zip(self.groups, self._offsets):
                idx = g.index
                g.numpy.initial(X, o, g.N, new, agg[:, idx],
                                g.disturbance(0.0), self.deg[idx],
                                self.h[idx], lead, g.PT)
            if np.array_equal(new, X):
                return X
            X = new
        raise SimulationError(
            f"protocol {self.protocol!r}: the initial values of the block "
            f"states (`Block.initial`) did not settle in {passes} passes; an "
            f"initial value may not depend on itself through other states")

    def output_labels(self) -> list[str]:
        """The interconnect's output labels (`ClosedLoop` order)."""
        net = self.network
        labels = []
        for i, name in enumerate(net.names):
            model: Any = net.agents[i].model     # resolved: n, m, s set
            base = [v for b, k in agent_outputs(model.n, model.m, model.s,
                                                self.protocol_spec)
                    for v in vec(b, k)]
            labels += [closed_loop_label(name, v) for v in base]
        return labels + vec("yr", net.m)

    def _output_positions(self):
        """For each group, the output index of each (row, agent): rows in
        the per-agent order of `output_labels`."""
        if getattr(self, "_positions", None) is not None:
            return self._positions
        sizes = np.zeros(self.N, dtype=np.int64)
        width = {}
        for g in self.groups:       # every agent of a group: one layout
            width[id(g)] = sum(k for _, k in agent_outputs(
                g.model.n, g.model.m, g.model.s, self.protocol_spec))
            sizes[g.index] = width[id(g)]
        start = np.concatenate([[0], np.cumsum(sizes)])
        self._positions = [
            np.arange(width[id(g)], dtype=np.int64)[:, None] +
            start[np.asarray(g.index)][None, :] for g in self.groups]
        self._yr_position = int(start[-1])
        return self._positions

    def outputs(self, t: float, X: npt.ArrayLike
                ) -> npt.NDArray[np.float64]:
        """The interconnect's outputs at ``(t, X)``, in `output_labels`
        order (on the backend; a switching loop with the graph active at
        `t`)."""
        self._select(t)
        comp = self.compiled               # None on the numpy backend
        if comp is not None:
            return comp.outputs(t, X)
        self._output_positions()
        Y = np.empty(self._yr_position + self.m)
        _, lead = self._numpy_eval(t, X, Y)
        Y[self._yr_position:] = lead[0, :self.m]
        return Y

    def outputs_at(self, ts: npt.ArrayLike, Xs: npt.NDArray[np.float64],
                   graph: npt.ArrayLike | None = None
                   ) -> npt.NDArray[np.float64]:
        """The outputs (`outputs`) at the times `ts` (T,) of the states `Xs`
        (nstates, T), shape (outputs, T); for a switching loop `graph`
        gives the graph of each time (the solution's ``segment``), the
        schedule's at each t by default."""
        ts = np.asarray(ts, dtype=float)
        if self.schedule is not None and graph is None:
            graph = np.array([self.schedule.index_at(t) for t in ts])
        if graph is None:
            return self._outputs_at(ts, Xs)
        self._output_positions()
        Y = np.empty((self._yr_position + self.m, ts.size))
        for g in np.unique(graph):
            k = np.flatnonzero(graph == g)
            with self.segment(g):
                Y[:, k] = self._outputs_at(ts[k], Xs[:, k])
        return Y

    def _outputs_at(self, ts, Xs):
        if self.backend == "numba":
            return self.compiled.outputs_at(ts, Xs)
        return np.column_stack([self.outputs(t, Xs[:, k])
                                for k, t in enumerate(ts)])

    # -- simulation --------------------------------------------------------

    def _run_settings(self, horizon, dt, method, rtol, atol, X0,
                      max_state, max_steps, progress, what):
        """A run's checked settings (`masndo.loop.simulate.check_settings`),
        output times, initial state (`X0` checked, or `initial_state`)
        and `rtol` (at least 100 eps, as scipy's): ``(settings, timepts,
        X0, rtol)``; refused before the first step."""
        from masndo.loop.simulate import check_settings, output_times
        s = check_settings(horizon=horizon, dt=dt, method=method, rtol=rtol,
                           atol=atol, max_state=max_state,
                           max_steps=max_steps, progress=progress)
        rtol, max_state = s["rtol"], s["max_state"]
        timepts = output_times(s["horizon"], s["dt"])
        if X0 is None:
            X0 = self.initial_state()
        else:
            X0 = np.asarray(X0, dtype=float)
            if X0.shape != (self.nstates,) or not np.all(np.isfinite(X0)):
                raise DimensionError(
                    f"`X0` must be {self.nstates} finite numbers in the "
                    f"fused layout (`state_labels`), got shape {X0.shape}; "
                    f"start from fused.initial_state(), or map an "
                    f"interconnect state by its labels")
        if np.max(np.abs(X0)) >= max_state:
            raise SimulationError(
                f"{what} starts beyond max_state = {max_state:g} (max |x(0)| "
                f"= {np.max(np.abs(X0)):.6g}, observer states included); "
                f"raise max_state", time=0.0)
        if rtol < 100 * np.finfo(float).eps:          # as scipy's solve_ivp
            warnings.warn(f"`rtol` = {rtol:g} is below 100 * eps; using "
                          f"{100 * np.finfo(float).eps:g}", stacklevel=3)
            rtol = 100 * np.finfo(float).eps
        return s, timepts, X0, rtol

    def integrate(self, horizon: float = 20.0, dt: float = 0.01,
                  method: str = "RK45", rtol: float = 1e-6,
                  atol: float = 1e-8, X0: npt.ArrayLike | None = None,
                  max_state: float = 1e6, max_steps: int | None = None,
                  progress: bool = False, what: str = "the closed loop"
                  ) -> tuple[Any, int, float]:
        """Integrate at the output times ``0, dt, ..., horizon``; returns
        ``(solution, rhs evaluations, seconds)``, the solution with
        ``t`` and ``y`` as `solve_ivp`'s.  RK45 on the numba backend is the
        compiled integrator (`masndo.fast.compiled.dopri`); every other case is
        scipy's `solve_ivp` (with the compiled right-hand side on numba).
        The settings are `masndo.loop.simulate.check_settings`'s; a state
        beyond `max_state`, a step size that collapses (the watchdog of
        `masndo.loop.simulate`) or a solver failure raises
        `SimulationError` with the time (`what` names the system).  The
        compiled integrator draws its progress bar when it ends.

        Parameters
        ----------
        horizon, dt, method, rtol, atol, max_state, max_steps, progress
            As `masndo.loop.simulate.simulate`'s (checked by its
            `check_settings`).
        X0 : array_like (nstates,), optional
            The initial state in the fused layout (default:
            `initial_state`).
        what : str, optional
            How error messages name the system.

        Returns
        -------
        solution : object
            With ``t`` (K,) and ``y`` (nstates, K) as `solve_ivp`'s, and
            ``steps`` (a switching loop's also ``segment``: the graph of
            each output time).
        evaluations : int
            The right-hand side's evaluations.
        seconds : float
            The wall time of the integration.

        Raises
        ------
        SettingsError
            If a setting is out of range.
        DimensionError
            If `X0` is not `nstates` finite numbers.
        ResourceError
            If the output times would be too many (`check_settings`).
        SimulationError
            If the loop starts or goes beyond `max_state`, the step size
            collapses or the solver fails.
        """
        s, timepts, X0, rtol = self._run_settings(
            horizon, dt, method, rtol, atol, X0, max_state, max_steps,
            progress, what)
        horizon, atol, max_state = s["horizon"], s["atol"], s["max_state"]
        if self.schedule is not None:
            return self._integrate_segments(timepts, method, rtol, atol, X0,
                                            max_state, s, what)
        return self._integrate_span(timepts, horizon, method, rtol, atol,
                                    X0, max_state, s, what)

    def _integrate_segments(self, timepts, method, rtol, atol, X0,
                            max_state, s, what):
        """`integrate` of a switching loop: segment by segment between the
        switch instants (`masndo.loop.simulate.switch_segments`), each with
        its graph (`segment`), the state carried across; the solution's
        ``segment`` gives the graph of each output time (an output time at
        a switch instant: the new graph's)."""
        from masndo.loop.simulate import switch_segments
        n = len(timepts)
        Y = np.full((self.nstates, n), np.nan)
        graph = np.zeros(n, dtype=int)
        x, calls, elapsed, steps = np.asarray(X0, dtype=float), 0, 0.0, 0
        for _, tb, idx, tseg, sel, pos in switch_segments(self.schedule,
                                                          timepts):
            with self.segment(idx):
                sol, c, e = self._integrate_span(tseg, tb, method, rtol,
                                                 atol, x, max_state, s, what)
            Y[:, sel] = sol.y[:, pos]
            graph[sel] = idx
            calls, elapsed, steps = calls + c, elapsed + e, steps + sol.steps
            x = sol.y[:, -1]
        graph[-1] = self.schedule.index_at(timepts[-1])  # right-continuous
        sol = types.SimpleNamespace(t=timepts, y=Y, nfev=calls, status=0,
                                    success=True, message=STATUS_OK,
                                    steps=steps, segment=graph)
        return sol, calls, elapsed

    def _integrate_span(self, timepts, t_end, method, rtol, atol, X0,
                        max_state, s, what):
        """`integrate` from ``timepts[0]`` to `t_end` at the times
        `timepts` (checked settings `s`)."""
        horizon = s["horizon"]
        if self.backend == "numba" and method == "RK45":
            return self._integrate_compiled(timepts, horizon, rtol, atol, X0,
                                            max_state, s, what, t_end)
        from masndo.loop.simulate import _Stopped, _Watch
        calls = [0]
        rhs = self.rhs if self.backend == "numpy" else self.compiled.rhs

        def f(t, x):
            calls[0] += 1
            return rhs(t, x)

        def blown(t, x):
            return max_state - np.max(np.abs(x))
        blown.terminal = True
        blown.direction = -1                    # crossing max_state upwards
        # the watchdog and progress bar (its own max_state test is off:
        # `blown` locates the crossing)
        watch = _Watch(horizon, np.inf, s["max_steps"], s["progress"])
        # numba's threads chosen and set once for the run, not per call
        held = contextlib.nullcontext() if self.backend == "numpy" else \
            self.compiled.run_threads()
        t0 = _time.perf_counter()
        try:
            with held:
                sol = solve_ivp(f, (float(timepts[0]), t_end), X0,
                                method=method, t_eval=timepts, rtol=rtol,
                                atol=atol, events=[blown, watch.event])
        except _Stopped as stop:
            raise stop.error(what, method) from None
        finally:
            watch.close()
        elapsed = _time.perf_counter() - t0
        if sol.status == 1:
            raise _blown(what, float(sol.t_events[0][0]), max_state)
        if not sol.success:
            raise _failed(what, float(sol.t[-1]) if sol.t.size else 0.0,
                          sol.message)
        sol.steps = watch.steps
        return sol, calls[0], elapsed

    def _integrate_compiled(self, timepts, horizon, rtol, atol, X0,
                            max_state, s, what, t_end=None):
        from masndo.loop import simulate as _sim
        t_end = horizon if t_end is None else t_end
        comp = self.compiled
        window, min_span, ulps = _sim.watchdog_limits(horizon,
                                                      s["max_steps"])
        with Progress(total=horizon, desc="simulating", unit="s",
                      enabled=s["progress"]) as bar:
            t0 = _time.perf_counter()
            status, t_stop, Y, nfev, nsteps, value = comp.integrate(
                X0, timepts, t_end, rtol, atol, max_state, window,
                min_span, ulps)
            elapsed = _time.perf_counter() - t0
            bar.update_to(t_stop)
        if status != 0:
            raise status_error(status, what, t_stop, value, max_state,
                               horizon, s["max_steps"])
        sol = types.SimpleNamespace(t=timepts, y=Y, nfev=nfev, status=0,
                                    success=True, message=STATUS_OK,
                                    steps=nsteps)
        return sol, nfev, elapsed

    def simulate(self, horizon: float = 20.0, dt: float = 0.01,
                 method: str = "RK45", rtol: float = 1e-6,
                 atol: float = 1e-8, t_after: float = 3.0,
                 X0: npt.ArrayLike | None = None,
                 U: npt.ArrayLike | None = None, max_state: float = 1e6,
                 max_steps: int | None = None, progress: bool = False,
                 params: Mapping[str, npt.ArrayLike] | None = None
                 ) -> FusedResult:
        """Integrate (`integrate`) and return a
        `masndo.loop.simulate.SimulationResult` named as the interconnect's.

        The keywords are `masndo.loop.simulate.simulate`'s, `X0` in the
        fused layout (`state_labels`); the fused loop has no inputs, so a
        non-zero `U` is refused (the disturbances are the agents').
        `params` (python-control's names, as the constructor's) runs this
        loop with those gains and model parameters instead of its own; the
        compiled code is the same, only its arguments change.

        Parameters
        ----------
        horizon, dt, method, rtol, atol, t_after, max_state, max_steps
            As `masndo.loop.simulate.simulate`'s.
        X0 : array_like (nstates,), optional
            The initial state in the fused layout (default:
            `initial_state`).
        U : array_like or None, optional
            Refused unless None or zeros (the loop has no inputs).
        progress : bool, optional
            Whether to draw a progress bar.
        params : mapping of str to array_like, optional
            Gains and model parameters for this run.

        Returns
        -------
        FusedResult
            The run, its outputs named as the interconnect's.

        Raises
        ------
        SettingsError
            If a setting is out of range, a non-zero `U` is given or a
            name of `params` is not a parameter of the loop.
        DimensionError
            If `X0` is not `nstates` finite numbers.
        ResourceError
            If the output times would be too many (`check_settings`).
        SimulationError
            If a state exceeds `max_state`, the step size collapses, the
            solver fails or an output is not finite.
        """
        from masndo.loop.simulate import check_settings, refuse_settings
        if params:
            merged = {**self._params, **params}
            return FusedLoop(self.network, self.backend, merged).simulate(
                horizon, dt, method, rtol, atol, t_after, X0, U, max_state,
                max_steps, progress)
        refuse_settings("FusedLoop.simulate", {"U": U},
                        "the fused loop has no inputs (its disturbances are "
                        "the agents' own); give the disturbances in the "
                        "network, or simulate the interconnect "
                        "(masndo.simulate(network, U=...))")
        check_settings(horizon=horizon, dt=dt, method=method, rtol=rtol,
                       atol=atol, t_after=t_after, max_state=max_state,
                       max_steps=max_steps, progress=progress)
        sol, calls, elapsed = self.integrate(horizon, dt, method, rtol, atol,
                                             X0, max_state, max_steps,
                                             progress)
        Y = self.outputs_at(sol.t, sol.y, getattr(sol, "segment", None))
        if not np.all(np.isfinite(Y)):
            k = int(np.argmax(~np.all(np.isfinite(Y), axis=0)))
            raise SimulationError(f"the closed loop has non-finite outputs "
                                  f"at t = {sol.t[k]:.6g} s", time=float(
                                      sol.t[k]))
        resp = ct.TimeResponseData(
            sol.t, Y, sol.y, np.zeros((0, len(sol.t))), issiso=False,
            output_labels=self.output_labels(),
            state_labels=self.state_labels, sysname="closed_loop",
            title="Fused closed loop")
        result = FusedResult(
            resp, self, t_after=t_after,
            settings=dict(horizon=horizon, dt=dt, method=method, rtol=rtol,
                          atol=atol, engine="fused", backend=self.backend,
                          elapsed_s=elapsed,
                          rhs_evaluations=calls, steps=sol.steps,
                          **switch_settings(self.schedule, sol.t)))
        result.params = dict(self._params) or None     # as the interconnect's
        return result


    def simulate_metrics(self, horizon: float = 20.0, dt: float = 0.01,
                         method: str = "RK45", rtol: float = 1e-6,
                         atol: float = 1e-8, t_after: float = 3.0,
                         X0: npt.ArrayLike | None = None,
                         max_state: float = 1e6,
                         max_steps: int | None = None,
                         progress: bool = False,
                         params: Mapping[str, npt.ArrayLike] | None = None
                         ) -> MetricsResult:
        """`simulate`'s run reduced to its metrics: a `MetricsResult`,
        without the states and outputs at the output times.

        The keywords are `simulate`'s.  On the numba backend with RK45 and
        a fixed graph the compiled integrator accumulates the metrics at
        each output time
        (`masndo.fast.compiled.CompiledLoop.integrate_metrics`: the steps
        and states of `integrate`), so the memory is a few copies of the
        state, whatever the horizon; the metrics are `simulate`'s
        (`masndo.fast.batch.metrics_from_accumulators` of the same maxima
        and sums).  Other
        runs (numpy backend, other methods, a switching graph) integrate
        as `integrate` does and reduce the solution in chunks of output
        times (`masndo.fast.batch`), never holding the outputs.

        Parameters
        ----------
        horizon, dt, method, rtol, atol, t_after, X0, max_state, max_steps
            As `simulate`'s.
        progress : bool, optional
            Whether to draw a progress bar.
        params : mapping of str to array_like, optional
            Gains and model parameters for this run.

        Returns
        -------
        MetricsResult
            The run's metrics and final state.

        Raises
        ------
        SettingsError, DimensionError, ResourceError, SimulationError
            As `simulate` (a non-finite metric raises `SimulationError`).
        """
        from masndo.fast import batch
        if params:
            merged = {**self._params, **params}
            return FusedLoop(self.network, self.backend,
                             merged).simulate_metrics(
                horizon, dt, method, rtol, atol, t_after, X0, max_state,
                max_steps, progress)
        from masndo.loop.simulate import check_settings
        check_settings(horizon=horizon, dt=dt, method=method, rtol=rtol,
                       atol=atol, t_after=t_after, max_state=max_state,
                       max_steps=max_steps, progress=progress)
        what = "the closed loop"
        run_of = np.zeros(self.N, dtype=np.int64)
        if self.backend != "numba" or method != "RK45" or \
                self.schedule is not None:
            sol, calls, elapsed = self.integrate(
                horizon, dt, method, rtol, atol, X0, max_state, max_steps,
                progress)
            metrics = batch._metrics(self, sol, run_of, 1, t_after)[0]
            t_stop, x_end, steps = float(sol.t[-1]), sol.y[:, -1].copy(), \
                sol.steps
            timepts = sol.t
        else:
            metrics, x_end, t_stop, calls, steps, elapsed, timepts = \
                self._metrics_compiled(horizon, dt, rtol, atol, t_after, X0,
                                       max_state, max_steps, progress, what,
                                       run_of)
        bad = [k for k in ("tracking_error_max_after",
                           "consensus_error_max_after", "u_max_after",
                           "ndo_error_rms_after") if not np.isfinite(
                               metrics[k])]
        if bad:
            raise SimulationError(f"the closed loop has non-finite outputs "
                                  f"({', '.join(bad)} is not finite)",
                                  time=t_stop)
        return MetricsResult(metrics, x_end, timepts, dict(
            horizon=horizon, dt=dt, method=method, rtol=rtol, atol=atol,
            engine="fused", backend=self.backend, elapsed_s=elapsed,
            rhs_evaluations=calls, steps=steps, kept="metrics",
            **switch_settings(self.schedule, timepts)),
            dict(self._params) or None)

    def _metrics_compiled(self, horizon, dt, rtol, atol, t_after, X0,
                          max_state, max_steps, progress, what, run_of):
        """`simulate_metrics` on the compiled integrator (fixed graph)."""
        from masndo.fast.batch import metrics_from_accumulators
        from masndo.fast.compiled import metric_rows
        from masndo.loop import simulate as _sim
        from masndo.loop.metrics import _window
        s, timepts, X0, rtol = self._run_settings(
            horizon, dt, "RK45", rtol, atol, X0, max_state, max_steps,
            progress, what)
        _window(timepts, t_after)             # refused before the run
        comp = self.compiled
        window, min_span, ulps = _sim.watchdog_limits(s["horizon"],
                                                      s["max_steps"])
        # `integrate_metrics` chooses and sets the run's threads
        with Progress(total=s["horizon"], desc="simulating", unit="s",
                      enabled=s["progress"]) as bar:
            t0 = _time.perf_counter()
            status, t_stop, nfev, nsteps, value, x_end, acc = \
                comp.integrate_metrics(X0, timepts, s["horizon"], rtol,
                                       s["atol"], s["max_state"], window,
                                       min_span, ulps, t_after,
                                       metric_rows(self))
            elapsed = _time.perf_counter() - t0
            bar.update_to(t_stop)
        if status != 0:
            raise status_error(status, what, t_stop, value, s["max_state"],
                               s["horizon"], s["max_steps"])
        metrics = metrics_from_accumulators(acc, run_of, 1, timepts,
                                            t_after)[0]
        return metrics, x_end, t_stop, nfev, nsteps, elapsed, timepts


class FusedResult(SimulationResult):
    """A `SimulationResult` of the fused loop.

    Its `metrics` are reduced from the outputs by index (rows of
    `masndo.fast.compiled.metric_rows`), vectorised over the agents
    rather than read agent by agent by label, through the per-agent
    accumulators `simulate_metrics` and the ensembles reduce
    (`masndo.loop.metrics.accumulate`,
    `masndo.fast.batch.metrics_from_accumulators`); the same values.
    `FusedLoop.simulate` makes it; its constructor is
    `SimulationResult`'s.

    Parameters
    ----------
    response : control.TimeResponseData
        The run's output times, outputs and states, with the
        interconnect's output labels and the fused layout's state labels.
    loop : FusedLoop
        The fused loop that ran.
    t_after : float, optional
        The start of the metrics' window (3.0 s by default).
    settings : mapping, optional
        The run's settings (horizon, output step, method, tolerances,
        engine, backend, wall time).
    events : iterable of masndo.events.Event, optional
        The run's events (none on the fused path).
    terminated : masndo.events.Event or None, optional
        The event that ended the run (None on the fused path).
    params : mapping or None, optional
        The python-control ``params`` of the run (None: the defaults).
    messages : dict or None, optional
        A sampled run's message counts (None for a continuous run).

    Raises
    ------
    UnknownNameError
        `signal`: a label that is not an output; `agent_signal`: an agent
        or signal that has no output (as `SimulationResult`'s).
    SettingsError
        `metrics`: if no output time is at or after `t_after`
        (`FusedLoop.simulate` does not refuse a `t_after` beyond the
        horizon).
    masndo.outputs.OutputDirectoryError
        `save`: as `SimulationResult.save` (a `path` that is a file, a
        non-empty directory `save` did not write, or not writable).

    Examples
    --------
    >>> import masndo
    >>> from masndo.fast.fused import FusedLoop, FusedResult
    >>> loop = FusedLoop(masndo.load_scenario("paper").network)
    >>> result = loop.simulate(horizon=0.1, t_after=0.05)
    >>> isinstance(result, FusedResult), result.settings["engine"]
    (True, 'fused')
    >>> result.signal("A1_y[0]").shape
    (11,)
    >>> print(f"{result.metrics['consensus_error_max_after']:.3g}")
    0.364
    """

    loop: FusedLoop                # (the fused loop that ran)

    @functools.cached_property
    def metrics(self) -> dict[str, Any]:
        """The metrics of `masndo.loop.metrics` for this run."""
        chunk = 64                     # output times reduced at a time
        from masndo.fast.batch import metrics_from_accumulators
        from masndo.fast.compiled import metric_rows
        from masndo.loop.metrics import _window, accumulate, accumulators
        t = np.asarray(self.time)
        after = _window(t, self.t_after)
        rows = metric_rows(self.loop)
        acc = accumulators(self.loop.N)
        Y = self.response.y            # not ``outputs`` (a copy per access)
        for k0 in range(0, t.size, chunk):
            ks = np.arange(k0, min(k0 + chunk, t.size))
            accumulate(Y[:, ks], rows, ks, after[ks], acc)
        return metrics_from_accumulators(acc, np.zeros(self.loop.N, int), 1,
                                         t, self.t_after)[0]


class MetricsResult:
    """The metrics of a fused run without its time series
    (`FusedLoop.simulate_metrics`).

    Each parameter is kept as the attribute of the same name.

    Parameters
    ----------
    metrics : dict
        `masndo.loop.metrics.METRIC_KEYS` and ``t_after``, as
        `SimulationResult.metrics` of the same run.
    x_end : ndarray (nstates,)
        The state at the horizon, in the fused layout
        (`FusedLoop.state_labels`).
    time : ndarray (K,)
        The output times the metrics were taken at.
    settings : dict
        As ``SimulationResult.settings``, with ``kept="metrics"``.
    params : dict or None, optional
        The ``params`` of the run.

    Examples
    --------
    >>> import masndo
    >>> from masndo.fast.fused import FusedLoop
    >>> loop = FusedLoop(masndo.load_scenario("paper").network)
    >>> res = loop.simulate_metrics(horizon=0.1, t_after=0.05)
    >>> res.x_end.shape, res.time.size, res.settings["kept"]
    ((40,), 11, 'metrics')
    >>> print(f"{res.metrics['tracking_error_max_after']:.3g}")
    0.713
    """

    def __init__(self, metrics: dict[str, Any],
                 x_end: npt.NDArray[np.float64],
                 time: npt.NDArray[np.float64], settings: dict[str, Any],
                 params: dict[str, Any] | None = None) -> None:
        self.metrics, self.x_end, self.time = metrics, x_end, time
        self.settings, self.params = settings, params

    def __repr__(self) -> str:
        return (f"<MetricsResult {self.settings.get('horizon')} s, "
                f"{self.x_end.size} states: {self.metrics}>")


def status_error(status, what, t_stop, value, max_state, horizon,
                 max_steps):
    """The `SimulationError` of a compiled run of `what` that stopped with
    `status` (a key of `masndo.fast.compiled.dopri.STATUS`, not 0) at
    `t_stop`, `value` as the integrator returned it, under the checked
    settings `max_state`, `horizon` and `max_steps` (the watchdog's,
    `masndo.loop.simulate.watchdog_limits`).  One message per cause for
    a single run and for each run of an ensemble."""
    from masndo.loop import simulate as _sim
    if status == 1:
        return _blown(what, t_stop, max_state)
    window, min_span, _ = _sim.watchdog_limits(horizon, max_steps)
    if status == 2:
        return _sim.pace_error(what, t_stop, value, min_span / window,
                               max_steps)
    if status == 3:
        return _sim.collapse_error(what, t_stop, value)
    from masndo.fast.compiled.dopri import STATUS
    return _failed(what, t_stop, STATUS.get(status, status))


def _blown(what, t, max_state):
    from masndo.loop.simulate import blown_error
    return blown_error(what, t, max_state)
