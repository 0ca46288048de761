"""The user-defined protocol of examples/user_protocol.py
(docs/guide/defining-protocols.md): the corrected protocol with a saturated first-level consensus term
``C^1 k tanh(z^1 / k)``, defined once, run on every generated path.

Oracles and tolerances:

- the generated ``law1`` block against the law written here in numpy
  (1e-12 relative, ``|a - b| <= 1e-12 (1 + |b|)``);
- the interconnect against the fused path, both RK45 at ``rtol = 1e-10,
  atol = 1e-12`` over 1 s: every output within 1e-9 (absolute; the
  difference measured is ~2e-13, the rtol = 1e-6 run's error ~1e-4);
- k = 1e8 against the corrected protocol's loop, right-hand sides at
  random points: 1e-9 relative (k tanh(z/k) = z - z^3 / (3 k^2) + ...);
- `linearize_along`'s A at t = 0.5 s against central differences of the
  loop's right-hand side: 1e-6 relative to max |A|;
- the network FMU: fmpy's `validate_fmu` returns no problem, and its
  derivatives at random points equal the interconnect's to 1e-12.
"""

import os
import sys

import numpy as np
import pytest

sys.path.insert(0, os.path.join(os.path.dirname(__file__), os.pardir,
                                "examples"))

from helpers import ring_network  # noqa: E402

K = 0.2                                   # the example's default k

T = 1.0                                   # horizon of the runs (s)
RUN = dict(horizon=T, dt=0.01, rtol=1e-10, atol=1e-12)


def _close(a, b):
    return np.max(np.abs(np.asarray(a) - b) / (1.0 + np.abs(b)))


@pytest.fixture(scope="module")
def saturated():
    """The example's protocol class, registered while this module runs and
    unregistered after (the registry's name lists appear in other tests'
    messages)."""
    from masndo.protocols import PROTOCOLS, register
    from user_protocol import Saturated        # registers it on import
    register(Saturated)                        # again, if an earlier run
    yield Saturated                            # unregistered it
    PROTOCOLS.pop("saturated", None)


@pytest.fixture(scope="module")
def network(saturated):
    assert saturated.name == "saturated"
    return ring_network("paper", N=3, protocol="saturated", disturbance=True)


@pytest.fixture(scope="module")
def loop(network):
    lp = network.closed_loop()
    yield lp
    lp.close()


@pytest.fixture(scope="module")
def run(loop):
    import masndo
    return masndo.simulate(loop, **RUN)


def _law1_oracle(x1, Dhat, z1, vsum, h, dyr, b, C, k):
    """alpha^1, c^1 of the saturated law for the paper's follower
    (F^1 = [x_1 sin x_1, x_2], G^1 = I)."""
    F1 = np.array([x1[0] * np.sin(x1[0]), x1[1]])
    alpha = -F1 - Dhat + (vsum + h * dyr - C @ (k * np.tanh(z1 / k))) / b
    return np.concatenate([alpha, b * z1])


@pytest.mark.parametrize("agent", [0, 1])      # A1 pinned, A2 not
def test_law1_block_matches_numpy(network, agent):
    blk = network.agent_blocks(agent)["law1"]
    name = network.names[agent]
    h = float(network.topology.h[agent])
    nbrs = list(network.topology.neighbours(agent))
    labels = blk.input_labels
    C = np.array([[3.0, 1.0], [1.0, 2.0]])
    k = np.array([0.3, 0.05])
    params = {f"{name}_C1": C, f"{name}_k": k}
    rng = np.random.default_rng(7)
    for _ in range(5):
        u = rng.normal(scale=0.6, size=len(labels))
        sig = lambda base: np.array([u[labels.index(f"{base}[{r}]")]  # noqa
                                     for r in range(2)])
        vsum = sum(sig(f"{j}__v") for j in nbrs)
        dyr = sig("dyr") if h else np.zeros(2)
        assert ("dyr[0]" in labels) == bool(h)   # unpinned: no leader input
        got = blk.output(0.0, np.zeros(0), u, params=params)
        want = _law1_oracle(sig("x1"), sig("Dhat1"), sig("z1"), vsum, h,
                            dyr, len(nbrs) + h, C, k)
        assert _close(got, want) < 1e-12


def test_default_gain_and_param_names(loop, network):
    assert [p for p in loop.params if p.endswith("_k")] == \
        ["A1_k", "A2_k", "A3_k"]
    assert np.array_equal(network.parameter_values(0)["k"], [K, K])


def test_interconnect_and_fused_agree(network, run):
    from masndo.fast.fused import FusedLoop
    fused = FusedLoop(network).simulate(**RUN)
    assert fused.labels == run.labels
    for lab in run.labels:
        assert np.max(np.abs(fused.signal(lab) - run.signal(lab))) < 1e-9, lab
    # the run exercises the saturation: |z^1| / k exceeds 1
    z1 = np.array([run.signal(f"{a}_z1[{r}]") for a in network.names
                   for r in range(2)])
    assert np.max(np.abs(z1)) / K > 1.0


def test_large_k_is_the_corrected_protocol(loop):
    ref_net = ring_network("paper", N=3, protocol="corrected",
                           disturbance=True)
    ref = ref_net.closed_loop()
    try:
        s, r = loop.system, ref.system
        assert s.state_labels == r.state_labels
        rng = np.random.default_rng(11)
        X0 = loop.initial_state()
        for _ in range(4):
            t = rng.uniform(0.0, 5.0)
            x = X0 + rng.normal(scale=0.4, size=X0.size)
            u = rng.normal(scale=0.2, size=s.ninputs)
            got = s.dynamics(t, x, u, params={"k": 1e8})
            assert _close(got, r.dynamics(t, x, u)) < 1e-9
            # at the default k the saturation changes the right-hand side
            assert _close(s.dynamics(t, x, u), r.dynamics(t, x, u)) > 1e-3
    finally:
        ref.close()


def test_linearize_along_is_the_jacobian(loop, run):
    from masndo.analysis.linearize import linearize_along
    t = 0.5
    lin = linearize_along(loop, run, timepts=[t])
    A = lin.A[0]
    k = int(np.argmin(np.abs(run.time - t)))
    x = run.response.states[:, k]
    sysm = loop.system
    u = np.zeros(sysm.ninputs)
    fd = np.empty_like(A)
    for j in range(x.size):
        dx = np.zeros_like(x)
        dx[j] = 1e-6 * max(1.0, abs(x[j]))
        fd[:, j] = (sysm.dynamics(t, x + dx, u) -
                    sysm.dynamics(t, x - dx, u)) / (2 * dx[j])
    assert np.max(np.abs(A - fd)) < 1e-6 * np.max(np.abs(A))


def test_network_fmu_validates_and_has_the_loops_derivatives(
        network, loop, tmp_path):
    pytest.importorskip("fmpy")
    from fmpy import read_model_description
    from fmpy.validation import validate_fmu
    from helpers import ModelExchange, network_fmu_errors, random_points
    from masndo.fmu import export_network_fmu
    path = export_network_fmu(network, tmp_path / "saturated.fmu")
    assert validate_fmu(path) == []
    md = read_model_description(path)
    assert {"A1_k[0]", "A3_k[1]"} <= {v.name for v in md.modelVariables}
    sysm = loop.system
    rng = np.random.default_rng(5)
    with ModelExchange(path) as me:
        for t, x, u in random_points(loop, rng, 4, scale=0.4, u_scale=0.2,
                                     horizon=5.0):
            assert network_fmu_errors(me, sysm, t, x, u)[0] < 1e-12
