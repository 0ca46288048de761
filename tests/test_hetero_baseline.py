"""A heterogeneous network against the numbers of the code before issue 15.

``tests/data/protocol_hetero.npz`` was written by
``tests/data/make_hetero_baseline.py`` from commit f3541ca (the
hand-written controllers, extracted with ``git archive``; ``meta/commit``
in the file): a 5-agent network of four models (paper, overactuated, arm,
flexible_joint, paper), non-unit edge weights 0.5 .. 2.3, fractional
pinning on two agents, full symmetric positive definite C, non-symmetric
L, non-zero p and Dhat0 and per-agent model parameters, with both
protocols and NDO on and off.  It is what the 3-agent rings of
``protocol_baseline.npz`` (unit weights, identical agents, diagonal L)
cannot catch: a weight, pinning, transpose or per-agent-gain mix-up in the
generated code.  The network is built by the script's own `build`, so the
two sides cannot drift apart.

Entries are matched by label; tolerances are those of
tests/test_protocol_baseline.py.  For RUN_TOL on this loop: the saved runs
(rtol 1e-10 / atol 1e-12) differ from runs at rtol 1e-12 / atol 1e-14 by
at most 4.8e-10 * (1 + max |signal|) (the solver's global error, measured
with the fused numba path on all four configurations), 20x under RUN_TOL;
a 2 % change of one edge weight moves the right-hand sides at the saved
points by 3 % to 7 %.
"""

import importlib.util
import os

import numpy as np
import pytest

import masndo
from masndo.fast import compiled as _compiled
from masndo.fast.fused import FusedLoop

from test_fused_baseline import _restore, _with_inputs
from test_protocol_baseline import RHS_TOL, RUN, RUN_TOL, order

HERE = os.path.dirname(__file__)
DATA = os.path.join(HERE, "data", "protocol_hetero.npz")
CONFIGS = [(p, d) for p in ("corrected", "paper") for d in (True, False)]
IDS = [f"{p}-{'ndo' if d else 'no_ndo'}" for p, d in CONFIGS]
#: Every configuration on the numpy backend; the numba backend (which
#: prints the same program, and compiles a module of four model groups per
#: configuration, about 20 s each with an empty cache) on two that between
#: them cover both protocols, with and without NDO.
NUMBA_CONFIGS = [("corrected", True), ("paper", False)] \
    if _compiled.available() else []
FUSED = [(p, d, "numpy") for p, d in CONFIGS] + \
    [(p, d, "numba") for p, d in NUMBA_CONFIGS]
FUSED_IDS = [f"{p}-{'ndo' if d else 'no_ndo'}-{b}" for p, d, b in FUSED]
#: The numpy backend's 0.5 s runs take seconds; numba's well under one.
FUSED_RUNS = [pytest.param(p, d, b, marks=pytest.mark.slow) if b == "numpy"
              else (p, d, b) for p, d, b in FUSED]


def _script():
    spec = importlib.util.spec_from_file_location(
        "make_hetero_baseline",
        os.path.join(HERE, "data", "make_hetero_baseline.py"))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


SCRIPT = _script()


def key(protocol, ndo):
    return SCRIPT.config_key(protocol, ndo)


@pytest.fixture(scope="module")
def hetero():
    with np.load(DATA) as f:
        return {k: f[k] for k in f.files}


def entries(data, protocol, ndo):
    pre = key(protocol, ndo) + "/"
    return {k[len(pre):]: v for k, v in data.items() if k.startswith(pre)}


@pytest.fixture(scope="module")
def networks():
    return {c: SCRIPT.build(*c) for c in CONFIGS}


def close(what, a, ref, labels, tol=RHS_TOL):
    bad = np.abs(a - ref) > tol * (1 + np.abs(ref))
    assert not bad.any(), (
        f"{what}: {[str(v) for v in labels[bad][:5]]} differ by up to "
        f"{np.max(np.abs(a - ref)[bad]):.3g}")


def test_the_file_is_the_old_code_s_and_covers_the_configurations(hetero):
    assert str(hetero["meta/commit"]) == "f3541ca"
    stored = {k.rsplit("/", 1)[0] for k in hetero if not k.startswith("meta/")}
    assert stored == {key(*c) for c in CONFIGS}
    assert os.path.getsize(DATA) < 300_000


def test_the_network_is_heterogeneous(networks):
    """What the file is for: the features the rings do not have."""
    net = networks[("corrected", True)]
    top = net.topology
    assert {a.model.name for a in net.agents} == {
        "paper", "overactuated", "arm", "flexible_joint"}
    w = top.A.toarray() if hasattr(top.A, "toarray") else np.asarray(top.A)
    assert set(np.round(w[w > 0], 6)) == {0.5, 1.7, 2.3, 0.9, 1.4, 0.6}
    assert sorted(np.asarray(top.h, dtype=float).tolist()) == [
        0, 0, 0, 0.8, 1.3]
    for ag in net.agents:
        C1, L1 = np.asarray(ag.C[0]), np.asarray(ag.ndo[0].L_matrix)
        assert np.abs(C1 - np.diag(np.diag(C1))).max() > 1e-3
        assert np.abs(L1 - L1.T).max() > 1e-3
        assert np.abs(ag.ndo[0].p).max() > 1e-3
        assert np.abs(np.asarray(ag.Dhat0[0])).max() > 1e-3


