"""s = (q0, qx, qy): the plane linear in the spots' depths along N >= 3 parallel lasers (eq. 115 generalised).

The decoupled set of Section 8 (eq. 115) works because 1/y1 = Z1/L etc.: its features are linear in the depths
of the spots. For N parallel lasers of common direction u (camera frame C), w = u / u_z, with reference points
X0_i on Z_C = 0 (geometry.reference_points_X0, eq. 206), the spot of laser i at depth Z_i is X0_i + Z_i w, so its
normalized image point satisfies x_i - w_xy = X0_i / Z_i and its depth along the known ray is

    Z_i = |X0_i|^2 / (X0_i . (x_i - w_xy))          (least squares over both image coordinates).

A laser with X0_i = 0 (through the camera centre) images at its vanishing point whatever its depth: it carries no
depth and is left out. On a plane n.X + D = 0 (n = (A, B, C)),

    Z_i = q0 + qx X0x_i + qy X0y_i,    q = -(D, A, B) / (n.w),

so the plane is LINEAR in the depths: q = M^+ Z with M (rows 1, X0x_i, X0y_i) a constant of the sensor, and the
features are s = (q0, qx, qy). For the paper's cross (w = (0, 0, 1)) they are (gamma, alpha, beta) of eq. 41.

**Curvature.** When the design matrix with one more column r_i^2 / 2 (r_i^2 = X0x_i^2 + X0y_i^2) has rank 4
(lasers not all on one circle: a ring plus a central beam, mounted off the camera centre so that the central beam
has X0 != 0), the depths are fitted by Z_i = q0 + qx X0x_i + qy X0y_i + (kappa / 2) r_i^2 instead. q0 is then the
depth of the surface on the line X0 = 0 (the optical axis when w = (0, 0, 1)) without knowing its radius, and the
observed radius is 1 / kappa (> 0 convex, < 0 concave). Lasers on one circle (the paper's cross, any ring without
a central beam) have r^2 linear in (1, X0x, X0y) (the circle's equation): rank 3, no curvature. For lasers parallel
to the optical axis the paraboloid is the second-order expansion of a sphere seen perpendicular;
:func:`sphere_fit` fits the exact sphere to the same depths (scipy's least squares started from the paraboloid).

**Interaction matrix.** With c = n.w, a static plane moves as n' = n x Omega, D' = n.V (eq. 12), so

    L_q0 = [-n / c,  D (w x n) / c^2],
    L_qx = [0,  -(e_x x n) / c + A (w x n) / c^2],
    L_qy = [0,  -(e_y x n) / c + B (w x n) / c^2]                       (:func:`plane_interaction`),

the same for every layout of parallel lasers. At the goal (n = (0, 0, 1), D = -Z*):

    L* = [[0, 0, -1, -Z* w_y, Z* w_x, 0],
          [0, 0,  0,  0,      1,      0],
          [0, 0,  0, -1,      0,      0]]                               (:func:`goal_interaction`),

depth-independent like eq. 115's (eq. 116 at the goal) when the lasers are parallel to the optical axis
(w_xy = 0); slanted lasers couple the axis depth to the rotations about X and Y through Z* w_xy.
"""

from __future__ import annotations

import dataclasses as dc
import math

import numpy as np
from scipy.optimize import least_squares

from ..config import LaserCross
from ..errors import ConfigError, ServoTermination
from ..geometry import intersect_plane, reference_points_X0
from ..interaction import spots_interaction
from ..scalar import scalar_value
from ..sensor import Sensor
from .base import SINGULAR_EPS, FeatureContext, FeatureSet, GoalBatch, register_feature_set
from .decoupled import DecoupledFeatures

#: |X0| (m) below which a laser passes through the camera centre and carries no depth.
CENTRE_EPS = 1e-9
#: Relative size of the r^2 column's part outside span(1, X0x, X0y) above which the curvature is observable.
CURVATURE_RANK_TOL = 1e-6


