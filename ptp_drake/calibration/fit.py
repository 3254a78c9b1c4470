"""Estimate the laser lines from observations.

1. Back-project each pixel with the intrinsics and intersect its ray with its view's plane.
2. Fit each laser's line to its 3-D spots robustly (matching.robust_line: least median of squares over pairs of
   spots, then total least squares on the inliers; memory linear in the rows).
3. Re-assign each view's spots to the lasers by the best permutation against the current lines
   (matching.relabel_views): a spot written under the wrong laser is moved to the laser it fits, and reported.
4. Refine every parameter of the model (``cross``: roll, pitch, yaw, t_x, t_y, L; ``lines``: per laser the point
   (X0, Y0) on Z_C = 0 and the slopes (a, b) of its direction (a, b, 1), each laser its own problem) by non-linear
   least squares on the pixel reprojection error (scipy.optimize.least_squares, trust-region reflective, the
   analytic Jacobian) with the ``soft_l1`` robust loss scaled to the robust noise estimate; steps 3-4 repeat until
   the labels no longer change; reject the observations whose reprojection error exceeds ``outlier_sigma`` times
   the robust noise estimate; refit the kept ones with the plain quadratic loss.
5. Canonical form (``cross``): the parametrisation's symmetries (L -> -L with R_CL -> R_CL Rz(pi), the second
   roll-pitch-yaw solution, angles modulo 2 pi) are removed, so L > 0 and the angles are Drake's RollPitchYaw.
6. Standard errors: covariance s^2 (J^T J)^-1 of the final fit (thin SVD of J), s^2 the residual variance per pixel
   coordinate (2m - n degrees of freedom); for ``cross`` also propagated to the line parameters; per line, the
   1-sigma position at Z* and direction. Refused with the reason: a line not determined (too few views, no
   redundancy, rank-deficient Jacobian) or whose position uncertainty at Z* exceeds ``max_line_se_m``.

The translation of a cross along its lasers does not change the lines, so it is not observable: the gauge keeps
t_z at the scenario's value (``gauge_z``, the nominal cross's Z offset) and the cross origin moves along u.

Any laser layout (``layout``, N lasers): ``lines`` is N lines; ``cross`` is the layout's mount pose C M_L, its
geometry known (roll, pitch, yaw, t_x, t_y, and t_z unless the lasers are parallel, when it is the gauge).
"""

import dataclasses as dc
import math

import numpy as np
from pydrake.math import RollPitchYaw, RollPitchYaw_, RotationMatrix, RotationMatrix_
from scipy.optimize import least_squares

from ..camera import project
from ..choices import SENSOR_PARAMETRISATIONS, check_choice
from ..config import Intrinsics, LaserCross, LaserLayout
from ..config.sensor import (
    CalibrationFit,
    LineUncertainty,
    ParameterEstimate,
    RejectedObservation,
    RelabelledObservation,
    SensorFile,
    lines_from_rays,
)
from ..errors import ConfigError
from ..geometry import laser_rays_C, points_at_depth, reference_points_X0
from ..scalar import AutoDiffXd, is_symbolic, jacobian
from ..sensor import Sensor
from .matching import Relabelled, predicted_pixels, relabel_views, robust_line
from .observations import Observations, back_project, check_observations, spots_on_planes

#: Default rejection threshold, in robust standard deviations of the 2-D reprojection error.
OUTLIER_SIGMA = 5.0
#: Reprojection errors below this (px) are never rejected (noise-free data).
OUTLIER_FLOOR_PX = 0.01
#: Smallest singular value of J relative to the largest: below, the parameters are not determined.
RANK_TOL = 1e-10
#: Residual (px) given to a ray that misses its plane during the iterations.
MISS_PX = 1e3
#: Default bound on each line's 1-sigma position at Z* (m): a line less determined than this is refused.
MAX_LINE_SE_M = 0.5e-3
#: Fewest views per laser: ``cross`` ties the lines together (2 suffice); a ``lines`` line has 4 parameters, so
#: 2 views fit it exactly with nothing left to detect a wrong spot: 3.
MIN_VIEWS = {"cross": 2, "lines": 3}
#: Above this many rows the quadratic refinement and the covariance use the normal equations, accumulated over
#: chunks of CHUNK_ROWS rows (no 2m x n Jacobian in memory).
LARGE_ROWS = 100_000
CHUNK_ROWS = 50_000
#: With the normal equations: smallest singular value of the Jacobi-scaled J relative to the largest.
RANK_TOL_NORMAL = 1e-7
#: Consensus rounds of a larger file run on this many views first (_robust_fit).
ROBUST_SAMPLE_VIEWS = 2500
#: A block with this many rows per parameter has leverages below 1 % and is not standardized.
LEVERAGE_ROWS = 50
#: Leverage above this: the row's residual carries no information (a line through exactly its spots).
MAX_LEVERAGE = 0.99
#: Relabel-and-refit rounds (each stops early when no label changes).
MAX_ROUNDS = 4

CROSS_NAMES = ("roll", "pitch", "yaw", "tx", "ty", "baseline")
LINE_NAMES = tuple(f"laser{k}.{q}" for k in range(1, 5) for q in ("X0", "Y0", "a", "b"))
#: ``layout`` below: None, the paper's cross; or (p_LO, u_L), N x 3 each, a layout's lasers in L (LaserLayout.p_LO,
#: u_L), whose ``cross`` model is the mount pose C M_L alone (the layout known): roll, pitch, yaw, t_x, t_y and, when
#: the lasers are not parallel, t_z (parallel lasers: t_z is the gauge, as for the cross).


def line_names(n: int) -> tuple[str, ...]:
    """Names of the 4n ``lines`` parameters of n lasers (LINE_NAMES for four)."""
    return LINE_NAMES if n == 4 else tuple(f"laser{k}.{q}" for k in range(1, n + 1) for q in ("X0", "Y0", "a", "b"))


