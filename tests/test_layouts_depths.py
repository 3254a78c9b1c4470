"""The depths feature set: the plane linear in the spots' depths along N parallel lasers, and the curvature a
central beam sees. Analytic route: closed forms, finite differences, Drake autodiff of the spot geometry."""

import dataclasses as dc

import numpy as np
import pytest
from test_interaction import true_interaction

from ptp_drake.config import Intrinsics, LaserCross, cross_layout, load_scenario, ring_layout
from ptp_drake.config.layout import Laser, LaserLayout
from ptp_drake.config.surface import SurfaceConfig
from ptp_drake.diagrams import make_sensor_model
from ptp_drake.errors import ConfigError, ServoTermination
from ptp_drake.features import FeatureContext, make_feature_set
from ptp_drake.features.depths import (
    depth_model,
    goal_interaction,
    plane_interaction,
    sphere_fit,
    spot_depths,
)
from ptp_drake.geometry import intersect_plane, normalized_points, plane_from_tilt, reference_points_X0
from ptp_drake.interaction import spots_interaction
from ptp_drake.sensor import Sensor
from ptp_drake.servo import run_of
from ptp_drake.simulate import simulate
from ptp_drake.stability.config import StabilityConfig
from ptp_drake.stability.direct import direct_sigma
from ptp_drake.stability.linearize import linearized_sigma
from ptp_drake.surfaces import Pose, make_surface

L, ZS = 0.15, 0.60
N_STAR = np.array([0.0, 0.0, 1.0])
FS = make_feature_set("depths")

#: The layouts of the tests: 3 lasers on a ring, mounted rotated (slanted rays in C), the paper's cross, and a
#: ring of 4 with a central beam mounted off the camera centre (the central beam observable).
LAYOUTS = {
    3: LaserCross(translation=[0.01, -0.02, 0.0], rpy_deg=[4.0, -3.0, 10.0], layout=ring_layout(3, 0.12)),
    4: LaserCross(baseline=L),
    5: LaserCross(translation=[0.03, 0.02, 0.0], layout=ring_layout(4, 0.12, central=True)),
}


def ctx_of(cross: LaserCross, intr: Intrinsics | None = None) -> FeatureContext:
    sensor = Sensor.from_cross(cross, intr or Intrinsics(), "test")
    x_star = normalized_points(intersect_plane(N_STAR, -ZS, sensor.p_CO, sensor.u_C))
    return FS.prepare(FeatureContext(L=L, Z_star=ZS, x_star=x_star, sensor=sensor))


def random_plane(rng):
    return plane_from_tilt(*np.radians(rng.uniform(-25, 25, 2)), rng.uniform(0.4, 1.3))


def test_value_is_the_plane_sets_gamma_alpha_beta_on_the_ideal_cross(rng):
    """On the paper's ideal cross (w = (0, 0, 1)), (q0, qx, qy) = (gamma, alpha, beta) of eq. 41, as the plane set
    reconstructs them by eq. 52, and = -(D, A, B) / C in closed form."""
    ideal = Sensor.ideal_cross(L)
    ctx = FeatureContext(L, ZS, normalized_points(intersect_plane(N_STAR, -ZS, ideal.p_CO, ideal.u_C)))
    plane = make_feature_set("plane")
    for _ in range(10):
        n, D = random_plane(rng)
        x = normalized_points(intersect_plane(n, D, ctx.sensor.p_CO, ctx.sensor.u_C))
        g, b, a = plane.value(x, ctx)
        np.testing.assert_allclose(FS.value(x, ctx), [g, a, b], atol=1e-9)
        np.testing.assert_allclose(FS.value(x, ctx), -np.array([D, n[0], n[1]]) / n[2], atol=1e-12)


@pytest.mark.parametrize("n_lasers", sorted(LAYOUTS))
def test_value_on_a_plane_is_its_closed_form_for_slanted_rays(n_lasers, rng):
    """q = -(D, A, B) / (n.w) for every parallel layout, w the rays' direction in C (mount rotated or not)."""
    ctx = ctx_of(LAYOUTS[n_lasers])
    w = ctx.sensor.u_C[0] / ctx.sensor.u_C[0, 2]
    for _ in range(5):
        n, D = random_plane(rng)
        x = normalized_points(intersect_plane(n, D, ctx.sensor.p_CO, ctx.sensor.u_C))
        np.testing.assert_allclose(FS.value(x, ctx), -np.array([D, n[0], n[1]]) / (n @ w), atol=1e-12)


