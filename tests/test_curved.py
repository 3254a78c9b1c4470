"""Curved surfaces (sphere, cylinder, mesh): closed forms, derivatives, batch axis, routes and bad input."""

from __future__ import annotations

import dataclasses as dc

import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw

from ptp_drake.config import LaserCross, load_scenario
from ptp_drake.config.surface import SurfaceConfig
from ptp_drake.errors import ConfigError, ServoTermination
from ptp_drake.scalar import jacobian
from ptp_drake.se3 import se3_exp_body
from ptp_drake.simulate import simulate
from ptp_drake.surfaces import Pose, make_surface

L = 0.15
#: A cross a few degrees and centimetres off the camera, lasers not parallel (general rays).
SKEW_CROSS = LaserCross(
    translation=[0.01, -0.02, 0.005],
    rpy_deg=[3.0, -2.0, 5.0],
    direction_errors_deg=[[1, 0], [0, -1], [-1, 1], [0.5, 0]],
)


def curved_scenario(kind: str, radius: float, concave: bool = False, axis: str = "y", **fields):
    """The ideal scenario on a curved part, started at a moderate tilt (-10, 5) deg, Z* + 0.1 m away, lambda = 0.5."""
    sc = load_scenario("ideal")
    cfg = SurfaceConfig(kind=kind, radius=radius, concave=concave)
    if kind == "cylinder":
        cfg.axis = axis
    sc.surface = cfg
    sc.initial_tilt_deg, sc.gain, sc.duration = [-10.0, 5.0], 0.5, 60.0
    for k, v in fields.items():
        setattr(sc, k, v)
    sc.initial_distance = sc.depth + 0.1
    return sc.validate()


def sagitta(R: float) -> float:
    """R - sqrt(R^2 - L^2): how much the part falls away from its tangent plane at the lasers' distance L."""
    return R - np.sqrt(R * R - L * L)


def random_camera_poses(rng, n: int) -> list[Pose]:
    """Camera poses 0.5-0.8 m above the origin of S, looking down (-z) within 8 deg, offset by up to 5 cm."""
    out = []
    for _ in range(n):
        rpy = RollPitchYaw(np.pi + rng.uniform(-0.14, 0.14), rng.uniform(-0.14, 0.14), rng.uniform(-np.pi, np.pi))
        p = np.array([*rng.uniform(-0.05, 0.05, 2), rng.uniform(0.5, 0.8)])
        out.append(Pose.from_rigid(RigidTransform(rpy, p)))
    return out


SHAPES = [
    SurfaceConfig(kind="sphere", radius=0.9),
    SurfaceConfig(kind="sphere", radius=1.3, concave=True),
    SurfaceConfig(kind="cylinder", radius=0.7, axis="x"),
    SurfaceConfig(kind="cylinder", radius=1.1, concave=True, axis="y"),
]


