"""The communication graph: validation and the matrices of Section 1.

A weighted graph with adjacency ``A`` (``a_ij >= 0``, ``a_ii = 0``; ``a_ij >
0`` means agent i receives from agent j, row i is what i reads), pinning
weights ``h`` to the virtual leader, ``d_i = sum_j a_ij``, ``L = diag(d) -
A``, ``Ltilde = L + H`` and ``b_i = d_i + h_i``.  The paper's graph is
undirected (``A`` symmetric); ``directed=True`` drops the symmetry.

Every agent must be reached from the leader: i is reached if ``h_i > 0`` or
``a_ij > 0`` for some reached j (a spanning tree rooted at the leader; for an
undirected graph, a pinned agent in every connected part, which makes
``Ltilde`` positive definite).  `Topology` checks it and names the agents
that are not reached.
"""

from __future__ import annotations

import re
from collections.abc import Hashable, Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, cast

import numpy as np
import numpy.typing as npt
import scipy.sparse as sps

if TYPE_CHECKING:                                   # pragma: no cover
    import networkx

from masndo.errors import GraphError
from masndo.problems import Found, Problem, Problems, close_matches

__all__ = ["Topology", "default_names", "is_agent_name", "reached",
           "nonzeros", "KEYS", "REACH_RULE"]

_NAME = re.compile(r"^[A-Za-z][A-Za-z0-9]*$")

#: The rule of an agent's name, as the messages state it.
NAME_RULE = "a letter, then letters or digits, e.g. 'A1'"


def is_agent_name(name: object) -> bool:
    """True for a valid agent name (a letter, then letters or digits)."""
    return isinstance(name, str) and _NAME.match(name) is not None


def default_names(N: int) -> list[str]:
    """``['A1', ..., 'AN']``."""
    return [f"A{i + 1}" for i in range(N)]


#: networkx graphs of this many nodes or more are held sparse.
SPARSE_FROM = 1000


#: The names the messages of `Topology.from_graph` give the graph, the
#: pinning weights and the agent names (a scenario file passes its keys).
KEYS = {"graph": "graph", "pinning": "pinning", "names": "names"}


#: The reachability rule, as the messages state it.
REACH_RULE = "a spanning tree rooted at the leader: a_ij > 0 means i " \
    "receives from j"


def reached(A: npt.ArrayLike | sps.sparray,
            h: npt.ArrayLike) -> npt.NDArray[np.bool_]:
    """A boolean mask of the agents reached from the leader through the
    adjacency `A` (dense or sparse; ``a_ij > 0``: i receives from j) and the
    pinning `h`: i is reached if ``h_i > 0`` or ``a_ij > 0`` for a reached
    j."""
    from scipy.sparse.csgraph import breadth_first_order
    h = np.asarray(h, dtype=float)
    N = h.size
    # node 0 the leader, node j + 1 agent j; an edge j -> i where a_ij > 0
    A = sps.csr_array(A) if sps.issparse(A) else sps.csr_array(
        np.asarray(A, dtype=float))
    M = sps.block_array([[None, sps.csr_array((h > 0).astype(float)[None])],
                         [sps.csr_array((N, 1)), (A > 0).T.astype(float)]])
    order = breadth_first_order(sps.csr_array(M), 0, directed=True,
                                return_predecessors=False)
    seen = np.zeros(N, dtype=bool)
    seen[order[order > 0] - 1] = True
    return seen


def _problem(key, rule, found, fix=None):
    """One problem (`masndo.problems.Problem`); `found` is described in
    words (a `Found`)."""
    return Problem(key, rule, Found(found), fix)


def nonzeros(M: npt.NDArray[Any] | sps.sparray
             ) -> tuple[npt.NDArray[np.intp], npt.NDArray[np.intp],
                        npt.NDArray[Any]]:
    """``(rows, cols, values)`` of the stored (sparse) or nonzero (dense,
    nan and inf included) entries of `M`."""
    if sps.issparse(M):
        coo = sps.coo_array(M)
        return coo.row, coo.col, coo.data
    rows, cols = np.nonzero(M != 0)
    return rows, cols, M[rows, cols]


