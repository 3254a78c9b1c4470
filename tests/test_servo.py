"""Closed-loop behaviour against the paper's closed forms and claims."""

import numpy as np
import pytest

from ptp_drake.analytic import decoupled_error_closed_form
from ptp_drake.config import load_scenario
from ptp_drake.diagrams import make_sensor_model
from ptp_drake.features import PointsCombinationFeatures, make_feature_set
from ptp_drake.servo import MakeFreeCameraServoDiagram
from ptp_drake.simulate import run_servo, simulate


def test_decoupled_initial_error_matches_section_8_7_1(ideal):
    """e(0) = (8.5953, 0.5359, 1.1547) at the Section 5.1 initial pose."""
    r = simulate(ideal, "decoupled", "constant")
    np.testing.assert_allclose(r.e[0], [8.5953, 0.5359, 1.1547], atol=5e-5)


def test_decoupled_constant_matches_closed_form_eqs_136_141(ideal):
    ideal.period = 0.0
    r = simulate(ideal, "decoupled", "constant", log_period=0.1)
    assert r.reason == "converged" and r.t[-1] == pytest.approx(30.0)
    ref = decoupled_error_closed_form(r.t, r.e[0], ideal.gain, ideal.cross.baseline, ideal.depth)
    rel = np.abs(r.e - ref) / np.maximum(np.abs(ref), 1e-3 * np.abs(ref[0]))
    assert rel.max() < 1e-4


@pytest.mark.slow
@pytest.mark.parametrize("features", ["plane", "points-combination", "area-angles", "decoupled", "corrected"])
def test_current_law_gives_pure_exponential_decay(features, ideal):
    """Eqs. 54, 109, 129: with L^ = L_s, de/dt = -lambda e."""
    ideal.period = 0.0
    r = simulate(ideal, features, "current", log_period=0.5)
    expected = r.e[0] * np.exp(-ideal.gain * r.t)[:, None]
    np.testing.assert_allclose(r.e, expected, atol=1e-6 * np.abs(r.e[0]).max())


def test_sampled_current_law_is_the_discrete_exponential(ideal):
    """With a 40 ms zero-order hold the decay per period is exp-free: e_k+1 ~ (1 - lambda dt) e_k to O(dt^2)."""
    r = simulate(ideal, "decoupled", "current")
    ratio = np.linalg.norm(r.e[1:], axis=1) / np.linalg.norm(r.e[:-1], axis=1)
    np.testing.assert_allclose(ratio, np.exp(-ideal.gain * ideal.period), rtol=2e-4)


@pytest.mark.parametrize("features", ["plane", "area-angles", "corrected"])
@pytest.mark.parametrize("law", ["constant", "current"])
def test_robust_features_converge_under_misalignment(features, law, misaligned):
    """Sections 5.1.2, 7.4.2, 8.7.2 (with 0.5 px noise)."""
    r = simulate(misaligned, features, law)
    assert r.reason == "converged", r.message
    assert np.linalg.norm(r.e[-1]) < 0.1 * np.linalg.norm(r.e[0])


def test_points_under_misalignment_converge_unlike_section_6_4_2(misaligned):
    """The paper reports divergence; the simulation converges (docs/paper_differences.md: the misalignment is inside
    the local stability region, sigma = 0.35, 0.98, 2.60)."""
    r = simulate(misaligned, "points", "constant")
    assert r.reason == "converged"


def _R_CL(order: str, deg: dict):
    """R_CL composed as the product of elementary rotations in ``order`` (e.g. "zyx": Rz Ry Rx)."""
    from pydrake.math import RotationMatrix

    make = {"x": RotationMatrix.MakeXRotation, "y": RotationMatrix.MakeYRotation, "z": RotationMatrix.MakeZRotation}
    R = RotationMatrix()
    for ax in order:
        R = R @ make[ax](np.radians(deg[ax]))
    return R


