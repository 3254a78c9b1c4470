"""Calibration of the laser lines: the sensor file, the fit, its standard errors, the degeneracy
checks and the servo loop with an estimated sensor model."""

import dataclasses as dc
import json
import re

import numpy as np
import pytest

from ptp_drake.calibration.fit import (
    LINE_NAMES,
    calibrate,
    cross_theta_in_gauge,
    line_theta,
    rays_from_theta,
)
from ptp_drake.calibration.observations import (
    Observations,
    ViewPlan,
    check_observations,
    observations_from_geometry,
    read_observations,
    write_observations,
)
from ptp_drake.cli.main import main
from ptp_drake.config import Intrinsics, LaserCross, load_scenario
from ptp_drake.config.sensor import cross_sensor_file, load_sensor_file, save_sensor_file
from ptp_drake.diagrams import make_sensor_model
from ptp_drake.errors import ConfigError
from ptp_drake.features import FEATURE_SETS
from ptp_drake.geometry import intersect_plane, laser_rays_C, normalized_points, plane_from_tilt
from ptp_drake.scalar import jacobian
from ptp_drake.sensor import Sensor, line_errors
from ptp_drake.stability import StabilityConfig, linearized_sigma

SCENARIO = load_scenario("misaligned-in-image")
CROSS = SCENARIO.cross
INTR = SCENARIO.intrinsics
GAUGE = CROSS.translation[2]
TRUTH = Sensor.from_cross(CROSS, INTR)
#: A sensor the cross model cannot describe: the Section 9 laser direction errors (up to 0.5 deg) on the cross.
SKEWED = dc.replace(CROSS, direction_errors_deg=[[0.5, -0.3], [-0.4, 0.2], [0.3, 0.5], [-0.2, -0.4]])


def _obs(truth: Sensor, seed: int, noise: float = 0.3, plan: ViewPlan = ViewPlan()) -> Observations:
    rng = np.random.default_rng(seed)
    n, d = plan.planes(rng)
    return observations_from_geometry(truth.p_CO, truth.u_C, INTR, n, d, noise, rng)


def test_sensor_file_round_trip(tmp_path):
    """The YAML file reproduces the rays of laser_rays_C (eqs. 202-203); lines cross Z = 0 with unit +Z directions."""
    for cross, model in ((CROSS, "cross"), (SKEWED, "lines")):
        sf = cross_sensor_file(cross, INTR)
        assert sf.model == model
        save_sensor_file(sf, tmp_path / "s.yaml")
        m = Sensor.from_file(load_sensor_file(tmp_path / "s.yaml"))
        X = cross.X_CL()
        p, u = laser_rays_C(cross.baseline, X.rotation().matrix(), X.translation(), cross.direction_errors())
        ep, ea = line_errors(m, Sensor(INTR, p, u), 0.6)
        assert ep.max() < 1e-15 and ea.max() < 1e-15
        np.testing.assert_allclose(m.u_C, u, atol=1e-15)
        assert np.all(m.p_CO[:, 2] == 0.0) and np.all(m.u_C[:, 2] > 0)


def test_observations_csv_round_trip(tmp_path):
    obs = _obs(TRUTH, 0)
    write_observations(obs, tmp_path / "OBS.csv")
    back = read_observations(tmp_path / "OBS.csv")
    for f in dc.fields(Observations):
        np.testing.assert_array_equal(getattr(back, f.name), getattr(obs, f.name))
    assert (tmp_path / "OBS.csv").read_text().splitlines()[0] == "view,nx,ny,nz,d,laser,u,v"


@pytest.mark.parametrize("model, cross", [("cross", CROSS), ("lines", CROSS), ("lines", SKEWED)])
def test_noise_free_observations_give_the_exact_lines(model, cross):
    """Without noise the refined parameters are the true ones (cross: in the gauge t_z = 0.03 m)."""
    truth = Sensor.from_cross(cross, INTR)
    res = calibrate(_obs(truth, 3, noise=0.0), INTR, model, GAUGE)
    expected = cross_theta_in_gauge(cross, GAUGE) if model == "cross" else line_theta(truth.p_CO, truth.u_C)
    np.testing.assert_allclose(res.theta, expected, atol=1e-9)
    ep, ea = line_errors(res.sensor(), truth, SCENARIO.depth)
    assert ep.max() < 1e-9 and ea.max() < 1e-9
    assert res.rms_px < 1e-6 and not res.rejected


