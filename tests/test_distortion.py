"""Lens distortion (OpenCV's plumb_bob and rational_polynomial) on every route, and camera_info files."""

import dataclasses as dc

import cv2
import numpy as np
import pytest

from ptp_drake.camera import measurement_jacobian, normalize, project, undistort_pixels
from ptp_drake.config import Intrinsics
from ptp_drake.scalar import jacobian

#: The lens of the checks: strong barrel distortion (about 40 px at the image corners) and some decentering.
PLUMB_BOB = [-0.25, 0.08, 0.001, -0.0005, 0.0]
RATIONAL = [-0.25, 0.08, 0.001, -0.0005, 0.01, 0.02, -0.01, 0.005]
LENS = Intrinsics(distortion=PLUMB_BOB)


def _points_C(n: int = 60, seed: int = 0) -> np.ndarray:
    """Camera-frame points whose pinhole pixels cover the 782 x 582 image and a little beyond."""
    rng = np.random.default_rng(seed)
    Z = rng.uniform(0.5, 1.2, n)
    x = rng.uniform(-0.42, 0.42, n)
    y = rng.uniform(-0.31, 0.31, n)
    return np.column_stack([x * Z, y * Z, Z])


@pytest.mark.parametrize("d", [PLUMB_BOB, RATIONAL], ids=["plumb_bob", "rational_polynomial"])
def test_projection_is_opencvs(d):
    intr = Intrinsics(distortion=d)
    P = _points_C()
    ref, _ = cv2.projectPoints(P, np.zeros(3), np.zeros(3), intr.matrix(), np.array(d))
    assert np.abs(project(intr, P) - ref.reshape(-1, 2)).max() < 1e-9
    batch = P.reshape(15, 4, 3)  # the batch axis of the batched routes gives the same pixels
    np.testing.assert_array_equal(project(intr, batch).reshape(-1, 2), project(intr, P))


def test_projection_derivative_is_finite_differences():
    P = _points_C(4, seed=1)
    J = jacobian(lambda p: project(LENS, p.reshape(4, 3)).reshape(8), P.ravel())
    h = 1e-6
    fd = np.column_stack(
        [(project(LENS, (P.ravel() + h * e).reshape(4, 3)) - project(LENS, (P.ravel() - h * e).reshape(4, 3))).ravel()
         / (2 * h) for e in np.eye(12)]
    )  # fmt: skip
    assert np.abs(J - fd).max() < 1e-6 * np.abs(J).max()
    # the undistortion's derivative too: normalize(project(p)) = (X/Z, Y/Z), whose Jacobian is closed-form
    Jn = jacobian(lambda p: normalize(LENS, project(LENS, p.reshape(4, 3))).reshape(8), P.ravel())
    X, Y, Z = P.T
    closed = np.zeros((8, 12))
    for i in range(4):
        closed[2 * i, 3 * i : 3 * i + 3] = [1 / Z[i], 0, -X[i] / Z[i] ** 2]
        closed[2 * i + 1, 3 * i : 3 * i + 3] = [0, 1 / Z[i], -Y[i] / Z[i] ** 2]
    assert np.abs(Jn - closed).max() < 1e-9


@pytest.mark.parametrize("d", [PLUMB_BOB, RATIONAL], ids=["plumb_bob", "rational_polynomial"])
def test_undistortion_returns_the_pinhole_pixel(d):
    intr = Intrinsics(distortion=d)
    P = _points_C()
    pinhole = project(intr.pinhole(), P)
    distorted = project(intr, P)
    assert np.abs(undistort_pixels(intr, distorted) - pinhole).max() < 1e-6
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-15)
    ref = cv2.undistortPoints(distorted.reshape(-1, 1, 2), intr.matrix(), np.array(d), None, intr.matrix(),
                              criteria=criteria)  # fmt: skip
    assert np.abs(undistort_pixels(intr, distorted) - ref.reshape(-1, 2)).max() < 1e-6
    np.testing.assert_allclose(normalize(intr, distorted), P[:, :2] / P[:, 2:], atol=1e-12)


def test_zero_distortion_is_the_pinhole_bit_for_bit():
    P = _points_C()
    x = P[:, :2] / P[:, 2:]
    pinhole = np.column_stack([LENS.fku * x[:, 0] + LENS.u0, LENS.fkv * x[:, 1] + LENS.v0])  # eq. 64
    for intr in (Intrinsics(), Intrinsics(distortion=[0.0] * 5), Intrinsics(distortion=[0.0] * 8)):
        np.testing.assert_array_equal(project(intr, P), pinhole)
        np.testing.assert_array_equal(normalize(intr, pinhole), (pinhole - [intr.u0, intr.v0]) / [intr.fku, intr.fkv])


def test_measurement_jacobian_is_eq71_without_distortion_and_identity_with_a_known_lens():
    x = (_points_C(8)[:, :2] / _points_C(8)[:, 2:]).reshape(2, 4, 2)
    est = Intrinsics().with_errors(1.2, 0.9, 0.01, -0.02)
    J = measurement_jacobian(Intrinsics(), est, x)
    np.testing.assert_allclose(J, np.broadcast_to(np.diag([1.2, 0.9]), J.shape), rtol=1e-14, atol=1e-15)
    np.testing.assert_allclose(measurement_jacobian(LENS, LENS, x), np.broadcast_to(np.eye(2), J.shape), atol=1e-9)
    wrong = dc.replace(LENS, distortion=[-0.2, 0.08, 0.001, -0.0005, 0.0])
    assert np.abs(measurement_jacobian(LENS, wrong, x) - np.eye(2)).max() > 1e-3