@pytest.mark.parametrize("order", ["xyz", "xzy", "yxz", "yzx", "zxy", "zyx"])
def test_points_diverges_iff_the_x_rotation_is_flipped(order):
    """Section 6.4.2's "rapidly diverged" appears, in every rotation order, exactly when the cross is rotated
    +15 deg about X instead of -15 deg, although the goal stays locally stable (sigma from eq. 61)."""
    from pydrake.math import RollPitchYaw

    from ptp_drake.stability import StabilityConfig, direct_sigma

    outcomes = {}
    for x_deg in (-15.0, 15.0):
        rpy = np.degrees(RollPitchYaw(_R_CL(order, {"x": x_deg, "y": 9.0, "z": 12.0})).vector()).tolist()
        sc = load_scenario("misaligned")
        sc.cross.rpy_deg = rpy
        sigma = direct_sigma(StabilityConfig(features="points", translation=sc.cross.translation, rotation_deg=rpy))
        assert sigma.stable and min(sigma.sigma.real) > 0.3
        r = simulate(sc.validate(), "points", "constant")
        outcomes[x_deg] = (r.reason, np.max(np.linalg.norm(r.e, axis=1)) / np.linalg.norm(r.e[0]))
    assert outcomes[-15.0][0] == "converged"
    assert outcomes[15.0][0] == "laser_missed_plane" and outcomes[15.0][1] > 1.5


@pytest.mark.parametrize("features", ["plane", "area-angles", "corrected"])
def test_robust_features_converge_with_the_flipped_x_rotation(features):
    """The robust sets of Sections 5.1.2, 7.4.2, 8.7.2 also converge in the reading where points diverges."""
    r = simulate(load_scenario("misaligned-flipped-x"), features, "constant")
    assert r.reason == "converged" and np.linalg.norm(r.e[-1]) < 0.1 * np.linalg.norm(r.e[0])


def test_points_combination_eq83_equals_points_up_to_D_eq86(misaligned):
    """With Q = D W L*^+ (eq. 83), e_f(t) = D e_s(t) exactly (eq. 86), e_s = W L*^+ (s - s*)."""
    misaligned.pixel_noise_std = 0.0
    pts = simulate(misaligned, "points", "constant")
    ctx = make_sensor_model(misaligned, "points").ctx
    Ls = make_feature_set("points").interaction_desired(ctx)
    L, Zs = misaligned.cross.baseline, misaligned.depth
    Dm = np.diag([2 * L / Zs**2, 2 * L**2 / Zs**2, -2 * L**2 / Zs**2])
    W = np.eye(6)[2:5]
    comb = PointsCombinationFeatures(Dm @ W @ np.linalg.pinv(Ls))
    sd = MakeFreeCameraServoDiagram(misaligned, comb, "constant", log_period=misaligned.period)
    pc = run_servo(sd, misaligned, "points-combination", "constant")
    e_s = pts.e @ (W @ np.linalg.pinv(Ls)).T
    np.testing.assert_allclose(pc.e, e_s @ Dm.T, atol=1e-12, rtol=1e-9)
    np.testing.assert_allclose(pc.v, pts.v, atol=1e-12)


def test_points_combination_eq74_differs_from_points_away_from_goal(ideal):
    """f of eq. 74 shares L* (same local behaviour) but its trajectory is not that of points."""
    pts = simulate(ideal, "points", "constant")
    pc = simulate(ideal, "points-combination", "constant")
    assert pc.reason == pts.reason == "converged"
    # Measured: max |dv| = 6.7e-5 m/s against |Vz(0)| = 0.037 m/s, far above round-off.
    assert np.abs(pc.v - pts.v).max() > 1e-3 * np.abs(pts.v).max()


def test_noise_is_seeded_and_reproducible(misaligned):
    a = simulate(misaligned, "corrected", "constant")
    b = simulate(misaligned, "corrected", "constant")
    misaligned.seed = 7
    c = simulate(misaligned, "corrected", "constant")
    np.testing.assert_array_equal(a.e, b.e)
    assert np.abs(a.e - c.e).max() > 1e-6
    # 0.5 px of noise on x ~ 5e-4 in normalized units: e2 jitters around 0 at that order.
    assert 1e-5 < np.std(np.diff(a.e[-100:, 1])) < 1e-1


def test_current_law_with_a_singular_interaction_matrix_ends_the_run():
    """L^T L + N N^T exactly singular (here L = 0, N N^T = 0): an end reason, not a numpy LinAlgError."""
    from ptp_drake.control import ServoLaw
    from ptp_drake.errors import ServoTermination

    sensor = make_sensor_model(load_scenario("ideal"), "area-angles")
    law = ServoLaw(sensor.features, sensor.ctx, "current", 0.12)
    law.interaction_estimate = lambda x, s, e: (np.zeros((3, 6)), np.zeros((6, 6)))
    with pytest.raises(ServoTermination) as info:
        law.twist(sensor.ctx.x_star, sensor.s_star, np.ones(3))
    assert info.value.reason == "singular_features"