def test_cross_gauge_moves_the_origin_along_the_lasers():
    """Moving the cross origin along its lasers (t -> t + s u) leaves every line unchanged: that is the gauge."""
    th = cross_theta_in_gauge(CROSS, -0.2)
    p, u = rays_from_theta("cross", th, -0.2)
    np.testing.assert_allclose(line_theta(p, u), line_theta(TRUTH.p_CO, TRUTH.u_C), atol=1e-15)


def test_misaligned_cross_recovered_within_half_a_millimetre():
    """Must show: 10 views (0.65-1.2 m, tilts <= 15 deg), 0.3 px, spots outside the image dropped; every laser line
    within 0.5 mm at Z* and 0.05 deg, over 20 seeds (cross model). Measured: <= 0.20 mm, <= 0.035 deg."""
    worst_p = worst_a = 0.0
    for seed in range(20):
        res = calibrate(_obs(TRUTH, seed), INTR, "cross", GAUGE)
        ep, ea = line_errors(res.sensor(), TRUTH, SCENARIO.depth)
        worst_p, worst_a = max(worst_p, ep.max()), max(worst_a, np.degrees(ea.max()))
    assert worst_p < 0.5e-3 and worst_a < 0.05


def test_independent_lines_recovered_within_half_a_millimetre():
    """The 16-parameter `lines` model on non-parallel lasers: 0.5 mm at Z*; the direction, with 4 free slopes per
    laser from 10 points, within 0.1 deg (measured <= 0.43 mm and <= 0.08 deg over 20 seeds)."""
    truth = Sensor.from_cross(SKEWED, INTR)
    worst_p = worst_a = 0.0
    for seed in range(20):
        res = calibrate(_obs(truth, seed), INTR, "lines", GAUGE)
        ep, ea = line_errors(res.sensor(), truth, SCENARIO.depth)
        worst_p, worst_a = max(worst_p, ep.max()), max(worst_a, np.degrees(ea.max()))
    assert worst_p < 0.5e-3 and worst_a < 0.1


@pytest.mark.parametrize("model, cross", [("cross", CROSS), ("lines", SKEWED)])
def test_two_sigma_intervals_cover_the_truth(model, cross):
    """Must show: the 2-sigma intervals of every parameter (and of the 16 line parameters, propagated for
    `cross`) cover the true value in >= 85 % of 20 seeds (nominal 95.4 %)."""
    truth = Sensor.from_cross(cross, INTR)
    th_true = cross_theta_in_gauge(cross, GAUGE) if model == "cross" else line_theta(truth.p_CO, truth.u_C)
    lt_true = line_theta(truth.p_CO, truth.u_C)
    hits, line_hits = [], []
    for seed in range(20):
        res = calibrate(_obs(truth, seed), INTR, model, GAUGE)
        hits.append(np.abs(res.theta - th_true) <= 2 * res.standard_errors)
        line_hits.append(np.abs(res.line_theta - lt_true) <= 2 * res.line_standard_errors)
    cover, line_cover = np.mean(hits, axis=0), np.mean(line_hits, axis=0)
    assert cover.min() >= 0.85, dict(zip(res.names, cover))
    assert line_cover.min() >= 0.85, dict(zip(LINE_NAMES, line_cover))


