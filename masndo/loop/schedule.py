"""A switching topology: a time-triggered schedule of graphs.

Graph ``s`` is active from ``times[s]`` on, until ``times[s + 1]``
(right-continuous: at a switch instant the new graph is active).  Without a
period the last graph holds for ever; with a period ``P`` the schedule
repeats, graph ``s`` being active on ``[k P + times[s], k P + times[s +
1])`` (``times[S] = P``).

The graphs need not reach every agent on their own (the leader's link, or an
edge, may be off for a while); the union of the graphs active over every
window ``[t, t + window)`` must (see `Schedule.from_graphs`).  The union of
all the graphs (`Schedule.union`) is the network's structure: who may ever
be a neighbour, who is ever pinned.
"""

from __future__ import annotations

import functools
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any, cast

import numpy as np
import numpy.typing as npt
import scipy.sparse as sps

from masndo.errors import GraphError
from masndo.loop.graph import REACH_RULE, Topology, default_names, reached
from masndo.problems import Found, Problems, is_number

if TYPE_CHECKING:                                   # pragma: no cover
    import networkx

__all__ = ["Schedule", "KEYS", "SWITCH_ULPS", "switch_tolerance",
           "next_switch", "switch_cuts", "switch_settings", "graph_from"]

#: What the messages of `Schedule.from_graphs` call its items (a scenario
#: file passes its keys: ``graph.schedule``, ``graph.window``, ...).  Graph
#: ``k`` is ``{schedule}[k]``, its switch instant ``{schedule}[k].start``.
KEYS = {"schedule": "schedule", "period": "schedule.period",
        "window": "schedule.window", "names": "names", "pinning": "pinning"}


def _size(graph):
    """The number of agents of a graph item, or None if it has no square
    shape."""
    if isinstance(graph, Topology):
        return graph.N
    try:
        import networkx as nx
    except ImportError:  # pragma: no cover - networkx is a dependency
        nx = None
    if nx is not None and isinstance(graph, nx.Graph):
        return graph.number_of_nodes()
    shape = graph.shape if sps.issparse(graph) else np.shape(graph) \
        if not isinstance(graph, (str, bytes, dict)) else ()
    try:
        shape = tuple(shape)
    except TypeError:
        return None
    if len(shape) == 2 and shape[0] == shape[1] and shape[0] > 0:
        return int(shape[0])
    return None


def _union(graphs):
    """``(A, h)``: the elementwise maximum of the graphs' weights."""
    A, h = graphs[0].A, graphs[0].h
    for g in graphs[1:]:
        if sps.issparse(A) or sps.issparse(g.A):
            A = sps.csr_array(sps.csr_array(A).maximum(sps.csr_array(g.A)))
        else:
            A = np.maximum(A, g.A)
        h = np.maximum(h, g.h)
    return A, h


