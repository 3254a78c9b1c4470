"""Sensing and calibration with laser layouts other than the paper's cross (3 and 5 lasers).

The numbers come from outside the code under test: images drawn here with OpenCV (cv2.circle spots at the pixels of
the ray-plane intersections written here) on a textured panel, the analytic projection of the rays written here for
the rendered frame, the truth of simulated calibration observations, and the analytic loop for the rendered one.
"""

from __future__ import annotations

import copy
import dataclasses as dc
import json

import cv2
import numpy as np
import pytest
from pydrake.geometry import Meshcat
from pydrake.math import RollPitchYaw, RotationMatrix
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource
from pydrake.systems.sensors import ImageGrey8U
from real_scenes import READ_NOISE, _texture

from ptp_drake.calibration.fit import calibrate, line_theta
from ptp_drake.calibration.observations import ViewPlan, observations_from_geometry
from ptp_drake.camera import pose_to_vector
from ptp_drake.config import LaserLayout, load_scenario, ring_layout
from ptp_drake.meshcat_viz import LaserRayVisualizer
from ptp_drake.poses import initial_camera_pose
from ptp_drake.sensing.detect import detect
from ptp_drake.sensing.identify import EpipolarModel, identify
from ptp_drake.sensing.loop import SpotSensor
from ptp_drake.sensor import Sensor

#: Radius (m) of the test layouts: their spots stay inside the 782x582 image from 0.45 m.
RADIUS = 0.1
#: Drawing resolution of a spot, in sub-pixels a side (tests' OpenCV drawing: cv2.circle then cv2.INTER_AREA).
SUPERSAMPLE = 8


def _scenario(n: int, slant_deg: float = 0.0, name: str = "misaligned-in-image"):
    sc = copy.deepcopy(load_scenario(name))
    sc.cross.layout = ring_layout(n, RADIUS, rotation_deg=90.0, slant_deg=slant_deg)
    return sc.validate()


def _rays(sc):
    """The true rays written here: R_CL (p_LO, u_L) + p_CL of the layout at the scenario's mount pose."""
    X_CL = sc.cross.X_CL()
    R, p = X_CL.rotation().matrix(), X_CL.translation()
    lay = sc.cross.layout
    return lay.p_LO() @ R.T + p, lay.u_L() @ R.T


def _pixels(sc, n_C, d):
    """Pixels (N, 2, OpenCV convention) of the spots on the plane n.X = d, and their depths."""
    p, u = _rays(sc)
    P = p + ((d - p @ n_C) / (u @ n_C))[:, None] * u
    k = sc.intrinsics
    return np.column_stack([k.fku * P[:, 0] / P[:, 2] + k.u0, k.fkv * P[:, 1] / P[:, 2] + k.v0]), P[:, 2]


def _drawn_frame(sc, px, z, seed):
    """A textured, shaded panel with one spot per pixel: a disc drawn by cv2.circle (anti-aliased, centre to 1/16 of
    a pixel) on a window SUPERSAMPLE times finer, area-averaged down (cv2.INTER_AREA: the pixel-integrated disc) and
    blurred by 0.8 px (defocus), with read noise."""
    rng = np.random.default_rng(seed)
    k = sc.intrinsics
    H, W = int(k.height), int(k.width)
    yy, xx = np.mgrid[0:H, 0:W].astype(np.float32)
    panel = 70.0 + 20.0 * (xx / W - 0.5) + 10.0 * (yy / H - 0.5) + _texture(rng, (H, W), 3.0)
    spots = np.zeros((H, W), np.float32)
    S, shift = SUPERSAMPLE, 4
    for c, zi in zip(px, z):
        radius = 1.2 * k.fku * sc.sensing.beam_diameter / 4.0 / zi
        half = int(np.ceil(radius)) + 4
        x0, y0 = int(round(c[0])) - half, int(round(c[1])) - half
        fine = np.zeros((2 * half * S + S, 2 * half * S + S), np.float32)
        # low-res point c -> fine pixel coordinates ((c - origin) + 0.5) S - 0.5 (pixel centres at integers)
        centre = [int(round((((c[i] - o) + 0.5) * S - 0.5) * (1 << shift))) for i, o in ((0, x0), (1, y0))]
        cv2.circle(fine, tuple(centre), int(round(radius * S * (1 << shift))), 200.0, -1, cv2.LINE_AA, shift)
        patch = cv2.resize(fine, (2 * half + 1, 2 * half + 1), interpolation=cv2.INTER_AREA)
        spots[y0 : y0 + 2 * half + 1, x0 : x0 + 2 * half + 1] += patch
    spots = cv2.GaussianBlur(spots, (0, 0), 0.8)
    img = panel + spots + rng.normal(0.0, READ_NOISE, (H, W)).astype(np.float32)
    return np.clip(np.round(img), 0, 255).astype(np.uint8)


