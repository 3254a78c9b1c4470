"""Interaction matrices: analytic forms vs Drake autodiff of the true geometry, and vs the print."""

import numpy as np
import pytest
from pydrake.autodiffutils import AutoDiffXd
from pydrake.math import RigidTransform_, RollPitchYaw, RollPitchYaw_

from ptp_drake.diagrams import make_sensor_model
from ptp_drake.features import FEATURE_SETS, FeatureContext, make_feature_set
from ptp_drake.geometry import intersect_plane, laser_rays_C, normalized_points, plane_from_tilt, reference_points_X0
from ptp_drake.interaction import spots_interaction
from ptp_drake.scalar import jacobian

L, ZS = 0.15, 0.60


def true_interaction(fn, n, D, p_CO, u_C):
    """d s / d v by autodiff through a Drake rigid motion of the camera (independent of eq. 12)."""

    def s_of(delta):
        X = RigidTransform_[AutoDiffXd](RollPitchYaw_[AutoDiffXd](delta[3:]), delta[:3])
        R, p = X.rotation().matrix(), X.translation()
        return fn(normalized_points(intersect_plane(R.T @ n, n @ p + D, p_CO, u_C)))

    return jacobian(s_of, np.zeros(6))


def ideal_ctx():
    p_CO, u_C = laser_rays_C(L, np.eye(3), np.zeros(3))
    x_star = normalized_points(intersect_plane(np.array([0, 0, 1.0]), -ZS, p_CO, u_C))
    return FeatureContext(L, ZS, x_star), p_CO, u_C


def random_plane(rng):
    n, D = plane_from_tilt(*np.radians(rng.uniform(-25, 25, 2)), rng.uniform(0.4, 1.3))
    return n, D


def test_point_interaction_eq18_matches_autodiff_for_misaligned_lasers(rng):
    for _ in range(20):
        R = RollPitchYaw(np.radians(rng.uniform(-15, 15, 3))).ToRotationMatrix().matrix()
        p_CO, u_C = laser_rays_C(L, R, rng.uniform(-0.05, 0.05, 3), np.radians(rng.uniform(-2, 2, (4, 2))))
        n, D = random_plane(rng)
        X0 = reference_points_X0(p_CO, u_C)
        analytic = spots_interaction(X0, intersect_plane(n, D, p_CO, u_C), n)
        truth = true_interaction(lambda x: x.reshape(8), n, D, p_CO, u_C)
        np.testing.assert_allclose(analytic, truth, atol=1e-12, rtol=1e-9)


@pytest.mark.parametrize("name", list(FEATURE_SETS))
def test_ideal_model_interaction_matches_autodiff_at_random_poses(name, rng):
    """interaction_model (eqs. 42, 116 or chain rule) equals d s/d v of the true geometry."""
    fs = make_feature_set(name)
    ctx, p_CO, u_C = ideal_ctx()
    fs.prepare(ctx)
    for _ in range(8):
        n, D = random_plane(rng)
        truth = true_interaction(lambda x: fs.value(x, ctx), n, D, p_CO, u_C)
        np.testing.assert_allclose(fs.interaction_model(n, D, ctx), truth, atol=1e-10, rtol=1e-8)


@pytest.mark.parametrize("name", [n for n in FEATURE_SETS if n != "plane"])
def test_feature_jacobians_match_autodiff(name, misaligned, rng):
    sensor = make_sensor_model(misaligned, name)
    fs, ctx = sensor.features, sensor.ctx
    for _ in range(5):
        x = ctx.x_star + rng.normal(0, 0.02, (4, 2))
        np.testing.assert_allclose(
            fs.jacobian(x, ctx), jacobian(lambda z: fs.value(z.reshape(4, 2), ctx), x), atol=1e-9, rtol=1e-9
        )