@dataclass(frozen=True, eq=False)
class Schedule:
    """A time-triggered schedule of graphs.  Build it with
    `Schedule.from_graphs`, which validates its arguments; the constructor
    only checks that every graph has the schedule's kind (`directed`).

    Graph ``s`` is active from ``times[s]`` on, until ``times[s + 1]``
    (right-continuous); with a `period` the schedule repeats.

    Parameters
    ----------
    times : tuple of float
        The switch instants: ``times[0] == 0``, strictly increasing.
    graphs : tuple of Topology
        The graph of each segment (same names, the schedule's `directed`).
    period : float or None
        None: the last graph holds for ever; else the schedule repeats with
        this period (> every time).
    window : float or None
        The reachability window (s); None: the union of all the graphs.
    directed : bool
        Whether the graphs may be non-symmetric: the `directed` argument of
        `from_graphs`, or True if one of the graphs is directed.  The
        `union` has this kind.

    Raises
    ------
    GraphError
        If a graph's kind is not the schedule's `directed` (the
        constructor); from `from_graphs`, listing every problem of the
        times, graphs, pinning, period and window.

    Examples
    --------
    A ring and a path of three agents, switching every second:

    >>> ring = [[0, 1, 1], [1, 0, 1], [1, 1, 0]]
    >>> path = [[0, 1, 0], [1, 0, 1], [0, 1, 0]]
    >>> s = masndo.Schedule.from_graphs([0.0, 1.0], [ring, path],
    ...                                 pinning=[1, 0, 0], period=2.0)
    >>> s.index_at(0.5), s.index_at(1.0), s.index_at(2.5)
    (0, 1, 0)
    >>> s.switch_times(0.0, 4.0)
    array([1., 2., 3.])
    >>> s.union.edge_count
    3
    """

    times: tuple[float, ...]
    graphs: tuple[Topology, ...]
    period: float | None = None
    window: float | None = None
    directed: bool = False

    def __post_init__(self) -> None:
        # `from_graphs` validates; a Schedule built directly must at least
        # not mislabel its graphs (the union's kind follows `directed`)
        kinds = {bool(getattr(g, "directed", False)) for g in self.graphs}
        if kinds - {bool(self.directed)}:
            raise GraphError(
                f"Schedule(directed={self.directed}) holds "
                f"{'directed' if True in kinds else 'undirected'} graphs: "
                f"every graph must have the schedule's kind; build it with "
                f"Schedule.from_graphs(times, graphs, directed=...)")

    @classmethod
    def from_graphs(cls, times: Sequence[float],
                    graphs: Sequence[npt.ArrayLike | networkx.Graph |
                                     sps.sparray | Topology],
                    pinning: Any = None,
                    names: Sequence[str] | None = None,
                    directed: bool = False, period: float | None = None,
                    window: float | None = None,
                    keys: Mapping[str, Any] | None = None) -> Schedule:
        """Validate and build.

        Parameters
        ----------
        times : sequence of float
            The switch instants, one per graph: ``times[0] == 0``, strictly
            increasing (two equal times would be an empty segment), finite.
        graphs : sequence
            One graph per segment: adjacency arrays, networkx graphs (as
            `Topology.from_graph` takes them) or `Topology` objects (used
            as they are, with their pinning; an undirected one is taken as
            directed in a directed schedule, a directed one is refused in an
            undirected schedule).
        pinning : array_like (N,) or dict, or a list of them, optional
            The pinning weights of every graph, or a list (or an (S, N)
            array) with one entry per graph (an entry None: the graph has
            none, or, for a networkx graph, its node attribute
            ``pinning``).
        names : sequence of str, optional
            Agent names (those of the first `Topology` given, else ``A1 ..
            AN``).
        directed : bool
            Whether the graphs may be non-symmetric (`Topology.from_graph`);
            the schedule, every graph and the `union` then have this kind.
        period : float, optional
            Repeat the schedule with this period (> ``times[-1]``).  None:
            the last graph holds for ever, so it must reach every agent on
            its own.
        window : float, optional
            The reachability window (> 0, finite): the union of the graphs
            active over every window ``[t, t + window)`` (t a switch
            instant; wrapping around with a period) must reach every agent
            from the leader.  None: the union of all the graphs must.
        keys : dict, optional
            What the messages call the items (`KEYS` by default).  An entry
            ``"pinnings"`` (a list, one key per graph) names where each
            graph's pinning comes from.

        Raises
        ------
        GraphError
            Listing every problem, each naming the item (``schedule[2]
            .adjacency``, ``schedule.window``), the rule and the fix.
        """
        keys = {**KEYS, **(keys or {})}
        skey = keys["schedule"]
        p = Problems("schedule", GraphError)
        graphs = list(graphs) if isinstance(graphs, (list, tuple)) \
            else [graphs] if graphs is not None else []
        times = list(times) if isinstance(times, (list, tuple, np.ndarray)) \
            else [cast(float, times)]           # one instant alone
        S = len(graphs)
        if S == 0:
            p.add(skey, "must have at least one graph", Found("none"))
            p.raise_if_any(header="invalid schedule:")
        if len(times) != S:
            p.add(f"{skey}.times", f"must give one switch instant per graph "
                  f"({S} graphs)", Found(f"{len(times)} times"))
        good: list[float] | None = []
        for k, t in enumerate(times[:S]):
            if not is_number(t):
                p.add(f"{skey}[{k}].start", "must be a finite number (the "
                      "switch instant, s)", t)
                good = None
            elif good is not None:
                good.append(float(t))
        if good is not None and len(good) == S:
            if good[0] != 0.0:
                p.add(f"{skey}[0].start", "must be 0 (the first graph holds "
                      "from the start)", good[0])
            for k in range(1, S):
                if good[k] <= good[k - 1]:
                    rule = ("must be later than the switch before it (two "
                            "equal instants make an empty segment)"
                            if good[k] == good[k - 1] else
                            "must be later than the switch before it (the "
                            "instants strictly increasing)")
                    p.add(f"{skey}[{k}].start", rule, Found(
                        f"{good[k]:g} after {skey}[{k - 1}].start = "
                        f"{good[k - 1]:g}"),
                        "remove one of the graphs or give increasing times")
        else:
            good = None
        if period is not None:
            if not is_number(period) or period <= 0:
                p.add(keys["period"], "must be a finite number > 0 (s)",
                      period)
                period = None
            elif good is not None and period <= good[-1]:
                p.add(keys["period"], "must be later than the last switch "
                      "(the last graph needs a non-empty segment)",
                      Found(f"{period:g} <= {skey}[{S - 1}].start = "
                            f"{good[-1]:g}"))
                period = None
            else:
                period = float(period)
        if window is not None:
            if not is_number(window) or window <= 0:
                p.add(keys["window"], "must be a finite number > 0 (s; an "
                      "empty or negative window reaches nobody)", window,
                      "give the length of the window over which the union "
                      "of the graphs reaches every agent")
                window = None
            else:
                window = float(window)

        # -- the graphs --------------------------------------------------
        first = next((g for g in graphs if isinstance(g, Topology)), None)
        if names is None and first is not None:
            names = list(first.names)
        sizes = [_size(g) for g in graphs]
        N = len(names) if names is not None else next(
            (n for n in sizes if n is not None), None)
        if names is None and N is not None:
            names = default_names(N)
        # None only if no graph has a shape, each then a problem below
        names = cast(Sequence[str], names)
        if isinstance(pinning, np.ndarray) and pinning.ndim == 2:
            pinning = list(pinning)             # one row per graph
        per_graph = isinstance(pinning, (list, tuple)) and len(pinning) == S \
            and all(v is None or isinstance(v, dict) or np.ndim(v) == 1
                    for v in pinning)
        pins = list(pinning) if per_graph else [pinning] * S
        pkeys = keys.get("pinnings") or [
            f"{skey}[{k}].pinning" if per_graph else keys["pinning"]
            for k in range(S)]
        tops = []
        for k, g in enumerate(graphs):
            gkey = f"{skey}[{k}]"
            if isinstance(g, Topology):
                if list(g.names) != list(names):
                    p.add(f"{gkey}.names", f"must be the agents of the "
                          f"schedule, in order ({list(names)[:20]})",
                          list(g.names)[:20],
                          "give every graph the same agents")
                elif g.directed and not directed:
                    p.add(gkey, "must be undirected like the schedule",
                          Found("a directed Topology"),
                          "pass directed=True")
                else:               # one kind for every graph
                    tops.append(replace(g, directed=True) if directed
                                and not g.directed else g)
                continue
            if sizes[k] is not None and N is not None and sizes[k] != N:
                p.add(f"{gkey}.adjacency", f"must be {N} x {N} like the "
                      f"other graphs (the same agents in every graph)",
                      Found(f"{sizes[k]} agents"))
                continue
            try:
                tops.append(Topology.from_graph(
                    g, pins[k], names, directed=directed, reachable=False,
                    keys={"graph": f"{gkey}.adjacency",
                          "pinning": pkeys[k], "names": keys["names"]}))
            except GraphError as exc:
                p.extend(exc.problems)
        p.raise_if_any(header="invalid schedule:")

        # `good` holds every time once the problems above are none
        out = cls(times=tuple(cast(list[float], good)), graphs=tuple(tops),
                  period=period, window=window, directed=bool(directed) or any(
                      g.directed for g in tops))
        for (ta, tb), idx in out._windows():
            A, h = _union([tops[s] for s in idx])
            missed = [names[int(i)]
                      for i in np.flatnonzero(~reached(A, h))]
            if not missed:
                continue
            more = " ..." if len(missed) > 20 else ""
            where = keys["window"] if window is not None else skey
            if tb == np.inf and len(idx) == 1 and S > 1:
                what = (f"the last graph ({skey}[{S - 1}]), which holds "
                        f"for ever from t = {ta:g} (no period)")
                fix = ("make the last graph reach every agent, or give a "
                       "period")
            elif window is None:
                what = "the union of all the graphs"
                fix = "add edges or pinning weights reaching them"
            else:
                active = ", ".join(f"{skey}[{r}]" for r in idx)
                what = (f"the graphs active in the window [{ta:g}, {tb:g}) "
                        f"({active}; their union)")
                fix = ("make the graphs of every window reach them, or a "
                       "longer window")
            p.add(where, f"must let every agent be reached from the leader "
                  f"in every window ({REACH_RULE})",
                  Found(f"{what} does not reach agents {missed[:20]}{more}"),
                  fix)
        p.raise_if_any(header="invalid schedule:")
        return out

    # -- windows -----------------------------------------------------------

    def _windows(self):
        """``[((ta, tb), graph indices)]``: every window the reachability
        rule checks and the graphs active in it."""
        S, times = len(self.graphs), np.array(self.times)
        if self.window is None:
            out = [((0.0, np.inf), tuple(range(S)))]
            if self.period is None and S > 1:
                out.append(((times[-1], np.inf), (S - 1,)))
            return out
        out = []
        for s in range(S):
            ta = float(times[s])
            tb = ta + self.window
            if self.period is None:
                idx = [s] + [r for r in range(s + 1, S) if times[r] < tb]
            elif self.window >= self.period:
                idx = list(range(S))
            else:
                idx = sorted({self.index_at(t) for t in
                              [ta] + list(self.switch_times(ta, tb))})
            out.append(((ta, tb if self.period is not None or s < S - 1
                         else np.inf), tuple(idx)))
        return out

    # -- structure ---------------------------------------------------------

    @property
    def names(self) -> tuple[str, ...]:
        return self.graphs[0].names

    @property
    def N(self) -> int:
        return self.graphs[0].N

    @functools.cached_property
    def union(self) -> Topology:
        """The `Topology` of every edge and pinning weight the schedule ever
        uses (elementwise maxima; its structure, not a graph that is ever
        active)."""
        A, h = _union(self.graphs)
        return Topology(A=A, h=h, names=self.names, directed=self.directed)

    # -- time --------------------------------------------------------------

    def _phase(self, t):
        """``(k, tau)``: the period number and the time within it (``(0,
        t)`` without a period)."""
        if self.period is None:
            return 0, float(t)
        k = np.floor(t / self.period)
        tau = float(t - k * self.period)
        if tau >= self.period:
            k, tau = k + 1, tau - self.period
        return int(k), tau

    def index_at(self, t: float) -> int:
        """The index of the graph active at `t` (right-continuous: from a
        switch instant on, the new graph; a time within rounding of a switch
        instant counts as at it).  Before 0, the first graph."""
        k, tau = self._phase(t)
        tol = 8 * np.finfo(float).eps * max(1.0, abs(float(t)))
        if self.period is not None and tau + tol >= self.period:
            return 0
        s = int(np.searchsorted(self.times, tau + tol, side="right")) - 1
        return max(s, 0)

    def topology_at(self, t: float) -> Topology:
        """The `Topology` active at `t` (`index_at`)."""
        return self.graphs[self.index_at(t)]

    def switch_times(self, t0: float,
                     t1: float) -> npt.NDArray[np.float64]:
        """The switch instants strictly inside ``(t0, t1)``, increasing (an
        array)."""
        times = np.array(self.times[1:] if self.period is None
                         else self.times)
        if len(self.graphs) == 1:
            return np.array([])
        if self.period is not None:
            k0 = int(np.floor(t0 / self.period)) - 1
            k1 = int(np.ceil(t1 / self.period)) + 1
            times = (np.arange(k0, k1 + 1)[:, None] * self.period
                     + times[None, :]).ravel()
        return times[(times > t0) & (times < t1)]

    def segments(self, t0: float,
                 t1: float) -> list[tuple[float, float, int]]:
        """``[(ta, tb, index)]``: the pieces of ``[t0, t1]`` between switch
        instants, each with the index of its graph."""
        cuts = [float(t0)] + self.switch_times(t0, t1).tolist() + [float(t1)]
        return [(ta, tb, self.index_at(ta))
                for ta, tb in zip(cuts[:-1], cuts[1:])]