@pytest.mark.parametrize("cfg", SHAPES, ids=lambda c: f"{c.kind}-{c.radius}-{'concave' if c.concave else 'convex'}")
def test_spots_lie_on_the_surface_on_the_rays_and_the_visible_root(cfg):
    """In S: |P (p - c)| = R on the ray; convex: the nearer root (the other is farther), concave: the farther one;
    the normal is the unit radial direction, -z_S at the origin of S."""
    rng = np.random.default_rng(1)
    s = make_surface(cfg)
    X_WS = Pose.from_rigid(RigidTransform(RollPitchYaw(0.05, -0.03, 0.2), [0.01, -0.02, 0.03]))
    p_CO, u_C = SKEW_CROSS.rays_C()
    a = None if cfg.kind == "sphere" else np.eye(3)[{"x": 0, "y": 1}[cfg.axis]]
    c_S = np.array([0.0, 0.0, cfg.radius if cfg.concave else -cfg.radius])
    for X_WC in random_camera_poses(rng, 10):
        X_WC = Pose(X_WS.R @ X_WC.R, X_WS.R @ X_WC.p + X_WS.p)
        p_C = s.intersect(X_WS, X_WC, p_CO, u_C)
        p_S = (X_WS.R.T @ (X_WC.R @ p_C.T + (X_WC.p - X_WS.p)[:, None])).T
        d = p_S - c_S
        if a is not None:
            d = d - np.outer(d @ a, a)
        np.testing.assert_allclose(np.linalg.norm(d, axis=1), cfg.radius, atol=1e-12)
        mu = np.sum((p_C - p_CO) * u_C, axis=1)
        np.testing.assert_allclose(p_CO + mu[:, None] * u_C, p_C, atol=1e-12)
        # The other root of the quadratic: mu_other = C / (A mu) (product of the roots).
        o_S = (X_WS.R.T @ (X_WC.R @ p_CO.T + (X_WC.p - X_WS.p)[:, None])).T - c_S
        v_S = (X_WS.R.T @ X_WC.R @ u_C.T).T
        if a is not None:
            o_S, v_S = o_S - np.outer(o_S @ a, a), v_S - np.outer(v_S @ a, a)
        other = (np.sum(o_S * o_S, 1) - cfg.radius**2) / (np.sum(v_S * v_S, 1) * mu)
        assert np.all(other > mu) if not cfg.concave else np.all(other < mu)
        n_C = s.normal(X_WS, X_WC, p_C)
        n_S = (X_WS.R.T @ X_WC.R @ n_C.T).T
        np.testing.assert_allclose(n_S, (-1 if not cfg.concave else 1) * d / cfg.radius, atol=1e-12)
    np.testing.assert_allclose(s.normal(X_WS, X_WS, np.zeros(3)), [0.0, 0.0, -1.0], atol=1e-15)


@pytest.mark.parametrize("cfg", SHAPES[::3], ids=["sphere", "cylinder"])
def test_autodiff_derivative_of_the_spots_matches_finite_differences(cfg):
    """d p_CS / d xi of a body twist xi of the camera (AutoDiffXd through Surface.intersect) vs central differences."""
    s = make_surface(cfg)
    X_WS = s.pose(0.0)
    X_WC = random_camera_poses(np.random.default_rng(2), 1)[0]
    p_CO, u_C = SKEW_CROSS.rays_C()

    def spots(xi):
        R, p = se3_exp_body(X_WC.R, X_WC.p, xi[3:], xi[:3], 1.0)
        return s.intersect(X_WS, Pose(R, p), p_CO, u_C).reshape(12)

    J = jacobian(spots, np.zeros(6))
    h = 1e-6
    J_fd = np.column_stack([(spots(h * e) - spots(-h * e)) / (2 * h) for e in np.eye(6)])
    np.testing.assert_allclose(J, J_fd, rtol=0, atol=1e-7)
    assert np.abs(J).max() > 0.1


@pytest.mark.parametrize("cfg", SHAPES[:3], ids=["sphere", "concave-sphere", "cylinder"])
def test_batched_intersection_equals_the_per_run_one(cfg):
    s = make_surface(cfg)
    poses = random_camera_poses(np.random.default_rng(3), 7)
    p_CO, u_C = SKEW_CROSS.rays_C()
    R = np.stack([X.R for X in poses])
    p = np.stack([X.p for X in poses])
    X_WS = s.pose(0.0)
    spots, reach = s.intersect_reach(Pose(np.broadcast_to(X_WS.R, R.shape), X_WS.p + 0 * p), Pose(R, p), p_CO, u_C)
    assert reach.shape == (7,) and np.all(reach)
    for i, X in enumerate(poses):
        np.testing.assert_array_equal(spots[i], s.intersect(X_WS, X, p_CO, u_C))
    far = Pose(R, p + [0.0, 0.0, 0.5])
    far.p[2, :2] = [5.0, 5.0]  # row 2 looks beside the part
    assert list(s.intersect_reach(X_WS, far, p_CO, u_C)[1]) == [i != 2 for i in range(7)]
    with pytest.raises(ServoTermination, match="laser_missed_plane"):
        s.intersect(X_WS, Pose(R[2], far.p[2]), p_CO, u_C)


