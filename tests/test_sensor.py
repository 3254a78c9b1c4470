"""The one sensor type (ptp_drake/sensor.py) against independent computations, and the servo's use of it."""

import dataclasses as dc

import numpy as np
import pytest

from ptp_drake.config import Intrinsics, LaserCross, load_scenario
from ptp_drake.config.sensor import LaserLine, SensorFile, cross_sensor_file, save_sensor_file
from ptp_drake.diagrams import make_sensor_model
from ptp_drake.errors import ConfigError
from ptp_drake.features import FEATURE_SETS, FeatureContext
from ptp_drake.geometry import intersect_plane, points_at_depth, reference_points_X0
from ptp_drake.plane_fit import fit_plane
from ptp_drake.scalar import AutoDiffXd, ExtractGradient, ExtractValue, InitializeAutoDiff
from ptp_drake.sensing.identify import EpipolarModel
from ptp_drake.sensor import Sensor, line_errors, resolve_sensor
from ptp_drake.stability import StabilityConfig

INTR = Intrinsics(fku=1010.0, fkv=1030.0, u0=395.0, v0=288.0)


def _random_rays(rng, shape=(4,)):
    """Origins within 0.2 m of the camera, unit directions within ~35 deg of the optical axis."""
    p = rng.uniform(-0.2, 0.2, shape + (3,))
    u = np.concatenate([rng.uniform(-0.7, 0.7, shape + (2,)), np.ones(shape + (1,))], axis=-1)
    return p, u / np.linalg.norm(u, axis=-1, keepdims=True)


def test_points_at_depth_is_on_the_ray_at_that_depth():
    """Against the direct formula, written per laser: mu = (Z - p_z) / u_z, p + mu u; the result has Z = Z and lies
    on the ray (its offset from p is parallel to u)."""
    rng = np.random.default_rng(3)
    p, u = _random_rays(rng)
    for Z in (0.0, 0.37, 2.2):
        P = points_at_depth(p, u, Z)
        for i in range(4):
            mu = (Z - p[i][2]) / u[i][2]
            np.testing.assert_allclose(P[i], [p[i][k] + mu * u[i][k] for k in range(3)], rtol=0, atol=1e-15)
        np.testing.assert_allclose(P[:, 2], Z, atol=1e-15)
        np.testing.assert_allclose(np.cross(P - p, u), 0.0, atol=1e-15)
    np.testing.assert_array_equal(reference_points_X0(p, u), points_at_depth(p, u, 0.0))


def test_points_at_depth_batch_axis_equals_the_loop():
    rng = np.random.default_rng(4)
    p, u = _random_rays(rng, (7, 4))
    Z = rng.uniform(0.3, 2.0, 7)
    batch = points_at_depth(p, u, Z[:, None])
    loop = np.stack([points_at_depth(p[n], u[n], Z[n]) for n in range(7)])
    np.testing.assert_array_equal(batch, loop)
    np.testing.assert_array_equal(
        points_at_depth(p, u, 0.8), np.stack([points_at_depth(q, v, 0.8) for q, v in zip(p, u)])
    )
    np.testing.assert_array_equal(reference_points_X0(p, u)[2], reference_points_X0(p[2], u[2]))


def test_points_at_depth_autodiff_matches_float_and_the_derivative():
    """AutoDiffXd in (Z, p_1): same values as float; dP/dZ = u / u_z and dP_1/dp_1x = (1, 0, 0) (a closed form)."""
    rng = np.random.default_rng(5)
    p, u = _random_rays(rng)
    Z = 0.9
    ad = InitializeAutoDiff(np.array([Z, p[0, 0]])).ravel()
    p_ad = p.astype(object) + AutoDiffXd(0.0, np.zeros(2))
    p_ad[0, 0] = ad[1]
    P = points_at_depth(p_ad, u, ad[0])
    np.testing.assert_allclose(ExtractValue(P).reshape(4, 3), points_at_depth(p, u, Z), rtol=0, atol=1e-15)
    G = ExtractGradient(P.reshape(-1, 1)).reshape(4, 3, 2)
    np.testing.assert_allclose(G[..., 0], u / u[:, 2:3], atol=1e-14)
    np.testing.assert_allclose(G[0, :, 1], [1.0, 0.0, 0.0], atol=1e-14)
    np.testing.assert_allclose(G[1:, :, 1], 0.0, atol=0)


