"""The feature-set interface (ViSP-style), the per-run context and the registry.

A feature set is the project's only extension point for visual features: it knows its value s(x)
from the normalized image points x (N x 2, N lasers), its Jacobian ds/dx, the ideal-model interaction matrix
at a plane (L* at the desired plane, L^ for the `current` law), how to estimate the plane, its label,
its capabilities and the paper's verdicts about it. The controller, the analysis, the maps and the
report ask the feature set, never which set it is. A new feature set is one subclass registered
with :func:`register_feature_set`. All formulas are generic over float and AutoDiffXd.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..config import LaserCross
from ..config.layout import cross_layout
from ..errors import ConfigError, ServoTermination
from ..geometry import intersect_plane, reference_points_X0
from ..interaction import ideal_spots, spots_interaction
from ..plane_fit import fit_plane, fit_plane_global
from ..scalar import value
from ..sensor import Sensor

#: Smallest |coordinate| accepted in a division (decoupled features, eq. 115).
SINGULAR_EPS = 1e-6

#: What a feature set needs of the sensor (FeatureSet.layouts): any N >= 3 lasers, parallel lasers, or the paper's
#: four-laser cross.
LAYOUT_CAPABILITIES = ("any", "parallel", "cross")
#: How close (m, and unit directions) a layout must be to cross_layout(baseline) to be the paper's cross.
CROSS_TOLERANCE = 1e-12


#: A laser whose line meets the camera plane Z_C = 0 closer than this to the centre (m) has a degenerate epipolar
#: line (its spot does not move with depth) and gives no ``points`` feature.
DEGENERATE_EPIPOLAR_M = 1e-9


def epipolar_directions(p_CO: np.ndarray, u_C: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(d (k, 2), used (k,) laser indices): the unit image direction along which each laser's spot moves with depth,
    signed so that its largest-magnitude component is positive, for the lasers whose spot moves.

    The image of the line X0 + mu u (X0 on Z_C = 0, eq. 206) is x = u_xy / u_z + X0_xy / (mu u_z): the line
    through the vanishing point with direction X0_xy; a line through the camera centre (X0_xy = 0) is left out.
    """
    X0 = reference_points_X0(np.asarray(p_CO, float), np.asarray(u_C, float))[:, :2]
    norm = np.linalg.norm(X0, axis=1)
    used = np.flatnonzero(norm > DEGENERATE_EPIPOLAR_M)
    d = X0[used] / norm[used, None]
    big = np.argmax(np.abs(d), axis=1)
    return d * np.sign(d[np.arange(len(used)), big])[:, None], used


def is_paper_cross(cross: LaserCross) -> bool:
    """True when ``cross`` has the paper's four lasers: no ``layout``, or one equal to cross_layout(baseline) to
    CROSS_TOLERANCE (the pose C M_L and the direction errors are the mount's, not the layout's)."""
    if cross.layout is None:
        return True
    want = cross_layout(cross.baseline)
    if cross.layout.n_lasers != want.n_lasers:
        return False
    same_p = np.max(np.abs(cross.layout.p_LO() - want.p_LO())) <= CROSS_TOLERANCE
    return bool(same_p and np.max(np.abs(cross.layout.u_L() - want.u_L())) <= CROSS_TOLERANCE)


def describe_layout(cross: LaserCross) -> str:
    """``this sensor has N lasers, parallel`` (or ``not parallel``, or ``the paper's cross``) for an error line."""
    if is_paper_cross(cross):
        return "this sensor is the paper's four-laser cross"
    parallel = "parallel" if cross.layout is not None and cross.layout.is_parallel() else "not parallel"
    return f"this sensor has {cross.n_lasers} lasers, {parallel}"