def test_four_parallel_lasers_meet_a_sphere_on_a_circle_but_not_a_cylinder():
    """At the goal (axis through the centre) the spots are coplanar on a sphere, at Z* exactly; on a cylinder the
    spots of the arm along the axis stay at the apex depth, the other two fall by the sagitta (not coplanar: no
    pose gives the desired image)."""
    p_CO, u_C = load_scenario("ideal").cross.rays_C()
    R = 1.0
    for kind, sign in (("sphere", -1.0), ("sphere", 1.0)):
        s = make_surface(SurfaceConfig(kind=kind, radius=R, concave=sign > 0))
        X_WC = Pose(RollPitchYaw(np.pi, 0, 0).ToRotationMatrix().matrix(), np.array([0, 0, 0.6 + sign * sagitta(R)]))
        np.testing.assert_allclose(s.intersect(s.pose(0.0), X_WC, p_CO, u_C)[:, 2], 0.6, atol=1e-15)
    assert sagitta(1.0) == pytest.approx(0.011314, abs=1e-6)  # 11.3 mm
    s = make_surface(SurfaceConfig(kind="cylinder", radius=R, axis="y"))
    X_WC = Pose(RollPitchYaw(np.pi, 0, 0).ToRotationMatrix().matrix(), np.array([0.0, 0.0, 0.6]))
    z = s.intersect(s.pose(0.0), X_WC, p_CO, u_C)[:, 2]
    np.testing.assert_allclose(z, [0.6, 0.6 + sagitta(R), 0.6, 0.6 + sagitta(R)], atol=1e-15)


@pytest.mark.parametrize(
    "R, concave, depth",
    [(0.5, False, 0.6), (1.0, False, 0.6), (2.0, False, 0.6), (0.5, True, 0.4), (1.0, True, 0.6), (2.0, True, 0.6)],
)
def test_sphere_goal_is_the_closed_form(R, concave, depth):
    """On a sphere the desired image is reached with the optical axis along the normal and the surface point on the
    axis at Z* - (R - sqrt(R^2 - L^2)) (convex) or Z* + (...) (concave), on the analytic loop.

    A concave sphere whose centre is nearer than the camera (R < Z* + sagitta) turns the tilt feedback's sign
    (the curvature table, docs/surfaces.md), so R = 0.5 m concave is checked at Z* = 0.4 m (its spots beyond the
    image's edge: no image bounds there).
    """
    sc = curved_scenario("sphere", R, concave, depth=depth, gain=2.0 if concave else 0.5)
    sc.image_bounds = depth >= 0.6
    r = simulate(sc, "corrected", "constant")
    assert r.reason == "converged"
    expected = depth + (sagitta(R) if concave else -sagitta(R))
    assert np.radians(r.extra["normal_error_deg"]) < 1e-6
    assert abs(r.extra["axis_distance_m"] - expected) < 1e-6
    # The plane errors of a curved part are those of the tangent plane where the axis meets it.
    assert r.extra["final_depth_error_mm"] == pytest.approx(1e3 * (r.extra["axis_distance_m"] - depth), abs=1e-9)
    assert r.extra["final_parallelism_error_deg"] == pytest.approx(r.extra["normal_error_deg"], abs=1e-9)


def write_cylinder_stl(path, R: float, axis: str, concave: bool = False, sections: int = 2048) -> str:
    """A closed cylinder of radius R, 1.2 m long, as an STL written with trimesh, posed like Cylinder(R, axis)."""
    import trimesh

    m = trimesh.creation.cylinder(radius=R, height=1.2, sections=sections)  # along z, centred
    to_axis = RollPitchYaw(-np.pi / 2, 0, 0) if axis == "y" else RollPitchYaw(0, np.pi / 2, 0)
    X = RigidTransform(to_axis, [0.0, 0.0, R if concave else -R]).GetAsMatrix4()
    m.apply_transform(X)
    m.export(str(path))
    return str(path)