def test_spots_on_a_fronto_parallel_plane_are_the_points_at_depth():
    """Sensor.spots (ray-plane intersection, eq. 20) on Z = Z0 equals the ray points at depth Z0; on a tilted plane
    the spots satisfy n.X + D = 0 and lie on the rays."""
    rng = np.random.default_rng(6)
    p, u = _random_rays(rng)
    p[:, 2] = rng.uniform(-0.05, 0.05, 4)
    s = Sensor(INTR, p, u)
    np.testing.assert_allclose(s.spots(np.array([0.0, 0.0, 1.0]), -1.3), s.points_at_depth(1.3), atol=1e-14)
    n = np.array([0.2, -0.1, 1.0]) / np.linalg.norm([0.2, -0.1, 1.0])
    S = s.spots(n, -1.1)
    np.testing.assert_allclose(S @ n - 1.1, 0.0, atol=1e-14)
    np.testing.assert_allclose(np.cross(S - s.p_CO, s.u_C), 0.0, atol=1e-14)
    np.testing.assert_array_equal(S, intersect_plane(n, -1.1, s.p_CO, s.u_C))


def test_epipolar_segments_are_the_projected_ray_points():
    """Segment end points: pixels (f_u X/Z + u0, f_v Y/Z + v0) of the ray points at Z_min and Z_max, computed here;
    a ray point at any depth in between is on the segment (distance ~0) and its depth is recovered."""
    rng = np.random.default_rng(7)
    p, u = _random_rays(rng)
    s = Sensor(INTR, p, u)
    epi = EpipolarModel(s, (0.3, 2.0))
    for k, Z in enumerate((0.3, 2.0)):
        mu = (Z - p[:, 2]) / u[:, 2]
        X = p + mu[:, None] * u
        px = np.column_stack([INTR.fku * X[:, 0] / X[:, 2] + INTR.u0, INTR.fkv * X[:, 1] / X[:, 2] + INTR.v0])
        np.testing.assert_allclose(epi.segments()[:, k], px, atol=1e-9)
    Zm = 0.77
    X = p + ((Zm - p[:, 2]) / u[:, 2])[:, None] * u
    px = np.column_stack([INTR.fku * X[:, 0] / Zm + INTR.u0, INTR.fkv * X[:, 1] / Zm + INTR.v0])
    np.testing.assert_allclose(np.diag(epi.distances(px)), 0.0, atol=1e-9)
    np.testing.assert_allclose(np.diag(epi.depths(px)), Zm, rtol=1e-9)
    with pytest.raises(ConfigError, match="depth_range"):
        EpipolarModel(s, (2.0, 0.3))
    with pytest.raises(ConfigError, match="forward"):
        Sensor(INTR, p, -u).segments((0.3, 2.0))


def test_line_errors_of_a_shifted_line():
    """Laser 3 moved by (1, 2, 0) mm and tilted by 0.01 rad about X: those errors at any depth, zero elsewhere."""
    truth = Sensor.from_cross(LaserCross(), INTR)
    p, u = truth.p_CO.copy(), truth.u_C.copy()
    p[2] += [1e-3, 2e-3, 0.0]
    u[2] = [0.0, -np.sin(0.01), np.cos(0.01)]
    model = Sensor(INTR, p, u)
    Z = 0.8
    ep, ea = line_errors(model, truth, Z)
    shift = np.array([1e-3, 2e-3 - Z * np.tan(0.01)])  # the tilted line's point at Z (truth: u = (0, 0, 1))
    np.testing.assert_allclose(ep, [0, 0, np.linalg.norm(shift), 0], atol=1e-15)
    np.testing.assert_allclose(ea, [0, 0, 0.01, 0], atol=1e-15)