def test_outlier_is_rejected_and_the_fit_equals_the_fit_without_it():
    obs = _obs(TRUTH, 5)
    bad = obs.subset(np.ones(len(obs), bool))
    bad.uv = bad.uv.copy()
    bad.uv[7] += [25.0, -15.0]
    res = calibrate(bad, INTR, "cross", GAUGE)
    assert [(r.view, r.laser) for r in res.rejected] == [(int(obs.view[7]), int(obs.laser[7]))]
    keep = np.ones(len(obs), bool)
    keep[7] = False
    ref = calibrate(obs.subset(keep), INTR, "cross", GAUGE)
    np.testing.assert_allclose(res.theta, ref.theta, atol=1e-10)
    np.testing.assert_allclose(res.standard_errors, ref.standard_errors, rtol=1e-6)


def _degenerate(kind: str) -> Observations:
    obs = _obs(TRUTH, 1)
    if kind == "one plane":
        n, d = plane_from_tilt(np.radians(5.0), np.radians(-3.0), 0.9)
        rows = observations_from_geometry(
            TRUTH.p_CO, TRUTH.u_C, INTR, np.tile(n, (6, 1)), np.full(6, d), 0.3, np.random.default_rng(0)
        )
        return rows
    if kind == "one view":
        keep = (obs.laser != 2) | (obs.view == obs.view[obs.laser == 2][0])
        return obs.subset(keep)
    obs.n, obs.uv = obs.n.copy(), obs.uv.copy()
    if kind == "normal":
        obs.n[obs.view == 3] *= 1.01
    if kind == "outside":
        obs.uv[4] = [391.0, 600.0]
    return obs


@pytest.mark.parametrize(
    "kind, reason",
    [
        ("one plane", "every view has the same plane"),
        ("one view", "laser 2 is seen in 1 view(s)"),
        ("normal", "must be a unit vector"),
        ("outside", "is outside the 782x582 image"),
    ],
)
def test_degenerate_observations_are_refused_with_the_reason(kind, reason, tmp_path, capsys):
    obs = _degenerate(kind)
    with pytest.raises(ConfigError, match=re.escape(reason)):
        calibrate(obs, INTR, "cross", GAUGE)
    write_observations(obs, tmp_path / "OBS.csv")
    code = main(
        ["calibrate", "--observations", str(tmp_path / "OBS.csv"), "--scenario", "misaligned-in-image"]
        + ["--out", str(tmp_path / "s.yaml")]
    )
    err = capsys.readouterr().err
    assert code == 2 and reason in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert not (tmp_path / "s.yaml").exists()


def test_bad_csv_is_refused(tmp_path):
    (tmp_path / "a.csv").write_text("view,nx,ny,nz,d,laser,u\n0,0,0,1,-1,1,3\n")
    with pytest.raises(ConfigError, match="header"):
        read_observations(tmp_path / "a.csv")
    (tmp_path / "b.csv").write_text("view,nx,ny,nz,d,laser,u,v\n0,0,0,1,-1,1.5,3,4\n")
    with pytest.raises(ConfigError, match="line 2, column laser"):
        read_observations(tmp_path / "b.csv")
    obs = _obs(TRUTH, 2)
    obs.laser = obs.laser.copy()
    obs.laser[0] = 5
    with pytest.raises(ConfigError, match="laser must be 1, 2, 3 or 4"):
        check_observations(obs, INTR)


