"""Scalar-type helpers so one formula serves float and AutoDiffXd arrays."""

from __future__ import annotations

import numpy as np
import pydrake.math as dmath
from pydrake.autodiffutils import AutoDiffXd, ExtractGradient, ExtractValue, InitializeAutoDiff


def is_symbolic(a) -> bool:
    """True if ``a`` (scalar or array) holds AutoDiffXd entries."""
    a = np.asarray(a)
    return a.dtype == object


def scalar_value(x) -> float:
    """Float value of one float or AutoDiffXd scalar (fast path for per-step checks)."""
    return float(x.value() if isinstance(x, AutoDiffXd) else x)


def value(a) -> np.ndarray:
    """Float values of a float or AutoDiffXd array."""
    a = np.asarray(a)
    if a.dtype != object:
        return a.astype(float)
    return np.vectorize(lambda z: z.value() if isinstance(z, AutoDiffXd) else float(z), otypes=[float])(a)


def inv(A: np.ndarray) -> np.ndarray:
    """Matrix inverse for float (numpy) or AutoDiffXd (pydrake.math.inv) arrays."""
    return dmath.inv(A) if is_symbolic(A) else np.linalg.inv(A)


def solve(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Solve A x = b for float or AutoDiffXd arrays."""
    if is_symbolic(A) or is_symbolic(b):
        return dmath.inv(np.asarray(A, dtype=object)) @ b
    return np.linalg.solve(A, b)


def pinv_with_kernel(L: np.ndarray, NNt: np.ndarray) -> np.ndarray:
    """Moore-Penrose pseudo-inverse of L whose kernel is the range of NNt.

    ``L^+ = (L^T L + N N^T)^{-1} L^T`` holds exactly when the columns of N span
    ker(L); it needs only an inverse, so it also runs on AutoDiffXd.
    """
    return solve(L.T @ L + NNt, L.T)


def jacobian(fun, x: np.ndarray) -> np.ndarray:
    """d fun / d x of a scalar-generic function at a float point, by AutoDiffXd."""
    x = np.asarray(x, float).ravel()
    y = np.asarray(fun(InitializeAutoDiff(x).ravel()), dtype=object).ravel()
    return ExtractGradient(y.reshape(-1, 1)).reshape(len(y), len(x))


__all__ = [
    "AutoDiffXd",
    "ExtractGradient",
    "ExtractValue",
    "InitializeAutoDiff",
    "inv",
    "is_symbolic",
    "jacobian",
    "pinv_with_kernel",
    "solve",
    "value",
]
