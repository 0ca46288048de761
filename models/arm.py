"""A two-link planar arm driven through armature (DC motor) dynamics, n = 3.

The rigid two-link planar (elbow) arm of Spong, Hutchinson and Vidyasagar,
*Robot Modeling and Control*, Wiley, 2006, Ch. 7 (Lagrangian dynamics of the
two-link revolute planar arm), with each joint driven directly (no gearing)
by a permanent-magnet DC motor whose armature circuit is kept in the model,
as in the authors' treatment of actuator dynamics (same book, Ch. 6:
``L di/dt + R i = V - K_b qdot``, ``tau = K_m i``) and in Tarn, Bejczy, Yun
and Li, "Effect of motor dynamics on nonlinear feedback robot arm control",
IEEE Trans. Robot. Autom. 7(1), 1991::

    M(q) qddot + C(q, qdot) qdot + g(q) = Kt i - fv qdot
    La di/dt + Ra i + Kb qdot = u

Links are uniform bars: link k has mass ``m_k``, length ``l_k``, centre of
mass at ``lc_k = l_k / 2`` and inertia ``I_k = m_k l_k^2 / 12`` about it.
Angles are measured from the horizontal (``q2`` relative to link 1)::

    M11 = m1 lc1^2 + m2 (l1^2 + lc2^2 + 2 l1 lc2 cos q2) + I1 + I2
    M12 = M21 = m2 (lc2^2 + l1 lc2 cos q2) + I2,    M22 = m2 lc2^2 + I2
    h = m2 l1 lc2 sin q2
    C = [[-h qdot2, -h (qdot1 + qdot2)], [h qdot1, 0]]
    g = [(m1 lc1 + m2 l1) g cos q1 + m2 lc2 g cos(q1 + q2),
         m2 lc2 g cos(q1 + q2)]

Strict-feedback form, m = s = 2, with ``x^1 = q``, ``x^2 = qdot``,
``x^3 = i`` (armature currents)::

    F^1 = 0,                           G^1 = I
    F^2 = -M^{-1} (C qdot + g),        G^2 = M^{-1} Kt       (state dependent)
    F^3 = -(Ra i + Kb qdot) / La,      G^3 = I / La

Model uncertainty: the nominal model used by the observers and laws has no
joint friction; the plant has viscous joint friction ``fv qdot`` (the same
coefficient on both joints), so ``DeltaF^2 = -M^{-1} fv qdot`` and
``DeltaF^1 = DeltaF^3 = 0``.  The NDO of level 2 has to estimate it.  Set
``fv = 0`` for an exactly known plant.

Defaults are SI values of a small direct-drive arm: 1 kg and 1 m links,
``Kt = Kb = 1`` N m/A (= V s/rad), ``Ra = 1`` ohm, ``La = 0.1`` H,
``fv = 0.5`` N m s/rad.
"""

from collections.abc import Sequence
from typing import Any

import sympy as sp

from masndo.models.base import StrictFeedbackModel

__all__ = ["TwoLinkArmWithMotors"]


