"""Two single-link flexible-joint arms, one per output channel, n = 4.

Spong's model of a link driven through an elastic joint (M. W. Spong,
"Modeling and control of elastic joint robots", ASME J. Dyn. Syst. Meas.
Control 109(4), 1987), here the single-link case with a viscous damping
``B`` on the rotor, once per channel l = 0, 1 with its own parameters::

    I q1ddot + MgL sin q1 + K (q1 - q2) = -bl q1dot
    J q2ddot + B q2dot - K (q1 - q2) = u

``q1`` is the link angle, ``q2`` the motor (rotor) angle, ``K`` the joint
stiffness, ``I`` and ``J`` the link and rotor inertias, ``B`` the rotor's
viscous damping, ``MgL`` the link's gravity moment and ``u`` the motor
torque.  The two channels are not coupled.

Strict-feedback form, m = s = 2, with per channel ``x^1 = q1`` (link
angles), ``x^2 = q1dot`` (link rates), ``x^3 = q2`` (motor angles),
``x^4 = q2dot`` (motor rates), diagonal over the channels::

    F^1 = 0,                              G^1 = I
    F^2 = -(MgL/I) sin x^1 - (K/I) x^1,   G^2 = diag(K/I)
    F^3 = 0,                              G^3 = I
    F^4 = (K/J)(x^1 - x^3) - (B/J) x^4,   G^4 = diag(1/J)

so ``dx^2/dt = -(MgL/I) sin x^1 - (K/I) x^1 + (K/I) x^3``: the motor angle
is the virtual input of the link.  Model uncertainty: the nominal model has
no link-side friction; the plant has viscous link friction ``bl q1dot``, so
``DeltaF^2 = -(bl/I) x^2`` and the other levels have none.

Parameters carry the channel as a suffix (``I_0``, ``K_1``, ...).  The
defaults (SI) are a light link on a moderately stiff joint; channel 1 is
somewhat lighter and stiffer than channel 0 so that the channels differ.
"""

from collections.abc import Sequence
from typing import Any

import sympy as sp

from masndo.models.base import StrictFeedbackModel

__all__ = ["FlexibleJoints"]

#: Per-channel defaults: link inertia I (kg m^2), rotor inertia J (kg m^2),
#: stiffness K (N m/rad), rotor damping B (N m s/rad), gravity moment MgL
#: (N m) and unmodelled link friction bl (N m s/rad).
_DEFAULTS = ({"Il": 1.0, "Jm": 0.5, "K": 20.0, "Bm": 0.5, "MgL": 5.0,
              "bl": 0.2},
             {"Il": 0.8, "Jm": 0.4, "K": 25.0, "Bm": 0.4, "MgL": 4.0,
              "bl": 0.2})


class FlexibleJoints(StrictFeedbackModel):
    """Two Spong flexible-joint links, one per channel: n = 4, m = s = 2.

    Per channel ``x = (q1, q1dot, q2, q2dot)`` (link angle and rate,
    motor angle and rate); the channels are not coupled, and their
    parameters carry the channel as a suffix (``K_0``, ``K_1``, ...).
    The unmodelled link friction ``bl q1dot`` is the model's uncertainty
    ``DeltaF^2`` (the module docstring has the equations).  Registered
    as ``"flexible_joint"`` (`masndo.models.get_model`).

    Raises
    ------
    masndo.errors.ModelError
        `compile`, `parameter_values`: if `params` names a parameter the
        model does not have (its parameters are `parameters`) or gives a
        value that is not finite.
    ValueError
        `compile`, `parameter_values`: if a value of `params` is not a
        number (``{"Il_0": "x"}``).

    Examples
    --------
    >>> import numpy as np
    >>> from masndo.models import FlexibleJoints
    >>> model = FlexibleJoints()
    >>> model
    <FlexibleJoints 'flexible_joint': n=4, m=2, s=2>
    >>> model.parameters["K_0"], model.parameters["K_1"]
    (20.0, 25.0)
    >>> cm = model.compile()
    >>> x = np.array([0.1, 0.2, 0.0, 0.0, 0.3, 0.3, 0.0, 0.0])
    >>> print(np.round(cm.rhs(x, np.zeros(2), np.zeros(8)), 3))
    [ 0.     0.     3.501  2.132  0.     0.    -8.    -6.25 ]
    """

    name = "flexible_joint"
    n, m, s = 4, 2, 2
    description = ("two Spong (1987) flexible-joint links, one per "
                   "channel, x = (q1, q1dot, q2, q2dot)")
    citation = ("Spong M.W., Modeling and control of elastic joint robots, "
                "ASME J. Dyn. Syst. Meas. Control 109(4), 1987")
    parameters = {f"{k}_{l}": v for l, d in enumerate(_DEFAULTS)
                  for k, v in d.items()}

    def equations(self, x: list[Any], p: dict[str, Any]
                  ) -> tuple[Sequence[Any], Sequence[Any],
                             Sequence[Any] | None]:
        """Return ``(F, G, DeltaF)`` of the two joints (see the module
        docstring)."""
        x1, x2, x3, x4 = x
        P = [{k: p[f"{k}_{l}"] for k in _DEFAULTS[0]} for l in range(2)]
        F2 = sp.Matrix([-(c["MgL"] / c["Il"]) * sp.sin(x1[l])
                        - (c["K"] / c["Il"]) * x1[l]
                        for l, c in enumerate(P)])
        F4 = sp.Matrix([(c["K"] / c["Jm"]) * (x1[l] - x3[l])
                        - (c["Bm"] / c["Jm"]) * x4[l]
                        for l, c in enumerate(P)])
        G2 = sp.diag(*[c["K"] / c["Il"] for c in P])
        G4 = sp.diag(*[1 / c["Jm"] for c in P])
        dF2 = sp.Matrix([-(c["bl"] / c["Il"]) * x2[l]
                         for l, c in enumerate(P)])
        zero, eye = sp.zeros(2, 1), sp.eye(2)
        return ([zero, F2, zero, F4], [eye, G2, eye, G4],
                [zero, dF2, zero, zero])