def test_decoupled_eq125_equals_eq116(rng):
    """L_s(e) of eq. 125 is eq. 116 with the plane of eqs. 122-124."""
    fs = make_feature_set("decoupled")
    ctx, _, _ = ideal_ctx()
    s_star = fs.value(ctx.x_star, ctx)
    for _ in range(10):
        n, D = random_plane(rng)
        _, p_CS = __import__("ptp_drake.interaction", fromlist=["ideal_spots"]).ideal_spots(L, n, D)
        e = fs.value(normalized_points(p_CS), ctx) - s_star
        n_hat, D_hat = fs.estimate_plane(None, None, e, ctx)
        np.testing.assert_allclose(n_hat, n, atol=1e-12)
        np.testing.assert_allclose(D_hat, D, atol=1e-12)
        np.testing.assert_allclose(fs.interaction_from_error(e, ctx), fs.interaction_model(n, D, ctx), atol=1e-10)


# The paper's printed L* (eqs. 43, 59, 75, 106, 127), typos corrected as listed in the README.
r2 = np.sqrt(2.0)
PAPER_L_STAR = {
    "plane": [[0, 0, -1, 0, 0, 0], [0, 0, 0, -1, 0, 0], [0, 0, 0, 0, 1, 0]],
    "points": [
        [0, 0, L / ZS**2, L**2 / ZS**2, 0, 0],
        [0, 0, -L / ZS**2, 0, -(L**2) / ZS**2, 0],
        [0, 0, -L / ZS**2, L**2 / ZS**2, 0, 0],
        [0, 0, L / ZS**2, 0, -(L**2) / ZS**2, 0],
    ],
    "points-combination": [
        [0, 0, 2 * L / ZS**2, 0, 0, 0],
        [0, 0, 0, 2 * L**2 / ZS**2, 0, 0],
        [0, 0, 0, 0, -2 * L**2 / ZS**2, 0],
    ],
    "area-angles": [[0, 0, -1 / (r2 * L), 0, 0, 0], [0, 0, 0, r2, 0, 0], [0, 0, 0, 0, r2, 0]],
    "decoupled": [[0, 0, -2 / L, 0, 0, 0], [0, 0, 0, -2, 0, 0], [0, 0, 0, 0, 2, 0]],
    "corrected": [[0, 0, -2 / L, 0, 0, 0], [0, 0, 0, -2, 0, 0], [0, 0, 0, 0, 2, 0]],
    "depths": [[0, 0, -1, 0, 0, 0], [0, 0, 0, 0, 1, 0], [0, 0, 0, -1, 0, 0]],  # not the paper's: eq. 43 as (γ, α, β)
}


@pytest.mark.parametrize("name", list(FEATURE_SETS))
def test_L_star_equals_paper(name):
    ctx, _, _ = ideal_ctx()
    fs = make_feature_set(name)
    np.testing.assert_allclose(fs.interaction_desired(fs.prepare(ctx)), PAPER_L_STAR[name], atol=1e-12)


def test_points_combination_eq74_has_L_star_D_W_but_is_not_eq83():
    """Eqs. 78-81 hold for f of eq. 74, but Q = D W L*^+ (eq. 83) is another combination.

    Eq. 82 uses L* L*^+ = I_k, false for k = 4 > rank 3; eq. 83 gives the first
    row 0.5 (y1 - x2 - y3 + x4), not x4 - x2.
    """
    ctx, _, _ = ideal_ctx()
    Ls = make_feature_set("points").interaction_desired(ctx)
    W = np.eye(6)[2:5]
    Dm = np.diag([2 * L / ZS**2, 2 * L**2 / ZS**2, -2 * L**2 / ZS**2])
    Q74 = make_feature_set("points-combination").Q_EQ74
    np.testing.assert_allclose(Q74 @ Ls, Dm @ W, atol=1e-12)
    Q83 = Dm @ W @ np.linalg.pinv(Ls)
    np.testing.assert_allclose(Q83 @ Ls, Dm @ W, atol=1e-12)
    np.testing.assert_allclose(Q83[0], [0.5, -0.5, -0.5, 0.5], atol=1e-12)
    np.testing.assert_allclose(Q83[1:], Q74[1:], atol=1e-12)
