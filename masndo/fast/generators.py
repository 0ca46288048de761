"""Large networks for studies of scale: graphs and heterogeneous agents.

- `ring_graph(N)`, `grid_graph(rows, cols)`: unit weights;
- `random_geometric_graph(N, radius, seed)`: N points uniform in the unit
  square, an edge between points closer than `radius` (networkx's
  generator); redrawn until connected;
- `pinned(N, k, seed)`: pinning weights with k agents pinned;
- `draw_agents(N, model, seed, spread)`: agents of one model whose
  parameters, initial states and disturbance phases are drawn around the
  model's defaults (parameters scaled by ``1 + spread * U(-1, 1)``);
- `large_network(...)`: the above together, as a `Network`.

Every generator takes a seed, so the same call always gives the same
network.
"""

import numpy as np
import scipy.sparse as sps

from masndo.blocks import LinearGain, Sinusoid, SumOfSinusoids
from masndo.errors import GraphError

__all__ = ["ring_graph", "grid_graph", "random_geometric_graph", "pinned",
           "draw_agents", "large_network"]


def ring_graph(N):
    """The cycle of N >= 3 agents, unit weights (a networkx graph)."""
    import networkx as nx
    if N < 3:
        raise GraphError(f"`N` must be >= 3 for a ring, got {N}")
    return nx.cycle_graph(N)


def grid_graph(rows, cols):
    """The rows x cols grid (4-neighbour), unit weights, nodes 0..N-1."""
    import networkx as nx
    if rows < 1 or cols < 1 or rows * cols < 2:
        raise GraphError(f"a grid needs at least 2 nodes, got {rows} x "
                         f"{cols}")
    return nx.convert_node_labels_to_integers(nx.grid_2d_graph(rows, cols))


def random_geometric_graph(N, radius=None, seed=0, max_tries=100):
    """A connected random geometric graph of N nodes in the unit square.

    `radius` defaults to ``1.5 * sqrt(log(N) / (pi N))``, above the
    connectivity threshold; the graph is redrawn (seed + 1, ...) until it
    is connected, at most `max_tries` times."""
    import networkx as nx
    if N < 2:
        raise GraphError(f"`N` must be >= 2, got {N}")
    if radius is None:
        radius = 1.5 * np.sqrt(np.log(N) / (np.pi * N))
    for k in range(max_tries):
        g = nx.random_geometric_graph(N, radius, seed=seed + k)
        if nx.is_connected(g):
            for _, _, d in g.edges(data=True):
                d["weight"] = 1.0
            return g
    raise GraphError(f"no connected random geometric graph of {N} nodes "
                     f"with radius {radius:g} in {max_tries} draws; give a "
                     f"larger `radius`")


def pinned(N, k=1, seed=0, weight=1.0, spacing="random"):
    """Pinning weights h (length N) with `k` agents pinned at `weight`:
    drawn at random (``spacing="random"``) or every N/k-th agent
    (``"even"``)."""
    if not 1 <= k <= N:
        raise GraphError(f"`k` pinned agents must be in 1..{N}, got {k}")
    h = np.zeros(N)
    if spacing == "even":
        h[np.round(np.arange(k) * N / k).astype(int)] = weight
    elif spacing == "random":
        h[np.random.default_rng(seed).choice(N, size=k, replace=False)] = \
            weight
    else:
        raise GraphError(f"`spacing` must be 'random' or 'even', not "
                         f"{spacing!r}")
    return h


