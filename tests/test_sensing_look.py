"""The windows where the rendered loop's camera renders and its detector looks (sensing/look.py)."""

import numpy as np
import pytest

from ptp_drake.config import load_scenario
from ptp_drake.errors import ConfigError
from ptp_drake.sensing.accuracy import accuracy_sweep, sample_pose
from ptp_drake.sensing.detect import DetectorParams, detect, detect_blobs
from ptp_drake.sensing.identify import EpipolarModel
from ptp_drake.sensing.look import EDGE_PX, LookWindows, look_windows, reach_px
from ptp_drake.sensing.render import FrameRenderer


def _pixels_near_segments(model: EpipolarModel, sensing, width: int, height: int) -> np.ndarray:
    """(H, W) bool: the pixels within reach_px (at the depth of the segment's nearest point) of some laser's segment
    (brute force with EpipolarModel.distances and depths)."""
    rows, cols = np.mgrid[0:height, 0:width]
    px = np.stack([cols.ravel(), rows.ravel()], axis=1).astype(float)
    near = model.distances(px) <= reach_px(model, sensing, model.depths(px))
    return near.any(axis=0).reshape(height, width)


@pytest.mark.parametrize("name", ["ideal", "misaligned", "misaligned-in-image", "coarse", "large-misalignment"])
def test_the_windows_cover_every_pixel_within_reach_of_a_segment(name):
    """Every pixel within reach_px of a segment is looked at, and the windows stay well under the whole image."""
    assert reach_px(EpipolarModel.from_scenario(load_scenario(name)), load_scenario(name).sensing) < 65.0
    sc = load_scenario(name)
    model = EpipolarModel.from_scenario(sc)
    look = look_windows(model, sc.sensing, sc.intrinsics)
    near = _pixels_near_segments(model, sc.sensing, sc.intrinsics.width, sc.intrinsics.height)
    mask = look.mask()
    assert not look.full and not np.any(near & ~mask)
    assert near.mean() <= look.fraction() < 0.7
    for (x0, y0, x1, y1), (a0, b0, a1, b1) in zip(look.boxes, look.render_boxes):  # EDGE_PX more on inner sides
        assert x0 < sc.intrinsics.u0 + 0.5 < x1 and y0 < sc.intrinsics.v0 + 0.5 < y1  # CameraInfo's condition
        assert (x0 - a0, y0 - b0) == (EDGE_PX * (x0 > 0), EDGE_PX * (y0 > 0))
        assert (a1 - x1, b1 - y1) == (EDGE_PX * (x1 < 782), EDGE_PX * (y1 < 582))


def test_full_look_region_and_its_validation():
    sc = load_scenario("ideal")
    sc.sensing.look_region = "full"
    model = EpipolarModel.from_scenario(sc)
    assert look_windows(model, sc.sensing, sc.intrinsics) == LookWindows.whole(782, 582)
    sc.sensing.look_region = "tracks"
    with pytest.raises(ConfigError, match="sensing.look_region"):
        sc.sensing.validate()


def test_windowed_frames_are_the_whole_frames_inside_the_windows():
    """The crops of the camera render the whole frame's pixels (formed, same noise): within one 8-bit level
    (rasterization round-off) on at most a few pixels per frame, and 0 outside the windows."""
    sc = load_scenario("ideal")
    model = EpipolarModel.from_scenario(sc)
    look = look_windows(model, sc.sensing, sc.intrinsics)
    mask = look.mask()
    renderer = FrameRenderer(sc, look=look)
    rng = np.random.default_rng(3)
    for k in range(6):
        X_WC = sample_pose(sc, rng)
        whole = renderer.render(X_WC, t=0.04 * k).astype(int)
        windowed = renderer.render(X_WC, t=0.04 * k, windowed=True).astype(int)
        diff = np.abs(whole - windowed)[mask]
        assert diff.max() <= 1 and np.count_nonzero(diff) <= 20
        assert not windowed[~mask].any()