def _entry_problems(p, A, key, label, symmetric=True):
    """Add to `p` the checks of `Topology.from_graph` on the entries of A
    (dense or sparse alike, one pass over its nonzero entries): finite,
    >= 0, a zero diagonal, symmetric (if `symmetric`); each problem shows
    the first entry that breaks the rule, named by the agents (``a[A3, A4]
    = -0.5``)."""
    rows, cols, vals = nonzeros(A)

    def entry(k):
        return f"a[{label(rows[k])}, {label(cols[k])}] = {float(vals[k]):g}"

    bad = np.flatnonzero(~np.isfinite(vals))
    if bad.size:                        # the checks below need numbers
        return p.add(key, "weights must be finite", Found(entry(bad[0])))
    for rule, hits in (("weights must be >= 0", vals < 0),
                       ("must have a zero diagonal (no self-loops)",
                        rows == cols)):
        k = np.flatnonzero(hits)
        if k.size:
            p.add(key, rule, Found(entry(k[0])))
    if not symmetric:
        return
    scale = max(1.0, float(np.abs(vals).max()) if vals.size else 1.0)
    drow, dcol, dval = nonzeros(A - A.T)
    k = np.flatnonzero(np.abs(dval) > 1e-12 * scale)
    if k.size:
        i, j = int(drow[k[0]]), int(dcol[k[0]])
        p.add(key, "must be symmetric (an undirected graph)", Found(
            f"a[{label(i)}, {label(j)}] = {float(A[i, j]):g} but "
            f"a[{label(j)}, {label(i)}] = {float(A[j, i]):g}"))