@dataclass
class FeatureContext:
    """What a feature set needs besides the current image.

    Attributes:
        L: nominal laser baseline of the ideal model (m).
        Z_star: desired depth (m).
        x_star: desired normalized image points (N x 2), measured with the actual
            sensor and the estimated intrinsics.
        u_prior, prior_weight: laser direction (u_xz, u_yz) identified from the first image and the
            weight of its prior in the plane reconstruction (plane_fit).
        first_image: first image (N x 2); the direction prior is identified on it when first needed.
        constants: per-run constants a feature set derives from x* in :meth:`FeatureSet.prepare`.
        sensor: the estimated sensor (ptp_drake.sensor.Sensor); when its lines are known (``plane_from_lines``)
            the plane is triangulated from them instead of eq. 52. Not given: the paper's ideal model of a
            cross of baseline L (Sensor.ideal_cross), whose plane comes from eq. 52.
        paper_cross: the sensor is the paper's four-laser cross (features.base.is_paper_cross): the interaction
            matrices are those of the ideal model of baseline L (Table 1). False: those of ``sensor``'s rays.
    """

    L: float
    Z_star: float
    x_star: np.ndarray = field(default_factory=lambda: np.zeros((4, 2)))
    u_prior: np.ndarray | None = None
    prior_weight: float = 1e-3
    first_image: np.ndarray | None = None
    constants: dict = field(default_factory=dict)
    sensor: Sensor = None  # type: ignore[assignment]  # set by __post_init__ when not given
    paper_cross: bool = True

    def __post_init__(self):
        if self.sensor is None:
            self.sensor = Sensor.ideal_cross(self.L)

    def direction_prior(self) -> np.ndarray:
        """u_prior, identified once from ``first_image`` (global scan, no prior) if not given."""
        if self.u_prior is None:
            self.u_prior = (
                fit_plane_global(self.first_image, self.x_star, self.Z_star)[3:]
                if self.first_image is not None
                else np.zeros(2)
            )
        return self.u_prior

    def fit_plane(self, x):
        """xi = (alpha, beta, gamma, u_xz, u_yz) of eq. 52 for image points x (or from the sensor's lines; for a
        layout other than the paper's cross, from those of its lines that do not meet the camera centre)."""
        if self.sensor.plane_from_lines:
            if self.paper_cross:
                return self.sensor.fit_plane(x)
            sensor, used = self.plane_sensor()
            return sensor.fit_plane(np.reshape(x, (-1, 2))[used])
        return fit_plane(x, self.x_star, self.Z_star, self.direction_prior(), self.prior_weight)

    def plane_sensor(self) -> tuple[Sensor, np.ndarray]:
        """(the sensor's lasers that triangulate, their indices): a line through the camera centre is its own
        pixel ray (epipolar_directions leaves it out). ConfigError if fewer than 3 are left."""
        if "plane_sensor" not in self.constants:
            used = epipolar_directions(self.sensor.p_CO, self.sensor.u_C)[1]
            if len(used) < 3:
                raise ConfigError(
                    f"sensor ({self.sensor.name}): the plane needs 3 lasers whose lines miss the camera centre, "
                    f"got {len(used)} of {self.sensor.n_lasers}"
                )
            s = self.sensor
            sub = Sensor(s.intrinsics, s.p_CO[used], s.u_C[used], s.baseline, s.name, s.plane_from_lines)
            self.constants["plane_sensor"] = (sub, used)
        return self.constants["plane_sensor"]


def plane_from_gba(gamma, beta, alpha):
    """(n_C, D) from the plane parameters of eq. 41 (alpha = -A/C, beta = -B/C, gamma = -D/C)."""
    C = 1.0 / np.sqrt(1.0 + alpha * alpha + beta * beta)
    return np.array([-alpha * C, -beta * C, C]), -gamma * C


@dataclass
class GoalBatch:
    """M sensors of N lasers at their goal (camera parallel to the plane at Z*), for the batched direct route.

    Attributes:
        x_star: (M, N, 2) desired normalized points seen with the estimated intrinsics (eq. 69).
        depth, baseline: Z* and the nominal L (m).
        p_CO, u_C: (M, N, 3) laser origins and directions in the camera frame.
        K: (M, 4) intrinsic errors (K_u, K_v, U_0, V_0) of eq. 68.
        first_image: (M, N, 2) normalized first image (at the first camera pose: direction identification).
        ok: (M,) configurations still valid.
        sensor, paper_cross: the ideal model of the feature contexts (FeatureContext.sensor, paper_cross); None:
            the paper's cross of baseline L.
    """

    x_star: np.ndarray
    depth: float
    baseline: float
    p_CO: np.ndarray
    u_C: np.ndarray
    K: np.ndarray
    first_image: np.ndarray
    ok: np.ndarray
    sensor: Sensor | None = None
    paper_cross: bool = True

    def context(self, i: int) -> FeatureContext:
        """The (unprepared) FeatureContext of sensor ``i`` at its goal."""
        sensor: Sensor = self.sensor  # type: ignore[assignment]  # None: the ideal cross of L (__post_init__)
        return FeatureContext(
            L=self.baseline, Z_star=self.depth, x_star=self.x_star[i], sensor=sensor, paper_cross=self.paper_cross
        )


