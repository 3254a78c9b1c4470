"""The servo loop on the 6-DOF arm: FK/J/IK, diff IK and limits, kinematic/dynamic runs, stability."""

import base64
import json
import os
import re
import subprocess
import sys

import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix
from pydrake.multibody.inverse_kinematics import (
    DifferentialInverseKinematicsParameters,
    DoDifferentialInverseKinematics,
)

from ptp_drake.arm import ARM_URDF, ArmConfig, ArmModel, DifferentialIK
from ptp_drake.arm.stability import arm_linearized_sigma, goal_camera_pose_W
from ptp_drake.config import load_scenario
from ptp_drake.errors import ConfigError, ServoTermination
from ptp_drake.poses import initial_camera_pose
from ptp_drake.simulate import simulate, write_outputs
from ptp_drake.stability import StabilityConfig, linearized_sigma


@pytest.fixture(scope="module")
def arm():
    return ArmModel(ArmConfig())


def rot(axis, a):
    return {"x": RotationMatrix.MakeXRotation, "y": RotationMatrix.MakeYRotation, "z": RotationMatrix.MakeZRotation}[
        axis
    ](a).matrix()


def hand_fk(q):
    """X_WC from the URDF joint origins, composed by hand with numpy (independent of MultibodyPlant)."""

    def T(R=np.eye(3), p=(0, 0, 0)):
        out = np.eye(4)
        out[:3, :3], out[:3, 3] = R, p
        return out

    h = np.pi / 2
    chain = [
        T(p=(0, 0, 0.089159)) @ T(rot("z", q[0])),
        T(rot("y", h), (0, 0.13585, 0)) @ T(rot("y", q[1])),
        T(p=(0, -0.1197, 0.425)) @ T(rot("y", q[2])),
        T(rot("y", h), (0, 0, 0.39225)) @ T(rot("y", q[3])),
        T(p=(0, 0.093, 0)) @ T(rot("z", q[4])),
        T(p=(0, 0, 0.09465)) @ T(rot("y", q[5])),
        T(rot("x", -h), (0, 0.0823, 0)),
        T(p=(0, 0, 0.06)),
    ]
    X = np.eye(4)
    for Ti in chain:
        X = X @ Ti
    return X


def test_model_file_and_limits(arm):
    assert ARM_URDF.is_file() and arm.plant.num_positions() == 6 and arm.plant.num_actuators() == 6
    np.testing.assert_allclose(arm.q_upper, [2.8798, 0.0, 2.7925, 3.1416, 3.1416, 6.2832])
    np.testing.assert_allclose(arm.v_max, [3.1416] * 3 + [3.93] * 3)
    with pytest.raises(ConfigError, match="arm.velocity_limit"):
        ArmConfig(velocity_limit=[1, 1, 1, 1, 1, -1]).validate()
    with pytest.raises(ConfigError, match="arm.q_nominal"):
        ArmModel(ArmConfig(q_nominal=[0.0] * 5))


def test_fk_matches_hand_composition_and_jacobian_matches_finite_differences(arm, rng):
    for _ in range(5):
        q = rng.uniform(-2.5, 2.5, 6)
        np.testing.assert_allclose(arm.X_WC(q).GetAsMatrix4(), hand_fk(q), atol=1e-12)
        J = arm.J_C(q)
        h = 1e-6
        for i in range(6):
            dq = np.zeros(6)
            dq[i] = h
            Xp, Xm = arm.X_WC(q + dq), arm.X_WC(q - dq)
            X0 = arm.X_WC(q)
            v_C = X0.rotation().inverse() @ (Xp.translation() - Xm.translation()) / (2 * h)
            dR = (Xp.rotation().matrix() - Xm.rotation().matrix()) / (2 * h)
            W = X0.rotation().matrix().T @ dR  # [omega_C]x
            w_C = np.array([W[2, 1], W[0, 2], W[1, 0]])
            np.testing.assert_allclose(J[:, i], np.concatenate([v_C, w_C]), atol=1e-8)


def test_ik_reaches_the_initial_pose_non_singular(arm):
    for name in ("ideal", "misaligned", "coarse", "large-misalignment"):
        sc = load_scenario(name)
        X_target = arm.X_WP @ initial_camera_pose(sc)
        q = arm.solve_ik(X_target)
        np.testing.assert_allclose(hand_fk(q), X_target.GetAsMatrix4(), atol=1e-9)
        assert np.all(q >= arm.q_lower) and np.all(q <= arm.q_upper)
        assert np.linalg.svd(arm.J_C(q), compute_uv=False)[-1] > 0.1