def test_cli_json_fields(tmp_path, capsys):
    obs = _obs(TRUTH, 4)
    write_observations(obs, tmp_path / "OBS.csv")
    args = ["calibrate", "--observations", str(tmp_path / "OBS.csv"), "--scenario", "misaligned-in-image"]
    assert main(args + ["--out", str(tmp_path / "s.yaml"), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    res = calibrate(obs, INTR, "cross", GAUGE)
    assert out["rms_px"] == pytest.approx(res.rms_px, rel=1e-12)
    np.testing.assert_allclose(out["translation"], [res.theta[3], res.theta[4], GAUGE], atol=1e-15)
    np.testing.assert_allclose(out["rpy_deg"], np.degrees(res.theta[:3]), atol=1e-12)
    m = Sensor.from_file(load_sensor_file(tmp_path / "s.yaml"))
    for k, line in enumerate(out["lines"]):
        assert line["laser"] == k + 1 and line["point"][2] == 0.0 and line["direction"][2] > 0
        np.testing.assert_allclose(line["point"], m.p_CO[k], atol=1e-15)
        assert np.linalg.norm(line["direction"]) == pytest.approx(1.0, abs=1e-15)
    assert main(args + ["--out", str(tmp_path / "l.yaml"), "--json", "--model", "lines"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert "translation" not in out and len(out["lines"]) == 4 and len(out["standard_errors"]) == 16


def test_simulate_writes_the_observations_and_the_estimate(tmp_path, capsys):
    args = ["calibrate", "--simulate", "--scenario", "misaligned-in-image", "--views", "10", "--seed", "7"]
    assert main(args + ["--out", str(tmp_path), "--json", "--sensing", "analytic"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert max(out["truth_errors"]["position_mm_at_depth"]) < 0.5
    res = calibrate(read_observations(tmp_path / "OBS.csv"), INTR, "cross", GAUGE)
    assert out["rms_px"] == pytest.approx(res.rms_px, rel=1e-9)
    assert load_sensor_file(tmp_path / "true_sensor.yaml").cross == CROSS


def test_model_plane_estimate_is_exact_and_differentiable():
    """The model's triangulated plane (eq. 41 parameters) equals the true plane; its AutoDiffXd derivative matches
    central finite differences."""
    rng = np.random.default_rng(0)
    for _ in range(5):
        n, D = plane_from_tilt(*np.radians(rng.uniform(-20, 20, 2)), rng.uniform(0.6, 1.2))
        x = normalized_points(intersect_plane(n, D, TRUTH.p_CO, TRUTH.u_C))
        xi = TRUTH.fit_plane(x)
        np.testing.assert_allclose(xi[:3], [-n[0] / n[2], -n[1] / n[2], -D / n[2]], atol=1e-12)
        J = jacobian(lambda z: TRUTH.fit_plane(z.reshape(4, 2))[:3], x.reshape(8))
        h, Jfd = 1e-6, np.zeros((3, 8))
        for j in range(8):
            e = np.zeros(8)
            e[j] = h
            Jfd[:, j] = (
                TRUTH.fit_plane((x.reshape(8) + e).reshape(4, 2))[:3]
                - TRUTH.fit_plane((x.reshape(8) - e).reshape(4, 2))[:3]
            ) / (2 * h)
        np.testing.assert_allclose(J, Jfd, rtol=1e-6, atol=1e-8)


# depths measures along the model's rays, so its s* is the model's (test_layouts_depths checks its own desired image).
@pytest.mark.parametrize("features", [f for f in FEATURE_SETS if f != "depths"])
def test_desired_from_the_true_model_equals_the_desired_image(features):
    sc = load_scenario("misaligned")
    img = make_sensor_model(sc, features)
    mod = make_sensor_model(sc, features, Sensor.from_scenario(sc, "true"), desired="model")
    np.testing.assert_allclose(mod.ctx.x_star, img.ctx.x_star, atol=1e-14)
    np.testing.assert_allclose(mod.s_star, img.s_star, atol=1e-11)


def test_plane_features_with_the_true_model_have_unit_sigma():
    """With the true lines the triangulated plane is exact, so L_s = L* of eq. 42 and M(e*) = I under the Section
    5.1.2 misalignment (eq. 52's plane fit gives 1 too, docs/paper_differences.md item 9)."""
    cfg = StabilityConfig(features="plane", law="current", translation=(0.04, 0.10, 0.09), rotation_deg=(-15, 9, 12))
    for sensor in (None, "true"):
        sigma = linearized_sigma(cfg.with_sensor(sensor)).sigma
        np.testing.assert_allclose(sigma, np.ones(3), atol=1e-6)


def test_sensor_and_intrinsics_error_are_exclusive():
    cfg = StabilityConfig(features="points", intrinsics_error=(1.1, 1, 0, 0)).with_sensor("true")
    with pytest.raises(ConfigError, match="intrinsics_error"):
        linearized_sigma(cfg)


def test_desired_model_final_pose_errors():
    """Noise-free, `points`, constant law: s* from the true model ends at the goal (depth and parallelism errors
    ~0), from the nominal model it ends far from it; summary.json reports both."""
    from ptp_drake.simulate import simulate

    sc = load_scenario("misaligned-in-image")
    sc.pixel_noise_std, sc.duration, sc.gain = 0.0, 40.0, 0.5
    true = simulate(sc, "points", model=Sensor.from_scenario(sc, "true"), desired="model").summary()
    nominal = simulate(sc, "points", desired="model").summary()
    assert abs(true["final_depth_error_mm"]) < 1e-3 and true["final_parallelism_error_deg"] < 1e-4
    assert abs(nominal["final_depth_error_mm"]) > 5.0 or nominal["final_parallelism_error_deg"] > 0.5
    assert true["desired"] == "model" and true["sensor_model"] == "true" and nominal["sensor_model"] == "nominal"


def test_intrinsics_model_is_used_by_the_extractor():
    """A model with other intrinsics normalizes with them: s* of the image route moves with the model's intrinsics."""
    sc = load_scenario("misaligned-in-image")
    other = Intrinsics(fku=1000.0, fkv=1010.0, u0=380.0, v0=300.0)
    m = Sensor(other, TRUTH.p_CO, TRUTH.u_C)
    sm = make_sensor_model(sc, "points", m)
    pix = np.column_stack([INTR.fku * 0 + sm.x_star_pixels[0::2], sm.x_star_pixels[1::2]])
    np.testing.assert_allclose(sm.ctx.x_star[:, 0], (pix[:, 0] - 380.0) / 1000.0, atol=1e-15)
    np.testing.assert_allclose(sm.ctx.x_star[:, 1], (pix[:, 1] - 300.0) / 1010.0, atol=1e-15)


def test_cross_model_initial_guess_is_the_cross():
    from ptp_drake.calibration.fit import cross_from_lines

    th = cross_from_lines(line_theta(TRUTH.p_CO, TRUTH.u_C), GAUGE)
    np.testing.assert_allclose(th, cross_theta_in_gauge(CROSS, GAUGE), atol=1e-12)
    LaserCross(baseline=th[5]).validate()


def test_stability_with_a_calibrated_sensor_file(tmp_path):
    """`stability --sensor FILE`: the plane features' triangulation with a calibrated cross (0.3 px, 10 views) keeps
    sigma within 5e-3 of the true model's (1, 1, 1) under the Section 5.1.2 misalignment (the relative error of the
    plane is about the line error over L, 0.2 mm / 0.15 m ~ 1e-3), while the nominal cross makes it unstable."""
    sc = load_scenario("misaligned")
    from ptp_drake.calibration.observations import ViewPlan
    from ptp_drake.calibration.simulated import simulate_calibration

    sim = simulate_calibration(sc, ViewPlan(10), 0.3, 0, "cross", "analytic", tmp_path)
    cfg = StabilityConfig(
        features="plane",
        law="current",
        translation=tuple(sc.cross.translation),
        rotation_deg=tuple(sc.cross.rpy_deg),
    ).with_sensor(str(tmp_path / "sensor.yaml"))
    sigma = linearized_sigma(cfg).sigma
    assert max(sim.position_error_m) < 0.5e-3
    np.testing.assert_allclose(sigma, np.ones(3), atol=5e-3)
    assert not linearized_sigma(cfg.with_sensor("nominal")).stable


def test_rendered_calibration_end_to_end(tmp_path):
    """The image route: Drake renders the true cross on 10 planes, OpenCV detects the spots, the plane comes from
    the camera pose; the estimated lines are within 0.5 mm at Z* and 0.05 deg (measured 0.025 mm, 0.0009 deg at seed 1)."""
    pytest.importorskip("ptp_drake.sensing.render")
    args = ["calibrate", "--simulate", "--scenario", "misaligned-in-image", "--views", "10", "--seed", "1"]
    assert main(args + ["--sensing", "rendered", "--out", str(tmp_path), "--json"]) == 0
    out = json.loads((tmp_path / "calibration.json").read_text())
    assert len(out["lines"]) == 4 and out["n_views"] >= 9
    assert max(out["truth_errors"]["position_mm_at_depth"]) < 0.5
    assert max(out["truth_errors"]["direction_deg"]) < 0.05


def test_spots_outside_the_image_are_dropped():
    """Planes from 0.5 m with tilts up to 30 deg push some spots out of the 782x582 image: exactly those whose pixel (projected
    independently with camera.project) is outside are dropped, and the calibration still meets the tolerance."""
    from ptp_drake.camera import project

    plan = ViewPlan(12, (0.5, 1.2), 30.0)
    rng = np.random.default_rng(11)
    n, d = plan.planes(rng)
    obs = observations_from_geometry(TRUTH.p_CO, TRUTH.u_C, INTR, n, d, 0.0, rng)
    inside = 0
    for k in range(len(d)):
        px = project(INTR, intersect_plane(n[k], d[k], TRUTH.p_CO, TRUTH.u_C))
        ok = (px[:, 0] >= 0) & (px[:, 0] <= INTR.width) & (px[:, 1] >= 0) & (px[:, 1] <= INTR.height)
        assert sorted(obs.laser[obs.view == k]) == [i + 1 for i in np.flatnonzero(ok)]
        inside += ok.sum()
    assert 0 < len(obs) == inside < 4 * len(d)
    res = calibrate(obs, INTR, "cross", GAUGE)
    ep, ea = line_errors(res.sensor(), TRUTH, SCENARIO.depth)
    assert ep.max() < 1e-9 and ea.max() < 1e-9


def test_section_512_misalignment_with_image_bounds_is_refused():
    """With image bounds the Section 5.1.2 cross puts laser 1 outside the image at every depth: refused by name."""
    sc = load_scenario("misaligned")
    truth = Sensor.from_scenario(sc, "true")
    rng = np.random.default_rng(0)
    n, d = ViewPlan().planes(rng)
    obs = observations_from_geometry(truth.p_CO, truth.u_C, INTR, n, d, 0.3, rng, image_bounds=True)
    assert 1 not in obs.laser
    with pytest.raises(ConfigError, match=re.escape("laser 1 is seen in 0 view(s)")):
        calibrate(obs, INTR, "cross", 0.09)


def test_blob_assignment_removes_the_common_offset_and_refuses_ambiguity():
    from ptp_drake.calibration.rendered import assign_blobs

    predicted = np.array([[391.0, 547.0], [135.0, 291.0], [391.0, 35.0], [647.0, 291.0]])
    order = [2, 0, 3, 1]  # blob b is laser order[b]
    blobs = predicted[order] + [90.0, -60.0] + np.random.default_rng(0).normal(0, 2.0, (4, 2))
    assert assign_blobs(blobs, predicted) == {laser: b for b, laser in enumerate(order)}
    assert assign_blobs(blobs[:3], predicted) == {laser: b for b, laser in enumerate(order[:3])}
    # Four blobs on a square rotated by 45 deg from the prediction: two assignments are equally good.
    square = np.array([[391.0, 291.0]]) + 180.0 * np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]]) / np.sqrt(2)
    assert assign_blobs(square, predicted) == {}


@pytest.mark.slow
def test_rendered_calibration_with_the_plane_from_a_target(tmp_path):
    """The plane of each view from a PnP (OpenCV) of a rendered dot grid instead of the camera pose: the lines stay
    within 0.5 mm at Z* and 0.05 deg (measured <= 0.053 mm and 0.006 deg over seeds 0-4)."""
    pytest.importorskip("ptp_drake.sensing.render")
    args = ["calibrate", "--simulate", "--scenario", "misaligned-in-image", "--views", "10", "--seed", "3"]
    assert main(args + ["--sensing", "rendered", "--plane", "target", "--out", str(tmp_path)]) == 0
    out = json.loads((tmp_path / "calibration.json").read_text())
    obs = read_observations(tmp_path / "OBS.csv")
    truth = Sensor.from_scenario(SCENARIO, "true")
    assert max(out["truth_errors"]["position_mm_at_depth"]) < 0.5 and max(out["truth_errors"]["direction_deg"]) < 0.05
    # The planes in OBS.csv are PnP estimates: close to, but not exactly, the true planes of the views.
    n, d = ViewPlan().planes(np.random.default_rng(3))
    dn = np.degrees(np.arccos(np.clip(np.sum(obs.n * n[obs.view], axis=1), -1, 1)))
    assert 0 < dn.max() < 0.5 and np.abs(obs.d - d[obs.view]).max() < 2e-3
    assert len(truth.lines()) == 4


def test_simulate_cli_with_a_sensor_file(tmp_path):
    """`simulate --sensor FILE --desired model` runs and reports the final pose errors and the model in summary.json;
    a missing file or a bad --desired value is bad input (exit 2)."""
    save_sensor_file(cross_sensor_file(CROSS, INTR), tmp_path / "s.yaml")
    args = ["simulate", "--scenario", "misaligned-in-image", "--features", "corrected", "--duration", "2"]
    assert main(
        args + ["--sensor", str(tmp_path / "s.yaml"), "--desired", "model", "--no-plots", "--out", str(tmp_path / "r")]
    ) in (0, 1)
    summary = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert summary["sensor_model"] == str(tmp_path / "s.yaml") and summary["desired"] == "model"
    assert np.isfinite(summary["final_depth_error_mm"]) and np.isfinite(summary["final_parallelism_error_deg"])
    assert main(args + ["--sensor", str(tmp_path / "none.yaml"), "--out", str(tmp_path / "r2")]) == 2
    with pytest.raises(SystemExit):
        main(args + ["--desired", "both", "--out", str(tmp_path / "r3")])


def test_stability_cli_sensor(capsys):
    """`stability --sensor true --json` under the Section 5.1.2 cross: sigma = 1 for the plane features (current
    law); with --intrinsics-error as well it is bad input (exit 2)."""
    args = ["stability", "--features", "plane", "--law", "current", "--translation", "0.04", "0.1", "0.09"]
    args += ["--rotation", "-15", "9", "12", "--sensor", "true"]
    assert main(args + ["--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    np.testing.assert_allclose(np.array(out["sigma"]), [[1, 0]] * 3, atol=1e-6)
    assert main(args + ["--intrinsics-error", "1.1", "1", "0", "0"]) == 2
    assert "intrinsics_error" in capsys.readouterr().err


def test_rendered_loop_identifies_the_spots_with_the_model():
    """`--sensing rendered` with a sensor model: the spot identification uses the model's rays and intrinsics. With
    the true model the first second of the loop keeps all four spots; with the nominal cross (whose epipolar lines
    miss the misaligned spots) the run ends with never_measured."""
    pytest.importorskip("ptp_drake.sensing.loop")
    from ptp_drake.servo import MakeFreeCameraServoDiagram
    from ptp_drake.simulate import simulate

    sc = load_scenario("misaligned-in-image")
    sc.duration = 1.0
    other = Sensor(Intrinsics(fku=1000.0), TRUTH.p_CO, TRUTH.u_C)
    sd = MakeFreeCameraServoDiagram(sc, "corrected", model=other, sensing="rendered")
    epi = sd.parts["spot_sensor"].model
    np.testing.assert_array_equal(epi.sensor.p_CO, TRUTH.p_CO)
    np.testing.assert_array_equal(epi.sensor.u_C, TRUTH.u_C)
    assert epi.intrinsics.fku == 1000.0
    true = simulate(sc, "corrected", model=Sensor.from_scenario(sc, "true"), desired="model", sensing="rendered")
    nominal = simulate(sc, "corrected", desired="model", sensing="rendered")
    assert true.reason not in ("spot_lost", "never_measured") and nominal.reason == "never_measured"