class FeatureSet:
    """Interface of a visual feature set (k features controlling m = 3 dof).

    Class attributes describe the set: ``name`` (command-line name), ``label`` (report), ``symbol``
    (tables), ``k`` (the paper's cross; a set whose size depends on the layout sets it in :meth:`prepare`), ``m``,
    ``layouts`` (the sensors it works with, LAYOUT_CAPABILITIES: ``any`` N >= 3 lasers, ``parallel`` lasers,
    or the paper's four-laser ``cross``; :meth:`check_layout`),
    the capabilities ``needs_first_image`` (s depends on a laser direction identified from the first
    image, so the goal equilibrium depends on the first pose) and ``model_depends_on_desired`` (ds/dx
    and L* depend on x* beyond the ideal model, so the batched route cannot share one L* across
    sensors), and ``paper_table2`` (the paper's Table 2 row, None for sets the paper does not treat).
    """

    name: str = ""
    label: str = ""
    #: Short symbol of the paper's tables (Table 2), e.g. "(γ, β, α)" or "s'".
    symbol: str = ""
    k: int = 3
    m: int = 3
    layouts: str = "cross"
    needs_first_image: bool = False
    model_depends_on_desired: bool = False
    paper_table2: dict | None = None
    #: :meth:`value_batch` is implemented (the batched campaign route runs the `constant` law of this set).
    batched: bool = False
    #: :meth:`interaction_current` depends on e alone and broadcasts over a batch (the batched `current` law).
    batched_current: bool = False

    def check_layout(self, cross: LaserCross) -> None:
        """ConfigError (one line: the set, what it needs, what the sensor has) unless ``cross`` is a sensor this set
        works with (``layouts``)."""
        if self.layouts == "any" or is_paper_cross(cross):
            return
        if self.layouts == "parallel":
            if cross.layout is not None and cross.layout.is_parallel():
                return
            need = "parallel lasers"
        else:
            need = "the paper's four-laser cross"
        raise ConfigError(f"features {self.name}: works only with {need}; {describe_layout(cross)}")

    def observed_surface(self, x: np.ndarray, ctx: FeatureContext) -> dict | None:
        """What the set observes of the surface at image x (axis depth, normal, radius: features.depths), or None
        for a set that observes nothing beyond s (``simulate`` then writes no ``observed_surface``)."""
        return None

    def prepare(self, ctx: FeatureContext) -> FeatureContext:
        """Derive the per-run constants from x* into ``ctx.constants`` (once x* is known); returns ctx."""
        return ctx

    def value(self, x: np.ndarray, ctx: FeatureContext) -> np.ndarray:
        """Feature vector s from normalized points x (N x 2)."""
        raise NotImplementedError

    def value_batch(self, x: np.ndarray, ctx: FeatureContext) -> tuple[np.ndarray, np.ndarray]:
        """(s (M, k), singular (M,) bool) for M images x (M, N, 2), float; ``ctx`` prepared for x* (M, N, 2).

        The formulas of :meth:`value` over a batch axis; where :meth:`value` would raise
        ServoTermination('singular_features'), ``singular`` is True (and that row of s is meaningless).
        """
        raise NotImplementedError(f"{self.name}: no batched form")

    def jacobian(self, x: np.ndarray, ctx: FeatureContext) -> np.ndarray:
        """ds/dx (k x 2N), columns (x1, y1, ..., xN, yN)."""
        raise NotImplementedError

    def interaction_model(self, n_C, D, ctx: FeatureContext) -> np.ndarray:
        """k x 6 interaction matrix of the ideal sensor at the plane (n_C, D) (eq. 18 composed): the cross of
        baseline L (Table 1) for the paper's cross, the rays of ``ctx.sensor`` for any other layout."""
        if ctx.paper_cross:
            X0, p_CS = ideal_spots(ctx.L, n_C, D)
        else:
            X0 = reference_points_X0(ctx.sensor.p_CO, ctx.sensor.u_C)
            p_CS = intersect_plane(n_C, D, ctx.sensor.p_CO, ctx.sensor.u_C)
        x = p_CS[:, :2] / p_CS[:, 2:3]
        return self.jacobian(x, ctx) @ spots_interaction(X0, p_CS, n_C)

    def interaction_desired(self, ctx: FeatureContext) -> np.ndarray:
        """L* of the ideal model at the desired state n = (0, 0, 1), D = -Z*."""
        return self.interaction_model(np.array([0.0, 0.0, 1.0]), -ctx.Z_star, ctx)

    def estimate_plane(self, x: np.ndarray, s: np.ndarray, e: np.ndarray, ctx: FeatureContext):
        """Plane (n_C, D) for the `current` law: reconstructed by eq. 52 by default."""
        a, b, g = ctx.fit_plane(x)[:3]
        return plane_from_gba(g, b, a)

    def interaction_current(self, x: np.ndarray, s: np.ndarray, e: np.ndarray, ctx: FeatureContext):
        """(L^, n^) of the `current` law (eq. 32): the ideal-model matrix at the estimated plane."""
        n_hat, D_hat = self.estimate_plane(x, s, e, ctx)
        return self.interaction_model(n_hat, D_hat, ctx), n_hat

    def W(self, ctx: FeatureContext) -> np.ndarray:
        """m x 6 matrix W of eq. 27 (rows span the row space of L*)."""
        return np.eye(6)[2:5]

    def jacobians_at_goal(self, batch: GoalBatch) -> tuple[np.ndarray, dict]:
        """(J (M, k, 2N) = ds/dx at each x*, {index: message} of the configurations without equilibrium).

        The batched evaluation of the direct route; this default evaluates each sensor in turn.
        """
        M, N = np.shape(batch.x_star)[:2]
        J = np.full((M, self.k, 2 * N), np.nan)
        errors = {}
        for i in np.flatnonzero(batch.ok):
            ctx = self.prepare(batch.context(int(i)))
            try:
                self.value(batch.x_star[i], ctx)  # raises on singular features, as make_sensor_model does
                J_i = self.jacobian(batch.x_star[i], ctx)
            except ServoTermination as exc:
                errors[int(i)] = str(exc)
                continue
            if J.shape[1] != len(J_i):  # k of the prepared context (a set sized by the layout)
                J = np.full((M, len(J_i), 2 * N), np.nan)
            J[i] = J_i
        return J, errors

    def translation_region(self, tx: np.ndarray, ty: np.ndarray, L: float) -> np.ndarray | None:
        """The paper's local-stability region over the cross offset (t_x, t_y) (bool array), or None."""
        return None

    def region_radius(self, angle: np.ndarray, L: float) -> np.ndarray:
        """Distance from the origin to the boundary of :meth:`translation_region` along ``angle`` (rad)."""
        return np.full(np.shape(angle), np.inf)


