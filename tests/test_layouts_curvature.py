"""The curvature layout (report/layouts.py: a ring of 4 lasers and a central beam mounted 7 cm off the camera
centre) in `simulate`: on spheres with 0.1 px of pixel noise, without the radius, `depths` reports the radius it
observes within 5 % (the requirement) and puts the axis point at Z*; on a plane `plane` and `depths` converge.
The observed surface is the mean image of the last OBSERVED_WINDOW_S seconds, flagged when it has not settled."""

import numpy as np
import pytest

from ptp_drake.config import Intrinsics
from ptp_drake.config.surface import SurfaceConfig
from ptp_drake.features import FeatureContext, make_feature_set
from ptp_drake.report.layouts import (
    PIXEL_NOISE,
    SPHERE_START,
    capability_rows,
    curvature_cross,
    layout_cases,
    scenario_of,
    sphere_run,
)
from ptp_drake.sensor import Sensor
from ptp_drake.servo import run_of
from ptp_drake.simulate import OBSERVED_WINDOW_S, simulate

ZS = 0.60


@pytest.mark.parametrize("R", [0.5, 1.0, 2.0])
def test_noisy_sphere_radius_within_5_percent_and_axis_point_at_z_star(R):
    """0.1 px, 20 s from 2 cm and (-3, 2) deg off, seed 0; the seed study of docs/layouts.md (200 seeds per
    radius) has a worst error of 0.9 / 1.9 / 3.7 % at R = 0.5 / 1 / 2 m. The axis point ends at Z* within 1 mm
    (the true distance along the optical axis, not the features) and the observed axis depth agrees."""
    r = sphere_run(R, seed=0)
    assert r["reason"] == "converged" and r["settled"]
    assert r["frames"] == round(OBSERVED_WINDOW_S / scenario_of(curvature_cross(), 1.0).period)
    assert abs(r["sphere_radius_m"] - R) < 0.05 * R
    assert abs(r["final_depth_error_mm"]) < 1.0 and abs(r["axis_depth_error_mm"]) < 1.0


def pinhole_normalize(intr: Intrinsics, px: np.ndarray) -> np.ndarray:
    return np.column_stack([(px[:, 0] - intr.u0) / intr.fku, (px[:, 1] - intr.v0) / intr.fkv])


def test_observed_surface_is_the_mean_image_of_the_last_window():
    """summary.json's observed_surface is the set's observed_surface at the mean of the last OBSERVED_WINDOW_S / T
    logged pixel rows (normalized here by the pinhole model of the default intrinsics)."""
    sc = scenario_of(curvature_cross(), SPHERE_START["duration"], pixel_noise_std=PIXEL_NOISE, seed=3,
                     surface=SurfaceConfig(kind="sphere", radius=1.0), initial_tilt_deg=SPHERE_START["initial_tilt_deg"])  # fmt: skip
    sc.initial_distance = ZS + SPHERE_START["dz"]
    res = simulate(run_of(sc, "depths", sensor="true"))
    obs = res.summary()["observed_surface"]
    n = round(OBSERVED_WINDOW_S / sc.period)
    assert len(res.pixels) > 2 * n and np.std(res.pixels[-n:, 0]) > 0.5 * PIXEL_NOISE  # noisy frames
    fs = make_feature_set("depths")
    sensor = Sensor.from_cross(sc.cross, Intrinsics(), "true")
    ctx = fs.prepare(FeatureContext(L=sc.cross.baseline, Z_star=ZS, sensor=sensor))
    mine = fs.observed_surface(pinhole_normalize(Intrinsics(), res.pixels[-n:].mean(axis=0).reshape(-1, 2)), ctx)
    assert obs["frames"] == n
    for key in ("axis_depth", "curvature", "sphere_radius"):
        assert obs[key] == pytest.approx(mine[key], rel=1e-9)


