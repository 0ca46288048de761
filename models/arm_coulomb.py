"""The two-link arm of `masndo.models.arm` with Coulomb joint friction.

The plant of `TwoLinkArmWithMotors` (Spong, Hutchinson and Vidyasagar's
two-link planar arm driven through DC-motor armature dynamics, n = 3,
``x = (q, qdot, i)``) with, on top of its viscous joint friction, the
Coulomb (dry) friction torque of the classic static friction model
(Olsson, Astrom, Canudas de Wit, Gafvert and Lischinsky, "Friction models
and friction compensation", European Journal of Control 4(3), 1998,
section 2: ``F = Fc sign(v) + Fv v``), per joint::

    M(q) qddot + C(q, qdot) qdot + g(q) = Kt i - fv qdot - fc sign(qdot)

The nominal model (``F``, ``G``), which the observers and laws use, is the
arm's, without any friction; both friction terms are the model's
uncertainty::

    DeltaF^2 = -M(q)^{-1} (fv qdot + fc sign(qdot)),  DeltaF^1 = DeltaF^3 = 0

so the NDO of level 2 estimates the friction (the jump at every velocity
reversal included).  ``sign(qdot_l)`` makes the right-hand side
discontinuous across ``qdot_l = 0``: the model has two event indicators,
``z_l = qdot_l`` (the hybrid form of `masndo.models.events`), and is
simulated by the event-aware drivers, not by the fused path.

A joint of this model cannot come to rest.  This is Coulomb friction
without stiction: there is no sticking mode, only the two signs of
``qdot_l`` (and ``sign(0) = 0`` where a joint starts exactly at rest).  A
joint whose velocity reaches zero while the torque that drives it there
is smaller than ``fc`` would stick in reality; here the friction
reverses with the velocity and pushes it back through zero, over and
over, with almost no time passing (chattering).  The event-aware drivers
refuse such a run with a `masndo.errors.SimulationError` ("events chatter
in ...", the rule of `masndo.events.ChatterGuard`) at the time the joint
would stick; nothing is simulated past it.  So a run of this model must
keep every joint moving, through its reversals only:

- rule of thumb for ``fc``: a joint passes cleanly through ``qdot_l = 0``
  only if the acceleration the rest of the loop gives it there exceeds
  the friction's, ``fc (M^-1)_ll``; in a tracking loop keep the jump the
  friction makes at a reversal, ``2 fc (M^-1)_ll``, well below the
  reference's acceleration at its reversals (``A w^2`` for ``A sin(w t)``).
  The elbow's effective inertia is small (``(M^-1)_22`` is about 13.7
  kg^-1 m^-2 at ``q2 = 0``, 5.9 at ``q2 = 1`` rad), so at the default
  ``fc = 0.05`` N m its jump is about 1.4 rad/s^2, and a slow reversal,
  or a larger ``fc``, makes it stick;
- a set point (the joints coming to rest), or any motion in which a
  joint stops with less than ``fc`` driving it, is refused: for those use
  the frictionless `TwoLinkArmWithMotors`, ``fc = 0`` here (the events
  remain, with no friction torque to switch), or a model with a smooth
  friction (e.g. ``fc * tanh(qdot / v_s)``, which has no events).

Parameters: those of `TwoLinkArmWithMotors` (same defaults) and ``fc``, the
Coulomb friction torque, the same on both joints (default 0.05 N m).
"""

from collections.abc import Sequence
from typing import Any

import sympy as sp

from masndo.models.arm import TwoLinkArmWithMotors, _rigid_body_terms

__all__ = ["TwoLinkArmCoulomb"]


class TwoLinkArmCoulomb(TwoLinkArmWithMotors):
    """Two-link arm with armature dynamics and Coulomb joint friction:
    n = 3, m = s = 2, two event indicators ``qdot_l``.

    The plant of `TwoLinkArmWithMotors` with ``fc sign(qdot)`` added to
    its viscous friction in ``DeltaF^2``; parameters: the arm's and
    ``fc`` (default 0.05 N m).  A run must keep every joint moving: a
    joint that would stick makes the event-aware drivers refuse the run
    (the module docstring explains why and gives a rule of thumb for
    ``fc``).  Registered as ``"arm_coulomb"``
    (`masndo.models.get_model`).

    Raises
    ------
    masndo.errors.ModelError
        `compile`, `parameter_values`: if `params` names a parameter the
        model does not have (its parameters are `parameters`) or gives a
        value that is not finite.
    ValueError
        `compile`, `parameter_values`: if a value of `params` is not a
        number (``{"fc": "x"}``).

    Examples
    --------
    >>> import numpy as np
    >>> from masndo.models import TwoLinkArmCoulomb
    >>> model = TwoLinkArmCoulomb()
    >>> model.has_events, model.parameters["fc"]
    (True, 0.05)
    >>> cm = model.compile()
    >>> cm.n_indicators
    2
    >>> xbar = np.array([0.0, 0.0, 1.0, -1.0])     # (q, qdot)
    >>> print(cm.modes_at(np.r_[xbar, 0.0, 0.0]))
    [ 1. -1.]
    >>> print(np.round(cm.DeltaF(2, xbar), 3))
    [-3.3  9.9]
    """

    name = "arm_coulomb"
    description = ("two-link planar arm with DC-motor armature dynamics "
                   "and Coulomb joint friction fc sign(qdot) (events)")
    citation = (TwoLinkArmWithMotors.citation + "; Olsson H., Astrom K.J., "
                "Canudas de Wit C., Gafvert M., Lischinsky P., Friction "
                "models and friction compensation, Eur. J. Control 4(3), "
                "1998")
    parameters = {**TwoLinkArmWithMotors.parameters,
                  "fc": 0.05}  # Coulomb joint friction torque (N m)

    def equations(self, x: list[Any], p: dict[str, Any]
                  ) -> tuple[Sequence[Any], Sequence[Any],
                             Sequence[Any] | None]:
        """Return ``(F, G, DeltaF)``: the arm's, with the Coulomb torque
        added to ``DeltaF^2`` (see the module docstring)."""
        F, G, _ = super().equations(x, p)
        q, qd, _ = x
        M, _, _ = _rigid_body_terms(q, qd, p)
        friction = p["fv"] * qd + p["fc"] * qd.applyfunc(sp.sign)
        dF = [sp.zeros(2, 1), -M.inv() * friction, sp.zeros(2, 1)]
        return F, G, dF
