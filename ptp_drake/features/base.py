"""The feature-set interface (ViSP-style), the per-run context and the registry.

A feature set is the project's only extension point for visual features: it knows its value s(x)
from the normalized image points x (4x2), its Jacobian ds/dx, the ideal-model interaction matrix
at a plane (L* at the desired plane, L^ for the `current` law), how to estimate the plane, its label,
its capabilities and the paper's verdicts about it. The controller, the analysis, the maps and the
report ask the feature set, never which set it is. A new feature set is one subclass registered
with :func:`register_feature_set`. All formulas are generic over float and AutoDiffXd.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import ConfigError, ServoTermination
from ..interaction import ideal_spots, spots_interaction
from ..plane_fit import fit_plane, fit_plane_global
from ..scalar import value
from ..sensor import Sensor

#: Smallest |coordinate| accepted in a division (decoupled features, eq. 115).
SINGULAR_EPS = 1e-6


@dataclass
class FeatureContext:
    """What a feature set needs besides the current image.

    Attributes:
        L: nominal laser baseline of the ideal model (m).
        Z_star: desired depth (m).
        x_star: desired normalized image points (4x2), measured with the actual
            sensor and the estimated intrinsics.
        u_prior, prior_weight: laser direction (u_xz, u_yz) identified from the first image and the
            weight of its prior in the plane reconstruction (plane_fit).
        first_image: first image (4x2); the direction prior is identified on it when first needed.
        constants: per-run constants a feature set derives from x* in :meth:`FeatureSet.prepare`.
        sensor: the estimated sensor (ptp_drake.sensor.Sensor); when its lines are known (``plane_from_lines``)
            the plane is triangulated from them instead of eq. 52. Not given: the paper's ideal model of a
            cross of baseline L (Sensor.ideal_cross), whose plane comes from eq. 52.
    """

    L: float
    Z_star: float
    x_star: np.ndarray = field(default_factory=lambda: np.zeros((4, 2)))
    u_prior: np.ndarray | None = None
    prior_weight: float = 1e-3
    first_image: np.ndarray | None = None
    constants: dict = field(default_factory=dict)
    sensor: Sensor = None  # type: ignore[assignment]  # set by __post_init__ when not given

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
        """xi = (alpha, beta, gamma, u_xz, u_yz) of eq. 52 for image points x (or from the sensor's lines)."""
        if self.sensor.plane_from_lines:
            return self.sensor.fit_plane(x)
        return fit_plane(x, self.x_star, self.Z_star, self.direction_prior(), self.prior_weight)


def plane_from_gba(gamma, beta, alpha):
    """(n_C, D) from the plane parameters of eq. 41 (alpha = -A/C, beta = -B/C, gamma = -D/C)."""
    C = 1.0 / np.sqrt(1.0 + alpha * alpha + beta * beta)
    return np.array([-alpha * C, -beta * C, C]), -gamma * C


@dataclass
class GoalBatch:
    """N sensors at their goal (camera parallel to the plane at Z*), for the batched direct route.

    Attributes:
        x_star: (N, 4, 2) desired normalized points seen with the estimated intrinsics (eq. 69).
        depth, baseline: Z* and the nominal L (m).
        p_CO, u_C: (N, 4, 3) laser origins and directions in the camera frame.
        K: (N, 4) intrinsic errors (K_u, K_v, U_0, V_0) of eq. 68.
        first_image: (N, 4, 2) normalized first image (at the first camera pose: direction identification).
        ok: (N,) configurations still valid.
    """

    x_star: np.ndarray
    depth: float
    baseline: float
    p_CO: np.ndarray
    u_C: np.ndarray
    K: np.ndarray
    first_image: np.ndarray
    ok: np.ndarray


class FeatureSet:
    """Interface of a visual feature set (k features controlling m = 3 dof).

    Class attributes describe the set: ``name`` (command-line name), ``label`` (report), ``symbol``
    (tables), ``k``, ``m``,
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
    needs_first_image: bool = False
    model_depends_on_desired: bool = False
    paper_table2: dict | None = None
    #: :meth:`value_batch` is implemented (the batched campaign route runs the `constant` law of this set).
    batched: bool = False
    #: :meth:`interaction_current` depends on e alone and broadcasts over a batch (the batched `current` law).
    batched_current: bool = False

    def prepare(self, ctx: FeatureContext) -> FeatureContext:
        """Derive the per-run constants from x* into ``ctx.constants`` (once x* is known); returns ctx."""
        return ctx

    def value(self, x: np.ndarray, ctx: FeatureContext) -> np.ndarray:
        """Feature vector s from normalized points x (4x2)."""
        raise NotImplementedError

    def value_batch(self, x: np.ndarray, ctx: FeatureContext) -> tuple[np.ndarray, np.ndarray]:
        """(s (N, k), singular (N,) bool) for N images x (N, 4, 2), float; ``ctx`` prepared for x* (N, 4, 2).

        The formulas of :meth:`value` over a batch axis; where :meth:`value` would raise
        ServoTermination('singular_features'), ``singular`` is True (and that row of s is meaningless).
        """
        raise NotImplementedError(f"{self.name}: no batched form")

    def jacobian(self, x: np.ndarray, ctx: FeatureContext) -> np.ndarray:
        """ds/dx (k x 8), columns (x1, y1, ..., x4, y4)."""
        raise NotImplementedError

    def interaction_model(self, n_C, D, ctx: FeatureContext) -> np.ndarray:
        """k x 6 interaction matrix of the ideal sensor (Table 1) at the plane (n_C, D) (eq. 18 composed)."""
        X0, p_CS = ideal_spots(ctx.L, n_C, D)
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
        """(J (N, k, 8) = ds/dx at each x*, {index: message} of the configurations without equilibrium).

        The batched evaluation of the direct route; this default evaluates each sensor in turn.
        """
        N = len(batch.x_star)
        J = np.full((N, self.k, 8), np.nan)
        errors = {}
        for i in np.flatnonzero(batch.ok):
            ctx = self.prepare(FeatureContext(L=batch.baseline, Z_star=batch.depth, x_star=batch.x_star[i]))
            try:
                self.value(batch.x_star[i], ctx)  # raises on singular features, as make_sensor_model does
                J[i] = self.jacobian(batch.x_star[i], ctx)
            except ServoTermination as exc:
                errors[int(i)] = str(exc)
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