def test_singular_and_unreachable_starts_are_config_errors(arm):
    q_sing = np.array([0.0, -1.2, 0.0, -1.0, -1.5, 0.0])  # elbow stretched: workspace boundary
    assert np.linalg.svd(arm.J_C(q_sing), compute_uv=False)[-1] < 1e-9
    with pytest.raises(ConfigError, match="singular"):
        arm.solve_ik(arm.X_WC(q_sing), q_seed=q_sing)
    with pytest.raises(ConfigError, match="not reachable"):
        arm.solve_ik(RigidTransform(RollPitchYaw(np.pi, 0, 0), [1.5, 0.0, 0.2]))


def test_cli_unreachable_start_exits_2_without_traceback(tmp_path):
    yml = tmp_path / "far.yaml"
    yml.write_text("name: far\ninitial_distance: 1.9\n")
    p = subprocess.run(
        [
            sys.executable,
            "-m",
            "ptp_drake.cli",
            "simulate",
            "--plant",
            "arm",
            "--scenario",
            str(yml),
            "--duration",
            "0.1",
            "--no-plots",
            "--out",
            str(tmp_path / "o"),
        ],
        capture_output=True,
        text=True,
    )
    assert p.returncode == 2 and "not reachable" in p.stderr and "initial camera pose" in p.stderr
    assert "Traceback" not in p.stderr


def test_diff_ik_equals_drake_qp_away_from_limits_and_stops_at_a_limit(arm, rng):
    dik = DifferentialIK(arm, True, 0.04)
    ctx = dik.CreateDefaultContext()
    q = np.array([0.05, -1.6, 1.5, -1.8, -1.8, -1.6])
    V = np.array([0.01, -0.02, 0.03, 0.05, -0.04, 0.02])
    dik.GetInputPort("q").FixValue(ctx, q)
    dik.GetInputPort("V_C").FixValue(ctx, V)
    qdot = dik.GetOutputPort("qdot").Eval(ctx)
    # Drake's QP, solved independently, gives the same joint velocities (alpha = 1, J square).
    p = DifferentialInverseKinematicsParameters(6, 6)
    p.set_time_step(0.04)
    p.set_joint_position_limits((arm.q_lower, arm.q_upper))
    p.set_joint_velocity_limits((-arm.v_max, arm.v_max))
    p.set_nominal_joint_position(q)
    J = arm.J_C(q)
    res = DoDifferentialInverseKinematics(q, np.zeros(6), np.r_[V[3:], V[:3]], np.vstack([J[3:], J[:3]]), p)
    np.testing.assert_allclose(qdot, res.joint_velocities, atol=1e-6)
    np.testing.assert_allclose(J @ qdot, V, atol=1e-12)
    # Push joint 2 (upper limit 0) with a twist that needs qdot_2 > 0 right at the limit.
    q_lim = q.copy()
    q_lim[1] = -1e-3
    ctx2 = dik.CreateDefaultContext()
    dik.GetInputPort("q").FixValue(ctx2, q_lim)
    dik.GetInputPort("V_C").FixValue(ctx2, arm.J_C(q_lim) @ np.array([0, 0.5, 0, 0, 0, 0]))
    with pytest.raises(ServoTermination, match="shoulder_lift_joint") as exc:
        dik.GetOutputPort("qdot").Eval(ctx2)
    assert exc.value.reason == "joint_limit" and dik.qp_calls == 1


def test_run_ends_with_joint_limit_when_a_limit_binds(tmp_path):
    """In the ideal run wrist_1 goes from -1.89 to -2.39 rad: a lower limit of -2.0 rad binds."""
    sc = load_scenario("ideal")
    sc.duration = 15.0
    lower = [-2.8798, -3.1416, -2.7925, -2.0, -3.1416, -6.2832]
    r = simulate(sc, "corrected", "constant", plant="arm", arm_config=ArmConfig(position_lower=lower))
    assert r.reason == "joint_limit" and "wrist_1_joint" in r.message and r.sim_time_s < 15.0
    assert r.q[:, 3].min() >= -2.0 and r.q[-1, 3] < -1.98
    write_outputs(r, tmp_path)
    assert json.loads((tmp_path / "summary.json").read_text())["reason"] == "joint_limit"
    assert open(tmp_path / "trajectory.csv").readline().strip().endswith("q1,q2,q3,q4,q5,q6")
    free = simulate(sc, "corrected", "constant", plant="arm", arm_config=ArmConfig(position_lower=lower, limits=False))
    assert free.reason == "time_limit" and free.q[:, 3].min() < -2.1  # without limits it goes through


