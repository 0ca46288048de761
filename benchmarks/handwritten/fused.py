"""The fused fast path: the whole closed loop as one vectorised function.

`FusedLoop(network)` builds, from the same `Network` that
`Network.closed_loop` interconnects, one right-hand side that evaluates all
agents at once: agents grouped by model (each group's parameters stacked,
so agents may differ in parameters), every level vectorised over the
group's agents, and the graph coupling as sparse matrix products.  It
integrates with scipy's `solve_ivp` and returns a `SimulationResult` with
the interconnect's signal names (``A1_y[0]`` ...), so metrics, plots,
reports and saving work on either path.

Equations (the blocks', `masndo.blocks`), for agent i with neighbours j:

    z1 = sum_j a_ij (x1_i - x1_j) + h_i (x1_i - y_r)         consensus
    Dhat^q = eta^q + L^q x^q + p^q                            NDO output
    eta^q' = -L^q (eta^q + P^q + F^q + G^q x^{q+1} (or u))    NDO
    corrected: v_i = F^1 + G^1 x^2 + Dhat^1,  b_i = d_i + h_i
               alpha^1 = (G^1)^-1 (-F^1 - Dhat^1 + (sum_j a_ij v_j
                          + h_i dy_r - C^1 z1) / b_i),  c^1 = b_i G^1' z1
    paper:     w = z1 + h_i y_r,  alpha^1 = -(G^1)^-1 (C^1 w + F^1 + Dhat^1),
               c^1 = G^1' w
    abar^q' = (alpha^q - abar^q) / tau^q,  dabar^q = abar^q'  filters
    z^q = x^q - abar^{q-1},  v = (G^q)^-1 (-C^q z^q - c^{q-1} - F^q - Dhat^q
          + dabar^{q-1}): alpha^q (q < n, c^q = G^q' z^q) or u (q = n)
    x' = F + G x^{next} + DeltaF + d                           plant

Only native plants with `LinearGain` observers are fused; a network with
FMU or other swapped plants, nonlinear observer gains, or a model with
events (``model.has_events``: ``sign``/``Piecewise`` terms, which need the
event-aware drivers) is refused with a message pointing to the
interconnect path.

Two backends evaluate these equations.  ``"numba"`` (the default when
numba imports) is `masndo.fast.compiled`: kernels generated from the models'
SymPy definitions and scipy's RK45 compiled (`masndo bench` measures both
backends).  ``"numpy"`` is this module's vectorised code with scipy's
`solve_ivp`; it is the compiled path's second implementation in the
tests.  Both run the watchdog of `masndo.loop.simulate` (a blow-up or a
collapsing step size stops the run with a `SimulationError`).  The
compiled kernels run on numba's threads from
`masndo.fast.compiled.PARALLEL_FROM_AGENTS` agents on.
"""

import time as _time
import types
import warnings

import numpy as np
import scipy.sparse as sps
import sympy as sp
import control as ct
from scipy.integrate import solve_ivp

from masndo.blocks.ndo import LinearGain
from masndo.blocks.signals import closed_loop_label, vec
from masndo.errors import DimensionError, SettingsError, SimulationError
from masndo.progress import Progress

__all__ = ["HandwrittenLoop", "BACKENDS"]

BACKENDS = ("auto", "numba", "numpy")
STATUS_OK = "The solver successfully reached the end of the integration " \
    "interval."


# -- the model, vectorised over agents ------------------------------------------

