"""Sensing from images: renderer convention, image formation, detector and identification."""

import numpy as np
import pytest
from pydrake.common.yaml import yaml_dump_typed, yaml_load_typed
from pydrake.math import RigidTransform, RotationMatrix

from ptp_drake.camera import project
from ptp_drake.config import Scenario, load_scenario
from ptp_drake.config.sensing import SensingConfig
from ptp_drake.errors import ConfigError
from ptp_drake.geometry import intersect_plane, plane_from_tilt
from ptp_drake.sensing.accuracy import accuracy_sweep
from ptp_drake.sensing.detect import detect, detect_blobs, estimate_noise, to_channel
from ptp_drake.sensing.formation import NoiseBank, form_image
from ptp_drake.sensing.identify import EpipolarModel, identify
from ptp_drake.sensing.render import DRAKE_PIXEL_OFFSET, FrameRenderer, camera_info

FRONTAL = RigidTransform(RotationMatrix.MakeXRotation(np.pi), [0.0, 0.0, 0.6])  # looking down at z_W = 0


def gaussian_image(shape, centres, sigma=1.5, amplitude=0.7, background=0.2, noise=0.01, seed=0):
    """numpy only: Gaussian spots at sub-pixel (u, v) (pixel centres at integers) on a noisy grey background."""
    rows, cols = np.mgrid[0 : shape[0], 0 : shape[1]].astype(float)
    img = np.full(shape, background)
    for u, v in centres:
        img += amplitude * np.exp(-((cols - u) ** 2 + (rows - v) ** 2) / (2 * sigma**2))
    img += np.random.default_rng(seed).normal(0.0, noise, shape)
    return np.clip(img, 0.0, 1.0)


def true_pixels(sc: Scenario, tilt_deg=(-10.0, 8.0), distance=0.8) -> np.ndarray:
    """Pixels (true intrinsics) of the scenario's spots on a plane at the given tilt and distance."""
    model = EpipolarModel.from_scenario(sc)
    n, D = plane_from_tilt(*np.radians(tilt_deg), distance)
    return project(sc.intrinsics, intersect_plane(n, D, model.sensor.p_CO, model.sensor.u_C))


def test_camera_info_shifts_the_principal_point_by_half_a_pixel():
    intr = load_scenario("ideal").intrinsics
    info = camera_info(intr)
    assert DRAKE_PIXEL_OFFSET == 0.5
    assert (info.center_x(), info.center_y()) == (intr.u0 + 0.5, intr.v0 + 0.5)
    assert (info.focal_x(), info.focal_y(), info.width(), info.height()) == (intr.fku, intr.fkv, 782, 582)


def test_rendered_spots_are_at_the_analytic_pixels():
    """Noise-free frontal frame: the four spots' centroids, taken straight from the raw rendering, are at
    camera.project's pixels; the symmetric set's mean is (u0, v0) = (391, 291), not Drake's (390.5, 290.5)."""
    sc = load_scenario("ideal")
    renderer = FrameRenderer(sc)
    raw = renderer.render(FRONTAL, formed=False).astype(float)
    expected = project(sc.intrinsics, renderer.spots_C(FRONTAL))
    red_excess = raw[..., 0] - raw[..., 1]  # the laser light: zero on the grey panel
    found = []
    for u, v in expected:
        r0, c0 = int(round(v)), int(round(u))
        w = red_excess[r0 - 10 : r0 + 11, c0 - 10 : c0 + 11]
        rows, cols = np.mgrid[r0 - 10 : r0 + 11, c0 - 10 : c0 + 11]
        found.append(((w * cols).sum() / w.sum(), (w * rows).sum() / w.sum()))
    found = np.array(found)
    np.testing.assert_allclose(found.mean(axis=0), [391.0, 291.0], atol=1e-3)
    np.testing.assert_allclose(found, expected, atol=0.03)


def test_formation_is_seeded_and_models_noise_blur_and_saturation():
    s = SensingConfig(blur_sigma_px=1.2, ambient=0.1, noise_std=0.02, shot_noise=0.0)
    flat = np.full((200, 300, 4), 100, np.uint8)
    bank, other = NoiseBank(3, 200 * 300), NoiseBank(3, 200 * 300)
    a, b = form_image(flat, s, bank.frame(1)), form_image(flat, s, other.frame(1))
    c = form_image(flat, s, bank.frame(2))
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    assert abs(np.corrcoef(a.ravel(), c.ravel())[0, 1]) < 0.02  # frames' noise uncorrelated
    # mean 100/255 + ambient, std noise_std (in 8-bit levels, quantization adds 1/12 level^2)
    x = a.astype(float)
    assert abs(x.mean() - (100 + 0.1 * 255)) < 0.2
    assert abs(np.sqrt(x.var() - 1 / 12) - 0.02 * 255) < 0.1
    assert abs(estimate_noise(a) - np.sqrt(0.02**2 * 255**2 + 1 / 12)) < 0.25
    # blur: a point's second moment is sigma^2; saturation clips at 255
    point = np.zeros((41, 41, 4), np.uint8)
    point[20, 20, :3] = 255
    p = form_image(point, SensingConfig(blur_sigma_px=1.2, ambient=0.0), None).astype(float)
    rows, cols = np.mgrid[0:41, 0:41]
    assert abs(np.sqrt((p * (cols - 20) ** 2).sum() / p.sum()) - 1.2) < 0.05
    bright = form_image(flat, SensingConfig(exposure=4.0, noise_std=0.0, shot_noise=0.0, blur_sigma_px=0.0), None)
    assert bright.max() == 255 and bright.min() == 255


