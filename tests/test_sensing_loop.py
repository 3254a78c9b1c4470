"""The loop on pixels (--sensing rendered), the lost-spot policy and ``ptp-drake detect``."""

import json
import re

import cv2
import numpy as np
import pytest

from ptp_drake.camera import normalize
from ptp_drake.cli.main import main
from ptp_drake.config import load_scenario
from ptp_drake.diagrams import make_sensor_model
from ptp_drake.geometry import intersect_plane, plane_in_camera
from ptp_drake.poses import initial_camera_pose
from ptp_drake.sensing.accuracy import study_scenarios
from ptp_drake.sensing.identify import EpipolarModel
from ptp_drake.simulate import simulate

#: Largest |e_rendered - e_analytic| over the short runs below (the features' units): the rendered run's only
#: difference is the detection error (<= 0.3 px) propagated through the loop; measured 0.016-0.022.
SHORT_RUN_E_TOL = 0.05


def _pair(scenario, features, plant="camera", duration=1.0, **kw):
    sc = load_scenario(scenario)
    sc.duration = duration
    rendered = simulate(sc, features, "constant", plant=plant, sensing="rendered", **kw)
    sc0 = load_scenario(scenario)
    sc0.duration, sc0.pixel_noise_std = duration, 0.0
    analytic = simulate(sc0, features, "constant", plant=plant)
    return rendered, analytic


def test_rendered_loop_follows_the_analytic_loop_free_camera():
    r, a = _pair("ideal", "corrected", duration=1.2)
    assert r.reason == a.reason == "time_limit" and len(r.e) == len(a.e) == 30
    assert np.max(np.abs(r.e - a.e)) < SHORT_RUN_E_TOL
    assert r.extra["lost_frames"] == 0 and r.extra["detection_max_px"] <= 0.3 and r.extra["detection_rms_px"] <= 0.1


def test_rendered_loop_on_the_arm():
    r, a = _pair("coarse", "area-angles", plant="arm", duration=0.8)
    assert len(r.e) == len(a.e) == 20 and r.extra["lost_frames"] == 0
    assert np.max(np.abs(r.e - a.e)) < SHORT_RUN_E_TOL
    assert r.extra["detection_max_px"] <= 0.3


def _occluder_on_spot(sc, laser: int, t_start: float, t_end: float, radius=0.015, depth=0.2):
    """An occluder on the initial line of sight of one spot, `depth` m in front of the lens."""
    model = EpipolarModel.from_scenario(sc)
    X = initial_camera_pose(sc)
    n, D = plane_in_camera(X.rotation().matrix(), X.translation(), np.array([0.0, 0.0, -1.0]), 0.0)
    p = intersect_plane(n, D, model.sensor.p_CO, model.sensor.u_C)[laser]
    sc.sensing.occluder = [*(p * depth / p[2]), radius, t_start, t_end]


def test_lost_spot_holds_the_last_command_then_recovers():
    """Spot 3 hidden for 5 frames (0.40-0.56 s, within the 0.2 s timeout): the twist is held, then the run goes on."""
    sc = load_scenario("ideal")
    sc.duration = 1.0
    _occluder_on_spot(sc, 2, 0.39, 0.59)
    r = simulate(sc, "corrected", "constant", sensing="rendered")
    assert r.reason == "time_limit" and r.extra["lost_frames"] == 5 and r.extra["lost_spot_frames"] == [0, 0, 5, 0]
    k = np.searchsorted(r.t, 0.36 - 1e-9)
    assert np.isclose(r.t[k], 0.36)
    for j in range(k + 1, k + 6):  # 0.40 ... 0.56: the command of 0.36, the pixels of 0.36
        np.testing.assert_array_equal(r.v[j], r.v[k])
        np.testing.assert_array_equal(r.pixels[j], r.pixels[k])
    assert not np.allclose(r.v[k + 6], r.v[k])  # 0.60: a new frame, a new command