def _model(sc, order=None) -> EpipolarModel:
    """The true sensor's epipolar model, its lasers renumbered in ``order`` (a permutation) if given."""
    if order is not None:
        sc = copy.deepcopy(sc)
        lasers = sc.cross.layout.lasers
        sc.cross.layout = LaserLayout([lasers[i] for i in order])
    z = sc.sensing.depth_range
    return EpipolarModel(Sensor.from_scenario(sc, "true"), (float(z[0]), float(z[1])))


def _plane(tilt_x_deg: float, tilt_y_deg: float):
    a, b = np.radians(tilt_x_deg), np.radians(tilt_y_deg)
    n = np.array([np.sin(b), -np.sin(a) * np.cos(b), np.cos(a) * np.cos(b)])
    return n / np.linalg.norm(n)


@pytest.mark.parametrize("n_lasers", [3, 5])
def test_drawn_spots_are_detected_and_identified_by_their_segments(n_lasers):
    """Frames drawn with OpenCV at three plane poses: every laser's spot is found within 0.25 px of where it was
    drawn; with the lasers renumbered (the layout's list permuted) each laser still gets its own spot, so the
    identification follows the epipolar segments, not the order of the blobs or of the lasers."""
    sc = _scenario(n_lasers)
    order = np.roll(np.arange(n_lasers), 1)[::-1]  # a permutation that moves every laser but one
    models = {"as listed": (_model(sc), np.arange(n_lasers)), "renumbered": (_model(sc, order), order)}
    for k, (tilt, depth) in enumerate((((0.0, 0.0), 0.6), ((10.0, -8.0), 0.8), ((-12.0, 6.0), 1.1))):
        px, z = _pixels(sc, _plane(*tilt), depth)
        image = _drawn_frame(sc, px, z, seed=k)
        for label, (model, perm) in models.items():
            det = detect(image, model, sc.sensing)
            assert det.all_valid, (label, det.identification.message())
            assert det.pixels.shape == (n_lasers, 2)
            err = np.linalg.norm(det.pixels - px[perm], axis=1)
            assert err.max() < 0.25, (label, tilt, err)
        # identify alone, the blobs given in a shuffled order: the same spot for each laser
        rng = np.random.default_rng(k)
        shuffled = rng.permutation(n_lasers)
        ident = identify(px[shuffled], models["as listed"][0])
        assert ident.all_valid and np.allclose(ident.pixels, px)
        assert ident.message() == f"all {['three', 'four', 'five'][n_lasers - 3]} spots identified"


def test_spot_sensor_has_2n_pixel_ports_and_reads_the_drawn_spots():
    """SpotSensor of a 5-laser model: ports of 10 pixels and 5 flags, and the pixels of a drawn frame."""
    sc = _scenario(5)
    px, z = _pixels(sc, _plane(5.0, 5.0), 0.7)
    image = _drawn_frame(sc, px, z, seed=7)
    sensor = SpotSensor(sc, _model(sc), px.reshape(-1) + 50.0, 0.04)
    assert sensor.GetOutputPort("pixels").size() == 10 and sensor.GetOutputPort("valid").size() == 5
    ctx = sensor.CreateDefaultContext()
    frame = ImageGrey8U(image.shape[1], image.shape[0])
    frame.mutable_data[:, :, 0] = image
    sensor.GetInputPort("image").FixValue(ctx, frame)
    out = sensor.GetOutputPort("pixels").Eval(ctx).reshape(5, 2)
    assert np.linalg.norm(out - px, axis=1).max() < 0.25
    assert np.all(sensor.GetOutputPort("valid").Eval(ctx) == 1.0)