@dc.dataclass(frozen=True)
class DepthModel:
    """The constants of the depth features for one sensor's rays (float arrays).

    Attributes:
        X0: (n, 2) reference points on Z_C = 0 of the lasers that carry depth; ``used`` (N,) marks them.
        w: (n, 2) w_xy = u_xy / u_z of those lasers.
        P: (3, n) the rows of the pseudo-inverse giving (q0, qx, qy) from their depths.
        P4: (4, n) the pseudo-inverse of the curvature fit (q0, qx, qy, kappa), or None (rank 3).
        w_axis: (3,) the mean direction w = (w_x, w_y, 1) of the lasers.
    """

    X0: np.ndarray
    w: np.ndarray
    used: np.ndarray
    P: np.ndarray
    P4: np.ndarray | None
    w_axis: np.ndarray

    @property
    def curvature(self) -> bool:
        """The layout sees curvature (the design matrix with r^2 has rank 4)."""
        return self.P4 is not None

    @property
    def n_lasers(self) -> int:
        """N, every laser of the sensor (those without depth included)."""
        return len(self.used)


def design_matrix(X0: np.ndarray, curvature: bool = False) -> np.ndarray:
    """M (n x 3) with rows (1, X0x, X0y), or (n x 4) with the column r^2 / 2 appended."""
    cols = [np.ones(len(X0)), X0[:, 0], X0[:, 1]]
    if curvature:
        cols.append(0.5 * np.sum(X0 * X0, axis=1))
    return np.column_stack(cols)


def curvature_observable(X0: np.ndarray) -> bool:
    """True when the column r^2 is not in span(1, X0x, X0y) (rank 4: the lasers are not all on one circle)."""
    if len(X0) < 4:
        return False
    M3, r2 = design_matrix(X0), 0.5 * np.sum(X0 * X0, axis=1)
    res = r2 - M3 @ np.linalg.lstsq(M3, r2, rcond=None)[0]
    scale = max(float(np.max(np.sum(X0 * X0, axis=1))), 1e-300)
    return bool(np.linalg.norm(res) > CURVATURE_RANK_TOL * scale)


def depth_model(p_CO: np.ndarray, u_C: np.ndarray) -> DepthModel:
    """The :class:`DepthModel` of rays p_CO, u_C (N x 3); ConfigError unless three lasers off the camera centre
    have non-collinear reference points (rank 3)."""
    p_CO, u_C = np.asarray(p_CO, float), np.asarray(u_C, float)
    u = u_C / np.linalg.norm(u_C, axis=1, keepdims=True)
    X0_all = reference_points_X0(p_CO, u)[:, :2]
    used = np.linalg.norm(X0_all, axis=1) > CENTRE_EPS
    X0, w = X0_all[used], (u[:, :2] / u[:, 2:3])[used]
    M3 = design_matrix(X0)
    if len(X0) < 3 or np.linalg.matrix_rank(M3, tol=1e-9 * max(1.0, float(np.max(np.abs(M3))))) < 3:
        raise ConfigError(
            f"features depths: needs 3 lasers off the camera centre whose reference points X0 (on Z_C = 0) are not "
            f"collinear; this sensor has {int(used.sum())} off the centre ({len(used)} lasers)"
        )
    P4 = np.linalg.pinv(design_matrix(X0, True)) if curvature_observable(X0) else None
    P = np.linalg.pinv(M3) if P4 is None else P4[:3]
    w_axis = np.append(np.mean(u[:, :2] / u[:, 2:3], axis=0), 1.0)
    return DepthModel(X0, w, used, P, P4, w_axis)


def spot_depths(x, model: DepthModel):
    """(Z, rho): depths Z_i = 1 / rho_i along the rays, rho_i = X0_i . (x_i - w_i) / |X0_i|^2, of the lasers
    that carry depth, for x (..., N, 2) (float over any batch axes, or one AutoDiffXd image) -> (..., n) each."""
    d = np.asarray(x)[..., model.used, :] - model.w
    rho = np.sum(d * model.X0, axis=-1) / np.sum(model.X0 * model.X0, axis=-1)
    with np.errstate(
        divide="ignore", invalid="ignore"
    ):  # 1/Z = 0 at a vanishing point: singular, checked by the caller
        return 1.0 / rho, rho


def _depth_jacobian(Z, model: DepthModel, zero=0.0) -> np.ndarray:
    """ds/dx (..., 3, 2N) from the depths Z (..., n): M^+ times dZ_i/dx_i = -Z_i^2 X0_i / |X0_i|^2 (zero columns for
    the lasers without depth); ``zero`` carries the scalar type (0 * an AutoDiffXd coordinate)."""
    g = (-(Z * Z) / np.sum(model.X0 * model.X0, axis=1))[..., None] * model.X0  # (..., n, 2)
    J = np.zeros(np.shape(Z)[:-1] + (3, model.n_lasers, 2)) + zero
    J[..., model.used, :] = model.P[:, :, None] * g[..., None, :, :]
    return J.reshape(np.shape(Z)[:-1] + (3, -1))