# --- camera files: ROS camera_info and OpenCV FileStorage -------------------------------------------------------

ROS_CAMERA = """image_width: 782
image_height: 582
camera_name: ptp_camera
camera_matrix:
  rows: 3
  cols: 3
  data: [1030.5, 0, 392.25, 0, 1028.75, 289.5, 0, 0, 1]
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: [-0.25, 0.08, 0.001, -0.0005, 0]
rectification_matrix:
  rows: 3
  cols: 3
  data: [1, 0, 0, 0, 1, 0, 0, 0, 1]
projection_matrix:
  rows: 3
  cols: 4
  data: [1030.5, 0, 392.25, 0, 0, 1028.75, 289.5, 0, 0, 0, 1, 0]
"""
ROS_INTRINSICS = Intrinsics(1030.5, 1028.75, 392.25, 289.5, 782, 582, PLUMB_BOB)


def _opencv_file(path, K, d, size=(782, 582)):
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    fs.write("image_width", size[0])
    fs.write("image_height", size[1])
    fs.write("camera_matrix", np.asarray(K, float))
    fs.write("distortion_coefficients", np.asarray(d, float).reshape(-1, 1))
    fs.release()
    return path


def test_camera_files_of_ros_and_opencv_are_read(tmp_path):
    from ptp_drake.config.camera_file import load_camera_file

    ros = tmp_path / "ros.yaml"
    ros.write_text(ROS_CAMERA)
    assert load_camera_file(ros) == ROS_INTRINSICS
    K = [[1031.0, 0.0, 390.5], [0.0, 1029.0, 292.0], [0.0, 0.0, 1.0]]
    ocv = _opencv_file(tmp_path / "opencv.yaml", K, RATIONAL)
    assert ocv.read_text().startswith("%YAML") and "!!opencv-matrix" in ocv.read_text()
    assert load_camera_file(ocv) == Intrinsics(1031.0, 1029.0, 390.5, 292.0, 782, 582, RATIONAL)


def test_camera_file_is_the_estimated_camera_of_a_run(tmp_path):
    from ptp_drake.cli.main import build_parser, run_from_args

    ros = tmp_path / "ros.yaml"
    ros.write_text(ROS_CAMERA)
    args = build_parser().parse_args(["simulate", "--camera", str(ros), "--out", str(tmp_path / "o")])
    run = run_from_args(args)
    assert run.scenario.estimated_intrinsics() == ROS_INTRINSICS
    assert run.scenario.intrinsics == Intrinsics()  # the world keeps its camera


def _bad_ros(tmp_path, old, new):
    p = tmp_path / "bad.yaml"
    assert old in ROS_CAMERA
    p.write_text(ROS_CAMERA.replace(old, new))
    return p


@pytest.mark.parametrize(
    "old, new, field",
    [
        ("distortion_model: plumb_bob\n", "", "distortion_model: missing"),
        (
            "  data: [-0.25, 0.08, 0.001, -0.0005, 0]",
            "  data: [-0.25, 0.08, 0.001, -0.0005]",
            "distortion_coefficients",
        ),
        ("distortion_model: plumb_bob", "distortion_model: equidistant", "distortion_model"),
        ("1030.5, 0, 392.25, 0, 1028.75", "1030.5, 0, .nan, 0, 1028.75", "camera_matrix: every number must be finite"),
        ("image_width: 782", "image_width: 640", "image_width x image_height is 640x582"),
        ("image_height: 582", "image_height: 58.5", "image_height"),
    ],
)
def test_malformed_camera_file_is_refused_naming_the_field(tmp_path, capsys, old, new, field):
    from ptp_drake.cli.main import main

    bad = _bad_ros(tmp_path, old, new)
    assert (
        main(["simulate", "--camera", str(bad), "--duration", "0.1", "--no-plots", "--out", str(tmp_path / "o")]) == 2
    )
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and field in err and "bad.yaml" in err
    assert not (tmp_path / "o").exists()


def test_malformed_opencv_camera_file_is_refused(tmp_path):
    from ptp_drake.config.camera_file import load_camera_file
    from ptp_drake.errors import ConfigError

    K = np.eye(3)
    with pytest.raises(ConfigError, match="distortion_coefficients: expected 4, 5 or 8 numbers, got 6"):
        load_camera_file(_opencv_file(tmp_path / "six.yaml", K * 1000 + np.diag([0, 0, -999]), np.zeros(6)))
    fs = cv2.FileStorage(str(tmp_path / "nok.yaml"), cv2.FILE_STORAGE_WRITE)
    fs.write("image_width", 782)
    fs.write("image_height", 582)
    fs.write("distortion_coefficients", np.zeros((5, 1)))
    fs.release()
    with pytest.raises(ConfigError, match="camera_matrix: missing"):
        load_camera_file(tmp_path / "nok.yaml")


# --- detection, identification and the loops with a lens -----------------------------------------------------------