# -- cutting a run at the switch instants ----------------------------------------

#: A switch instant within this many ulps (of the run's time scale) of a
#: run's start or end, or of the current time, counts as at it
#: (`switch_tolerance`).
SWITCH_ULPS = 64


def switch_tolerance(t0: float, t1: float) -> float:
    """The rounding tolerance of a run over ``[t0, t1]``: `SWITCH_ULPS`
    ulps of ``max(1, |t0|, |t1|)``."""
    return SWITCH_ULPS * np.finfo(float).eps * max(1.0, abs(float(t0)),
                                                   abs(float(t1)))


def next_switch(schedule: Schedule, t: float, t0: float,
                t1: float) -> float:
    """The first switch instant of `schedule` after `t` in a run over
    ``[t0, t1]`` (``inf`` if none): one within `switch_tolerance` of `t`
    is passed, one within it of `t1` is `t1` (the run ends on the new
    graph, ``schedule.index_at(t1)``).  The one rule the interconnect's
    pieces (`switch_cuts`), the fused path's and the hybrid engine's
    follow."""
    tol = switch_tolerance(t0, t1)
    for ts in schedule.switch_times(float(t), float(t1) + 2 * tol):
        if ts - t > tol:
            return float(t1) if abs(ts - t1) <= tol else float(ts)
    return np.inf