def test_spot_lost_ends_the_run_after_the_timeout(tmp_path):
    """Spot 1 hidden from 0.4 s on: last good frame 0.36 s, the sixth lost frame (0.60 s) is 0.24 s > 0.2 s later."""
    sc = load_scenario("ideal")
    sc.duration = 2.0
    _occluder_on_spot(sc, 0, 0.39, 100.0)
    r = simulate(sc, "corrected", "constant", sensing="rendered", save_frames=2)
    assert r.reason == "spot_lost" and "laser 1 missing" in r.message and "t = 0.600 s" in r.message
    assert np.isclose(r.t[-1], 0.56)
    sc.sensing.spot_timeout = 0.1  # 0.48 - 0.36 = 0.12 > 0.1
    r2 = simulate(sc, "corrected", "constant", sensing="rendered")
    assert r2.reason == "spot_lost" and "t = 0.480 s" in r2.message
    # the saved frames: t = 0 and the frame the run ended on (0.60 s, spot 1 not found)
    assert [round(f[0], 3) for f in sorted(r.frames, key=lambda f: f[0])] == [0.0, 0.6]
    assert not r.frames[-1][2].valid[0]


def test_simulate_cli_rendered_writes_frames(tmp_path):
    out = tmp_path / "run"
    code = main(
        [
            "simulate",
            "--sensing",
            "rendered",
            "--duration",
            "0.4",
            "--save-frames",
            "2",
            "--no-plots",
            "--out",
            str(out),
        ]
    )
    assert code == 1  # time_limit after 0.4 s
    summary = json.loads((out / "summary.json").read_text())
    assert summary["sensing"] == "rendered" and summary["lost_frames"] == 0 and summary["reason"] == "time_limit"
    frames = sorted((out / "frames").glob("*.png"))
    assert [f.name for f in frames] == ["frame_0000_t000.000.png", "frame_0001_t000.400.png"]
    assert cv2.imread(str(frames[0])).shape == (582, 782, 3)