def test_detect_numpy_image_subpixel_spots():
    """Gaussian spots at the analytic sub-pixel positions of a tilted plane, noisy background: found to < 0.1 px (the detector's RMS bound) each."""
    sc = load_scenario("coarse")  # estimated intrinsics off by 3 % and ~10 px: the segments use them
    px = true_pixels(sc)
    img = gaussian_image((582, 782), px, noise=0.01)
    det = detect(img, EpipolarModel.from_scenario(sc), sc.sensing, channel="gray")
    assert det.all_valid and det.identification.status == ["ok"] * 4
    np.testing.assert_allclose(det.pixels, px, atol=0.1)
    # uint8 RGB version, red channel
    rgb = np.zeros((582, 782, 3), np.uint8)
    rgb[..., 0] = np.round(img * 255)
    rgb[..., 1] = 50
    det8 = detect(rgb, EpipolarModel.from_scenario(sc), sc.sensing, channel="red")
    np.testing.assert_allclose(det8.pixels, px, atol=0.1)


def test_detect_rejects_an_extra_blob_and_reports_a_missing_spot():
    sc = load_scenario("ideal")
    model = EpipolarModel.from_scenario(sc)
    px = true_pixels(sc)
    extra = [[600.3, 100.7]]  # far from every epipolar segment
    det = detect(gaussian_image((582, 782), np.vstack([px, extra]), seed=1), model, sc.sensing, channel="gray")
    assert det.all_valid and len(det.identification.rejected) == 1
    np.testing.assert_allclose(det.blobs.centroids[det.identification.rejected[0]], extra[0], atol=0.1)
    np.testing.assert_allclose(det.pixels, px, atol=0.1)
    det = detect(gaussian_image((582, 782), np.delete(px, 2, axis=0), seed=2), model, sc.sensing, channel="gray")
    assert det.valid.tolist() == [True, True, False, True]
    assert det.identification.status[2] == "missing" and np.all(np.isnan(det.pixels[2]))
    np.testing.assert_allclose(det.pixels[[0, 1, 3]], px[[0, 1, 3]], atol=0.1)
    det = detect(gaussian_image((582, 782), [], seed=3), model, sc.sensing, channel="gray")
    assert not det.valid.any() and det.identification.status == ["missing"] * 4


def test_identification_half_lines_and_ambiguity():
    """Parallel lasers: 1 and 3 share the line u = u0 on opposite sides of the principal point; a second blob on
    laser 2's segment makes laser 2 ambiguous (reported, never swapped); a blob beyond Z_max is rejected."""
    sc = load_scenario("ideal")
    model = EpipolarModel.from_scenario(sc)
    np.testing.assert_allclose(model.vanishing_points(), [[391.0, 291.0]] * 4)
    seg = model.segments()
    np.testing.assert_allclose(seg[[0, 2], :, 0], 391.0)  # lasers 1 and 3 on the vertical line through u0
    assert np.all(seg[0, :, 1] > 291.0) and np.all(seg[2, :, 1] < 291.0)  # ... on opposite half-lines
    px = true_pixels(sc, (0.0, 0.0), 0.8)
    # laser 1's spot mirrored through the principal point lies on laser 3's half-line: it is laser 3's
    mirrored = 2 * np.array([391.0, 291.0]) - px[0]
    ident = identify(np.array([mirrored]), model, 20.0)
    assert ident.status == ["missing", "missing", "ok", "missing"]
    # depth beyond Z_max = 2.5 m: f L / Z = 1024 * 0.15 / 5 = 31 px from the vanishing point: rejected
    far = np.array([[391.0, 291.0 + 1024.1 * 0.15 / 5.0]])
    assert identify(far, model, 20.0).rejected == [0]
    two_on_laser_2 = np.vstack([px, px[1] + [-40.0, 0.0]])
    ident = identify(two_on_laser_2, model, 20.0)
    assert ident.status == ["ok", "ambiguous", "ok", "ok"] and not ident.valid[1]
    np.testing.assert_allclose(ident.pixels[[0, 2, 3]], px[[0, 2, 3]])