def test_constructors_agree():
    """A cross, its sensor file and the scenario's ``true`` give the same rays; ``nominal`` is the ideal cross."""
    sc = load_scenario("misaligned")
    true = Sensor.from_scenario(sc, "true")
    from_file = Sensor.from_file(cross_sensor_file(sc.cross, sc.intrinsics))
    np.testing.assert_allclose(from_file.points_at_depth(0.6), true.points_at_depth(0.6), atol=1e-15)
    np.testing.assert_allclose(from_file.u_C, true.u_C, atol=1e-15)
    assert from_file.ideal_baseline() == true.ideal_baseline() == sc.cross.baseline
    nominal = Sensor.from_scenario(sc, "nominal")
    L = sc.cross.baseline
    np.testing.assert_allclose(nominal.p_CO, [[0, L, 0], [-L, 0, 0], [0, -L, 0], [L, 0, 0]], atol=1e-15)
    assert nominal.intrinsics == sc.estimated_intrinsics()
    with pytest.raises(ConfigError, match="sensor"):
        resolve_sensor("truth", sc)
    assert resolve_sensor(None, sc) is None


def test_the_ideal_model_is_a_sensor():
    """No sensor given = Sensor.ideal: the same desired image, s*, first image and intrinsics bit for bit; its
    plane is eq. 52's (plane_fit), not the triangulation."""
    sc = load_scenario("misaligned")
    for name in FEATURE_SETS:
        a, b = make_sensor_model(sc, name), make_sensor_model(sc, name, Sensor.ideal(sc))
        np.testing.assert_array_equal(a.s_star, b.s_star)
        np.testing.assert_array_equal(a.ctx.x_star, b.ctx.x_star)
        np.testing.assert_array_equal(a.ctx.first_image, b.ctx.first_image)
        assert a.intrinsics == b.intrinsics == sc.estimated_intrinsics() and a.ctx.L == sc.cross.baseline
        assert a.estimate is a.ctx.sensor and not a.estimate.plane_from_lines
    ctx = FeatureContext(L=0.15, Z_star=0.6, x_star=a.ctx.x_star)
    x = a.ctx.x_star + 0.01
    np.testing.assert_array_equal(ctx.fit_plane(x), fit_plane(x, ctx.x_star, 0.6, ctx.direction_prior(), 1e-3))
    assert ctx.sensor.ideal_baseline() == 0.15


def test_stability_takes_the_resolved_sensor(tmp_path):
    """``with_sensor`` resolves once: ``true`` is the scenario's sensor, a file its lines; the sigma of the
    ``plane`` features with the true lines is 1 (exact triangulation, as with the string before)."""
    cfg = StabilityConfig(features="plane", law="current", translation=(0.04, 0.1, 0.09), rotation_deg=(-15, 9, 12))
    true = cfg.with_sensor("true")
    assert isinstance(true.sensor, Sensor) and true.sensor.name == "true"
    np.testing.assert_allclose(true.sensor.p_CO, cfg.scenario().cross.rays_C()[0], atol=1e-15)
    save_sensor_file(cross_sensor_file(cfg.scenario().cross, cfg.scenario().intrinsics), tmp_path / "s.yaml")
    filed = cfg.with_sensor(str(tmp_path / "s.yaml"))
    np.testing.assert_allclose(filed.sensor.points_at_depth(0.6), true.sensor.points_at_depth(0.6), atol=1e-15)
    assert cfg.with_sensor(None).sensor is None
    assert dc.replace(cfg, sensor=true.sensor).validate().sensor is true.sensor


def _moved_sensor_file(sc, path, dx: float) -> SensorFile:
    """The scenario's true lines with laser 1's point moved by dx (m) along X_C, written to ``path``."""
    f = cross_sensor_file(sc.cross, sc.estimated_intrinsics())
    lines = [dc.replace(line, point=list(line.point)) for line in f.lines]
    lines[0] = LaserLine(1, [lines[0].point[0] + dx, lines[0].point[1], 0.0], list(lines[0].direction))
    f = SensorFile("lines", f.intrinsics, None, lines)
    save_sensor_file(f, path)
    return f


