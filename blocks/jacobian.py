"""Jacobians of blocks: ``A = df/dx, B = df/du, C = dh/dx, D = dh/du``.

Each block of the loop is linearised the most exact way it offers, and the
way is reported (`block_jacobian` returns it as `method`):

``"exact"``
    Closed form: a `control.StateSpace` (its own matrices), or a block with
    a ``jacobian(t, x, u)`` attribute (the plant's, from the model's SymPy
    definition; see `set_jacobian`).
``"directional-derivative"``
    An FMU plant (`masndo.fmu.FMUPlant`) whose FMU provides
    ``fmi2GetDirectionalDerivative``.
``"complex-step"``
    Blocks whose functions are written in numpy for real or complex
    arguments (the NDOs, the laws and the neighbour message; marked by
    `mark_complex_step`): ``df/dv_j = Im f(v + i h e_j) / h`` with
    ``h = 1e-20``.  It differentiates the block's own code with no
    subtraction, so the result is exact to rounding (Squire and Trapp,
    SIAM Review 40, 1998).  Such a block still runs user code (its model's
    functions, a `NonlinearGain`), where ``abs`` would give a wrong complex
    step silently: its first complex-step Jacobian is checked against
    central differences, and a block that fails (or does not accept
    complex arguments) falls back to central differences.
``"central-difference"``
    Any other block (a user's own): ``(f(v + h_j e_j) - f(v - h_j e_j)) /
    (2 h_j)`` with the scaled step ``h_j = eps**(1/3) * max(1, |v_j|)``, as
    scipy's ``approx_derivative`` chooses for a 3-point scheme.

A block that is not marked is tried by complex step too, and its complex-
step Jacobian is used (and reported) only where it agrees with the central
differences to 1e-6 relative: code such as ``abs`` or ``np.real`` gives a
wrong complex-step derivative without any error, which the comparison
catches.  So a linear block written in numpy (``control.nlsys(ss)``, say)
comes back with its own matrices to rounding.
"""

import warnings

import numpy as np
import control as ct

from masndo.errors import SettingsError
from masndo import control_adapter as _ct

__all__ = ["block_jacobian", "mark_complex_step", "set_jacobian",
           "jacobian_method", "central_difference_jacobian", "METHODS"]

METHODS = ("exact", "directional-derivative", "complex-step",
           "central-difference")

_COMPLEX_STEP = 1e-20
_CD_SCALE = np.finfo(float).eps ** (1.0 / 3.0)
_AGREE = 1e-6          # complex step accepted for an unmarked block


def mark_complex_step(sys):
    """Mark `sys` as linearisable by complex step (its update and output
    functions accept complex arguments); returns `sys`.  The mark is kept
    in `masndo.control_adapter.facts`, not on the block."""
    _ct.facts(sys)["jacobian_method"] = "complex-step"
    return sys


def set_jacobian(sys, jacobian):
    """Give `sys` a closed-form Jacobian ``jacobian(t, x, u) -> (A, B, C,
    D)``; returns `sys`.  Kept in `masndo.control_adapter.facts`."""
    known = _ct.facts(sys)
    known["jacobian"] = jacobian
    known["jacobian_method"] = "exact"
    return sys


def jacobian_method(sys):
    """How `sys` was declared linearisable (``"exact"``,
    ``"complex-step"``, ``"central-difference"`` once its complex step
    failed its check), or None for a block masndo does not know."""
    return _ct.fact(sys, "jacobian_method", inherited=True)


