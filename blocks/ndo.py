"""The nonlinear disturbance observer (NDO) of one level, Eqs. (9)-(25).

For level q, with a designed function ``P^q(xbar^q)`` and
``L^q = dP^q/dx^q``::

    Dhat^q = eta^q + P^q                                            # Eq. (9)
    deta^q/dt = -L^q eta^q - L^q (P^q + F^q + G^q x^{q+1})          # Eq. (10)

(``x^{n+1} := u``), so that ``Dtilde = D - Dhat`` obeys
``dDtilde/dt = dD/dt - L Dtilde`` (Eq. 28).  The block's inputs are
``x1[l] .. xq[l]`` and ``x{q+1}[l]`` (or ``u[k]`` at q = n), its state is
``eta{q}[l]``, its output ``Dhat{q}[l]``.  The equations are the
protocols' definition (`masndo.protocols.dsc`); this module holds the
design functions ``P`` (`LinearGain`, `NonlinearGain`) and `ndo_block`,
the observer generated on its own.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any, cast

import numpy as np
import numpy.typing as npt

from masndo.blocks.gains import as_matrix, as_vector
from masndo.errors import DimensionError

if TYPE_CHECKING:
    import control

    from masndo.models.base import CompiledModel

__all__ = ["LinearGain", "NonlinearGain", "ndo_block", "is_linear_gain"]


class LinearGain:
    """``P(xbar) = L x^q + p`` with a constant (m, m) ``L``.

    The observer design of `ndo_block` whose error dynamics (Eq. 28) are
    linear: ``dDtilde/dt = dD/dt - L Dtilde``.  ``L`` and ``p`` become
    gains of the protocol's definition (the block's parameters
    ``L{q}``, ``p{q}``).  ``L`` is not required to be positive definite.

    Parameters
    ----------
    L : array_like
        A scalar (times the identity), a length-m vector (a diagonal) or
        an (m, m) matrix.
    p : array_like, optional
        The constant term, a scalar (broadcast) or a length-m vector.
    m : int, optional
        The number of outputs; needed only when `L` is a scalar (else the
        length of `L`'s first axis).

    Attributes
    ----------
    m : int
        The number of outputs.
    L_matrix : ndarray
        ``L`` as an (m, m) float array.
    p : ndarray
        ``p`` as an (m,) float array.

    Raises
    ------
    masndo.errors.DimensionError
        If `L` is a scalar and `m` is not given, or if `L` or `p` is not
        numeric, not finite or not of a shape above.

    Examples
    --------
    >>> import numpy as np
    >>> from masndo.blocks import LinearGain
    >>> gain = LinearGain([1.0, 2.0], p=0.5)
    >>> gain
    LinearGain(L=[[1.0, 0.0], [0.0, 2.0]], p=[0.5, 0.5])
    >>> gain.P(np.array([9.0, 9.0, 1.0, 1.0]))     # x^1 = 9, x^2 = 1
    array([1.5, 2.5])
    >>> LinearGain(5.0, m=2).L_matrix
    array([[5., 0.],
           [0., 5.]])
    """

    def __init__(self, L: npt.ArrayLike, p: npt.ArrayLike = 0.0,
                 m: int | None = None) -> None:
        L = np.asarray(L, dtype=float)
        m = m if m is not None else (L.shape[0] if L.ndim else None)
        if m is None:
            raise DimensionError("LinearGain: give `m` when `L` is a "
                                 "scalar")
        self.m = m
        self.L_matrix = as_matrix(L, m, "L", positive_definite=False)
        self.p = as_vector(p, m, "p")

    def P(self, xbar: np.ndarray) -> np.ndarray:
        """``P(xbar)``: ``xbar`` holds levels 1..q, the last m are x^q."""
        return self.L_matrix @ xbar[-self.m:] + self.p

    def L(self, xbar: np.ndarray) -> np.ndarray:
        """``dP/dx^q``, shape (m, m)."""
        return self.L_matrix

    def __repr__(self) -> str:
        return f"LinearGain(L={self.L_matrix.tolist()}, p={self.p.tolist()})"


class NonlinearGain:
    """A general ``P`` with its Jacobian ``L = dP/dx^q``.

    The block `ndo_block` generates for it calls the callables (once per
    argument, not once per entry) and is linearised by complex step, so
    they should accept complex arrays (numpy functions do).  Nothing is
    checked here: a callable's result is reshaped to (m,) or (m, m) when
    it is evaluated.

    Parameters
    ----------
    P : callable
        ``P(xbar) -> array`` of shape (m,), ``xbar`` of shape (q*m,).
    L : callable
        ``L(xbar) -> array`` of shape (m, m), the Jacobian of ``P`` with
        respect to the last m entries of ``xbar`` (that is, x^q).
    m : int
        The number of outputs.

    Raises
    ------
    ValueError
        `P`, `L`: if the callable's result cannot be reshaped to (m,)
        (`P`) or (m, m) (`L`); so also when a block `ndo_block` made for
        it is evaluated on a model whose m is not `m`.

    Examples
    --------
    A saturating design ``P = 5 tanh(x^q)``, per component:

    >>> import numpy as np
    >>> from masndo.blocks import NonlinearGain
    >>> gain = NonlinearGain(lambda xb: 5 * np.tanh(xb[-2:]),
    ...                      lambda xb: np.diag(5 / np.cosh(xb[-2:]) ** 2),
    ...                      m=2)
    >>> print(np.round(gain.P(np.array([0.0, 0.0, 1.0, -1.0])), 3))
    [ 3.808 -3.808]
    >>> gain.L(np.zeros(4))
    array([[5., 0.],
           [0., 5.]])
    """

    def __init__(self, P: Callable[[np.ndarray], npt.ArrayLike],
                 L: Callable[[np.ndarray], npt.ArrayLike], m: int) -> None:
        self.m = m
        self._P, self._L = P, L

    def P(self, xbar: np.ndarray) -> np.ndarray:
        """``P(xbar)``, shape (m,): the user's callable, as floats unless
        its result is complex."""
        return _real_unless_complex(self._P(xbar)).reshape(self.m)

    def L(self, xbar: np.ndarray) -> np.ndarray:
        """``dP/dx^q``, shape (m, m): the user's callable, as floats
        unless its result is complex."""
        return _real_unless_complex(self._L(xbar)).reshape(self.m, self.m)


def is_linear_gain(gain: Any) -> bool:
    """Whether observer design `gain` is linear (``P = L x^q + p``, a
    `LinearGain` or any design with an ``L_matrix``): its ``L`` and ``p``
    are then gains of the protocol's definition; a `NonlinearGain` (user
    callables) is not."""
    return hasattr(gain, "L_matrix")


def _real_unless_complex(value: npt.ArrayLike) -> np.ndarray:
    """A float array, or a complex one for complex arguments (the
    complex-step Jacobians of `masndo.analysis.linearize`)."""
    out = np.asarray(value)
    return out if np.iscomplexobj(out) else out.astype(float, copy=False)


def ndo_block(compiled_model: CompiledModel, q: int,
              gain: LinearGain | NonlinearGain, name: str | None = None
              ) -> control.NonlinearIOSystem:
    """The level-q NDO of an agent whose model is `compiled_model` (a
    `CompiledModel`), with design function `gain` (`LinearGain` or
    `NonlinearGain`): generated from the protocols' observer definition
    (`masndo.protocols.DSCProtocol.observer`, `masndo.blocks.generated`).

    Inputs ``x1[l] .. xq[l]`` and ``x{q+1}[l]`` (``u[k]`` at q = n);
    state ``eta{q}[l]``; output ``Dhat{q}[l]`` (module docstring).  The
    initial estimate is zero.  Its python-control parameters are the
    model's and, for a `LinearGain`, ``_L{q}`` and ``_p{q}`` (the agent
    prefix is empty).

    Parameters
    ----------
    compiled_model : CompiledModel
        The agent's model at its parameter values (the block's defaults).
    q : int
        The level, 1..n.
    gain : LinearGain or NonlinearGain
        The design function ``P`` (any object with an ``L_matrix`` and a
        ``p`` counts as linear).
    name : str, optional
        The system's name (``ndo{q}`` by default).

    Returns
    -------
    control.NonlinearIOSystem

    Raises
    ------
    masndo.errors.DimensionError
        If the model has no level `q` (q not in 1..n), or a `LinearGain`'s
        ``L`` or ``p`` is not of the model's m (every problem at once).
    masndo.errors.ProtocolError
        If a parameter of the model has the name of a gain of the
        protocol's definition (``C1``, ``L1``, ...; the definition is
        refused).

    Examples
    --------
    >>> import numpy as np
    >>> from masndo.blocks import LinearGain, ndo_block
    >>> from masndo.models import get_model
    >>> cm = get_model("paper").compile()
    >>> ndo = ndo_block(cm, 1, LinearGain(5.0, m=2))
    >>> ndo.input_labels
    ['x1[0]', 'x1[1]', 'x2[0]', 'x2[1]']
    >>> ndo.state_labels, ndo.output_labels
    (['eta1[0]', 'eta1[1]'], ['Dhat1[0]', 'Dhat1[1]'])
    >>> x = np.array([0.5, 1.0, 0.2, 0.3])
    >>> ndo.output(0.0, np.zeros(2), x)       # Dhat = eta + L x^1
    array([2.5, 5. ])
    """
    from masndo.blocks.generated import standalone_block
    m = compiled_model.m
    if is_linear_gain(gain):
        linear = cast(LinearGain, gain)     # has an L_matrix and a p
        return standalone_block("corrected", compiled_model, f"ndo{q}",
                                {f"L{q}": linear.L_matrix, f"p{q}": linear.p,
                                 f"Dhat0{q}": np.zeros(m)},
                                name=name or f"ndo{q}")
    return standalone_block("corrected", compiled_model, f"ndo{q}",
                            {f"Dhat0{q}": np.zeros(m)},
                            name=name or f"ndo{q}", ndo_gain=(q, gain))
