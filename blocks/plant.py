"""The plant block: an agent's strict-feedback model as a NonlinearIOSystem.

Inputs ``u[k]`` (k < s) and the external disturbances ``d1[l] .. dn[l]``;
states ``x1[l] .. xn[l]``; outputs every state ``xq[l]`` and the compound
disturbance ``Dq[l] = DeltaF^q(xbar^q) + d^q`` (for observer assessment).
"""

import numpy as np
import control as ct

from masndo.blocks.jacobian import set_jacobian
from masndo.blocks.signals import vec

__all__ = ["plant_block"]


def plant_block(model, name="plant", params=None):
    """The plant of `model` (a `StrictFeedbackModel`) at parameter values
    ``params`` (defaults otherwise)."""
    cm = model.compile(params)
    n, m, s = model.n, model.m, model.s

    def updfcn(t, x, u, params):
        return cm.rhs(x, u[:s], u[s:])

    def outfcn(t, x, u, params):
        d = u[s:]
        D = np.concatenate([cm.DeltaF(q, x[:q * m]) for q in range(1, n + 1)])
        return np.concatenate([x, D + d])

    states = [v for q in range(1, n + 1) for v in vec(f"x{q}", m)]
    inputs = vec("u", s) + [v for q in range(1, n + 1)
                            for v in vec(f"d{q}", m)]
    outputs = states + [v for q in range(1, n + 1) for v in vec(f"D{q}", m)]
    nx = n * m

    def jacobian(t, x, u):
        """Exact, from the model's SymPy definition."""
        fx, fu = cm.jacobians(x, u[:s])
        B = np.hstack([fu, np.eye(nx)])                  # df/dd = I
        C = np.vstack([np.eye(nx), cm.DeltaF_jacobian(x)])
        D = np.zeros((2 * nx, s + nx))
        D[nx:, s:] = np.eye(nx)                          # D^q = ... + d^q
        return fx, B, C, D

    sys = ct.nlsys(updfcn, outfcn, inputs=inputs, outputs=outputs,
                   states=states, name=name)
    sys.direct_feedthrough = tuple(v for v in inputs if v.startswith("d"))
    return set_jacobian(sys, jacobian)
