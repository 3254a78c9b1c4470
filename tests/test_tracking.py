"""Moving surfaces and the laws that track them: keyframed motion, the steady lag of the sampled loop with latency
against its closed forms, the feedforward that removes it and its stability (tracking.py, feedforward.py)."""

import copy
import re

import numpy as np
import pytest

from ptp_drake.config import load_scenario
from ptp_drake.config.run import RunConfig
from ptp_drake.config.surface import MotionKeyframes, SurfaceConfig, SurfaceMotion
from ptp_drake.errors import ConfigError
from ptp_drake.faults.stability import closed_form_gain_bound, delayed_roots, max_stable_gain_delayed
from ptp_drake.geometry import plane_in_camera
from ptp_drake.simulate import simulate
from ptp_drake.surfaces import make_surface
from ptp_drake.systems import vector_to_pose
from ptp_drake.tracking import (
    linearized_tracking,
    max_stable_gain_mode,
    measured_lag,
    mode_roots,
    steady_depth,
    steady_error,
    tracking_run,
)

T = 0.04
#: The gain and latency of the lag tests: lambda T = 0.02, N = 2 frames (stable up to lambda T = 0.618).
GAIN, LATENCY, DURATION = 0.5, 2, 15.0


def _receding(v):
    return (0.0, 0.0, 0.0, 0.0, 0.0, -v)  # along n_S = -z_S, away from the camera


# -- the closed forms of the sampled loop -------------------------------------------------------------------------


@pytest.mark.parametrize("latency", [0, 1, 3])
def test_mode_roots_of_the_proportional_law_are_the_delayed_polynomial(latency):
    """The mode matrix's roots are those of z^N (z - 1) + lambda T sigma (faults/stability.py, another formula)."""
    sigma = [1.0, 0.97 + 0.2j, 2.5]
    got = mode_roots(sigma, 2.0, T, latency)
    want = delayed_roots(sigma, 2.0, T, latency)
    np.testing.assert_allclose(np.sort_complex(got), np.sort_complex(want), atol=1e-10)
    assert max_stable_gain_mode(sigma, T, latency) == pytest.approx(max_stable_gain_delayed(sigma, T, latency), 1e-8)


@pytest.mark.parametrize("latency", [0, 2, 5])
def test_steady_lag_of_the_sampled_loop_is_rate_over_lambda_sigma_whatever_t_and_n(latency):
    """The fixed point of e_k+1 = e_k + T r - T sigma lambda e_k-N is r / (lambda sigma); both estimates remove it."""
    for sigma in (1.0, 0.6, 2.5):
        assert steady_error(sigma, 0.12, T, latency, "none", 0.005).real == pytest.approx(0.005 / (0.12 * sigma), 1e-12)
        for ff in ("kalman", "integral"):
            assert abs(steady_error(sigma, 0.12, T, latency, ff, 0.005)) < 1e-15


def test_kalman_loop_with_an_exact_model_keeps_the_proportional_bound():
    """sigma = 1: the filter's error is autonomous (separation), so the roots are the proportional law's and the
    filter's, and the largest stable gain is 2 sin(pi / (2 (2N + 1))) / T."""
    for N in (0, 2, 4):
        assert max_stable_gain_mode(1.0, T, N, "kalman") == pytest.approx(closed_form_gain_bound(N) / T, 1e-8)


# -- the measured lag against the closed forms ---------------------------------------------------------------------


@pytest.mark.parametrize("features", ["plane", "points"])
def test_steady_depth_is_the_closed_form_of_the_feature(features):
    """Exact steady state (root of V_z(Z) = v) against the closed form of the feature's depth dependence: Z for
    the plane features, 1/Z for the points (Z - Z* = (v/lambda) / (1 - v / (lambda Z*)))."""
    for v in (0.001, 0.005):
        run = tracking_run(features, _receding(v), gain=GAIN, latency=LATENCY, duration=DURATION)
        q = v / GAIN
        closed = q if features == "plane" else q / (1.0 - q / run.scenario.depth)
        assert steady_depth(run, v) == pytest.approx(closed, rel=1e-8)