class _VectorModel:
    """A model's ``F^q, G^q, DeltaF^q`` as numpy functions broadcasting
    over agents: ``xbar`` (q*m, N), parameters (k, N)."""

    def __init__(self, model):
        x, u, d, p = model.symbols
        self.n, self.m, self.s = model.n, model.m, model.s
        self.param_names = sorted(p)
        psyms = [p[k] for k in self.param_names]
        xflat = [xi for xq in x for xi in xq]
        sym = model.symbolic
        self._F, self._G, self._dF = [], [], []
        self.G_constant = []
        for q in range(self.n):
            xbar = xflat[:(q + 1) * self.m]
            self._F.append(_vector_fn(xbar, psyms, sym["F"][q]))
            self._G.append(_vector_fn(xbar, psyms, sym["G"][q]))
            self._dF.append(_vector_fn(xbar, psyms, sym["DeltaF"][q]))
            self.G_constant.append(not (sym["G"][q].free_symbols - set(psyms)))

    def params(self, agents):
        """The group's parameter values, shape (k, N)."""
        rows = []
        for a in agents:
            vals = a.model.parameter_values(a.params)
            rows.append([vals[k] for k in self.param_names])
        return np.array(rows, dtype=float).T.reshape(len(self.param_names),
                                                     len(agents))

    def F(self, q, xbar, P):
        return self._F[q - 1](xbar, P)[:, 0]             # (m, N)

    def G(self, q, xbar, P):
        return self._G[q - 1](xbar, P)                    # (m, m|s, N)

    def DeltaF(self, q, xbar, P):
        return self._dF[q - 1](xbar, P)[:, 0]


def _vector_fn(xbar, psyms, expr):
    """``f(xbar (k, N), P (np, N)) -> (rows, cols, N)`` of a sympy Matrix,
    constants broadcast."""
    rows, cols = expr.shape
    fn = sp.lambdify([list(xbar), list(psyms)], list(expr), modules="numpy",
                     cse=True)

    def wrapped(X, P):
        N = X.shape[1] if X.ndim == 2 else P.shape[1]
        vals = fn(X, P)
        out = np.empty((rows * cols, N))
        for k, v in enumerate(vals):
            out[k] = v
        return out.reshape(rows, cols, N)

    return wrapped


# -- one group of agents of the same model --------------------------------------

class _Group:
    def __init__(self, model, index, agents, use_ndo):
        self.model = model
        self.vm = _VectorModel(model)
        self.index = np.asarray(index)            # agent indices in network
        self.N = len(index)
        n, m, s = model.n, model.m, model.s
        self.n, self.m, self.s = n, m, s
        self.P = self.vm.params(agents)
        # a G^q that depends on the parameters only is inverted once here
        self.Ginv, self.Gc = [], []
        for q in range(1, n + 1):
            if not self.vm.G_constant[q - 1]:
                self.Ginv.append(None)
                self.Gc.append(None)
                continue
            Gc = self.vm.G(q, np.zeros((q * m, self.N)), self.P)
            self.Gc.append(Gc)                                # (m, k, N)
            G = np.moveaxis(Gc, -1, 0)                        # (N, m, k)
            if G.shape[1] == G.shape[2]:
                inv = np.linalg.inv(G)                        # (N, k, m)
            else:
                Gt = np.swapaxes(G, 1, 2)
                inv = Gt @ np.linalg.inv(G @ Gt)
            self.Ginv.append(np.moveaxis(inv, 0, -1))         # (k, m, N)
        self.C = [np.stack([a.C[q] for a in agents], axis=-1)
                  for q in range(n)]                          # (m, m, N)
        self.tau = [np.stack([a.tau[q] for a in agents]).T
                    for q in range(n - 1)]                    # (m, N)
        self.use_ndo = use_ndo
        if use_ndo:
            self.L = [np.stack([a.ndo[q].L_matrix for a in agents],
                               axis=-1) for q in range(n)]    # (m, m, N)
            self.p = [np.stack([a.ndo[q].p for a in agents]).T
                      for q in range(n)]                      # (m, N)
        # the disturbances: sums of sinusoids, padded to one term count
        terms = [[sig for lv in a.disturbance for sig in lv] for a in agents]
        K = max([len(sig.terms) for ts in terms for sig in ts] + [1])
        nm = n * m
        self.d_amp = np.zeros((nm, K, self.N))
        self.d_freq = np.zeros((nm, K, self.N))
        self.d_phase = np.zeros((nm, K, self.N))
        self.d_offset = np.zeros((nm, self.N))
        for i, ts in enumerate(terms):
            for r, sig in enumerate(ts):
                for k, t in enumerate(sig.terms):
                    self.d_amp[r, k, i] = t.amplitude
                    self.d_freq[r, k, i] = t.frequency
                    self.d_phase[r, k, i] = t.phase
                self.d_offset[r, i] = sig.offset
        # state layout within the group: plant, eta, abar (each (rows, N))
        self.n_plant = nm
        self.n_eta = nm if use_ndo else 0
        self.n_abar = (n - 1) * m
        self.nstates = (self.n_plant + self.n_eta + self.n_abar) * self.N

    def G(self, q, xbar):
        """``G^q`` of every agent, (m, k, N); computed once if constant."""
        Gc = self.Gc[q - 1]
        return Gc if Gc is not None else self.vm.G(q, xbar, self.P)

    def solve(self, q, G, rhs):
        """``(G^q)^-1 rhs`` (``(G^n)^+ rhs`` for s > m): the inverse
        computed once for a constant G^q."""
        inv = self.Ginv[q - 1]
        if inv is not None:
            return _matvec(inv, rhs)
        return _solve(G, rhs)

    def disturbance(self, t):
        return (self.d_amp * np.sin(self.d_freq * t + self.d_phase)).sum(
            axis=1) + self.d_offset

    def split(self, X):
        """The group's state block as (plant, eta, abar), each (rows, N)."""
        N = self.N
        a, b = self.n_plant * N, (self.n_plant + self.n_eta) * N
        plant = X[:a].reshape(self.n_plant, N)
        eta = X[a:b].reshape(self.n_eta, N)
        abar = X[b:].reshape(self.n_abar, N)
        return plant, eta, abar