@pytest.mark.parametrize("kind", ["plain", "distractor", "hidden"])
def test_accuracy_sweep_50_poses(kind):
    """Over 50 poses at the default spot size, blur and noise, RMS <= 0.1 px, max <= 0.3 px and every
    identification correct (distractor rejected, hidden spot reported missing, never swapped). Whole frames (the
    windowed frames of the loop are test_sensing_look's)."""
    sc = load_scenario("ideal")
    sc.sensing.look_region = "full"
    res = accuracy_sweep(sc, 50, kind, seed=1)
    st = res.stats()
    print(st)
    assert st["frames"] == 50 and st["spots"] == (150 if kind == "hidden" else 200)
    assert st["rms_px"] <= 0.1 and st["max_px"] <= 0.3
    assert st["identification_correct"] == 1.0 and st["swapped"] == 0
    if kind == "distractor":
        assert st["rejected_frames"] == 50
    if kind == "hidden":
        assert np.all(~res.valid[np.arange(50), res.hidden])


def test_sensing_config_yaml_round_trip_and_validation():
    sc = load_scenario("coarse")
    sc.sensing.distractor = [2.0, 0.1, 0.05, 0.5]
    sc.sensing.occluder = [0.0, 0.0, 0.2, 0.01, 1.0, 2.0]
    back = yaml_load_typed(schema=Scenario, data=yaml_dump_typed(sc))
    assert back.sensing == sc.sensing and back.validate() is back
    for field, value, word in (
        ("channel", "blue", "sensing.channel"),
        ("beam_diameter", 0.0, "sensing.beam_diameter"),
        ("distractor", [5.0, 0.0, 0.0, 1.0], "sensing.distractor"),
        ("occluder", [0.0, 0.0, -1.0, 0.01, 0.0, 1.0], "sensing.occluder"),
        ("depth_range", [1.0, 0.5], "sensing.depth_range"),
        ("spot_timeout", -1.0, "sensing.spot_timeout"),
    ):
        bad = load_scenario("ideal")
        setattr(bad.sensing, field, value)
        with pytest.raises(ConfigError, match=word):
            bad.validate()


def test_to_channel_and_blobs_on_uint16_and_float():
    img = gaussian_image((100, 120), [(50.25, 40.75)], noise=0.005)
    for arr in (img, (img * 65535).astype(np.uint16), np.dstack([img, img * 0, img * 0])):
        g = to_channel(arr, "red")
        b = detect_blobs(g)
        assert len(b) == 1
        np.testing.assert_allclose(b.centroids[0], [50.25, 40.75], atol=0.03)
    with pytest.raises(ConfigError, match="channel"):
        to_channel(img, "blue")


@pytest.mark.parametrize("centre", [(300.3, 4.6), (3.2, 200.7), (778.9, 120.2), (500.5, 579.1), (4.1, 5.3)])
def test_spot_cut_by_the_border_is_measured_with_a_mirrored_window(centre):
    """A Gaussian spot whose disc is cut by the image border: centroid to 0.1 px (measured <= 0.016 px; the plain
    centroid is off by up to 0.42 px at these positions); a centre within 1.5 px of the border is not measured."""
    img = gaussian_image((582, 782), [centre], sigma=2.0, noise=0.005)
    b = detect_blobs(to_channel(img, "gray"))
    assert len(b) == 1 and b.truncated == 0
    np.testing.assert_allclose(b.centroids[0], centre, atol=0.1)
    edge = gaussian_image((582, 782), [(300.0, 0.8)], sigma=2.0, noise=0.005)
    assert len(detect_blobs(to_channel(edge, "gray"))) == 0


def test_textured_panel(tmp_path):
    """A panel with a texture (numpy-made, smooth grey variations of +-8 levels around panel_gray): the sweep
    still meets the detector's bounds (the spot squares carry the mean grey)."""
    import cv2

    rng = np.random.default_rng(0)
    smooth = cv2.GaussianBlur(rng.standard_normal((512, 512)), (0, 0), 6)
    tex = np.clip(0.25 + 0.3 * smooth, 0, 1)
    path = tmp_path / "texture.png"
    cv2.imwrite(str(path), np.round(np.dstack([tex] * 3) * 255).astype(np.uint8))
    sc = load_scenario("ideal")
    sc.sensing.panel_texture = str(path)
    st = accuracy_sweep(sc, 20, "plain", seed=3).stats()
    assert st["rms_px"] <= 0.1 and st["max_px"] <= 0.3 and st["identification_correct"] == 1.0