def layout_is_parallel(layout) -> bool:
    """True when the lasers (p_LO, u_L) of a layout share one direction (t_z along them is not observable)."""
    u = np.asarray(layout[1], float)
    return bool(np.all(np.linalg.norm(np.cross(u, u[0]), axis=1) <= 1e-9))


def cross_names(layout=None) -> tuple[str, ...]:
    """Names of the ``cross`` parameters: CROSS_NAMES for the paper's cross, the mount pose for a layout."""
    if layout is None:
        return CROSS_NAMES
    return CROSS_NAMES[:5] if layout_is_parallel(layout) else (*CROSS_NAMES[:5], "tz")


def n_lasers_of(model: str, theta: np.ndarray, layout=None) -> int:
    """N, the lasers a parameter vector describes (``lines``: 4 parameters each)."""
    if model == "lines":
        return len(theta) // 4
    return 4 if layout is None else len(layout[0])


def rays_from_theta(model: str, theta: np.ndarray, gauge_z: float = 0.0, layout=None) -> tuple[np.ndarray, np.ndarray]:
    """(p_CO, u_C) of a parameter vector: ``cross`` (roll, pitch, yaw rad, t_x, t_y m, L m; t_z = gauge_z, eqs.
    202-203; with a ``layout``, its lasers at the pose (roll, pitch, yaw, t_x, t_y[, t_z])) or ``lines`` (per laser
    X0, Y0, a, b: the line (X0, Y0, 0) + mu (a, b, 1), any number of lasers); float or AutoDiffXd."""
    sym = is_symbolic(theta)
    theta = np.asarray(theta, dtype=object if sym else float)
    if model == "cross":
        T = AutoDiffXd if sym else float
        R_CL = (RotationMatrix_[T] if sym else RotationMatrix)((RollPitchYaw_[T] if sym else RollPitchYaw)(theta[:3]))
        if layout is None:
            p_CL = np.array([theta[3], theta[4], T(gauge_z)], dtype=object if sym else float)
            return laser_rays_C(theta[5], R_CL.matrix(), p_CL)
        t_z = theta[5] if len(theta) == 6 else T(gauge_z)
        p_CL = np.array([theta[3], theta[4], t_z], dtype=object if sym else float)
        return laser_rays_C(0.0, R_CL.matrix(), p_CL, layout=layout)
    q = theta.reshape(-1, 4)
    n = len(q)
    zero, one = (AutoDiffXd(0.0), AutoDiffXd(1.0)) if sym else (0.0, 1.0)
    col = np.full(n, zero, dtype=object) if sym else np.zeros(n)
    ones = np.full(n, one, dtype=object) if sym else np.ones(n)
    return np.column_stack([q[:, 0], q[:, 1], col]), np.column_stack([q[:, 2], q[:, 3], ones])


def ray_jacobians(model: str, theta: np.ndarray, gauge_z: float = 0.0, layout=None) -> tuple[np.ndarray, np.ndarray]:
    """d p_CO / d theta and d u_C / d theta, (N, 3, n) each (AutoDiffXd of rays_from_theta)."""
    n, N = len(theta), n_lasers_of(model, theta, layout)
    G = jacobian(lambda th: np.concatenate([a.reshape(-1) for a in rays_from_theta(model, th, gauge_z, layout)]), theta)
    return G[: 3 * N].reshape(N, 3, n), G[3 * N :].reshape(N, 3, n)


def line_theta(p_CO: np.ndarray, u_C: np.ndarray) -> np.ndarray:
    """The ``lines`` parameters (X0, Y0, a, b) of each ray, flattened (16 for four lasers) (eq. 206 for the point on Z_C = 0)."""
    u = np.asarray(u_C, float)
    a, b = u[:, 0] / u[:, 2], u[:, 1] / u[:, 2]
    X0 = reference_points_X0(np.asarray(p_CO, float), u)
    return np.column_stack([X0[:, 0], X0[:, 1], a, b]).reshape(-1)


def cross_theta(cross: LaserCross) -> np.ndarray:
    """The ``cross`` parameters of a LaserCross with parallel lasers, t moved along u to t_z = its own t_z."""
    return np.concatenate([np.radians(cross.rpy_deg), cross.translation[:2], [cross.baseline]])


def cross_theta_in_gauge(cross: LaserCross, gauge_z: float) -> np.ndarray:
    """``cross`` parameters of the same lines with the origin moved along the lasers to t_z = gauge_z."""
    theta = cross_theta(cross)
    u = cross.X_CL().rotation().matrix()[:, 2]
    t = np.asarray(cross.translation, float)
    t = points_at_depth(t, u, gauge_z)
    theta[3:5] = t[:2]
    return theta


def canonical_cross_theta(theta: np.ndarray, layout=None) -> np.ndarray:
    """The canonical ``cross`` parameters of the same four labelled lines: L > 0 (L -> -L with R_CL -> R_CL Rz(pi)
    maps every laser onto itself, eqs. 202-203) and Drake's RollPitchYaw of R_CL (pitch in [-90, 90] deg, roll and
    yaw in [-180, 180]: the second roll-pitch-yaw solution and the 2 pi periods removed). The translation (in the
    gauge) is unchanged. ConfigError if the lasers point away from the camera (u_z <= 0: no labelled cross with
    u_z > 0 has these lines). With a ``layout`` (no baseline) only the angles are made canonical."""
    theta = np.asarray(theta, float).copy()
    R = RotationMatrix(RollPitchYaw(theta[:3])).matrix()
    if layout is not None:
        theta[:3] = RollPitchYaw(RotationMatrix(R)).vector()
        return theta
    if theta[5] < 0:
        R, theta[5] = R @ np.diag([-1.0, -1.0, 1.0]), -theta[5]
    if R[2, 2] <= 0:
        raise ConfigError(f"cross: the fitted lasers point away from the camera (u_z = {R[2, 2]:.3g})")
    theta[:3] = RollPitchYaw(RotationMatrix(R)).vector()
    return theta