def graph_from(schedule: Schedule, t: float, t0: float,
               t1: float) -> int:
    """The graph of the piece of a run over ``[t0, t1]`` that starts at
    `t`: a switch within `switch_tolerance` after `t` counts as at `t`
    (`next_switch` passes it), so its graph is the piece's."""
    return schedule.index_at(float(t) + switch_tolerance(t0, t1))


def switch_cuts(schedule: Schedule, t0: float,
                t1: float) -> list[float]:
    """``[t0, s_1, .., t1]``: a run over ``[t0, t1]`` cut at the switch
    instants (`next_switch`; none within rounding of either end)."""
    cuts, t = [float(t0)], float(t0)
    while True:
        t = next_switch(schedule, t, t0, t1)
        if t >= t1:
            return cuts + [float(t1)]
        cuts.append(t)


def switch_settings(schedule: Schedule | None,
                    timepts: npt.NDArray[np.float64]
                    ) -> dict[str, list[float]]:
    """``{"switches": [t_s, ..]}``, the switch instants of `schedule`
    inside a run at output times `timepts`, for a result's settings;
    ``{}`` when `schedule` is None (a fixed graph)."""
    if schedule is None:
        return {}
    return {"switches": schedule.switch_times(
        float(timepts[0]), float(timepts[-1])).tolist()}