@pytest.mark.slow          # building the loop (SymPy per agent) takes seconds
@pytest.mark.parametrize("protocol, ndo", CONFIGS, ids=IDS)
def test_interconnect_initial_state_and_rhs(hetero, networks, protocol,
                                            ndo):
    b = entries(hetero, protocol, ndo)
    with networks[(protocol, ndo)].closed_loop() as loop:
        sysm = loop.system
        xs = order(sysm.state_labels, b["state_labels"], "states")
        us = order(sysm.input_labels, b["input_labels"], "inputs")
        ys = order(sysm.output_labels, b["output_labels"], "outputs")
        assert len(xs) == sysm.nstates and len(us) == sysm.ninputs
        assert len(ys) == sysm.noutputs
        close("x0", np.asarray(loop.initial_state())[xs], b["x0"],
              b["state_labels"])
        for t, x, u, dx_b, y_b in zip(b["rhs_t"], b["rhs_x"], b["rhs_u"],
                                      b["rhs_dx"], b["rhs_y"]):
            X, U = np.empty(sysm.nstates), np.empty(sysm.ninputs)
            X[xs], U[us] = x, u
            dx = np.asarray(sysm.dynamics(t, X, U), dtype=float).ravel()
            y = np.asarray(sysm.output(t, X, U), dtype=float).ravel()
            close(f"dx at t = {t}", dx[xs], dx_b, b["state_labels"])
            close(f"y at t = {t}", y[ys], y_b, b["output_labels"])


@pytest.mark.parametrize("protocol, ndo, backend", FUSED, ids=FUSED_IDS)
def test_fused_initial_state_and_rhs(hetero, networks, protocol, ndo,
                                     backend):
    b = entries(hetero, protocol, ndo)
    fused = FusedLoop(networks[(protocol, ndo)], backend=backend)
    xs = order(fused.state_labels, b["state_labels"], "states")
    ys = order(fused.output_labels(), b["output_labels"], "outputs")
    assert len(xs) == fused.nstates
    close("x0", np.asarray(fused.initial_state())[xs], b["x0"],
          b["state_labels"])
    for t, x, u, dx_b, y_b in zip(b["rhs_t"], b["rhs_x"], b["rhs_u"],
                                  b["rhs_dx"], b["rhs_y"]):
        X = np.empty(fused.nstates)
        X[xs] = x
        base = _with_inputs(fused, b["input_labels"], u)
        try:
            dx, y = fused.rhs(t, X), fused.outputs(t, X)
        finally:
            _restore(fused, base)
        close(f"dx at t = {t}", dx[xs], dx_b, b["state_labels"])
        close(f"y at t = {t}", y[ys], y_b, b["output_labels"])


def _check_run(res, b):
    np.testing.assert_allclose(res.time, b["run_time"], rtol=0, atol=1e-12)
    labels, ref = b["run_labels"], b["run_signals"]
    new = np.array([res.signal(str(lab)) for lab in labels])
    err = np.abs(new - ref).max(axis=1)
    bound = RUN_TOL * (1 + np.abs(ref).max(axis=1))
    bad = err > bound
    assert not bad.any(), (
        f"{[str(v) for v in labels[bad][:5]]} differ by up to "
        f"{err[bad].max():.3g} (bound {RUN_TOL:g} * (1 + max |signal|))")


@pytest.mark.slow
@pytest.mark.parametrize("protocol, ndo", CONFIGS, ids=IDS)
def test_interconnect_run(hetero, networks, protocol, ndo):
    b = entries(hetero, protocol, ndo)
    res = masndo.simulate(networks[(protocol, ndo)], horizon=0.5, **RUN)
    _check_run(res, b)


@pytest.mark.parametrize("protocol, ndo, backend", FUSED_RUNS,
                         ids=FUSED_IDS)
def test_fused_run(hetero, networks, protocol, ndo, backend):
    b = entries(hetero, protocol, ndo)
    fused = FusedLoop(networks[(protocol, ndo)], backend=backend)
    _check_run(fused.simulate(horizon=0.5, **RUN), b)


@pytest.mark.skipif(not _compiled.available(), reason="numba")
def test_compiled_kernels_layout_is_agent_by_agent(networks):
    """The compiled module's conversion of the states (`to_kernel`) puts
    row r of agent j of each group at ``off + j S + r`` (the oracle: each
    group's block of the fused layout, rows x agents, transposed with
    numpy), and `to_fused` undoes it, on the four groups of this network
    (the paper group holds two agents); the integration, run
    in the kernels' layout, hands out the fused layout's states (its
    first output time is the initial state, exactly)."""
    fused = FusedLoop(networks[("corrected", True)], backend="numba")
    assert len(fused.groups) == 4
    c = fused.compiled
    X = np.random.default_rng(3).normal(size=fused.nstates)
    Z = np.empty_like(X)
    c.module.to_kernel(X, Z, c.args)
    want = np.empty_like(X)
    for g, off in zip(fused.groups, fused._offsets):
        N, S = len(g.index), g.nstates // len(g.index)
        block = X[off:off + N * S].reshape(S, N)       # rows x agents
        want[off:off + N * S] = block.T.ravel()          # agents x rows
    np.testing.assert_array_equal(Z, want)
    back = np.empty_like(X)
    c.module.to_fused(Z, back, c.args)
    np.testing.assert_array_equal(back, X)
    X0 = fused.initial_state()
    _, _, Y, _, _, _ = c.integrate(X0, np.array([0.0, 0.01]), 0.01, 1e-8,
                                   1e-10, 1e6)
    np.testing.assert_array_equal(Y[:, 0], X0)
    ref = FusedLoop(networks[("corrected", True)], backend="numpy")
    np.testing.assert_allclose(c.rhs(0.3, X), ref.rhs(0.3, X), rtol=1e-12,
                               atol=1e-12 * np.abs(ref.rhs(0.3, X)).max())
