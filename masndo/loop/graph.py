"""The communication graph: validation and the matrices of Section 1.

An undirected weighted graph with adjacency ``A`` (``a_ij >= 0``,
``a_ii = 0``), pinning weights ``h`` to the virtual leader, ``d_i = sum_j
a_ij``, ``L = diag(d) - A``, ``Ltilde = L + H`` and ``b_i = d_i + h_i``.
``Ltilde`` is positive definite iff every connected component has a pinned
agent, which `Topology` checks (naming the agents that no path connects to a
pinned agent).
"""

import re
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sps

from masndo.errors import GraphError

__all__ = ["Topology", "default_names"]

_NAME = re.compile(r"^[A-Za-z][A-Za-z0-9]*$")


def default_names(N):
    """``['A1', ..., 'AN']``."""
    return [f"A{i + 1}" for i in range(N)]


#: networkx graphs of this many nodes or more are held sparse.
SPARSE_FROM = 1000


def _sparse_problems(A):
    """The graph checks of `Topology.from_graph` for a sparse A."""
    problems = []
    if not np.all(np.isfinite(A.data)):
        return ["`graph`: weights must be finite"]
    coo = A.tocoo()
    neg = np.flatnonzero(coo.data < 0)
    if neg.size:
        k = neg[0]
        problems.append(f"`graph`: weights must be >= 0, got "
                        f"a[{coo.row[k]},{coo.col[k]}] = {coo.data[k]}")
    diag = A.diagonal()
    if np.any(diag != 0):
        i = int(np.flatnonzero(diag)[0])
        problems.append(f"`graph`: the diagonal must be zero (no "
                        f"self-loops), got a[{i},{i}] = {diag[i]}")
    asym = (A - A.T).tocoo()
    scale = max(1.0, float(np.abs(A.data).max()) if A.nnz else 1.0)
    bad = np.flatnonzero(np.abs(asym.data) > 1e-12 * scale)
    if bad.size:
        i, j = asym.row[bad[0]], asym.col[bad[0]]
        problems.append(f"`graph`: the graph must be undirected (A "
                        f"symmetric), got a[{i},{j}] = {A[i, j]} but "
                        f"a[{j},{i}] = {A[j, i]}")
    return problems


