"""The servo loop (analytic route) with laser layouts other than the paper's cross: the capability of each feature
set, ``plane`` and ``points`` for any N >= 3 lasers, their interaction matrices, local stability and ``--layout``."""

import dataclasses as dc

import numpy as np
import pytest

from ptp_drake.cli.main import main
from ptp_drake.config import Intrinsics, LaserCross, load_scenario
from ptp_drake.config.layout import cross_layout, ring_layout
from ptp_drake.config.sensor import cross_sensor_file, save_sensor_file
from ptp_drake.control import combination_matrix
from ptp_drake.diagrams import make_sensor_model
from ptp_drake.errors import ConfigError
from ptp_drake.features import FEATURE_SETS, make_feature_set
from ptp_drake.features.base import is_paper_cross
from ptp_drake.geometry import intersect_plane, normalized_points, plane_from_tilt
from ptp_drake.servo import run_of
from ptp_drake.simulate import simulate
from ptp_drake.stability import StabilityConfig, direct_M, direct_sigma, linearized_sigma
from ptp_drake.stability.config import sensor_and_law

RING3 = ring_layout(3, 0.12)
RING5 = ring_layout(4, 0.12, central=True)  # four on a ring and a central beam (last)
SLANTED3 = ring_layout(3, 0.08, slant_deg=4.0, rotation_deg=20.0)  # lasers not parallel
#: Mounts (translation m, rpy deg) of the sensor frame L in C. The 5-laser layout is mounted off the optical axis,
#: so that its central beam's spot moves in the image.
IDEAL, OFF_AXIS, MISALIGNED = (
    ((0.0, 0.0, 0.0), (0, 0, 0)),
    ((0.03, 0.02, 0.0), (0, 0, 0)),
    ((0.03, 0.02, 0.01), (2, -3, 5)),
)


def scenario_with(layout, mount, name="ideal", **fields):
    sc = load_scenario(name)
    sc.cross.layout = layout
    sc.cross.translation, sc.cross.rpy_deg = [float(v) for v in mount[0]], [float(v) for v in mount[1]]
    return dc.replace(sc, **fields)


# ---------------------------------------------------------------- capability
def test_capabilities_and_the_refusal_line():
    assert {n: FEATURE_SETS[n].layouts for n in FEATURE_SETS if n in ("plane", "points")} == {
        "plane": "any",
        "points": "any",
    }
    for name in ("points-combination", "area-angles", "decoupled", "corrected"):
        assert FEATURE_SETS[name].layouts == "cross"
        fs = make_feature_set(name)
        fs.check_layout(LaserCross())  # the paper's cross
        fs.check_layout(LaserCross(baseline=0.2, layout=cross_layout(0.2)))  # given explicitly
        with pytest.raises(ConfigError) as exc:
            fs.check_layout(LaserCross(layout=RING3))
        assert str(exc.value) == (
            f"features {name}: works only with the paper's four-laser cross; this sensor has 3 lasers, parallel"
        )
    assert not is_paper_cross(LaserCross(baseline=0.2, layout=cross_layout(0.15)))  # another baseline
    with pytest.raises(ConfigError, match="has 5 lasers, not parallel"):
        make_feature_set("area-angles").check_layout(LaserCross(layout=ring_layout(5, 0.1, slant_deg=5)))
    with pytest.raises(ConfigError, match="features decoupled: works only"):
        make_sensor_model(scenario_with(RING3, IDEAL), "decoupled")


def test_estimated_sensor_of_another_number_of_lasers_is_refused():
    five = cross_sensor_file(LaserCross(layout=RING5), Intrinsics())
    from ptp_drake.sensor import Sensor

    with pytest.raises(ConfigError, match="has 5 lasers, the scenario's sensor 4"):
        make_sensor_model(load_scenario("ideal"), "points", Sensor.from_file(five, "five"))


# ---------------------------------------------------------------- the cross given as a layout
@pytest.mark.parametrize("features", ["plane", "points"])
def test_the_cross_as_a_layout_is_bit_identical(features):
    sc = dc.replace(load_scenario("misaligned"), duration=2.0)
    explicit = dc.replace(sc, cross=dc.replace(sc.cross, layout=cross_layout(sc.cross.baseline)))
    a, b = simulate(run_of(sc, features)), simulate(run_of(explicit, features))
    assert a.reason == b.reason and len(a.t) > 40
    for field in ("t", "e", "v", "X_WC", "pixels", "s_star"):
        assert np.array_equal(getattr(a, field), getattr(b, field)), field


