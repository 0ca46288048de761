"""The networked closed loop, built with `control.interconnect`.

`Network` holds the description (graph, agents, leader, protocol); its
`blocks` are python-control systems named ``<agent>_<block>`` that talk over
named signals (see `masndo.blocks.signals`); `Network.closed_loop` connects
them by name and returns a `ClosedLoop`, which also knows how to compute a
consistent initial state (NDO at ``Dhat(0) = 0``, filters at
``abar^q(0) = alpha^q(0)`` level by level).

Closed-loop outputs, per agent (python-control labels, ``A1_y[0]``):
``y``, every ``x{q}``, ``u``, ``Dhat{q}``, ``D{q}``, ``z1``, ``e``, and also
``alpha{q}`` (q < n) and ``z{q}`` (q >= 2); then the leader's ``yr``.
Closed-loop inputs: ``<agent>_d{q}[l]``, additive external disturbance
channels (zero in a plain simulation; the scenario's disturbances are
generated inside the loop by each agent's disturbance block).

The controller's blocks are generated from the protocol's definition
(`Network.definition`, `masndo.blocks.generated`); the output layout is
`Protocol.outputs`.  Gains and model parameters are python-control
parameters (``A1_C1``, ``A2_tau1``, ``A1_c``; a bare ``C1`` sets every
agent), listed by `ClosedLoop.params` and changed per run without
rebuilding (``params=`` of `masndo.simulate`,
``control.input_output_response``, ``control.linearize``).
"""

from __future__ import annotations

import contextlib
import functools
import gc
import os
from collections.abc import Hashable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, cast

import numpy as np
import numpy.typing as npt

from masndo.blocks import (
    LinearGain, disturbance_block, leader_block, plant_block)
from masndo.blocks.external_plant import (
    disturbance_passthrough, external_plant)
from masndo.blocks.gains import as_matrix, as_vector
from masndo.blocks.signals import (
    block_name)
from masndo.blocks.sources import SumOfSinusoids
from masndo.errors import (
    DimensionError, GraphError, SettingsError, UnknownNameError)
from masndo.loop.closed_loop import (
    ClosedLoop, check_interconnect_memory, close_blocks, interconnect_bytes,
    network_sizes)
from masndo.loop.graph import Topology
from masndo.loop.sampled import sampled_loop
from masndo.models import get_model

if TYPE_CHECKING:                                   # pragma: no cover
    import control
    import networkx
    import scipy.sparse
    from masndo.blocks import NonlinearGain
    from masndo.blocks.generated import ActiveGraph, SwitchingStructure
    from masndo.loop.communication import Communication
    from masndo.loop.schedule import Schedule
    from masndo.models import StrictFeedbackModel
    from masndo.protocols import AgentDefinition, Protocol

__all__ = ["Agent", "Network", "ClosedLoop", "gc_paused"]


@contextlib.contextmanager
def gc_paused() -> Iterator[None]:
    """Python's cyclic garbage collector off for the ``with`` block (and
    back as it was after): building a network of 10^5 agents allocates
    millions of small objects, none of them garbage, and each collection
    would walk all of them again (docs/guide/performance.md, "Large
    networks")."""
    was = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was:
            gc.enable()


@functools.lru_cache(maxsize=256)
def _scalar_gain(coerce, value, m):
    """`coerce` (`as_matrix` or `as_vector` with ``positive=True``) of the
    scalar `value`, read-only: the agents of a large network mostly share
    their scalar gains, and the checks (symmetry, eigenvalues) need not
    run once per agent."""
    if coerce is as_matrix:
        out = as_matrix(value, m, "gain")
    else:
        out = as_vector(value, m, "gain", positive=True)
    out.setflags(write=False)
    return out


def _coerced(coerce, value, m, name):
    """`coerce` of `value` as `Agent.resolved` checks it (named `name`),
    a scalar's through `_scalar_gain`; a value it refuses goes through
    `coerce` itself, whose error names `name`."""
    if isinstance(value, (int, float, np.integer, np.floating)) and \
            not isinstance(value, (bool, np.bool_)):
        try:
            return _scalar_gain(coerce, float(value), m).copy()
        except DimensionError:
            pass
    if coerce is as_matrix:
        return as_matrix(value, m, name)
    return as_vector(value, m, name, positive=True)