def block_jacobian(sys, t, x, u, method="auto"):
    """``(A, B, C, D, method)`` of block `sys` at ``(t, x, u)``.

    Parameters
    ----------
    sys : control.InputOutputSystem
    t : float
    x, u : array_like
        State (nstates,) and input (ninputs,).
    method : {'auto', 'central-difference'}
        'auto' takes the block's most exact way (module docstring);
        'central-difference' forces the fallback (for checks).
    """
    x = np.asarray(x, dtype=float).reshape(sys.nstates)
    u = np.asarray(u, dtype=float).reshape(sys.ninputs)
    if method == "central-difference":
        return (*central_difference_jacobian(sys, t, x, u),
                "central-difference")
    if method != "auto":
        raise SettingsError(f"`method` must be 'auto' or "
                            f"'central-difference', not {method!r}")
    if isinstance(sys, ct.StateSpace):
        return (np.asarray(sys.A, float), np.asarray(sys.B, float),
                np.asarray(sys.C, float), np.asarray(sys.D, float), "exact")
    if sys.nstates == 0 and sys.ninputs == 0:
        return (*_empty(sys), "exact")
    closed_form = _ct.fact(sys, "jacobian")
    if callable(closed_form):
        A, B, C, D = closed_form(t, x, u)
        return A, B, C, D, "exact"
    if callable(getattr(sys, "jacobians", None)) and \
            getattr(sys, "provides_directional_derivative", False):
        J = sys.jacobians(t, x, u)           # masndo.fmu.FMUPlant
        if J is not None:
            return (*J, "directional-derivative")
    J = _complex_step(sys, t, x, u)
    known = _ct.facts(sys)
    marked = jacobian_method(sys) == "complex-step"
    if marked and J is not None and known.get("complex_step_checked"):
        return (*J, "complex-step")
    K = central_difference_jacobian(sys, t, x, u)
    if marked:
        # a marked block runs user code too (its model, a NonlinearGain):
        # checked against central differences once
        ok = J is not None and _agree(J, K)
        known["complex_step_checked"] = ok
        if not ok:
            known["jacobian_method"] = "central-difference"
        return (*(J if ok else K), "complex-step" if ok else
                "central-difference")
    if J is not None and _agree(J, K):
        return (*J, "complex-step")         # verified: the more exact one
    return (*K, "central-difference")


def _agree(J, K):
    return all(np.all(np.abs(a - b) <= _AGREE * np.maximum(1.0, np.abs(b)))
               for a, b in zip(J, K))


def _empty(sys):
    nx, nu, ny = sys.nstates, sys.ninputs, sys.noutputs
    return (np.zeros((nx, nx)), np.zeros((nx, nu)), np.zeros((ny, nx)),
            np.zeros((ny, nu)))


def _functions(sys, t):
    nx = sys.nstates

    def f(v):
        return np.asarray(_ct.update(sys, t, v[:nx], v[nx:])).reshape(-1) \
            if nx else np.zeros(0)

    def h(v):
        return np.asarray(_ct.output(sys, t, v[:nx], v[nx:])).reshape(-1)

    return f, h


def _split(Jf, Jh, nx):
    return Jf[:, :nx], Jf[:, nx:], Jh[:, :nx], Jh[:, nx:]


def _complex_step(sys, t, x, u):
    """The complex-step Jacobians, or None if the block does not carry
    complex arguments through (it casts them to float)."""
    f, h = _functions(sys, t)
    v = np.concatenate([x, u]).astype(complex)
    nv = v.size
    Jf = np.zeros((sys.nstates, nv))
    Jh = np.zeros((sys.noutputs, nv))
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error", np.exceptions.ComplexWarning)
            for j in range(nv):
                w = v.copy()
                w[j] += 1j * _COMPLEX_STEP
                Jf[:, j] = np.imag(f(w)) / _COMPLEX_STEP
                Jh[:, j] = np.imag(h(w)) / _COMPLEX_STEP
    except (np.exceptions.ComplexWarning, TypeError, ValueError):
        return None                 # the block does not carry complex
    return _split(Jf, Jh, sys.nstates)


def central_difference_jacobian(sys, t, x, u):
    """``(A, B, C, D)`` by central differences with the scaled step
    ``eps**(1/3) * max(1, |v_j|)`` (module docstring)."""
    f, h = _functions(sys, t)
    v = np.concatenate([np.asarray(x, float), np.asarray(u, float)])
    Jf = np.zeros((sys.nstates, v.size))
    Jh = np.zeros((sys.noutputs, v.size))
    for j in range(v.size):
        step = _CD_SCALE * max(1.0, abs(v[j]))
        hi, lo = v.copy(), v.copy()
        hi[j] += step
        lo[j] -= step
        span = hi[j] - lo[j]                     # the step actually taken
        Jf[:, j] = (f(hi) - f(lo)) / span
        Jh[:, j] = (h(hi) - h(lo)) / span
    return _split(Jf, Jh, sys.nstates)