@pytest.mark.parametrize("n_lasers", sorted(LAYOUTS))
def test_jacobian_matches_finite_differences(n_lasers, rng):
    ctx = ctx_of(LAYOUTS[n_lasers])
    h = 1e-7
    for _ in range(3):
        x = ctx.x_star + rng.normal(0.0, 0.01, ctx.x_star.shape)
        J = FS.jacobian(x, ctx)
        assert J.shape == (3, 2 * n_lasers)
        fd = np.column_stack(
            [
                (FS.value((x.ravel() + h * e).reshape(-1, 2), ctx) - FS.value((x.ravel() - h * e).reshape(-1, 2), ctx))
                / (2 * h)
                for e in np.eye(x.size)
            ]
        )
        np.testing.assert_allclose(J, fd, atol=1e-6 * np.max(np.abs(J)))


@pytest.mark.parametrize("n_lasers", sorted(LAYOUTS))
def test_interaction_model_matches_autodiff_of_the_spot_geometry(n_lasers, rng):
    """interaction_model (ds/dx L_x of the context sensor's rays) = d s / d v by autodiff through a rigid motion of
    the camera and the spot geometry; and = the closed form plane_interaction (eq. 12 through q(n, D))."""
    ctx = ctx_of(LAYOUTS[n_lasers])
    p_CO, u_C = ctx.sensor.p_CO, ctx.sensor.u_C
    for _ in range(4):
        n, D = random_plane(rng)
        L_s = FS.interaction_model(n, D, ctx)
        truth = true_interaction(lambda x: FS.value(x, ctx), n, D, p_CO, u_C)
        np.testing.assert_allclose(L_s, truth, atol=1e-10, rtol=1e-8)
        np.testing.assert_allclose(L_s, plane_interaction(n, D, u_C[0] / u_C[0, 2]), atol=1e-10)


@pytest.mark.parametrize("n_lasers", sorted(LAYOUTS))
def test_interaction_at_the_goal_is_the_closed_form(n_lasers):
    """L* by the chain rule equals the closed form of the module docstring, whatever the layout; with the lasers
    along the optical axis it does not depend on Z* (like eq. 116 at the goal); slanted rays add Z* w_xy."""
    cross = LAYOUTS[n_lasers]
    ctx = ctx_of(cross)
    w = ctx.sensor.u_C[0] / ctx.sensor.u_C[0, 2]
    np.testing.assert_allclose(FS.interaction_desired(ctx), goal_interaction(ZS, w[:2]), atol=1e-12)
    straight = ctx_of(LaserCross(translation=cross.translation, layout=cross.layout))  # rpy 0: w = (0, 0, 1)
    for Z in (0.3, 0.6, 1.2):
        L_Z = FS.interaction_model(N_STAR, -Z, straight)
        np.testing.assert_allclose(L_Z, [[0, 0, -1, 0, 0, 0], [0, 0, 0, 0, 1, 0], [0, 0, 0, -1, 0, 0]], atol=1e-12)
    if n_lasers == 3:  # the mount is rotated: the first row's rotation columns are -Z* w_y, Z* w_x
        assert abs(w[0]) > 0.03 and abs(w[1]) > 0.03
        np.testing.assert_allclose(FS.interaction_desired(ctx)[0, 3:5], [-ZS * w[1], ZS * w[0]], atol=1e-12)


def test_value_batch_is_value_row_by_row(rng):
    ctx = ctx_of(LAYOUTS[5])
    x = ctx.x_star + rng.normal(0.0, 0.01, (6,) + ctx.x_star.shape)
    x[2, 4] = ctx.sensor.u_C[4, :2] / ctx.sensor.u_C[4, 2]  # the central spot at its vanishing point: 1/Z = 0
    s, singular = FS.value_batch(x, ctx)
    assert list(singular) == [False, False, True, False, False, False]
    for i in np.flatnonzero(~singular):
        np.testing.assert_allclose(s[i], FS.value(x[i], ctx), atol=1e-14)
    with pytest.raises(ServoTermination, match="singular_features: depths: spot 5"):
        FS.value(x[2], ctx)