def draw_agents(N, model="paper", seed=0, spread=0.2, C=None,
                tau=0.02, L=1.0, x0_scale=0.3, disturbance=0.3):
    """N agents of `model` with parameters drawn around its defaults;
    gains `C` (one, or n; the paper's 100, 10 for n = 2 by default, 10
    otherwise).

    Each parameter is ``default * (1 + spread * U(-1, 1))``; initial
    states ``U(-x0_scale, x0_scale)``; the disturbance at every level and
    component a sinusoid of amplitude `disturbance`, frequency 0.5 rad/s
    and a random phase."""
    from masndo.models import get_model
    from masndo.loop.network import Agent, gc_paused
    mdl = get_model(model)
    n, m = mdl.n, mdl.m
    rng = np.random.default_rng(seed)
    defaults = mdl.parameter_values()
    if C is None:                   # the paper's gains for n = 2
        C = [100.0, 10.0] if n == 2 else [10.0] * n
    C = list(np.atleast_1d(C))
    if len(C) == 1:
        C = C * n
    if len(C) != n:
        raise GraphError(f"`C` must give one gain or n = {n} gains C^1..C^{n}"
                         f" for model {model!r}, got {len(C)}")
    # every draw at once, in the order the agents take them one by one
    # (parameters, then each level's and component's phase, then x0): a
    # uniform draw on [lo, hi) is ``lo + (hi - lo) * random()``, so these
    # are the numbers of N calls in turn (tests/test_large.py checks it)
    names = list(defaults)
    k, nm = len(names), n * m
    U = rng.random((N, k + 2 * nm)) if N > 0 else np.zeros((0, k + 2 * nm))
    scale = 1.0 + spread * (-1.0 + (1.0 - -1.0) * U[:, :k])
    phase = 0.0 + (2 * np.pi - 0.0) * U[:, k:k + nm]
    x0 = -x0_scale + (x0_scale - -x0_scale) * U[:, k + nm:]
    values = np.array([defaults[nm_] for nm_ in names], dtype=float)
    P = (values * scale).tolist()
    ndo = [LinearGain(L, m=m)] * n         # one value: shared by the agents
    agents = []
    with gc_paused():
        for i in range(N):
            ph = phase[i].tolist()
            dist = [[SumOfSinusoids([Sinusoid(disturbance, 0.5,
                                              ph[q * m + l])])
                     for l in range(m)] for q in range(n)]
            agents.append(Agent(model, x0=x0[i].copy(), C=C, tau=tau,
                                params=dict(zip(names, P[i])), ndo=ndo,
                                disturbance=dist))
    return agents


def large_network(N, graph="ring", pinned_agents=None, seed=0,
                  spacing="random", **agents):
    """A `Network` of N agents: ``graph`` one of ``"ring"``, ``"grid"``
    (as square as N allows), ``"geometric"``; ``pinned_agents`` defaults to
    ``max(1, N // 100)``, placed as `pinned` places them (`spacing`);
    keywords go to `draw_agents`."""
    from masndo.loop.network import Network, gc_paused
    if graph == "ring":          # `ring_graph`'s adjacency, without networkx
        if N < 3:
            ring_graph(N)                     # its refusal
        i = np.arange(N)
        g = sps.csr_array((np.ones(2 * N), (np.repeat(i, 2), np.stack(
            [(i - 1) % N, (i + 1) % N], axis=1).ravel())), shape=(N, N))
        g.sort_indices()
        from masndo.loop.graph import SPARSE_FROM
        if N < SPARSE_FROM:                   # held dense, as networkx's
            g = g.toarray()
    elif graph == "grid":
        rows = int(np.floor(np.sqrt(N)))
        while N % rows:
            rows -= 1
        g = grid_graph(rows, N // rows)
    elif graph == "geometric":
        g = random_geometric_graph(N, seed=seed)
    else:
        raise GraphError(f"`graph` must be 'ring', 'grid' or 'geometric', "
                         f"not {graph!r}")
    k = max(1, N // 100) if pinned_agents is None else pinned_agents
    leader = [SumOfSinusoids([Sinusoid(1.0, 0.5)]),
              SumOfSinusoids([Sinusoid.cos(1.0, 0.5)])]
    ags = draw_agents(N, seed=seed, **agents)
    m = ags[0].resolved("A1").model.m
    leader = (leader * m)[:m]
    with gc_paused():
        return Network(g, ags, leader, pinning=pinned(N, k, seed,
                                                     spacing=spacing))
