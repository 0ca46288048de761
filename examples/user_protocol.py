"""
A user-defined protocol
=======================

The corrected protocol with the term C^1 z^1 of alpha^1 saturated to
C^1 k tanh(z^1 / k), defined once in SymPy and run on every path masndo
generates from that one definition: the interconnect of python-control
blocks, the fused path, an exported network FMU (simulated by fmpy) and
the fused loop's linearisation. The guide's page on defining a protocol
explains each call.

Run on its own: ``python examples/user_protocol.py``.
"""
import os
import tempfile
import numpy as np
import sympy as sp
from fmpy import simulate_fmu
import masndo
from masndo.analysis.linearize import linearize_along
from masndo.fast.fused import FusedLoop
from masndo.fmu import export_network_fmu
from masndo.io.scenario import load_scenario, shipped_scenario
from masndo.protocols import Block, Corrected, register


class Saturated(Corrected):
    name = "saturated"

    def first_level(self, a):
        Dhat, z1 = a.signal("Dhat1"), a.signal("z1")
        nbr, dyr = a.neighbours("v"), a.leader("dyr")
        C = a.gain("C1", (a.m, a.m), rule="spd")
        k = a.gain("k", (a.m,), rule="positive")
        sat = sp.Matrix([k[r] * sp.tanh(z1[r] / k[r]) for r in range(a.m)])
        alpha = a.solve_G(1, -a.F(1) - Dhat + (nbr + a.h*dyr - C*sat) / a.b)
        return Block("law1", [a.x(1), Dhat, z1, nbr, dyr],
                     {"alpha1": alpha, "c1": a.b * a.G(1).T * z1},
                     equations="corrected law (theory page), saturated")

    def gain_values(self, agent):
        return {**super().gain_values(agent), "k": np.full(agent.model.m, 0.2)}


register(Saturated)

# %%
# The paper's scenario with the new protocol, run on the interconnect, the
# fused path and as an FMU; each path's error against the interconnect.
if __name__ == "__main__":
    paper = load_scenario(shipped_scenario("paper"))
    sc = paper.with_options(protocol="saturated")
    run = dict(horizon=4.0, rtol=1e-10, atol=1e-12)
    loop = sc.network.closed_loop()
    ic = masndo.simulate(loop, **run)
    fu = sc.run(engine="fused", **run)
    path = export_network_fmu(sc, os.path.join(tempfile.mkdtemp(), "s.fmu"))
    labels = [lab for lab in ic.labels if "_e[" in lab]          # y - y_r
    fm = simulate_fmu(path, stop_time=4.0, output_interval=0.01,
                      output=labels, relative_tolerance=1e-10)
    for name, (t, get) in {"interconnect": (ic.time, ic.signal),
                           "fused": (fu.time, fu.signal),
                           "FMU": (fm["time"], fm.__getitem__)}.items():
        err = max(np.abs(get(lab)[t >= 3.0]).max() for lab in labels)
        dif = max(np.abs(get(lab) - ic.signal(lab)).max() for lab in labels)
        print(f"{name:12s} max |y - y_r| on [3, 4] s: {err:.9e}; max |e - "
              f"e_interconnect|: {dif:.1e}")
    eig = np.linalg.eigvals(linearize_along(loop, ic, timepts=[3.0]).A[0])
    print(f"linearize_along, t = 3 s: max Re eig(A) = {eig.real.max():.6g}")
    big = FusedLoop(sc.network, params={"k": 1e6}).simulate(**run)
    ref = paper.run(engine="fused", **run)                  # corrected
    print(f"params {[p for p in loop.params if p.endswith('_k')]}; k = 1e6 "
          f"vs corrected: max |dy| = %.1e" % max(np.abs(
              big.signal(lab) - ref.signal(lab)).max() for lab in labels))