@pytest.mark.slow
def test_kinematic_arm_reproduces_the_free_camera_trajectory():
    sc = load_scenario("ideal")
    sc.period, sc.duration = 0.0, 10.0
    cam = simulate(sc, "decoupled", "constant", plant="camera", accuracy=1e-12)
    arm_r = simulate(sc, "decoupled", "constant", plant="arm", accuracy=1e-12)
    assert len(cam.t) == len(arm_r.t) == 251
    np.testing.assert_allclose(arm_r.t, cam.t)
    np.testing.assert_allclose(arm_r.e, cam.e, atol=1e-6)
    assert np.abs(arm_r.e - cam.e).max() < 1e-6 and np.linalg.norm(cam.e[-1]) < 0.5 * np.linalg.norm(cam.e[0])
    X_WP = ArmConfig().X_WP()
    for i in (0, 100, 250):
        R, p = arm_r.X_WC[i][:9].reshape(3, 3, order="F"), arm_r.X_WC[i][9:]
        X_PC = X_WP.inverse() @ RigidTransform(RotationMatrix(R), p)
        Rc, pc = cam.X_WC[i][:9].reshape(3, 3, order="F"), cam.X_WC[i][9:]
        np.testing.assert_allclose(X_PC.rotation().matrix(), Rc, atol=1e-6)
        np.testing.assert_allclose(X_PC.translation(), pc, atol=1e-6)


@pytest.mark.slow
def test_dynamic_arm_converges_and_reports_tracking_errors():
    sc = load_scenario("ideal")
    sc.duration = 20.0
    r = simulate(sc, "corrected", "constant", plant="arm", arm_mode="dynamic")
    kin = simulate(sc, "corrected", "constant", plant="arm", arm_mode="kinematic")
    assert r.reason == "converged" and kin.reason == "converged"
    s = r.summary()
    assert s["arm_mode"] == "dynamic" and 0 < s["max_joint_tracking_error_rad"] < 3e-3
    assert s["final_joint_tracking_error_rad"] < 1e-5 and s["max_camera_position_error_m"] < 2e-3
    assert 0 < s["max_camera_rotation_error_rad"] < 2e-3
    # The tracked camera follows the ideal (kinematic) one closely: same error history to 2 % of ||e(0)||.
    assert np.abs(r.e - kin.e).max() < 0.02 * np.linalg.norm(kin.e[0])


CASES = [
    ("points", (0.04, 0.10, 0.09), (-15, 9, 12), (1, 1, 0, 0)),
    ("corrected", (-0.06, 0.0, 0.0), (0, 0, 7), (1.05, 0.95, 0.01, -0.02)),
    ("area-angles", (0.02, -0.03, 0.01), (5, -4, 20), (0.9, 1.1, 0, 0)),
    ("decoupled", (0.01, 0.0, 0.0), (0, 0, 0), (1, 1, 0, 0)),
    ("plane", (0.0, 0.02, 0.0), (3, 0, 0), (1.1, 1.0, 0, 0)),
]


@pytest.mark.parametrize("features,t,r,k", CASES)
def test_arm_linearization_gives_the_free_camera_sigma(features, t, r, k):
    cfg = StabilityConfig(features=features, translation=t, rotation_deg=r, intrinsics_error=k)
    a, c = arm_linearized_sigma(cfg), linearized_sigma(cfg)
    np.testing.assert_allclose(a.sigma, c.sigma, atol=1e-6)
    assert a.stable == c.stable and a.extra["min_singular_value"] > 0.1 and len(a.A_eigenvalues) == 6
    assert sorted(abs(a.A_eigenvalues))[2] < 1e-9  # 3 structural zeros


def test_goal_configuration_puts_the_camera_parallel_at_depth():
    arm = ArmModel(ArmConfig())
    q = arm.solve_ik(goal_camera_pose_W(arm, 0.6))
    X_PC = arm.X_WP.inverse() @ RigidTransform(hand_fk(q))
    np.testing.assert_allclose(X_PC.translation(), [0, 0, 0.6], atol=1e-9)
    np.testing.assert_allclose(X_PC.rotation().matrix() @ [0, 0, 1], [0, 0, -1], atol=1e-9)


def test_cli_stability_arm_json_matches_camera():
    def run(plant):
        p = subprocess.run(
            [
                sys.executable,
                "-m",
                "ptp_drake.cli",
                "stability",
                "--features",
                "points",
                "--plant",
                plant,
                "--translation",
                "0.04",
                "0.1",
                "0.09",
                "--json",
            ],
            capture_output=True,
            text=True,
        )
        assert p.returncode == 0, p.stderr
        return json.loads(p.stdout)

    a, c = run("arm"), run("camera")
    np.testing.assert_allclose(a["sigma"], c["sigma"], atol=1e-6)
    assert a["route"] == "linearize-arm" and set(c) <= set(a)


