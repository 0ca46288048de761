"""The fused path (numba and numpy backends) against the numbers saved
from the hand-written controllers (``tests/data/protocol_baseline.npz``,
see tests/test_protocol_baseline.py for its contents and tolerances).

The fused layout is mapped to the interconnect's by `state_labels`; the
interconnect's inputs at the saved points (the additive disturbances
``A1_d1[0]`` ...) enter the fused loop as constant offsets of the
agents' disturbances (the fused loop has no inputs).  Configurations
with event models (``arm_coulomb``, ``hard_stop``) are refused by the
fused path and checked here for the refusal only.
"""

import numpy as np
import pytest

from masndo.errors import SettingsError
from masndo.fast import compiled as _compiled
from masndo.fast.fused import FusedLoop

from test_protocol_baseline import (CONFIGS, IDS, RHS_TOL, RUN, RUN_TOL,
                                    baseline, key, network, order)

__all__ = ["baseline"]

EVENTS = ("arm_coulomb", "hard_stop")
BACKENDS = ["numpy"] + (["numba"] if _compiled.available() else [])


def _entries(baseline, model, protocol, ndo):
    return {k.rsplit("/", 1)[1]: v for k, v in baseline.items()
            if k.startswith(key(model, protocol, ndo) + "/")}


def _with_inputs(fused, labels, u):
    """The fused loop with the interconnect inputs `u` (labels
    ``A<i>_d<q>[l]``) added to its agents' disturbance offsets."""
    where = {}
    for g in fused.groups:
        for j, i in enumerate(g.index):
            name = fused.network.names[i]
            for q in range(1, g.n + 1):
                for l in range(g.m):
                    where[f"{name}_d{q}[{l}]"] = (g, (q - 1) * g.m + l, j)
    base = [g.d_offset.copy() for g in fused.groups]
    for lab, val in zip(labels, u):
        g, r, j = where[str(lab)]
        g.d_offset[r, j] += val
    if fused.backend == "numba":
        fused.compiled.args = _compiled._pack(fused)
    return base


def _restore(fused, base):
    for g, b in zip(fused.groups, base):
        g.d_offset[:] = b
    if fused.backend == "numba":
        fused.compiled.args = _compiled._pack(fused)


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("model, protocol, ndo", CONFIGS, ids=IDS)
def test_fused_rhs_at_the_saved_points(baseline, model, protocol, ndo,
                                       backend):
    net = network(model, protocol, ndo)
    if model in EVENTS:
        with pytest.raises(SettingsError, match="events the fused path"):
            FusedLoop(net, backend=backend)
        return
    b = _entries(baseline, model, protocol, ndo)
    fused = FusedLoop(net, backend=backend)
    xs = order(fused.state_labels, b["state_labels"], "states")
    ys = order(fused.output_labels(), b["output_labels"], "outputs")
    assert len(xs) == fused.nstates
    for t, x, u, dx_b, y_b in zip(b["rhs_t"], b["rhs_x"], b["rhs_u"],
                                  b["rhs_dx"], b["rhs_y"]):
        X = np.empty(fused.nstates)
        X[xs] = x
        base = _with_inputs(fused, b["input_labels"], u)
        try:
            dx, y = fused.rhs(t, X), fused.outputs(t, X)
        finally:
            _restore(fused, base)
        for what, a, ref, labels in (("dx", dx[xs], dx_b, b["state_labels"]),
                                     ("y", y[ys], y_b, b["output_labels"])):
            bad = np.abs(a - ref) > RHS_TOL * (1 + np.abs(ref))
            assert not bad.any(), (
                f"{what} at t = {t}: {[str(v) for v in labels[bad][:5]]} "
                f"differ by up to {np.max(np.abs(a - ref)[bad]):.3g}")


@pytest.mark.slow
@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("model, protocol, ndo",
                         [c for c in CONFIGS if c[0] not in EVENTS],
                         ids=[i for c, i in zip(CONFIGS, IDS)
                              if c[0] not in EVENTS])
def test_fused_run_matches_the_baseline(baseline, model, protocol, ndo,
                                        backend):
    k = key(model, protocol, ndo)
    horizon = float(baseline[f"{k}/run_horizon"])
    fused = FusedLoop(network(model, protocol, ndo), backend=backend)
    res = fused.simulate(horizon=horizon, **RUN)
    np.testing.assert_allclose(res.time, baseline[f"{k}/run_time"],
                               rtol=0, atol=1e-12)
    labels, ref = baseline[f"{k}/run_labels"], baseline[f"{k}/run_signals"]
    new = np.array([res.signal(str(lab)) for lab in labels])
    err = np.abs(new - ref).max(axis=1)
    bound = RUN_TOL * (1 + np.abs(ref).max(axis=1))
    bad = err > bound
    assert not bad.any(), (
        f"{[str(v) for v in labels[bad][:5]]} differ by up to "
        f"{err[bad].max():.3g} (bound {RUN_TOL:g} * (1 + max |signal|))")
    assert len(baseline[f"{k}/run_events"]) == 0
