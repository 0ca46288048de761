"""Networks built in Python for the tests (imported as ``helpers``)."""

import numpy as np

import masndo
from masndo.blocks import Sinusoid, SumOfSinusoids


def ring_network(model, N=3, protocol="corrected", seed=0, C=10.0,
                 tau=0.01, disturbance=False, use_ndo=True):
    """A ring of N agents of `model`, agent 1 pinned, following
    ``0.5 sin(0.5 t + 0.3 l)``; initial states drawn with `seed`; with
    `disturbance`, a sinusoid ``0.1 sin((0.3 + 0.1 q) t + 0.2 l)`` at every
    level q and component l; `use_ndo` as `masndo.Network` takes it."""
    from masndo.models import get_model
    mdl = get_model(model)
    n, m = mdl.n, mdl.m
    A = np.zeros((N, N))
    for i in range(N):
        A[i, (i + 1) % N] = A[(i + 1) % N, i] = 1.0
    leader = [SumOfSinusoids([Sinusoid(0.5, 0.5, 0.3 * l)])
              for l in range(m)]
    rng = np.random.default_rng(seed)
    dist = [[SumOfSinusoids([Sinusoid(0.1, 0.3 + 0.1 * q, 0.2 * l)])
             for l in range(m)] for q in range(n)] if disturbance else None
    agents = [masndo.Agent(model, x0=list(rng.normal(scale=0.2,
                                                     size=n * m)),
                           C=[C] * n, tau=tau, disturbance=dist)
              for _ in range(N)]
    return masndo.Network(A, agents, leader, pinning=[1] + [0] * (N - 1),
                          protocol=protocol, use_ndo=use_ndo)


def undirected_edges(*pairs, N=4):
    """The (N, N) adjacency with weight 1 on each undirected pair."""
    A = np.zeros((N, N))
    for i, j in pairs:
        A[i, j] = A[j, i] = 1.0
    return A


#: a schedule's three graphs of 4 agents, each leaving a pair unreached
#: (A3-A4, A1-A4, A2-A4), and each graph's pinning
SWITCH_GRAPHS = [undirected_edges((0, 1), (2, 3)),
                 undirected_edges((1, 2), (0, 3)),
                 undirected_edges((0, 2), (1, 3))]
SWITCH_PINNING = [[0, 1, 0, 0], [0, 1, 0, 0], [1, 0, 0, 0]]


def reached_oracle(A, h):
    """The indices of the agents reached from the leader (``a_ij > 0``: i
    receives from j; h the pinning weights), by iterating the rule to its
    fixed point: independent of masndo's graph search."""
    N = len(h)
    seen = {i for i in range(N) if h[i] > 0}
    while True:
        more = {i for i in range(N) if i not in seen
                and any(A[i, j] > 0 for j in seen)}
        if not more:
            return seen
        seen |= more


def rhs_and_output(system, t, x, u):
    """``(dx, y)`` of the interconnect `system` at ``(t, x, u)``, its
    event plants' modes set by the mode rule at x first (restored after):
    how tests/data/make_protocol_baseline.py evaluated the saved points and
    tests/test_protocol_baseline.py evaluates them again."""
    from masndo.events import event_sources
    sources = event_sources(system)
    saved = [blk.modes.copy() for _, blk in sources]
    for k, blk in sources:
        off = system.state_offset[k]
        blk.begin_events(float(t), x[off:off + blk.nstates])
    try:
        dx = np.asarray(system.dynamics(t, x, u), dtype=float).reshape(-1)
        y = np.asarray(system.output(t, x, u), dtype=float).reshape(-1)
    finally:
        for (_, blk), modes in zip(sources, saved):
            blk.end_events()
            blk.modes = modes
    return dx, y


def unzip_folders(d):
    """The FMU unzip folders (masndo's prefix) in directory `d`, sorted."""
    from masndo.fmu.archive import UNZIP_PREFIX
    return sorted(p.name for p in d.iterdir()
                  if p.name.startswith(UNZIP_PREFIX))


# -- exported FMUs driven through fmpy -----------------------------------------

def fmu_states(md):
    """The state names of an fmpy model description, in order: the local
    continuous variables that are not derivatives (a network FMU's
    leader constants are local too, of variability constant)."""
    return [v.name for v in md.modelVariables if v.causality == "local"
            and v.variability == "continuous"
            and not v.name.startswith("der(")]