@pytest.mark.parametrize("features", ["plane", "points", "corrected"])
def test_depth_lag_of_a_plane_moving_along_its_normal(features):
    """1, 2, 5 mm/s, T = 40 ms, N = 2 frames: the proportional law's depth lag is the closed form within 2 %; with
    the Kalman feedforward it is below 2 % of it."""
    for v in (0.001, 0.002, 0.005):
        run = tracking_run(features, _receding(v), gain=GAIN, latency=LATENCY, duration=DURATION)
        closed = steady_depth(run, v)
        lag = measured_lag(run)
        assert lag.depth == pytest.approx(closed, rel=0.02) and lag.reason == "time_limit"
        comp = measured_lag(
            tracking_run(features, _receding(v), "kalman", gain=GAIN, latency=LATENCY, duration=DURATION)
        )
        assert abs(comp.depth) < 0.02 * closed and comp.reason == "converged"


@pytest.mark.parametrize("features", ["plane", "points", "corrected"])
def test_angular_lag_of_a_plane_rotating_about_an_axis_in_it(features):
    """0.5 deg/s about x_S (in the plane, under the camera): angular lag omega / lambda within 2 % (T = 40 ms, N = 2);
    with the Kalman feedforward below 2 % of it."""
    w = np.radians(0.5)
    twist = (w, 0.0, 0.0, 0.0, 0.0, 0.0)
    lag = measured_lag(tracking_run(features, twist, gain=GAIN, latency=LATENCY, duration=DURATION))
    assert lag.angle == pytest.approx(w / GAIN, rel=0.02)
    comp = measured_lag(tracking_run(features, twist, "kalman", gain=GAIN, latency=LATENCY, duration=DURATION))
    assert comp.angle < 0.02 * w / GAIN


# -- the Kalman feedforward's stability ----------------------------------------------------------------------------


def _misaligned(features, gain, latency, feedforward="none", duration=40.0):
    sc = load_scenario("misaligned")
    sc.pixel_noise_std, sc.gain, sc.faults.latency_frames = 0.0, float(gain), latency
    sc.initial_distance, sc.initial_tilt_deg, sc.duration = sc.depth + 0.005, [0.0, 0.0], duration
    return RunConfig(scenario=sc, features=features, feedforward=feedforward, log_period=sc.period)


def _assert_same_roots(a, b, atol):
    """Every root of ``a`` matches one root of ``b`` (nearest unused), to ``atol``."""
    assert len(a) == len(b)
    left = list(b)
    for z in a:
        i = int(np.argmin(np.abs(np.asarray(left) - z)))
        assert abs(left.pop(i) - z) < atol, (z, a, b)


def test_feedforward_linearization_through_drake_is_the_polynomial_route():
    """misaligned, points-combination, N = 2: sigma from Drake's linearization of the plain sampled loop, then the
    eigenvalues of the linearized Kalman and integral loops against the roots of the mode matrices."""
    ev = linearized_tracking(_misaligned("points-combination", 0.5, 0))
    sigma = (1.0 - ev[np.abs(ev - 1.0) > 1e-7]) / (0.5 * T)
    assert len(sigma) == 3
    for ff in ("kalman", "integral"):
        ev = linearized_tracking(_misaligned("points-combination", 0.5, 2, ff))
        task = ev[(np.abs(ev - 1.0) > 1e-7) & (np.abs(ev) > 1e-7)]
        _assert_same_roots(task, mode_roots(sigma, 0.5, T, 2, ff), 1e-8)


def test_drake_linearize_where_it_applies_and_the_update_jacobian_agree():
    """One discrete group (no latency, no feedforward): Drake's Linearize and the AutoDiffXd Jacobian of the update
    give the same eigenvalues; with the filter (two groups) Linearize is refused, not run (it would abort)."""
    run = _misaligned("corrected", 0.5, 0)
    a = np.sort_complex(linearized_tracking(run, drake_linearize=True))
    b = np.sort_complex(linearized_tracking(run, drake_linearize=False))
    np.testing.assert_allclose(a, b, atol=1e-10)
    with pytest.raises(
        ConfigError, match="linearize: Drake's Linearize needs one discrete state group, this loop has 2"
    ):
        linearized_tracking(_misaligned("corrected", 0.5, 0, "kalman"), drake_linearize=True)