def _point_jacobian(intr: Intrinsics, P: np.ndarray, n: np.ndarray, u: np.ndarray) -> np.ndarray:
    """(m, 2, 3) d pixel / d p of the spot P = p + mu u on the plane n.X + d = 0 (eqs. 20, 64-65); d pixel / d u
    is mu times it."""
    X, Y, Z = P[:, 0], P[:, 1], P[:, 2]
    D = np.zeros((len(P), 2, 3))
    D[:, 0, 0], D[:, 0, 2] = intr.fku / Z, -intr.fku * X / Z**2
    D[:, 1, 1], D[:, 1, 2] = intr.fkv / Z, -intr.fkv * Y / Z**2
    w = np.sum(n * u, axis=1)
    # dP/dp = I - u n^T / (n.u)
    Du = D[:, :, 0] * u[:, 0:1] + D[:, :, 1] * u[:, 1:2] + D[:, :, 2] * u[:, 2:3]
    return D - Du[:, :, None] * (n / w[:, None])[:, None, :]


def reprojection_residuals(
    theta: np.ndarray, model: str, obs: Observations, intr: Intrinsics, gauge_z: float = 0.0, layout=None
) -> np.ndarray:
    """Predicted minus observed pixels, (u, v) of every row (2m,); rays that miss their plane get MISS_PX."""
    p, u = rays_from_theta(model, theta, gauge_z, layout)
    P, ok = spots_on_planes(p[obs.laser - 1], u[obs.laser - 1], obs.n, obs.d)
    P[~ok] = np.array([0.0, 0.0, 1.0])
    r = project(intr, P) - obs.uv
    r[~ok] = MISS_PX
    return r.reshape(-1)


def reprojection_jacobian(
    theta: np.ndarray, model: str, obs: Observations, intr: Intrinsics, gauge_z: float = 0.0, layout=None
) -> np.ndarray:
    """(2m, n) d reprojection_residuals / d theta, analytic (zero on the rows whose ray misses its plane)."""
    p, u = rays_from_theta(model, theta, gauge_z, layout)
    Gp, Gu = ray_jacobians(model, theta, gauge_z, layout)
    J = np.zeros((len(obs), 2, len(theta)))
    for k in range(n_lasers_of(model, theta, layout)):
        rows = obs.laser == k + 1
        nk, dk = obs.n[rows], obs.d[rows]
        uk = np.broadcast_to(u[k], nk.shape)
        P, ok = spots_on_planes(np.broadcast_to(p[k], nk.shape), uk, nk, dk)
        P[~ok] = [0.0, 0.0, 1.0]
        mu = -(nk @ p[k] + dk) / (nk @ u[k])
        A = _point_jacobian(intr, P, nk, uk)
        # A @ (Gp + mu Gu), written as three broadcasts (a tall (2m x 3) @ (3 x n) product is slow in BLAS)
        Jk = sum(A[:, :, j, None] * (Gp[k][j] + mu[:, None, None] * Gu[k][j]) for j in range(3))
        Jk[~ok] = 0.0
        J[rows] = Jk
    return J.reshape(-1, len(theta))