def _solve(G, rhs):
    """``G^-1 rhs`` (square) or ``G^+ rhs`` (q = n with s > m), batched:
    G (m, k, N), rhs (m, N) -> (k, N)."""
    Gt = np.moveaxis(G, -1, 0)                          # (N, m, k)
    r = rhs.T[:, :, None]                               # (N, m, 1)
    if Gt.shape[1] == Gt.shape[2]:
        return np.linalg.solve(Gt, r)[:, :, 0].T
    GGt = Gt @ np.swapaxes(Gt, 1, 2)
    y = np.linalg.solve(GGt, r)
    return (np.swapaxes(Gt, 1, 2) @ y)[:, :, 0].T


def _matvec(M, v):
    """Batched ``M @ v``: M (a, b, N), v (b, N) -> (a, N)."""
    return (M * v[None, :, :]).sum(axis=1)


def _tmatvec(G, v):
    """Batched ``G^T @ v``: G (m, k, N), v (m, N) -> (k, N)."""
    return (G * v[:, None, :]).sum(axis=0)


def _failed(what, t, message):
    return SimulationError(f"the solver failed at t = {t:.6g} s for {what}: "
                           f"{message}", time=t)


def agent_outputs(n, m, s):
    """One agent's outputs in the interconnect's order: ``[(base, size)]``
    (``y``, ``x1``..``xn``, ``u``, ``Dhat1``.., ``D1``.., ``z1``, ``e``,
    ``alpha1``..``alpha{n-1}``, ``z2``..``zn``).  `FusedLoop.output_labels`,
    its output positions and the batch metrics all follow it; the compiled
    kernel writes in this order (tested against the interconnect)."""
    return ([("y", m)] + [(f"x{q}", m) for q in range(1, n + 1)] +
            [("u", s)] + [(f"Dhat{q}", m) for q in range(1, n + 1)] +
            [(f"D{q}", m) for q in range(1, n + 1)] + [("z1", m), ("e", m)] +
            [(f"alpha{q}", m) for q in range(1, n)] +
            [(f"z{q}", m) for q in range(2, n + 1)])


# -- the fused loop ------------------------------------------------------------