def _check_depths(rho) -> None:
    """ServoTermination('singular_features') where |rho| = |1 / Z| <= SINGULAR_EPS: the spot at its laser's vanishing
    point (the division of eq. 115's 1/y). A negative depth (a model far from the true sensor, as the paper's ideal
    cross for the misaligned one of Section 5.1.2) is a value like any other, as eq. 115's 1/y of either sign."""
    for i, r in enumerate(rho):
        if not abs(scalar_value(r)) > SINGULAR_EPS:
            raise ServoTermination(
                "singular_features", f"depths: spot {i + 1} at 1/Z = {scalar_value(r):.3g}, its laser's vanishing point"
            )


def plane_interaction(n_C, D, w) -> np.ndarray:
    """3 x 6 interaction matrix of (q0, qx, qy) at the plane (n_C, D) for lasers of direction w = (w_x, w_y, 1)
    (the closed form of the module docstring, from eq. 12); float or AutoDiffXd."""
    n = np.asarray(n_C)
    w = np.asarray(w, float)
    c = n @ w
    wxn = np.cross(w, n)
    zero = 0.0 * n
    row_q0 = np.concatenate([-n / c, D * wxn / (c * c)])
    row_qx = np.concatenate([zero, -np.cross([1.0, 0.0, 0.0], n) / c + n[0] * wxn / (c * c)])
    row_qy = np.concatenate([zero, -np.cross([0.0, 1.0, 0.0], n) / c + n[1] * wxn / (c * c)])
    return np.vstack([row_q0, row_qx, row_qy])


def goal_interaction(Z_star: float, w_xy=(0.0, 0.0)) -> np.ndarray:
    """L* of (q0, qx, qy) at the goal n = (0, 0, 1), D = -Z*: depth-independent for w_xy = 0 (module docstring)."""
    wx, wy = (float(v) for v in w_xy)
    return np.array(
        [
            [0.0, 0.0, -1.0, -Z_star * wy, Z_star * wx, 0.0],
            [0.0, 0.0, 0.0, 0.0, 1.0, 0.0],
            [0.0, 0.0, 0.0, -1.0, 0.0, 0.0],
        ]
    )


def _unit_normal(qx, qy, w_axis):
    """n of the plane Z = q0 + qx X0x + qy X0y along rays of direction w: (-qx, -qy, 1 + qx w_x + qy w_y)
    normalized (n.w = 1 / |n~| then)."""
    n = np.array([-qx, -qy, 1.0 + qx * w_axis[0] + qy * w_axis[1]])
    return n / np.sqrt(n @ n)


def plane_of_features(q0, qx, qy, w_axis) -> tuple[np.ndarray, object]:
    """(n_C, D) of the plane whose depths along rays of direction w_axis are q0 + qx X0x + qy X0y (the inverse of
    q = -(D, A, B) / (n.w)); float or AutoDiffXd."""
    n = _unit_normal(qx, qy, w_axis)
    return n, -q0 * (n @ np.asarray(w_axis, float))


def sphere_depths(params, model: DepthModel) -> np.ndarray:
    """Depths along the rays that carry depth of the sphere tangent at the axis point q0 w to the plane of
    (q0, qx, qy), curvature kappa (centre at that point + n / kappa; kappa = 0: the plane itself), params
    (q0, qx, qy, kappa): the root t of kappa |e + t w|^2 = 2 n.(e + t w), e = X0 - q0 w, continuous in kappa."""
    q0, qx, qy, kappa = (float(v) for v in params)
    n = _unit_normal(qx, qy, model.w_axis)
    w = np.column_stack([model.w, np.ones(len(model.w))])
    e = np.column_stack([model.X0, np.zeros(len(model.X0))]) - q0 * model.w_axis
    a = kappa * np.sum(w * w, axis=1)
    b = kappa * np.sum(e * w, axis=1) - w @ n
    c = kappa * np.sum(e * e, axis=1) - 2.0 * (e @ n)
    return c / (-b + np.sqrt(np.maximum(b * b - a * c, 0.0)))


