"""Estimate the laser lines from observations.

1. Back-project each pixel with the intrinsics and intersect its ray with its view's plane.
2. Fit each laser's line to its 3-D spots by total least squares (centroid and principal direction).
3. Refine every parameter of the model (``cross``: roll, pitch, yaw, t_x, t_y, L; ``lines``: per laser the point
   (X0, Y0) on Z_C = 0 and the slopes (a, b) of its direction (a, b, 1)) by non-linear least squares on the pixel
   reprojection error (scipy.optimize.least_squares, trust-region reflective) with the ``soft_l1`` robust loss
   scaled to the noise; reject the observations whose reprojection error exceeds ``outlier_sigma`` times the
   robust noise estimate; refit the kept ones with the plain quadratic loss.
4. Standard errors: covariance s^2 (J^T J)^-1 of the final fit, s^2 the residual variance per pixel coordinate
   (2m - n degrees of freedom); for ``cross`` also propagated to the line parameters.

The translation of a cross along its lasers does not change the lines, so it is not observable: the gauge keeps
t_z at the scenario's value (``gauge_z``, the nominal cross's Z offset) and the cross origin moves along u.
"""

import dataclasses as dc
import math

import numpy as np
from pydrake.math import RollPitchYaw, RotationMatrix
from scipy.optimize import least_squares

from ..camera import project
from ..choices import SENSOR_PARAMETRISATIONS, check_choice
from ..config import Intrinsics, LaserCross
from ..config.sensor import CalibrationFit, ParameterEstimate, RejectedObservation, SensorFile, lines_from_rays
from ..errors import ConfigError
from ..geometry import laser_rays_C, points_at_depth, reference_points_X0
from ..sensor import Sensor
from .observations import Observations, back_project, check_observations, spots_on_planes

#: Default rejection threshold, in robust standard deviations of the 2-D reprojection error.
OUTLIER_SIGMA = 5.0
#: Reprojection errors below this (px) are never rejected (noise-free data).
OUTLIER_FLOOR_PX = 0.01
#: Smallest singular value of J relative to the largest: below, the parameters are not determined.
RANK_TOL = 1e-10
#: Residual (px) given to a ray that misses its plane during the iterations.
MISS_PX = 1e3

CROSS_NAMES = ("roll", "pitch", "yaw", "tx", "ty", "baseline")
LINE_NAMES = tuple(f"laser{k}.{q}" for k in range(1, 5) for q in ("X0", "Y0", "a", "b"))


def rays_from_theta(model: str, theta: np.ndarray, gauge_z: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """(p_CO, u_C) of a parameter vector: ``cross`` (roll, pitch, yaw rad, t_x, t_y m, L m; t_z = gauge_z, eqs.
    202-203) or ``lines`` (per laser X0, Y0, a, b: the line (X0, Y0, 0) + mu (a, b, 1))."""
    theta = np.asarray(theta, float)
    if model == "cross":
        R_CL = RotationMatrix(RollPitchYaw(theta[:3])).matrix()
        return laser_rays_C(theta[5], R_CL, np.array([theta[3], theta[4], gauge_z]))
    q = theta.reshape(4, 4)
    return np.column_stack([q[:, 0], q[:, 1], np.zeros(4)]), np.column_stack([q[:, 2], q[:, 3], np.ones(4)])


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


def reprojection_residuals(
    theta: np.ndarray, model: str, obs: Observations, intr: Intrinsics, gauge_z: float = 0.0
) -> np.ndarray:
    """Predicted minus observed pixels, (u, v) of every row (2m,); rays that miss their plane get MISS_PX."""
    p, u = rays_from_theta(model, theta, gauge_z)
    P, ok = spots_on_planes(p[obs.laser - 1], u[obs.laser - 1], obs.n, obs.d)
    P[~ok] = np.array([0.0, 0.0, 1.0])
    r = project(intr, P) - obs.uv
    r[~ok] = MISS_PX
    return r.reshape(-1)


def initial_lines(obs: Observations, intr: Intrinsics) -> np.ndarray:
    """``lines`` parameters from the total-least-squares line through each laser's back-projected spots."""
    P = back_project(obs, intr)
    theta = np.zeros((4, 4))
    for k in range(1, 5):
        Q = P[obs.laser == k]
        c = Q.mean(axis=0)
        u = np.linalg.svd(Q - c)[2][0]
        if u[2] < 0:
            u = -u
        if u[2] < 1e-3:
            raise ConfigError(f"observations: the spots of laser {k} fit a line parallel to the image plane")
        theta[k - 1] = line_theta(c[None], u[None])
    return theta.reshape(16)


def cross_from_lines(theta_lines: np.ndarray, gauge_z: float) -> np.ndarray:
    """``cross`` parameters closest to four lines: common direction the mean one, L and the axes from the spots
    on the plane through the camera centre orthogonal to it."""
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

    @property
    def standard_errors(self) -> np.ndarray:
        """Standard errors of ``theta`` (rad, m; the square roots of the covariance's diagonal)."""
        return np.sqrt(np.diag(self.cov))

    @property
    def line_standard_errors(self) -> np.ndarray:
        """Standard errors of the 16 line parameters (X0, Y0 in m; slopes a, b)."""
        return np.sqrt(np.diag(self.line_cov))

    def sensor(self) -> Sensor:
        """The estimated model for the servo loop (rays in the camera frame, the intrinsics used)."""
        p, u = rays_from_theta(self.model, self.theta, self.gauge_z)
        return Sensor(self.intrinsics, p, u, self.theta[5] if self.model == "cross" else None, "calibrated")

    def cross(self) -> LaserCross | None:
        """The estimated cross (model ``cross``) in the gauge t_z = gauge_z."""
        if self.model != "cross":
            return None
        th = self.theta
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
            for n, v, se in zip(LINE_NAMES, self.line_theta, self.line_standard_errors)
        ]

    def sensor_file(self) -> SensorFile:
        """The YAML model (lines always, the cross for ``cross``) with the fit report."""
        m = self.sensor()
        note = (
            f"cross translation along the lasers is not observable: t_z fixed at {self.gauge_z:g} m"
            if self.model == "cross"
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
        )
        return SensorFile(self.model, dc.replace(self.intrinsics), self.cross(), lines_from_rays(m.p_CO, m.u_C), fit)

    def to_json(self) -> dict:
        """``rms_px``, ``lines`` ({laser, point, direction}), for ``cross`` ``translation`` (m) and ``rpy_deg``
        (Drake RollPitchYaw), standard errors, the noise estimate and the rejected observations."""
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
        return out