@dataclass
class Agent:
    """One follower: its model and its controller's design.

    Parameters
    ----------
    model : str or StrictFeedbackModel
        A name from `masndo.models.MODELS` or a model instance.
    x0 : array_like
        Initial state, shape (n*m,) ordered ``x^1[0..m-1], x^2[...], ...``,
        or (n, m).
    C : sequence of n gains
        ``C^1 .. C^n``: scalars, length-m vectors (diagonals) or (m, m)
        symmetric positive definite matrices.
    tau : scalar or sequence of n-1
        Filter time constants of levels 1..n-1 (each a scalar or a length-m
        vector); 0.02 s by default.
    ndo : sequence of n `LinearGain` / `NonlinearGain`, optional
        The NDO design ``P^q``; ``P^q = x^q`` (``L^q = I``) by default.
    disturbance : sequence of n sequences of m `SumOfSinusoids`, optional
        External disturbances ``d^q_l(t)``; zero by default.
    params : dict, optional
        Model parameter values (the model's defaults otherwise).
    Dhat0 : sequence of n arrays (m,), optional
        Initial disturbance estimates; zero by default.
    plant : str, path-like or control.NonlinearIOSystem, optional
        A plant to use instead of the native one: an FMI 2.0 or 3.0 Model
        Exchange FMU (path; `masndo.fmu.FMUPlant`, with its events) or any
        python-control system with the native plant's signal names (see
        `masndo.blocks.external_plant`).
    u_max : float or sequence of s floats, optional
        Input saturation ``|u_k| <= u_max_k`` in the plant input, one bound
        for every channel or one per channel, each > 0 (``inf``: that
        channel unbounded); None (the default) for none.  The controller's
        final ``u`` is saturated in the protocol's definition
        (`masndo.protocols.saturation`), so the plant, the observer and
        the logged ``u`` see the applied input on every path; the bound is
        the python-control parameter ``A1_umax``.
    gains : dict, optional
        ``{gain name: value}``: values of the protocol's gains that no
        field above holds, such as the leader observer's ``mu``
        (``{"mu": 5.0}``), replacing `Protocol.gain_values`' defaults;
        each coerced and checked as a ``params`` value of that name
        (python-control's ``A1_mu`` still overrides it).  A gain a field
        holds (``C{q}``, ``tau{q}``, ``L{q}``, ``p{q}``, ``Dhat0{q}``,
        ``umax``) is refused: set the field
        (`masndo.protocols.params.field_gain`).

    Raises
    ------
    ModelError
        From `resolved` (a `Network` calls it for each agent): an unknown
        model name or parameter.
    DimensionError
        From `resolved`: an `x0`, gain, time constant, NDO design,
        disturbance, `Dhat0` or `u_max` of the wrong size, or not finite.
    SettingsError
        From `resolved`: `gains` not a ``{name: value}`` dict.

    Notes
    -----
    The constructor stores the fields as given; `resolved` (which
    `Network` calls) looks the model up and checks and coerces every
    field.

    Examples
    --------
    >>> agent = masndo.Agent("paper", x0=[0.4, 0.0, 0.3, 0.0],
    ...                      C=[100.0, 10.0])
    >>> agent.tau
    0.02
    >>> checked = agent.resolved("A1")          # as a Network does
    >>> checked.model.name, checked.x0.shape
    ('paper', (4,))
    >>> checked.C[0]
    array([[100.,   0.],
           [  0., 100.]])
    >>> masndo.Agent("paper", x0=[0.4, 0.0], C=[100.0, 10.0]).resolved("A1")
    Traceback (most recent call last):
    ...
    masndo.errors.DimensionError: agent A1: `x0` must have n*m = 4 entries ...
    """

    model: str | StrictFeedbackModel
    x0: npt.ArrayLike
    C: Sequence[npt.ArrayLike]
    tau: float | Sequence[npt.ArrayLike] = 0.02
    ndo: Sequence[LinearGain | NonlinearGain] | None = None
    disturbance: Sequence[Sequence[SumOfSinusoids]] | None = None
    params: dict[str, float] = field(default_factory=dict)
    Dhat0: npt.ArrayLike | None = None
    plant: str | os.PathLike[str] | control.NonlinearIOSystem | None = None
    u_max: float | Sequence[float] | None = None
    gains: dict[str, npt.ArrayLike] = field(default_factory=dict)

    def resolved(self, name: str) -> Agent:
        """A copy with the model looked up and every array checked."""
        model = get_model(self.model)
        n, m = model.n, model.m
        try:
            x0 = np.array(self.x0, dtype=float).reshape(-1)
        except (TypeError, ValueError):
            raise DimensionError(
                f"agent {name}: `x0` must be n*m = {n * m} numbers for "
                f"model {model.name!r}, got {self.x0!r}") from None
        if x0.size != n * m:
            raise DimensionError(
                f"agent {name}: `x0` must have n*m = {n * m} entries for "
                f"model {model.name!r} (n={n}, m={m}), got {x0.size}")
        if not np.isfinite(x0).all():
            raise DimensionError(f"agent {name}: `x0` must be finite")
        try:
            C = list(self.C)
        except TypeError:
            C = []
        if len(C) != n:
            raise DimensionError(
                f"agent {name}: `C` must be a list of n = {n} gains "
                f"C^1..C^{n} (each a scalar, length-{m} vector or "
                f"({m}, {m}) matrix)")
        C = [_coerced(as_matrix, c, m, f"agent {name}: C^{q + 1}")
             for q, c in enumerate(C)]
        tau_in: Any = self.tau              # a scalar or a sequence
        tau = [tau_in] * (n - 1) if np.ndim(tau_in) == 0 \
            else list(tau_in)
        if len(tau) != n - 1:
            raise DimensionError(
                f"agent {name}: `tau` must be a scalar or a list of n-1 = "
                f"{n - 1} time constants (each a scalar or length-{m} "
                f"vector), got {len(tau)}")
        tau = [_coerced(as_vector, t, m, f"agent {name}: tau (level "
                                         f"{q + 1})")
               for q, t in enumerate(tau)]
        params = dict(self.params)
        model.parameter_values(params)      # refuses unknown names now
        ndo = self.ndo
        if ndo is None:
            ndo = [LinearGain(np.eye(m)) for _ in range(n)]
        ndo = list(ndo)
        if len(ndo) != n:
            raise DimensionError(f"agent {name}: `ndo` must have n = {n} "
                                 f"gains P^1..P^{n}, got {len(ndo)}")
        bad = [q + 1 for q, g in enumerate(ndo) if getattr(g, "m", m) != m]
        if bad:
            raise DimensionError(f"agent {name}: the NDO gains of levels "
                                 f"{bad} are not for m = {m} outputs")
        dist = self.disturbance
        if dist is None:
            dist = [[SumOfSinusoids() for _ in range(m)] for _ in range(n)]
        if len(dist) != n or any(len(lv) != m for lv in dist):
            raise DimensionError(f"agent {name}: `disturbance` must be n = "
                                 f"{n} levels of m = {m} signals")
        Dhat0 = self.Dhat0
        if Dhat0 is not None:
            try:
                Dhat0 = np.array(Dhat0, dtype=float)
            except (TypeError, ValueError):
                Dhat0 = np.full(0, np.nan)
            if Dhat0.size != n * m or not np.all(np.isfinite(Dhat0)):
                raise DimensionError(
                    f"agent {name}: `Dhat0` must hold n*m = {n * m} finite "
                    f"numbers (levels 1..{n}, {m} each), got "
                    f"{self.Dhat0!r}")
            Dhat0 = Dhat0.reshape(n, m)
        from masndo.protocols.saturation import check_u_max
        u_max = check_u_max(self.u_max, model.s, f"agent {name}: u_max")
        gains = self.gains if self.gains is not None else {}
        if not isinstance(gains, dict) or not all(
                isinstance(k, str) for k in gains):
            raise SettingsError(f"agent {name}: `gains` must be a dict "
                                f"{{gain name: value}}, got {self.gains!r}")
        return Agent(model, x0, C, tau, ndo, dist, params, Dhat0, self.plant,
                     u_max=u_max, gains=dict(gains))