def sphere_fit(Z: np.ndarray, model: DepthModel, start) -> np.ndarray:
    """(q0, qx, qy, kappa) of the exact sphere (:func:`sphere_depths`) fitted to the depths Z by scipy's
    Levenberg-Marquardt, started from ``start`` (the paraboloid's); needs a layout that sees curvature."""
    if not model.curvature:
        raise ConfigError("features depths: this layout cannot see curvature (its lasers are on one circle)")
    fit = least_squares(lambda p: sphere_depths(p, model) - Z, np.asarray(start, float), method="lm", xtol=1e-14)
    return fit.x


def kappa_std(model: DepthModel, Z: np.ndarray, sigma_px: float, f_px: float, frames: int = 1) -> float:
    """First-order std of kappa (1/m) from the mean of ``frames`` images with Gaussian pixel noise ``sigma_px`` at
    focal length ``f_px``, depths Z (n,): dZ_i = -Z_i^2 / |X0_i| sigma / f through kappa's row of M4^+ (the std of
    the radius is this times R^2); needs a layout that sees curvature."""
    if model.P4 is None:
        raise ConfigError("features depths: this layout cannot see curvature (its lasers are on one circle)")
    g = model.P4[3] * np.asarray(Z, float) ** 2 / np.linalg.norm(model.X0, axis=1)
    return float(sigma_px / f_px * np.linalg.norm(g) / math.sqrt(frames))


def _radius(kappa: float) -> float:
    """1 / kappa, or inf for kappa = 0."""
    return math.inf if kappa == 0.0 else 1.0 / kappa