@pytest.mark.parametrize("concave", [False, True], ids=["convex", "concave"])
def test_a_mesh_cylinder_settles_where_the_analytic_cylinder_does(tmp_path, concave):
    """An STL of a 2048-facet cylinder (sagitta 1e-6 m at R = 0.8 m) ends within 0.1 mm and 0.05 deg of the
    closed-form cylinder's final pose (same run, analytic loop)."""
    R = 0.8 if not concave else 1.5
    a = curved_scenario("cylinder", R, concave, axis="y", duration=30.0)
    b = curved_scenario("cylinder", R, concave, axis="y", duration=30.0)
    b.surface = SurfaceConfig(kind="mesh", file=write_cylinder_stl(tmp_path / "part.stl", R, "y", concave))
    ra, rb = simulate(a, "corrected", "constant"), simulate(b.validate(), "corrected", "constant")
    assert ra.reason == rb.reason and len(ra.t) == len(rb.t) == 750
    Ra, Rb = (r.X_WC[-1][:9].reshape(3, 3, order="F") for r in (ra, rb))
    assert np.linalg.norm(ra.X_WC[-1][9:] - rb.X_WC[-1][9:]) < 1e-4
    assert np.degrees(np.arccos(np.clip((np.trace(Ra.T @ Rb) - 1) / 2, -1, 1))) < 0.05
    # The measures of success agree too (the mesh's normal is its facet's).
    assert abs(ra.extra["axis_distance_m"] - rb.extra["axis_distance_m"]) < 1e-4
    # The mesh's normal is its facet's: within half a facet's angle (180 / 2048 deg) of the cylinder's.
    assert abs(ra.extra["normal_error_deg"] - rb.extra["normal_error_deg"]) < 180 / 2048


@pytest.mark.parametrize(
    "cfg, match",
    [
        (SurfaceConfig(kind="sphere", radius=0.0), "surface.radius: must be a finite number > 0 m for kind 'sphere'"),
        (SurfaceConfig(kind="cylinder", radius=float("inf")), "surface.radius: must be a finite number > 0 m"),
        (SurfaceConfig(kind="cylinder", radius=1.0, axis="z"), "surface.axis: must be x or y"),
        (SurfaceConfig(kind="sphere", radius=1.0, axis="x"), "surface.axis: not used by kind 'sphere'"),
        (SurfaceConfig(kind="mesh"), "surface.file: a mesh file is required"),
        (
            SurfaceConfig(kind="mesh", file="/nonexistent/part.stl"),
            "surface.file: mesh file '/nonexistent/part.stl' does",
        ),
    ],
)
def test_bad_curved_surfaces_are_refused(cfg, match):
    sc = load_scenario("ideal")
    sc.surface = cfg
    with pytest.raises(ConfigError, match=match):
        sc.validate()


def test_a_mesh_that_does_not_parse_is_refused_and_one_the_rays_miss_ends_the_run(tmp_path):
    bad = tmp_path / "bad.stl"
    bad.write_text("solid part\n not a facet\nendsolid part\n")
    with pytest.raises(ConfigError, match="surface.file: .*bad.stl' holds no triangle"):
        SurfaceConfig(kind="mesh", file=str(bad)).validate()
    import trimesh

    far = tmp_path / "far.stl"
    trimesh.creation.box(extents=[0.1, 0.1, 0.01]).apply_translation([2.0, 0.0, 0.0]).export(str(far))
    sc = curved_scenario("sphere", 1.0)
    sc.surface = SurfaceConfig(kind="mesh", file=str(far))
    r = simulate(sc.validate(), "corrected", "constant")
    assert r.reason == "laser_missed_plane" and "misses the mesh" in r.message and len(r.t) == 0