def _lens_scenario(d=PLUMB_BOB, name="ideal"):
    from ptp_drake.config import load_scenario

    sc = load_scenario(name)
    sc.intrinsics.distortion = list(d)
    return sc


def test_detector_finds_spots_drawn_at_their_distorted_truth():
    """Gaussian spots drawn by numpy at cv2.projectPoints' pixels of the cross's spots: detected within 0.1 px RMS
    and identified on the undistorted epipolar segments."""
    from ptp_drake.sensing.detect import detect
    from ptp_drake.sensing.identify import EpipolarModel

    sc = _lens_scenario()
    model = EpipolarModel.from_scenario(sc)
    rows = []
    for tilt in ([-30.0, 15.0], [20.0, -25.0], [0.0, 0.0]):
        img, truth, _ = _lens_image(sc, tilt)
        det = detect(img, model, sc.sensing, channel="gray")
        assert det.all_valid, det.identification.status
        rows.append(det.pixels - truth)
        np.testing.assert_array_less(model.distances(truth)[np.arange(4), np.arange(4)], 1e-6)
    err = np.linalg.norm(np.concatenate(rows), axis=1)
    assert np.sqrt(np.mean(err**2)) < 0.1


def _lens_image(sc, tilt):
    """(image, distorted truth (4, 2), pinhole normalized truth (4, 2)): Gaussian spots drawn at cv2.projectPoints'
    pixels of the cross's spots with the camera at the Appendix A pose of ``tilt``."""
    from ptp_drake.geometry import intersect_plane, plane_in_camera
    from ptp_drake.poses import D_W, N_W, initial_camera_pose

    sc = dc.replace(sc, initial_tilt_deg=list(tilt))
    X = initial_camera_pose(sc)
    P = intersect_plane(*plane_in_camera(X.rotation().matrix(), X.translation(), N_W, D_W), *sc.cross.rays_C())
    truth, _ = cv2.projectPoints(P, np.zeros(3), np.zeros(3), LENS.matrix(), np.array(PLUMB_BOB))
    truth = truth.reshape(4, 2)
    v, u = np.mgrid[0:582, 0:782].astype(float)
    img = np.full((582, 782), 10.0)
    for cu, cv in truth:
        img += 200.0 * np.exp(-((u - cu) ** 2 + (v - cv) ** 2) / (2 * 2.5**2))
    return np.clip(img, 0, 255).astype(np.uint8), truth, P[:, :2] / P[:, 2:]


def test_detect_with_a_camera_file_undistorts_the_spots(tmp_path, capsys):
    """``ptp-drake detect --camera``: the spots are the distorted pixels, the features those of the pinhole's points."""
    import json

    from ptp_drake.cli.main import main

    img, truth, x_true = _lens_image(_lens_scenario([]), [-20.0, 10.0])
    cv2.imwrite(str(tmp_path / "spots.png"), img)
    cam = _opencv_file(tmp_path / "camera.yaml", LENS.matrix(), PLUMB_BOB)
    reports = []
    for extra in (["--camera", str(cam)], []):
        assert main(["detect", str(tmp_path / "spots.png"), "--scenario", "ideal", "--json", "--channel", "gray",
                     *extra]) == 0  # fmt: skip
        reports.append(json.loads(capsys.readouterr().out))
    lens, pinhole = reports
    assert np.linalg.norm(np.array(lens["spots"]) - truth, axis=1).max() < 0.2
    s = np.array(lens["features"]["points"]["s"])  # (y1, x2, y3, x4), eq. 55
    np.testing.assert_allclose(s, [x_true[0, 1], x_true[1, 0], x_true[2, 1], x_true[3, 0]], atol=2e-4)
    x_d = normalize(Intrinsics(), np.array(pinhole["spots"]))  # without the file: the distorted points
    np.testing.assert_allclose(pinhole["features"]["points"]["s"], [x_d[0, 1], x_d[1, 0], x_d[2, 1], x_d[3, 0]])


def test_windows_through_the_lens_are_the_whole_frames_inside_the_windows():
    """The windowed chain through the lens (pinhole windows rendered, each remapped) against the whole frame through
    the lens: within one 8-bit level inside the windows, the same spots within 0.01 px."""
    from ptp_drake.sensing.accuracy import sample_pose
    from ptp_drake.sensing.detect import detect
    from ptp_drake.sensing.identify import EpipolarModel
    from ptp_drake.sensing.look import look_windows
    from ptp_drake.sensing.render import FrameRenderer

    sc = _lens_scenario()
    model = EpipolarModel.from_scenario(sc)
    look = look_windows(model, sc.sensing, sc.intrinsics)
    assert not look.full and look.fraction() < 0.5
    mask, renderer, rng = look.mask(), FrameRenderer(sc, look=look), np.random.default_rng(3)
    for k in range(3):
        X_WC = sample_pose(sc, rng)
        whole, windowed = renderer.render(X_WC, t=0.04 * k), renderer.render(X_WC, t=0.04 * k, windowed=True)
        diff = np.abs(whole.astype(int) - windowed.astype(int))[mask]
        assert diff.max() <= 1 and np.count_nonzero(diff) <= 20 and not windowed[~mask].any()
        a, b = detect(whole, model, sc.sensing), detect(windowed, model, sc.sensing, look=mask)
        np.testing.assert_array_equal(a.valid, b.valid)
        np.testing.assert_allclose(
            a.pixels[a.valid], b.pixels[b.valid], atol=0.03
        )  # the threshold follows the looked pixels (test_sensing_look: up to 0.022 px)