def test_curvature_needs_lasers_off_one_circle():
    """r^2 is linear in (1, X0x, X0y) for lasers on a circle (the circle's equation): the cross and a ring see no
    curvature, mounted anywhere; a ring with a central beam does, unless the beam passes through the camera
    centre (X0 = 0: left out, no depth)."""
    off = [0.03, 0.02, 0.0]
    cases = [
        (LaserCross(baseline=L), False, 4),
        (LaserCross(translation=off, layout=cross_layout(L)), False, 4),
        (LaserCross(translation=off, layout=ring_layout(6, 0.1)), False, 6),
        (LaserCross(translation=off, layout=ring_layout(4, 0.12, central=True)), True, 5),
        (LaserCross(layout=ring_layout(4, 0.12, central=True)), False, 4),
    ]
    for cross, curved, used in cases:
        model = depth_model(*cross.rays_C())
        assert (model.curvature, int(model.used.sum())) == (curved, used)
        X0 = reference_points_X0(*cross.rays_C())[model.used, :2]
        M4 = np.column_stack([np.ones(len(X0)), X0, np.sum(X0 * X0, axis=1)])
        assert np.linalg.matrix_rank(M4) == (4 if curved else 3)


def test_check_layout_refuses_non_parallel_and_collinear_lasers():
    FS.check_layout(LAYOUTS[3])
    FS.check_layout(LAYOUTS[5])
    slanted = LaserCross(layout=ring_layout(4, 0.1, slant_deg=5.0))
    with pytest.raises(ConfigError, match="features depths: works only with parallel lasers; this sensor has 4"):
        FS.check_layout(slanted)
    line = LaserCross(layout=LaserLayout([Laser([v, 0.0, 0.0]) for v in (-0.1, 0.05, 0.1)]))
    with pytest.raises(ConfigError, match="features depths: needs 3 lasers off the camera centre"):
        FS.check_layout(line)
    assert FS.layouts == "parallel"


def pinhole_project(intr, x):
    """Pixels of normalized points x (eq. 64 without a lens), float or AutoDiffXd."""
    return np.column_stack([intr.fku * x[:, 0] + intr.u0, intr.fkv * x[:, 1] + intr.v0])


def pinhole_normalize(intr, px):
    return np.column_stack([(px[:, 0] - intr.u0) / intr.fku, (px[:, 1] - intr.v0) / intr.fkv])


def closed_loop_sigmas(ctx, truth: Sensor, est: Intrinsics):
    """eig(L_s L*^+) at the goal two ways: the direct products ds/dx K L_x of the true spots, and autodiff of s
    through a rigid camera motion, the true rays and a pinhole seen with the estimated intrinsics."""
    p_CS = intersect_plane(N_STAR, -ZS, truth.p_CO, truth.u_C)
    K = np.tile([truth.intrinsics.fku / est.fku, truth.intrinsics.fkv / est.fkv], len(p_CS))
    L_x = spots_interaction(reference_points_X0(truth.p_CO, truth.u_C), p_CS, N_STAR)
    L_direct = FS.jacobian(ctx.x_star, ctx) @ np.diag(K) @ L_x

    def s_of(x):
        return FS.value(pinhole_normalize(est, pinhole_project(truth.intrinsics, x)), ctx)

    L_ad = true_interaction(s_of, N_STAR, -ZS, truth.p_CO, truth.u_C)
    L_hat_inv = np.linalg.pinv(FS.interaction_desired(ctx))
    return np.sort_complex(np.linalg.eigvals(L_direct @ L_hat_inv)), np.sort_complex(
        np.linalg.eigvals(L_ad @ L_hat_inv)
    )


