"""A planar point vehicle with three fixed thrusters: s = 3 > m = 2, n = 2.

A rigid body that translates in the horizontal plane at a fixed heading
(the yaw degree of freedom is left out, so this is the translational part of
a 3-DOF horizontal-plane craft), pushed by three fixed thrusters whose
forces are mapped to the body force through a thrust configuration
(allocation) matrix, in the form ``tau = T K u`` of T. I. Fossen, *Handbook
of Marine Craft Hydrodynamics and Motion Control*, Wiley, 2011 (its
treatment of thrust configuration matrices and control allocation)::

    mv vdot = -dl v - dc v^3 + T K u,   pdot = v
    T = [[cos th1, cos th2, cos th3],
         [sin th1, sin th2, sin th3]],  K = diag(k1, k2, k3)

``p`` is the position (m), ``v`` the velocity (m/s), ``th_k`` the direction
of thruster k, ``k_k`` its force per unit command, ``dl`` the linear damping,
``u`` the three thruster commands.  ``v^3`` is taken component by component.

Strict-feedback form, m = 2, s = 3, with ``x^1 = p``, ``x^2 = v``::

    F^1 = 0,             G^1 = I
    F^2 = -(dl/mv) v,    G^2 = T K / mv          (2 x 3, full row rank)

so the final law uses ``(G^2)^+ = G^T (G G^T)^{-1}``, which is Fossen's
unconstrained least-squares allocation with unit weights.  Model
uncertainty: the nominal model has only the linear damping; the plant also
has a cubic damping ``dc v^3`` (a smooth stand-in for the quadratic
``|v| v`` drag of marine craft, which is not differentiable at rest), so
``DeltaF^2 = -(dc/mv) v^3`` and ``DeltaF^1 = 0``.

Defaults: a 5 kg vehicle, thrusters at 90, 210 and 330 degrees with unequal
force coefficients 1.0, 0.8 and 1.2 N per unit command.
"""

import math
from collections.abc import Sequence
from typing import Any

import sympy as sp

from masndo.models.base import StrictFeedbackModel

__all__ = ["ThreeThrusterVehicle"]


class ThreeThrusterVehicle(StrictFeedbackModel):
    """Planar point vehicle with three thrusters: n = 2, m = 2, s = 3.

    ``x = (p, v)`` (position, velocity); ``G^2 = T K / mv`` is 2 x 3, so
    the final law uses its right inverse ``G^T (G G^T)^{-1}``
    (`CompiledModel.solve_G`).  The unmodelled cubic damping is the
    model's uncertainty ``DeltaF^2`` (the module docstring has the
    equations and the defaults).  Registered as ``"overactuated"``
    (`masndo.models.get_model`).

    Raises
    ------
    masndo.errors.ModelError
        `compile`, `parameter_values`: if `params` names a parameter the
        model does not have (its parameters are `parameters`) or gives a
        value that is not finite.
    ValueError
        `compile`, `parameter_values`: if a value of `params` is not a
        number (``{"mv": "x"}``).

    Examples
    --------
    The thruster commands that give a unit acceleration along the first
    axis:

    >>> import numpy as np
    >>> from masndo.models import ThreeThrusterVehicle
    >>> model = ThreeThrusterVehicle()
    >>> model
    <ThreeThrusterVehicle 'overactuated': n=2, m=2, s=3>
    >>> cm = model.compile()
    >>> print(np.round(cm.G(2, np.zeros(4)), 3))
    [[ 0.    -0.139  0.208]
     [ 0.2   -0.08  -0.12 ]]
    >>> u = cm.solve_G(2, np.zeros(4), np.array([1.0, 0.0]))
    >>> print(np.round(u, 3))
    [ 0.769 -2.647  3.047]
    """

    name = "overactuated"
    n, m, s = 2, 2, 3
    description = ("planar vehicle, three fixed thrusters through a 2x3 "
                   "allocation matrix (s > m: uses G^+)")
    citation = ("Fossen T.I., Handbook of Marine Craft Hydrodynamics and "
                "Motion Control, Wiley, 2011 (thrust configuration matrix, "
                "control allocation)")
    parameters = {
        "mv": 5.0,                    # mass (kg)
        "dl": 1.0,                    # linear damping (N s/m)
        "dc": 2.0,                    # unmodelled cubic damping (N s^3/m^3)
        "th1": math.pi / 2,           # thruster directions (rad)
        "th2": 7 * math.pi / 6,
        "th3": 11 * math.pi / 6,
        "k1": 1.0,                    # force per unit command (N)
        "k2": 0.8,
        "k3": 1.2,
    }

    def equations(self, x: list[Any], p: dict[str, Any]
                  ) -> tuple[Sequence[Any], Sequence[Any],
                             Sequence[Any] | None]:
        """Return ``(F, G, DeltaF)`` of the vehicle (see the module
        docstring)."""
        _, v = x
        th = [p["th1"], p["th2"], p["th3"]]
        T = sp.Matrix([[sp.cos(a) for a in th], [sp.sin(a) for a in th]])
        K = sp.diag(p["k1"], p["k2"], p["k3"])
        F = [sp.zeros(2, 1), -(p["dl"] / p["mv"]) * v]
        G = [sp.eye(2), T * K / p["mv"]]
        dF = [sp.zeros(2, 1), -(p["dc"] / p["mv"]) * v.applyfunc(
            lambda c: c ** 3)]
        return F, G, dF
