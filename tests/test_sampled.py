"""The exact sampled-data loop (docs/sampled.md): SE(3) exponential, DiscreteFreeCameraPlant,
agreement with the mixed diagram, and the stability of the sampled loop from Drake's discrete Linearize."""

import json

import numpy as np
import pytest
from pydrake.autodiffutils import AutoDiffXd, ExtractGradient, InitializeAutoDiff
from pydrake.common.eigen_geometry import AngleAxis
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from ptp_drake.config import load_scenario
from ptp_drake.diagrams import DISCRETE_CAMERA_DEFAULT
from ptp_drake.errors import ConfigError
from ptp_drake.features import FEATURE_SETS
from ptp_drake.se3 import SERIES_THETA, rodrigues_coefficients, se3_exp_body, so3_exp, so3_left_jacobian
from ptp_drake.servo import MakeFreeCameraServoDiagram
from ptp_drake.simulate import simulate
from ptp_drake.stability import StabilityConfig, direct_sigma, linearized_sigma, max_stable_gain
from ptp_drake.systems import DiscreteFreeCameraPlant, DiscreteFreeCameraPlant_, pose_to_vector


def _c(pairs):
    return np.array([a + 1j * b for a, b in pairs])


def _match(got, expected, tol):
    """Multiset equality of complex numbers (greedy nearest matching), absolute tolerance."""
    got = list(np.asarray(got, complex))
    assert len(got) == len(expected)
    for e in np.asarray(expected, complex):
        i = int(np.argmin([abs(g - e) for g in got]))
        assert abs(got[i] - e) < tol, (got, expected)
        got.pop(i)


# ---------------------------------------------------------------- SO(3) / SE(3) exponential
W_CASES = [
    np.array([0.3, -0.7, 1.1]),
    np.array([2.5, 0.4, -1.9]),
    np.array([1e-5, -3e-5, 2e-5]),
    np.array([0.0, 0.0, 0.0]),
    np.array([0.9 * SERIES_THETA, 0.0, 0.0]),
    np.array([0.0, 1.1 * SERIES_THETA, 0.0]),
    np.array([3e-3, -4e-3, 5e-3]),
]


@pytest.mark.parametrize("w", W_CASES)
def test_so3_exp_matches_drake_angle_axis(w):
    th = np.linalg.norm(w)
    ref = RotationMatrix(AngleAxis(th, w / th)).matrix() if th > 0 else np.eye(3)
    np.testing.assert_allclose(so3_exp(w), ref, atol=1e-15, rtol=0)


def _series_reference(th, n=12):
    """a, b, c by their alternating Taylor series summed to n terms (no cancellation for th <= 0.1)."""
    from math import factorial

    t = th * th
    return [sum((-t) ** k / factorial(2 * k + j) for k in range(n)) for j in (1, 2, 3)]


@pytest.mark.parametrize(
    "th", [0.0, 1e-6, 0.5 * SERIES_THETA, 0.999 * SERIES_THETA, 1.001 * SERIES_THETA, 2 * SERIES_THETA, 0.1]
)
def test_rodrigues_coefficients_on_both_sides_of_the_series_threshold(th):
    got = rodrigues_coefficients(th * th)
    tol = 1e-15 if th < SERIES_THETA else 1e-10  # closed form: cancellation in 1 - cos, th - sin
    np.testing.assert_allclose(got, _series_reference(th), rtol=tol, atol=0)


def _rk4_constant_twist(R, p, V, W, T, n=4000):
    """Reference: classical RK4 on R' = R [W]x, p' = R V (eq. 1 with the body twist held)."""

    def f(R):
        return R @ np.array([[0, -W[2], W[1]], [W[2], 0, -W[0]], [-W[1], W[0], 0]]), R @ V

    h = T / n
    for _ in range(n):
        k1 = f(R)
        k2 = f(R + 0.5 * h * k1[0])
        k3 = f(R + 0.5 * h * k2[0])
        k4 = f(R + h * k3[0])
        p = p + h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
        R = R + h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
    return R, p