# ---------------------------------------------------------------- convergence of plane and points
CONVERGENCE = [(RING3, IDEAL), (RING3, MISALIGNED), (RING5, OFF_AXIS), (RING5, MISALIGNED)]


@pytest.mark.parametrize("layout, mount", CONVERGENCE, ids=["3-ideal", "3-misaligned", "5-off-axis", "5-misaligned"])
@pytest.mark.parametrize("features", ["plane", "points"])
def test_plane_and_points_converge_for_any_layout(features, layout, mount):
    """Noise-free runs from the default first pose (30 deg, 1.05 m) to Z* = 0.6 m, parallel, lambda = 0.6, T = 40 ms.

    Near the goal the sampled loop is C e_k+1 = (I - lambda T M) C e_k, M = C L_s (C L^)^+ of the direct route
    (stability.direct_M, no simulation). The simulated C e at the end is that product applied from t1 = 25 s to 2e-3,
    and the mismatch is the quadratic remainder, not a model error: from t1 = 15 s, where ||e|| is >= 10x larger,
    it is >= 10x larger too. The final pose is the goal's: ||e|| fell by > 1e4, which leaves < 0.2 mm and 0.02 deg.
    """
    gain, T = 0.6, 0.04
    sc = scenario_with(layout, mount, gain=gain, duration=30.0)
    res = simulate(run_of(sc, features))
    assert res.reason == "converged", res.message
    cfg = StabilityConfig(features, translation=mount[0], rotation_deg=mount[1], layout=layout)
    _, _, law = sensor_and_law(cfg)
    C, step = combination_matrix(law.L_star, law.W), np.eye(3) - gain * T * direct_M(cfg)

    def mismatch(t1):
        k1 = int(np.searchsorted(res.t, t1))
        predicted = np.linalg.matrix_power(step, len(res.t) - 1 - k1) @ C @ res.e[k1]
        return np.linalg.norm(C @ res.e[-1] - predicted) / np.linalg.norm(predicted), np.linalg.norm(res.e[k1])

    (late, e_late), (early, e_early) = mismatch(25.0), mismatch(15.0)
    assert late < 2e-3 and e_early > 10 * e_late and early > 10 * late
    en = np.linalg.norm(res.e, axis=1)
    assert en[-1] < 1e-4 * en[0]
    s = res.summary()
    assert abs(s["final_depth_error_mm"]) < 0.2 and s["final_parallelism_error_deg"] < 0.02


# ---------------------------------------------------------------- interaction matrices
def feature_rates_fd(fs, ctx, n, D, h=1e-6):
    """d s / d v by central differences of s(x) as the camera moves by each twist component (x from the rays of
    ctx.sensor on the plane seen from the moved camera): independent of eqs. 12, 18 and 42."""
    from pydrake.math import RigidTransform, RollPitchYaw

    sensor = ctx.sensor
    cols = []
    for j in range(6):
        s = []
        for sign in (1.0, -1.0):
            d = np.zeros(6)
            d[j] = sign * h
            X = RigidTransform(RollPitchYaw(d[3:]), d[:3])
            R, p = X.rotation().matrix(), X.translation()
            x = normalized_points(intersect_plane(R.T @ n, n @ p + D, sensor.p_CO, sensor.u_C))
            s.append(np.asarray(fs.value(x, ctx), float))
        cols.append((s[0] - s[1]) / (2 * h))
    return np.column_stack(cols)


@pytest.mark.parametrize(
    "layout, mount", [(RING3, IDEAL), (RING5, OFF_AXIS), (SLANTED3, MISALIGNED)], ids=["3", "5", "slanted"]
)
@pytest.mark.parametrize("features", ["plane", "points"])
def test_interaction_model_matches_finite_differences(features, layout, mount, rng):
    sm = make_sensor_model(scenario_with(layout, mount), features)
    fs, ctx = sm.features, sm.ctx
    assert not ctx.paper_cross and ctx.sensor.name == "nominal"
    if features == "points":  # the central beam of the nominal layout meets the camera centre: left out
        assert fs.k == (4 if layout is RING5 else 3) and len(sm.s_star) == fs.k
    for _ in range(5):
        n, D = plane_from_tilt(*np.radians(rng.uniform(-20, 20, 2)), rng.uniform(0.5, 1.1))
        L = fs.interaction_model(n, D, ctx)
        np.testing.assert_allclose(L, feature_rates_fd(fs, ctx, n, D), atol=1e-6, rtol=1e-6)