def relative_error(a, b):
    """``max |a - b| / (1 + |b|)``."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return float(np.max(np.abs(a - b) / (1.0 + np.abs(b))))


class ModelExchange:
    """A Model Exchange instance (fmpy) of a masndo FMU, initialised (with
    `start`, ``{name: value}``, set in initialization mode) and in
    continuous-time mode; ``md``, ``vr`` and ``var`` (by name),
    ``states`` (`fmu_states`), ``inputs`` and ``outputs`` (names, in
    order).  A context manager (terminates and frees the instance)."""

    def __init__(self, path, name="test", start=None):
        import fmpy
        from fmpy import read_model_description
        from fmpy.fmi2 import FMU2Model
        self.md = md = read_model_description(path)
        self.fmu = FMU2Model(guid=md.guid, unzipDirectory=fmpy.extract(path),
                             modelIdentifier=md.modelExchange.modelIdentifier,
                             instanceName=name)
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        self.var = {v.name: v for v in md.modelVariables}
        self.states = fmu_states(md)
        self.inputs = [v.name for v in md.modelVariables
                       if v.causality == "input"]
        self.outputs = [v.name for v in md.modelVariables
                        if v.causality == "output"]
        f = self.fmu
        f.instantiate()
        f.setupExperiment(startTime=0.0)
        f.enterInitializationMode()
        if start:
            f.setReal([self.vr[k] for k in start], list(start.values()))
        f.exitInitializationMode()
        f.enterContinuousTimeMode()

    def eval(self, t, x, inputs):
        """``(dx, {output: value})`` at time t, states `x` (in ``states``
        order) and `inputs` (``{name: value}``)."""
        import ctypes
        nx = len(self.states)
        self.fmu.setTime(t)
        self.fmu.setContinuousStates((ctypes.c_double * nx)(*x), nx)
        self.fmu.setReal([self.vr[k] for k in inputs], list(inputs.values()))
        buf = (ctypes.c_double * nx)()
        self.fmu.getDerivatives(buf, nx)
        y = self.fmu.getReal([self.vr[k] for k in self.outputs])
        return np.array(buf), dict(zip(self.outputs, y))

    def close(self):
        self.fmu.terminate()
        self.fmu.freeInstance()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def random_points(loop, rng, n, scale=0.5, u_scale=0.3, horizon=10.0):
    """`n` points ``(t, x, u)`` of a `ClosedLoop`: t ~ U(0, horizon), x
    its initial state plus N(0, scale) per entry, u ~ N(0, u_scale) (0 for
    ``u_scale=0``), drawn from `rng`."""
    X0 = loop.initial_state()
    nu = loop.system.ninputs
    for _ in range(n):
        t = rng.uniform(0.0, horizon)
        x = X0 + rng.normal(scale=scale, size=X0.size)
        u = rng.normal(scale=u_scale, size=nu) if u_scale else np.zeros(nu)
        yield t, x, u


def network_fmu_errors(me, system, t, x, u):
    """``(dx error, y error)`` (`relative_error`) of a network FMU's
    `ModelExchange` instance `me` against the interconnect `system` at
    ``(t, x, u)`` (x and u in the interconnect's order)."""
    perm = [system.state_labels.index(s) for s in me.states]
    dx, y = me.eval(t, np.asarray(x)[perm], dict(zip(system.input_labels,
                                                      u)))
    yv = [y[n] for n in system.output_labels]
    return (relative_error(dx, system.dynamics(t, x, u)[perm]),
            relative_error(yv, system.output(t, x, u)))


def controller_fmu_point(me, sub, agent, t, x, u, other=None):
    """A controller FMU's `ModelExchange` instance `me` and its agent's
    blocks `sub` (`ClosedLoop.agent_subsystem(agent)`) at ``(t, x, u)``
    (in `sub`'s order): the FMU's inputs are the plant's states
    (``x1[0]`` from ``<agent>_plant_x1[0]``), `sub`'s inputs of the same
    name or the leader's (``v0[0]`` from ``leader__v0[0]``), else
    ``other(name)`` (an input the blocks drop).  Returns ``(dx error,
    {output: (FMU value, blocks' value)})``: the blocks' value of output
    ``u[0]`` is ``<agent>_u[0]``, else the one ``<agent>_<block>_u[0]``."""
    xs = dict(zip(sub.state_labels, x))
    us = dict(zip(sub.input_labels, u))
    inputs = {}
    for name in me.inputs:
        plant = f"{agent}_plant_{name}"
        if name.startswith("x") and plant in xs:
            inputs[name] = xs[plant]
        elif name in us:
            inputs[name] = us[name]
        elif f"leader__{name}" in us:
            inputs[name] = us[f"leader__{name}"]
        else:
            assert other is not None, f"no value for the input {name}"
            inputs[name] = other(name)
    dx, y = me.eval(t, [xs[s] for s in me.states], inputs)
    dx_ref = sub.dynamics(t, x, u)[[sub.state_labels.index(s)
                                    for s in me.states]]
    y_ref = dict(zip(sub.output_labels, sub.output(t, x, u)))
    pairs = {}
    for name, val in y.items():
        src = [f"{agent}_{name}"] if f"{agent}_{name}" in y_ref else [
            k for k in y_ref if k.startswith(f"{agent}_")
            and k.split("_", 2)[2] == name]
        assert len(src) == 1, (name, src)
        pairs[name] = (val, y_ref[src[0]])
    return relative_error(dx, dx_ref), pairs


def spy_numba_threads(monkeypatch):
    """Record the thread counts `masndo.fast.threads.numba_threads` is
    called with (it still sets them); returns the list it appends to."""
    from masndo.fast import threads
    used = []
    real = threads.numba_threads

    def spy(n):
        used.append(n)
        return real(n)
    monkeypatch.setattr(threads, "numba_threads", spy)
    return used
