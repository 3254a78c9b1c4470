"""SO(3)/SE(3) exponentials, generic over float and AutoDiffXd (sampled camera motion, docs/sampled.md).

A camera moving with a constant body twist V_C = (V, Omega) (eq. 1, camera frame)
for a time T moves exactly by the SE(3) exponential of T [V, Omega]^:

    R_WC(T) = R_WC(0) exp(T [Omega]x),   p_WC(T) = p_WC(0) + R_WC(0) J_l(T Omega) T V,

with, for w = T Omega and theta = |w| (Rodrigues):

    exp([w]x) = I + a [w]x + b [w]x^2,   J_l(w) = I + b [w]x + c [w]x^2,
    a = sin(theta)/theta,  b = (1 - cos(theta))/theta^2,  c = (theta - sin(theta))/theta^3.

a, b, c are even functions of theta, so they are written in theta^2: below
theta = SERIES_THETA the Taylor series in theta^2 (to theta^6) is used. That
branch has no sqrt, so the AutoDiffXd derivatives at w = 0 (the servo goal) are
exact and finite; its truncation error is below theta^8/8! < 1e-20. The threshold
1e-2 (not smaller) keeps the cancellation in 1 - cos and theta - sin of the closed
form just above it at ~1e-11 relative (tests/test_sampled.py).
"""

from __future__ import annotations

import numpy as np
import pydrake.math as dmath

from .geometry import skew
from .scalar import scalar_value

#: Below this rotation angle (rad) a, b, c come from their series in theta^2.
SERIES_THETA = 1e-2


def _series_coefficients(t):
    """(a, b, c) from their Taylor series in t = theta^2 (to theta^6)."""
    return (
        1.0 - t / 6.0 * (1.0 - t / 20.0 * (1.0 - t / 42.0)),
        0.5 - t / 24.0 * (1.0 - t / 30.0 * (1.0 - t / 56.0)),
        1.0 / 6.0 - t / 120.0 * (1.0 - t / 42.0 * (1.0 - t / 72.0)),
    )


def _closed_coefficients(theta2, sqrt, sin, cos):
    """(a, b, c) in closed form, with the given sqrt/sin/cos (pydrake.math for AutoDiffXd, numpy for arrays)."""
    theta = sqrt(theta2)
    s, c = sin(theta), cos(theta)
    return s / theta, (1.0 - c) / theta2, (theta - s) / (theta2 * theta)


def rodrigues_coefficients(theta2):
    """(a, b, c) of the module docstring as functions of theta^2 (float or AutoDiffXd, or a float array)."""
    if isinstance(theta2, np.ndarray) and theta2.ndim > 0 and theta2.dtype != object:
        small = theta2 < SERIES_THETA**2
        closed = _closed_coefficients(np.where(small, 1.0, theta2), np.sqrt, np.sin, np.cos)
        return tuple(np.where(small, s, c) for s, c in zip(_series_coefficients(theta2), closed))
    if scalar_value(theta2) < SERIES_THETA**2:
        return _series_coefficients(theta2)
    return _closed_coefficients(theta2, dmath.sqrt, dmath.sin, dmath.cos)


def so3_exp(w: np.ndarray) -> np.ndarray:
    """exp([w]x), the rotation by |w| about w / |w| (Rodrigues)."""
    w = np.asarray(w)
    a, b, _ = rodrigues_coefficients(w @ w)
    W = skew(w)
    return np.eye(3) + a * W + b * (W @ W)


def so3_left_jacobian(w: np.ndarray) -> np.ndarray:
    """Left Jacobian J_l(w) of SO(3): integral_0^1 exp(s [w]x) ds."""
    w = np.asarray(w)
    _, b, c = rodrigues_coefficients(w @ w)
    W = skew(w)
    return np.eye(3) + b * W + c * (W @ W)


def se3_exp_body(R: np.ndarray, p: np.ndarray, V: np.ndarray, Omega: np.ndarray, T: float):
    """Pose (R+, p+) = (R, p) exp(T [V, Omega]^): constant body twist held for T seconds.

    Args:
        R, p: the pose X_WC (3x3, 3) at the start of the interval.
        V, Omega: translational and angular velocity in the moving (camera) frame.
        T: the duration (s).
    """
    w = T * np.asarray(Omega)
    a, b, c = rodrigues_coefficients(w @ w)
    W = skew(w)
    W2 = W @ W
    exp_w = np.eye(3) + a * W + b * W2
    J_l = np.eye(3) + b * W + c * W2
    return R @ exp_w, p + R @ (J_l @ (T * np.asarray(V)))


def se3_exp_body_batch(R: np.ndarray, p: np.ndarray, V: np.ndarray, Omega: np.ndarray, T: float):
    """:func:`se3_exp_body` for N poses and twists: R (N, 3, 3), p, V, Omega (N, 3), float."""
    w = T * np.asarray(Omega, float)
    a, b, c = (k[:, None, None] for k in rodrigues_coefficients(np.einsum("ni,ni->n", w, w)))
    W = skew(w)
    W2 = W @ W
    exp_w = np.eye(3) + a * W + b * W2
    J_l = np.eye(3) + b * W + c * W2
    return R @ exp_w, p + np.einsum("nij,nj->ni", R, np.einsum("nij,nj->ni", J_l, T * np.asarray(V, float)))