def test_points_are_the_epipolar_coordinates():
    """For the cross the coordinates are (y1, x2, y3, x4); for a ring the spot of laser i on a fronto-parallel plane
    at depth Z is X0_i / Z, so its coordinate is |X0_i| / Z signed by the largest component of X0_i."""
    fs = make_feature_set("points")
    sm = make_sensor_model(scenario_with(RING3, IDEAL), fs)
    X0 = RING3.p_LO()[:, :2]
    sign = np.sign(X0[np.arange(3), np.argmax(np.abs(X0), axis=1)])
    np.testing.assert_allclose(sm.s_star, sign * np.linalg.norm(X0, axis=1) / 0.6, rtol=1e-12)
    x = np.random.default_rng(3).normal(0, 0.1, (3, 2))
    s, _ = fs.value_batch(x[None], sm.ctx)
    np.testing.assert_allclose(s[0], fs.value(x, sm.ctx), rtol=1e-14)
    np.testing.assert_allclose(fs.jacobian(x, sm.ctx) @ x.reshape(6), fs.value(x, sm.ctx), rtol=1e-14)


# ---------------------------------------------------------------- local stability: Linearize vs direct
@pytest.mark.parametrize("law", ["constant", "current"])
@pytest.mark.parametrize("features", ["plane", "points"])
def test_linearize_matches_direct_for_three_lasers(features, law):
    cfg = StabilityConfig(features, law, translation=MISALIGNED[0], rotation_deg=MISALIGNED[1], layout=RING3)
    a, b = linearized_sigma(cfg), direct_sigma(cfg)
    np.testing.assert_allclose(np.sort_complex(a.sigma), np.sort_complex(b.sigma), atol=1e-8)
    ev = a.A_eigenvalues
    assert np.sum(np.abs(ev) < 1e-9) == 3  # the structural zeros of the plane-to-plane link
    np.testing.assert_allclose(np.sort_complex(ev[np.abs(ev) >= 1e-9]), np.sort_complex(-cfg.gain * a.sigma), atol=1e-9)
    sampled = linearized_sigma(dc.replace(cfg, period=0.04))
    np.testing.assert_allclose(np.sort_complex(sampled.sigma), np.sort_complex(b.sigma), atol=1e-6)


# ---------------------------------------------------------------- the command line
def run_main(args, capsys):
    """(exit code, stderr lines) of ``ptp-drake`` in this process."""
    try:
        code = main(args)
    except SystemExit as exc:  # argparse's usage errors
        code = exc.code
    return code, capsys.readouterr().err.strip().splitlines()


def write_layout(path, layout):
    from pydrake.common.yaml import yaml_dump_typed

    path.write_text(yaml_dump_typed(layout))
    return str(path)


@pytest.mark.parametrize("features", ["area-angles", "decoupled"])
def test_cli_refuses_a_cross_set_on_three_lasers(features, tmp_path, capsys):
    flags = ["simulate", "--layout", write_layout(tmp_path / "ring.yaml", RING3), "--features", features]
    code, err = run_main([*flags, "--out", str(tmp_path / "out")], capsys)
    assert code == 2 and len(err) == 1 and not (tmp_path / "out").exists()
    assert err[0] == (
        f"ptp-drake simulate: error: features {features}: works only with the paper's four-laser cross; "
        "this sensor has 3 lasers, parallel"
    )


def test_cli_layout_runs_and_replays(tmp_path, capsys):
    layout = write_layout(tmp_path / "ring.yaml", RING3)
    flags = ["--features", "points", "--duration", "8", "--gain", "0.6", "--no-plots"]
    assert run_main(["simulate", "--layout", layout, *flags, "--out", str(tmp_path / "a")], capsys)[0] == 0
    run_yaml = str(tmp_path / "a" / "run.yaml")
    assert run_main(["simulate", "--config", run_yaml, "--no-plots", "--out", str(tmp_path / "b")], capsys)[0] == 0
    a, b = ((tmp_path / d / "trajectory.csv").read_text() for d in "ab")
    assert a == b and len(a.splitlines()) > 70
    sensor = cross_sensor_file(LaserCross(layout=RING5), Intrinsics())
    save_sensor_file(sensor, tmp_path / "five.yaml")  # a sensor file's cross.layout is a layout too
    flags[flags.index("points")] = "plane"
    code, _ = run_main(
        ["simulate", "--layout", str(tmp_path / "five.yaml"), *flags, "--out", str(tmp_path / "c")], capsys
    )
    assert code == 0 and "point: [0.0, 0.0, 0.0]" in (tmp_path / "c" / "run.yaml").read_text()


