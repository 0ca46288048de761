"""The `ClosedLoop` a `Network` builds: its blocks interconnected by signal
name with `control.interconnect`, the closed loop's inputs, outputs and
state slices, and a consistent initial state.

Both the continuous loop (`masndo.loop.network.Network.closed_loop`) and the
sampled one (`masndo.loop.sampled.sampled_loop`) are `ClosedLoop` objects;
this module imports neither, so neither imports the other's internals.
"""

from __future__ import annotations

import os
import re
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
import numpy.typing as npt
import control as ct

from masndo import control_adapter as _ct
from masndo.blocks.external_plant import plant_initial_state
from masndo.errors import BlockError, UnknownNameError
from masndo.blocks.signals import (
    LEADER_SIGNALS, block_name, closed_loop_label)

if TYPE_CHECKING:                                   # pragma: no cover
    from masndo.loop.network import Network

__all__ = ["ClosedLoop", "check_interconnect_memory", "close_blocks",
           "set_params",
           "interconnect_bytes", "network_sizes"]

_SIG = re.compile(r"^(?P<base>.+)\[(?P<idx>\d+)\]$")


#: Networks with fewer agents are not estimated (their maps are small).
_ESTIMATE_FROM_AGENTS = 200


def _available_bytes():
    """MemAvailable (free memory plus what the page cache can give back),
    else the free pages; None if unknown."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):   # pragma: no cover
        return None


def interconnect_bytes(N, m, n, s, edges, pinned, protocol="corrected",
                       directed=False):
    """An estimate of the memory python-control's interconnect of a network
    needs, from its sizes alone (no block, no `Network` is built): the
    dense ``connect_map`` (internal inputs x internal outputs),
    ``input_map`` and ``output_map``, 8 bytes an entry.

    Parameters
    ----------
    N : int
        The number of agents.
    m : int
        The outputs per agent (the same for every agent and the leader).
    n, s : int or sequence of N ints
        Each agent's order and number of inputs (one value for all).
    edges : int
        The edges of the graph (`Topology.edge_count`): pairs with
        a_ij > 0 for an undirected graph, arcs (entries a_ij > 0) for a
        directed one.
    pinned : int
        The agents pinned to the leader (h_i > 0).
    protocol : {'corrected', 'paper'}
    directed : bool
        Whether `edges` counts arcs (each is one neighbour input of one
        agent) rather than undirected pairs (two inputs).

    Notes
    -----
    The counts are those of the blocks of `masndo.loop.network.Network`:
    per agent, the plant ``(s + nm, 2nm)``, the disturbance ``(0, nm)``,
    the consensus ``(m (1 + d_i + p_i), m)``, the monitor ``(2m, m)``,
    ``ndo q`` ``((q + 1) m, m)`` (``(nm + s, m)`` at q = n), the message
    ``(3m, m)`` (corrected protocol), the first law ``(m (3 + d_i + p_i),
    2m)`` (``(m (3 + p_i), 2m)`` for the paper's), ``filter q`` ``(m,
    2m)``, ``law q`` ``((q + 4) m, 3m)`` (``s + m`` outputs at q = n); the
    leader has ``3m`` outputs.  d_i is agent i's number of neighbours,
    p_i 1 if it is pinned.  The closed loop has ``nm`` inputs per agent
    and ``m (3n + 3) + s + 2m (n - 1)`` outputs per agent, and the
    leader's ``m``.
    """
    n = np.broadcast_to(np.asarray(n, dtype=np.int64), (N,))
    s = np.broadcast_to(np.asarray(s, dtype=np.int64), (N,))
    corrected = protocol == "corrected"
    tri = n * (n + 1) // 2 - 1                # sum_{k=2}^{n} k
    ni = ((s + n * m) + m + 2 * m + (tri * m + n * m + s)
          + (3 * m if corrected else 0) + 3 * m + (n - 1) * m
          + (tri + 4 * (n - 1)) * m)
    no = (2 * n * m + n * m + m + m + n * m + (m if corrected else 0)
          + 2 * m + 2 * m * (n - 1) + 3 * m * np.maximum(n - 2, 0) + s + m)
    links = int(edges) * (1 if directed else 2)   # neighbour inputs
    NI = int(ni.sum()) + links * m * (2 if corrected else 1) + \
        int(pinned) * 2 * m
    NO = int(no.sum()) + 3 * m
    NW = int((n * m).sum())
    NY = int((m * (3 * n + 3) + s + 2 * m * (n - 1)).sum()) + m  # + y_r
    return 8 * (NI * NO + NI * NW + NY * (NO + NI))


def network_sizes(network):
    """The `interconnect_bytes` keywords of a `Network`."""
    top = network.topology
    return {"N": top.N, "m": network.m,
            "n": [a.model.n for a in network.agents],
            "s": [a.model.s for a in network.agents],
            "edges": top.edge_count,
            "pinned": int(np.count_nonzero(np.asarray(top.h) > 0)),
            "protocol": network.protocol, "directed": top.directed}


def check_interconnect_memory(network=None, available=None, sizes=None):
    """Refuse (`ResourceError`) an interconnect that would not fit in the
    memory this machine has available.

    Parameters
    ----------
    network : Network, optional
        The network, or else:
    sizes : dict, optional
        The keywords of `interconnect_bytes` (``N, m, n, s, edges,
        pinned, protocol``): the check from the sizes alone, before any
        `Network` is built.
    available : int, optional
        Bytes available (MemAvailable by default).
    """
    from masndo.errors import ResourceError
    N = network.topology.N if network is not None else sizes["N"]
    if N < _ESTIMATE_FROM_AGENTS:
        return
    need = network.interconnect_bytes() if network is not None else \
        interconnect_bytes(**sizes)
    have = _available_bytes() if available is None else available
    if have is not None and need > have:
        raise ResourceError(
            f"the interconnect of {N} agents would need "
            f"about {need / 1e9:.1f} GB (python-control's dense connection "
            f"maps), more than the {have / 1e9:.1f} GB this machine has "
            f"available; simulate it with the fused path: "
            f"masndo.fast.fused.FusedLoop(network).simulate(...) or "
            f"`masndo simulate SCENARIO --engine fused`")


def close_blocks(blocks):
    for agent, blks in blocks.items():
        if isinstance(blks, dict):
            for sys in blks.values():
                if hasattr(sys, "close") and not getattr(sys, "closed", False):
                    sys.close()


def set_params(system, params):
    """Give every block of an interconnected `system` the python-control
    parameters `params` (None: their defaults), as
    `control.input_output_response` does at the start of a run; for the
    drivers that evaluate the blocks themselves (hybrid, sampled)."""
    _ct.update_params(system, params)


class ClosedLoop:
    """The interconnected closed loop of a `Network`.

    Built by `Network.closed_loop` (continuous) or `Network.sampled_loop`
    (discrete), which give it the network's blocks; the blocks are
    connected by signal name with `control.interconnect`.  Use it as a
    context manager (or call `close`) to release the blocks that hold
    resources (FMU plants).

    Parameters
    ----------
    network : Network
        The network the blocks are of.
    blocks : dict
        ``{'leader': system, agent name: {block name: system}, ...}``
        (`Network.blocks`), the python-control systems to connect; every
        agent's blocks include its ``plant``.
    init : dict
        ``{system name: initial state or None}`` of the blocks that
        replace the network's own (``replace`` of `Network.closed_loop`):
        `initial_state` starts them there (zeros for None; a replaced
        plant given None starts at the agent's ``x0``) and computes no
        consistent value for them.
    dt : float, optional
        Passed to `control.interconnect` (the blocks of a sampled loop all
        have ``dt = h``); None: python-control's default.

    Attributes
    ----------
    system : control.InterconnectedSystem
        The python-control system (inputs, outputs, states named);
        discrete (``dt = h``) for `Network.sampled_loop`.
    network : Network
        As given.
    blocks : dict
        As given.

    Raises
    ------
    BlockError
        Two blocks of an agent publish the same signal, or a block reads a
        signal that no block publishes (or that is not of the form
        ``name[i]``).

    Examples
    --------
    >>> sc = masndo.load_scenario("paper")
    >>> with sc.network.closed_loop() as loop:
    ...     x0 = loop.initial_state()
    ...     plant = loop.state_slice("A1", "plant")
    ...     result = masndo.simulate(loop, horizon=0.1, dt=0.05,
    ...                              params={"C1": 50.0})
    >>> loop.system.nstates, loop.system.ninputs, loop.system.noutputs
    (40, 16, 98)
    >>> x0[plant]
    array([0.4, 0. , 0.3, 0. ])
    >>> loop.system.input_labels[:2]
    ['A1_d1[0]', 'A1_d1[1]']
    >>> loop.params["A1_C1"]
    array([[100.,   0.],
           [  0., 100.]])
    >>> result.params
    {'C1': 50.0}
    """

    #: The engine a sampled loop runs on
    #: (`masndo.loop.sampled.sampled_engine`), where one is set
    #: (`Scenario.run`); unset, the drivers read "auto".  A declaration
    #: only: no class attribute.
    engine: str

    def __init__(self, network: Network, blocks: dict[str, Any],
                 init: Mapping[str, npt.ArrayLike | None],
                 dt: float | None = None) -> None:
        self.network = network
        self.blocks = blocks
        self._init = init
        syslist = [blocks["leader"]]
        for name in network.names:
            syslist += list(blocks[name].values())
        self._publishers = self._publish(blocks)
        connections = []
        for name in network.names:
            for sys in blocks[name].values():
                for sig in sys.input_labels:
                    src = self._source(name, sig, sys.name)
                    connections.append([(sys.name, sig), src])
        inplist, inputs = [], []
        for name in network.names:
            plant = blocks[name]["plant"]
            for sig in plant.input_labels:
                if sig.startswith("d"):
                    inplist.append((plant.name, sig))
                    inputs.append(closed_loop_label(name, sig))
        outlist, outputs = self._outputs()
        self.system = ct.interconnect(
            syslist, connections=connections, inplist=inplist,
            inputs=inputs, outlist=outlist, outputs=outputs,
            check_unused=False, name="closed_loop",
            **({} if dt is None else {"dt": dt}))
        self._slices = {}
        k = 0
        for sys in syslist:
            self._slices[sys.name] = slice(k, k + sys.nstates)
            k += sys.nstates

    # -- lifetime ----------------------------------------------------------

    def close(self) -> None:
        """Release the blocks that hold resources (FMU plants)."""
        close_blocks(self.blocks)

    def __enter__(self) -> ClosedLoop:
        return self

    def __exit__(self, *exc: object) -> Literal[False]:
        self.close()
        return False

    # -- naming ------------------------------------------------------------

    @staticmethod
    def _publish(blocks):
        pub = {"leader": {}}
        for sig in blocks["leader"].output_labels:
            pub["leader"][_SIG.match(sig)["base"]] = blocks["leader"].name
        for agent, blks in blocks.items():
            if agent == "leader":
                continue
            pub[agent] = {}
            for sys in blks.values():
                for sig in sys.output_labels:
                    base = _SIG.match(sig)["base"]
                    other = pub[agent].setdefault(base, sys.name)
                    if other != sys.name:
                        raise BlockError(
                            f"agent {agent}: blocks {other} and {sys.name} "
                            f"both publish signal {base!r}; rename one")
        return pub

    def _source(self, agent, sig, sysname):
        mt = _SIG.match(sig)
        if mt is None:
            raise BlockError(f"block {sysname}: input {sig!r} is not of the "
                             f"form name[i]")
        base, idx = mt["base"], mt["idx"]
        if base in LEADER_SIGNALS:
            owner, sbase = "leader", base
        elif "__" in base and base not in self._publishers.get(agent, {}):
            owner, sbase = base.split("__", 1)
        else:       # the agent's own signal, or a channel of its own that
            owner, sbase = agent, base      # publishes ``A2__x1`` (a
            # neighbour's message as received, `masndo.loop.communication`)
        pub = self._publishers.get(owner, {})
        if sbase not in pub:
            raise BlockError(
                f"block {sysname}: input {sig!r} reads signal {sbase!r} of "
                f"{owner!r}, which no block publishes; published: "
                f"{sorted(pub)}")
        return (pub[sbase], f"{sbase}[{idx}]")

    def _outputs(self):
        net = self.network
        outlist, outputs = [], []

        def add(agent, sig, label, size):
            for k in range(size):
                outlist.append(self._source(agent, f"{sig}[{k}]", "outputs"))
                outputs.append(closed_loop_label(agent, f"{label}[{k}]"))

        spec = net.protocol_spec
        for i, name in enumerate(net.names):
            model = net.agents[i].model
            for label, sig, size in spec.outputs(model.n, model.m, model.s):
                add(name, sig, label, size)
        for k in range(net.m):
            outlist.append(("leader", f"yr[{k}]"))
            outputs.append(f"yr[{k}]")
        return outlist, outputs

    def agent_subsystem(self, agent: str) -> ct.InterconnectedSystem:
        """Agent `agent`'s blocks interconnected on their own (a
        `control.InterconnectedSystem` named after the agent): what the
        agent reads from elsewhere (its neighbours' signals ``A2__v[0]``,
        the leader's ``yr[0]``, ...) becomes an input of that name, the
        loop's inputs into the agent (``A1_d1[0]`` ...) stay inputs, and
        every block output is an output ``<block>_<signal>``.  Its states
        are those of the agent's blocks; `masndo.analysis.linearize.linearize_along`
        linearises it along a run of this loop."""
        if agent not in self.network.names:
            raise UnknownNameError(f"no agent {agent!r}; the agents are "
                                   f"{self.network.names}")
        blocks = list(self.blocks[agent].values())
        own = {b.name for b in blocks}
        connections: list[Any] = []
        external: dict[str, list[tuple[str, str]]] = {}
        for sys in blocks:
            for sig in sys.input_labels:
                src = self._source(agent, sig, sys.name)
                if src[0] in own:
                    connections.append([(sys.name, sig), src])
                else:
                    external.setdefault(sig, []).append((sys.name, sig))
        # the loop's own inputs into this agent (the additive disturbance
        # channels of its plant), under the loop's names
        for sys in blocks:
            for sig in sys.input_labels:
                lab = closed_loop_label(agent, sig)
                if lab in self.system.input_labels:
                    external.setdefault(lab, []).append((sys.name, sig))
        names = list(external)
        outlist = [(b.name, y) for b in blocks for y in b.output_labels]
        return ct.interconnect(
            blocks, connections=connections,
            inplist=[external[n] for n in names], inputs=names,
            outlist=outlist, outputs=[f"{b}_{y}" for b, y in outlist],
            check_unused=False, name=agent,
            **({} if not self.system.dt else {"dt": self.system.dt}))

    # -- initial state -----------------------------------------------------

    def state_slice(self, agent: str, block: str) -> slice:
        """The slice of the closed-loop state vector held by a block."""
        return self._slices[block_name(agent, block)]

    @property
    def params(self) -> dict[str, Any]:
        """``{name: default value}`` of the loop's python-control
        parameters (what ``loop.system.params`` holds): every agent's gains
        and model parameters, ``<agent>_<name>`` (``A1_C1``, ``A2_tau1``,
        ``A1_c``).  A bare name (``C1``) in a ``params`` dict sets every
        agent (`masndo.protocols.params`)."""
        return dict(self.system.params)

    def check_params(self, params: Mapping[str, Any] | None) -> None:
        """Refuse (`SettingsError`, every problem at once) a ``params``
        dict with names this loop does not have."""
        from masndo.protocols.params import check_params
        net = self.network
        check_params(net.names, [net.definition(i)
                                 for i in range(len(net.names))], params,
                     available=set(self.system.params))

    def initial_state(self, t0: float = 0.0,
                      params: Mapping[str, Any] | None = None
                      ) -> npt.NDArray[np.float64]:
        """The consistent initial state of the whole loop.

        Plants at each agent's ``x0``; every generated block with states at
        its definition's ``Block.initial`` (NDO states at ``eta(0) =
        Dhat(0) - P(xbar(0))``; filters at ``abar^q(0) = alpha^q(0)``),
        evaluated with the loop's signals at `t0`, level by level (a value
        that reads the bus is evaluated again once what it reads is set).
        Replaced blocks start at the state given with them (zeros
        otherwise; a replaced plant given without one starts at ``x0``).
        `params` (python-control's names, `masndo.protocols.params`)
        changes the gains and model parameters the values are computed
        with.
        """
        from masndo.blocks.generated import initial_function, ndo_design
        from masndo.protocols.params import (agent_values, default_values,
                                             entry_value)
        self.check_params(params)
        net, X = self.network, np.zeros(self.system.nstates)
        for sysname, x0 in self._init.items():
            if x0 is not None:
                X[self._slices[sysname]] = x0
        top = net.topology
        work = []          # (agent, block key, initial, values)
        for i, name in enumerate(net.names):
            ag = net.agents[i]
            if self._init.get(block_name(name, "plant")) is None:
                X[self.state_slice(name, "plant")] = plant_initial_state(
                    self.blocks[name]["plant"], ag.model, ag.x0)
            d = net.definition(i)
            nb, h = top.neighbours(i), float(top.h[i])
            sw = net.structure(i)      # a switching network's, at t0
            st0 = None if sw is None else sw(t0)
            vals = None
            for blk in d.blocks:
                if not blk.states or \
                        block_name(name, blk.name) in self._init:
                    continue
                ng = ndo_design(blk.name, ag.ndo)
                init = initial_function(d, blk.name, nb, h, ndo_gain=ng,
                                        values=st0)
                if vals is None:
                    vals = agent_values(d, name, default_values(
                        net.protocol_spec, ag, net.use_ndo, name), params)
                p = np.array([entry_value(vals, "model" if kind == "model"
                                          else nm, nm if kind == "model"
                                          else idx)
                              for kind, nm, idx in init.entries], dtype=float)
                work.append((name, blk.name, init, p))
        if not work:
            return X
        sys = self.system
        offsets, k = {}, 0
        for sub in sys.syslist:
            offsets[sub.name] = (k, {lab: j for j, lab in
                                     enumerate(sub.output_labels)})
            k += sub.noutputs
        u0 = np.zeros(sys.ninputs)
        rounds = 1 + max(sum(1 for w in work if w[0] == a and w[2].reads_bus)
                         for a in net.names)
        set_params(sys, params)
        for _ in range(rounds):
            _, ylist = _ct.static_io(sys, t0, X, u0)
            for agent, bname, init, p in work:
                sig = []
                for kind, signal, idx in init.signals:
                    if kind == "state":
                        raise BlockError(f"agent {agent}, block {bname}: an "
                                         f"initial value may not read a "
                                         f"state")
                    owner = "leader" if kind == "leader" else \
                        self._source(agent, f"{signal}[{idx}]", bname)[0]
                    off, labs = offsets[owner]
                    sig.append(ylist[off + labs[f"{signal}[{idx}]"]])
                X[self.state_slice(agent, bname)] = init(sig, p)
        return X