def initial_lines(obs: Observations, intr: Intrinsics, n_lasers: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """``lines`` parameters from each laser's back-projected spots and the rows the lines agree with
    (matching.robust_line: a wrong spot is outvoted)."""
    P = back_project(obs, intr)
    theta = np.zeros((n_lasers, 4))
    inlier = np.zeros(len(obs), bool)
    for k in range(1, n_lasers + 1):
        rows = obs.laser == k
        c, u, inlier[rows] = robust_line(P[rows])
        if u[2] < 1e-3:
            raise ConfigError(f"observations: the spots of laser {k} fit a line parallel to the image plane")
        theta[k - 1] = line_theta(c[None], u[None])
    return theta.reshape(-1), inlier


def cross_from_lines(theta_lines: np.ndarray, gauge_z: float, layout=None) -> np.ndarray:
    """``cross`` parameters closest to four lines: common direction the mean one, L and the axes from the spots
    on the plane through the camera centre orthogonal to it (a ``layout``: :func:`_pose_from_lines`)."""
    if layout is not None:
        return _pose_from_lines(theta_lines, gauge_z, layout)
    p, u = rays_from_theta("lines", theta_lines)
    u = u / np.linalg.norm(u, axis=1, keepdims=True)
    z = u.mean(axis=0)
    z /= np.linalg.norm(z)
    q = p - ((p @ z) / (u @ z))[:, None] * u  # each line at z . X = 0
    c = q.mean(axis=0)
    L = float(np.mean(np.linalg.norm(q - c, axis=1)))
    x = (q[3] - q[1]) + np.cross(q[0] - q[2], z)  # lasers 4 - 2 along +X_L, (1 - 3) x Z_L = 2L X_L too
    x -= (x @ z) * z
    x /= np.linalg.norm(x)
    R = np.column_stack([x, np.cross(z, x), z])
    rpy = RollPitchYaw(RotationMatrix(R)).vector()
    t = points_at_depth(c, z, gauge_z)
    return np.concatenate([rpy, t[:2], [L]])


def _pose_from_lines(theta_lines: np.ndarray, gauge_z: float, layout) -> np.ndarray:
    """The mount pose (roll, pitch, yaw, t_x, t_y[, t_z]) of a layout (p_LO, u_L) closest to its N fitted lines:
    each line cut by the plane orthogonal to the mean direction (through the camera centre in C, through the origin
    in L), those points and the points one metre further along the lines matched by Kabsch (SVD); t_z moved to
    ``gauge_z`` along the lasers when they are parallel. A start for the refinement, not a fit."""
    p, u = rays_from_theta("lines", theta_lines)
    u = u / np.linalg.norm(u, axis=1, keepdims=True)
    p_L, u_L = (np.asarray(a, float) for a in layout)

    def cut(p, u):
        z = u.mean(axis=0) / np.linalg.norm(u.mean(axis=0))
        return p - ((p @ z) / (u @ z))[:, None] * u, z

    (q_C, z_C), (q_L, _) = cut(p, u), cut(p_L, u_L)
    A, B = np.vstack([q_L, q_L + u_L]), np.vstack([q_C, q_C + u])
    a0, b0 = A.mean(axis=0), B.mean(axis=0)
    U, _, Vt = np.linalg.svd((B - b0).T @ (A - a0))
    R = U @ np.diag([1.0, 1.0, np.linalg.det(U @ Vt)]) @ Vt
    t = b0 - R @ a0
    rpy = RollPitchYaw(RotationMatrix(R)).vector()
    if layout_is_parallel(layout):
        return np.concatenate([rpy, points_at_depth(t, z_C, gauge_z)[:2]])
    return np.concatenate([rpy, t])


@dc.dataclass
class CalibrationResult:
    """Estimated model, covariances, fit quality and rejected observations."""

    model: str
    theta: np.ndarray
    cov: np.ndarray
    names: tuple[str, ...]
    line_theta: np.ndarray
    line_cov: np.ndarray
    gauge_z: float
    intrinsics: Intrinsics
    rms_px: float
    noise_px: float
    n_views: int
    n_observations: int
    rejected: list[RejectedObservation]
    relabelled: list[Relabelled] = dc.field(default_factory=list)
    #: Per laser: the 1-sigma position at Z_C = depth (m) and direction (deg), and the views that fit it.
    line_uncertainty: list[LineUncertainty] = dc.field(default_factory=list)
    #: ``cross`` of a laser layout: the layout (its mount pose was fitted) and the L its LaserCross carries.
    layout: LaserLayout | None = None
    baseline: float = 0.15

    def layout_arrays(self):
        """(p_LO, u_L) of the layout, or None (the paper's cross or ``lines``)."""
        return None if self.layout is None else (self.layout.p_LO(), self.layout.u_L())

    @property
    def standard_errors(self) -> np.ndarray:
        """Standard errors of ``theta`` (rad, m; the square roots of the covariance's diagonal)."""
        return np.sqrt(np.diag(self.cov))

    @property
    def line_standard_errors(self) -> np.ndarray:
        """Standard errors of the 4N line parameters (X0, Y0 in m; slopes a, b)."""
        return np.sqrt(np.diag(self.line_cov))

    def sensor(self) -> Sensor:
        """The estimated model for the servo loop (rays in the camera frame, the intrinsics used)."""
        p, u = rays_from_theta(self.model, self.theta, self.gauge_z, self.layout_arrays())
        L = self.theta[5] if self.model == "cross" and self.layout is None else None
        return Sensor(self.intrinsics, p, u, L, "calibrated")

    def cross(self) -> LaserCross | None:
        """The estimated cross (model ``cross``) in the gauge t_z = gauge_z."""
        if self.model != "cross":
            return None
        th = self.theta
        if self.layout is not None:
            t_z = float(th[5]) if len(th) == 6 else float(self.gauge_z)
            return LaserCross(
                baseline=float(self.baseline),
                translation=[float(th[3]), float(th[4]), t_z],
                rpy_deg=[float(v) for v in np.degrees(th[:3])],
                layout=dc.replace(self.layout),
            )
        return LaserCross(
            baseline=float(th[5]),
            translation=[float(th[3]), float(th[4]), float(self.gauge_z)],
            rpy_deg=[float(v) for v in np.degrees(th[:3])],
        )

    def _parameters(self) -> list[ParameterEstimate]:
        out = []
        for name, v, se in zip(self.names, self.theta, self.standard_errors):
            if self.model == "cross" and name in ("roll", "pitch", "yaw"):
                out.append(ParameterEstimate(name, math.degrees(v), math.degrees(se), "deg"))
            else:
                out.append(ParameterEstimate(name, float(v), float(se), "" if name.endswith((".a", ".b")) else "m"))
        return out

    def _line_parameters(self) -> list[ParameterEstimate]:
        return [
            ParameterEstimate(n, float(v), float(se), "" if n.endswith((".a", ".b")) else "m")
            for n, v, se in zip(line_names(len(self.line_theta) // 4), self.line_theta, self.line_standard_errors)
        ]

    def sensor_file(self) -> SensorFile:
        """The YAML model (lines always, the cross for ``cross``) with the fit report."""
        m = self.sensor()
        note = (
            f"cross translation along the lasers is not observable: t_z fixed at {self.gauge_z:g} m"
            if self.model == "cross" and (self.layout is None or len(self.theta) == 5)  # t_z is the gauge
            else ""
        )
        fit = CalibrationFit(
            float(self.rms_px),
            int(self.n_views),
            int(self.n_observations),
            float(self.noise_px),
            self._parameters(),
            self._line_parameters(),
            list(self.rejected),
            note,
            [RelabelledObservation(**dc.asdict(x)) for x in self.relabelled],
            list(self.line_uncertainty),
        )
        return SensorFile(self.model, dc.replace(self.intrinsics), self.cross(), lines_from_rays(m.p_CO, m.u_C), fit)

    def to_json(self) -> dict:
        """``rms_px``, ``lines`` ({laser, point, direction}), for ``cross`` ``translation`` (m) and ``rpy_deg``
        (Drake RollPitchYaw), standard errors, the per-line uncertainty at Z*, the noise estimate, the rejected
        and the relabelled observations."""
        sf = self.sensor_file()
        out: dict = {"model": self.model, "rms_px": float(self.rms_px)}
        cross, fit = sf.cross, sf.fit
        assert fit is not None
        if cross is not None:
            out.update(
                {
                    "translation": [float(v) for v in cross.translation],
                    "rpy_deg": [float(v) for v in cross.rpy_deg],
                    "baseline": float(cross.baseline),
                    "gauge": fit.note,
                }
            )
        out["lines"] = [dc.asdict(line) for line in sf.lines]
        out["standard_errors"] = {p.name: p.standard_error for p in fit.parameters}
        out["line_standard_errors"] = {p.name: p.standard_error for p in fit.line_parameters}
        out["noise_px"] = float(self.noise_px)
        out["n_views"], out["n_observations"] = int(self.n_views), int(self.n_observations)
        out["rejected"] = [dc.asdict(r) for r in self.rejected]
        out["relabelled"] = [dc.asdict(r) for r in self.relabelled]
        out["line_uncertainty"] = [dc.asdict(u) for u in self.line_uncertainty]
        return out


def _solve(fun, jac, theta0, loss, f_scale):
    """scipy least_squares (trust-region reflective, analytic Jacobian)."""
    return least_squares(
        fun,
        theta0,
        jac=jac,
        method="trf",
        loss=loss,
        f_scale=f_scale,
        x_scale="jac",
        ftol=1e-12,
        xtol=1e-12,
        gtol=1e-12,
        max_nfev=100 * len(theta0),
    )


def _chunks(obs: Observations):
    """The rows in slices of CHUNK_ROWS (views of the arrays, no copy)."""
    for a in range(0, len(obs), CHUNK_ROWS):
        b = slice(a, a + CHUNK_ROWS)
        yield Observations(obs.view[b], obs.n[b], obs.d[b], obs.laser[b], obs.uv[b])


def normal_equations(model, theta, obs, intr, gauge_z, layout) -> tuple[np.ndarray, np.ndarray, float]:
    """(J^T J, J^T r, r^T r) of the reprojection residuals, accumulated over chunks of rows: memory independent
    of the number of rows."""
    n = len(theta)
    G, g, cost = np.zeros((n, n)), np.zeros(n), 0.0
    for sub in _chunks(obs):
        r = reprojection_residuals(theta, model, sub, intr, gauge_z, layout)
        J = reprojection_jacobian(theta, model, sub, intr, gauge_z, layout)
        G += J.T @ J
        g += J.T @ r
        cost += float(r @ r)
    return G, g, cost


def _cost(model, theta, obs, intr, gauge_z, layout) -> float:
    return sum(
        float(np.sum(reprojection_residuals(theta, model, sub, intr, gauge_z, layout) ** 2)) for sub in _chunks(obs)
    )


def _gauss_newton(model, theta, obs, intr, gauge_z, layout, max_iter: int = 30) -> np.ndarray:
    """Quadratic-loss refinement of a large file by Gauss-Newton on the chunked normal equations (Jacobi-scaled,
    the step halved until the cost does not increase); from the sample's solution it converges in 2-4 steps."""
    theta = np.array(theta, float)
    for _ in range(max_iter):
        G, g, cost = normal_equations(model, theta, obs, intr, gauge_z, layout)
        d = np.sqrt(np.diag(G))
        d[d == 0] = 1.0
        step = -np.linalg.lstsq(G / np.outer(d, d), g / d, rcond=None)[0] / d
        t = 1.0
        while t > 1e-4 and _cost(model, theta + t * step, obs, intr, gauge_z, layout) > cost:
            t /= 2.0
        if t <= 1e-4:
            break
        theta = theta + t * step
        if np.all(np.abs(t * step) <= 1e-10 * (1.0 + np.abs(theta))):  # far below the standard errors
            break
    return theta


def _refine(model, theta, obs, intr, gauge_z, layout, loss, f_scale):
    """Refined parameters: ``cross`` one problem (6 parameters for the paper's cross); ``lines`` N problems of 4
    (a laser's residuals depend on its own line only); more than LARGE_ROWS rows with the quadratic loss:
    :func:`_gauss_newton`."""
    if loss == "linear" and len(obs) > LARGE_ROWS:
        return _gauss_newton(model, theta, obs, intr, gauge_z, layout)
    if model == "cross":
        fun = lambda th: reprojection_residuals(th, model, obs, intr, gauge_z, layout)  # noqa: E731
        jac = lambda th: reprojection_jacobian(th, model, obs, intr, gauge_z, layout)  # noqa: E731
        return _solve(fun, jac, theta, loss, f_scale).x
    theta = np.array(theta, float)
    for k in range(len(theta) // 4):
        sub = obs.subset(obs.laser == k + 1)
        block = slice(4 * k, 4 * k + 4)

        def full(th4, theta=theta, block=block):
            t = theta.copy()
            t[block] = th4
            return t

        fun = lambda th4, sub=sub, full=full: reprojection_residuals(full(th4), "lines", sub, intr)  # noqa: E731
        jac = lambda th4, sub=sub, full=full, block=block: reprojection_jacobian(full(th4), "lines", sub, intr)[  # noqa: E731
            :, block
        ]
        theta[block] = _solve(fun, jac, theta[block], loss, f_scale).x
    return theta


def _robust_sigma(rho: np.ndarray) -> float:
    """Robust standard deviation per pixel coordinate of 2-D errors rho: median(rho^2) / (2 ln 2) (chi2(2))."""
    return math.sqrt(float(np.median(rho**2)) / (2.0 * math.log(2.0)))


def _norms(model, theta, obs, intr, gauge_z, layout) -> np.ndarray:
    """2-D reprojection error (px) of each row."""
    return np.linalg.norm(reprojection_residuals(theta, model, obs, intr, gauge_z, layout).reshape(-1, 2), axis=1)


def _blocks(model: str, n_par: int = 16) -> list[slice]:
    """Parameter blocks of the ``n_par`` parameters with their own rows: ``cross`` one, ``lines`` one per laser (J is
    block diagonal)."""
    return [slice(0, n_par)] if model == "cross" else [slice(4 * k, 4 * k + 4) for k in range(n_par // 4)]


def _block_rows(model: str, obs: Observations, k: int) -> np.ndarray:
    return np.ones(len(obs), bool) if model == "cross" else obs.laser == k + 1


def standardized_errors(model, theta, obs, intr, gauge_z, layout, fitted: np.ndarray | None = None) -> np.ndarray:
    """Each row's 2-D error divided by sqrt(1 - h), h its leverage in the fit of the rows ``fitted`` (all by
    default; half the trace of its 2x2 block of the hat matrix J (J^T J)^-1 J^T, from the thin SVD of J): with few
    views per line the fitted residuals are smaller than the noise by that factor, so the outlier test and the
    noise estimate use these. Rows outside ``fitted`` keep their plain error."""
    rho = _norms(model, theta, obs, intr, gauge_z, layout)
    fitted = np.ones(len(obs), bool) if fitted is None else fitted
    h = np.zeros(len(obs))
    for k, b in enumerate(_blocks(model, len(theta))):
        rows = _block_rows(model, obs, k) & fitted
        if np.count_nonzero(rows) >= LEVERAGE_ROWS * (b.stop - b.start):
            continue  # h ~ n / 2m < 1 %: negligible
        J = reprojection_jacobian(theta, model, obs.subset(rows), intr, gauge_z, layout)[:, b]
        U, s, _ = np.linalg.svd(J, full_matrices=False)
        U = U[:, s > RANK_TOL * s[0]]
        h[rows] = np.sum(U.reshape(-1, 2, U.shape[1]) ** 2, axis=(1, 2)) / 2.0
    return rho / np.sqrt(1.0 - np.clip(h, 0.0, MAX_LEVERAGE))


def _noise_sigma(t: np.ndarray, rows: np.ndarray) -> float:
    """Robust noise estimate from the standardized errors of ``rows`` that carry a residual (error above 1e-12 of
    the largest: a line through exactly two spots has none)."""
    v = t[rows]
    v = v[v > 1e-12 * max(float(v.max(initial=0.0)), 1e-300)]
    return _robust_sigma(v) if len(v) else 0.0


def _robust_fit(obs, intr, model, gauge_z, layout, outlier_sigma, theta0):
    """(theta, observations under their final labels, the consensus mask, the relabelled spots): consensus rounds
    (:func:`_rounds`) from the robust lines, or from ``theta0``. A file of more than ROBUST_SAMPLE_VIEWS views runs
    them on that many views (a fixed random sample) and then on every row from the sample's solution, so the
    rounds cost as much as two or three refinements of the whole file."""
    written = obs.laser.copy()
    if theta0 is None:
        views = obs.views()
        sample = None
        if len(views) > ROBUST_SAMPLE_VIEWS:
            chosen = np.random.default_rng(0).choice(views, ROBUST_SAMPLE_VIEWS, replace=False)
            sample = obs.subset(np.isin(obs.view, chosen))
        n_lasers = 4 if layout is None else len(layout[0])
        theta_l, cons = initial_lines(obs if sample is None else sample, intr, n_lasers)
        theta = theta_l if model == "lines" else cross_from_lines(theta_l, gauge_z, layout)
        if sample is None:
            theta, obs, cons = _rounds(obs, intr, model, gauge_z, layout, outlier_sigma, theta, cons)
        else:
            theta = _rounds(sample, intr, model, gauge_z, layout, outlier_sigma, theta, cons)[0]
            theta, obs, cons = _rounds(
                obs, intr, model, gauge_z, layout, outlier_sigma, theta, None, robust_first=False
            )
    else:
        theta, obs, cons = _rounds(obs, intr, model, gauge_z, layout, outlier_sigma, np.asarray(theta0, float), None)
    return theta, obs, cons, _relabel_records(model, theta, obs, written, intr, gauge_z, layout)


def _rounds(obs, intr, model, gauge_z, layout, outlier_sigma, theta, cons, robust_first: bool = True):
    """Relabel each view against the current lines, keep the rows within ``outlier_sigma`` robust standard
    deviations (first round: ``cons``, the robust lines' inliers, if given), refit them (the first round with the
    soft_l1 loss, then quadratic);
    until neither the labels nor the kept rows change (at most MAX_ROUNDS). (theta, obs relabelled, kept rows).
    ``robust_first`` False: every round quadratic (the rounds on a whole file after its sample's solution)."""
    given = cons is not None
    cons = cons if given else np.ones(len(obs), bool)
    for r in range(MAX_ROUNDS):
        t = standardized_errors(model, theta, obs, intr, gauge_z, layout, cons)
        sigma = _noise_sigma(t, cons)
        thr = max(outlier_sigma * sigma, OUTLIER_FLOOR_PX)
        p, u = rays_from_theta(model, theta, gauge_z, layout)
        labels, moved = relabel_views(obs, predicted_pixels(p, u, obs, intr), thr)
        shifted = labels != obs.laser
        obs = dc.replace(obs, laser=labels)
        rho = _norms(model, theta, obs, intr, gauge_z, layout)
        new = (cons | shifted) if (r == 0 and given) else (np.where(shifted, rho, t) <= thr)
        if r > 0 and not moved and np.array_equal(new, cons):
            break
        cons = _enough_views(obs, new, MIN_VIEWS[model], n_lasers_of(model, theta, layout))
        loss = "soft_l1" if r == 0 and robust_first else "linear"  # later: a consensus without gross outliers
        theta = _refine(model, theta, obs.subset(cons), intr, gauge_z, layout, loss, max(sigma, 1e-3))
        if model == "cross":
            theta = canonical_cross_theta(theta, layout)
    return theta, obs, cons


def _enough_views(obs: Observations, keep: np.ndarray, min_views: int, n_lasers: int = 4) -> np.ndarray:
    """``keep`` where it leaves every laser ``min_views`` views, else every row of that laser (the refusal, if
    any, comes after the final rejection)."""
    out = keep.copy()
    for k in range(1, n_lasers + 1):
        rows = obs.laser == k
        if len(np.unique(obs.view[rows & keep])) < min_views:
            out[rows] = True
    return out


def _relabel_records(model, theta, obs, written, intr, gauge_z, layout) -> list[Relabelled]:
    """The spots whose final label differs from the one written, with their errors (px) under both labels."""
    moved = np.flatnonzero(obs.laser != written)
    if not len(moved):
        return []
    sub = obs.subset(moved)
    after = _norms(model, theta, sub, intr, gauge_z, layout)
    before = _norms(model, theta, dc.replace(sub, laser=written[moved]), intr, gauge_z, layout)
    return [
        Relabelled(int(sub.view[j]), int(written[i]), int(sub.laser[j]), float(before[j]), float(after[j]))
        for j, i in enumerate(moved)
    ]


def _parametrisation(model: str, layout: LaserLayout | None) -> tuple[tuple | None, int, tuple[str, ...]]:
    """(layout arrays (p_LO, u_L) or None, N lasers, the parameter names) of a model of a sensor."""
    arrays = None if layout is None else (layout.validate("layout").p_LO(), layout.u_L())
    n = 4 if layout is None else layout.n_lasers
    return arrays, n, (cross_names(arrays) if model == "cross" else line_names(n))


def calibrate(
    obs: Observations,
    intr: Intrinsics,
    model: str = "cross",
    gauge_z: float = 0.0,
    outlier_sigma: float = OUTLIER_SIGMA,
    image_bounds: bool = True,
    depth: float = 0.6,
    max_line_se_m: float = MAX_LINE_SE_M,
    theta0: np.ndarray | None = None,
    layout: LaserLayout | None = None,
    baseline: float = 0.15,
) -> CalibrationResult:
    """Estimate the sensor model ``model`` from the observations (module docstring); ConfigError if degenerate
    (observations.check_observations; ``image_bounds=False`` accepts pixels outside the image) or if a line is
    not determined (fewer than MIN_VIEWS[model] views after the rejections, a rank-deficient Jacobian, a 1-sigma
    position at Z_C = ``depth`` above ``max_line_se_m``). ``theta0``: start the refinement there instead of at
    the robust lines (any equivalent parametrisation: the result is canonical). ``layout``: the sensor's N lasers
    in L (None: the paper's cross); ``lines`` fits N lines, ``cross`` the layout's mount pose C M_L (module
    docstring), its LaserCross carrying ``baseline``."""
    check_choice(model, SENSOR_PARAMETRISATIONS, "model")
    if not (math.isfinite(outlier_sigma) and outlier_sigma >= 2.0):
        raise ConfigError(f"outlier_sigma: must be >= 2 (robust standard deviations), got {outlier_sigma}")
    if not (math.isfinite(max_line_se_m) and max_line_se_m > 0):
        raise ConfigError(f"max_line_se: must be > 0 m, got {max_line_se_m}")
    intr.validate("scenario.intrinsics")
    arrays, n_lasers, names = _parametrisation(model, layout)
    check_observations(obs, intr, MIN_VIEWS[model], image_bounds=image_bounds, n_lasers=n_lasers)
    n_par = len(names)
    if 2 * len(obs) <= n_par:
        raise ConfigError(f"observations: {len(obs)} spots give {2 * len(obs)} equations for {n_par} parameters")
    theta, obs, cons, relabelled = _robust_fit(obs, intr, model, gauge_z, arrays, outlier_sigma, theta0)
    rho = _norms(model, theta, obs, intr, gauge_z, arrays)
    t = standardized_errors(model, theta, obs, intr, gauge_z, arrays, cons)
    keep = t <= max(outlier_sigma * _noise_sigma(t, cons), OUTLIER_FLOOR_PX)
    rejected = [RejectedObservation(int(obs.view[i]), int(obs.laser[i]), float(rho[i])) for i in np.nonzero(~keep)[0]]
    kept = obs.subset(keep)
    if len(rejected):
        try:
            check_observations(kept, intr, MIN_VIEWS[model], image_bounds=image_bounds, n_lasers=n_lasers)
        except ConfigError as exc:
            raise ConfigError(f"{exc} (after rejecting {len(rejected)} outlier observation(s))") from None
    if not (np.array_equal(keep, cons) and len(kept) > LARGE_ROWS):  # else theta is already the quadratic fit
        theta = _refine(model, theta, kept, intr, gauge_z, arrays, "linear", 1.0)
    if model == "cross":
        theta = canonical_cross_theta(theta, arrays)
    cov, s2, rms = _covariance(model, theta, kept, intr, gauge_z, arrays)
    if model == "cross":
        Jl = _line_jacobian(theta, gauge_z, arrays)
        lt, lcov = line_theta(*rays_from_theta("cross", theta, gauge_z, arrays)), Jl @ cov @ Jl.T
    else:
        lt, lcov = theta.copy(), cov
    unc = line_uncertainty(lt, lcov, depth, kept)
    _check_determined(unc, max_line_se_m, kept, intr)
    return CalibrationResult(
        model, theta, cov, names, lt, lcov, float(gauge_z), dc.replace(intr), rms, math.sqrt(s2),
        len(kept.views()), len(kept), rejected, relabelled, unc, dc.replace(layout) if layout else None, baseline,
    )  # fmt: skip


def _covariance(model, theta, obs, intr, gauge_z, layout) -> tuple[np.ndarray, float, float]:
    """(covariance s^2 (J^T J)^-1, s^2, RMS of the 2-D errors) at the solution, from the thin SVD of J (per
    laser for ``lines``, whose J is block diagonal); ConfigError naming the least-determined parameters."""
    r = reprojection_residuals(theta, model, obs, intr, gauge_z, layout)
    n_par = len(theta)
    dof = len(r) - n_par
    if dof <= 0:
        raise ConfigError(f"observations: {len(obs)} kept spots leave no degree of freedom for {n_par} parameters")
    s2 = float(r @ r) / dof
    names = cross_names(layout) if model == "cross" else line_names(n_par // 4)
    cov = np.zeros((n_par, n_par))
    G = normal_equations(model, theta, obs, intr, gauge_z, layout)[0] if len(obs) > LARGE_ROWS else None
    for k, b in enumerate(_blocks(model, n_par)):
        if G is not None:
            cov[b, b] = s2 * _inverse_normal(G[b, b], names[b])
            continue
        J = reprojection_jacobian(theta, model, obs.subset(_block_rows(model, obs, k)), intr, gauge_z, layout)[:, b]
        _, s, Vt = np.linalg.svd(J, full_matrices=False)
        if s[-1] <= RANK_TOL * s[0]:
            worst = np.argsort(-np.abs(Vt[-1]))[:3]
            raise ConfigError(
                "observations: the parameters are not determined (Jacobian rank deficient; least-determined "
                f"combination of {', '.join(names[b][i] for i in worst)}); add views at other depths and tilts"
            )
        cov[b, b] = s2 * (Vt.T / s**2) @ Vt
    return cov, s2, float(np.sqrt(np.mean(np.sum(r.reshape(-1, 2) ** 2, axis=1))))


def _inverse_normal(G: np.ndarray, names: tuple[str, ...]) -> np.ndarray:
    """(J^T J)^-1 from J^T J (Jacobi-scaled eigen-decomposition); ConfigError if J is rank deficient."""
    d = np.sqrt(np.diag(G))
    d[d == 0] = 1.0
    w, V = np.linalg.eigh(G / np.outer(d, d))
    if w[0] <= (RANK_TOL_NORMAL**2) * w[-1]:
        worst = np.argsort(-np.abs(V[:, 0]))[:3]
        raise ConfigError(
            "observations: the parameters are not determined (Jacobian rank deficient; least-determined "
            f"combination of {', '.join(names[i] for i in worst)}); add views at other depths and tilts"
        )
    return ((V / w) @ V.T) / np.outer(d, d)


def line_uncertainty(lt: np.ndarray, lcov: np.ndarray, depth: float, obs: Observations) -> list[LineUncertainty]:
    """Per laser, from the line parameters (X0, Y0, a, b) and their covariance: the 1-sigma position of the
    line's point at Z_C = ``depth`` (m; the largest axis of its 2x2 covariance) and of its direction (deg)."""
    out = []
    for k in range(len(lt) // 4):
        C = lcov[4 * k : 4 * k + 4, 4 * k : 4 * k + 4]
        Jz = np.array([[1.0, 0.0, depth, 0.0], [0.0, 1.0, 0.0, depth]])
        pos = math.sqrt(max(float(np.linalg.eigvalsh(Jz @ C @ Jz.T)[-1]), 0.0))
        v = np.array([lt[4 * k + 2], lt[4 * k + 3], 1.0])
        u = v / np.linalg.norm(v)
        Ju = (np.eye(3) - np.outer(u, u))[:, :2] / np.linalg.norm(v)
        ang = math.sqrt(max(float(np.linalg.eigvalsh(Ju @ C[2:, 2:] @ Ju.T)[-1]), 0.0))
        n_views = len(np.unique(obs.view[obs.laser == k + 1]))
        out.append(LineUncertainty(k + 1, float(depth), pos, math.degrees(ang), n_views))
    return out


def _check_determined(unc: list[LineUncertainty], bound: float, obs: Observations, intr: Intrinsics) -> None:
    """ConfigError for the first line whose 1-sigma position at Z* exceeds ``bound`` (m), with its views' depths."""
    for u in unc:
        if u.position_m > bound:
            Z = back_project(obs.subset(obs.laser == u.laser), intr)[:, 2]
            raise ConfigError(
                f"observations: laser {u.laser}'s line is not determined: its 1-sigma position at Z* = {u.depth:g} m "
                f"is {u.position_m * 1e3:.3g} mm > {bound * 1e3:g} mm (--max-line-se), from {u.n_views} views at "
                f"depths {Z.min():.3g}-{Z.max():.3g} m; add views over a wider range of depths"
            )


def _line_jacobian(theta: np.ndarray, gauge_z: float, layout=None, h: float = 1e-7) -> np.ndarray:
    """d line_theta / d cross theta (4N x n: 16 x 6 for the paper's cross), central differences."""
    n, N = len(theta), n_lasers_of("cross", theta, layout)
    J = np.zeros((4 * N, n))
    for j in range(n):
        dp, dm = theta.copy(), theta.copy()
        dp[j] += h
        dm[j] -= h
        J[:, j] = (
            line_theta(*rays_from_theta("cross", dp, gauge_z, layout))
            - line_theta(*rays_from_theta("cross", dm, gauge_z, layout))
        ) / (2 * h)
    return J