def test_cli_bad_layout_and_sensor_files(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("lasers:\n  - {point: [0, 0, 0], direction: [0, 0, 1]}\n")
    code, err = run_main(["simulate", "--layout", str(bad), "--out", str(tmp_path / "o")], capsys)
    assert code == 2 and err[-1].endswith(f"argument --layout: layout ({bad}).lasers: needs 3 to 16 lasers, got 1")
    other = tmp_path / "other.yaml"
    other.write_text("kind: plane\n")
    code, err = run_main(["simulate", "--layout", str(other), "--out", str(tmp_path / "o")], capsys)
    assert code == 2 and "holds neither `lasers`" in err[-1]
    save_sensor_file(cross_sensor_file(LaserCross(layout=RING5), Intrinsics()), tmp_path / "five.yaml")
    flags = ["simulate", "--sensor", str(tmp_path / "five.yaml"), "--out", str(tmp_path / "o")]
    code, err = run_main(flags, capsys)
    assert code == 2 and len(err) == 1 and "a model of 5 lasers, the scenario's sensor has 4" in err[0]
    code, err = run_main(["simulate", "--scenario", "coarse", "--layout", write_layout(
        tmp_path / "ring.yaml", RING3), "--features", "points", "--out", str(tmp_path / "o")], capsys)  # fmt: skip
    assert code == 2 and "the sensor has 3 lasers but scenario.cross.direction_errors_deg has 4 rows" in err[-1]
    assert not (tmp_path / "o").exists()


# ---------------------------------------------------------------- surfaces meet N rays
@pytest.mark.parametrize("kind", ["plane", "sphere", "cylinder", "mesh"])
def test_surfaces_meet_the_rays_of_any_layout(kind, tmp_path):
    """The N spots of one call are those of N one-ray calls and lie on the surface (its closed form)."""
    from pydrake.math import RigidTransform, RollPitchYaw

    from ptp_drake.config.surface import SurfaceConfig
    from ptp_drake.surfaces import Pose, make_surface

    if kind == "mesh":
        trimesh = pytest.importorskip("trimesh")
        box = trimesh.creation.box(extents=(2.0, 2.0, 0.2))
        box.apply_translation((0.0, 0.0, -0.1))  # top face on z_S = 0, like the plane
        box.export(str(tmp_path / "box.stl"))
        config = SurfaceConfig(kind="mesh", file=str(tmp_path / "box.stl"))
    else:
        config = SurfaceConfig(kind=kind, radius=0.8 if kind != "plane" else 0.0, axis="y")
    surface = make_surface(config)
    X_WC = Pose.from_rigid(RigidTransform(RollPitchYaw(np.pi + 0.2, -0.1, 0.3), [0.05, -0.02, 0.7]))
    for layout in (RING5, SLANTED3):
        p_CO, u_C = LaserCross(translation=[0.03, 0.02, 0.0], rpy_deg=[2, -3, 5], layout=layout).rays_C()
        together = surface.intersect(surface.pose(0.0), X_WC, p_CO, u_C)
        assert together.shape == (layout.n_lasers, 3)
        for i in range(layout.n_lasers):
            one = surface.intersect(surface.pose(0.0), X_WC, p_CO[i : i + 1], u_C[i : i + 1])
            np.testing.assert_allclose(together[i], one[0], atol=1e-12)
        p_W = together @ X_WC.R.T + X_WC.p
        if kind in ("plane", "mesh"):
            np.testing.assert_allclose(p_W[:, 2], 0.0, atol=1e-12)
        else:
            d = p_W - [0.0, 0.0, -0.8]
            r = np.linalg.norm(d if kind == "sphere" else d[:, [0, 2]], axis=1)
            np.testing.assert_allclose(r, 0.8, atol=1e-12)


# ---------------------------------------------------------------- the batched goal for N lasers
@pytest.mark.parametrize("features", ["plane", "points"])
@pytest.mark.parametrize("layout", [RING3, RING5], ids=["3", "5"])
def test_batched_goal_matches_make_sensor_model(features, layout, rng):
    """goal.SensorBatch / prepare_goals / GoalImages.values for M mounts of one layout (rays (M, N, 3), direction
    errors (M, N, 2)) against make_sensor_model of each mount (the Drake route's): x*, first image, s* to 1e-13."""
    from ptp_drake.geometry import plane_in_camera
    from ptp_drake.goal import SensorBatch, prepare_goals
    from ptp_drake.poses import D_W, N_W, initial_camera_pose

    M, n = 4, layout.n_lasers
    t = rng.uniform(-0.02, 0.02, (M, 3)) + [0.03, 0.02, 0.0]
    rpy, dirs = rng.uniform(-4, 4, (M, 3)), rng.uniform(-0.5, 0.5, (M, n, 2))
    scenarios = []
    for i in range(M):
        sc = scenario_with(layout, (t[i], rpy[i]))
        sc.cross.direction_errors_deg = dirs[i].tolist()
        scenarios.append(sc.validate())
    X = [initial_camera_pose(sc) for sc in scenarios]
    first = plane_in_camera(
        np.array([x.rotation().matrix() for x in X]), np.array([x.translation() for x in X]), N_W, D_W
    )
    base = scenarios[0]
    sensors = SensorBatch.from_crosses(base.intrinsics, base.cross.baseline, t, rpy, dirs, layout=layout)
    goals = prepare_goals(sensors, base.depth, first, base.image_bounds)
    s_star = goals.values(make_feature_set(features))
    assert goals.ok.all() and s_star.shape == (M, 4 if (features == "points" and n == 5) else 3)
    for i, sc in enumerate(scenarios):
        sm = make_sensor_model(sc, features)
        np.testing.assert_allclose(goals.x_star[i], sm.ctx.x_star, rtol=0, atol=1e-13)
        np.testing.assert_allclose(goals.first_image[i], sm.ctx.first_image, rtol=0, atol=1e-13)
        np.testing.assert_allclose(s_star[i], sm.s_star, rtol=0, atol=1e-13)


def test_a_set_declares_a_known_capability():
    from ptp_drake.features import FeatureSet, register_feature_set

    class Toy(FeatureSet):
        name, label, layouts = "toy-layouts", "toy", "some"

    with pytest.raises(ConfigError, match="layouts must be one of any, parallel, cross"):
        register_feature_set(Toy)
    assert "toy-layouts" not in FEATURE_SETS


def test_the_parallel_capability():
    from ptp_drake.features import FeatureSet

    class Parallel(FeatureSet):
        name, layouts = "parallel-toy", "parallel"

    fs = Parallel()
    for cross in (
        LaserCross(),
        LaserCross(layout=RING3),
        LaserCross(layout=RING5, direction_errors_deg=[[0.1, 0]] * 5),
    ):
        fs.check_layout(cross)  # parallel layouts (direction errors are the mount's, as for the cross)
    with pytest.raises(ConfigError) as exc:
        fs.check_layout(LaserCross(layout=SLANTED3))
    assert (
        str(exc.value)
        == "features parallel-toy: works only with parallel lasers; this sensor has 3 lasers, not parallel"
    )


@pytest.mark.parametrize("features", ["plane", "points"])
def test_direct_route_of_the_current_law_with_a_models_lines(features):
    """The current law with a wrong model's lines (the nominal cross, mounted misaligned): the plane it triangulates
    at x* is not the desired one, so its L^ at the goal is not L*; the direct route takes that L^ and agrees with
    Linearize (with L* it would not: sigma differ by > 0.05)."""
    cfg = StabilityConfig(features, "current", translation=MISALIGNED[0], rotation_deg=MISALIGNED[1])
    cfg = cfg.with_sensor("nominal")
    a, b = linearized_sigma(cfg), direct_sigma(cfg)
    np.testing.assert_allclose(np.sort_complex(a.sigma), np.sort_complex(b.sigma), atol=1e-8)
    constant = direct_sigma(dc.replace(cfg, law="constant")).sigma  # the law with L* (the same at e = 0 otherwise)
    assert np.max(np.abs(np.sort_complex(constant) - np.sort_complex(b.sigma))) > 0.05


def test_cli_stability_of_a_layout(tmp_path, capsys):
    """``stability --layout`` prints the sigma of the direct route's StabilityConfig with that layout; a cross set is
    refused in one line."""
    import json

    layout = write_layout(tmp_path / "ring.yaml", RING3)
    mount = ["--translation", *map(str, MISALIGNED[0]), "--rotation", *map(str, MISALIGNED[1])]
    assert main(["stability", "--features", "points", "--layout", layout, *mount, "--route", "direct", "--json"]) == 0
    got = np.array([complex(*v) if isinstance(v, list) else v for v in json.loads(capsys.readouterr().out)["sigma"]])
    want = direct_sigma(StabilityConfig("points", translation=MISALIGNED[0], rotation_deg=MISALIGNED[1], layout=RING3))
    np.testing.assert_allclose(np.sort_complex(got.astype(complex)), np.sort_complex(want.sigma), atol=1e-12)
    code, err = run_main(["stability", "--features", "area-angles", "--layout", layout], capsys)
    assert code == 2 and err == [
        "ptp-drake stability: error: features area-angles: works only with the paper's four-laser cross; "
        "this sensor has 3 lasers, parallel"
    ]
