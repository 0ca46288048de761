"""What the two protocols do on the paper's scenario (docs/theory.md).

All numbers come from the session's 20 s runs (conftest.py: tau = 0.02,
RK45 at rtol 1e-6).  Errors are computed here from the output signals,
component by component as the paper's figures are, independently of
`masndo.loop.metrics`.
"""

import numpy as np
import pytest

T_AFTER = 3.0
FOLLOWERS = ("A1", "A2", "A3", "A4")


def peak_after(result, agent, base, t_after=T_AFTER):
    """max over components and t >= t_after of |signal|."""
    sig = np.asarray(result.agent_signal(agent, base))
    return float(np.abs(sig[:, result.time >= t_after]).max())


@pytest.mark.slow
@pytest.mark.parametrize("agent", FOLLOWERS)
def test_corrected_tracks_within_half_a_percent_after_3s(run_corrected_ndo,
                                                         agent):
    r = run_corrected_ndo
    assert r.settings["rtol"] == 1e-6
    assert all(np.all(np.asarray(ag.tau) == 0.02)
               for ag in r.loop.network.agents)
    e, z = peak_after(r, agent, "e"), peak_after(r, agent, "z1")
    assert e < 0.005, f"{agent}: max |e| after 3 s is {e:.4g} >= 0.5 %"
    assert z < 0.005, f"{agent}: max |z1| after 3 s is {z:.4g} >= 0.5 %"


@pytest.mark.slow
@pytest.mark.parametrize("agent", FOLLOWERS)
def test_corrected_inputs_within_2_after_3s(run_corrected_ndo, agent):
    u = peak_after(run_corrected_ndo, agent, "u")
    assert u <= 2.0, f"{agent}: max |u| after 3 s is {u:.4g} > 2"


@pytest.mark.slow
def test_without_the_ndo_the_errors_are_larger(run_corrected_ndo,
                                               run_corrected_no_ndo):
    with_, without = run_corrected_ndo, run_corrected_no_ndo
    for agent in FOLLOWERS:      # the run without NDO estimates nothing
        for q in (1, 2):
            assert not np.any(np.asarray(
                without.agent_signal(agent, f"Dhat{q}")))
    lines, ratios = [], {}
    for base, what in (("e", "tracking"), ("z1", "consensus")):
        w = max(peak_after(with_, a, base) for a in FOLLOWERS)
        wo = max(peak_after(without, a, base) for a in FOLLOWERS)
        a1 = peak_after(without, "A1", base) / peak_after(with_, "A1", base)
        ratios[what] = wo / w
        lines.append(f"{what} error after 3 s: with NDO {w:.4g}, without "
                     f"{wo:.4g}, ratio {wo / w:.2f} (A1 alone {a1:.2f}; "
                     f"the paper says about 5 at the peak)")
    print("\n" + "\n".join(lines))
    for what, ratio in ratios.items():
        assert ratio > 1, (f"without the NDO the {what} error is not "
                           f"larger: ratio {ratio:.3g}")


@pytest.mark.slow
def test_paper_protocol_drives_the_outputs_to_zero(run_paper_ndo):
    """The documented defect of Eq. (11): Ltilde X^1 -> 0, so every y_i ->
    0 and the tracking error stays near |y_r| = 1."""
    r = run_paper_ndo
    after = r.time >= T_AFTER
    yr = np.vstack([np.asarray(r.signal(f"yr[{l}]")) for l in range(2)])
    for i, agent in enumerate(FOLLOWERS):
        y = np.asarray(r.agent_signal(agent, "y"))[:, after]
        e = np.asarray(r.agent_signal(agent, "e"))[:, after]
        assert np.abs(y).max() < 0.05, (
            f"{agent}: max |y| after 3 s is {np.abs(y).max():.3g}; the "
            f"paper's protocol should drive it to 0")
        norm_e = np.linalg.norm(e, axis=0)
        assert np.all(np.abs(norm_e - 1) < 0.05), (
            f"{agent}: |e| after 3 s ranges {norm_e.min():.3g}.."
            f"{norm_e.max():.3g}, expected near |y_r| = 1")
        # z^1 + varpi = (Ltilde X^1)_i -> 0
        h = r.loop.network.topology.h[i]
        w = np.asarray(r.agent_signal(agent, "z1"))[:, after] \
            + h * yr[:, after]
        assert np.abs(w).max() < 0.05
    assert r.metrics["tracking_error_max_after"] > 0.95
    assert r.metrics["settling_time_1pct"] is None
