"""The level-1 virtual laws of the two protocols (protocols.md).

``paper`` (Eq. 11, as printed)::

    alpha^1 = -(G^1)^{-1} [ C^1 (z^1 + varpi) + F^1 + Dhat^1 ],  varpi = h y_r
    c^1     = (G^1)^T (z^1 + varpi)                       (cross term, Eq. 16)

``corrected`` (distributed DSC with neighbour feed-forward)::

    alpha^1 = (G^1)^{-1} [ -F^1 - Dhat^1
                           + (sum_j a_ij v_j + h dy_r/dt - C^1 z^1) / b ]
    c^1     = b (G^1)^T z^1

with ``b = sum_j a_ij + h`` and each neighbour's estimated output velocity
``v_j = F_j^1 + G_j^1 x_j^2 + Dhat_j^1`` (`velocity_message`).
"""

import numpy as np
import control as ct

from masndo.blocks.jacobian import mark_complex_step
from masndo.blocks.signals import neighbour_signal, vec

__all__ = ["corrected_first_law", "paper_first_law", "velocity_message"]


def velocity_message(compiled_model, name="message"):
    """What agent j sends its neighbours besides x1: ``v = F^1 + G^1 x^2 +
    Dhat^1``.  Inputs ``x1``, ``x2``, ``Dhat1``; output ``v``."""
    cm, m = compiled_model, compiled_model.m

    def outfcn(t, x, u, params):
        x1, x2, Dhat = u[:m], u[m:2 * m], u[2 * m:]
        return cm.F(1, x1) + cm.G(1, x1) @ x2 + Dhat

    return mark_complex_step(ct.nlsys(
        None, outfcn, inputs=vec("x1", m) + vec("x2", m) + vec("Dhat1", m),
        outputs=vec("v", m), name=name))


def corrected_first_law(compiled_model, C1, neighbours, h, name="law1"):
    """Level-1 law of the ``corrected`` protocol.

    Inputs ``x1``, ``Dhat1``, ``z1``, each neighbour's ``<j>__v`` and, if
    ``h > 0``, ``dyr``; outputs ``alpha1`` and ``c1``.  ``neighbours`` maps
    neighbour names to weights a_ij; ``C1`` is an (m, m) gain."""
    cm, m = compiled_model, compiled_model.m
    weights = np.array(list(neighbours.values()), dtype=float)
    b = float(weights.sum() + h)
    k = len(weights)

    def outfcn(t, x, u, params):
        x1, Dhat, z1 = u[:m], u[m:2 * m], u[2 * m:3 * m]
        feed = weights @ u[3 * m:(3 + k) * m].reshape(k, m)   # sum_j a_ij v_j
        if h > 0:
            feed = feed + h * u[(3 + k) * m:]                # h dy_r/dt
        alpha = cm.solve_G(1, x1, -cm.F(1, x1) - Dhat + (feed - C1 @ z1) / b)
        return np.concatenate([alpha, b * (cm.G(1, x1).T @ z1)])

    inputs = vec("x1", m) + vec("Dhat1", m) + vec("z1", m)
    for j in neighbours:
        inputs += vec(neighbour_signal(j, "v"), m)
    if h > 0:
        inputs += vec("dyr", m)
    return mark_complex_step(ct.nlsys(
        None, outfcn, inputs=inputs, outputs=vec("alpha1", m) + vec("c1", m),
        name=name))


def paper_first_law(compiled_model, C1, h, name="law1"):
    """Level-1 law of the ``paper`` protocol (Eq. 11 as printed).

    Inputs ``x1``, ``Dhat1``, ``z1`` and, if ``h > 0``, ``yr``; outputs
    ``alpha1`` and ``c1``."""
    cm, m = compiled_model, compiled_model.m

    def outfcn(t, x, u, params):
        x1, Dhat, z1 = u[:m], u[m:2 * m], u[2 * m:3 * m]
        w = z1 + h * u[3 * m:] if h > 0 else z1           # z^1 + varpi
        alpha = -cm.solve_G(1, x1, C1 @ w + cm.F(1, x1) + Dhat)   # Eq. (11)
        return np.concatenate([alpha, cm.G(1, x1).T @ w])

    inputs = vec("x1", m) + vec("Dhat1", m) + vec("z1", m)
    if h > 0:
        inputs += vec("yr", m)
    return mark_complex_step(ct.nlsys(
        None, outfcn, inputs=inputs, outputs=vec("alpha1", m) + vec("c1", m),
        name=name))