def check_nonzero(values, what):
    """ServoTermination('singular_features') if some entry is within SINGULAR_EPS of 0."""
    for i, v in enumerate(values):
        if abs(float(v.value() if hasattr(v, "value") else v)) < SINGULAR_EPS:
            raise ServoTermination(
                "singular_features",
                f"{what}[{i}] = {float(value(v)):.3g} is too close to 0 for the division in the features",
            )


#: The registered feature sets by name, in registration order.
FEATURE_SETS: dict[str, type[FeatureSet]] = {}


def register_feature_set(cls: type[FeatureSet]) -> type[FeatureSet]:
    """Class decorator: make ``cls`` available by ``cls.name`` everywhere (CLI, maps, report)."""
    if not cls.name or not cls.label:
        raise ConfigError(f"feature set {cls.__name__}: name and label are required")
    if cls.layouts not in LAYOUT_CAPABILITIES:
        raise ConfigError(f"feature set {cls.__name__}: layouts must be one of {', '.join(LAYOUT_CAPABILITIES)}")
    if not cls.symbol:
        cls.symbol = cls.name
    FEATURE_SETS[cls.name] = cls
    return cls


def unregister_feature_set(name: str) -> None:
    """Remove a registered feature set (tests that add a toy set)."""
    FEATURE_SETS.pop(name, None)


def feature_names() -> tuple[str, ...]:
    """Names of the registered feature sets."""
    return tuple(FEATURE_SETS)


def make_feature_set(name: str) -> FeatureSet:
    """The feature set called ``name``; ConfigError lists the valid names."""
    try:
        return FEATURE_SETS[name]()
    except (KeyError, TypeError):
        raise ConfigError(f"features: unknown feature set {name!r}; choose one of {', '.join(FEATURE_SETS)}") from None


def feature_label(name: str) -> str:
    """The report label of a registered feature set (the name itself for an unknown one)."""
    cls = FEATURE_SETS.get(name)
    return cls.label if cls is not None else name


def as_feature_set(features: str | FeatureSet) -> FeatureSet:
    """A FeatureSet instance from a name or an instance."""
    return features if isinstance(features, FeatureSet) else make_feature_set(features)
