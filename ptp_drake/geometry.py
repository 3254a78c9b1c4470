"""Pure geometry of the structured-light sensor (paper Sections 3.1-3.2, Appendix B).

Every function here is generic over the scalar type: it accepts numpy arrays of
``float`` or of ``AutoDiffXd`` (object dtype) so that simulation, linearization
and analytic checks run the same code.

Conventions (paper Section 3.1): the object plane in the camera frame C is
``n_C . X + D = 0`` with unit normal ``n_C = (A, B, C)`` pointing away from the
camera, ``C > 0`` and ``D < 0`` for a plane in front of the camera.
"""

from __future__ import annotations

import numpy as np

from .errors import ServoTermination
from .scalar import scalar_value

#: Laser origins in the cross frame L, in units of the baseline L (Table 1):
#: laser 1 on +Y, laser 2 on -X, laser 3 on -Y, laser 4 on +X.
LASER_AXES_L = np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [1.0, 0.0, 0.0]])


def skew(w: np.ndarray) -> np.ndarray:
    """[w]x, the antisymmetric matrix with [w]x v = w x v (the [n]x of eq. 12); a float batch (N, 3) gives (N, 3, 3)."""
    if np.ndim(w) > 1:
        w = np.asarray(w, float)
        out = np.zeros(w.shape[:-1] + (3, 3))
        out[..., 0, 1], out[..., 0, 2], out[..., 1, 2] = -w[..., 2], w[..., 1], -w[..., 0]
        return out - np.swapaxes(out, -1, -2)
    return np.array([[0.0 * w[0], -w[2], w[1]], [w[2], 0.0 * w[0], -w[0]], [-w[1], w[0], 0.0 * w[0]]])


def rot_x(a):
    """Rot(X, a) of eq. 208 (float angles)."""
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(a):
    """Rot(Y, a) of eq. 209 (float angles)."""
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def laser_directions_L(direction_errors: np.ndarray) -> np.ndarray:
    """Unit laser directions in L, Rot(X, e_x) Rot(Y, e_y) (0, 0, 1) (eqs. 208-209): (..., N, 2) rad -> (..., N, 3)."""
    e = np.asarray(direction_errors, float)
    cx, sx, cy, sy = np.cos(e[..., 0]), np.sin(e[..., 0]), np.cos(e[..., 1]), np.sin(e[..., 1])
    return np.stack([sy, -sx * cy, cx * cy], axis=-1)


def tilted_directions(u_L: np.ndarray, direction_errors: np.ndarray) -> np.ndarray:
    """Rot(X, e_x) Rot(Y, e_y) u_L for each laser (eqs. 208-209 applied to a layout's own directions):
    u_L (N, 3), errors (..., N, 2) rad -> (..., N, 3). For u_L = (0, 0, 1) it is :func:`laser_directions_L`."""
    e = np.asarray(direction_errors, float)
    cx, sx, cy, sy = np.cos(e[..., 0]), np.sin(e[..., 0]), np.cos(e[..., 1]), np.sin(e[..., 1])
    ux, uy, uz = u_L[..., 0], u_L[..., 1], u_L[..., 2]
    vx, vz = cy * ux + sy * uz, -sy * ux + cy * uz  # Rot(Y, e_y) u
    return np.stack([vx, cx * uy - sx * vz, sx * uy + cx * vz], axis=-1)


def laser_rays_C(
    L: float,
    R_CL: np.ndarray,
    p_CL: np.ndarray,
    direction_errors: np.ndarray | None = None,
    layout: tuple[np.ndarray, np.ndarray] | None = None,
):
    """Origins p_CO (Nx3) and unit directions u_C (Nx3) of the lasers (eqs. 202-203).

    Args:
        L: distance of each laser from the cross centre (m); unused with a ``layout``.
        R_CL, p_CL: pose of the laser-cross frame L in the camera frame C; a batch of M crosses,
            R_CL (M, 3, 3) and p_CL (M, 3) (:func:`rpy_matrices`), gives rays of shape (M, N, 3).
        direction_errors: optional (N, 2), or (M, N, 2) for a batch, small rotations (rad) of each laser
            about the X and Y axes of L (lasers not exactly parallel).
        layout: None, the paper's cross of four lasers at L (Table 1); or (p_LO, u_L), N x 3 each, the lasers'
            origins and unit directions in L (config.layout.LaserLayout).
    Returns:
        (p_CO, u_C), each of shape (N, 3) (or (M, N, 3)).
    """
    if layout is None:
        p_LO, u_L = L * LASER_AXES_L, np.tile(np.array([0.0, 0.0, 1.0]), (4, 1))
        if direction_errors is not None:
            u_L = laser_directions_L(direction_errors)
    else:
        p_LO, u_L = (np.asarray(a, float) for a in layout)
        if direction_errors is not None:
            u_L = tilted_directions(u_L, direction_errors)
    R_LC = np.swapaxes(R_CL, -1, -2)
    p_CO = p_LO @ R_LC + np.asarray(p_CL)[..., None, :]
    u_C = u_L @ R_LC
    return p_CO, u_C


def rpy_matrices(rpy_deg) -> np.ndarray:
    """(N, 3, 3) rotations R_CL of N cross poses C M_L (eqs. 202-203) from (roll, pitch, yaw) in degrees (N, 3).

    R = Rz(yaw) Ry(pitch) Rx(roll): Drake's RollPitchYaw(np.radians(rpy_deg)).ToRotationMatrix()
    (LaserCross.X_CL) over a batch axis, float.
    """
    r, p, y = np.radians(np.asarray(rpy_deg, float).reshape(-1, 3)).T
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.stack(
        [
            np.stack([cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr], -1),
            np.stack([sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr], -1),
            np.stack([-sp, cp * sr, cp * cr], -1),
        ],
        axis=1,
    )


