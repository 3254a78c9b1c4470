"""Interaction matrices of projected laser spots (paper Section 3.1, eqs. 2-19).

Twists are v = (V, Omega) of the camera, expressed in the camera frame.
"""

from __future__ import annotations

import numpy as np

from .geometry import LASER_AXES_L, skew


def plane_rates_matrix(n_C: np.ndarray) -> np.ndarray:
    """4x6 map v -> (n_dot, D_dot) of a static plane (eq. 12)."""
    z3 = np.zeros((3, 3))
    top = np.hstack([z3 + 0.0 * n_C[0], skew(n_C)])
    bottom = np.concatenate([n_C, np.zeros(3) + 0.0 * n_C[0]])[None, :]
    return np.vstack([top, bottom])


def kernel_projector(n_C: np.ndarray) -> np.ndarray:
    """N N^T whose range is the 3 motions the plane-to-plane link leaves free (Section 4, kernel of eq. 24).

    Translations orthogonal to n and rotations about n: blockdiag(I - n n^T, n n^T).
    A batch of normals (N, 3) gives (N, 6, 6).
    """
    n_C = np.asarray(n_C)
    nnT = n_C[..., :, None] * n_C[..., None, :]
    out = np.zeros(n_C.shape[:-1] + (6, 6), dtype=nnT.dtype)
    out[..., :3, :3] = np.eye(3) - nnT
    out[..., 3:, 3:] = nnT
    return out


def point_interaction(X0: np.ndarray, x: np.ndarray, Z, n_C: np.ndarray) -> np.ndarray:
    """2x6 interaction matrix of one projected spot (eqs. 18-19).

    Args:
        X0: laser reference point (X0, Y0, 0) on the plane Z = 0 of the camera.
        x: normalized image point (x, y).
        Z: depth of the spot.
        n_C: unit normal (A, B, C) of the plane in the camera frame.
    """
    xb = np.array([x[0], x[1], 1.0 + 0.0 * x[0]])
    Pi0 = n_C @ (np.array([X0[0], X0[1], 0.0 * x[0]]) - xb * Z)
    eps = np.cross(n_C, xb)
    row = np.concatenate([-n_C / Z, eps])
    return np.vstack([X0[0] * row, X0[1] * row]) / Pi0


def spots_interaction(X0: np.ndarray, p_CS: np.ndarray, n_C: np.ndarray) -> np.ndarray:
    """2N x 6 stacked interaction matrix of the N spots (eqs. 18-19 per spot), rows (x1, y1, ..., xN, yN)."""
    x = p_CS[:, :2] / p_CS[:, 2:3]
    return np.vstack([point_interaction(X0[i], x[i], p_CS[i, 2], n_C) for i in range(len(X0))])


def ideal_spots(L: float, n_C: np.ndarray, D):
    """Reference points X0, spots p_CS of the ideal sensor (Table 1, eq. 172)."""
    X0 = L * LASER_AXES_L
    # Lasers along the optical axis: X = X0 + mu (0, 0, 1), n.X + D = 0.
    Z = -(X0 @ n_C + D) / n_C[2]
    p_CS = np.column_stack([X0[:, 0] + 0.0 * Z, X0[:, 1] + 0.0 * Z, Z])
    return X0, p_CS