def perturbed(cross: LaserCross) -> LaserCross:
    """The true sensor: ``cross`` mounted 5 mm and 2 deg off, its lasers 0.3 deg off parallel."""
    errors = [[0.3 * (-1) ** i, -0.2 * (-1) ** (i // 2)] for i in range(cross.n_lasers)]
    return LaserCross(
        baseline=cross.baseline,
        translation=[a + b for a, b in zip(cross.translation, (0.005, -0.004, 0.002))],
        rpy_deg=[a + b for a, b in zip(cross.rpy_deg, (1.5, -1.0, 2.0))],
        direction_errors_deg=errors,
        layout=cross.layout,
    )


@pytest.mark.parametrize("n_lasers", sorted(LAYOUTS))
def test_closed_loop_at_the_goal_direct_products_vs_autodiff(n_lasers):
    """sigma = eig(L_s L*^+) of the constant law (eq. 61) with a misaligned sensor and wrong intrinsics: the direct
    products equal autodiff through the geometry, and the loop is locally stable (Re sigma > 0)."""
    true_intr = Intrinsics()
    est = true_intr.with_errors(1.04, 0.97, 0.01, -0.01)
    truth = Sensor.from_cross(perturbed(LAYOUTS[n_lasers]), true_intr, "true")
    model = Sensor.from_cross(LAYOUTS[n_lasers], est, "model")
    p_CS = intersect_plane(N_STAR, -ZS, truth.p_CO, truth.u_C)
    x_star = pinhole_normalize(est, pinhole_project(true_intr, normalized_points(p_CS)))
    ctx = FS.prepare(FeatureContext(L=L, Z_star=ZS, x_star=x_star, sensor=model))
    direct, autodiff = closed_loop_sigmas(ctx, truth, est)
    np.testing.assert_allclose(direct, autodiff, atol=1e-9)
    assert np.all(direct.real > 0.5)


def test_closed_loop_on_the_cross_is_stability_directs():
    """For the paper's cross the project's direct route (stability.direct, ideal model of baseline L) gives the
    sigma of the autodiff route through the true geometry."""
    cfg = StabilityConfig(
        features="depths",
        translation=(0.02, -0.01, 0.01),
        rotation_deg=(4.0, -3.0, 8.0),
        intrinsics_error=(1.05, 0.96, 0.01, -0.02),
    )
    sc = cfg.scenario()
    est = sc.estimated_intrinsics()
    truth = Sensor.from_cross(sc.cross, sc.intrinsics, "true")
    p_CS = intersect_plane(N_STAR, -ZS, truth.p_CO, truth.u_C)
    x_star = pinhole_normalize(est, pinhole_project(sc.intrinsics, normalized_points(p_CS)))
    ctx = FS.prepare(FeatureContext(L=L, Z_star=ZS, x_star=x_star))
    _, autodiff = closed_loop_sigmas(ctx, truth, est)
    result = direct_sigma(cfg)
    np.testing.assert_allclose(np.sort_complex(result.sigma), autodiff, atol=1e-9)
    assert result.stable


# Curvature: a 5-laser layout (ring of 4 at 0.12 m and a central beam, mounted at (0.03, 0.02)) perpendicular to a
# sphere at Z* = 0.6 m; the spots from surfaces.Sphere (its own ray intersection), pixels of the default intrinsics.
CURVED = LAYOUTS[5]
X_WC_ABOVE = Pose(np.diag([1.0, -1.0, -1.0]), np.array([0.0, 0.0, ZS]))  # camera on +z_S looking down -z_S
PIXEL_NOISE, FRAMES, SEEDS = 0.1, 25, 40


def sphere_spots(sensor: Sensor, R: float, concave: bool = False) -> np.ndarray:
    surface = make_surface(SurfaceConfig(kind="sphere", radius=R, concave=concave))
    return np.asarray(surface.intersect(surface.pose(0.0), X_WC_ABOVE, sensor.p_CO, sensor.u_C), float)


@pytest.mark.parametrize("concave", [False, True])
@pytest.mark.parametrize("R", [0.5, 1.0, 2.0])
def test_noise_free_sphere_radius_and_axis_depth(R, concave):
    """The exact-sphere fit returns R (signed: < 0 concave); the paraboloid's curvature is 1/R plus the bias its
    fourth-order term predicts ((M4^+ r^4 / 8 R^3)[kappa]); its q0 is the axis depth Z* to 0.1 mm."""
    ctx = ctx_of(CURVED)
    model = FS.model(ctx)
    sign = -1.0 if concave else 1.0
    obs = FS.observed_surface(normalized_points(sphere_spots(ctx.sensor, R, concave)), ctx)
    assert obs["curvature_observable"]
    np.testing.assert_allclose(obs["sphere_radius"], sign * R, rtol=1e-8)
    assert abs(obs["axis_depth"] - ZS) < 1e-4
    r2 = np.sum(model.X0 * model.X0, axis=1)
    predicted_bias = sign * (model.P4 @ (r2 * r2))[3] / (8.0 * R**3)
    bias = obs["curvature"] - sign / R
    assert abs(bias - predicted_bias) < 0.1 * abs(predicted_bias)
    if R == 0.5:  # 2 % at R = 0.5 m: the paraboloid's radius is 0.490 m, why the exact sphere is fitted
        assert 0.015 < abs(bias) * R < 0.025


def predicted_kappa_std(model, Z, f_px: float, frames: int) -> float:
    """Std of kappa of the mean of ``frames`` images, to first order: dZ_i = -Z_i^2 / |X0_i| times the pixel noise
    along X0_i (sigma / f), through the kappa row of M4^+."""
    g = model.P4[3] * Z**2 / np.linalg.norm(model.X0, axis=1)
    return float(PIXEL_NOISE / f_px * np.linalg.norm(g) / np.sqrt(frames))


def noisy_radii(ctx, p_CS, intr):
    """(sphere radius, q0) of the mean depths over FRAMES noisy images, for SEEDS seeds."""
    model, px = FS.model(ctx), pinhole_project(intr, normalized_points(p_CS))
    out = []
    for seed in range(SEEDS):
        noise = np.random.default_rng(seed).normal(0.0, PIXEL_NOISE, (FRAMES,) + px.shape)
        x = np.stack([pinhole_normalize(intr, p) for p in px + noise])
        Z = spot_depths(x, model)[0].mean(axis=0)
        q = sphere_fit(Z, model, model.P4 @ Z)
        out.append((1.0 / q[3], q[0]))
    return np.array(out)


@pytest.mark.parametrize("R", [0.5, 1.0, 2.0])
def test_noisy_sphere_radius_over_seeds(R):
    """0.1 px of noise, 25 frames averaged, 40 seeds: the spread of the observed radius is the first-order
    prediction (to 30 %); q0 within 1 mm of the axis depth for every seed; the radius within 5 % of R for every
    seed at R = 0.5 m, and within 3.5 predicted sigma at 1 and 2 m (5 % is 1.8 and 0.9 sigma there)."""
    intr = Intrinsics()
    ctx = ctx_of(CURVED, intr)
    p_CS = sphere_spots(ctx.sensor, R)
    model = FS.model(ctx)
    sigma_R = predicted_kappa_std(model, p_CS[model.used, 2], intr.fku, FRAMES) * R * R
    radii, q0 = noisy_radii(ctx, p_CS, intr).T
    assert 0.7 < np.std(radii) / sigma_R < 1.3
    assert np.max(np.abs(q0 - ZS)) < 1e-3
    bound = 0.05 * R if R == 0.5 else 3.5 * sigma_R
    assert np.max(np.abs(radii - R)) < bound


def test_observed_surface_on_a_plane(rng):
    ctx = ctx_of(CURVED)
    n, D = random_plane(rng)
    obs = FS.observed_surface(normalized_points(intersect_plane(n, D, ctx.sensor.p_CO, ctx.sensor.u_C)), ctx)
    np.testing.assert_allclose(obs["normal"], n, atol=1e-12)
    np.testing.assert_allclose(obs["axis_depth"], -D / n[2], atol=1e-12)
    assert abs(obs["curvature"]) < 1e-9 and abs(obs["radius"]) > 1e9
    cross = FS.observed_surface(ctx_of(LAYOUTS[4]).x_star, ctx_of(LAYOUTS[4]))
    assert not cross["curvature_observable"] and cross["radius"] == np.inf and cross["sphere_radius"] is None


def test_desired_image_from_the_true_model_on_the_misaligned_cross():
    """With the true sensor as the model, s* predicted from the model alone is the measured one, and it is the
    desired plane itself, (Z*, 0, 0); the paper's ideal model (the cross of L along the axis) reads the misaligned
    sensor's x* as another plane (its s* is the model's), the servo's error e = s - s* being what it regulates."""
    sc = load_scenario("misaligned")
    true = Sensor.from_scenario(sc, "true")
    img = make_sensor_model(sc, "depths", true)
    mod = make_sensor_model(sc, "depths", true, desired="model")
    np.testing.assert_allclose(mod.ctx.x_star, img.ctx.x_star, atol=1e-14)
    np.testing.assert_allclose(mod.s_star, img.s_star, atol=1e-11)
    np.testing.assert_allclose(img.s_star, [sc.depth, 0.0, 0.0], atol=1e-12)
    ideal = make_sensor_model(sc, "depths")
    assert FS.rays(ideal.ctx) is Sensor.ideal_cross(sc.cross.baseline)
    np.testing.assert_allclose(ideal.s_star, FS.value(ideal.ctx.x_star, FeatureContext(L, ZS)), atol=1e-14)


# ---------------------------------------------------------------- the loop (noise-free, lambda = 0.6, T = 40 ms)
def run_scenario(layout, translation, surface=None):
    sc = load_scenario("ideal")
    sc.cross.layout, sc.cross.translation = layout, [float(v) for v in translation]
    if surface is not None:  # started near the part, as tests/test_curved.py
        sc.surface, sc.initial_tilt_deg, sc.initial_distance = surface, [-10.0, 5.0], sc.depth + 0.1
    return dc.replace(sc, gain=0.6, duration=30.0)


@pytest.mark.parametrize("n_lasers", [3, 5])
def test_simulate_converges_on_a_plane(n_lasers):
    """From the default first pose (30 deg, 1.05 m) to the goal; the summary reports what the set observes there."""
    cross = LAYOUTS[n_lasers]
    res = simulate(run_of(run_scenario(cross.layout, cross.translation), "depths", sensor="true"))
    assert res.reason == "converged", res.message
    s = res.summary()
    assert abs(s["final_depth_error_mm"]) < 1e-3 and s["final_parallelism_error_deg"] < 1e-4
    obs = s["observed_surface"]
    assert abs(obs["axis_depth"] - ZS) < 1e-6 and obs["curvature_observable"] == (n_lasers == 5)
    assert obs["radius"] is None if n_lasers == 3 else abs(obs["curvature"]) < 1e-6


def test_simulate_on_a_sphere_puts_the_axis_point_at_the_desired_depth_without_its_radius():
    """Sphere R = 0.5 m, no surface_radius: the 5-laser set ends with the surface on the optical axis at Z* (within
    the paraboloid's bias at the goal, 0.06 mm) and reports the radius it sees, the exact sphere's R and the
    paraboloid's, as observed_surface at the perpendicular goal pose (spots from surfaces.Sphere) does. The paper's
    cross cannot see curvature: it ends at Z* minus the sagitta at L (R - sqrt(R^2 - L^2) = 23.0 mm)."""
    R, sphere = 0.5, SurfaceConfig(kind="sphere", radius=0.5)
    res = simulate(run_of(run_scenario(CURVED.layout, CURVED.translation, sphere), "depths", sensor="true"))
    assert res.reason == "converged", res.message
    s = res.summary()
    assert abs(s["final_depth_error_mm"]) < 0.1 and s["normal_error_deg"] < 0.1
    ctx = ctx_of(CURVED)
    at_goal = FS.observed_surface(normalized_points(sphere_spots(ctx.sensor, R)), ctx)
    obs = s["observed_surface"]
    assert obs["sphere_radius"] == pytest.approx(R, rel=1e-6)
    assert obs["radius"] == pytest.approx(at_goal["radius"], rel=1e-3) and obs["radius"] < 0.495
    cross = simulate(run_of(run_scenario(None, (0, 0, 0), sphere), "depths", sensor="true")).summary()
    assert cross["final_depth_error_mm"] == pytest.approx(-1e3 * (R - np.sqrt(R * R - L * L)), abs=1e-3)


@pytest.mark.parametrize("law", ["constant", "current"])
@pytest.mark.parametrize("n_lasers", sorted(LAYOUTS))
def test_closed_loop_eigenvalues_linearize_vs_direct(n_lasers, law):
    """-lambda sigma at the goal: Drake's Linearize of the servo diagram (continuous loop) against the direct
    products of stability.direct, for a sensor mounted off its model (5 mm, 2 deg, intrinsics 3 % off; the
    5-laser model knows the mount's offset, so it sees curvature); stable."""
    cross = LAYOUTS[n_lasers]
    model = Sensor.from_cross(cross, Intrinsics().with_errors(1.03, 0.98, 0.005, -0.005), "model")
    p = perturbed(cross)
    cfg = StabilityConfig(
        "depths", law, translation=p.translation, rotation_deg=p.rpy_deg, layout=cross.layout, sensor=model
    )
    a, b = linearized_sigma(cfg), direct_sigma(cfg)
    np.testing.assert_allclose(np.sort_complex(a.sigma), np.sort_complex(b.sigma), atol=1e-8)
    assert a.stable and b.stable


def test_translation_region_of_the_cross_is_the_direct_routes():
    """The ideal model of the cross is stable exactly for |t_x|, |t_y| < L (constant law, direct route on a grid
    of offsets, off the boundary)."""
    grid = np.array([-1.6, -1.1, -0.9, -0.4, 0.0, 0.5, 0.95, 1.05, 2.0]) * L
    for tx in grid:
        for ty in grid[::2]:
            stable = direct_sigma(StabilityConfig("depths", translation=(tx, ty, 0.0))).stable
            assert stable == bool(FS.translation_region(tx, ty, L)), (tx, ty)


@pytest.mark.parametrize("n_lasers", [3, 5])
def test_batched_goal_values_are_make_sensor_models(n_lasers, rng):
    """goal.prepare_goals + GoalImages.values (value_batch on (M, N, 2), the nominal model of the layout) against
    make_sensor_model of each mount (the Drake route's s*), to 1e-13."""
    from ptp_drake.geometry import plane_in_camera
    from ptp_drake.goal import SensorBatch, prepare_goals
    from ptp_drake.poses import D_W, N_W, initial_camera_pose

    layout = LAYOUTS[n_lasers].layout
    M = 4
    t = rng.uniform(-0.02, 0.02, (M, 3)) + [0.03, 0.02, 0.0]
    rpy, dirs = rng.uniform(-4, 4, (M, 3)), rng.uniform(-0.5, 0.5, (M, n_lasers, 2))
    scenarios = []
    for i in range(M):
        sc = load_scenario("ideal")
        sc.cross = LaserCross(translation=t[i].tolist(), rpy_deg=rpy[i].tolist(), layout=layout)
        sc.cross.direction_errors_deg = dirs[i].tolist()
        scenarios.append(sc.validate())
    X = [initial_camera_pose(sc) for sc in scenarios]
    R_WC, p_WC = np.array([x.rotation().matrix() for x in X]), np.array([x.translation() for x in X])
    base = scenarios[0]
    sensors = SensorBatch.from_crosses(base.intrinsics, base.cross.baseline, t, rpy, dirs, layout=layout)
    goals = prepare_goals(sensors, base.depth, plane_in_camera(R_WC, p_WC, N_W, D_W), base.image_bounds)
    s_star = goals.values(FS)
    assert goals.ok.all()
    for i, sc in enumerate(scenarios):
        np.testing.assert_allclose(s_star[i], make_sensor_model(sc, "depths").s_star, rtol=0, atol=1e-13)


def test_batched_direct_route_is_the_direct_route_and_names_the_singular_spot():
    """stability.batch (jacobians_at_goal vectorized over the sensors) against direct_sigma, sensor by sensor; a
    cross translated by L along y puts laser 3 on the optical axis: its spot is at its vanishing point."""
    from ptp_drake.stability.batch import direct_sigma_batch
    from ptp_drake.stability.config import NoEquilibriumError

    t = [(0.0, L, 0.0), (0.02, -0.01, 0.0), (0.05, 0.03, 0.01)]
    r = [(0.0, 0.0, 0.0), (3.0, -2.0, 5.0), (-4.0, 6.0, 1.0)]
    out = direct_sigma_batch("depths", t, r)
    assert list(out.errors) == [0] and "singular_features: depths: spot 3" in out.errors[0]
    with pytest.raises(NoEquilibriumError, match="depths: spot 3"):
        direct_sigma(StabilityConfig("depths", translation=t[0]))
    for i in (1, 2):
        ref = direct_sigma(StabilityConfig("depths", translation=t[i], rotation_deg=r[i])).sigma
        np.testing.assert_allclose(np.sort_complex(out.sigma[i]), np.sort_complex(ref), atol=1e-12)