@pytest.mark.parametrize(
    "features, law, family, radius",
    [
        ("corrected", "constant", "sphere", 0.5),
        ("corrected", "constant", "sphere, concave", 0.5),
        ("points", "constant", "cylinder y, concave", 1.0),
        ("decoupled", "constant", "cylinder x", 2.0),
        ("points", "current", "sphere, concave", 0.3),
        ("plane", "constant", "sphere", 1.0),
        ("points-combination", "constant", "cylinder x", 0.8),
        ("area-angles", "current", "sphere, concave", 2.0),
        ("points", "current", "cylinder y", 0.5),
        ("points", "current", "cylinder x", 1.0),
    ],
)
def test_curvature_table_linearize_and_the_run_agree(features, law, family, radius):
    """Linearize at the curved equilibrium and a run from near it give the same verdict; a stable run ends at the
    equilibrium's depth and normal (found by scipy from the diagram's rates, independently of the run)."""
    from ptp_drake.stability.curvature import analyse

    row = analyse(features, law, family, radius)
    assert row.linearized_stable is not None and row.agree
    if row.linearized_stable:
        assert row.final_depth_error_mm == pytest.approx(row.goal_depth_error_mm, abs=1e-3)
        assert row.final_normal_error_deg == pytest.approx(row.goal_normal_error_deg, abs=1e-3)


def test_plane_fit_leaves_the_saddle_of_symmetric_spots_and_its_derivative_is_exact_off_the_plane():
    """Spots of a cylinder seen from its axis (the two arms at different depths, Z* +- 5.7 mm: not coplanar): eq. 52
    has a saddle at u = 0 (the least-squares plane at u = 0, by lstsq) and the fit ends at a lower minimum (Hessian
    J^T J + sum r H positive definite); off symmetry its AutoDiffXd derivative equals central finite differences."""
    from ptp_drake.plane_fit import fit_plane, fit_plane_float, residual_curvature, residual_jacobian, residuals

    Z, w, u0 = 0.6, 1e-3, np.zeros(2)
    x_star = L / Z * np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]])

    def image(tilt):  # the x arm 5.7 mm deeper, tilted by +- tilt, the y arm 5.7 mm nearer
        return x_star * (Z / np.array([Z + 0.0057 + tilt, Z - 0.0057, Z + 0.0057 - tilt, Z - 0.0057]))[:, None]

    def hessian_and_cost(xi, x):
        J = residual_jacobian(xi, x, x_star, Z, w)
        return J.T @ J + residual_curvature(xi, x, x_star, Z, u0), float(
            np.sum(residuals(xi, x, x_star, Z, u0, w) ** 2)
        )

    x = image(0.0)
    J0 = residual_jacobian(np.zeros(5), x, x_star, Z)[:8, :3]
    saddle = np.r_[np.linalg.lstsq(J0, -residuals(np.zeros(5), x, x_star, Z)[:8], rcond=None)[0], 0.0, 0.0]
    H_saddle, cost_saddle = hessian_and_cost(saddle, x)
    xi = fit_plane_float(x, x_star, Z, u0, w)
    H, cost = hessian_and_cost(xi, x)
    assert np.linalg.eigvalsh(H_saddle)[0] < 0.0 < np.linalg.eigvalsh(H)[0] and cost < 0.5 * cost_saddle
    x8 = image(1e-4).ravel()
    fun = lambda z: fit_plane(z.reshape(4, 2), x_star, Z, u0, w)  # noqa: E731
    fd = np.column_stack([(fun(x8 + 1e-5 * e) - fun(x8 - 1e-5 * e)) / 2e-5 for e in np.eye(8)])
    np.testing.assert_allclose(jacobian(fun, x8), fd, atol=1e-4 * np.abs(fd).max())


