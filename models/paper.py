"""The follower of the paper's simulation (Section 3).

Jin, Chen, Li, Shi, "Distributed Cooperative Anti-Disturbance Control for
High-Order MIMO Nonlinear Multi-Agent Systems", J. Shanghai Jiao Tong Univ.
(Sci.), 2023, Section 3.  n = 2, m = s = 2, with (subscripts: component)::

    F^1 = [x^1_1 sin x^1_1,  x^1_2]^T,                        G^1 = I
    F^2 = [c x^1_1 x^2_1 / ((x^1_1)^2 + 1),
           x^2_2 cos(x^1_1) sin(x^2_1)]^T,                    G^2 = I

The first component of F^2 is garbled in the OCR'd text ("0.1 x x / x + 1");
``c x^1_1 x^2_1 / ((x^1_1)^2 + 1)`` with ``c = 0.1`` is this project's smooth
reading (see ``docs/theory.md``).  The paper's compound
disturbances of Table 1 are functions of time only, so the model has no
uncertainty (DeltaF = 0) and they enter as external disturbances d^q(t).
"""

from collections.abc import Sequence
from typing import Any

import sympy as sp

from masndo.models.base import StrictFeedbackModel

__all__ = ["PaperFollower"]


class PaperFollower(StrictFeedbackModel):
    """The paper's second-order MIMO follower (Section 3).

    n = 2, m = s = 2, ``G^1 = G^2 = I``, one parameter ``c`` (default
    0.1), no model uncertainty (``DeltaF = 0``): the paper's compound
    disturbances enter as external disturbances ``d^q(t)``.  The
    equations are in the module docstring.  Registered as ``"paper"``
    (`masndo.models.get_model`).

    Raises
    ------
    masndo.errors.ModelError
        `compile`, `parameter_values`: if `params` names a parameter the
        model does not have (its parameters are `parameters`) or gives a
        value that is not finite.
    ValueError
        `compile`, `parameter_values`: if a value of `params` is not a
        number (``{"c": "x"}``).

    Examples
    --------
    >>> import numpy as np
    >>> from masndo.models import PaperFollower
    >>> model = PaperFollower()
    >>> model
    <PaperFollower 'paper': n=2, m=2, s=2>
    >>> model.parameters
    {'c': 0.1}
    >>> cm = model.compile()
    >>> print(np.round(cm.F(2, np.array([0.5, 1.0, 0.2, 0.3])), 4))
    [0.008  0.0523]
    """

    name = "paper"
    n, m, s = 2, 2, 2
    description = ("the paper's follower (Section 3): n=2, m=s=2, "
                   "G^1 = G^2 = I")
    citation = ("Jin F., Chen L., Li T., Shi T., J. Shanghai Jiao Tong Univ. "
                "(Sci.), 2023, Section 3")
    parameters = {"c": 0.1}

    def equations(self, x: list[Any], p: dict[str, Any]
                  ) -> tuple[Sequence[Any], Sequence[Any],
                             Sequence[Any] | None]:
        x1, x2 = x
        F1 = sp.Matrix([x1[0] * sp.sin(x1[0]), x1[1]])
        F2 = sp.Matrix([p["c"] * x1[0] * x2[0] / (x1[0] ** 2 + 1),
                        x2[1] * sp.cos(x1[0]) * sp.sin(x2[0])])
        return [F1, F2], [sp.eye(2), sp.eye(2)], None