@pytest.mark.parametrize(
    "args",
    [
        ["--save-frames", "2"],
        ["--sensing", "rendered", "--period", "0"],
        ["--sensing", "rendered", "--spot-timeout", "-1"],
        ["--spot-timeout", "0.5"],
    ],
)
def test_simulate_cli_rendered_bad_input(tmp_path, args, capsys):
    assert main(["simulate", *args, "--duration", "0.1", "--no-plots", "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert re.match(r"ptp-drake( \w+)?: error:", err) and "Traceback" not in err


def _spots_png(path, centres, shape=(582, 782), sigma=1.6, seed=0, rgb=True):
    """numpy: Gaussian spots at sub-pixel centres on a noisy background, written as an 8-bit PNG."""
    rows, cols = np.mgrid[0 : shape[0], 0 : shape[1]].astype(float)
    img = np.full(shape, 0.25)
    for u, v in centres:
        img += 0.6 * np.exp(-((cols - u) ** 2 + (rows - v) ** 2) / (2 * sigma**2))
    img = np.clip(img + np.random.default_rng(seed).normal(0, 0.008, shape), 0, 1)
    g = np.round(img * 255).astype(np.uint8)
    if rgb:  # red spots: the red channel carries them, BGR order for OpenCV's writer
        g = np.dstack([np.full(shape, 64, np.uint8), np.full(shape, 64, np.uint8), g])
    cv2.imwrite(str(path), g)
    return path


def _true_pixels(sc, tilt=(-12.0, 9.0), distance=0.75):
    sc2 = load_scenario(sc.name)
    sc2.initial_tilt_deg, sc2.initial_distance = list(tilt), distance
    X = initial_camera_pose(sc2)
    m = EpipolarModel.from_scenario(sc)
    n, D = plane_in_camera(X.rotation().matrix(), X.translation(), np.array([0.0, 0.0, -1.0]), 0.0)
    from ptp_drake.camera import project

    return project(sc.intrinsics, intersect_plane(n, D, m.sensor.p_CO, m.sensor.u_C))


def test_detect_cli_on_numpy_images(tmp_path, capsys):
    sc = load_scenario("coarse")
    px = _true_pixels(sc)
    good = _spots_png(tmp_path / "good.png", px)
    extra = _spots_png(tmp_path / "extra.png", np.vstack([px, [[620.4, 80.2]]]), seed=1)
    missing = _spots_png(tmp_path / "missing.png", px[[0, 1, 3]], seed=2)
    grey_none = _spots_png(tmp_path / "none.png", [], seed=3, rgb=False)
    assert main(["detect", str(good), str(extra), "--scenario", "coarse", "--json"]) == 0
    lines = [json.loads(s) for s in capsys.readouterr().out.splitlines()]
    assert [d["reason"] for d in lines] == ["ok", "ok"] and lines[1]["rejected_blobs"] != []
    for d in lines:
        np.testing.assert_allclose(np.array(d["spots"]), px, atol=0.1)
    # features: every set, equal to the features of the true pixels up to the detection error
    builtin = {"plane", "points", "points-combination", "area-angles", "decoupled", "corrected"}
    assert builtin <= set(lines[0]["features"])  # every registered set (a test may register more)
    m = make_sensor_model(sc, "corrected")
    s_true = m.features.value(normalize(sc.estimated_intrinsics(), px.reshape(8)), m.ctx)
    np.testing.assert_allclose(lines[0]["features"]["corrected"]["s"], s_true, atol=2e-3)
    np.testing.assert_allclose(
        lines[0]["features"]["corrected"]["e"], np.array(lines[0]["features"]["corrected"]["s"]) - m.s_star
    )
    assert main(["detect", str(missing), str(grey_none), "--scenario", "coarse", "--json"]) == 1
    lines = [json.loads(s) for s in capsys.readouterr().out.splitlines()]
    assert lines[0]["spots"][2] is None and lines[0]["status"][2] == "missing" and lines[0]["features"] == {}
    np.testing.assert_allclose(np.array(lines[0]["spots"][:2] + lines[0]["spots"][3:]), px[[0, 1, 3]], atol=0.1)
    assert lines[1]["spots"] == [None] * 4 and lines[1]["reason"] == "missing"
    # JPEG (quality 90: its chroma subsampling blurs the red channel; within the detector's 0.3 px max)
    jpg = tmp_path / "good.jpg"
    cv2.imwrite(str(jpg), cv2.imread(str(good)), [cv2.IMWRITE_JPEG_QUALITY, 90])
    assert main(["detect", str(jpg), "--scenario", "coarse", "--json"]) == 0
    np.testing.assert_allclose(np.array(json.loads(capsys.readouterr().out)["spots"]), px, atol=0.3)
    # human-readable output
    assert main(["detect", str(good), "--scenario", "coarse", "--channel", "red"]) == 0
    assert "all four spots identified" in capsys.readouterr().out


def test_detect_cli_bad_input(tmp_path, capsys):
    small = tmp_path / "small.png"
    cv2.imwrite(str(small), np.zeros((100, 120), np.uint8))
    junk = tmp_path / "junk.png"
    junk.write_text("not an image")
    for args in ([str(tmp_path / "nope.png")], [str(small)], [str(junk)]):
        assert main(["detect", *args, "--scenario", "ideal"]) == 2
        err = capsys.readouterr().err
        assert re.match(r"ptp-drake( \w+)?: error: image:", err) and "Traceback" not in err
    assert main(["detect", str(small), "--scenario", "nope"]) == 2


#: Largest |e_rendered(t) - e_analytic(t)| over a 30 s run (features' units): measured <= 0.0141
#: (benchmarks/sensing_convergence.py, docs/sensing.md); twice that as the stated tolerance.
FULL_RUN_E_TOL = 0.025


@pytest.mark.slow
@pytest.mark.parametrize(
    "scenario, features",
    [("ideal", "corrected"), ("coarse", "area-angles"), ("large-misalignment", "plane"), ("misaligned", "corrected")],
)
def test_rendered_loop_converges_like_the_analytic_loop(scenario, features):
    """30 s on rendered, formed and detected frames: converged, no lost frame, e(t) within FULL_RUN_E_TOL of the
    noise-free analytic run ("misaligned": the Section 5.1.2 misalignment scaled to 5 %, what the image admits)."""
    sc = {s.name.split(" ")[0]: s for s in study_scenarios()}[scenario]
    sc.duration = 30.0
    rendered = simulate(sc, features, "constant", sensing="rendered")
    a_sc = {s.name.split(" ")[0]: s for s in study_scenarios()}[scenario]
    a_sc.duration, a_sc.pixel_noise_std = 30.0, 0.0
    analytic = simulate(a_sc, features, "constant")
    assert rendered.reason == analytic.reason == "converged" and rendered.extra["lost_frames"] == 0
    assert np.max(np.abs(rendered.e - analytic.e)) < FULL_RUN_E_TOL


def test_the_arm_hides_a_spot_and_the_run_ends_never_measured():
    """On the arm, tilted (-20, 30) deg at 1.05 m (coarse), the wrist is between the camera and spot 1 (the true
    spot is well inside the image): never a good frame, the held command is zero, never_measured after 0.2 s,
    with null error norms."""
    sc = load_scenario("coarse")
    sc.initial_tilt_deg, sc.duration = [-20.0, 30.0], 1.0
    r = simulate(sc, "corrected", "constant", plant="arm", sensing="rendered", save_frames=1)
    assert r.reason == "never_measured" and "laser 1 missing" in r.message and "t = 0.240 s" in r.message
    assert r.summary()["initial_error_norm"] is None and r.summary()["final_error_norm"] is None
    assert r.extra["lost_spot_frames"][0] == len(r.t) and r.extra["lost_spot_frames"][1:] == [0, 0, 0]
    np.testing.assert_array_equal(r.v, 0.0)  # before any good frame the held pixels are the desired image
    true = r.frames[0][2].pixels  # the kept first frame: spots 2-4 found, spot 1 not
    assert np.isnan(true[0]).all() and np.isfinite(true[1:]).all()


def test_a_start_without_the_four_spots_waits_then_converges_normally():
    """Spot 2 hidden during the first 0.12 s: e = 0 and zero twist (the held desired image) for three frames, then
    the loop starts; the run's e(0) for the outcome is its first non-zero sample."""
    sc = load_scenario("ideal")
    sc.duration = 0.6
    _occluder_on_spot(sc, 1, -1.0, 0.11)
    r = simulate(sc, "corrected", "constant", sensing="rendered")
    assert r.extra["lost_spot_frames"] == [0, 3, 0, 0] and r.reason == "time_limit"
    np.testing.assert_array_equal(r.e[:3], 0.0)
    np.testing.assert_array_equal(r.v[:3], 0.0)
    assert np.linalg.norm(r.e[3]) > 8.0 and np.linalg.norm(r.e[-1]) < np.linalg.norm(r.e[3])


def test_rendered_loop_rejects_a_distractor():
    """A reflection of spot 1 (6 cm, 6 cm away on the panel, 60 % as bright) is rejected in every frame of the loop
    on whole frames; the windows of the default look region (sensing/look.py) do not reach it and give the same
    run."""
    runs = {}
    for region in ("full", "epipolar"):
        sc = load_scenario("ideal")
        sc.duration, sc.sensing.distractor, sc.sensing.look_region = 0.4, [1.0, 0.06, 0.06, 0.6], region
        runs[region] = simulate(sc, "corrected", "constant", sensing="rendered", save_frames=2)
    r, w = runs["full"], runs["epipolar"]
    assert r.extra["lost_frames"] == 0 and r.extra["detection_max_px"] <= 0.3
    assert all(len(f[2].blobs) == 5 and len(f[2].identification.rejected) == 1 for f in r.frames)
    assert w.extra["lost_frames"] == 0 and all(len(f[2].blobs) == 4 for f in w.frames)
    np.testing.assert_allclose(w.e, r.e, atol=1e-3)
