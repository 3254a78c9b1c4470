"""Camera math shared by the LeafSystems, the batched routes and the sensing code.

Pixel convention (everywhere in the project): OpenCV's, the centre of the top-left pixel is (0, 0);
pixel (u, v) = (fk_u x_d + u_0, fk_v y_d + v_0) (eqs. 64-65), (x_d, y_d) the normalized point (x, y) = (X/Z, Y/Z)
through OpenCV's lens distortion (:func:`distort`; the identity without distortion coefficients, eq. 64 exactly).
:func:`project` distorts, :func:`normalize` undistorts (:func:`undistort`), so the pixels of every route are those
of a real lens and the features see the pinhole's normalized points.
"""

from __future__ import annotations

import numpy as np

from .config import Intrinsics
from .errors import ConfigError, ServoTermination
from .scalar import AutoDiffXd
from .scalar import scalar_value as value
from .scalar import value as values

#: :func:`undistort`: its fixed-point iteration stops when no point moves by more than this (normalized units,
#: about 1e-12 px), after at most UNDISTORT_MAX_ITERATIONS.
UNDISTORT_TOLERANCE, UNDISTORT_MAX_ITERATIONS = 1e-15, 200


def pose_to_vector(R_WC: np.ndarray, p_WC: np.ndarray) -> np.ndarray:
    """The 12-vector of an ``X_WC`` port."""
    return np.concatenate([np.asarray(R_WC).reshape(9, order="F"), np.asarray(p_WC)])


def vector_to_pose(X: np.ndarray):
    """(R_WC, p_WC) from an ``X_WC`` port value."""
    X = np.asarray(X)
    return X[:9].reshape(3, 3, order="F"), X[9:12]


def _points(a: np.ndarray) -> np.ndarray:
    """(..., N, 2) view of the pixels or points of N spots given as (..., 2N) or (..., N, 2)."""
    return a if a.shape[-1] == 2 else a.reshape(a.shape[:-1] + (-1, 2))


def _radial_tangential(d, x, y):
    """(radial factor, tangential dx, dy) of OpenCV's distortion at the normalized pinhole point (x, y).

    d: the coefficients (k1, k2, p1, p2, k3[, k4, k5, k6]), each a number or an array broadcasting with x.
    radial = (1 + k1 r^2 + k2 r^4 + k3 r^6) / (1 + k4 r^2 + k5 r^4 + k6 r^6),
    dx = 2 p1 x y + p2 (r^2 + 2 x^2), dy = p1 (r^2 + 2 y^2) + 2 p2 x y.
    """
    k1, k2, p1, p2, k3 = d[:5]
    r2 = x * x + y * y
    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    if len(d) == 8:
        k4, k5, k6 = d[5:8]
        radial = radial / (1.0 + r2 * (k4 + r2 * (k5 + r2 * k6)))
    return radial, 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x), p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y


def distort(d, x: np.ndarray) -> np.ndarray:
    """Distorted normalized points (..., 2) of the pinhole's ``x`` (..., 2): x_d = x radial + dx (OpenCV)."""
    radial, dx, dy = _radial_tangential(d, x[..., 0], x[..., 1])
    return np.stack([x[..., 0] * radial + dx, x[..., 1] * radial + dy], axis=-1)


def undistort(d, x_d: np.ndarray) -> np.ndarray:
    """The pinhole's normalized points (..., 2) whose :func:`distort` is ``x_d``: OpenCV's fixed-point iteration
    x <- (x_d - (dx, dy)(x)) / radial(x), run to UNDISTORT_TOLERANCE (float or AutoDiffXd, any batch axis)."""
    xd, yd = x_d[..., 0], x_d[..., 1]
    x, y = xd, yd
    floats = np.asarray(x_d).dtype != object
    for _ in range(UNDISTORT_MAX_ITERATIONS):
        radial, dx, dy = _radial_tangential(d, x, y)
        nx, ny = (xd - dx) / radial, (yd - dy) / radial
        if floats:
            step = np.maximum(np.abs(nx - x), np.abs(ny - y))
        else:
            step = np.maximum(np.abs(values(nx) - values(x)), np.abs(values(ny) - values(y)))
        x, y = nx, ny
        if not np.any(step > UNDISTORT_TOLERANCE):  # NaN rows (lasers that miss) stop it too
            break
    return np.stack([x, y], axis=-1)


#: :func:`check_undistortion`: the image grid it checks (points per side) and the largest round-trip error
#: |distort(undistort(x_d)) - x_d| it accepts (normalized units: 1e-10 is about 1e-7 px).
INVERTIBLE_GRID, INVERTIBLE_TOLERANCE = 33, 1e-10