def test_analytic_loop_with_a_known_lens_is_the_pinhole_loop():
    """True = estimated distortion: the measured normalized points are the pinhole's, e(t) equal to 1e-9."""
    from ptp_drake.simulate import simulate

    runs = []
    for d in (PLUMB_BOB, []):
        sc = _lens_scenario(d, "misaligned-in-image")
        sc.duration, sc.pixel_noise_std = 6.0, 0.0
        runs.append(simulate(sc, "corrected", "constant"))
    lens, pinhole = runs
    assert lens.reason == pinhole.reason and len(lens.e) == len(pinhole.e) == 150
    assert np.abs(lens.e - pinhole.e).max() < 1e-9 and np.abs(lens.X_WC - pinhole.X_WC).max() < 1e-9
    assert np.abs(lens.pixels - pinhole.pixels).max() > 1.0  # the pixels are those of the lens


def test_rendered_loop_through_a_lens_follows_the_pinhole_loop():
    """Frames rendered by Drake's pinhole and remapped through the lens, detected, undistorted: the camera follows
    the rendered pinhole loop within 0.05 mm and 0.01 deg (measured 0.0004 mm, 0.0005 deg at 1.2 s), and both
    follow the analytic loop within 0.1 mm and 0.01 deg (the detector's 0.05 px: measured 0.05 mm, 0.005 deg)."""
    from ptp_drake.simulate import simulate

    sc = _lens_scenario()
    sc.duration = 1.2
    r = simulate(sc, "corrected", "constant", sensing="rendered")
    sc0 = _lens_scenario([])
    sc0.duration = 1.2
    p = simulate(sc0, "corrected", "constant", sensing="rendered")
    sc0.pixel_noise_std = 0.0
    a = simulate(sc0, "corrected", "constant")
    assert r.reason == p.reason == a.reason == "time_limit" and r.extra["lost_frames"] == 0
    assert r.extra["detection_rms_px"] <= 0.1 and r.extra["look_region"] == "epipolar"

    def gaps(x, y):
        return (
            abs(x.extra["final_depth_error_mm"] - y.extra["final_depth_error_mm"]),
            abs(x.extra["final_parallelism_error_deg"] - y.extra["final_parallelism_error_deg"]),
        )

    dz, da = gaps(r, p)
    assert dz < 0.05 and da < 0.01
    for x in (r, p):
        dz, da = gaps(x, a)
        assert dz < 0.1 and da < 0.01


# --- a distortion error: a calibration error of the stability analysis, the campaigns and the settled pose --------

LENS_ERROR = [0.1, -0.05, 0.002, 0.0, 0.0]  # the estimate: k1 = -0.15 for -0.25, k2 = 0.03 for 0.08, p1 doubled


def test_a_distortion_error_in_the_direct_route_is_drakes_linearization():
    """M(e*) with the lens's measurement Jacobian (direct route) against Linearize of the AutoDiffXd diagram."""
    from ptp_drake.stability import StabilityConfig, direct_sigma, linearized_sigma

    kw = dict(features="corrected", distortion=PLUMB_BOB, translation=(0.02, 0.03, 0.0), rotation_deg=(5, -3, 2))
    known = direct_sigma(StabilityConfig(**kw))
    cfg = StabilityConfig(**kw, distortion_error=LENS_ERROR)
    d, lin = direct_sigma(cfg), linearized_sigma(cfg)
    np.testing.assert_allclose(np.sort_complex(d.sigma), np.sort_complex(lin.sigma), atol=1e-9)
    assert np.abs(np.sort_complex(d.sigma) - np.sort_complex(known.sigma)).max() > 1e-3  # the error shows
    pinhole = direct_sigma(StabilityConfig(**{**kw, "distortion": ()}))
    np.testing.assert_allclose(np.sort_complex(known.sigma), np.sort_complex(pinhole.sigma), atol=1e-12)


def test_a_distortion_error_in_campaigns_batched_is_drake():
    """The batched campaign route with a lens and a distortion error replays through the Drake diagram."""
    from ptp_drake.campaign.batched import simulate_batch
    from ptp_drake.campaign.drake_route import simulate_drake
    from ptp_drake.campaign.spec import CampaignSpec, draw_runs

    spec = CampaignSpec(scenario="misaligned-in-image", runs=4, seed=3, noise=0.0, duration=4.0, workers=0,
                        translation_std=0.01, rotation_std=3.0, max_tilt=25.0).validate()  # fmt: skip
    base = spec.base_scenario()
    base.intrinsics.distortion, base.distortion_error = list(PLUMB_BOB), list(LENS_ERROR)
    draws = draw_runs(spec, range(4), base)
    b = simulate_batch(base, "corrected", "constant", draws)
    d = simulate_drake(base, "corrected", "constant", draws)
    np.testing.assert_array_equal(b.reason, d.reason)
    np.testing.assert_allclose(b.final_error_ratio, d.final_error_ratio, rtol=1e-6)
    known = dc.replace(base, distortion_error=[])
    k = simulate_batch(known, "corrected", "constant", draw_runs(spec, range(4), known))
    ran = b.reason == "time_limit"
    assert ran.sum() >= 2 and np.abs(k.final_error_ratio - b.final_error_ratio)[ran].min() > 1e-4  # and it shows