def test_rendered_five_laser_frame_matches_the_analytic_projection():
    """Drake's RgbdSensor frame of a 5-laser layout (slanted by 3 deg, misaligned mount): the five detected spots are
    within 0.15 px of the projection of the ray-plane intersections computed here (no frame of the project's)."""
    from ptp_drake.sensing.render import FrameRenderer

    sc = _scenario(5, slant_deg=3.0)
    sc.initial_distance, sc.initial_tilt_deg = 0.75, [8.0, -6.0]
    renderer = FrameRenderer(sc)
    X_WC = initial_camera_pose(sc)
    image = renderer.render(X_WC, 0.0)
    # the panel z_W = 0 in the camera frame: e_z . (R_WC p_C + p_WC) = 0, i.e. n_C . p_C = d
    R_WC, p_WC = X_WC.rotation().matrix(), X_WC.translation()
    n_C, d = R_WC.T @ np.array([0.0, 0.0, 1.0]), -float(p_WC[2])
    px, _ = _pixels(sc, n_C, d)
    det = detect(image, _model(sc), sc.sensing)
    assert det.all_valid, det.identification.message()
    assert np.linalg.norm(det.pixels - px, axis=1).max() < 0.15


def test_rendered_loop_of_five_lasers_follows_the_analytic_loop():
    """The Drake-route rendered loop (RgbdSensor, detector, identification, SpotSensor) with a 5-laser layout and
    the ``points`` set: no lost frame, detection within 0.3 px, e within 0.05 of the analytic loop's."""
    from ptp_drake.simulate import simulate

    sc = _scenario(5, name="ideal")
    sc.duration = 1.2
    rendered = simulate(sc, "points", "constant", sensing="rendered")
    sc.pixel_noise_std = 0.0
    analytic = simulate(sc, "points", "constant")
    assert rendered.reason == analytic.reason == "time_limit"
    assert rendered.pixels.shape[1] == 10 and rendered.e.shape == analytic.e.shape
    assert np.max(np.abs(rendered.e - analytic.e)) < 0.05
    x = rendered.extra
    assert x["lost_frames"] == 0 and x["detection_max_px"] <= 0.3 and len(x["lost_spot_frames"]) == 5


def _layout_observations(sc, seed: int, noise_px: float = 0.3, n_views: int = 10):
    rng = np.random.default_rng(seed)
    n, d = ViewPlan(n_views).planes(rng)
    p, u = _rays(sc)
    return observations_from_geometry(p, u, sc.intrinsics, n, d, noise_px, rng, sc.image_bounds), (p, u)


def test_lines_model_of_five_lasers_is_within_its_uncertainty():
    """The 20-parameter ``lines`` fit of a 5-laser layout from noisy views (0.3 px, 10 views, 5 seeds): every
    parameter within 4 reported standard errors of the truth, and at least 85 % within 2 (95 % expected)."""
    sc = _scenario(5)
    z = []
    for seed in range(5):
        obs, truth = _layout_observations(sc, seed)
        res = calibrate(obs, sc.estimated_intrinsics(), "lines", float(sc.cross.translation[2]), layout=sc.cross.layout)
        assert res.theta.shape == (20,) and len(res.line_uncertainty) == 5
        z.append((res.line_theta - line_theta(*truth)) / res.line_standard_errors)
    z = np.abs(np.concatenate(z))
    assert z.max() < 4.0 and np.mean(z <= 2.0) >= 0.85, (z.max(), np.mean(z <= 2.0))


