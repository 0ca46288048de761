"""A single joint with a stiff, damped end stop at each end of its travel.

A link of inertia ``I`` on a revolute joint, driven directly by a torque
``u``, with viscous joint damping ``b`` and gravity moment ``MgL sin q``,
whose travel is limited by two end stops at ``q_min`` and ``q_max``.  The
stops are the penalty (Kelvin-Voigt) contact model of impact mechanics, a
linear spring and damper acting only while in contact (Gilardi and
Sharf, "Literature survey of contact dynamics modelling", Mechanism and
Machine Theory 37(10), 2002, section 3.1)::

    I qddot + b qdot + MgL sin q = u + tau_s
    tau_s = -k_s (q - q_max) - c_s qdot    if q > q_max
            -k_s (q - q_min) - c_s qdot    if q < q_min
            0                              otherwise

Strict-feedback form, n = 2, m = s = 1, ``x^1 = q``, ``x^2 = qdot``::

    F^1 = 0,  G^1 = 1
    F^2 = -(MgL sin q + b qdot) / I,  G^2 = 1 / I
    DeltaF^2 = tau_s / I  (a Piecewise of q)

The nominal model the controller uses knows no stop; the NDO of level 2
estimates the contact torque.  The two conditions are the model's event
indicators ``q - q_max`` and ``q_min - q`` (`masndo.models.events`): the
event-aware drivers locate every contact and every release.  As in every
Kelvin-Voigt model the damper acts from the first instant of contact, so
the contact torque jumps to ``-c_s qdot`` at impact and at release.

Defaults (SI): ``I = 0.5`` kg m^2, ``b = 0.1`` N m s/rad, ``MgL = 2`` N m,
stops at +-0.5 rad with ``k_s = 1000`` N m/rad and ``c_s = 5`` N m s/rad
(a contact lasting about 0.07 s, restitution about 0.7).
"""

from collections.abc import Sequence
from typing import Any

import sympy as sp

from masndo.models.base import StrictFeedbackModel

__all__ = ["JointWithHardStops"]


class JointWithHardStops(StrictFeedbackModel):
    """One revolute joint with damped end stops: n = 2, m = s = 1, two
    event indicators (``q - q_max``, ``q_min - q``).

    ``x = (q, qdot)``; the contact torque of the stops (a Kelvin-Voigt
    spring and damper, only in contact) is the model's uncertainty
    ``DeltaF^2``, which the controller's nominal model does not know
    (the module docstring has the equations and the defaults).
    Registered as ``"hard_stop"`` (`masndo.models.get_model`).

    Raises
    ------
    masndo.errors.ModelError
        `compile`, `parameter_values`: if `params` names a parameter the
        model does not have (its parameters are `parameters`) or gives a
        value that is not finite.
    ValueError
        `compile`, `parameter_values`: if a value of `params` is not a
        number (``{"q_min": "x"}``).

    Examples
    --------
    0.1 rad past the upper stop (at 0.5 rad), at rest:

    >>> import numpy as np
    >>> from masndo.models import JointWithHardStops
    >>> model = JointWithHardStops()
    >>> model
    <JointWithHardStops 'hard_stop': n=2, m=1, s=1>
    >>> cm = model.compile()
    >>> x = np.array([0.6, 0.0])
    >>> print(np.round(cm.indicators(x), 3))
    [ 0.1 -1.1]
    >>> print(np.round(cm.DeltaF(2, x), 3))
    [-200.]
    >>> print(cm.DeltaF(2, np.array([0.0, 0.0])))
    [0.]
    """

    name = "hard_stop"
    n, m, s = 2, 1, 1
    description = ("one revolute joint with stiff damped end stops at "
                   "q_min, q_max (Piecewise, events), x = (q, qdot)")
    citation = ("Gilardi G., Sharf I., Literature survey of contact "
                "dynamics modelling, Mech. Mach. Theory 37(10), 2002 "
                "(Kelvin-Voigt contact)")
    parameters = {
        "I": 0.5,        # link inertia about the joint (kg m^2)
        "b": 0.1,        # viscous joint damping (N m s/rad)
        "MgL": 2.0,      # gravity moment (N m)
        "q_min": -0.5,   # lower stop (rad)
        "q_max": 0.5,    # upper stop (rad)
        "k_s": 1000.0,   # stop stiffness (N m/rad)
        "c_s": 5.0,      # stop damping (N m s/rad)
    }

    def equations(self, x: list[Any], p: dict[str, Any]
                  ) -> tuple[Sequence[Any], Sequence[Any],
                             Sequence[Any] | None]:
        """Return ``(F, G, DeltaF)`` (see the module docstring)."""
        (q,), (qd,) = x[0], x[1]
        stop = sp.Piecewise(
            (-p["k_s"] * (q - p["q_max"]) - p["c_s"] * qd, q > p["q_max"]),
            (-p["k_s"] * (q - p["q_min"]) - p["c_s"] * qd, q < p["q_min"]),
            (0, True))
        F = [sp.zeros(1, 1),
             sp.Matrix([-(p["MgL"] * sp.sin(q) + p["b"] * qd) / p["I"]])]
        G = [sp.eye(1), sp.Matrix([[1 / p["I"]]])]
        dF = [sp.zeros(1, 1), sp.Matrix([stop / p["I"]])]
        return F, G, dF