def test_a_distortion_error_moves_the_settled_pose_where_the_measurement_says():
    """s* from the model (desired model): the loop settles where the features of the measured image, through the
    true lens and undistorted with the wrong one, equal s*; that pose solved independently with scipy."""
    from scipy.optimize import least_squares

    from ptp_drake.diagrams import make_sensor_model
    from ptp_drake.geometry import intersect_plane
    from ptp_drake.sensor import Sensor
    from ptp_drake.simulate import simulate

    sc = _lens_scenario(PLUMB_BOB)  # the cross is the ideal one: the lens is the only error of the model
    sc.distortion_error, sc.duration, sc.gain = list(LENS_ERROR), 40.0, 0.6  # settled to 1e-9 m
    res = simulate(sc, "corrected", "constant", desired="model", sensor="nominal")
    known = simulate(dc.replace(sc, distortion_error=[]), "corrected", "constant", desired="model", sensor="nominal")
    assert res.reason == known.reason == "converged" and abs(known.extra["final_depth_error_mm"]) < 1e-6
    model = make_sensor_model(sc, "corrected", Sensor.from_scenario(sc, "nominal"), desired="model")
    true_est = sc.estimated_intrinsics()
    p_CO, u_C = sc.cross.rays_C()

    def residual(q):  # plane Z = depth with normal tilted by (a, b) rad, in the camera frame
        a, b, depth = q
        n = np.array([np.sin(b), -np.sin(a) * np.cos(b), np.cos(a) * np.cos(b)])
        x = normalize(true_est, project(sc.intrinsics, intersect_plane(n, -depth * n[2], p_CO, u_C)))
        return model.features.value(x.reshape(4, 2), model.ctx) - model.s_star

    q = least_squares(residual, [0.0, 0.0, sc.depth], xtol=1e-15, ftol=1e-15, gtol=1e-15).x
    tilt = np.degrees(np.arccos(np.cos(q[0]) * np.cos(q[1])))
    assert abs(res.extra["final_depth_error_mm"] - 1e3 * (q[2] - sc.depth)) < 1e-3
    assert abs(res.extra["final_parallelism_error_deg"] - tilt) < 1e-4
    assert abs(q[2] - sc.depth) > 1e-4  # a visible error: more than 0.1 mm
    print(f"settled with the lens error: {res.extra['final_depth_error_mm']:.4f} mm, "
          f"{res.extra['final_parallelism_error_deg']:.5f} deg")  # fmt: skip


def test_calibration_undistorts_its_observations():
    """Noise-free observations through the lens: the cross is recovered exactly with the lens known, and with a
    lens the estimate ignores (a pinhole assumed) the lines are off by millimetres."""
    from ptp_drake.calibration.observations import ViewPlan
    from ptp_drake.calibration.simulated import simulate_calibration

    sc = _lens_scenario(PLUMB_BOB, "misaligned-in-image")
    known = simulate_calibration(sc, ViewPlan(10), 0.0, 0, "cross", "analytic")
    assert known.result.rms_px < 1e-6 and known.position_error_m.max() < 1e-7
    pinhole = simulate_calibration(dc.replace(sc, distortion_error=[-c for c in PLUMB_BOB]), ViewPlan(10), 0.0, 0)
    assert pinhole.position_error_m.max() > 1e-3