class HandwrittenLoop:
    """The closed loop of `network` as one vectorised right-hand side.

    Attributes
    ----------
    network : Network
    nstates : int
    state_labels : list of str
        The fused layout's state names (``A1_plant_x1[0]`` ...), those of
        the interconnect in another order.

    backend : str
        ``"numba"`` or ``"numpy"`` (module docstring); ``"auto"`` (the
        default) is numba when it imports.  The compiled code is built on
        first use (`compiled`).

    ``output_labels()`` gives the interconnect's output names in its order
    (``A1_y[0]`` ...).
    """

    def __init__(self, network, backend="auto"):
        from masndo.loop.sampled import is_sampled_plant
        from masndo.fast import compiled as _compiled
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
        self._compiled = None
        problems = []
        for nm, ag in zip(network.names, network.agents):
            if ag.plant is not None or is_sampled_plant(ag.plant):
                problems.append(f"agent {nm} has a swapped plant")
            if network.use_ndo and not all(isinstance(g, LinearGain)
                                           for g in ag.ndo):
                problems.append(f"agent {nm} has a nonlinear NDO gain")
        events = {}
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
        top = network.topology
        self.N, self.m = top.N, network.m
        self.protocol, self.use_ndo = network.protocol, network.use_ndo
        A = top.A if sps.issparse(top.A) else sps.csr_matrix(top.A)
        self.A = sps.csr_matrix(A, dtype=float)
        self.deg = np.asarray(self.A.sum(axis=1)).ravel()
        self.h = np.asarray(top.h, dtype=float)
        self.b = self.deg + self.h
        groups = {}
        keys = {}
        for i, ag in enumerate(network.agents):
            key = keys.get(id(ag.model))
            if key is None:      # one group per distinct definition
                key = keys[id(ag.model)] = (
                    type(ag.model), ag.model.name,
                    sp.srepr(ag.model.symbolic["rhs"]))
            groups.setdefault(key, []).append(i)
        self.groups = []
        offset = 0
        self._offsets = []
        for name, idx in groups.items():
            g = _Group(network.agents[idx[0]].model, idx,
                       [network.agents[i] for i in idx], self.use_ndo)
            self.groups.append(g)
            self._offsets.append(offset)
            offset += g.nstates
        self.nstates = offset
        self.leader = network.leader
        self._leader_arrays()

    # -- signals -----------------------------------------------------------

    def _leader_arrays(self):
        m = self.m
        K = max([len(c.terms) for c in self.leader] + [1])
        self._lr = np.zeros((3, m, K))                  # amplitude * w^k
        self._lw = np.zeros((m, K))
        self._lp = np.zeros((3, m, K))
        self._lo = np.array([c.offset for c in self.leader])
        for l, c in enumerate(self.leader):
            for k, t in enumerate(c.terms):
                for j in range(3):
                    self._lr[j, l, k] = t.amplitude * t.frequency ** j
                    self._lp[j, l, k] = t.phase + j * np.pi / 2
                self._lw[l, k] = t.frequency

    def leader_signals(self, t):
        """``(yr, dyr, ddyr)``, each (m,)."""
        out = np.sum(self._lr * np.sin(self._lw * t + self._lp), axis=-1)
        out[0] += self._lo
        return out

    def signals(self, t, X):
        """Every signal of the loop at ``(t, X)``: a dict of arrays
        (components, N) in agent order (plus ``xdot``, the derivative)."""
        m, N = self.m, self.N
        yr, dyr, _ = self.leader_signals(t)
        parts = [g.split(X[o:o + g.nstates])
                 for g, o in zip(self.groups, self._offsets)]
        x1 = np.empty((m, N))
        for g, (plant, _, _) in zip(self.groups, parts):
            x1[:, g.index] = plant[:m]
        z1 = (x1 * self.deg - (self.A @ x1.T).T) + self.h * (x1 - yr[:, None])
        Dhat1 = np.empty((m, N))
        v = np.empty((m, N))
        work = []
        for g, (plant, eta, abar) in zip(self.groups, parts):
            n = g.n
            xs = [plant[q * m:(q + 1) * m] for q in range(n)]
            if self.use_ndo:
                Dhat = [eta[q * m:(q + 1) * m] + _matvec(g.L[q], xs[q]) +
                        g.p[q] for q in range(n)]
            else:
                Dhat = [np.zeros((m, g.N)) for _ in range(n)]
            F1 = g.vm.F(1, plant[:m], g.P)
            G1 = g.G(1, plant[:m])
            Dhat1[:, g.index] = Dhat[0]
            if self.protocol == "corrected":
                v[:, g.index] = F1 + _matvec(G1, xs[1]) + Dhat[0]
            work.append((g, plant, eta, abar, xs, Dhat, F1, G1))
        feed = (self.A @ v.T).T + self.h * dyr[:, None] \
            if self.protocol == "corrected" else None
        out = {"yr": yr, "x1": x1, "z1": z1, "e": x1 - yr[:, None]}
        xdot = np.empty(self.nstates)
        per = {k: [] for k in ("u", "alpha", "z", "Dhat", "D", "x")}
        for (g, plant, eta, abar, xs, Dhat, F1, G1), o in zip(work,
                                                             self._offsets):
            n, idx = g.n, g.index
            zi = z1[:, idx]
            Cz = _matvec(g.C[0], zi)
            if self.protocol == "corrected":
                b = self.b[idx]
                alpha1 = g.solve(1, G1, -F1 - Dhat[0] +
                                 (feed[:, idx] - Cz) / b)
                c = b * _tmatvec(G1, zi)
            else:
                w = zi + self.h[idx] * yr[:, None]
                alpha1 = -g.solve(1, G1, _matvec(g.C[0], w) + F1 + Dhat[0])
                c = _tmatvec(G1, w)
            alphas = [alpha1]
            zs = []
            abars = [abar[q * m:(q + 1) * m] for q in range(n - 1)]
            dabars = []
            u = None
            Fs, Gs = [F1], [G1]                 # F^q, G^q, used twice
            for q in range(2, n + 1):
                dab = (alphas[q - 2] - abars[q - 2]) / g.tau[q - 2]
                dabars.append(dab)
                xbar = plant[:q * m]
                zq = xs[q - 1] - abars[q - 2]
                zs.append(zq)
                Fq = g.vm.F(q, xbar, g.P)
                Gq = g.G(q, xbar)
                Fs.append(Fq)
                Gs.append(Gq)
                rhs = -_matvec(g.C[q - 1], zq) - c - Fq - Dhat[q - 1] + dab
                vq = g.solve(q, Gq, rhs)
                if q < n:
                    alphas.append(vq)
                    c = _tmatvec(Gq, zq)
                else:
                    u = vq
            d = g.disturbance(t)
            nxt = xs[1:] + [u]
            dx, D, deta = [], [], []
            for q in range(1, n + 1):
                xbar = plant[:q * m]
                Fq, Gq = Fs[q - 1], Gs[q - 1]
                dF = g.vm.DeltaF(q, xbar, g.P)
                dq = d[(q - 1) * m:q * m]
                Gn = _matvec(Gq, nxt[q - 1])
                dx.append(Fq + Gn + dF + dq)
                D.append(dF + dq)
                if self.use_ndo:
                    P = _matvec(g.L[q - 1], xs[q - 1]) + g.p[q - 1]
                    deta.append(-_matvec(g.L[q - 1],
                                         eta[(q - 1) * m:q * m] + P + Fq + Gn))
            blocks = [np.concatenate(dx)]
            if self.use_ndo:
                blocks.append(np.concatenate(deta))
            if n > 1:
                blocks.append(np.concatenate(dabars))
            xdot[o:o + g.nstates] = np.concatenate(
                [b_.reshape(-1) for b_ in blocks])
            per["u"].append((idx, u))
            per["alpha"].append((idx, alphas[:n - 1]))
            per["z"].append((idx, zs))
            per["Dhat"].append((idx, Dhat))
            per["D"].append((idx, D))
            per["x"].append((idx, xs))
        out["xdot"] = xdot
        out["per"] = per
        return out

    @property
    def compiled(self):
        """The `masndo.fast.compiled.CompiledLoop` of this loop (numba
        backend), built on first use; None on the numpy backend."""
        if self.backend != "numba":
            return None
        if self._compiled is None:
            from handwritten.compiled import CompiledLoop
            self._compiled = CompiledLoop(self)
        return self._compiled

    def rhs(self, t, X):
        """``dX/dt`` at ``(t, X)`` (on the backend)."""
        if self.backend == "numba":
            return self.compiled.rhs(t, X)
        return self.signals(t, X)["xdot"]

    # -- states and outputs in the interconnect's names ---------------------

    @property
    def state_labels(self):
        labels = [None] * self.nstates
        for g, o in zip(self.groups, self._offsets):
            names = [self.network.names[i] for i in g.index]
            n, m, N = g.n, g.m, g.N
            rows = ([f"plant_x{q}[{l}]" for q in range(1, n + 1)
                     for l in range(m)] +
                    ([f"ndo{q}_eta{q}[{l}]" for q in range(1, n + 1)
                      for l in range(m)] if self.use_ndo else []) +
                    [f"filter{q}_abar{q}[{l}]" for q in range(1, n)
                     for l in range(m)])
            for r, row in enumerate(rows):
                for j in range(N):
                    labels[o + r * N + j] = f"{names[j]}_{row}"
        return labels

    def initial_state(self):
        """The interconnect's consistent initial state, in this layout:
        plants at x0, ``eta(0) = Dhat0 - P(x0)``, filters at
        ``abar^q(0) = alpha^q(0)`` level by level."""
        X = np.zeros(self.nstates)
        for g, o in zip(self.groups, self._offsets):
            N, m, n = g.N, g.m, g.n
            ags = [self.network.agents[i] for i in g.index]
            plant = np.stack([a.x0 for a in ags]).T            # (nm, N)
            X[o:o + g.n_plant * N] = plant.reshape(-1)
            if self.use_ndo:
                eta = np.zeros((n * m, N))
                for j, a in enumerate(ags):
                    for q in range(n):
                        D0 = np.zeros(m) if a.Dhat0 is None else a.Dhat0[q]
                        eta[q * m:(q + 1) * m, j] = D0 - a.ndo[q].P(
                            a.x0[:(q + 1) * m])
                a0 = o + g.n_plant * N
                X[a0:a0 + g.n_eta * N] = eta.reshape(-1)
        nmax = max(g.n for g in self.groups)
        for q in range(1, nmax):
            sig = self.signals(0.0, X)["per"]["alpha"]
            for g, o, (idx, alphas) in zip(self.groups, self._offsets, sig):
                if q >= g.n:
                    continue
                N, m = g.N, g.m
                a0 = o + (g.n_plant + g.n_eta) * N + (q - 1) * m * N
                X[a0:a0 + m * N] = alphas[q - 1].reshape(-1)
        return X

    def output_labels(self):
        """The interconnect's output labels (`ClosedLoop` order)."""
        net = self.network
        labels = []
        for i, name in enumerate(net.names):
            model = net.agents[i].model
            base = [v for b, k in agent_outputs(model.n, model.m, model.s)
                    for v in vec(b, k)]
            labels += [closed_loop_label(name, v) for v in base]
        return labels + vec("yr", net.m)

    def _output_positions(self):
        """For each group, the output index of each (row, agent): rows in
        the per-agent order of `output_labels`."""
        if getattr(self, "_positions", None) is not None:
            return self._positions
        net = self.network

        def size(n, m, s):
            return sum(k for _, k in agent_outputs(n, m, s))
        start, k = {}, 0
        for i, ag in enumerate(net.agents):
            start[i] = k
            k += size(ag.model.n, ag.model.m, ag.model.s)
        self._positions = [np.array([[start[i] + r for i in g.index]
                                     for r in range(size(g.n, g.m, g.s))])
                           for g in self.groups]
        self._yr_position = k
        return self._positions

    def outputs(self, t, X):
        """The interconnect's outputs at ``(t, X)``, in `output_labels`
        order (on the backend)."""
        if self.backend == "numba":
            return self.compiled.outputs(t, X)
        sig = self.signals(t, X)
        pos = self._output_positions()
        Y = np.empty(self._yr_position + self.m)
        per = sig["per"]
        for gi, g in enumerate(self.groups):
            idx = g.index
            rows = [sig["x1"][:, idx], *per["x"][gi][1], per["u"][gi][1],
                    *per["Dhat"][gi][1], *per["D"][gi][1], sig["z1"][:, idx],
                    sig["e"][:, idx], *per["alpha"][gi][1], *per["z"][gi][1]]
            Y[pos[gi]] = np.concatenate(rows)
        Y[self._yr_position:] = sig["yr"]
        return Y

    # -- simulation --------------------------------------------------------

    def integrate(self, horizon=20.0, dt=0.01, method="RK45", rtol=1e-6,
                  atol=1e-8, X0=None, max_state=1e6, max_steps=None,
                  progress=False, what="the closed loop"):
        """Integrate at the output times ``0, dt, ..., horizon``; returns
        ``(solution, rhs evaluations, seconds)``, the solution with
        ``t`` and ``y`` as `solve_ivp`'s.  RK45 on the numba backend is the
        compiled integrator (`masndo.fast.compiled.dopri`); every other case is
        scipy's `solve_ivp` (with the compiled right-hand side on numba).
        The settings are `masndo.loop.simulate.check_settings`'s; a state
        beyond `max_state`, a step size that collapses (the watchdog of
        `masndo.loop.simulate`) or a solver failure raises
        `SimulationError` with the time (`what` names the system).  The
        compiled integrator draws its progress bar when it ends."""
        from masndo.loop.simulate import check_settings, output_times
        s = check_settings(horizon=horizon, dt=dt, method=method, rtol=rtol,
                           atol=atol, max_state=max_state,
                           max_steps=max_steps, progress=progress)
        horizon, rtol, atol = s["horizon"], s["rtol"], s["atol"]
        max_state = s["max_state"]
        timepts = output_times(horizon, s["dt"])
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
                          f"{100 * np.finfo(float).eps:g}", stacklevel=2)
            rtol = 100 * np.finfo(float).eps
        if self.backend == "numba" and method == "RK45":
            return self._integrate_compiled(timepts, horizon, rtol, atol, X0,
                                            max_state, s, what)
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
        t0 = _time.perf_counter()
        try:
            sol = solve_ivp(f, (0.0, horizon), X0, method=method,
                            t_eval=timepts, rtol=rtol, atol=atol,
                            events=[blown, watch.event])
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
                            max_state, s, what):
        from masndo.loop import simulate as _sim
        comp = self.compiled
        window, min_span, ulps = _sim.watchdog_limits(horizon,
                                                      s["max_steps"])
        with Progress(total=horizon, desc="simulating", unit="s",
                      enabled=s["progress"]) as bar:
            t0 = _time.perf_counter()
            status, t_stop, Y, nfev, nsteps, value = comp.integrate(
                X0, timepts, horizon, rtol, atol, max_state, window,
                min_span, ulps)
            elapsed = _time.perf_counter() - t0
            bar.update_to(t_stop)
        if status == 1:
            raise _blown(what, t_stop, max_state)
        if status == 2:
            raise _sim.pace_error(what, t_stop, value, min_span / window,
                                  s["max_steps"])
        if status == 3:
            raise _sim.collapse_error(what, t_stop, value)
        if status != 0:
            from masndo.fast.compiled.dopri import STATUS
            raise _failed(what, t_stop, STATUS.get(status, status))
        sol = types.SimpleNamespace(t=timepts, y=Y, nfev=nfev, status=0,
                                    success=True, message=STATUS_OK,
                                    steps=nsteps)
        return sol, nfev, elapsed

    def simulate(self, horizon=20.0, dt=0.01, method="RK45", rtol=1e-6,
                 atol=1e-8, t_after=3.0, X0=None, U=None, max_state=1e6,
                 max_steps=None, progress=False):
        """Integrate (`integrate`) and return a
        `masndo.loop.simulate.SimulationResult` named as the interconnect's.

        The keywords are `masndo.loop.simulate.simulate`'s, `X0` in the
        fused layout (`state_labels`); the fused loop has no inputs, so a
        non-zero `U` is refused (the disturbances are the agents')."""
        from masndo.loop.simulate import (SimulationResult, check_settings,
                                          refuse_settings)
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
        if self.backend == "numba":
            Y = self.compiled.outputs_at(sol.t, sol.y)
        else:
            Y = np.column_stack([self.outputs(t, sol.y[:, k])
                                 for k, t in enumerate(sol.t)])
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
        return SimulationResult(
            resp, self, t_after=t_after,
            settings=dict(horizon=horizon, dt=dt, method=method, rtol=rtol,
                          atol=atol, engine="fused", backend=self.backend,
                          elapsed_s=elapsed,
                          rhs_evaluations=calls, steps=sol.steps))


def _blown(what, t, max_state):
    from masndo.loop.simulate import blown_error
    return blown_error(what, t, max_state)
