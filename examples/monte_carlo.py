"""
A Monte Carlo study
===================

The paper's scenario with 200 random draws: each agent's disturbance
amplitudes scaled by up to +-20 %, their phases shifted by up to +-pi and
its initial state perturbed by up to 0.05.  The runs are integrated as an
ensemble (`masndo.fast.batch.run_monte_carlo`): each with its own step size
and error control, spread over numba's threads, so each run's metrics are
those of the same network simulated alone.

Run on its own: ``python examples/monte_carlo.py``.
"""
import matplotlib.pyplot as plt
import numpy as np

import masndo
from masndo.fast.batch import run_monte_carlo

# %%
# 200 runs of 20 s; ``draws`` holds what each run drew.
scenario = masndo.load_scenario("paper")
result = run_monte_carlo(scenario, 200, seed=0, amplitude=0.2, phase=np.pi,
                         x0=0.05)
track = np.array(result.column("tracking_error_max_after"))
u_max = np.array(result.column("u_max_after"))
print(f"{len(track)} runs, {len(result.failed())} failed; "
      f"{result.settings['rhs_evaluations']} evaluations in all")
print(f"tracking error after 3 s: median {np.median(track):.4g}, "
      f"95th percentile {np.percentile(track, 95):.4g}, worst "
      f"{track.max():.4g}")
print(f"largest input after 3 s: median {np.median(u_max):.4g}, worst "
      f"{u_max.max():.4g}")

# %%
# The distributions, against the paper's bands (1 % of the leader's
# amplitude for the error, 2 for the inputs).
fig, (a, b) = plt.subplots(1, 2, figsize=(8, 3.2))
a.hist(track, bins=30)
a.axvline(0.01, color="k", ls="--", label="1 % band")
a.set(xlabel="max |y_i - y_r|, t >= 3 s", ylabel="runs")
a.legend()
b.hist(u_max, bins=30)
b.axvline(2.0, color="k", ls="--", label="|u| = 2")
b.set(xlabel="max |u_i|, t >= 3 s")
b.legend()
fig.tight_layout()
plt.show()