def _segments_from_file(f: SensorFile, depth_range) -> np.ndarray:
    """numpy: each line's points at Z_min, Z_max projected with the file's intrinsics, (4, 2, 2)."""
    K = f.intrinsics
    out = np.zeros((4, 2, 2))
    for line in f.lines:
        p, u = np.array(line.point), np.array(line.direction)
        for k, Z in enumerate(depth_range):
            X = p + (Z - p[2]) / u[2] * u
            out[line.laser - 1, k] = [K.fku * X[0] / Z + K.u0, K.fkv * X[1] / Z + K.v0]
    return out


def _samples(seg, w, h, step=4.0, margin=12):
    """Points every ``step`` px along a segment, inside the image by ``margin`` px and below the status line."""
    a, b = seg
    n = int(np.linalg.norm(b - a) / step)
    pts = a + np.linspace(0, 1, n + 1)[:, None] * (b - a)
    keep = (pts[:, 0] > margin) & (pts[:, 0] < w - margin) & (pts[:, 1] > 30) & (pts[:, 1] < h - margin)
    return pts[keep]


def _dist_to_segment(pts, seg):
    a, d = seg[0], seg[1] - seg[0]
    s = np.clip((pts - a) @ d / (d @ d), 0, 1)
    return np.linalg.norm(pts - a - s[:, None] * d, axis=1)


def _colour_near(rgb, pts, colour, radius=1) -> np.ndarray:
    """Per point: the smallest colour distance to ``colour`` in the (2 radius + 1)^2 pixels around it."""
    out = []
    for u, v in pts:
        c, r = int(round(u)), int(round(v))
        patch = rgb[r - radius : r + radius + 1, c - radius : c + radius + 1].reshape(-1, 3).astype(float)
        out.append(np.min(np.linalg.norm(patch - np.asarray(colour, float), axis=1)))
    return np.array(out)


def test_saved_frames_draw_the_detectors_segments(tmp_path):
    """``simulate --sensor FILE --sensing rendered --save-frames 1``: laser 1's line moved by 4 cm in the file; the
    frame shows laser 1's segment where the file's line and intrinsics put it (numpy, here), not the nominal one."""
    pytest.importorskip("ptp_drake.sensing.render")
    import cv2

    from ptp_drake.cli.main import main
    from ptp_drake.sensing.frames import LASER_COLOURS

    sc = load_scenario("ideal")
    f = _moved_sensor_file(sc, tmp_path / "moved.yaml", 0.04)
    out = tmp_path / "run"
    args = ["simulate", "--sensing", "rendered", "--duration", "0.1", "--save-frames", "1", "--no-plots"]
    assert main(args + ["--sensor", str(tmp_path / "moved.yaml"), "--out", str(out)]) in (0, 1)  # input accepted
    frames = sorted((out / "frames").glob("*.png"))
    assert frames, "no frame saved"
    rgb = cv2.cvtColor(cv2.imread(str(frames[0])), cv2.COLOR_BGR2RGB)
    h, w = rgb.shape[:2]
    drawn = _segments_from_file(f, sc.sensing.depth_range)
    nominal = _segments_from_file(cross_sensor_file(sc.cross, sc.estimated_intrinsics()), sc.sensing.depth_range)
    assert np.linalg.norm(drawn[0] - nominal[0], axis=1).max() > 30.0  # the file's laser 1 is far from the nominal
    # away from the other lasers' segments (their colours may cover a pixel) and from the spots (near the nominal)
    on_model = _samples(drawn[0], w, h)
    on_model = on_model[(_dist_to_segment(on_model, nominal[0]) > 25.0)]
    on_nominal = _samples(nominal[0], w, h)
    on_nominal = on_nominal[(_dist_to_segment(on_nominal, drawn[0]) > 6.0)]
    for j in (1, 2, 3):
        on_model = on_model[_dist_to_segment(on_model, drawn[j]) > 12.0]
        on_nominal = on_nominal[_dist_to_segment(on_nominal, drawn[j]) > 12.0]
    assert len(on_model) > 20 and len(on_nominal) > 20
    colour = LASER_COLOURS[0]
    near_model, near_nominal = _colour_near(rgb, on_model, colour), _colour_near(rgb, on_nominal, colour)
    # measured: 17-25 on the file's segment (anti-aliased line), > 130 on the nominal one (grey panel, the blob)
    assert np.all(near_model < 40.0) and np.all(near_nominal > 100.0)