@pytest.mark.parametrize("slant_deg", [0.0, 4.0])
def test_mount_pose_of_a_three_laser_layout(slant_deg):
    """The ``cross`` model of a 3-laser layout fits its mount pose C M_L (the layout known): parallel lasers give
    five parameters (t_z is the gauge), slanted ones six; each within 4 standard errors of the scenario's pose, and
    the sensor file it writes round-trips the layout."""
    sc = _scenario(3, slant_deg=slant_deg)
    obs, _ = _layout_observations(sc, seed=3)
    res = calibrate(obs, sc.estimated_intrinsics(), "cross", float(sc.cross.translation[2]), layout=sc.cross.layout)
    truth = np.concatenate([np.radians(sc.cross.rpy_deg), sc.cross.translation])[: len(res.theta)]
    assert res.names[-1] == ("tz" if slant_deg else "ty")
    assert np.all(np.abs(res.theta - truth) <= 4.0 * res.standard_errors), (res.theta - truth) / res.standard_errors
    sf = res.sensor_file()
    sf.validate()
    assert ("t_z fixed" in sf.fit.note) == (slant_deg == 0.0)
    assert sf.cross is not None and sf.cross.layout is not None and sf.cross.n_lasers == 3
    p, u = sf.rays()
    np.testing.assert_allclose(u, res.sensor().u_C, atol=1e-12)


def test_meshcat_draws_one_beam_per_laser():
    """LaserRayVisualizer of a 5-laser sensor: five beams and spots in Meshcat (none for a sixth laser), each spot
    at X_WC p_CS."""
    sc = _scenario(5)
    p_CO, u_C = _rays(sc)
    p_CS = p_CO + 0.6 * u_C
    meshcat = Meshcat()
    calls: dict = {}

    class Recorder:  # a Meshcat that records the transforms it is sent, forwarding everything
        def __getattr__(self, name):
            return getattr(meshcat, name)

        def SetTransform(self, path, X, t=None):
            calls[path] = X.translation() if hasattr(X, "translation") else X
            meshcat.SetTransform(path, X)

    b = DiagramBuilder()
    rays = b.AddSystem(LaserRayVisualizer(Recorder(), p_CO))
    R_WC = RotationMatrix(RollPitchYaw(0.3, -0.2, 1.1)).matrix()
    X_WC = pose_to_vector(R_WC, np.array([0.1, -0.2, 1.0]))
    b.Connect(b.AddSystem(ConstantVectorSource(X_WC)).get_output_port(), rays.get_input_port(0))
    b.Connect(b.AddSystem(ConstantVectorSource(p_CS.reshape(-1))).get_output_port(), rays.get_input_port(1))
    diagram = b.Build()
    assert rays.get_input_port(1).size() == 15
    diagram.ForcedPublish(diagram.CreateDefaultContext())
    for i in range(1, 6):
        assert meshcat.HasPath(f"/lasers/ray{i}/beam") and meshcat.HasPath(f"/lasers/spot{i}")
        np.testing.assert_allclose(calls[f"/lasers/spot{i}"], R_WC @ p_CS[i - 1] + [0.1, -0.2, 1.0], atol=1e-12)
    assert not meshcat.HasPath("/lasers/ray6")


def test_a_layout_file_of_lasers_numbered_beyond_the_sensor_is_refused():
    """Observations of laser 4 for a 3-laser layout, and more simulated views than the rows a file may hold for
    five lasers: one line naming the range, before any work."""
    from ptp_drake.calibration.observations import check_observations
    from ptp_drake.errors import ConfigError

    sc = _scenario(3)
    obs, _ = _layout_observations(sc, seed=0)
    obs.laser[0] = 4
    with pytest.raises(ConfigError, match=r"laser must be in 1\.\.3"):
        check_observations(obs, sc.intrinsics, 2, n_lasers=3)
    from ptp_drake.calibration.observations import MAX_OBSERVATION_ROWS, MAX_VIEWS
    from ptp_drake.calibration.simulated import simulated_observations

    five = _scenario(5)
    with pytest.raises(ConfigError, match=f"views: at most {MAX_OBSERVATION_ROWS // 5} views of 5 lasers"):
        simulated_observations(five, ViewPlan(MAX_VIEWS), 0.3, 0)


