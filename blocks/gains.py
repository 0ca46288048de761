"""Coercion of user gains to matrices, with errors that name the gain.

Each refusal is a `DimensionError` written as ```name` rule; found
value``, the value as the caller gave it (an infinite gain is refused
before it is broadcast, so no NaN appears that the caller never wrote).
"""

import numpy as np
import numpy.typing as npt

from masndo.errors import DimensionError

__all__ = ["as_matrix", "as_vector"]


def _refuse(name, rule, value):
    raise DimensionError(f"`{name}` {rule}; found {value!r}")


def _not_numeric(value):
    """True if `value` holds anything but numbers (a string, a bool, None,
    at any depth of nested lists)."""
    if isinstance(value, (list, tuple)):
        return any(_not_numeric(v) for v in value)
    if isinstance(value, np.ndarray):
        return value.dtype.kind not in "iuf"
    return value is None or isinstance(value, (bool, np.bool_, str, bytes))


def _floats(value, name, what):
    if _not_numeric(value):
        _refuse(name, f"must be {what} of numbers", value)
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        _refuse(name, f"must be {what} of numbers", value)
    if not np.all(np.isfinite(a)):
        _refuse(name, "must be finite", value)
    return a


def as_matrix(value: npt.ArrayLike, m: int, name: str,
              positive_definite: bool = True) -> np.ndarray:
    """A scalar (times I), a length-m vector (a diagonal) or an (m, m)
    matrix, returned as an (m, m) float array."""
    what = f"a scalar, a length-{m} vector or a ({m}, {m}) matrix"
    a = _floats(value, name, what)
    if a.ndim == 0:
        M = a * np.eye(m)
    elif a.shape == (m,):
        M = np.diag(a)
    elif a.shape == (m, m):
        M = a.copy()
    else:
        _refuse(name, f"must be {what}, not of shape {a.shape}", value)
    if positive_definite:
        if not np.allclose(M, M.T, rtol=0, atol=1e-12 * max(1, abs(M).max())):
            _refuse(name, "must be symmetric (use (M + M.T) / 2)", value)
        eig = np.linalg.eigvalsh(M)
        if eig.min() <= 0:
            _refuse(name, f"must be positive definite (its eigenvalues are "
                    f"{eig.tolist()})", value)
    return M


def as_vector(value: npt.ArrayLike, m: int, name: str,
              positive: bool = False) -> np.ndarray:
    """A scalar (broadcast) or a length-m vector, as an (m,) float array."""
    what = f"a scalar or a length-{m} vector"
    a = _floats(value, name, what)
    if a.ndim == 0:
        a = np.full(m, float(a))
    if a.shape != (m,):
        _refuse(name, f"must be {what}, not of shape {a.shape}", value)
    if positive and np.any(a <= 0):
        _refuse(name, "must be > 0 (every entry)", value)
    return a.copy()