def check_undistortion(intr: Intrinsics, what: str = "distortion") -> None:
    """ConfigError naming ``what`` unless the lens of ``intr`` is invertible over its image: at every point of a
    INVERTIBLE_GRID x INVERTIBLE_GRID grid of the image (borders included) :func:`undistort` converges to a point
    that :func:`distort` maps back within INVERTIBLE_TOLERANCE, where the lens's Jacobian has a positive
    determinant (the lens does not fold the image there: the undistortion is one-to-one)."""
    if not intr.has_distortion():
        return
    u, v = np.meshgrid(np.linspace(0.0, intr.width, INVERTIBLE_GRID), np.linspace(0.0, intr.height, INVERTIBLE_GRID))
    x_d = np.stack([(u - intr.u0) / intr.fku, (v - intr.v0) / intr.fkv], axis=-1).reshape(-1, 2)
    d = [float(c) for c in intr.distortion]
    with np.errstate(all="ignore"):
        x = undistort(d, x_d)
        err = np.abs(distort(d, x) - x_d).max(axis=-1)
        h = 1e-7
        J = [(distort(d, x + h * e) - distort(d, x - h * e)) / (2 * h) for e in np.eye(2)]
        det = J[0][:, 0] * J[1][:, 1] - J[1][:, 0] * J[0][:, 1]
    bad = ~((err <= INVERTIBLE_TOLERANCE) & (det > 0.0))
    if bad.any():
        k = int(np.argmax(bad))
        raise ConfigError(
            f"{what}: the lens {d} is not invertible over the {intr.width}x{intr.height} image (at pixel "
            f"({u.ravel()[k]:.0f}, {v.ravel()[k]:.0f}) the undistortion does not return a point the lens maps back, "
            f"or the lens folds the image); use smaller coefficients"
        )


def project(intr: Intrinsics, p_CS: np.ndarray) -> np.ndarray:
    """Pixels (N x 2) of the spots with the camera model of eqs. 64-65 and the lens distortion of ``intr``;
    a batch (N, 4, 3) gives (N, 4, 2)."""
    x = p_CS[..., :2] / p_CS[..., 2:3]
    if intr.has_distortion():
        x = distort(intr.distortion, x)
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
    for i, (u, v) in enumerate(np.asarray(pixels, dtype=object).reshape(-1, 2)):
        uf, vf = value(u), value(v)
        if not (0.0 <= uf <= intr.width and 0.0 <= vf <= intr.height):
            raise ServoTermination(
                "spot_left_image",
                f"spot {i + 1} at pixel ({uf:.1f}, {vf:.1f}) is outside the {intr.width}x{intr.height} image",
            )


def normalize(intr: Intrinsics, pixels: np.ndarray) -> np.ndarray:
    """Estimated normalized points (N x 2) from pixels with estimated intrinsics (eq. 66), undistorted with the
    estimated distortion (:func:`undistort`).

    A batch of pixels (N, 8) or (N, 4, 2) gives (N, 4, 2); the fields of ``intr`` may then be (N, 1) arrays
    (one estimated camera per image).
    """
    px = _points(pixels)
    out = np.empty_like(px)
    out[..., 0] = (px[..., 0] - intr.u0) / intr.fku
    out[..., 1] = (px[..., 1] - intr.v0) / intr.fkv
    if intr.has_distortion():
        out = undistort(intr.distortion, out)
    return out


def undistort_pixels(intr: Intrinsics, pixels: np.ndarray) -> np.ndarray:
    """Pixels (..., 2) of the pinhole ``intr.pinhole()`` seeing what ``intr`` sees at ``pixels`` (..., 2):
    the undistorted image points in the same intrinsics (what cv2.undistortPoints returns with P = K)."""
    px = np.asarray(pixels)
    if not intr.has_distortion():
        return px
    x = normalize(intr, px.reshape(-1, 2)).reshape(px.shape)
    out = np.empty_like(x)
    out[..., 0] = intr.fku * x[..., 0] + intr.u0
    out[..., 1] = intr.fkv * x[..., 1] + intr.v0
    return out


def measurement_jacobian(true: Intrinsics, estimated: Intrinsics, x: np.ndarray) -> np.ndarray:
    """(..., 2, 2) d x~ / d x of the measured point x~ = normalize(estimated, project(true, x)) at the true
    normalized points ``x`` (..., 4, 2), by AutoDiffXd: diag(K_u, K_v) of eq. 71 without distortion. The fields of
    ``estimated`` may be (N, 1) arrays for x (N, 4, 2) (one estimated camera per row, as in normalize)."""
    x = np.asarray(x, float)
    ad = np.empty(x.shape, dtype=object)
    ad[..., 0] = np.vectorize(lambda a: AutoDiffXd(a, [1.0, 0.0]), otypes=[object])(x[..., 0])
    ad[..., 1] = np.vectorize(lambda b: AutoDiffXd(b, [0.0, 1.0]), otypes=[object])(x[..., 1])
    one = np.full(x.shape[:-1] + (1,), AutoDiffXd(1.0, [0.0, 0.0]), dtype=object)
    m = normalize(estimated, project(true, np.concatenate([ad, one], axis=-1)))
    return np.vectorize(lambda z: np.asarray(z.derivatives(), float), signature="()->(n)")(m)