class TwoLinkArmWithMotors(StrictFeedbackModel):
    """Two-link planar arm with armature dynamics: n = 3, m = s = 2.

    ``x = (q, qdot, i)`` (joint angles, joint rates, armature currents);
    ``G^2 = M(q)^{-1} Kt`` depends on the state, and the plant's viscous
    joint friction ``fv qdot`` is the model's uncertainty ``DeltaF^2``
    (the module docstring has the equations and the defaults).
    Registered as ``"arm"`` (`masndo.models.get_model`).

    Raises
    ------
    masndo.errors.ModelError
        `compile`, `parameter_values`: if `params` names a parameter the
        model does not have (its parameters are `parameters`) or gives a
        value that is not finite.
    ValueError
        `compile`, `parameter_values`: if a value of `params` is not a
        number (``{"fv": "x"}``).

    Examples
    --------
    At rest with both links horizontal, gravity accelerates the joints:

    >>> import numpy as np
    >>> from masndo.models import TwoLinkArmWithMotors
    >>> model = TwoLinkArmWithMotors()
    >>> model
    <TwoLinkArmWithMotors 'arm': n=3, m=2, s=2>
    >>> cm = model.compile()
    >>> print(np.round(cm.rhs(np.zeros(6), np.zeros(2), np.zeros(6)), 3))
    [  0.      0.    -12.613  16.817   0.      0.   ]
    >>> print(np.round(cm.G(2, np.zeros(4)), 3))
    [[ 1.714 -4.286]
     [-4.286 13.714]]
    """

    name = "arm"
    n, m, s = 3, 2, 2
    description = ("two-link planar arm with DC-motor armature dynamics, "
                   "x = (q, qdot, i), G^2 = M(q)^-1 Kt")
    citation = ("Spong M.W., Hutchinson S., Vidyasagar M., Robot Modeling "
                "and Control, Wiley, 2006 (Ch. 7 two-link planar arm, Ch. 6 "
                "DC-motor armature); Tarn T.J., Bejczy A.K., Yun X., Li Z., "
                "IEEE Trans. Robot. Autom. 7(1), 1991")
    parameters = {
        "m1": 1.0,    # link masses (kg)
        "m2": 1.0,
        "l1": 1.0,    # link lengths (m)
        "l2": 1.0,
        "g": 9.81,    # gravity (m/s^2)
        "Kt": 1.0,    # motor torque constant (N m/A)
        "Kb": 1.0,    # back-emf constant (V s/rad)
        "Ra": 1.0,    # armature resistance (ohm)
        "La": 0.1,    # armature inductance (H)
        "fv": 0.5,    # unmodelled viscous joint friction (N m s/rad)
    }

    def equations(self, x: list[Any], p: dict[str, Any]
                  ) -> tuple[Sequence[Any], Sequence[Any],
                             Sequence[Any] | None]:
        """Return ``(F, G, DeltaF)`` of the arm (see the module docstring)."""
        q, qd, i = x
        M, Cqd, grav = _rigid_body_terms(q, qd, p)
        Minv = M.inv()
        eye = sp.eye(2)
        F = [sp.zeros(2, 1),
             -Minv * (Cqd + grav),
             -(p["Ra"] * i + p["Kb"] * qd) / p["La"]]
        G = [eye, Minv * p["Kt"], eye / p["La"]]
        dF = [sp.zeros(2, 1), -Minv * (p["fv"] * qd), sp.zeros(2, 1)]
        return F, G, dF


def _rigid_body_terms(q, qd, p):
    """``M(q)``, ``C(q, qdot) qdot`` and ``g(q)`` of the uniform-link arm."""
    m1, m2, l1, l2 = p["m1"], p["m2"], p["l1"], p["l2"]
    lc1, lc2 = l1 / 2, l2 / 2
    I1, I2 = m1 * l1 ** 2 / 12, m2 * l2 ** 2 / 12
    c2 = sp.cos(q[1])
    M11 = m1 * lc1 ** 2 + m2 * (l1 ** 2 + lc2 ** 2 + 2 * l1 * lc2 * c2) \
        + I1 + I2
    M12 = m2 * (lc2 ** 2 + l1 * lc2 * c2) + I2
    M22 = m2 * lc2 ** 2 + I2
    M = sp.Matrix([[M11, M12], [M12, M22]])
    h = m2 * l1 * lc2 * sp.sin(q[1])
    C = sp.Matrix([[-h * qd[1], -h * (qd[0] + qd[1])],
                   [h * qd[0], 0]])
    g12 = m2 * lc2 * p["g"] * sp.cos(q[0] + q[1])
    grav = sp.Matrix([(m1 * lc1 + m2 * l1) * p["g"] * sp.cos(q[0]) + g12,
                      g12])
    return M, C * qd, grav