@pytest.mark.parametrize("W", [np.array([0.4, -1.3, 2.2]), np.array([1e-6, 2e-6, -1e-6]), np.zeros(3)])
def test_se3_exp_body_matches_integration_and_drake_composition(W):
    rng = np.random.default_rng(3)
    R0 = RotationMatrix(AngleAxis(1.2, np.array([1.0, 2.0, -0.5]) / np.linalg.norm([1.0, 2.0, -0.5]))).matrix()
    p0, V, T = rng.normal(size=3), np.array([0.3, -0.2, 0.5]), 0.7
    R, p = se3_exp_body(R0, p0, V, W, T)
    R_ref, p_ref = _rk4_constant_twist(R0, p0, V, W, T)
    np.testing.assert_allclose(R, R_ref, atol=1e-13)
    np.testing.assert_allclose(p, p_ref, atol=1e-13)
    # Rotation part: X_WC exp(T W^) = X_WC * RigidTransform(AngleAxis(T |W|)).
    th = np.linalg.norm(T * W)
    R_step = RotationMatrix(AngleAxis(th, W / np.linalg.norm(W))) if th > 0 else RotationMatrix()
    X = RigidTransform(RotationMatrix(R0), p0) @ RigidTransform(R_step, np.zeros(3))
    np.testing.assert_allclose(R, X.rotation().matrix(), atol=1e-15)


def test_se3_exp_matches_drake_simulator_of_the_continuous_camera():
    """Independent integrator: FreeCameraPlant (RPY state) under a constant twist, RK3 at 1e-13."""
    from pydrake.math import RollPitchYaw

    from ptp_drake.systems import FreeCameraPlant

    q0 = np.array([0.1, -0.2, 0.8, 2.9, 0.2, -0.4])
    v = np.array([0.05, -0.03, 0.08, 0.3, -0.5, 0.4])
    b = DiagramBuilder()
    cam = b.AddSystem(FreeCameraPlant(q0))
    src = b.AddSystem(ConstantVectorSource(v))
    b.Connect(src.get_output_port(0), cam.GetInputPort("V_C"))
    sim = Simulator(b.Build())
    sim.get_mutable_integrator().set_target_accuracy(1e-13)
    sim.AdvanceTo(0.5)
    X_ref = cam.GetOutputPort("X_WC").Eval(cam.GetMyContextFromRoot(sim.get_context()))
    R0 = RotationMatrix(RollPitchYaw(q0[3:])).matrix()
    R, p = se3_exp_body(R0, q0[:3], v[:3], v[3:], 0.5)
    np.testing.assert_allclose(pose_to_vector(R, p), X_ref, atol=1e-10)


def test_autodiff_derivatives_at_zero_rotation_are_exact():
    """d exp([w]x)/dw_i = [e_i]x and d J_l/dw_i = [e_i]x / 2 at w = 0 (no sqrt(0) in the series branch)."""
    w = InitializeAutoDiff(np.zeros(3)).ravel()
    E = ExtractGradient(so3_exp(w).reshape(9, 1)).reshape(3, 3, 3)
    J = ExtractGradient(so3_left_jacobian(w).reshape(9, 1)).reshape(3, 3, 3)
    for i in range(3):
        K = np.array([np.cross(np.eye(3)[i], col) for col in np.eye(3)]).T
        np.testing.assert_array_equal(E[:, :, i], K)
        np.testing.assert_allclose(J[:, :, i], 0.5 * K, atol=0)


# ---------------------------------------------------------------- DiscreteFreeCameraPlant
def test_discrete_plant_step_and_autodiff_conversion():
    R0 = RotationMatrix.MakeXRotation(np.pi).matrix()
    X0 = pose_to_vector(R0, np.array([0.0, 0.0, -0.6]))
    v = np.array([0.01, -0.02, 0.03, 0.2, -0.1, 0.3])
    plant = DiscreteFreeCameraPlant(X0, 0.04)
    ctx = plant.CreateDefaultContext()
    plant.GetInputPort("V_C").FixValue(ctx, v)
    nxt = plant.EvalUniquePeriodicDiscreteUpdate(ctx).get_vector().CopyToVector()
    R, p = se3_exp_body(R0, X0[9:], v[:3], v[3:], 0.04)
    np.testing.assert_allclose(nxt, pose_to_vector(R, p), atol=1e-16)
    np.testing.assert_allclose(plant.GetOutputPort("q").Eval(ctx), [0, 0, -0.6, np.pi, 0, 0], atol=1e-15)
    ad = plant.ToAutoDiffXd()
    assert isinstance(ad, DiscreteFreeCameraPlant_[AutoDiffXd]) and ad.period == 0.04
    with pytest.raises(ConfigError, match="period"):
        DiscreteFreeCameraPlant(X0, 0.0)
    sc = load_scenario("ideal")
    sc.period, sc.pixel_noise_std = 0.0, 0.0
    with pytest.raises(ConfigError, match="discrete_camera"):
        MakeFreeCameraServoDiagram(sc.validate(), "corrected", discrete_camera=True)