@dataclass(frozen=True, eq=False)
class Topology:
    """A validated graph.  Build it with `Topology.from_graph`."""

    A: np.ndarray
    h: np.ndarray
    names: tuple

    @classmethod
    def from_graph(cls, graph, pinning=None, names=None):
        """Validate and build.

        Parameters
        ----------
        graph : array_like (N, N) or networkx.Graph
            Weighted adjacency matrix, or an undirected networkx graph whose
            edge attribute ``weight`` (default 1) gives a_ij.  Node order is
            ``list(graph.nodes)``.
        pinning : array_like (N,) or dict, optional
            The pinning weights h_i >= 0; a dict maps node (or agent name)
            to h_i, missing nodes being unpinned.  For a networkx graph the
            node attribute ``pinning`` is used when this is not given.
        names : sequence of str, optional
            Agent names, ``A1 .. AN`` by default.
        """
        nodes = None
        try:
            import networkx as nx
        except ImportError:  # pragma: no cover - networkx is a dependency
            nx = None
        if nx is not None and isinstance(graph, nx.Graph):
            if graph.is_directed():
                raise GraphError("`graph`: a directed networkx graph was "
                                 "given; the scheme needs an undirected graph"
                                 " (use graph.to_undirected())")
            nodes = list(graph.nodes)
            if len(nodes) >= SPARSE_FROM:
                A = sps.csr_array(nx.to_scipy_sparse_array(
                    graph, nodelist=nodes, weight="weight", dtype=float))
            else:
                A = nx.to_numpy_array(graph, nodelist=nodes, weight="weight",
                                      dtype=float)
            if pinning is None:
                pinning = {v: graph.nodes[v].get("pinning", 0.0)
                           for v in nodes}
        elif sps.issparse(graph):
            A = sps.csr_array(graph, dtype=float)
        else:
            try:
                A = np.array(graph, dtype=float)
            except (TypeError, ValueError) as exc:
                raise GraphError(f"`graph` must be a numeric (N, N) array or "
                                 f"a networkx graph ({exc})") from None
        if sps.issparse(A):
            A.eliminate_zeros()         # a stored 0 is no edge
        problems = []
        if A.ndim != 2 or A.shape[0] != A.shape[1]:
            raise GraphError(f"`graph`: the adjacency matrix must be square "
                             f"(N, N), got shape {A.shape}")
        N = A.shape[0]
        if N < 1:
            raise GraphError("`graph`: the network needs at least one agent")
        names = list(default_names(N) if names is None else names)
        if len(names) != N:
            problems.append(f"`names`: {len(names)} names for {N} agents")
        bad = [n for n in names if not isinstance(n, str) or not _NAME.match(n)]
        if bad:
            problems.append(f"`names`: {bad} are not valid agent names (a "
                            f"letter, then letters or digits, e.g. 'A1')")
        if len(set(names)) != len(names):
            problems.append(f"`names`: duplicate agent names in {names}")
        h = cls._pinning(pinning, N, nodes, names, problems)
        if sps.issparse(A):
            problems += _sparse_problems(A)
        elif not np.all(np.isfinite(A)):
            problems.append("`graph`: weights must be finite")
        else:
            if np.any(A < 0):
                i, j = np.argwhere(A < 0)[0]
                problems.append(f"`graph`: weights must be >= 0, got "
                                f"a[{i},{j}] = {A[i, j]}")
            if np.any(np.diag(A) != 0):
                i = int(np.flatnonzero(np.diag(A))[0])
                problems.append(f"`graph`: the diagonal must be zero (no "
                                f"self-loops), got a[{i},{i}] = {A[i, i]}")
            if not np.allclose(A, A.T, rtol=1e-12, atol=0):
                i, j = np.argwhere(~np.isclose(A, A.T, rtol=1e-12, atol=0))[0]
                problems.append(f"`graph`: the graph must be undirected (A "
                                f"symmetric), got a[{i},{j}] = {A[i, j]} but "
                                f"a[{j},{i}] = {A[j, i]}")
        if problems:
            raise GraphError(problems, header="invalid graph:")
        top = cls(A=A, h=h, names=tuple(names))
        unreached = top._unpinned_agents()
        if unreached:
            raise GraphError(
                f"agents {unreached} are connected by no path to a pinned "
                f"agent, so L + H is singular and they cannot follow the "
                f"leader; pin one of them (h_i > 0) or connect them")
        return top

    @staticmethod
    def _pinning(pinning, N, nodes, names, problems):
        if pinning is None:
            problems.append("`pinning`: no agent is pinned to the leader; "
                            "give h with at least one h_i > 0")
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
                    problems.append(f"`pinning`: unknown agent {k!r}")
        else:
            h = np.array(pinning, dtype=float)
            if h.shape != (N,):
                problems.append(f"`pinning` must have one entry per agent "
                                f"(length {N}), got shape {h.shape}")
                return np.zeros(N)
        if not np.all(np.isfinite(h)) or np.any(h < 0):
            problems.append(f"`pinning`: weights must be finite and >= 0, "
                            f"got {h.tolist()}")
        elif not np.any(h > 0):
            problems.append(f"`pinning`: no agent is pinned to the leader "
                            f"(every h_i = 0, got {h.tolist()}); give at "
                            f"least one h_i > 0")
        return h

    def _unpinned_agents(self):
        N = len(self.names)
        if sps.issparse(self.A):
            from scipy.sparse.csgraph import connected_components
            _, comp = connected_components(self.A, directed=False)
            ok = set(comp[self.h > 0].tolist())
            return [self.names[i] for i in range(N) if comp[i] not in ok]
        seen = set(np.flatnonzero(self.h > 0).tolist())
        stack = list(seen)
        while stack:
            i = stack.pop()
            for j in np.flatnonzero(self.A[i] > 0):
                if j not in seen:
                    seen.add(int(j))
                    stack.append(int(j))
        return [self.names[i] for i in range(N) if i not in seen]

    # -- derived matrices --------------------------------------------------

    @property
    def N(self):
        return len(self.names)

    @property
    def sparse(self):
        """True if `A` is held as a scipy sparse array (large graphs)."""
        return sps.issparse(self.A)

    @property
    def degree(self):
        """``d_i = sum_j a_ij``."""
        return np.asarray(self.A.sum(axis=1)).ravel()

    @property
    def b(self):
        """``b_i = d_i + h_i``."""
        return self.degree + self.h

    @property
    def laplacian(self):
        """``L = diag(d) - A`` (sparse for a sparse graph)."""
        if self.sparse:
            return sps.csr_array(sps.diags_array(self.degree) - self.A)
        return np.diag(self.degree) - self.A

    @property
    def Ltilde(self):
        """``L + H``."""
        if self.sparse:
            return sps.csr_array(self.laplacian + sps.diags_array(self.h))
        return self.laplacian + np.diag(self.h)

    @property
    def lambda_max_delta(self):
        """``lambda_max(Ltilde^{-1}) = 1 / lambda_min(L + H)``."""
        if self.sparse:
            from scipy.sparse.linalg import eigsh
            lam = eigsh(self.Ltilde.tocsc(), k=1, sigma=0.0, which="LM",
                        return_eigenvectors=False)[0]
            return 1.0 / float(lam)
        return 1.0 / np.linalg.eigvalsh(self.Ltilde).min()

    def neighbours(self, i):
        """``{name_j: a_ij}`` for the neighbours of agent ``i`` (index)."""
        if self.sparse:
            row = self.A[[i], :].tocsr()
            return {self.names[j]: float(v)
                    for j, v in zip(row.indices, row.data) if v > 0}
        return {self.names[j]: float(self.A[i, j])
                for j in np.flatnonzero(self.A[i] > 0)}