def points_at_depth(p_CO: np.ndarray, u_C: np.ndarray, Z) -> np.ndarray:
    """The points p_CO + ((Z - p_z) / u_z) u_C of the rays at camera depth Z (eq. 206 at Z = 0).

    p_CO, u_C: (..., 3), any leading (batch, laser) axes; ``Z`` broadcasts against p_CO[..., 2]
    (a number, or e.g. (N, 1) for one depth per sensor of an (N, 4, 3) batch). Float or AutoDiffXd.
    """
    mu = np.divide(Z - p_CO[..., 2], u_C[..., 2])
    return p_CO + np.expand_dims(mu, -1) * u_C


def reference_points_X0(p_CO: np.ndarray, u_C: np.ndarray) -> np.ndarray:
    """Laser reference points X0 on the plane Z = 0 of the camera (eq. 206), for any leading axes."""
    return points_at_depth(p_CO, u_C, 0.0)


#: A laser reaches the plane iff n.u > RAY_EPS, its origin is on the camera side, and the spot has Z > RAY_EPS.
RAY_EPS = 1e-9


def _spots(p_CO, u_C, n_u, dist):
    """p_CS = p_CO + mu u_C with mu = -dist / (n.u) (eq. 20); broadcasts over leading axes."""
    return p_CO + (-dist / n_u)[..., None] * u_C


def intersect_plane(n_C: np.ndarray, D, p_CO: np.ndarray, u_C: np.ndarray) -> np.ndarray:
    """3-D spots p_CS (Nx3) where the N lasers hit the plane n.X + D = 0 (eqs. 8, 20).

    Raises:
        ServoTermination('laser_missed_plane') if a laser is parallel to the plane,
        points away from it, or the spot is not in front of the camera.
    """
    n_u = u_C @ n_C
    dist = p_CO @ n_C + D
    for i in range(len(n_u)):
        nu, di = scalar_value(n_u[i]), scalar_value(dist[i])
        # A laser reaches the plane iff it points towards it (n.u > 0 with the
        # convention n away from the camera) and its origin is on the camera side.
        if nu <= RAY_EPS or di >= 0.0:
            raise ServoTermination(
                "laser_missed_plane",
                f"laser {i + 1} does not reach the plane (n.u = {nu:.3g}, signed distance of its origin = {di:.3g} m)",
            )
    p_CS = _spots(p_CO, u_C, n_u, dist)
    for i in range(len(p_CS)):
        if scalar_value(p_CS[i, 2]) <= RAY_EPS:
            raise ServoTermination(
                "laser_missed_plane",
                f"spot of laser {i + 1} is behind the camera (Z = {scalar_value(p_CS[i, 2]):.3g} m)",
            )
    return p_CS


def intersect_plane_batch(n_C: np.ndarray, D: np.ndarray, p_CO: np.ndarray, u_C: np.ndarray):
    """:func:`intersect_plane` (eqs. 8, 20) for N planes and sensors: n_C (N, 3), D (N,), p_CO and u_C (N, K, 3)
    for K lasers.

    Returns:
        (p_CS (N, K, 3), reach (N,) bool): ``reach`` is False where intersect_plane would raise
        laser_missed_plane (those rows of p_CS are meaningless).
    """
    n_u = np.einsum("...kj,...j->...k", u_C, n_C)
    dist = np.einsum("...kj,...j->...k", p_CO, n_C) + np.asarray(D)[:, None]
    hit = (n_u > RAY_EPS) & (dist < 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        p_CS = _spots(p_CO, u_C, np.where(hit, n_u, 1.0), dist)
    return p_CS, np.all(hit & (p_CS[..., 2] > RAY_EPS), axis=-1)


def normalized_points(p_CS: np.ndarray) -> np.ndarray:
    """Normalized image coordinates x = X / Z of the spots (those of eq. 6), shape (N, 2)."""
    return p_CS[:, :2] / p_CS[:, 2:3]


def plane_in_camera(R_WC: np.ndarray, p_WC: np.ndarray, n_W: np.ndarray, d_W):
    """Express the world plane n_W . p + d_W = 0 in the camera frame: (n_C, D) of eq. 3.

    Also for a batch of poses: R_WC (N, 3, 3), p_WC (N, 3) -> n_C (N, 3), D (N,), of one plane or of a batch of
    planes n_W (N, 3), d_W (N,).
    """
    R_CW = R_WC.T if R_WC.ndim == 2 else np.swapaxes(R_WC, -1, -2)
    if np.ndim(n_W) > 1:  # a batch of planes: the same products row by row
        return (R_CW @ n_W[..., None])[..., 0], (p_WC[..., None, :] @ n_W[..., None])[..., 0, 0] + d_W
    return R_CW @ n_W, p_WC @ n_W + d_W


def plane_from_tilt(alpha_x: float, alpha_y: float, distance: float):
    """Plane (n_C, D) from the angles of Appendix A (eqs. 196-197) and a distance.

    ``A = C tan(alpha_x)``, ``B = -C tan(alpha_y)``, ``D = -distance``.
    """
    tx, ty = np.tan(alpha_x), np.tan(alpha_y)
    h = np.sqrt(tx * tx + ty * ty + 1.0)
    return np.array([tx / h, -ty / h, 1.0 / h]), -float(distance)