@dataclass(frozen=True, eq=False)
class Topology:
    """A validated graph.  Build it with `Topology.from_graph`.

    ``A[i, j] = a_ij > 0`` means agent i receives from agent j; `directed`
    says whether `A` may be non-symmetric.  The constructor stores its
    arguments as they are, unchecked; `from_graph` validates them and is
    the way to build one.

    Parameters
    ----------
    A : numpy.ndarray (N, N) or scipy.sparse.csr_array
        The weighted adjacency matrix, ``A[i, j] = a_ij``; a scipy sparse
        array for a large graph (`sparse`).
    h : numpy.ndarray (N,)
        The pinning weights ``h_i >= 0`` to the virtual leader.
    names : tuple of str
        The agents' names, in node order.
    directed : bool
        Whether `A` may be non-symmetric; False (default): an undirected
        graph.

    Raises
    ------
    GraphError
        From `from_graph`, listing every problem of the graph, the
        pinning or the names.

    Examples
    --------
    >>> top = masndo.Topology.from_graph([[0, 1], [1, 0]], pinning=[1, 0])
    >>> top.names
    ('A1', 'A2')
    >>> top.Ltilde
    array([[ 2., -1.],
           [-1.,  1.]])
    >>> print(f"{top.lambda_max_delta:.3g}")
    2.62
    >>> masndo.Topology.from_graph([[0, 1], [1, 0]], pinning=[0, 0])
    Traceback (most recent call last):
    ...
    masndo.errors.GraphError: invalid graph:
      - `pinning` must pin at least one agent to the leader (h_i > 0); ...
    """

    A: npt.NDArray[np.float64] | sps.csr_array
    h: npt.NDArray[np.float64]
    names: tuple[str, ...]
    directed: bool = False

    @classmethod
    def from_graph(cls, graph: npt.ArrayLike | networkx.Graph | sps.sparray,
                   pinning: npt.ArrayLike | Mapping[Hashable, float] |
                   None = None,
                   names: Sequence[str] | None = None,
                   keys: Mapping[str, str] | None = None,
                   directed: bool = False,
                   reachable: bool = True) -> Topology:
        """Validate and build.

        Parameters
        ----------
        graph : array_like (N, N) or networkx.Graph
            Weighted adjacency matrix (``a_ij > 0``: agent i receives from
            agent j), or a networkx graph whose edge attribute ``weight``
            (default 1) gives the weights.  Node order is
            ``list(graph.nodes)``.  A `networkx.DiGraph` needs
            ``directed=True``; its edge ``(j, i)`` means j sends to i
            (``a_ij`` = its weight).
        pinning : array_like (N,) or dict, optional
            The pinning weights h_i >= 0; a dict maps node (or agent name)
            to h_i, missing nodes being unpinned.  For a networkx graph the
            node attribute ``pinning`` is used when this is not given.
        names : sequence of str, optional
            Agent names, ``A1 .. AN`` by default.
        keys : dict, optional
            What the messages call ``graph``, ``pinning`` and ``names``
            (`KEYS` by default; a scenario file gives its keys, e.g.
            ``graph.adjacency``).
        directed : bool
            False (default): `A` must be symmetric (the paper's undirected
            graph).  True: any weights ``a_ij >= 0``.
        reachable : bool
            True (default): refuse a graph in which some agent is not
            reached from the leader (`unreached`), or no agent is pinned.
            False skips both checks (the graphs of a `Schedule`, whose
            union is checked instead).

        Raises
        ------
        GraphError
            Listing every problem found; entries of A are named by the
            agents' names (``a[A3, A4] = -0.5``).
        """
        keys = {**KEYS, **(keys or {})}
        gkey, nkey = keys["graph"], keys["names"]
        nodes = None
        try:
            import networkx as nx
        except ImportError:  # pragma: no cover - networkx is a dependency
            nx = None
        if nx is not None and isinstance(graph, nx.Graph):
            if graph.is_directed() and not directed:
                raise GraphError(_problem(
                    gkey, "must be undirected (use graph.to_undirected(), "
                    "or directed=True for a directed graph)",
                    "a directed networkx graph"))
            nodes = list(graph.nodes)
            if len(nodes) >= SPARSE_FROM:
                A = sps.csr_array(nx.to_scipy_sparse_array(
                    graph, nodelist=nodes, weight="weight", dtype=float).T)
            else:
                # networkx puts edge (j, i) at [j, i]; a_ij is at [i, j]
                A = nx.to_numpy_array(graph, nodelist=nodes, weight="weight",
                                      dtype=float).T.copy()
            if pinning is None:
                pinning = {v: graph.nodes[v].get("pinning", 0.0)
                           for v in nodes}
        elif sps.issparse(graph):
            A = sps.csr_array(graph, dtype=float)
        else:
            try:
                A = np.array(graph, dtype=float)
            except (TypeError, ValueError) as exc:
                raise GraphError(_problem(
                    gkey, "must be a numeric (N, N) array or a networkx "
                    "graph", f"{type(graph).__name__} ({exc})")) from None
        if sps.issparse(A):
            A.eliminate_zeros()         # a stored 0 is no edge
        p = Problems("graph", GraphError)
        square = A.ndim == 2 and A.shape[0] == A.shape[1] and A.shape[0] > 0
        if not square:
            p.add(gkey, "must be a square (N, N) array with N >= 1 (one row "
                  "and column per agent)", Found(f"shape {A.shape}"))
        N = A.shape[0] if square else None
        # N is known where the names are defaulted (no names: N given)
        names = list(default_names(cast(int, N)) if names is None
                     else names) \
            if N is not None or names is not None else []
        if N is not None and len(names) != N:
            p.add(nkey, f"must name each of the N = {N} agents of the "
                  f"{N} x {N} adjacency", Found(f"{len(names)} names"))
        bad = [n for n in names if not is_agent_name(n)]
        if bad:
            p.add(nkey, f"must be valid agent names ({NAME_RULE})", bad)
        if len(set(map(str, names))) != len(names):
            dup = sorted({str(n) for n in names
                          if list(map(str, names)).count(str(n)) > 1})
            p.add(nkey, "must not repeat a name",
                  Found(f"{dup} more than once"))
        if N is None:
            p.raise_if_any(header="invalid graph:")
        named = len(names) == N and not bad

        def label(i):
            return names[i] if named else f"A{i + 1}"

        h = cls._pinning(pinning, N, nodes, names, p, keys["pinning"],
                         label, required=reachable)
        _entry_problems(p, A, gkey, label, symmetric=not directed)
        p.raise_if_any(header="invalid graph:")
        top = cls(A=A, h=h, names=tuple(names), directed=bool(directed))
        unreached = top.unreached() if reachable else []
        more = " ..." if len(unreached) > 20 else ""
        if unreached and directed:
            raise GraphError(_problem(
                gkey, f"must reach every agent from the leader ({REACH_RULE})",
                f"agents {unreached[:20]}{more} not reached" + (
                    f" ({len(unreached)} agents)" if more else ""),
                "add an edge a_ij > 0 from a reached agent j to each of "
                "them, or pin one of them (h_i > 0)"))
        if unreached:
            raise GraphError(_problem(
                keys["pinning"], "must pin an agent in every connected part "
                "of the graph (otherwise L + H is singular and the agents no "
                "path connects to a pinned agent cannot follow the leader)",
                f"agents {unreached[:20]}{more}"
                f" connected by no path to a pinned agent",
                "pin one of them (h_i > 0) or connect them"))
        return top

    @staticmethod
    def _pinning(pinning, N, nodes, names, p, key, label, required=True):
        if pinning is None and not required:
            return np.zeros(N)
        if pinning is None:
            p.add(key, "must pin at least one agent to the leader (h_i > 0)",
                  Found("no pinning weights"),
                  "give h with one weight per agent")
            return np.zeros(N)
        if isinstance(pinning, dict):
            keys = nodes if nodes is not None else list(range(N))
            h = np.zeros(N)
            for k, v in pinning.items():
                if k in keys:
                    h[keys.index(k)] = v
                elif k in names:
                    h[names.index(k)] = v
                else:
                    p.add(key, f"must name agents (the agents are "
                          f"{list(names)[:20]})",
                          Found(f"unknown agent {k!r}"),
                          suggestions=close_matches(k, names))
        else:
            try:
                h = np.array(pinning, dtype=float)
            except (TypeError, ValueError):
                p.add(key, f"must be {N} numbers (one weight h_i per agent)",
                      Found(repr(pinning)))
                return np.zeros(N)
            if h.shape != (N,):
                p.add(key, f"must have one weight per agent (length N = "
                      f"{N})", Found(f"shape {h.shape}"))
                return np.zeros(N)
        if not np.all(np.isfinite(h)) or np.any(h < 0):
            i = int(np.flatnonzero(~np.isfinite(h) | (h < 0))[0])
            p.add(key, "weights must be finite and >= 0",
                  Found(f"h[{label(i)}] = {h[i]:g}"))
        elif required and not np.any(h > 0):
            p.add(key, "must pin at least one agent to the leader (h_i > 0)",
                  Found(f"every h_i = 0 ({h.tolist()[:20]})"),
                  "give at least one h_i > 0")
        return h

    def unreached(self) -> list[str]:
        """The names of the agents not reached from the leader: i is
        reached if ``h_i > 0`` or ``a_ij > 0`` for some reached j."""
        return [self.names[i] for i in np.flatnonzero(
            ~reached(self.A, self.h))]

    # -- derived matrices --------------------------------------------------

    @property
    def N(self) -> int:
        return len(self.names)

    @property
    def sparse(self) -> bool:
        """True if `A` is held as a scipy sparse array (large graphs)."""
        return sps.issparse(self.A)

    @property
    def edge_count(self) -> int:
        """The number of edges: the arcs (pairs with ``a_ij > 0``) of a
        directed graph, half of them for an undirected one (each edge is
        the two arcs ``a_ij = a_ji > 0``)."""
        arcs = int((self.A > 0).sum())
        return arcs if self.directed else arcs // 2

    @property
    def degree(self) -> npt.NDArray[np.float64]:
        """``d_i = sum_j a_ij``."""
        return np.asarray(self.A.sum(axis=1)).ravel()

    @property
    def b(self) -> npt.NDArray[np.float64]:
        """``b_i = d_i + h_i``."""
        return self.degree + self.h

    @property
    def laplacian(self) -> npt.NDArray[np.float64] | sps.csr_array:
        """``L = diag(d) - A`` (sparse for a sparse graph)."""
        if self.sparse:
            return sps.csr_array(sps.diags_array(self.degree) - self.A)
        return np.diag(self.degree) - self.A

    @property
    def Ltilde(self) -> npt.NDArray[np.float64] | sps.csr_array:
        """``L + H``."""
        if self.sparse:
            return sps.csr_array(self.laplacian + sps.diags_array(self.h))
        return self.laplacian + np.diag(self.h)

    @property
    def lambda_max_delta(self) -> float:
        """``lambda_max(Ltilde^{-1}) = 1 / lambda_min(L + H)`` (undirected
        graphs only)."""
        if self.directed:
            raise GraphError(
                "lambda_max_delta = 1 / lambda_min(L + H) is defined for "
                "undirected graphs only (L + H symmetric); for a directed "
                "graph see masndo.analysis.design.check_design (min Re eig "
                "of L + H and a diagonal Lyapunov certificate)")
        if self.sparse:
            from scipy.sparse.linalg import eigsh
            lam = eigsh(cast(Any, self.Ltilde).tocsc(), k=1, sigma=0.0,
                        which="LM", return_eigenvectors=False)[0]
            return 1.0 / float(lam)
        return 1.0 / np.linalg.eigvalsh(self.Ltilde).min()

    def neighbours(self, i: int) -> dict[str, float]:
        """``{name_j: a_ij}`` for the neighbours of agent ``i`` (index)."""
        if self.sparse:
            row = cast(Any, self.A)[[i], :].tocsr()
            return {self.names[j]: float(v)
                    for j, v in zip(row.indices, row.data) if v > 0}
        return {self.names[j]: float(self.A[i, j])
                for j in np.flatnonzero(self.A[i] > 0)}