@register_feature_set
class DepthFeatures(FeatureSet):
    """s = (q0, qx, qy) = M^+ Z, the plane (or the axis point and slopes of a curved surface) from the spots'
    depths along any layout of parallel lasers (see the module docstring)."""

    name = "depths"
    label = "s = (q0, qx, qy) (depths)"
    symbol = "(q0, qx, qy)"
    layouts = "parallel"
    batched = True

    def check_layout(self, cross: LaserCross) -> None:
        """FeatureSet.check_layout (parallel lasers), and ConfigError unless three lasers off the camera centre have
        non-collinear reference points."""
        super().check_layout(cross)
        depth_model(*cross.rays_C())

    @staticmethod
    def rays(ctx: FeatureContext) -> Sensor:
        """The sensor whose rays the depths are measured along: ``ctx.sensor``, or for the paper's ideal model (a
        four-laser sensor whose lines the feature side does not know, ``plane_from_lines`` False) the cross of
        baseline L along the optical axis (Table 1)."""
        sensor = ctx.sensor
        if ctx.paper_cross and not sensor.plane_from_lines:
            return Sensor.ideal_cross(ctx.L)
        return sensor

    def model(self, ctx: FeatureContext) -> DepthModel:
        """The DepthModel of :meth:`rays` (computed once per sensor, kept in ``ctx.constants``)."""
        sensor = self.rays(ctx)
        cached = ctx.constants.get("depths")
        if cached is None or cached[0] is not sensor:
            cached = (sensor, depth_model(sensor.p_CO, sensor.u_C))
            ctx.constants["depths"] = cached
        return cached[1]

    def prepare(self, ctx: FeatureContext) -> FeatureContext:
        """The sensor's DepthModel into ``ctx.constants``."""
        self.model(ctx)
        return ctx

    def _depths(self, x, ctx: FeatureContext):
        """(model, Z, x as (N, 2)) of one image; ServoTermination("singular_features") for a spot at its vanishing point."""
        model = self.model(ctx)
        x = np.asarray(x).reshape(-1, 2)
        if len(x) != model.n_lasers:
            raise ConfigError(f"features {self.name}: {len(x)} image points for a sensor of {model.n_lasers} lasers")
        Z, rho = spot_depths(x, model)
        _check_depths(rho)
        return model, Z, x

    def value(self, x, ctx):
        """(q0, qx, qy) = M^+ Z of the depths along the rays."""
        model, Z, _ = self._depths(x, ctx)
        return model.P @ Z

    def value_batch(self, x, ctx):
        """M^+ Z for M images x (M, N, 2); singular where a spot is at its vanishing point (|1/Z| <= SINGULAR_EPS)."""
        model = self.model(ctx)
        x = np.asarray(x, float).reshape(-1, model.n_lasers, 2)
        Z, rho = spot_depths(x, model)
        singular = ~np.all(np.abs(rho) > SINGULAR_EPS, axis=-1)
        return np.where(singular[:, None], 0.0, Z) @ model.P.T, singular

    def jacobian(self, x, ctx):
        """ds/dx (3 x 2N): dZ_i/dx_i = -Z_i^2 X0_i / |X0_i|^2, through M^+; zero columns for lasers without depth."""
        model, Z, x = self._depths(x, ctx)
        return _depth_jacobian(Z, model, 0.0 * x[0, 0])

    def jacobians_at_goal(self, batch: GoalBatch) -> tuple[np.ndarray, dict]:
        """Batched: the batch's one model, ds/dx of every x* at once; the per-sensor message where one is singular."""
        M, N = np.shape(batch.x_star)[:2]
        J = np.full((M, 3, 2 * N), np.nan)
        idx = np.flatnonzero(batch.ok)
        if not idx.size:
            return J, {}
        ctx = self.prepare(batch.context(int(idx[0])))
        model = self.model(ctx)
        Z, rho = spot_depths(np.asarray(batch.x_star, float)[idx], model)
        bad = ~np.all(np.abs(rho) > SINGULAR_EPS, axis=-1)
        J[idx[~bad]] = _depth_jacobian(Z[~bad], model)
        errors = {}
        for i in idx[bad]:
            try:
                self.value(batch.x_star[i], self.prepare(batch.context(int(i))))
            except ServoTermination as exc:
                errors[int(i)] = str(exc)
        return J, errors

    def interaction_model(self, n_C, D, ctx):
        """ds/dx L_x at the plane (n_C, D) with the spots of the rays of :meth:`rays` (eqs. 18-20 composed)."""
        sensor = self.rays(ctx)
        p_CO, u_C = sensor.p_CO, sensor.u_C
        p_CS = intersect_plane(n_C, D, p_CO, u_C)
        x = p_CS[:, :2] / p_CS[:, 2:3]
        return self.jacobian(x, ctx) @ spots_interaction(reference_points_X0(p_CO, u_C), p_CS, n_C)

    def estimate_plane(self, x, s, e, ctx):
        """The plane of the `current` law from the task error, like eqs. 122-124: q^ = e + q*, q* = (Z*, 0, 0) the
        features of the desired plane, inverted (q = -(D, A, B) / (n.w)): the desired plane at e = 0, whatever the
        true sensor."""
        return plane_of_features(e[0] + ctx.Z_star, e[1], e[2], self.model(ctx).w_axis)

    def translation_region(self, tx, ty, L):
        """For the paper's cross and its ideal model, the decoupled set's square |t_x|, |t_y| < L (eqs. 161, 167):
        beyond, a laser of the translated cross images across the optical axis and is read at a negative depth."""
        return DecoupledFeatures().translation_region(tx, ty, L)

    def region_radius(self, angle, L):
        """Distance to the square's edge along ``angle``."""
        return DecoupledFeatures().region_radius(angle, L)

    def observed_surface(self, x, ctx: FeatureContext, exact_sphere: bool = True) -> dict:
        """What the set observes at image x: ``axis_depth`` q0 (m), unit ``normal`` n_C of the plane (q0, qx, qy),
        ``curvature_observable``, ``curvature`` kappa (1/m, 0 without curvature), ``radius`` 1/kappa of the
        paraboloid (m, inf: flat or not observable), and ``sphere_radius`` of the exact sphere (m; None unless
        observable and ``exact_sphere``)."""
        model, Z, _ = self._depths(np.asarray(x, float), ctx)
        q = model.P4 @ Z if model.curvature else np.append(model.P @ Z, 0.0)
        out = {
            "axis_depth": float(q[0]),
            "normal": [float(v) for v in _unit_normal(q[1], q[2], model.w_axis)],
            "curvature_observable": model.curvature,
            "curvature": float(q[3]),
            "radius": _radius(float(q[3])),
            "sphere_radius": None,
        }
        if model.curvature and exact_sphere:
            out["sphere_radius"] = _radius(float(sphere_fit(Z, model, q)[3]))
        return out