def _solve(model, theta0, obs, intr, gauge_z, loss, f_scale):
    """scipy least_squares (trust-region reflective, 3-point Jacobian) on the reprojection residuals."""
    return least_squares(
        reprojection_residuals,
        theta0,
        args=(model, obs, intr, gauge_z),
        jac="3-point",
        method="trf",
        loss=loss,
        f_scale=f_scale,
        x_scale="jac",
        ftol=1e-12,
        xtol=1e-12,
        gtol=1e-12,
        max_nfev=200 * len(theta0),
    )


def calibrate(
    obs: Observations,
    intr: Intrinsics,
    model: str = "cross",
    gauge_z: float = 0.0,
    outlier_sigma: float = OUTLIER_SIGMA,
    image_bounds: bool = True,
) -> CalibrationResult:
    """Estimate the sensor model ``model`` from the observations (module docstring); ConfigError if degenerate
    (observations.check_observations; ``image_bounds=False`` accepts pixels outside the image)."""
    check_choice(model, SENSOR_PARAMETRISATIONS, "model")
    if not (math.isfinite(outlier_sigma) and outlier_sigma >= 2.0):
        raise ConfigError(f"outlier_sigma: must be >= 2 (robust standard deviations), got {outlier_sigma}")
    intr.validate("scenario.intrinsics")
    check_observations(obs, intr, image_bounds=image_bounds)
    n_par = 6 if model == "cross" else 16
    if 2 * len(obs) <= n_par:
        raise ConfigError(f"observations: {len(obs)} spots give {2 * len(obs)} equations for {n_par} parameters")
    theta_l = initial_lines(obs, intr)
    theta0 = theta_l if model == "lines" else cross_from_lines(theta_l, gauge_z)
    r0 = reprojection_residuals(theta0, model, obs, intr, gauge_z)
    f_scale = max(1.4826 * float(np.median(np.abs(r0))), 1e-3)
    robust = _solve(model, theta0, obs, intr, gauge_z, "soft_l1", f_scale)
    rho = np.linalg.norm(robust.fun.reshape(-1, 2), axis=1)
    sigma_robust = math.sqrt(float(np.median(rho**2)) / (2.0 * math.log(2.0)))  # median of chi2(2) = 2 ln 2
    keep = rho <= max(outlier_sigma * sigma_robust, OUTLIER_FLOOR_PX)
    rejected = [RejectedObservation(int(obs.view[i]), int(obs.laser[i]), float(rho[i])) for i in np.nonzero(~keep)[0]]
    kept = obs.subset(keep)
    if len(rejected):
        try:
            check_observations(kept, intr, image_bounds=image_bounds)
        except ConfigError as exc:
            raise ConfigError(f"{exc} (after rejecting {len(rejected)} outlier observation(s))") from None
    final = _solve(model, robust.x, kept, intr, gauge_z, "linear", 1.0)
    J, r = final.jac, final.fun
    dof = len(r) - n_par
    if dof <= 0:
        raise ConfigError(f"observations: {len(kept)} kept spots leave no degree of freedom for {n_par} parameters")
    U, s, Vt = np.linalg.svd(J, full_matrices=False)
    names = CROSS_NAMES if model == "cross" else LINE_NAMES
    if s[-1] <= RANK_TOL * s[0]:
        worst = np.argsort(-np.abs(Vt[-1]))[:3]
        raise ConfigError(
            "observations: the parameters are not determined (Jacobian rank deficient; least-determined "
            f"combination of {', '.join(names[i] for i in worst)}); add views at other depths and tilts"
        )
    s2 = float(r @ r) / dof
    cov = s2 * (Vt.T / s**2) @ Vt
    theta = final.x
    if model == "cross":
        Jl = _line_jacobian(theta, gauge_z)
        lt, lcov = line_theta(*rays_from_theta("cross", theta, gauge_z)), Jl @ cov @ Jl.T
    else:
        lt, lcov = theta.copy(), cov
    rho_k = np.linalg.norm(r.reshape(-1, 2), axis=1)
    return CalibrationResult(
        model,
        theta,
        cov,
        names,
        lt,
        lcov,
        float(gauge_z),
        dc.replace(intr),
        float(np.sqrt(np.mean(rho_k**2))),
        math.sqrt(s2),
        len(kept.views()),
        len(kept),
        rejected,
    )


def _line_jacobian(theta: np.ndarray, gauge_z: float, h: float = 1e-7) -> np.ndarray:
    """d line_theta / d cross theta (16 x 6), central differences."""
    J = np.zeros((16, 6))
    for j in range(6):
        dp, dm = theta.copy(), theta.copy()
        dp[j] += h
        dm[j] -= h
        J[:, j] = (
            line_theta(*rays_from_theta("cross", dp, gauge_z)) - line_theta(*rays_from_theta("cross", dm, gauge_z))
        ) / (2 * h)
    return J