def test_a_window_still_converging_is_flagged_not_reported():
    """From (-10, 5) deg and 10 cm off, 8 s: the error still falls by > 10x over the last 6 s (from the run's own
    e), so observed_surface says it has not settled and gives no radius; the same start for 30 s settles."""
    sphere = SurfaceConfig(kind="sphere", radius=1.0)
    sc = scenario_of(curvature_cross(), 8.0, surface=sphere, initial_tilt_deg=[-10.0, 5.0])
    sc.initial_distance = ZS + 0.1
    res = simulate(run_of(sc, "depths", sensor="true"))
    w = res.t >= res.t[-1] - OBSERVED_WINDOW_S + 1e-9
    norms = np.linalg.norm(res.e[w], axis=1)
    assert norms[0] > 10.0 * norms[-1]
    obs = res.summary()["observed_surface"]
    assert obs["settled"] is False and "not settled" in obs["message"] and "sphere_radius" not in obs
    sc.duration = 30.0
    late = simulate(run_of(sc, "depths", sensor="true")).summary()["observed_surface"]
    assert late["settled"] and late["sphere_radius"] == pytest.approx(1.0, rel=1e-6)


@pytest.mark.parametrize("features", ["plane", "depths"])
def test_curvature_layout_converges_on_a_plane(features):
    """Noise-free, from the default first pose (30 deg, 1.05 m), 30 s, the true sensor as the model: at Z* and
    parallel; depths observes no curvature there."""
    s = simulate(run_of(scenario_of(curvature_cross(), 30.0), features, sensor="true")).summary()
    assert s["reason"] == "converged", s["message"]
    assert abs(s["final_depth_error_mm"]) < 1e-3 and s["final_parallelism_error_deg"] < 1e-4
    if features == "depths":
        obs = s["observed_surface"]
        assert obs["settled"] and obs["curvature_observable"] and abs(obs["curvature"]) < 1e-6


def test_capability_table_follows_each_sets_layouts():
    """'any' and 'parallel' take the three sensors (all of parallel lasers), 'cross' only the paper's cross, and a
    refusal names the set and the sensor's number of lasers."""
    counts = {"3-laser ring": 3, "paper's cross": 4, "5-laser, central beam": 5}
    assert set(counts) == set(layout_cases())
    for row in capability_rows():
        for label, refusal in row["refusals"].items():
            accepted = row["layouts"] in ("any", "parallel") or label == "paper's cross"
            assert (refusal is None) == accepted, (row, label)
            if refusal is not None:
                assert row["features"] in refusal and f"{counts[label]} lasers" in refusal


def test_predicted_radius_std_is_the_spread_of_static_mean_images():
    """report.layouts.predicted_radius_std (features.depths.kappa_std times R^2) against 300 seeds of the exact
    sphere fitted to the mean depths of 150 noisy images of the perpendicular goal (spots from surfaces.Sphere,
    pixels by the pinhole model here): to 15 % (the std of a 300-sample std is 4 %)."""
    from ptp_drake.features.depths import depth_model, sphere_fit, spot_depths
    from ptp_drake.geometry import normalized_points
    from ptp_drake.report.layouts import predicted_radius_std
    from ptp_drake.surfaces import Pose, make_surface

    R, n, intr = 2.0, round(OBSERVED_WINDOW_S / 0.04), Intrinsics()
    sensor = Sensor.from_cross(curvature_cross(), intr, "true")
    surface = make_surface(SurfaceConfig(kind="sphere", radius=R))
    X_WC = Pose(np.diag([1.0, -1.0, -1.0]), np.array([0.0, 0.0, ZS]))
    x = normalized_points(np.asarray(surface.intersect(surface.pose(0.0), X_WC, sensor.p_CO, sensor.u_C), float))
    px = np.column_stack([intr.u0 + intr.fku * x[:, 0], intr.v0 + intr.fkv * x[:, 1]])
    model, radii = depth_model(sensor.p_CO, sensor.u_C), []
    for seed in range(300):
        noisy = px + np.random.default_rng(seed).normal(0.0, PIXEL_NOISE, (n,) + px.shape)
        Z = spot_depths(np.stack([pinhole_normalize(intr, p) for p in noisy]), model)[0].mean(axis=0)
        radii.append(1.0 / sphere_fit(Z, model, model.P4 @ Z)[3])
    assert np.std(radii) == pytest.approx(predicted_radius_std(curvature_cross(), R, n), rel=0.15)