@pytest.mark.parametrize(
    "command",
    [
        ["detect", "IMAGE", "--scenario", "ideal"],
        ["calibrate", "--simulate", "--scenario", "ideal", "--out", "OUT"],
        ["campaign", "--runs", "2", "--workers", "0", "--out", "OUT"],
    ],
    ids=["detect", "calibrate", "campaign"],
)
def test_every_command_with_a_scenario_takes_a_camera_file(tmp_path, capsys, command):
    from ptp_drake.campaign.spec import CampaignSpec
    from ptp_drake.cli.main import main

    image = tmp_path / "spots.png"
    cv2.imwrite(str(image), np.zeros((582, 782), np.uint8))
    argv = [str(image) if a == "IMAGE" else str(tmp_path / "out") if a == "OUT" else a for a in command]
    bad = _bad_ros(tmp_path, "  rows: 3\n  cols: 3\n  data: [1030.5", "  rows: 3\n  cols: 4\n  data: [1030.5")
    assert main([*argv, "--camera", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "camera_matrix: expected 3x3" in err
    assert not (tmp_path / "out").exists()
    good = tmp_path / "ros.yaml"
    good.write_text(ROS_CAMERA)
    assert CampaignSpec(camera=str(good)).validate().base_scenario().estimated_intrinsics() == ROS_INTRINSICS


def test_lens_sensitivity_is_the_direct_route_sample_by_sample():
    """Table 2's lens verdict: the batched route over the distortion errors equals the scalar direct route (itself
    Drake's Linearize above) at the sample with the smallest Re(sigma) and at a few others."""
    from ptp_drake.stability import StabilityConfig, direct_sigma, direct_sigma_batch
    from ptp_drake.table2 import LENS, lens_errors, lens_sensitivity

    rows = {r["features"]: r for r in lens_sensitivity()}
    E = lens_errors()
    T = np.zeros((len(E), 3))
    b = direct_sigma_batch("points", T, T, distortion=LENS, distortion_errors=E)
    worst = int(np.argmin(b.sigma.real.min(axis=1)))
    assert rows["points"]["min_re_sigma"] == b.sigma.real.min() and rows["points"]["lens"] == "✓"
    for i in (worst, 0, 67, len(E) - 1):
        d = direct_sigma(StabilityConfig(features="points", distortion=LENS, distortion_error=E[i]))
        np.testing.assert_allclose(np.sort_complex(d.sigma), np.sort_complex(b.sigma[i]), atol=1e-12)
    assert b.sigma.real.min() < 0.99  # the error shows: sigma = 1 with the lens known


def test_a_run_with_a_lens_and_a_camera_file_replays_from_run_yaml(tmp_path):
    from ptp_drake.config.run import RunConfig, load_run, save_run

    ros = tmp_path / "ros.yaml"
    ros.write_text(ROS_CAMERA)
    run = RunConfig(scenario=_lens_scenario(RATIONAL)).with_camera(ros).validate()
    (tmp_path / "run.yaml").write_text(save_run(run))
    back = load_run(tmp_path / "run.yaml").validate()
    assert back.scenario.intrinsics.distortion == RATIONAL
    assert back.scenario.estimated_intrinsics() == ROS_INTRINSICS


@pytest.mark.slow
def test_rendered_loop_through_a_lens_ends_where_the_pinhole_rendered_loop_ends():
    """30 s of rendered frames, ``ideal``: through the lens (estimate = truth) and without; the final poses within
    0.05 mm and 0.01 deg (measured 0.014 mm, 0.0036 deg)."""
    from ptp_drake.simulate import simulate

    ends = []
    for d in (PLUMB_BOB, []):
        sc = _lens_scenario(d)
        sc.duration = 30.0
        r = simulate(sc, "corrected", "constant", sensing="rendered")
        assert r.reason == "converged" and r.extra["lost_frames"] == 0
        ends.append((r.extra["final_depth_error_mm"], r.extra["final_parallelism_error_deg"]))
    (z1, a1), (z0, a0) = ends
    assert abs(z1 - z0) < 0.05 and abs(a1 - a0) < 0.01


def test_epipolar_curves_through_the_lens_are_the_straight_undistorted_segments():
    from ptp_drake.sensing.identify import EpipolarModel

    model = EpipolarModel.from_scenario(_lens_scenario())
    curves = model.image_segments()
    for i in range(4):
        assert model.distances(curves[i])[i].max() < 1e-6
    bow = np.abs(curves[:, 32] - 0.5 * (curves[:, 0] + curves[:, -1])).max()
    assert bow > 0.1  # the distorted segments are not straight


# --- ptp-drake stability --distortion / --distortion-error ------------------------------------------------------


def _cli_sigma(capsys, argv):
    import json

    from ptp_drake.cli.main import main

    assert main(["stability", *argv, "--json"]) == 0
    s = np.array(json.loads(capsys.readouterr().out)["sigma"])
    return np.sort_complex(s[:, 0] + 1j * s[:, 1])


@pytest.mark.parametrize("features", ["corrected", "points"])
def test_stability_cli_with_a_lens_error_is_the_direct_route_and_drakes_linearization(capsys, features):
    """``ptp-drake stability --distortion ... --distortion-error ...`` (Linearize, the CLI's default) against
    direct_sigma and linearized_sigma of the StabilityConfig built here (two routes; the CLI a third run)."""
    from ptp_drake.stability import StabilityConfig, direct_sigma, linearized_sigma

    geo = ["--translation", "0.02", "0.03", "0", "--rotation", "5", "-3", "2"]
    lens = ["--distortion", *map(str, PLUMB_BOB), "--distortion-error", *map(str, LENS_ERROR)]
    cli = _cli_sigma(capsys, ["--features", features, *geo, *lens])
    cfg = StabilityConfig(features=features, translation=(0.02, 0.03, 0.0), rotation_deg=(5, -3, 2),
                          distortion=PLUMB_BOB, distortion_error=LENS_ERROR)  # fmt: skip
    np.testing.assert_allclose(cli, np.sort_complex(direct_sigma(cfg).sigma), atol=1e-9)
    np.testing.assert_allclose(cli, np.sort_complex(linearized_sigma(cfg).sigma), atol=1e-12)
    known = _cli_sigma(capsys, ["--features", features, *geo, "--distortion", *map(str, PLUMB_BOB)])
    assert np.abs(cli - known).max() > 1e-3  # the error shows
    direct = _cli_sigma(capsys, ["--features", features, *geo, *lens, "--route", "direct"])
    np.testing.assert_allclose(direct, np.sort_complex(direct_sigma(cfg).sigma), atol=1e-14)


def test_lens_invertibility_bound_is_the_closed_form(capsys):
    """k1 alone: the radial map r (1 + k1 r^2) is one-to-one up to the image corner's distorted radius r_d iff
    k1 >= -4 / (27 r_d^2) (its maximum (2/3) sqrt(-1 / (3 k1)) reaches r_d); accepted just above, refused below,
    for the lens and for the estimate."""
    from ptp_drake.cli.main import main

    i = Intrinsics()
    r_d = np.hypot(max(i.u0, i.width - i.u0) / i.fku, max(i.v0, i.height - i.v0) / i.fkv)
    k_min = -4.0 / (27.0 * r_d**2)  # -0.654
    for k, rc in ((0.99 * k_min, 0), (1.01 * k_min, 2)):
        assert main(["stability", "--features", "points", "--route", "direct", "--distortion", str(k), "0", "0", "0",
                     "0"]) == rc  # fmt: skip
        assert main(["stability", "--features", "points", "--route", "direct", "--distortion-error", str(k), "0",
                     "0", "0", "0"]) == rc  # fmt: skip
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and "distortion: the lens" in err[0] and "distortion_error: the lens" in err[1]
    assert all("not invertible over the 782x582 image" in e for e in err)


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--distortion", "-0.25", "0.08"], "distortion: takes 0, 5 (plumb_bob"),
        (["--distortion-error", "0.1", "0", "0", "0", "0", "0"], "distortion_error: takes 0, 5"),
        (["--distortion", "-0.25", "0.08", "0", "0", "inf"], "distortion: coefficients must be finite"),
        (["--distortion-error", "0", "0", "0.3", "0", "0"], "distortion_error: the lens [0.0, 0.0, 0.3"),
        (["--distortion-error", "0.1", "0", "0", "0", "0", "--sensor", "nominal"], "distortion_error: with a sensor"),
    ],
)
def test_stability_cli_refuses_a_bad_lens_in_one_line(capsys, extra, message):
    from ptp_drake.cli.main import main

    assert main(["stability", "--features", "corrected", *extra]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and message in err


# --- campaigns: the estimated lens drawn per run (distortion_std) -----------------------------------------------


def _lens_campaign(std, runs, **kw):
    from ptp_drake.campaign.spec import CampaignSpec, draw_runs

    spec = CampaignSpec(scenario="ideal", runs=runs, seed=1, noise=0.0, workers=0, distortion_std=std, **kw).validate()
    base = spec.base_scenario()
    base.intrinsics.distortion = list(PLUMB_BOB)
    return spec, base, draw_runs(spec, range(runs), base)


def test_drawn_lens_estimates_in_campaigns_batched_is_drake():
    """Each run's estimated lens drawn (distortion_std): the batched route (per-run coefficients) replays through
    the Drake route (Draws.scenario's distortion_error): same end reasons, ||e(T)|| / ||e(0)|| to 1e-6."""
    from ptp_drake.campaign.batched import simulate_batch
    from ptp_drake.campaign.drake_route import simulate_drake

    spec, base, draws = _lens_campaign([0.05, 0.02, 0.001, 0.001, 0.0], 4, duration=4.0, translation_std=0.01,
                                       rotation_std=3.0, max_tilt=25.0)  # fmt: skip
    b = simulate_batch(base, "corrected", "constant", draws)
    d = simulate_drake(base, "corrected", "constant", draws)
    np.testing.assert_array_equal(b.reason, d.reason)
    ran = b.reason == "time_limit"
    assert ran.sum() >= 2
    np.testing.assert_allclose(b.final_error_ratio[ran], d.final_error_ratio[ran], rtol=1e-6)
    # the other draws are those of the campaign without the lens's: its normals come after every other draw
    _, _, plain = _lens_campaign([], 4, duration=4.0, translation_std=0.01, rotation_std=3.0, max_tilt=25.0)
    for f in ("translation", "rpy_deg", "intrinsics_error", "tilt_deg", "distance", "seed"):
        np.testing.assert_array_equal(getattr(draws, f), getattr(plain, f))
    assert plain.distortion_error is None and np.all(draws.distortion_error[:, 4] == 0.0)
    sc = draws.scenario(base, 2)
    np.testing.assert_array_equal(sc.estimated_intrinsics().distortion, np.add(PLUMB_BOB, draws.distortion_error[2]))
    k = simulate_batch(base, "corrected", "constant", plain)
    assert np.abs(k.final_error_ratio - b.final_error_ratio)[ran].min() > 1e-5  # the drawn lens shows


def _rows(draws, idx):
    """The Draws of rows ``idx``."""
    return dc.replace(draws, **{f.name: None if getattr(draws, f.name) is None else getattr(draws, f.name)[idx]
                                for f in dc.fields(draws)})  # fmt: skip


def test_success_rate_falls_as_the_lens_estimate_spreads():
    """At 26.2 s the run with the lens known just converges (||e(T)|| / ||e(0)|| = 0.0992 <= 0.1, fixed start
    pose): the drawn lens errors spread the local gain sigma around 1 (Table 2's lens column: 0.95 .. 1.05), so
    the slower runs end above 0.1. Success rate of 16 runs: 1, 0.625, 0.5 for k1 deviations 0, 0.03, 0.1 (k2 half
    of it, p1 and p2 a fiftieth); the Drake route gives the batched end reasons and ratios on 3 runs of each."""
    from ptp_drake.campaign.batched import simulate_batch
    from ptp_drake.campaign.drake_route import simulate_drake

    rates = []
    for s in (0.0, 0.03, 0.1):
        _, base, draws = _lens_campaign([s, s / 2, s / 50, s / 50, 0.0] if s else [], 16, duration=26.2)
        b = simulate_batch(base, "points", "constant", draws)
        rates.append(float(np.mean(b.reason == "converged")))
        few = [int(np.argmin(b.final_error_ratio)), int(np.argmax(b.final_error_ratio)), 0]
        d = simulate_drake(base, "points", "constant", _rows(draws, few))
        np.testing.assert_array_equal(d.reason, b.reason[few])
        np.testing.assert_allclose(d.final_error_ratio, b.final_error_ratio[few], rtol=1e-6)
    assert rates[0] == 1.0 and rates[0] > rates[1] > rates[2]
    print(f"success rate by k1 deviation 0, 0.03, 0.1: {rates}")


def test_a_campaign_without_drawn_lens_is_byte_identical(tmp_path, capsys):
    """distortion_std absent, empty or all zero: the same runs.csv bytes, campaign hash and columns (no draw, no
    column, the identity without the field); a deviation > 0 changes the hash, not the other draws' columns, adds
    the columns lens_k1 .. lens_k3 (draw_runs' values) and resumes without running a chunk again."""
    import json

    from ptp_drake.campaign.spec import CampaignSpec, draw_runs
    from ptp_drake.cli.main import main

    common = ["campaign", "--runs", "3", "--workers", "0", "--duration", "2", "--translation-std", "0.01",
              "--max-tilt", "20", "--no-figures", "--quiet"]  # fmt: skip
    outs = {}
    for name, extra in (("none", []), ("zero", ["--distortion-std", "0", "0", "0", "0", "0"]),
                        ("drawn", ["--distortion-std", "0.05", "0.02", "0.001", "0.001", "0"])):  # fmt: skip
        assert main([*common, *extra, "--out", str(tmp_path / name)]) == 0
        outs[name] = (
            (tmp_path / name / "runs.csv").read_bytes(),
            json.loads((tmp_path / name / "campaign.json").read_text()),
        )
    assert outs["zero"][0] == outs["none"][0]
    assert outs["zero"][1]["campaign_sha256"] == outs["none"][1]["campaign_sha256"]
    assert "distortion_std" not in outs["none"][1]["spec"]
    assert outs["drawn"][1]["campaign_sha256"] != outs["none"][1]["campaign_sha256"]
    plain, drawn = (o[0].decode().splitlines() for o in (outs["none"], outs["drawn"]))
    head = plain[0].split(",")
    upto = head.index("seed") + 1  # the draws' columns: the same values
    for a, b in zip(plain[1:], drawn[1:]):
        assert a.split(",")[:upto] == b.split(",")[:upto]
    assert head == drawn[0].split(",")[:upto] + drawn[0].split(",")[upto + 5 :]
    assert drawn[0].split(",")[upto : upto + 5] == ["lens_k1", "lens_k2", "lens_p1", "lens_p2", "lens_k3"]
    spec = CampaignSpec(runs=3, workers=0, duration=2.0, translation_std=0.01, max_tilt=20.0,
                        distortion_std=[0.05, 0.02, 0.001, 0.001, 0.0]).validate()  # fmt: skip
    lens = draw_runs(spec, range(3)).distortion_error
    cells = np.array([[float(c) for c in line.split(",")[upto : upto + 5]] for line in drawn[1:]])
    np.testing.assert_allclose(cells, lens, rtol=1e-11)  # runs.csv's 12 digits
    capsys.readouterr()
    assert main(["campaign", "--resume", "--out", str(tmp_path / "drawn"), "--no-figures", "--quiet"]) == 0
    assert "run again" not in capsys.readouterr().err
    assert (tmp_path / "drawn" / "runs.csv").read_bytes() == outs["drawn"][0]


@pytest.mark.parametrize(
    "std, message",
    [
        ([0.05, 0.02], "distortion-std: takes 5 (k1 k2 p1 p2 k3) or 8"),
        ([0.05, 0.0, 0.0, 0.0, -1.0], "absolute deviations >= 0"),
        ([0.05, 0.0, 0.0, 0.0, float("nan")], "absolute deviations >= 0"),
        ([0.22, 0.0, 0.0, 0.0, 0.0], "distortion-std: the estimated lens 3 deviations off"),
    ],
)
def test_campaign_refuses_a_bad_distortion_std_in_one_line(tmp_path, capsys, std, message):
    """Among them the invertibility bound of k1 alone (test_lens_invertibility_bound_is_the_closed_form): the
    pinhole scenario's estimate 3 deviations off, k1 = -3 D, is invertible iff D <= 0.654 / 3 = 0.218."""
    from ptp_drake.campaign.spec import CampaignSpec
    from ptp_drake.cli.main import main

    argv = ["campaign", "--runs", "2", "--workers", "0", "--out", str(tmp_path / "o"), "--distortion-std"]
    assert main([*argv, *map(str, std)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and message in err and not (tmp_path / "o").exists()
    assert CampaignSpec(distortion_std=[0.21, 0.0, 0.0, 0.0, 0.0]).validate().draws_distortion()
