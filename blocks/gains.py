"""Coercion of user gains to matrices, with errors that name the gain."""

import numpy as np

from masndo.errors import DimensionError

__all__ = ["as_matrix", "as_vector"]


def _floats(value, name, what):
    try:
        return np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise DimensionError(f"`{name}` must be {what} of numbers, got "
                             f"{value!r}") from None


def as_matrix(value, m, name, positive_definite=True):
    """A scalar (times I), a length-m vector (a diagonal) or an (m, m)
    matrix, returned as an (m, m) float array."""
    a = _floats(value, name, f"a scalar, a length-{m} vector or an "
                             f"({m}, {m}) matrix")
    if a.ndim == 0:
        M = a * np.eye(m)
    elif a.shape == (m,):
        M = np.diag(a)
    elif a.shape == (m, m):
        M = a.copy()
    else:
        raise DimensionError(
            f"`{name}` must be a scalar, a length-{m} vector or an "
            f"({m}, {m}) matrix, got shape {a.shape}")
    if not np.all(np.isfinite(M)):
        raise DimensionError(f"`{name}` must be finite, got {M.tolist()}")
    if positive_definite:
        if not np.allclose(M, M.T, rtol=0, atol=1e-12 * max(1, abs(M).max())):
            raise DimensionError(f"`{name}` must be symmetric, got "
                                 f"{M.tolist()}; use (M + M.T) / 2")
        if np.linalg.eigvalsh(M).min() <= 0:
            raise DimensionError(
                f"`{name}` must be positive definite, got eigenvalues "
                f"{np.linalg.eigvalsh(M).tolist()}")
    return M


def as_vector(value, m, name, positive=False):
    """A scalar (broadcast) or a length-m vector, as an (m,) float array."""
    a = _floats(value, name, f"a scalar or a length-{m} vector")
    if a.ndim == 0:
        a = np.full(m, float(a))
    if a.shape != (m,):
        raise DimensionError(f"`{name}` must be a scalar or a length-{m} "
                             f"vector, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise DimensionError(f"`{name}` must be finite, got {a.tolist()}")
    if positive and np.any(a <= 0):
        raise DimensionError(f"every entry of `{name}` must be > 0, got "
                             f"{a.tolist()}")
    return a.copy()
