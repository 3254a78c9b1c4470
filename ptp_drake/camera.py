"""Camera math shared by the LeafSystems, the batched routes and the sensing code.

Pixel convention (everywhere in the project): OpenCV's, the centre of the top-left pixel is (0, 0);
pixel (u, v) = (fk_u x + u_0, fk_v y + v_0) (eqs. 64-65).
"""

from __future__ import annotations

import numpy as np

from .config import Intrinsics
from .errors import ServoTermination
from .scalar import scalar_value as value


def pose_to_vector(R_WC: np.ndarray, p_WC: np.ndarray) -> np.ndarray:
    """The 12-vector of an ``X_WC`` port."""
    return np.concatenate([np.asarray(R_WC).reshape(9, order="F"), np.asarray(p_WC)])


def vector_to_pose(X: np.ndarray):
    """(R_WC, p_WC) from an ``X_WC`` port value."""
    X = np.asarray(X)
    return X[:9].reshape(3, 3, order="F"), X[9:12]


def _points(a: np.ndarray) -> np.ndarray:
    """(..., 4, 2) view of pixels or points given as (..., 8) or (..., 4, 2)."""
    return a.reshape(a.shape[:-1] + (4, 2)) if a.shape[-1] == 8 else a


def project(intr: Intrinsics, p_CS: np.ndarray) -> np.ndarray:
    """Pixels (4x2) of the spots with the pinhole model of eqs. 64-65; a batch (N, 4, 3) gives (N, 4, 2)."""
    x = p_CS[..., :2] / p_CS[..., 2:3]
    out = np.empty_like(x)
    out[..., 0] = intr.fku * x[..., 0] + intr.u0
    out[..., 1] = intr.fkv * x[..., 1] + intr.v0
    return out


def in_image(intr: Intrinsics, pixels: np.ndarray) -> np.ndarray:
    """(N, 4) bool for float pixels (eq. 64) (N, 8) or (N, 4, 2): spot inside the image, borders included
    (the test of :func:`check_in_image`, for a batch)."""
    px = _points(np.asarray(pixels, float))
    u, v = px[..., 0], px[..., 1]
    return (u >= 0.0) & (u <= intr.width) & (v >= 0.0) & (v <= intr.height)


def check_in_image(intr: Intrinsics, pixels: np.ndarray) -> None:
    """ServoTermination('spot_left_image') if a spot is outside the image."""
    for i, (u, v) in enumerate(np.asarray(pixels, dtype=object).reshape(4, 2)):
        uf, vf = value(u), value(v)
        if not (0.0 <= uf <= intr.width and 0.0 <= vf <= intr.height):
            raise ServoTermination(
                "spot_left_image",
                f"spot {i + 1} at pixel ({uf:.1f}, {vf:.1f}) is outside the {intr.width}x{intr.height} image",
            )


def normalize(intr: Intrinsics, pixels: np.ndarray) -> np.ndarray:
    """Estimated normalized points (4x2) from pixels with estimated intrinsics (eq. 66).

    A batch of pixels (N, 8) or (N, 4, 2) gives (N, 4, 2); the fields of ``intr`` may then be (N, 1) arrays
    (one estimated camera per image).
    """
    px = _points(pixels)
    out = np.empty_like(px)
    out[..., 0] = (px[..., 0] - intr.u0) / intr.fku
    out[..., 1] = (px[..., 1] - intr.v0) / intr.fkv
    return out