# ---------------------------------------------------------------- the two sampled diagrams agree
@pytest.mark.parametrize("scenario", ["ideal", "misaligned"])
@pytest.mark.parametrize("features,law", [("corrected", "constant"), ("points", "current")])
def test_discrete_camera_matches_the_mixed_diagram(scenario, features, law):
    """Same seed and noise; the mixed diagram integrated at 1e-12. Measured (Drake 1.58): e, X_WC, pixels within
    4e-11 relative; v within 1.6e-9 (points/current/misaligned: the current law's L(s)^+ amplifies e's difference
    about 80x; the same at accuracy 1e-12, 1e-13 and 1e-14, so it is rounding, not integration error)."""
    sc = load_scenario(scenario)
    mixed = simulate(sc, features, law, discrete_camera=False, accuracy=1e-12)
    disc = simulate(sc, features, law, discrete_camera=True)
    assert len(mixed.t) == len(disc.t) == round(sc.duration / sc.period)
    np.testing.assert_array_equal(mixed.t, disc.t)
    for a, b, rtol in ((mixed.e, disc.e, 2e-10), (mixed.v, disc.v, 5e-9), (mixed.X_WC, disc.X_WC, 2e-10),
                       (mixed.pixels, disc.pixels, 2e-10)):  # fmt: skip
        assert np.abs(a - b).max() <= rtol * np.abs(a).max()
    assert mixed.reason == disc.reason == "converged"


def test_camera_model_selection():
    sc = load_scenario("misaligned")
    sc.duration = 2.0
    default = simulate(sc, "corrected", "constant")
    same = simulate(sc, "corrected", "constant", discrete_camera=DISCRETE_CAMERA_DEFAULT)
    other = simulate(sc, "corrected", "constant", discrete_camera=not DISCRETE_CAMERA_DEFAULT)
    np.testing.assert_array_equal(default.e, same.e)
    assert 0 < np.abs(default.e - other.e).max() < 3e-8 * np.abs(default.e).max()
    assert MakeFreeCameraServoDiagram(sc, "corrected").discrete_camera is DISCRETE_CAMERA_DEFAULT
    assert MakeFreeCameraServoDiagram(sc, "corrected", discrete_camera=True).discrete_camera is True
    with pytest.raises(ConfigError, match="discrete_camera"):
        simulate(sc, "corrected", "constant", plant="arm", discrete_camera=True)
    sc.period, sc.pixel_noise_std = 0.0, 0.0
    assert MakeFreeCameraServoDiagram(sc.validate(), "corrected").discrete_camera is False
    with pytest.raises(ConfigError, match="discrete_camera"):
        simulate(sc, "corrected", "constant", discrete_camera=True)


# ---------------------------------------------------------------- sampled-loop stability
T = 0.04
SAMPLED_CONFIGS = [
    dict(),
    dict(translation=(0.03, -0.02, 0.01)),
    dict(rotation_deg=(6, -9, 12)),
    dict(translation=(0.02, 0.04, -0.03), rotation_deg=(-8, 5, -15), intrinsics_error=(1.15, 0.9, 0.02, -0.01)),
]


@pytest.mark.parametrize("features", list(FEATURE_SETS))
def test_discrete_linearize_gives_z_equal_one_minus_lambda_T_sigma(features):
    for kw in SAMPLED_CONFIGS:
        for law, gain in (("constant", 0.12), ("current", 2.0)):
            cfg = StabilityConfig(features, law, gain=gain, period=T, **kw)
            out = linearized_sigma(cfg)
            sigma_d = direct_sigma(StabilityConfig(features, law, gain=gain, **kw)).sigma
            assert out.route == "linearize-discrete" and out.period == T
            _match(out.z, 1.0 - gain * T * sigma_d, 1e-9)
            _match(out.sigma, sigma_d, 1e-9 / (gain * T))
            A = out.A_eigenvalues
            assert len(A) == 12 and np.sum(np.abs(A - 1.0) < 1e-6) == 9  # 3 structural + 6 off SO(3)
            assert out.stable == bool(np.all(np.abs(1.0 - gain * T * sigma_d) < 1.0))
            assert out.max_stable_gain == pytest.approx(max_stable_gain(sigma_d, T), rel=1e-9)


