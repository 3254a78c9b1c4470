"""The batched goal preparation (goal.py) slice by slice against the Drake route's make_sensor_model.

Both evaluate the same formulas in float; only the order of the sums in the small matrix products differs
(einsum / batched matmul against 2-D matmul, numpy's sin/cos against Drake's RollPitchYaw), so the results
may differ by a few units in the last place: TOL = 1e-13 relative (450 eps) leaves two orders of magnitude
over the largest difference seen (~1e-15, in the first image and through the plane fit of s*).
"""

import copy

import numpy as np
import pytest

from ptp_drake.config import SCENARIO_NAMES, load_scenario
from ptp_drake.diagrams import make_sensor_model
from ptp_drake.errors import ConfigError, ServoTermination
from ptp_drake.features import FEATURE_SETS, make_feature_set
from ptp_drake.geometry import plane_in_camera
from ptp_drake.goal import SensorBatch, prepare_goals
from ptp_drake.poses import D_W, N_W, initial_camera_pose

TOL = 1e-13


def _close(got, ref, what):
    ref = np.asarray(ref, float)
    scale = max(1.0, float(np.abs(ref).max()))
    err = float(np.abs(np.asarray(got, float) - ref).max())
    assert err <= TOL * scale, (what, err, scale)


def _first_plane(scenarios):
    """(n_C (N, 3), D (N,)) of the world plane at each scenario's first camera pose (make_sensor_model's)."""
    poses = [initial_camera_pose(sc) for sc in scenarios]
    R = np.array([X.rotation().matrix() for X in poses])
    p = np.array([X.translation() for X in poses])
    return plane_in_camera(R, p, N_W, D_W)


def _batched(base, scenarios, fs):
    """prepare_goals and s* for the crosses, intrinsic errors and first poses of ``scenarios`` (same base)."""
    c = [sc.cross for sc in scenarios]
    dirs = [x.direction_errors_deg for x in c]
    sensors = SensorBatch.from_crosses(
        base.intrinsics,
        base.cross.baseline,
        [x.translation for x in c],
        [x.rpy_deg for x in c],
        dirs if all(dirs) else None,
        [sc.intrinsics_error for sc in scenarios],
    )
    goals = prepare_goals(sensors, base.depth, _first_plane(scenarios), base.image_bounds)
    return goals, goals.values(fs)


def _drake_reason(sc, features) -> tuple[str, object]:
    """("", SensorModel) or (the reason / field make_sensor_model's route gives, None)."""
    try:
        sc.validate()
    except ConfigError as exc:
        return str(exc).split(":", 1)[0], None
    try:
        return "", make_sensor_model(sc, features)
    except ConfigError as exc:  # no valid desired image: the ServoTermination's detail follows
        assert str(exc).startswith("depth/cross: no valid desired image"), exc
        return ("spot_left_image" if "outside the" in str(exc) else "laser_missed_plane"), None
    except ServoTermination as exc:
        return exc.reason, None


def _check_row(goals, s_star, i, sc, features):
    reason, sm = _drake_reason(sc, features)
    assert goals.reasons()[i] == reason, (i, goals.why[i], reason)
    assert goals.ok[i] == (sm is not None)
    if sm is None:
        return
    _close(goals.sensors.p_CO[i], sm.p_CO, "p_CO")
    _close(goals.sensors.u_C[i], sm.u_C, "u_C")
    _close(goals.pixels[i].reshape(8), sm.x_star_pixels, "desired image (pixels)")
    _close(goals.x_star[i], sm.ctx.x_star, "x*")
    _close(goals.first_image[i], sm.ctx.first_image, "first image")
    _close(s_star[i], sm.s_star, "s*")


@pytest.mark.parametrize("features", list(FEATURE_SETS))
@pytest.mark.parametrize("name", SCENARIO_NAMES)
def test_n1_slice_is_make_sensor_model(name, features):
    """Every built-in scenario and feature set: the one-sensor batch is make_sensor_model."""
    sc = load_scenario(name)
    goals, s_star = _batched(sc, [sc], make_feature_set(features))
    assert len(goals.ok) == 1 and goals.ok[0]
    _check_row(goals, s_star, 0, sc, features)


def _random_scenarios(rng, base, n, spread):
    """n copies of ``base`` with random crosses (``spread`` times 6 cm and 12 deg; some rows far off),
    intrinsic errors and first poses."""
    out = []
    for i in range(n):
        sc = copy.deepcopy(base)
        sc.cross.translation = [float(v) for v in rng.normal(0.0, spread * np.array([0.06, 0.06, 0.05]))]
        sc.cross.rpy_deg = [float(v) for v in rng.normal(0.0, spread * 12.0, 3)]
        sc.cross.direction_errors_deg = [[float(a), float(b)] for a, b in rng.normal(0.0, 0.4, (4, 2))]
        sc.intrinsics_error = [float(v) for v in rng.normal([1.0, 1.0, 0.0, 0.0], [0.04, 0.04, 0.02, 0.02])]
        sc.initial_tilt_deg = [float(v) for v in rng.uniform(-40.0, 40.0, 2)]
        sc.initial_distance = float(rng.uniform(0.5, 1.4))
        if i % 10 == 1:  # a laser on the optical axis: the decoupled features divide by its y = 0 (eq. 115)
            sc.cross.translation, sc.cross.rpy_deg, sc.intrinsics_error = (
                [0.0, 0.15, 0.0],
                [0.0, 0.0, 0.0],
                [1, 1, 0, 0],
            )
            sc.cross.direction_errors_deg = [[0.0, 0.0]] * 4
        if i % 10 == 3:  # out of range: the configuration is refused before any image
            sc.cross.rpy_deg[int(rng.integers(2))] = float(rng.choice([-1, 1]) * rng.uniform(90.0, 120.0))
        if i % 10 == 5:  # the cross beyond the desired plane
            sc.cross.translation[2] = float(base.depth + rng.uniform(0.0, 0.1))
        if i % 10 == 7:
            sc.intrinsics_error[int(rng.integers(2))] = float(-rng.uniform(0.0, 1.0))
        if i % 10 == 9:  # lasers pitched 55 deg, plane tilted 45 deg away from them: laser 1 misses the first plane
            sc.cross.rpy_deg = [float(v) for v in rng.normal([0.0, 55.0, 0.0], 2.0)]
            sc.initial_tilt_deg = [float(v) for v in rng.normal([-45.0, 0.0], 2.0)]
        out.append(sc)
    return out


@pytest.mark.parametrize("features", list(FEATURE_SETS))
def test_random_crosses_against_the_float_route(features):
    """40 random sensors per feature set, with and without image bounds: every row is make_sensor_model's
    (the same reason where it has no goal), and the batch covers valid and every kind of invalid row."""
    rng = np.random.default_rng(20261217)
    seen = set()  # (reason, valid desired image)
    for base_name, spread in (("ideal", 0.2), ("misaligned", 1.0)):  # image bounds enforced / not
        base = load_scenario(base_name)
        scenarios = _random_scenarios(rng, base, 40, spread)
        goals, s_star = _batched(base, scenarios, make_feature_set(features))
        for i, sc in enumerate(scenarios):
            _check_row(goals, s_star, i, sc, features)
        seen |= set(zip(goals.reasons(), goals.goal_ok))
    kinds = {("", True), ("intrinsics_error", False), ("cross.rpy_deg", False), ("spot_left_image", False)}
    kinds |= {("laser_missed_plane", False), ("laser_missed_plane", True)}  # the desired plane, the first plane
    if features == "decoupled":
        kinds.add(("singular_features", True))
    assert kinds <= seen, seen