def test_meshcat_recording_is_saved(tmp_path):
    sc = load_scenario("coarse")
    sc.duration = 0.4
    r = simulate(sc, "corrected", "constant", plant="arm", meshcat_html=tmp_path / "rec.html")
    html = (tmp_path / "rec.html").read_text()
    assert r.extra["meshcat_html"] == str(tmp_path / "rec.html")
    assert html.lstrip().lower().startswith("<!doctype html") or "<html" in html[:2000]
    assert len(html) > 100_000
    # The meshcat commands are embedded as base64 msgpack; the animation must carry the laser rays and spots.
    commands = [
        base64.b64decode(c) for c in re.findall(r"data:application/octet-binary;base64,([A-Za-z0-9+/=]+)", html)
    ]
    animation = [c for c in commands if b"set_animation" in c]
    assert len(animation) == 1
    for i in range(1, 5):
        assert b"/lasers/ray%d" % i in animation[0] and b"/lasers/spot%d" % i in animation[0]
    assert any(b"/lasers/ray1/beam" in c and b"set_object" in c for c in commands)


@pytest.mark.parametrize("where", ["missing_parent_file", "read_only_dir"])
def test_cli_unwritable_meshcat_html_exits_2_before_the_run(tmp_path, where):
    if where == "missing_parent_file":
        blocker = tmp_path / "file"
        blocker.write_text("")
        target = blocker / "sub" / "rec.html"  # the parent cannot be created under a file
    else:
        ro = tmp_path / "ro"
        ro.mkdir()
        ro.chmod(0o500)
        target = ro / "rec.html"
        if os.access(ro, os.W_OK):  # root ignores permissions
            pytest.skip("directory permissions are not enforced for this user")
    p = subprocess.run(
        [
            sys.executable,
            "-m",
            "ptp_drake.cli",
            "simulate",
            "--plant",
            "arm",
            "--duration",
            "30",
            "--meshcat-html",
            str(target),
            "--no-plots",
            "--out",
            str(tmp_path / "o"),
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert p.returncode == 2 and "meshcat-html" in p.stderr and "Traceback" not in p.stderr
    assert not (tmp_path / "o").exists()  # rejected up front, before the simulation


@pytest.mark.slow
def test_saturate_keeps_the_joint_velocities_within_the_limit_and_converges():
    """on_limit='saturate': Drake's QP velocities are applied, so |qdot| <= v_max holds on the logged joint
    path (finite differences), the limit binds for part of the run, and the servo still converges."""
    sc = load_scenario("ideal")
    vmax = 0.05
    stop = simulate(sc, "corrected", "constant", plant="arm", arm_config=ArmConfig(velocity_limit=[vmax] * 6))
    assert stop.reason == "joint_limit" and "velocity limit" in stop.message
    sat = simulate(
        sc,
        "corrected",
        "constant",
        plant="arm",
        log_period=0.002,  # 2 ms joint log
        arm_config=ArmConfig(velocity_limit=[vmax] * 6, on_limit="saturate"),
    )
    assert sat.reason == "converged"
    qdot = np.diff(sat.q, axis=0) / np.diff(sat.t)[:, None]
    assert np.abs(qdot).max() <= vmax * (1 + 1e-3)  # Drake's QP meets the bound to its solver tolerance (1.4e-4)
    assert 0.05 < sat.extra["limit_active_fraction"] < 0.5 and sat.extra["first_limit_time_s"] <= 0.04  # first period
    free = simulate(sc, "corrected", "constant", plant="arm", arm_config=ArmConfig(limits=False))
    assert np.abs(np.diff(free.q, axis=0) / np.diff(free.t)[:, None]).max() > vmax  # the limit does bind


def test_saturate_at_a_position_limit_ends_when_drake_reports_stuck():
    sc = load_scenario("ideal")
    lower = [-2.8798, -3.1416, -2.7925, -2.0, -3.1416, -6.2832]
    r = simulate(
        sc, "corrected", "constant", plant="arm", arm_config=ArmConfig(position_lower=lower, on_limit="saturate")
    )
    assert r.reason == "joint_limit" and "kStuck" in r.message and "wrist_1_joint" in r.message
    assert r.q[:, 3].min() >= -2.0 - 1e-6


def test_on_limit_is_validated():
    with pytest.raises(ConfigError, match="arm.on_limit"):
        ArmConfig(on_limit="ignore").validate()
    with pytest.raises(ConfigError, match="saturate"):
        ArmConfig(on_limit="saturate", limits=False).validate()