def test_kalman_gain_bound_under_latency_checked_by_simulation():
    """misaligned, points-combination, N = 5: the Kalman loop's largest stable gain (about half the proportional
    law's) is stable at 0.9x and diverges at 1.1x in the simulated loop, where the proportional law still converges."""
    ev = linearized_tracking(_misaligned("points-combination", 0.5, 0))
    sigma = (1.0 - ev[np.abs(ev - 1.0) > 1e-7]) / (0.5 * T)
    bound = max_stable_gain_mode(sigma, T, 5, "kalman")
    assert bound < 0.6 * max_stable_gain_delayed(sigma, T, 5)
    norms = {}
    for f in (0.9, 1.1):
        for ff in ("kalman", "none"):
            r = simulate(_misaligned("points-combination", f * bound, 5, ff))
            n = np.linalg.norm(r.e, axis=1)
            norms[f, ff] = (r.reason, n[-len(n) // 4 :].max() / n[: len(n) // 4].max())
    assert norms[0.9, "kalman"][0] == "converged" and norms[0.9, "kalman"][1] < 0.1
    assert norms[1.1, "kalman"][0] == "diverged" and norms[1.1, "kalman"][1] > 10
    assert norms[1.1, "none"][0] == "converged"


def test_kalman_feedforward_is_unstable_at_every_gain_when_sigma_is_far_from_one():
    """misaligned decoupled (sigma = 0.118 +- 0.644 i): the filter's model L* K* = I is far from M, the estimate
    feeds the error back, and the loop is unstable at any gain (polynomial route and Drake's linearization)."""
    ev = linearized_tracking(_misaligned("decoupled", 0.5, 0))
    sigma = (1.0 - ev[np.abs(ev - 1.0) > 1e-7]) / (0.5 * T)
    assert np.max(np.abs(mode_roots(sigma, 1e-3, T, 0, "kalman"))) > 1.0
    ev = linearized_tracking(_misaligned("decoupled", 0.05, 0, "kalman"))
    assert np.max(np.abs(ev)) > 1.0


# -- keyframed motion, the routes and bad input --------------------------------------------------------------------


def test_keyframes_at_constant_speed_are_the_constant_twist():
    """A straight keyframed path at 2 mm/s (PiecewisePose) gives the run of the twist (se3), to rounding."""
    runs = []
    for motion in (
        SurfaceMotion(twist=[0.0] * 5 + [-0.002]),
        SurfaceMotion(keyframes=MotionKeyframes([0.0, 30.0], [[0, 0, 0], [0, 0, -0.06]], [[0, 0, 0], [0, 0, 0]])),
    ):
        run = tracking_run("corrected", _receding(0.0), gain=GAIN, duration=10.0)
        run.scenario.surface = SurfaceConfig(motion=motion)
        runs.append(simulate(run))
    np.testing.assert_allclose(runs[0].e, runs[1].e, rtol=0, atol=1e-12)
    s = make_surface(runs[1].run.scenario.surface)
    np.testing.assert_allclose(s.motion.velocity_S(5.0), [0, 0, 0, 0, 0, -0.002], atol=1e-15)
    np.testing.assert_allclose(s.pose(np.array([40.0])).p, [[0.0, 0.0, -0.06]], atol=1e-15)  # the last one is held


def test_keyframes_from_yaml(tmp_path):
    path = tmp_path / "kf.yaml"
    path.write_text(
        "surface:\n  motion:\n    keyframes: {times: [0, 10], xyz: [[0, 0, 0], [0, 0, -0.01]], "
        "rpy_deg: [[0, 0, 0], [2, 0, 0]]}\n"
    )
    sc = load_scenario(path)
    s = make_surface(sc.surface)
    assert s.moving
    np.testing.assert_allclose(s.pose(5.0).p, [0.0, 0.0, -0.005], atol=1e-15)


@pytest.mark.parametrize(
    "kf, message",
    [
        (
            MotionKeyframes([0.0, 1.0, 1.0], [[0, 0, 0]] * 3, [[0, 0, 0]] * 3),
            "keyframes.times: must be >= 0 s and strictly",
        ),
        (
            MotionKeyframes([0.0, 2.0, 1.0], [[0, 0, 0]] * 3, [[0, 0, 0]] * 3),
            "keyframes.times: must be >= 0 s and strictly",
        ),
        (MotionKeyframes([-1.0, 1.0], [[0, 0, 0]] * 2, [[0, 0, 0]] * 2), "keyframes.times: must be >= 0 s"),
        (MotionKeyframes([0.0], [[0, 0, 0]], [[0, 0, 0]]), "keyframes.times: takes at least 2 finite times"),
        (MotionKeyframes([0.0, float("nan")], [[0, 0, 0]] * 2, [[0, 0, 0]] * 2), "keyframes.times: takes at least 2"),
        (MotionKeyframes([0.0, 1.0], [[0, 0, 0]], [[0, 0, 0]] * 2), "keyframes.xyz: takes one row per time (2), got 1"),
        (MotionKeyframes([0.0, 1.0], [[0, 0, 0]] * 2, [[0, 0, 0]] * 3), "keyframes.rpy_deg: takes one row per time"),
        (MotionKeyframes([0.0, 1.0], [[0, 0, 0], [0, 0]], [[0, 0, 0]] * 2), "keyframes.xyz[1]: takes 3 finite numbers"),
        (MotionKeyframes([0.0, 1.0], [[0, 0, 0], [0, 0, np.inf]], [[0, 0, 0]] * 2), "keyframes.xyz[1]: takes 3 finite"),
        (MotionKeyframes([0.0, 1.0], [[0, 0, 0]] * 2, [[0, 0, 0], [np.nan, 0, 0]]), "keyframes.rpy_deg[1]: takes 3"),
    ],
)
def test_bad_keyframes_are_refused_naming_the_field(kf, message):
    with pytest.raises(ConfigError, match=re.escape("surface.motion." + message)):
        SurfaceConfig(motion=SurfaceMotion(keyframes=kf)).validate()


def test_twist_and_keyframes_together_are_refused():
    kf = MotionKeyframes([0.0, 1.0], [[0, 0, 0]] * 2, [[0, 0, 0]] * 2)
    with pytest.raises(ConfigError, match="surface.motion.keyframes: give either a twist or keyframes, not both"):
        SurfaceConfig(motion=SurfaceMotion(twist=[0.0] * 5 + [0.001], keyframes=kf)).validate()


def test_a_plane_coming_through_the_camera_ends_the_run():
    """A plane approaching at 0.2 m/s, faster than the loop can retreat (lambda Z* = 0.072 m/s for the linear depth
    feature): the run ends with surface_reached_camera where the plane meets the sensor, not later."""
    sc = load_scenario("ideal")
    sc.image_bounds = False  # else the spots leave the image first
    sc.surface = SurfaceConfig(motion=SurfaceMotion(twist=[0.0] * 5 + [0.2]))
    r = simulate(RunConfig(scenario=sc, features="plane", log_period=sc.period))
    assert r.reason == "surface_reached_camera" and "reached the camera" in r.message
    # The last logged sample still had the camera and the lasers' origins in front of the plane, within 2 cm of it.
    s = make_surface(sc.surface)
    n_C, D = plane_in_camera(*vector_to_pose(r.X_WC[-1]), *s.plane(s.pose(r.t[-1])))
    p_CO, _ = sc.cross.rays_C()
    side = np.vstack([np.zeros((1, 3)), p_CO]) @ n_C + D
    assert -0.02 < side.max() < 0


def test_feedforward_refused_where_it_does_not_apply():
    sc = load_scenario("ideal")
    with pytest.raises(ConfigError, match="feedforward: 'lead' is not one of none, kalman, integral"):
        RunConfig(scenario=sc, feedforward="lead").validate()
    with pytest.raises(ConfigError, match="feedforward: kalman is added to the constant law; got law current"):
        RunConfig(scenario=sc, law="current", feedforward="kalman").validate()
    with pytest.raises(ConfigError, match="feedforward: kalman runs on the free camera's discrete sampled loop"):
        RunConfig(scenario=sc, plant="arm", feedforward="kalman").validate()
    cont = copy.deepcopy(sc)
    cont.period = 0.0
    with pytest.raises(ConfigError, match="feedforward: integral runs on the free camera's discrete sampled loop"):
        RunConfig(scenario=cont, feedforward="integral").validate()
    with pytest.raises(ConfigError, match="feedforward: kalman runs on the free camera"):
        RunConfig(scenario=sc, feedforward="kalman", discrete_camera=False).validate()


def test_rendered_scene_refuses_a_moving_surface_before_any_work():
    sc = load_scenario("ideal")
    sc.surface = SurfaceConfig(motion=SurfaceMotion(twist=[0.0] * 5 + [-0.001]))
    with pytest.raises(ConfigError, match=r"surface: the rendered scene draws .*no motion"):
        simulate(RunConfig(scenario=sc, sensing="rendered"))


def test_linearization_refuses_a_moving_surface():
    run = tracking_run("corrected", _receding(0.001), gain=GAIN)
    with pytest.raises(ConfigError, match="surface: the linearization at the goal needs a still surface"):
        linearized_tracking(run)


def test_the_kinematic_arm_tracks_a_receding_panel_with_the_same_lag():
    """The arm's surface is posed on its panel and moves the same way: the depth lag of the proportional law is the
    closed form within 2 % (lambda = 0.5, 20 s: the transient is 16 mm x 0.98^500 ~ 1e-3 mm)."""
    v = 0.002
    run = tracking_run("corrected", _receding(v), gain=GAIN, duration=20.0)
    closed = steady_depth(run, v)
    run.plant = "arm"
    r = simulate(run)
    assert r.reason == "time_limit"
    assert 1e-3 * r.extra["final_depth_error_mm"] == pytest.approx(closed, rel=0.02)


def test_command_line_feedforward_and_keyframes(tmp_path, capsys):
    """``simulate --feedforward kalman`` on a keyframed plane writes it to run.yaml and ``--config`` replays it;
    bad keyframes and a feedforward on the current law exit 2 with the field named, before any work."""
    import json

    from ptp_drake.cli.main import main

    scen = tmp_path / "moving.yaml"
    scen.write_text(
        "name: moving\ngain: 0.5\ninitial_distance: 0.62\ninitial_tilt_deg: [0, 0]\nduration: 10\nsurface:\n"
        "  motion:\n    keyframes: {times: [0, 10], xyz: [[0, 0, 0], [0, 0, -0.02]], rpy_deg: [[0, 0, 0], [0, 0, 0]]}\n"
    )
    out = tmp_path / "run"
    assert main(["simulate", "--scenario", str(scen), "--feedforward", "kalman", "--no-plots", "--out", str(out)]) == 0
    assert "feedforward: kalman" in (out / "run.yaml").read_text()
    again = tmp_path / "again"
    assert main(["simulate", "--config", str(out / "run.yaml"), "--no-plots", "--out", str(again)]) == 0
    a, b = (json.loads((d / "summary.json").read_text()) for d in (out, again))
    assert a["final_error_norm"] == b["final_error_norm"]
    scen.write_text("surface:\n  motion:\n    keyframes: {times: [0, 0], xyz: [[0, 0, 0], [0, 0, 0]], rpy_deg: []}\n")
    capsys.readouterr()
    for args, message in (
        (["--scenario", str(scen)], "surface.motion.keyframes.times: must be >= 0 s and strictly increasing"),
        (["--law", "current", "--feedforward", "kalman"], "feedforward: kalman is added to the constant law"),
    ):
        assert main(["simulate", *args, "--out", str(tmp_path / "bad")]) == 2
        err = capsys.readouterr().err
        assert message in err and "Traceback" not in err
        assert not (tmp_path / "bad").exists()


def test_body_twist_of_keyframes_is_the_derivative_of_the_pose():
    """velocity_S(t) (PiecewisePose.GetVelocity expressed in S) against central differences of X_WS(t)."""

    kf = MotionKeyframes(
        [0.0, 2.0, 5.0], [[0, 0, 0], [0.01, 0, -0.02], [0.01, 0.03, -0.02]], [[0, 0, 0], [3, -2, 1], [5, 0, 4]]
    )
    s = make_surface(SurfaceConfig(xyz=[0.1, 0.0, 0.0], rpy_deg=[10.0, 0.0, 0.0], motion=SurfaceMotion(keyframes=kf)))
    for t in (0.7, 3.1):
        h = 1e-6
        a, b, X = s.pose(t - h), s.pose(t + h), s.pose(t)
        W = X.R.T @ (b.R - a.R) / (2 * h)  # [w_S]x
        v_S = X.R.T @ (b.p - a.p) / (2 * h)
        w_S = np.array([W[2, 1], W[0, 2], W[1, 0]])
        np.testing.assert_allclose(s.motion.velocity_S(t), np.concatenate([w_S, v_S]), atol=1e-8)
    np.testing.assert_array_equal(s.motion.velocity_S(6.0), np.zeros(6))  # held after the last keyframe


def test_kalman_gain_is_the_steady_state_of_the_riccati_recursion():
    """feedforward.kalman_gains (Drake's DiscreteTimeSteadyStateKalmanFilter) against the covariance recursion of
    the constant-velocity model iterated to convergence (filtered gain m = P- C^T / (C P- C^T + V))."""
    from ptp_drake.feedforward import KALMAN_MEASUREMENT_STD, KALMAN_RATE_STD, kalman_gains

    A, C = np.array([[1.0, T], [0.0, 1.0]]), np.array([[1.0, 0.0]])
    W, V = np.diag([0.0, KALMAN_RATE_STD**2 * T]), KALMAN_MEASUREMENT_STD**2
    P = np.eye(2)
    for _ in range(20000):
        m = P @ C.T / (C @ P @ C.T + V)
        P = A @ (P - m @ C @ P) @ A.T + W
    np.testing.assert_allclose(kalman_gains(T), (P @ C.T / (C @ P @ C.T + V)).ravel(), rtol=1e-9)