@pytest.mark.parametrize(
    "features,kw",
    [
        ("corrected", dict(rotation_deg=(10, -5, 20))),
        ("points", dict(translation=(0.05, 0.02, 0.0))),
        ("decoupled", dict()),
        ("area-angles", dict(intrinsics_error=(1.2, 0.8, 0.0, 0.0))),
    ],
)
def test_max_stable_gain_is_the_sampled_stability_limit(features, kw):
    g = linearized_sigma(StabilityConfig(features, period=T, **kw)).max_stable_gain
    assert 5.0 < g < 100.0
    below = linearized_sigma(StabilityConfig(features, gain=0.99 * g, period=T, **kw))
    above = linearized_sigma(StabilityConfig(features, gain=1.01 * g, period=T, **kw))
    assert below.stable and max(abs(below.z)) < 1
    assert not above.stable and max(abs(above.z)) > 1


def test_max_stable_gain_closed_form():
    assert max_stable_gain([1.0, 2.0], 0.04) == pytest.approx(25.0)
    assert max_stable_gain([1 + 1j], 0.04) == pytest.approx(2 / (0.04 * 2))
    assert max_stable_gain([1.0, -0.1], 0.04) == 0.0 and max_stable_gain([0.0], 0.04) == 0.0


def test_unstable_configuration_has_zero_max_stable_gain():
    """Decoupled with Rot(Y, 17 deg): Re sigma < 0 (test_stability), so unstable at any sampled gain."""
    out = linearized_sigma(StabilityConfig("decoupled", rotation_deg=(0, 17, 0), period=T))
    assert not out.stable and out.max_stable_gain == 0.0


def test_period_zero_path_is_unchanged():
    cfg = StabilityConfig("points", translation=(0.05, 0.05, 0.0))
    out = linearized_sigma(cfg)
    assert set(out.to_json()) == {"sigma", "stable", "A_eigenvalues", "route"} and out.route == "linearize"
    assert len(out.A_eigenvalues) == 6 and out.z is None
    assert set(direct_sigma(cfg).to_json()) == {"sigma", "stable", "A_eigenvalues", "route"}


@pytest.mark.parametrize("bad", [-0.01, float("nan"), float("inf"), "x"])
def test_bad_period_is_a_config_error(bad):
    with pytest.raises(ConfigError, match="period"):
        linearized_sigma(StabilityConfig("corrected", period=bad))


def test_direct_route_with_period_matches_linearize():
    kw = dict(translation=(0.02, -0.03, 0.0), rotation_deg=(4, 7, -9))
    a = linearized_sigma(StabilityConfig("area-angles", period=T, **kw))
    b = direct_sigma(StabilityConfig("area-angles", period=T, **kw))
    _match(a.z, b.z, 1e-9)
    assert a.max_stable_gain == pytest.approx(b.max_stable_gain, rel=1e-9)


def _cli(argv, capsys):
    from ptp_drake.cli import main

    return main(argv), capsys.readouterr()  # errors go through main: one "ptp-drake <command>: error:" line


def test_cli_period(capsys):
    rc, out = _cli(["stability", "--features", "corrected", "--period", "0.04", "--json"], capsys)
    d = json.loads(out.out)
    assert rc == 0 and d["route"] == "linearize-discrete" and len(d["z"]) == 3 and len(d["A_eigenvalues"]) == 12
    _match(_c(d["z"]), [1 - 0.12 * T] * 3, 1e-9)
    assert d["max_stable_gain"] == pytest.approx(2 / T, rel=1e-9)  # sigma = 1, 1, 1 (ideal corrected)
    rc, out = _cli(["stability", "--features", "corrected", "--period", "0.04", "--gain", "51"], capsys)
    assert rc == 0 and "NOT locally stable" in out.out and "max stable gain 50" in out.out
    for bad in ("-0.04", "nan", "inf"):
        rc, out = _cli(["stability", "--features", "corrected", "--period", bad], capsys)
        assert rc == 2 and "period" in out.err and out.out == ""
    rc, out = _cli(["stability", "--features", "corrected", "--period", "0.04", "--plant", "arm"], capsys)
    assert rc == 2 and "period" in out.err


def test_too_small_gain_period_is_refused():
    """z = 1 - lambda T sigma rounds to 1 when lambda T ~ eps: refused instead of a meaningless sigma."""
    with pytest.raises(ConfigError, match="period"):
        linearized_sigma(StabilityConfig(features="corrected", period=1e-300))