def test_windowed_detection_equals_whole_frame_detection():
    """Same poses, whole frame vs windows: the same identified spots within 0.01 px (the local background of a
    spot is the same opening), and the same noise estimate within 5 %."""
    sc = load_scenario("ideal")
    model = EpipolarModel.from_scenario(sc)
    look = look_windows(model, sc.sensing, sc.intrinsics)
    mask = look.mask()
    renderer = FrameRenderer(sc, look=look)
    params = DetectorParams.from_sensing(sc.sensing)
    rng = np.random.default_rng(5)
    found = 0
    for k in range(8):
        X_WC = sample_pose(sc, rng)
        whole = renderer.render(X_WC, t=0.04 * k)
        windowed = renderer.render(X_WC, t=0.04 * k, windowed=True)
        a, b = detect(whole, model, sc.sensing), detect(windowed, model, sc.sensing, look=mask)
        np.testing.assert_array_equal(a.valid, b.valid)
        np.testing.assert_allclose(a.pixels[a.valid], b.pixels[b.valid], atol=0.01)
        found += int(a.valid.sum())
        na, nb = detect_blobs(whole, params).noise_std, detect_blobs(windowed, params, mask).noise_std
        assert abs(nb / na - 1.0) < 0.05
    assert found >= 16  # most of the 32 spots are in the image


def test_rendered_loop_looks_at_the_windows_only():
    """The loop's diagram renders the windows (look_camera) and the run matches the whole-frame run's detections."""
    from ptp_drake.simulate import simulate

    out = {}
    for region in ("epipolar", "full"):
        sc = load_scenario("ideal")
        sc.duration, sc.sensing.look_region = 0.4, region
        out[region] = simulate(sc, "corrected", "constant", sensing="rendered")
    a, b = out["epipolar"], out["full"]
    assert a.extra["lost_frames"] == b.extra["lost_frames"] == 0
    assert abs(a.extra["detection_rms_px"] - b.extra["detection_rms_px"]) < 0.005
    np.testing.assert_allclose(a.e, b.e, atol=1e-3)


@pytest.mark.parametrize("kind", ["plain", "distractor", "hidden"])
def test_the_accuracy_sweep_on_windows_gives_the_whole_frame_figures(kind):
    """The same 50 poses detected on the windows and on whole frames: every error within 0.03 px of the whole
    frame's (the threshold follows the noise and clutter of the looked pixels, which differ by a few tenths of a
    grey level: measured <= 0.022 px), the same valid flags and correct identifications (a distractor outside the
    windows is not seen: identification would have rejected it, being farther than the tolerance from every
    segment)."""
    res = {}
    for region in ("epipolar", "full"):
        sc = load_scenario("ideal")
        sc.sensing.look_region = region
        res[region] = accuracy_sweep(sc, 50, kind, seed=1)
    a, b = res["epipolar"], res["full"]
    np.testing.assert_array_equal(a.valid, b.valid)
    np.testing.assert_array_equal(a.correct, b.correct)
    np.testing.assert_allclose(a.errors, b.errors, atol=0.03, equal_nan=True)
    assert a.stats()["rms_px"] <= 0.1 and a.stats()["max_px"] <= 0.3


def test_sensing_info_names_the_engine_and_the_windows():
    """What a run's summary records of its camera: RenderEngineVtk, the look region and its windows."""
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import ConstantVectorSource

    from ptp_drake.sensing.diagrams import AddRenderedSensing
    from ptp_drake.sensing.frames import sensing_info

    sc = load_scenario("ideal")
    b = DiagramBuilder()
    src = b.AddSystem(ConstantVectorSource(np.zeros(12)))
    model = EpipolarModel.from_scenario(sc)
    parts = AddRenderedSensing(b, sc, np.zeros(8), src.get_output_port(), src.get_output_port(), model=model)
    info = sensing_info(parts)
    look = look_windows(model, sc.sensing, sc.intrinsics)
    assert info["renderer"] == "RenderEngineVtk" and info["look_region"] == "epipolar"
    assert info["look_windows"] == [list(x) for x in look.render_boxes]
    assert abs(info["look_fraction"] - look.mask().mean()) < 1e-4 and "look_camera" in parts
