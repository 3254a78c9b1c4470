"""The surface extension point: the plane against the geometry and an independent solve, its derivatives, its
pose and motion, the configuration, the registry, the systems, and the servo on a moving plane."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from pydrake.autodiffutils import ExtractGradient, InitializeAutoDiff
from pydrake.common.yaml import yaml_dump_typed, yaml_load_typed
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix
from pydrake.symbolic import Evaluate, Variable
from scipy.spatial.transform import Rotation

from ptp_drake.config import Scenario, load_scenario
from ptp_drake.config.surface import IMPLEMENTED_KINDS, SurfaceConfig, SurfaceMotion
from ptp_drake.errors import ConfigError, ServoTermination
from ptp_drake.geometry import intersect_plane, plane_in_camera
from ptp_drake.simulate import simulate
from ptp_drake.surfaces import SURFACES, Plane, Pose, Surface, make_surface, register_surface
from ptp_drake.systems import LaserCrossSystem, SurfaceSystem

#: e(t) of two runs on the commit before the surface interface (a0ed099): ideal/corrected/constant and
#: misaligned/points/current, as saved by simulate(load_scenario(name), features, law).
BASELINE = Path(__file__).parent / "data" / "surface_baseline_a0ed099.npz"


def random_scene(rng, n_rays=4):
    """(X_WS, X_WC, p_CO, u_C): a random plane pose, a camera 0.3-1.5 m above it tilted < 25 deg, rays near +z_C."""
    X_WS = Pose(Rotation.random(random_state=rng).as_matrix(), rng.uniform(-1, 1, 3))
    tilt = Rotation.from_rotvec(rng.uniform(-1, 1, 3) * np.radians(25) / np.sqrt(3)).as_matrix()
    R_SC = np.diag([1.0, -1.0, -1.0]) @ tilt  # looking down -z_S
    p_SC = np.array([*rng.uniform(-0.3, 0.3, 2), rng.uniform(0.3, 1.5)])
    X_WC = Pose(X_WS.R @ R_SC, X_WS.p + X_WS.R @ p_SC)
    p_CO = np.column_stack([rng.uniform(-0.15, 0.15, (n_rays, 2)), rng.uniform(-0.02, 0.02, n_rays)])
    u = np.column_stack([rng.uniform(-0.2, 0.2, (n_rays, 2)), np.ones(n_rays)])
    return X_WS, X_WC, p_CO, u / np.linalg.norm(u, axis=1, keepdims=True)


def numpy_hits(X_WS, X_WC, p_CO, u_C):
    """Independent: solve o_W + mu u_W = p_WS + a x_S + b y_S for (mu, a, b) per ray (np.linalg.solve), back to C."""
    out = []
    for o, u in zip(p_CO, u_C):
        o_W, u_W = X_WC.R @ o + X_WC.p, X_WC.R @ u
        mu, _, _ = np.linalg.solve(np.column_stack([u_W, -X_WS.R[:, 0], -X_WS.R[:, 1]]), X_WS.p - o_W)
        out.append(X_WC.R.T @ (o_W + mu * u_W - X_WC.p))
    return np.array(out)


@pytest.mark.parametrize("seed", range(20))
def test_plane_intersect_matches_geometry_and_an_independent_solve(seed):
    rng = np.random.default_rng(seed)
    X_WS, X_WC, p_CO, u_C = random_scene(rng)
    plane = make_surface()
    p = plane.intersect(X_WS, X_WC, p_CO, u_C)
    # The world plane of S computed independently: normal -z_S, through p_WS.
    n_W = -X_WS.R[:, 2]
    n_C, D = plane_in_camera(X_WC.R, X_WC.p, n_W, -n_W @ X_WS.p)
    np.testing.assert_allclose(p, intersect_plane(n_C, D, p_CO, u_C), rtol=0, atol=1e-14)
    # The linear solve's rounding: cond <= ~10 at these tilts, times 1e-16 on metre-scale quantities.
    np.testing.assert_allclose(p, numpy_hits(X_WS, X_WC, p_CO, u_C), rtol=0, atol=1e-12)
    # Other ray counts (not the cross's four) take the batched formula.
    np.testing.assert_allclose(plane.intersect(X_WS, X_WC, p_CO[:3], u_C[:3]), p[:3], rtol=0, atol=1e-15)


def test_batch_axis_equals_the_loop():
    rng = np.random.default_rng(7)
    scenes = [random_scene(rng) for _ in range(16)]
    X_WS = Pose(np.array([s[0].R for s in scenes]), np.array([s[0].p for s in scenes]))
    X_WC = Pose(np.array([s[1].R for s in scenes]), np.array([s[1].p for s in scenes]))
    p_CO, u_C = np.array([s[2] for s in scenes]), np.array([s[3] for s in scenes])
    plane = make_surface()
    batch = plane.intersect(X_WS, X_WC, p_CO, u_C)
    loop = np.array([plane.intersect(*s) for s in scenes])
    # The batched route sums the same three products in another order (einsum): rounding only.
    np.testing.assert_allclose(batch, loop, rtol=0, atol=1e-14)
    n_b, d_b = plane.plane(X_WS, X_WC)
    for i, s in enumerate(scenes):
        n_i, d_i = plane.plane(s[0], s[1])
        np.testing.assert_allclose(n_b[i], n_i, rtol=0, atol=1e-15)
        np.testing.assert_allclose(d_b[i], d_i, rtol=0, atol=1e-15)
    # One surface pose for every camera broadcasts too: each camera moved with its plane onto the first one's.
    X0 = scenes[0][0]
    R_SC = np.swapaxes(X_WS.R, 1, 2) @ X_WC.R
    p_SC = np.einsum("nji,nj->ni", X_WS.R, X_WC.p - X_WS.p)
    moved = Pose(X0.R @ R_SC, X0.p + p_SC @ X0.R.T)
    np.testing.assert_allclose(plane.intersect(X0, moved, p_CO, u_C), loop, rtol=0, atol=1e-13)


def test_a_missed_ray_ends_the_run_as_today():
    rng = np.random.default_rng(3)
    X_WS, X_WC, p_CO, u_C = random_scene(rng)
    away = u_C.copy()
    away[2] = -away[2]  # laser 3 points away from the plane
    plane = make_surface()
    with pytest.raises(ServoTermination) as one:
        plane.intersect(X_WS, X_WC, p_CO, away)
    with pytest.raises(ServoTermination) as geometry:
        n_C, D = plane.plane(X_WS, X_WC)
        intersect_plane(n_C, D, p_CO, away)
    assert one.value.reason == "laser_missed_plane" and str(one.value) == str(geometry.value)
    with pytest.raises(ServoTermination, match="laser_missed_plane: batch row 1"):
        plane.intersect(X_WS, X_WC, np.array([p_CO, p_CO]), np.array([u_C, away]))


def test_autodiff_derivatives_match_finite_differences():
    """d p_CS / d (X_WC, X_WS) (the 24 numbers of both pose ports) by AutoDiffXd vs central differences."""
    rng = np.random.default_rng(11)
    X_WS, X_WC, p_CO, u_C = random_scene(rng)
    plane = make_surface()
    x0 = np.concatenate([X_WC.to_vector(), X_WS.to_vector()])

    def f(x):
        return plane.intersect(Pose.from_vector(x[12:]), Pose.from_vector(x[:12]), p_CO, u_C).reshape(12)

    ad = f(InitializeAutoDiff(x0).ravel())
    J = ExtractGradient(ad.reshape(-1, 1))
    # The float route's matrix products (BLAS) round differently from AutoDiffXd's scalar loop: ulps only.
    np.testing.assert_allclose(np.array([a.value() for a in ad]), f(x0), rtol=0, atol=1e-15)
    h = 1e-6
    fd = np.column_stack([(f(x0 + h * e) - f(x0 - h * e)) / (2 * h) for e in np.eye(24)])
    # Central differences: truncation h^2 |f'''| ~ 1e-12 and rounding 1e-16 / h ~ 1e-10 (f is O(1) m).
    np.testing.assert_allclose(J, fd, rtol=0, atol=1e-8)
    assert np.abs(J[:, 12:21]).max() > 0.01  # the surface's orientation moves the spots


# numpy's float @ object matmul raises the FP "invalid" flag with Expression entries; the products are exact.
@pytest.mark.filterwarnings("ignore:invalid value encountered in matmul:RuntimeWarning")
def test_plane_is_generic_over_symbolic_expressions():
    rng = np.random.default_rng(5)
    X_WS, X_WC, _, _ = random_scene(rng)
    z = Variable("z")
    p = X_WS.p.astype(object)
    p[2] = p[2] + z
    n, d = make_surface().plane(Pose(X_WS.R, p), X_WC)
    n_f, d_f = make_surface().plane(Pose(X_WS.R, X_WS.p + [0, 0, 0.25]), X_WC)
    np.testing.assert_allclose(Evaluate(np.append(n, d), {z: 0.25}).ravel(), np.append(n_f, d_f), atol=1e-15)


def test_normal_is_unit_and_orthogonal_to_the_plane_and_points_away_from_the_camera():
    rng = np.random.default_rng(9)
    X_WS, X_WC, p_CO, u_C = random_scene(rng)
    plane = make_surface()
    p = plane.intersect(X_WS, X_WC, p_CO, u_C)
    n = plane.normal(X_WS, X_WC, p)
    assert n.shape == (4, 3)
    np.testing.assert_allclose(n, np.tile(-(X_WC.R.T @ X_WS.R)[:, 2], (4, 1)), rtol=0, atol=1e-15)
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-15)
    np.testing.assert_allclose((p[1:] - p[0]) @ n[0], 0.0, atol=1e-14)  # tangent to the plane through the spots
    assert np.all(np.einsum("ij,ij->i", n, p - p_CO) > 0)  # from the laser origins towards the plane: along n
    assert plane.normal(X_WS, X_WC, p[0]).shape == (3,)


def test_pose_with_a_constant_twist_is_the_closed_form():
    """X_WS(t) = X_WS(0) exp(t twist): a translation along the normal and a spin about z_S, in closed form."""
    X_WR = RigidTransform(RollPitchYaw(0.1, -0.2, 0.3), [0.4, 0.1, -0.5])
    cfg = SurfaceConfig(xyz=[0.1, 0.2, 0.3], rpy_deg=[5.0, -4.0, 30.0])
    X_WS0 = X_WR @ cfg.X_RS()
    v, w = 0.003, 0.2
    cfg.motion = SurfaceMotion(twist=[0.0, 0.0, w, 0.0, 0.0, -v])
    s = make_surface(cfg, X_WR)
    assert s.moving and s.is_planar
    for t in (0.0, 0.5, 7.0):
        X = s.pose(t)
        np.testing.assert_allclose(
            X.R, X_WS0.rotation().matrix() @ RotationMatrix.MakeZRotation(w * t).matrix(), atol=1e-15
        )
        np.testing.assert_allclose(X.p, X_WS0.translation() + X_WS0.rotation().matrix() @ [0, 0, -v * t], atol=1e-15)
        n_W, d_W = s.plane(X)
        # The plane recedes along its normal by v t: the signed distance of a fixed point grows by v t.
        n0, d0 = s.plane(s.X_WS0)
        np.testing.assert_allclose(n_W, n0, atol=1e-15)
        np.testing.assert_allclose(d_W, d0 - v * t, atol=1e-15)
    ts = np.array([0.0, 0.5, 7.0])
    batch = s.pose(ts)
    np.testing.assert_allclose(batch.R, [s.pose(t).R for t in ts], atol=1e-15)
    np.testing.assert_allclose(batch.p, [s.pose(t).p for t in ts], atol=1e-15)
    still = make_surface(SurfaceConfig())
    assert not still.moving and still.pose(3.0) is still.X_WS0


def test_config_round_trips_through_yaml():
    cfg = SurfaceConfig(xyz=[0.0, 0.1, -0.2], rpy_deg=[1.0, 2.0, 3.0], motion=SurfaceMotion([0, 0, 0.1, 0, 0, -0.01]))
    back = yaml_load_typed(schema=SurfaceConfig, data=yaml_dump_typed(cfg))
    assert back == cfg
    sc = load_scenario("misaligned")
    sc.surface = cfg
    text = yaml_dump_typed(sc)
    assert "surface:" in text and "twist:" in text
    back_sc = yaml_load_typed(schema=Scenario, data=text)
    assert back_sc == sc and back_sc.validate().surface == cfg
    # A scenario file written before the surface field loads with the default plane.
    assert yaml_load_typed(schema=Scenario, data="name: old\ngain: 0.2\n").surface == SurfaceConfig()


@pytest.mark.parametrize(
    "cfg, match",
    [
        (
            SurfaceConfig(kind="torus"),
            "surface.kind: unknown kind 'torus'; choose one of plane, sphere, cylinder, mesh",
        ),
        (SurfaceConfig(radius=0.3), r"surface.radius: not used by kind 'plane' \(only by sphere, cylinder\)"),
        (SurfaceConfig(file="x.obj"), r"surface.file: not used by kind 'plane' \(only by mesh\)"),
        (SurfaceConfig(concave=True), "surface.concave: not used by kind 'plane'"),
        (SurfaceConfig(axis="x"), "surface.axis: not used by kind 'plane'"),
        (SurfaceConfig(xyz=[0.0, 1.0]), "surface.xyz: takes 3 finite numbers"),
        (SurfaceConfig(rpy_deg=[0.0, float("nan"), 0.0]), "surface.rpy_deg: takes 3 finite numbers"),
        (SurfaceConfig(motion=SurfaceMotion([0.0] * 5)), "surface.motion.twist: takes 6 finite numbers"),
        (SurfaceConfig(motion=SurfaceMotion([0.0] * 5 + [float("inf")])), "surface.motion.twist: takes 6 finite"),
    ],
)
def test_bad_surface_fields_are_refused(cfg, match):
    with pytest.raises(ConfigError, match=match):
        Scenario(surface=cfg).validate()


def test_registry():
    assert set(SURFACES) == set(IMPLEMENTED_KINDS) and SURFACES["plane"] is Plane
    s = make_surface(SurfaceConfig())
    assert isinstance(s, Plane) and s.is_planar and s.kind == "plane"
    assert make_surface(None).config == SurfaceConfig()

    class Torus(Surface):
        kind = "torus"

    with pytest.raises(ConfigError, match="kind 'torus' is not in config.surface.IMPLEMENTED_KINDS"):
        register_surface(Torus)
    with pytest.raises(ConfigError, match="'sphere' given to the 'plane' surface"):
        Plane(SurfaceConfig(kind="sphere", radius=1.0))
    with pytest.raises(ConfigError, match="is not planar"):
        Surface.plane(Torus.__new__(Torus), Pose.identity())


def test_default_surface_is_the_plane_of_every_built_in_scenario():
    """Plane at the identity: n_W = (0, 0, -1), d_W = 0 exactly; on the arm's panel, the panel's plane."""
    n, d = make_surface().plane(make_surface().pose(0.0))
    assert np.array_equal(n, [0.0, 0.0, -1.0]) and d == 0.0
    X_WP = RigidTransform(RollPitchYaw(0.2, 0.1, -0.3), [0.4, 0.1, -0.55])
    n, d = make_surface(None, X_WP).plane(make_surface(None, X_WP).X_WS0)
    np.testing.assert_array_equal(n, X_WP.rotation().matrix() @ [0.0, 0.0, -1.0])
    assert d == -(n @ X_WP.translation())


def test_surface_system_ports_time_dependence_and_autodiff():
    still = SurfaceSystem(make_surface())
    moving = SurfaceSystem(make_surface(SurfaceConfig(motion=SurfaceMotion([0, 0, 0.1, 0.01, 0, -0.02]))))
    for sys in (still, moving):
        ctx = sys.CreateDefaultContext()
        ctx.SetTime(2.5)
        X = sys.surface.pose(2.5)
        np.testing.assert_array_equal(sys.GetOutputPort("X_WS").Eval(ctx), X.to_vector())
        np.testing.assert_array_equal(sys.GetOutputPort("plane_W").Eval(ctx), np.append(*sys.surface.plane(X)))
        ad = sys.ToAutoDiffXd()
        ad_ctx = ad.CreateDefaultContext()
        ad_ctx.SetTime(2.5)
        vals = [a.value() for a in ad.GetOutputPort("X_WS").Eval(ad_ctx)]
        np.testing.assert_allclose(vals, X.to_vector(), atol=1e-15)
    assert not np.array_equal(moving.surface.pose(2.5).p, moving.surface.X_WS0.p)
    lasers = LaserCrossSystem(0.15, surface=still.surface)
    assert [lasers.get_input_port(i).get_name() for i in range(2)] == ["X_WC", "X_WS"]
    assert lasers.ToAutoDiffXd().surface is still.surface


def _at_goal_with_a_receding_plane(v: float, gain: float, offset: float) -> Scenario:
    sc = load_scenario("ideal")
    sc.gain, sc.initial_distance, sc.initial_tilt_deg = gain, sc.depth + offset, [0.0, 0.0]
    sc.surface = SurfaceConfig(motion=SurfaceMotion(twist=[0.0, 0.0, 0.0, 0.0, 0.0, -v]))  # along n_S = -z_S
    return sc.validate()


@pytest.mark.slow
def test_servo_on_a_plane_receding_along_its_normal_lags_by_v_over_lambda():
    """Proportional law on a plane moving away at v: e_k+1 = (1 - lambda T) e_k + v T, e_k -> v / lambda.

    With the camera parallel to the plane (the ideal cross keeps it so) the plane features' gamma is the depth Z
    and L* gives V_z = lambda (Z - Z*): the sampled loop is exactly that linear recursion, so the depth error
    Z_k - Z* (from the logged X_WC and the plane's closed-form position z_W = -v t) follows
    e_k = v / lambda + (e_0 - v / lambda) (1 - lambda T)^k to rounding (750 steps of metre-scale sums, < 1e-12 m).
    """
    v, lam, e0 = 0.002, 0.5, 0.05
    sc = _at_goal_with_a_receding_plane(v, lam, e0)
    r = simulate(sc, "plane", "constant", log_period=sc.period)
    assert r.reason == "converged" and len(r.t) == 750
    e = r.X_WC[:, 11] + v * r.t - sc.depth  # optical axis along -z_W: Z = z_WC - z_plane
    k = np.arange(len(r.t))
    closed = v / lam + (e0 - v / lam) * (1.0 - lam * sc.period) ** k
    np.testing.assert_allclose(e, closed, rtol=0, atol=1e-12)
    # The steady lag: v / lambda = 4 mm, reached to the transient left after 30 s, |e0 - v/lambda| 0.98^750 ~ 1e-8.
    transient = abs(e0 - v / lam) * (1.0 - lam * sc.period) ** k[-1]
    assert abs(e[-1] - v / lam) <= transient + 1e-12 and transient < 1e-7
    assert np.abs(r.X_WC[:, 9:11]).max() < 1e-12  # no lateral motion
    # summary.json's depth error reads the plane where it was at the last logged sample.
    assert r.extra["final_depth_error_mm"] == pytest.approx(1e3 * e[-1], abs=1e-9)


@pytest.mark.parametrize(
    "name, features, law",
    [("ideal", "corrected", "constant"), pytest.param("misaligned", "points", "current", marks=pytest.mark.slow)],
)
def test_still_plane_is_bit_identical_to_the_plane_system_before(name, features, law):
    saved = np.load(BASELINE)
    r = simulate(load_scenario(name), features, law)
    key = f"{name}_{features}_{law}"
    assert np.array_equal(r.t, saved[key + "_t"]) and np.array_equal(r.e, saved[key + "_e"])


def test_a_translated_plane_is_the_same_run_from_farther_away():
    """The surface pose is in the world: the plane 0.1 m lower is the run started 0.1 m farther (same n_C, D)."""
    moved = load_scenario("ideal")
    moved.surface = SurfaceConfig(xyz=[0.0, 0.0, -0.1])
    farther = load_scenario("ideal")
    farther.initial_distance += 0.1
    a, b = simulate(moved, "corrected", "constant"), simulate(farther, "corrected", "constant")
    assert len(a.t) == len(b.t) == 750
    # Only the world-frame rounding differs (positions 1 m from another origin); the loop is stable.
    np.testing.assert_allclose(a.e, b.e, rtol=0, atol=1e-12)
    assert a.extra["final_depth_error_mm"] == pytest.approx(b.extra["final_depth_error_mm"], abs=1e-9)


def test_routes_that_assume_the_reference_plane_refuse_another_surface():
    from ptp_drake.campaign.batched import batched_supports
    from ptp_drake.servo import MakeFreeCameraServoDiagram

    sc = load_scenario("ideal")
    assert batched_supports("corrected", "constant", sc) == (True, "")
    for cfg in (SurfaceConfig(xyz=[0.0, 0.0, -0.1]), SurfaceConfig(motion=SurfaceMotion([0.0] * 5 + [-0.001]))):
        sc.surface = cfg
        assert batched_supports("corrected", "constant", sc) == (
            False,
            "surface: the batched route has the still plane z_W = 0 only",
        )
        with pytest.raises(ConfigError, match="surface: the rendered scene draws the still reference plane only"):
            MakeFreeCameraServoDiagram(sc, "corrected", sensing="rendered")
