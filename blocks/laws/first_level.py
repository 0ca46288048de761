"""The level-1 laws of the two protocols and the corrected protocol's
message, generated on their own from the protocols' definitions
(`masndo.protocols.shipped`: ``Corrected.first_level``, ``message``,
``Paper.first_level``).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING

import numpy.typing as npt

if TYPE_CHECKING:
    import control

    from masndo.models.base import CompiledModel

__all__ = ["corrected_first_law", "paper_first_law", "velocity_message"]


def velocity_message(compiled_model: CompiledModel, name: str = "message"
                     ) -> control.NonlinearIOSystem:
    """What agent j sends its neighbours besides x1, ``v``.

    ``v = F^1 + G^1 x^2 + Dhat^1``.

    Inputs ``x1``, ``x2``, ``Dhat1``; output ``v``; no states.

    Parameters
    ----------
    compiled_model : CompiledModel
        The agent's model at its parameter values (the block's defaults).
    name : str, optional
        The system's name.

    Returns
    -------
    control.NonlinearIOSystem

    Raises
    ------
    masndo.errors.ProtocolError
        If a parameter of the model has the name of a gain of the
        ``corrected`` protocol's definition (``C1``, ``L1``, ...).

    Examples
    --------
    >>> import numpy as np
    >>> from masndo.blocks import velocity_message
    >>> from masndo.models import get_model
    >>> msg = velocity_message(get_model("paper").compile())
    >>> msg.input_labels
    ['x1[0]', 'x1[1]', 'x2[0]', 'x2[1]', 'Dhat1[0]', 'Dhat1[1]']
    >>> u = np.array([0.5, 1.0, 0.2, 0.3, 0.1, 0.1])
    >>> print(np.round(msg.output(0.0, [], u), 4))
    [0.5397 1.4   ]
    """
    from masndo.blocks.generated import standalone_block
    return standalone_block("corrected", compiled_model, "message", {},
                            name=name)


def corrected_first_law(compiled_model: CompiledModel, C1: npt.ArrayLike,
                        neighbours: Mapping[str, float], h: float,
                        name: str = "law1") -> control.NonlinearIOSystem:
    """Level-1 law of the ``corrected`` protocol.

    Inputs ``x1``, ``Dhat1``, ``z1``, each neighbour's ``<j>__v`` and, if
    ``h > 0``, ``dyr``; outputs ``alpha1`` and ``c1``.  ``neighbours`` maps
    neighbour names to weights a_ij; ``C1`` is an (m, m) gain.  No
    states.

    Parameters
    ----------
    compiled_model : CompiledModel
        The agent's model at its parameter values (the block's defaults).
    C1 : array_like
        The (m, m) gain, symmetric positive definite (a scalar is taken
        as that many times the identity).  It is checked when the block
        is evaluated (a `masndo.errors.SettingsError` then), not here.
    neighbours : mapping of str to float
        ``{neighbour's agent name: a_ij}``; the ``<j>__v`` inputs follow
        its order.
    h : float
        The pinning weight (0 for an agent the leader does not pin).
    name : str, optional
        The system's name.

    Returns
    -------
    control.NonlinearIOSystem

    Raises
    ------
    masndo.errors.DimensionError
        Listing every problem at once: `C1` not numeric or not a scalar,
        a length-m vector or an (m, m) matrix; a neighbour's name not a
        non-empty str or its weight not a finite number > 0; `h` not a
        finite number >= 0.
    masndo.errors.ProtocolError
        If a parameter of the model has the name of a gain of the
        ``corrected`` protocol's definition (``C1``, ``L1``, ...).

    Examples
    --------
    >>> import numpy as np
    >>> from masndo.blocks import corrected_first_law
    >>> from masndo.models import get_model
    >>> cm = get_model("paper").compile()
    >>> law = corrected_first_law(cm, np.eye(2), {"A2": 1.0}, 1.0)
    >>> law.input_labels[6:]
    ['A2__v[0]', 'A2__v[1]', 'dyr[0]', 'dyr[1]']
    >>> law.output_labels
    ['alpha1[0]', 'alpha1[1]', 'c1[0]', 'c1[1]']
    """
    from masndo.blocks.generated import standalone_block
    return standalone_block("corrected", compiled_model, "law1", {"C1": C1},
                            neighbours=neighbours, h=h, name=name)


def paper_first_law(compiled_model: CompiledModel, C1: npt.ArrayLike,
                    h: float, name: str = "law1"
                    ) -> control.NonlinearIOSystem:
    """Level-1 law of the ``paper`` protocol (paper equation 11, printed).

    Inputs ``x1``, ``Dhat1``, ``z1`` and, if ``h > 0``, ``yr``; outputs
    ``alpha1`` and ``c1``.  No states.

    Parameters
    ----------
    compiled_model : CompiledModel
        The agent's model at its parameter values (the block's defaults).
    C1 : array_like
        The (m, m) gain, symmetric positive definite (a scalar is taken
        as that many times the identity).  It is checked when the block
        is evaluated (a `masndo.errors.SettingsError` then), not here.
    h : float
        The pinning weight (0 for an agent the leader does not pin).
    name : str, optional
        The system's name.

    Returns
    -------
    control.NonlinearIOSystem

    Raises
    ------
    masndo.errors.DimensionError
        Listing every problem at once: `C1` not numeric or not a scalar,
        a length-m vector or an (m, m) matrix; `h` not a finite number
        >= 0.
    masndo.errors.ProtocolError
        If a parameter of the model has the name of a gain of the
        ``paper`` protocol's definition (``C1``, ``L1``, ...).

    Examples
    --------
    >>> import numpy as np
    >>> from masndo.blocks import paper_first_law
    >>> from masndo.models import get_model
    >>> cm = get_model("paper").compile()
    >>> paper_first_law(cm, np.eye(2), 1.0).input_labels
    ['x1[0]', 'x1[1]', 'Dhat1[0]', 'Dhat1[1]', 'z1[0]', 'z1[1]',
     'yr[0]', 'yr[1]']
    >>> paper_first_law(cm, np.eye(2), 0.0).input_labels     # not pinned
    ['x1[0]', 'x1[1]', 'Dhat1[0]', 'Dhat1[1]', 'z1[0]', 'z1[1]']
    """
    from masndo.blocks.generated import standalone_block
    return standalone_block("paper", compiled_model, "law1", {"C1": C1},
                            h=h, name=name)