class Network:
    """A networked multi-agent system with its controller.

    Parameters
    ----------
    graph : array_like (N, N), networkx.Graph, Topology or Schedule
        The communication graph (see `Topology.from_graph`; ``a_ij > 0``:
        agent i receives from agent j), or a switching topology
        (`masndo.loop.schedule.Schedule`, built with its own pinning and
        names).
    agents : sequence of `Agent`
        One per node, in node order.
    leader : sequence of m `SumOfSinusoids`
        The leader's output y_r, component by component.
    pinning : array_like (N,) or dict
        Pinning weights h_i (not with a `Topology` or `Schedule`, which
        hold their own: refused).
    names : sequence of str, optional
        Agent names (``A1 .. AN``; not with a `Topology` or `Schedule`).
    protocol : {'corrected', 'paper'}
        The control protocol (docs/theory.md); ``corrected`` by default.
    use_ndo : bool
        If False, every observer is replaced by one that estimates zero.
    plants : dict, optional
        ``{agent name: plant}`` swaps agents' plants (an FMU path or a
        python-control system), as `Agent.plant` does.
    directed : bool
        Whether `graph` (an array or a networkx graph) may be directed
        (non-symmetric); False by default.  A `Topology` or `Schedule`
        says it itself (``directed=True`` with an undirected one is
        refused).

    Attributes
    ----------
    topology : Topology
        The graph; for a switching network the union of its graphs
        (`Schedule.union`: who may ever be a neighbour, who is ever
        pinned).
    schedule : Schedule or None
        The switching topology, or None for a fixed graph.
    agents : list of Agent
        The agents, each checked (`Agent.resolved`: its model looked up).
    leader : list of SumOfSinusoids
        The leader's output components.
    m : int
        The number of outputs of every agent and of the leader.
    protocol : str
        The protocol's name; `protocol_spec` is the
        `masndo.protocols.Protocol` itself.
    use_ndo : bool
        As given.

    Raises
    ------
    GraphError
        An invalid graph or pinning (`Topology.from_graph`), an agent not
        reached from the leader, a number of agents other than the
        graph's, or `plants` naming agents the graph does not have.
    SettingsError
        An unknown `protocol`; `pinning`, `names` or ``directed=True``
        given with a `Topology` or `Schedule`; an agent's `gains` that the
        protocol does not have.
    DimensionError
        Agents and leader with different numbers of outputs m, or an
        agent's field of the wrong size (`Agent.resolved`).
    ModelError
        An agent's unknown model or model parameter.

    Examples
    --------
    Two agents of the paper's model, A1 pinned, following
    ``y_r = (sin 0.5t, cos 0.5t)``:

    >>> from masndo.blocks import Sinusoid, SumOfSinusoids
    >>> leader = [SumOfSinusoids([Sinusoid(1.0, 0.5)]),
    ...           SumOfSinusoids([Sinusoid.cos(1.0, 0.5)])]
    >>> agents = [masndo.Agent("paper", x0=[0.4, 0.0, 0.3, 0.0],
    ...                        C=[100.0, 10.0]),
    ...           masndo.Agent("paper", x0=[0.3, 0.2, 0.0, 0.0],
    ...                        C=[100.0, 10.0])]
    >>> net = masndo.Network([[0, 1], [1, 0]], agents, leader,
    ...                      pinning=[1, 0])
    >>> net.names, net.m, net.protocol
    (['A1', 'A2'], 2, 'corrected')
    >>> sorted(net.blocks()["A1"])
    ['consensus', 'disturbance', 'filter1', 'law1', 'law2', 'message',
     'monitor', 'ndo1', 'ndo2', 'plant']
    >>> result = masndo.simulate(net, horizon=0.1, dt=0.05)
    >>> result.signal("A1_e[0]").round(3)
    array([0.4  , 0.236, 0.08 ])
    >>> masndo.Network([[0, 1], [1, 0]], agents[:1], leader, pinning=[1, 0])
    Traceback (most recent call last):
    ...
    masndo.errors.GraphError: `agents`: 1 agents given for a graph of 2 nodes
    """

    def __init__(self, graph: npt.ArrayLike | networkx.Graph |
                 scipy.sparse.sparray | Topology | Schedule,
                 agents: Sequence[Agent],
                 leader: Sequence[SumOfSinusoids],
                 pinning: npt.ArrayLike | Mapping[Hashable, float] |
                 None = None,
                 names: Sequence[str] | None = None,
                 protocol: str | Protocol = "corrected",
                 use_ndo: bool = True,
                 plants: Mapping[str, str | os.PathLike[str] |
                                 control.NonlinearIOSystem] | None = None,
                 directed: bool = False) -> None:
        from masndo.protocols import PROTOCOLS as _REGISTERED, Protocol
        if not isinstance(protocol, Protocol) and \
                protocol not in _REGISTERED:
            raise SettingsError(f"`protocol` must be one of "
                                f"{sorted(_REGISTERED)} or a "
                                f"masndo.protocols.Protocol, got "
                                f"{protocol!r}")
        from masndo.loop.schedule import Schedule
        if isinstance(graph, (Schedule, Topology)):
            # a built graph carries its pinning, names and kind
            kind = "Schedule" if isinstance(graph, Schedule) else "Topology"
            ignored = [k for k, v in (("pinning", pinning), ("names", names))
                       if v is not None]
            if directed and not graph.directed:
                ignored.append("directed")
            if ignored:
                build = ("Schedule.from_graphs" if kind == "Schedule"
                         else "Topology.from_graph")
                raise SettingsError(
                    f"`{'`, `'.join(ignored)}`: must not be given with a "
                    f"{kind} as `graph` (the {kind} already holds its "
                    f"pinning, names and whether it is directed, and would "
                    f"be used instead); give "
                    f"{'them' if len(ignored) > 1 else 'it'} to {build}, or "
                    f"pass the adjacency itself as `graph`")
        self.schedule: Schedule | None = \
            graph if isinstance(graph, Schedule) else None
        self.topology: Topology
        if self.schedule is not None:
            self.topology = self.schedule.union
        else:
            self.topology = graph if isinstance(graph, Topology) else \
                Topology.from_graph(graph, pinning, names, directed=directed)
        # a Topology may have been built unchecked (reachable=False)
        unreached = self.topology.unreached() \
            if isinstance(graph, Topology) else []
        if unreached:
            from masndo.loop.graph import REACH_RULE
            raise GraphError(f"`graph` must reach every agent from the "
                             f"leader ({REACH_RULE}); agents "
                             f"{unreached[:20]} are not reached; add edges "
                             f"or pinning weights reaching them")
        top = self.topology
        agents = list(agents)
        if len(agents) != top.N:
            raise GraphError(f"`agents`: {len(agents)} agents given for a "
                             f"graph of {top.N} nodes")
        with gc_paused():
            self.agents = [a.resolved(nm) for a, nm in zip(agents,
                                                           top.names)]
        unknown = sorted(set(plants or {}) - set(top.names))
        if unknown:
            raise GraphError(f"`plants`: no agent(s) {unknown}; the agents "
                             f"are {list(top.names)}")
        for nm, plant in (plants or {}).items():
            self.agents[top.names.index(nm)].plant = plant
        self.leader = list(leader)
        # resolved agents: each `model` a model instance, with its m
        ms: set[int] = {cast(Any, a.model).m for a in self.agents}
        if len(ms) != 1 or ms != {len(self.leader)}:
            raise DimensionError(
                f"every agent and the leader must have the same number of "
                f"outputs m; agents have m in {sorted(ms)}, the leader "
                f"(`leader.components` in a scenario file) has "
                f"{len(self.leader)} components")
        self.m = len(self.leader)
        from masndo.protocols import get_protocol
        #: the `masndo.protocols.Protocol` (`protocol` is its name)
        # bound to the leader (`Protocol.for_leader`: the leader observer's
        # exosystem is part of its definition)
        self.protocol_spec = get_protocol(protocol).for_leader(self.leader)
        self.protocol = self.protocol_spec.name
        self.use_ndo = use_ndo
        if any(a.gains for a in self.agents):
            from masndo.protocols.params import check_agent_gains
            check_agent_gains(self)

    @property
    def reads_exosystem(self) -> bool:
        """Whether some agent's controller reads the leader's exosystem
        state ``v0`` (the leader block then publishes it,
        `masndo.blocks.sources.exosystem_states`)."""
        defs = {id(d): d for d in (self.definition(i)
                                   for i in range(len(self.agents)))}
        return any(info.kind == "leader" and info.signal == "v0"
                   for d in defs.values()
                   for info in d.symbols.info.values())

    def definition(self, i: int) -> AgentDefinition:
        """The `masndo.protocols.AgentDefinition` of agent ``i`` (index):
        the protocol's blocks for its model, symbolically."""
        return self.protocol_spec.definition(
            cast("StrictFeedbackModel", self.agents[i].model), self.use_ndo,
            saturate=self.agents[i].u_max is not None)

    def parameter_values(self, i: int,
                         params: Mapping[str, Any] | None = None
                         ) -> dict[str, Any]:
        """Agent ``i``'s gains and model parameters after `params`
        (python-control's names, `masndo.protocols.params`): ``{name:
        value}`` for every name its definition uses."""
        from masndo.protocols import params as _params
        name = self.topology.names[i]        # not `names`: a list copy
        defaults = _params.default_values(self.protocol_spec, self.agents[i],
                                          self.use_ndo, name)
        return _params.agent_values(self.definition(i), name, defaults,
                                    params)

    @property
    def names(self) -> list[str]:
        return list(self.topology.names)

    def with_plants(self, plants: Mapping[
            str, str | os.PathLike[str] | control.NonlinearIOSystem]
            ) -> Network:
        """The same network with some agents' plants swapped:
        ``{agent name: FMU path or python-control system}``."""
        return Network(self.schedule or self.topology, self.agents,
                       self.leader, protocol=self.protocol_spec,
                       use_ndo=self.use_ndo, plants=plants)

    def with_agents(self, agents: Sequence[Agent]) -> Network:
        """The same graph, leader and protocol with other `agents` (one per
        node, in order)."""
        return Network(self.schedule or self.topology, agents, self.leader,
                       protocol=self.protocol_spec, use_ndo=self.use_ndo)

    # -- blocks ------------------------------------------------------------

    def agent_blocks(self, i: int, sampled: bool = False
                     ) -> dict[str, control.NonlinearIOSystem]:
        """The blocks of agent ``i`` (index), as ``{block: system}`` with
        unprefixed block names (``plant``, ``ndo1``, ``filter1``, ...).
        ``sampled=True`` builds them for the sampled loop, which accepts an
        FMU plant with discrete inputs (it sets them at every sample)."""
        top, ag, name = self.topology, self.agents[i], self.topology.names[i]
        model = cast("StrictFeedbackModel", ag.model)       # resolved
        nb, h = top.neighbours(i), float(top.h[i])
        pre = lambda b: block_name(name, b)          # noqa: E731
        if ag.plant is None:
            out = {"plant": plant_block(model, pre("plant"), ag.params,
                                        ag.x0, agent=name)}
        else:
            out = {"plant": external_plant(ag.plant, model, name,
                                           pre("plant"), sampled=sampled)}
            if not any(v.startswith("D") for v in out["plant"].output_labels):
                out["compound"] = disturbance_passthrough(model,
                                                          pre("compound"))
        out["disturbance"] = disturbance_block(
            cast(Sequence[Sequence[SumOfSinusoids]], ag.disturbance),
            pre("disturbance"))                 # resolved: never None
        from masndo.blocks.generated import agent_controller
        from masndo.protocols import params as _params
        defaults = _params.default_values(self.protocol_spec, ag,
                                          self.use_ndo, name)
        out.update(agent_controller(self.definition(i), name, nb, h,
                                    defaults, ndo_gains=ag.ndo,
                                    structure=self.structure(i)))
        return out

    @property
    def active_graph(self) -> ActiveGraph | None:
        """The `masndo.blocks.generated.ActiveGraph` every block of a
        switching network reads its graph from (one per network, so a
        driver pins a segment for all of them); None for a fixed graph."""
        if self.schedule is None:
            return None
        if getattr(self, "_active_graph", None) is None:
            from masndo.blocks.generated import ActiveGraph
            self._active_graph = ActiveGraph(self.schedule)
        return self._active_graph

    def structure(self, i: int) -> SwitchingStructure | None:
        """Agent ``i``'s structural constants over time (a
        `masndo.blocks.generated.SwitchingStructure`) in a switching
        network; None for a fixed graph."""
        if self.schedule is None:
            return None
        from masndo.blocks.generated import SwitchingStructure
        return SwitchingStructure(self.active_graph, i)

    def blocks(self, sampled: bool = False) -> dict[str, Any]:
        """Every block: ``{'leader': sys, 'A1': {block: sys}, ...}``
        (``sampled`` as in `agent_blocks`)."""
        out = {"leader": leader_block(self.leader, "leader",
                                      exosystem=self.reads_exosystem)}
        try:
            for i, name in enumerate(self.names):
                out[name] = self.agent_blocks(i, sampled=sampled)
        except BaseException:
            close_blocks(out)      # FMUs opened for earlier agents
            raise
        return out

    def interconnect_bytes(self) -> int:
        """An estimate of the memory python-control's interconnect of this
        network needs (`masndo.loop.closed_loop.interconnect_bytes` of its
        sizes); no block is built."""
        return interconnect_bytes(**network_sizes(self))

    def closed_loop(self, replace: Mapping[Any, Any] | None = None
                    ) -> ClosedLoop:
        """Interconnect the blocks.

        Refuses (`MemoryError`, before building anything) a network whose
        interconnect would need more memory than the machine has available
        (`interconnect_bytes`); the fused path (`masndo.fast.fused.FusedLoop`)
        simulates such networks.

        Parameters
        ----------
        replace : dict, optional
            ``{'A1.ndo1': sys}`` (or ``{('A1', 'ndo1'): sys}``) replaces a
            block by another python-control system that reads and publishes
            the same signal names.  A value ``(sys, x0)`` also gives the
            replacement's initial state (zeros otherwise).
        """
        check_interconnect_memory(self)
        blocks = self.blocks()
        try:
            return self._close_loop(blocks, replace)
        except BaseException:
            close_blocks(blocks)
            raise

    def sampled_loop(self, h: float, substeps: int = 1,
                     communication: Communication | None = None
                     ) -> ClosedLoop:
        """The loop as discrete-time blocks of step `h` (a `ClosedLoop`
        whose `system` has ``dt = h``); `substeps` RK4 steps per sample in
        the nonlinear blocks; `communication` (a
        `masndo.loop.communication.Communication`, None: ideal) the delays,
        losses, noise and event-triggered sending of the messages.  See
        `masndo.loop.sampled`."""
        return sampled_loop(self, h, substeps, communication=communication)

    def _close_loop(self, blocks, replace):
        init = {}
        for key, val in (replace or {}).items():
            agent, blk = key if isinstance(key, tuple) else key.split(".", 1)
            if agent not in blocks or blk not in blocks[agent]:
                raise UnknownNameError(
                    f"`replace`: no block {blk!r} in agent {agent!r}; its "
                    f"blocks are {sorted(blocks.get(agent, {}))}")
            sys, x0 = val if isinstance(val, tuple) else (val, None)
            sys = sys.copy(block_name(agent, blk))
            blocks[agent][blk] = sys
            init[sys.name] = x0
        return ClosedLoop(self, blocks, init)
