"""Is the paper's periodic orbit locally exponentially stable?

The leader and the disturbances are sums of sinusoids: the loop settles
onto an orbit of their least common period (20 pi s for the paper's
scenario: its frequencies are multiples of 0.1 rad/s).  This linearises
the loop along one period of the settled run, integrates the monodromy
matrix, and compares its largest Floquet multiplier with the decay of a
small perturbation of the nonlinear loop.

Run: ``python examples/floquet.py`` (about a minute).
"""

import math

import masndo
from masndo.analysis.trajectory import common_period, floquet, perturbation_decay

scenario = masndo.load_scenario("paper")
net = scenario.network
T = common_period(net)
t0 = 10.0                                 # after the transient
print(f"common period of leader and disturbances: {T:.4f} s "
      f"({T / math.pi:.3g} pi)")
with net.closed_loop() as loop:
    horizon = 0.01 * math.ceil((t0 + T) / 0.01)       # a multiple of dt
    run = masndo.simulate(loop, horizon=horizon, dt=0.01)
    fl = floquet(loop, run, T, t0)
    rate, _, _ = perturbation_decay(loop, run, t0, t0 + 8.0)
print(f"largest Floquet multiplier modulus: {fl.max_modulus:.4g} "
      f"(stable: {fl.stable})")
print(f"slowest Floquet exponent log|mu|/T: {fl.exponent:.4g} 1/s")
print(f"decay of a 1e-4 perturbation of the nonlinear loop: {rate:.4g} 1/s")