@pytest.mark.parametrize("R", [0.5, 1.0])
def test_linearize_at_a_cylinder_equilibrium_equals_finite_differences_of_the_rates(R):
    """points / current on a y cylinder (the spots not coplanar, the plane fit in the interaction matrix): Drake's
    Linearize A at the equilibrium equals the central finite differences of the diagram's float derivatives."""
    from pydrake.systems.primitives import Linearize

    from ptp_drake.servo import MakeFreeCameraServoDiagram
    from ptp_drake.stability.config import StabilityConfig, sensor_and_law
    from ptp_drake.stability.curvature import surface_of
    from ptp_drake.stability.linearize import curved_goal_state, rates_at

    cfg = StabilityConfig(features="points", law="current", depth=0.6, gain=0.5, surface=surface_of("cylinder y", R))
    sc, sensor, _ = sensor_and_law(cfg)
    sd = MakeFreeCameraServoDiagram(sc, "points", "current", log_period=None, with_noise=False, model=sensor.estimate)
    ctx = sd.diagram.CreateDefaultContext()
    q = curved_goal_state(sd, ctx, sc.depth)
    sd.plant.GetMyMutableContextFromRoot(ctx).get_mutable_continuous_state_vector().SetFromVector(q)
    A = Linearize(sd.diagram, ctx, equilibrium_check_tolerance=1e-6).A()
    h = 1e-4
    A_fd = np.column_stack([(rates_at(sd, ctx, q + h * e) - rates_at(sd, ctx, q - h * e)) / (2 * h) for e in np.eye(6)])
    np.testing.assert_allclose(A, A_fd, atol=1e-4)
    assert np.max(np.linalg.eigvals(A).real) < 1e-9


@pytest.mark.parametrize("features", ["corrected", "points", "decoupled"])
def test_sphere_sigma_and_equilibrium_follow_the_closed_form(features):
    """On a sphere the equilibrium is the closed-form pose (axis through the centre, apex at Z* -+ sagitta) and the
    tilt eigenvalues are 1 +- Z* / a, a = sqrt(R^2 - L^2) the distance from the spots' circle to the centre.

    Tilting the axis by phi away from the centre moves the centre sideways by phi d in the camera frame, d = Z* + a
    (convex; a - Z* concave); the sphere's slope at the spots, L / a, turns that into an apparent tilt of the spots'
    circle of phi d / a, where a plane gives phi: sigma = d / a. A concave sphere is unstable once R < sqrt(Z*^2 +
    L^2) (0.618 m): its centre is then nearer than the camera's distance to the spots."""
    from ptp_drake.stability import StabilityConfig, linearized_sigma

    for R, concave in ((0.5, False), (2.0, True), (0.5, True)):
        cfg = StabilityConfig(features=features, surface=SurfaceConfig(kind="sphere", radius=R, concave=concave))
        out = linearized_sigma(cfg)
        q = out.extra["goal_state"]
        np.testing.assert_allclose(q[:2], 0.0, atol=1e-12)
        assert q[2] == pytest.approx(0.6 + (sagitta(R) if concave else -sagitta(R)), abs=1e-9)
        tilt = 1.0 + (-1.0 if concave else 1.0) * 0.6 / np.sqrt(R * R - L * L)
        np.testing.assert_allclose(np.sort(out.sigma.real), np.sort([1.0, tilt, tilt]), atol=1e-6)
        np.testing.assert_allclose(out.sigma.imag, 0.0, atol=1e-6)
        assert out.stable == (not concave or R > np.hypot(0.6, L))
    with pytest.raises(ConfigError, match="a curved surface is analysed in the continuous loop only"):
        linearized_sigma(dc.replace(cfg, period=0.04))


def test_simulate_takes_a_surface_file(tmp_path, capsys):
    """--surface FILE.yaml (a `surface:` block) runs on the part; a bad file is a one-line usage error, exit 2."""
    import json

    from ptp_drake.cli.main import main

    good = tmp_path / "part.yaml"
    good.write_text("surface:\n  kind: sphere\n  radius: 1.0\n")
    out = tmp_path / "run"
    flags = ["simulate", "--initial-tilt", "-10", "5", "--initial-distance", "0.7", "--gain", "0.5", "--no-plots"]
    assert main([*flags, "--surface", str(good), "--out", str(out)]) == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["reason"] == "converged" and s["axis_distance_m"] == pytest.approx(0.6 - sagitta(1.0), abs=1e-6)
    bad = tmp_path / "bad.yaml"
    bad.write_text("kind: cylinder\nradius: 1.0\naxis: z\n")
    with pytest.raises(SystemExit) as exc:
        main([*flags, "--surface", str(bad), "--out", str(tmp_path / "bad")])
    assert exc.value.code == 2 and not (tmp_path / "bad").exists()
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert err.endswith(
        "argument --surface: surface.axis: must be x or y (the axis of S the cylinder runs along), got 'z'"
    )


