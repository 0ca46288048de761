"""
Stability of the periodic orbit (Floquet)
=========================================

The leader and the disturbances are sums of sinusoids, so the loop settles
onto an orbit of their least common period (20 pi s for the paper's
scenario: its frequencies are multiples of 0.1 rad/s). This linearises the
fused loop along one period of the settled run, integrates the monodromy
matrix, and compares its largest Floquet multiplier with the decay of a
small perturbation of the nonlinear loop.

Run on its own: ``python examples/floquet.py``.
"""

import math

import masndo
from masndo.analysis.trajectory import (common_period, floquet,
                                        perturbation_decay)
from masndo.fast.fused import FusedLoop

# %%
# The common period of the leader's and disturbances' sinusoids, and a
# run that covers one period after the transient.
scenario = masndo.load_scenario("paper")
net = scenario.network
T = common_period(net)
t0 = 10.0                                 # after the transient
print(f"common period of leader and disturbances: {T:.4f} s "
      f"({T / math.pi:.3g} pi)")
loop = FusedLoop(net)
horizon = 0.01 * math.ceil((t0 + T) / 0.01)       # a multiple of dt
run = loop.simulate(horizon=horizon, dt=0.01)

# %%
# The monodromy matrix over one period, and the decay rate of a 1e-4
# perturbation of the nonlinear loop over 8 s.
fl = floquet(loop, run, T, t0)
rate, _, _ = perturbation_decay(loop, run, t0, t0 + 8.0)
print(f"largest Floquet multiplier modulus: {fl.max_modulus:.4g} "
      f"(stable: {fl.stable})")
print(f"slowest Floquet exponent log|mu|/T: {fl.exponent:.4g} 1/s")
print(f"decay of a 1e-4 perturbation of the nonlinear loop: {rate:.4g} 1/s")
