"""The direct route vectorized over N sensors (maps, Table 2, campaigns)."""

from __future__ import annotations

import numpy as np

from ..control import ServoLaw, combination_matrix
from ..features import FeatureContext, FeatureSet, GoalBatch, as_feature_set
from ..geometry import LASER_AXES_L, laser_directions_L, plane_in_camera, points_at_depth, reference_points_X0
from ..poses import D_W, N_W, initial_camera_pose
from .config import StabilityConfig
from .direct import closed_loop_matrix
from .results import BatchStabilityResult, sort_eigenvalues


def spots_interaction_batch(X0: np.ndarray, x: np.ndarray, Z: np.ndarray) -> np.ndarray:
    """(N, 8, 6) stacked eq. 18 matrices at the plane n = (0, 0, 1) for N sensors.

    With n = (0, 0, 1): Pi0 = -Z, eps = n x (x, y, 1) = (-y, x, 0), so row i of
    spot (X0, Y0) is X0 / Pi0 (0, 0, -1/Z, -y, x, 0), likewise for Y0.
    Args: X0 (N, 4, 3), x (N, 4, 2) true normalized points, Z (N, 4) depths.
    """
    row = np.zeros(x.shape[:2] + (6,))
    row[..., 2] = -1.0 / Z
    row[..., 3] = -x[..., 1]
    row[..., 4] = x[..., 0]
    pi0 = -Z
    out = np.stack([X0[..., 0:1] * row, X0[..., 1:2] * row], axis=2) / pi0[..., None, None]
    return out.reshape(x.shape[0], 8, 6)


def rpy_matrices(rotations_deg: np.ndarray) -> np.ndarray:
    """(N, 3, 3) R = Rz(yaw) Ry(pitch) Rx(roll), Drake's RollPitchYaw convention (vectorized)."""
    r, p, y = np.radians(np.asarray(rotations_deg, float).reshape(-1, 3)).T
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.stack(
        [
            np.stack([cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr], -1),
            np.stack([sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr], -1),
            np.stack([-sp, cp * sr, cp * cr], -1),
        ],
        axis=1,
    )


def rays_batch(baseline, rotations_deg, translations, direction_errors=None):
    """Laser origins and directions (N, 4, 3) of eqs. 202-203 for N crosses (laser_rays_C, vectorized).

    ``direction_errors``: None (parallel lasers) or (N, 4, 2) rotations (rad) of each laser about X and Y of L.
    """
    R = rpy_matrices(rotations_deg)
    p_CO = np.einsum("nij,kj->nki", R, baseline * LASER_AXES_L) + np.asarray(translations, float)[:, None, :]
    if direction_errors is None:
        u_C = np.repeat(R[:, None, :, 2], 4, axis=1)
    else:
        u_C = np.einsum("nij,nkj->nki", R, laser_directions_L(direction_errors))
    return p_CO, u_C


def _intrinsic_errors(intrinsics_errors, N: int) -> np.ndarray:
    """(N, 4) (K_u, K_v, U_0, V_0), the ideal (1, 1, 0, 0) when None."""
    if intrinsics_errors is None:
        return np.tile([1.0, 1.0, 0.0, 0.0], (N, 1))
    return np.asarray(intrinsics_errors, float).reshape(N, 4)


def _reject_missing(p_CO, u_C, r, K, depth) -> tuple[np.ndarray, dict]:
    """(ok, errors): lasers must hit Z = Z* (u_z > 0, origin in front), |roll|, |pitch| < 90 deg, K_u, K_v > 0."""
    bad_k = np.any(K[:, :2] <= 0.0, axis=1)
    bad = np.any((u_C[..., 2] <= 1e-9) | (p_CO[..., 2] >= depth), axis=1) | np.any(np.abs(r[:, :2]) >= 90.0, axis=1)
    errors = {
        int(i): "intrinsics_error: KU and KV must be > 0"
        if bad_k[i]
        else "laser_missed_plane: a laser does not reach the desired plane"
        for i in np.flatnonzero(bad | bad_k)
    }
    return ~(bad | bad_k), errors


def _goal_image(p_CO, u_C, K, depth):
    """(x~* (N, 4, 2) seen with the estimated intrinsics (eq. 69), L_x (N, 8, 6) scaled by eq. 71)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        p_CS = points_at_depth(p_CO, u_C, depth)
        x = p_CS[..., :2] / p_CS[..., 2:3]
        X0 = reference_points_X0(p_CO, u_C)
        x_t = x * K[:, None, :2] + K[:, None, 2:]
        L_x = spots_interaction_batch(X0, x, p_CS[..., 2])
    return x_t, L_x * np.tile(K[:, :2], 4)[:, :, None]


def _closed_loop_batch(fs, J, L_x, x_t, idx, baseline, depth, law, gain) -> np.ndarray:
    """M(e*) (N, 3, 3) at the indices ``idx``: one L* for every sensor unless the set's model depends on x*."""
    M = np.full((len(J), 3, 3), np.nan)
    if not fs.model_depends_on_desired:
        ideal = ServoLaw(fs, FeatureContext(L=baseline, Z_star=depth), law, gain)
        C = combination_matrix(ideal.L_star, ideal.W)
        right = np.linalg.pinv(C @ ideal.L_star)
        M[idx] = np.einsum("ij,njk,nkl,lm->nim", C, J[idx], L_x[idx], right)
        return M
    for i in idx:
        ctx = fs.prepare(FeatureContext(L=baseline, Z_star=depth, x_star=x_t[i]))
        law_i = ServoLaw(fs, ctx, law, gain)
        M[i] = closed_loop_matrix(J[i] @ L_x[i], law_i.L_star, law_i.W)
    return M


def direct_sigma_batch(
    features: str | FeatureSet,
    translations,
    rotations_deg,
    intrinsics_errors=None,
    depth: float = 0.60,
    baseline: float = 0.15,
    law: str = "constant",
) -> BatchStabilityResult:
    """Vectorized direct route over N sensors sharing features, Z*, L (same numbers as :func:`direct_sigma`).

    Args:
        translations, rotations_deg: (N, 3) cross poses; intrinsics_errors: (N, 4) or None.
    """
    fs = as_feature_set(features)
    sc = StabilityConfig(features=fs.name, law=law, depth=depth, baseline=baseline).scenario()
    t = np.asarray(translations, float).reshape(-1, 3)
    r = np.asarray(rotations_deg, float).reshape(-1, 3)
    K = _intrinsic_errors(intrinsics_errors, len(t))
    p_CO, u_C = rays_batch(baseline, r, t)
    ok, errors = _reject_missing(p_CO, u_C, r, K, depth)
    x_t, L_x = _goal_image(p_CO, u_C, K, depth)
    X_WC0 = initial_camera_pose(sc)
    first_plane = plane_in_camera(X_WC0.rotation().matrix(), X_WC0.translation(), N_W, D_W)
    J, msgs = fs.jacobians_at_goal(GoalBatch(x_t, depth, baseline, p_CO, u_C, K, first_plane, ok.copy()))
    errors.update(msgs)
    ok &= np.all(np.isfinite(J), axis=(1, 2))
    idx = np.flatnonzero(ok)
    M = _closed_loop_batch(fs, J, L_x, x_t, idx, baseline, depth, law, sc.gain)
    sigma = np.full((len(t), 3), np.nan, complex)
    if idx.size:
        sigma[idx] = np.array([sort_eigenvalues(s) for s in np.linalg.eigvals(M[idx])])
    stable = np.all(sigma.real > 0, axis=1) & np.all(np.isfinite(sigma), axis=1)
    return BatchStabilityResult(sigma, stable, errors, M)