@pytest.mark.parametrize("shape", ["sphere.yaml", "cylinder.yaml"])
def test_batched_campaign_route_on_a_curved_part_matches_drake(tmp_path, shape):
    """Rows of a campaign on a sphere (convex) and a concave cylinder: the batched route (the closed form over the
    batch) and the Drake route give the same end reasons, t_end and ||e(T)||/||e(0)|| within 1e-6 relative."""
    from ptp_drake.campaign.batched import batched_supports, simulate_batch
    from ptp_drake.campaign.drake_route import simulate_drake
    from ptp_drake.campaign.spec import CampaignSpec, draw_runs

    body = {"sphere.yaml": "kind: sphere\nradius: 0.7\n", "cylinder.yaml": "kind: cylinder\nradius: 1.5\n"}
    path = tmp_path / shape
    path.write_text(body[shape] + ("concave: true\naxis: x\n" if shape == "cylinder.yaml" else ""))
    spec = CampaignSpec(
        scenario="ideal", surface=str(path), runs=6, seed=3, noise=0.0, workers=0, translation_std=0.005,
        rotation_std=1.0, max_tilt=25.0, distance=[0.65, 0.9], duration=25.0,
    ).validate()  # fmt: skip
    base = spec.base_scenario()
    assert base.surface.kind == shape[:-5] and batched_supports("corrected", "constant", base) == (True, "")
    draws = draw_runs(spec, range(6), base)
    b, d = simulate_batch(base, "corrected", "constant", draws), simulate_drake(base, "corrected", "constant", draws)
    assert list(b.reason) == list(d.reason) and "converged" in set(b.reason)
    np.testing.assert_allclose(b.t_end, d.t_end, atol=1e-12)
    ok = ~np.isnan(d.final_error_ratio)
    np.testing.assert_allclose(b.final_error_ratio[ok], d.final_error_ratio[ok], rtol=1e-6)
    mesh = dc.replace(base, surface=SurfaceConfig(kind="mesh", file=write_cylinder_stl(tmp_path / "c.stl", 1.0, "y")))
    assert batched_supports("corrected", "constant", mesh)[1].startswith("surface: the batched route has the closed")


@pytest.mark.slow
def test_rendered_loop_on_a_sphere_reaches_the_closed_form():
    """The rendered loop (the sphere drawn by Drake's renderer, the spots tangent to it, formed and detected) puts
    the axis point at Z* - (R - sqrt(R^2 - L^2)) within 0.05 mm and the axis along the normal within 0.01 deg."""
    sc = curved_scenario("sphere", 1.0, duration=20.0)
    r = simulate(sc, "corrected", "constant", sensing="rendered")
    assert r.reason == "converged"
    assert abs(r.extra["axis_distance_m"] - (0.6 - sagitta(1.0))) < 5e-5
    assert r.extra["normal_error_deg"] < 0.01


@pytest.mark.parametrize("R", [1.0, -0.8])
def test_the_radius_prior_puts_the_surface_on_the_axis_at_the_desired_depth(R):
    """With surface_radius = R (a prior), the desired image is taken at Z* - offset(R): the part's surface on the
    axis ends at Z* (within 1e-6 m), where it ends at Z* + offset without the prior."""
    sc = curved_scenario("sphere", abs(R), R < 0, gain=2.0 if R < 0 else 0.5)
    r = simulate(sc, "corrected", "constant", surface_radius=R)
    assert r.reason == "converged" and abs(r.extra["axis_distance_m"] - 0.6) < 1e-6
    assert abs(r.extra["final_depth_error_mm"]) < 1e-3
    with pytest.raises(ConfigError, match=r"surface_radius: 0 \(none\) or a radius \|R\| > the baseline L = 0.15 m"):
        simulate(sc, "corrected", "constant", surface_radius=0.1)
