"""The direct route vectorized over N sensors (maps, Table 2, campaigns)."""

from __future__ import annotations

import numpy as np

from ..camera import measurement_jacobian
from ..config import LaserLayout
from ..control import ServoLaw, combination_matrix
from ..features import FeatureContext, FeatureSet, as_feature_set
from ..geometry import plane_in_camera, reference_points_X0
from ..goal import GoalImages, SensorBatch, feature_context, prepare_goals
from ..poses import D_W, N_W, initial_camera_pose
from .config import StabilityConfig
from .direct import closed_loop_matrix
from .results import BatchStabilityResult, sort_eigenvalues


def spots_interaction_batch(X0: np.ndarray, x: np.ndarray, Z: np.ndarray) -> np.ndarray:
    """(N, 2K, 6) stacked eq. 18 matrices at the plane n = (0, 0, 1) for N sensors of K lasers.

    With n = (0, 0, 1): Pi0 = -Z, eps = n x (x, y, 1) = (-y, x, 0), so row i of
    spot (X0, Y0) is X0 / Pi0 (0, 0, -1/Z, -y, x, 0), likewise for Y0.
    Args: X0 (N, K, 3), x (N, K, 2) true normalized points, Z (N, K) depths.
    """
    row = np.zeros(x.shape[:2] + (6,))
    row[..., 2] = -1.0 / Z
    row[..., 3] = -x[..., 1]
    row[..., 4] = x[..., 0]
    pi0 = -Z
    out = np.stack([X0[..., 0:1] * row, X0[..., 1:2] * row], axis=2) / pi0[..., None, None]
    return out.reshape(x.shape[0], 2 * x.shape[1], 6)


def goal_interaction_batch(goals: GoalImages) -> np.ndarray:
    """L_x~ (N, 2K, 6) of the actual sensors of K lasers at their goal: eq. 18 at n = (0, 0, 1), D = -Z*, scaled by eq. 71
    (with a lens, by the 2x2 blocks of d x~ / d x, camera.measurement_jacobian, as direct.image_scaling)."""
    s = goals.sensors
    with np.errstate(divide="ignore", invalid="ignore"):
        X0 = reference_points_X0(s.p_CO, s.u_C)
        p_CS = goals.p_CS
        x = p_CS[..., :2] / p_CS[..., 2:3]
        L_x = spots_interaction_batch(X0, x, p_CS[..., 2])
    if not (s.intrinsics.has_distortion() or s.estimated.has_distortion()):
        return L_x * np.tile(s.K[:, :2], x.shape[1])[:, :, None]
    ok = np.all(np.isfinite(x), axis=(1, 2))
    J = np.full(x.shape + (2,), np.nan)
    J[ok] = measurement_jacobian(s.intrinsics, s.subset(ok).estimated, x[ok])
    n, k = x.shape[:2]
    return np.einsum("nkij,nkjl->nkil", J, L_x.reshape(n, k, 2, 6)).reshape(n, 2 * k, 6)


def _closed_loop_batch(fs, J, L_x, x_t, idx, baseline, depth, law, gain, nominal=None) -> np.ndarray:
    """M(e*) (N, 3, 3) at the indices ``idx``: one L* for every sensor unless the set's model depends on x* or the
    sensor is a layout other than the paper's cross (``nominal``: its ideal model, GoalImages.sensors.nominal)."""
    M = np.full((len(J), 3, 3), np.nan)
    if not fs.model_depends_on_desired and nominal is None:
        ideal = ServoLaw(fs, FeatureContext(L=baseline, Z_star=depth), law, gain)  # x* of the ideal sensor unused
        C = combination_matrix(ideal.L_star, ideal.W)
        right = np.linalg.pinv(C @ ideal.L_star)
        M[idx] = np.einsum("ij,njk,nkl,lm->nim", C, J[idx], L_x[idx], right)
        return M
    for i in idx:
        ctx = feature_context(fs, baseline, depth, x_t[i], sensor=nominal)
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
    distortion=(),
    distortion_errors=None,
    direction_errors_deg=None,
    layout: LaserLayout | None = None,
) -> BatchStabilityResult:
    """Vectorized direct route over N sensors sharing features, Z*, L (same numbers as :func:`direct_sigma`).

    Args:
        translations, rotations_deg: (N, 3) cross poses; intrinsics_errors: (N, 4) or None.
        distortion: the camera's lens (StabilityConfig.distortion); distortion_errors: (N, len(distortion)) errors
            of each sensor's estimate (StabilityConfig.distortion_error), or None (the lens known).
        direction_errors_deg: (N, K, 2) per-laser direction errors (deg, LaserCross.direction_errors_deg) or None.
        layout: the K lasers in L (LaserCross.layout); None: the paper's cross.
    """
    fs = as_feature_set(features)
    sc = StabilityConfig(features=fs.name, law=law, depth=depth, baseline=baseline, distortion=distortion).scenario()
    est = sc.intrinsics
    if distortion_errors is not None:
        err = np.asarray(distortion_errors, float).reshape(len(np.atleast_2d(translations)), -1)
        est = sc.intrinsics.with_distortion_error([err[:, i : i + 1] for i in range(err.shape[1])])
    sensors = SensorBatch.from_crosses(
        sc.intrinsics, baseline, translations, rotations_deg, direction_errors_deg, intrinsics_errors, est, layout
    )
    X_WC0 = initial_camera_pose(sc)
    goals = prepare_goals(sensors, depth, plane_in_camera(X_WC0.rotation().matrix(), X_WC0.translation(), N_W, D_W))
    errors = goals.errors()
    J, msgs = fs.jacobians_at_goal(goals.goal_batch())
    errors.update(msgs)
    ok = goals.ok & np.all(np.isfinite(J), axis=(1, 2))
    x_t, L_x = goals.x_star, goal_interaction_batch(goals)
    idx = np.flatnonzero(ok)
    M = _closed_loop_batch(fs, J, L_x, x_t, idx, baseline, depth, law, sc.gain, sensors.nominal())
    sigma = np.full((len(sensors), 3), np.nan, complex)
    if idx.size:
        sigma[idx] = np.array([sort_eigenvalues(s) for s in np.linalg.eigvals(M[idx])])
    stable = np.all(sigma.real > 0, axis=1) & np.all(np.isfinite(sigma), axis=1)
    return BatchStabilityResult(sigma, stable, errors, M)