def _spots_png(path, centres, shape=(582, 782), sigma=1.6):
    """numpy: red Gaussian spots at sub-pixel centres on a grey background, an 8-bit BGR PNG."""
    import cv2

    rows, cols = np.mgrid[0 : shape[0], 0 : shape[1]].astype(float)
    img = np.full(shape, 0.25)
    for u, v in centres:
        img += 0.6 * np.exp(-((cols - u) ** 2 + (rows - v) ** 2) / (2 * sigma**2))
    g = np.round(np.clip(img, 0, 1) * 255).astype(np.uint8)
    cv2.imwrite(str(path), np.dstack([np.full(shape, 64, np.uint8), np.full(shape, 64, np.uint8), g]))
    return path


def test_detect_cli_identifies_and_normalizes_with_the_given_sensor(tmp_path, capsys):
    """``detect --sensor true``: the features are those of the pixels normalized with the true intrinsics (s - s*
    of the true model); ``--sensor FILE`` with laser 1's line moved 4 cm: laser 1 is missing."""
    import json

    from ptp_drake.camera import normalize, project
    from ptp_drake.cli.main import main
    from ptp_drake.geometry import plane_from_tilt

    sc = load_scenario("coarse")
    n, D = plane_from_tilt(np.radians(-12.0), np.radians(9.0), 0.75)
    px = project(sc.intrinsics, intersect_plane(n, D, *sc.cross.rays_C()))
    image = _spots_png(tmp_path / "spots.png", px)
    assert main(["detect", str(image), "--scenario", "coarse", "--sensor", "true", "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    np.testing.assert_allclose(np.array(rep["spots"]), px, atol=0.1)
    m = make_sensor_model(sc, "corrected", Sensor.from_scenario(sc, "true"))
    x = normalize(sc.intrinsics, np.array(rep["spots"]).reshape(8))
    m.ctx.first_image, m.ctx.u_prior = x, None
    s = np.asarray(m.features.value(x, m.ctx), float)
    np.testing.assert_allclose(rep["features"]["corrected"]["s"], s, atol=1e-12)
    np.testing.assert_allclose(rep["features"]["corrected"]["e"], s - m.s_star, atol=1e-12)
    _moved_sensor_file(sc, tmp_path / "moved.yaml", 0.04)
    assert main(["detect", str(image), "--scenario", "coarse", "--sensor", str(tmp_path / "moved.yaml"), "--json"]) == 1
    rep = json.loads(capsys.readouterr().out)
    assert rep["status"] == ["missing", "ok", "ok", "ok"]


def test_the_servo_diagram_exposes_the_detectors_sensor(tmp_path):
    """A rendered loop given a sensor: the diagram's estimate is that sensor (held once, by the features' context),
    and the detector's segments are its segments, those computed here from the file with numpy."""
    pytest.importorskip("ptp_drake.sensing.render")
    from ptp_drake.servo import MakeFreeCameraServoDiagram

    sc = load_scenario("ideal")
    f = _moved_sensor_file(sc, tmp_path / "moved.yaml", 0.04)
    moved = resolve_sensor(str(tmp_path / "moved.yaml"), sc)
    sd = MakeFreeCameraServoDiagram(sc, "corrected", model=moved, sensing="rendered")
    assert sd.sensor.estimate is moved and sd.sensor.ctx.sensor is moved and sd.sensor.intrinsics is moved.intrinsics
    used = sd.parts["spot_sensor"].model
    assert used.sensor is moved
    np.testing.assert_array_equal(sd.sensor.epipolar().segments(), used.segments())
    np.testing.assert_allclose(used.segments(), _segments_from_file(f, sc.sensing.depth_range), atol=1e-9)