def test_detect_and_calibrate_commands_take_a_five_laser_scenario(tmp_path, capsys):
    """`ptp-drake detect` on a drawn 5-laser frame prints five spots (within 0.25 px of where they were drawn) and the
    features of the sets that take the layout only; `ptp-drake calibrate` fits five lines (``lines``) and the
    layout's mount pose (``cross``, five parameters: the lasers are parallel), and writes the layout."""
    from pydrake.common.yaml import yaml_dump_typed

    from ptp_drake.calibration.observations import write_observations
    from ptp_drake.cli.main import main
    from ptp_drake.config.sensor import load_sensor_file
    from ptp_drake.features import FEATURE_SETS

    sc = _scenario(5)
    scenario = tmp_path / "five.yaml"
    scenario.write_text(yaml_dump_typed(sc))
    px, z = _pixels(sc, _plane(6.0, -4.0), 0.8)
    png = tmp_path / "frame.png"
    cv2.imwrite(str(png), _drawn_frame(sc, px, z, seed=11))
    assert main(["detect", str(png), "--scenario", str(scenario), "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["reason"] == "ok" and len(rep["spots"]) == 5
    assert np.linalg.norm(np.array(rep["spots"]) - px, axis=1).max() < 0.25
    takes = {name for name, cls in FEATURE_SETS.items() if cls.layouts != "cross"}
    assert "points" in rep["features"] and set(rep["features"]) <= takes
    obs, _ = _layout_observations(sc, seed=4)
    write_observations(obs, tmp_path / "OBS.csv")
    for model, n_par in (("lines", 20), ("cross", 5)):
        out = tmp_path / f"{model}.yaml"
        args = ["calibrate", "--observations", str(tmp_path / "OBS.csv"), "--scenario", str(scenario)]
        assert main([*args, "--model", model, "--out", str(out), "--json"]) == 0
        res = json.loads(capsys.readouterr().out)
        assert len(res["lines"]) == 5 and len(res["standard_errors"]) == n_par and res["rms_px"] < 0.6
        sf = load_sensor_file(out)
        assert len(sf.lines) == 5 and (model == "lines" or sf.cross.layout.n_lasers == 5)


def test_swapped_spots_are_relabelled_by_both_assignment_routes(monkeypatch):
    """Five lasers, lasers 2 and 5 swapped in one view and laser 3 written as 1 in another (its own spot missing):
    the N! permutations and linear_sum_assignment (the route of more than MAX_PERMUTED_LASERS lasers) give every spot
    its true laser back, and the same records."""
    from ptp_drake.calibration import matching
    from ptp_drake.calibration.matching import predicted_pixels, relabel_views

    sc = _scenario(5)
    obs, (p, u) = _layout_observations(sc, seed=5)
    truth = obs.laser.copy()
    written = obs.laser.copy()
    v0, v1 = obs.view == 2, obs.view == 6
    written[v0 & (truth == 2)], written[v0 & (truth == 5)] = 5, 2
    keep = ~(v1 & (truth == 1))
    written[v1 & (truth == 3)] = 1
    bad = dc.replace(obs, laser=written).subset(keep)
    pred = predicted_pixels(p, u, bad, sc.estimated_intrinsics())
    labels, moved = relabel_views(bad, pred, 3.0)
    np.testing.assert_array_equal(labels, truth[keep])
    monkeypatch.setattr(matching, "MAX_PERMUTED_LASERS", 0)
    labels2, moved2 = relabel_views(bad, pred, 3.0)
    np.testing.assert_array_equal(labels2, truth[keep])
    key = lambda r: (r.view, r.written)  # noqa: E731
    assert [dc.astuple(r) for r in sorted(moved, key=key)] == [dc.astuple(r) for r in sorted(moved2, key=key)]
    assert len(moved) == 3
