"""Visual feature sets of the paper, behind one interface (ViSP-style).

Each feature set knows its value s(x) from the normalized image points x (4x2),
its Jacobian ds/dx, the interaction matrix of the ideal sensor model at a
given plane (used by the `current` law and, at the desired plane, as L*), and
how to estimate the plane for the `current` law. All are generic over float
and AutoDiffXd.

Feature sets: ``plane`` (gamma, beta, alpha), Section 5; ``points``
(y1, x2, y3, x4), eq. 55; ``points-combination`` f, eq. 74; ``area-angles``
(a_n, alpha13n, alpha24n), Section 7; ``decoupled`` s, eq. 115; ``corrected``
s', eqs. 169-176.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .errors import ConfigError, ServoTermination
from .interaction import ideal_spots, spots_interaction
from .plane_fit import fit_plane, fit_plane_global
from .scalar import jacobian as ad_jacobian
from .scalar import value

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
    """

    L: float
    Z_star: float
    x_star: np.ndarray = field(default_factory=lambda: np.zeros((4, 2)))
    #: Laser direction (u_xz, u_yz) identified from the first image, and the
    #: weight of its prior in the plane reconstruction (see plane_fit).
    u_prior: np.ndarray | None = None
    prior_weight: float = 1e-3
    #: First image (4x2); the direction prior is identified on it when first needed.
    first_image: np.ndarray | None = None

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
        """xi = (alpha, beta, gamma, u_xz, u_yz) of eq. 52 for image points x."""
        return fit_plane(x, self.x_star, self.Z_star, self.direction_prior(), self.prior_weight)


def plane_from_gba(gamma, beta, alpha):
    """(n_C, D) from the plane parameters of eq. 41 (alpha = -A/C, beta = -B/C, gamma = -D/C)."""
    C = 1.0 / np.sqrt(1.0 + alpha * alpha + beta * beta)
    return np.array([-alpha * C, -beta * C, C]), -gamma * C


class FeatureSet:
    """Interface of a visual feature set (k features controlling m = 3 dof)."""

    name: str = ""
    k: int = 3
    m: int = 3

    #: True when :meth:`value_batch` is implemented (the batched campaign route runs this set).
    batched: bool = False

    def value(self, x: np.ndarray, ctx: FeatureContext) -> np.ndarray:
        """Feature vector s from normalized points x (4x2)."""
        raise NotImplementedError

    def value_batch(self, x: np.ndarray, ctx: FeatureContext) -> tuple[np.ndarray, np.ndarray]:
        """(s (N, k), singular (N,) bool) for N images x (N, 4, 2), float; ``ctx.x_star`` may be (N, 4, 2).

        The formulas of :meth:`value`; where :meth:`value` would raise ServoTermination('singular_features'),
        ``singular`` is True (and that row of s is meaningless).
        """
        raise NotImplementedError(f"{self.name}: no batched form")

    def jacobian(self, x: np.ndarray, ctx: FeatureContext) -> np.ndarray:
        """ds/dx (k x 8), columns (x1, y1, ..., x4, y4)."""
        raise NotImplementedError

    def interaction_model(self, n_C, D, ctx: FeatureContext) -> np.ndarray:
        """k x 6 interaction matrix of the ideal sensor (Table 1) at the plane (n_C, D)."""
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

    def W(self, ctx: FeatureContext) -> np.ndarray:
        """m x 6 matrix W of eq. 27 (rows span the row space of L*)."""
        return np.eye(6)[2:5]


def _check_nonzero(values, what):
    for i, v in enumerate(values):
        if abs(float(v.value() if hasattr(v, "value") else v)) < SINGULAR_EPS:
            raise ServoTermination(
                "singular_features",
                f"{what}[{i}] = {float(value(v)):.3g} is too close to 0 for the division in the features",
            )


class PlaneFeatures(FeatureSet):
    """s = (gamma, beta, alpha), the reconstructed plane (eqs. 41-44, 52)."""

    name = "plane"

    def value(self, x, ctx):
        a, b, g = ctx.fit_plane(x)[:3]
        return np.array([g, b, a])

    def jacobian(self, x, ctx):
        return ad_jacobian(lambda z: self.value(z.reshape(4, 2), ctx), value(x))

    def interaction_model(self, n_C, D, ctx):
        """Eq. 42 written in (gamma, beta, alpha)."""
        g, b, a = -D / n_C[2], -n_C[1] / n_C[2], -n_C[0] / n_C[2]
        z = 0.0 * g
        return np.array(
            [[a, b, z - 1.0, -g * b, g * a, z], [z, z, z, -1.0 - b * b, b * a, -a], [z, z, z, -b * a, 1.0 + a * a, b]]
        )

    def estimate_plane(self, x, s, e, ctx):
        return plane_from_gba(s[0], s[1], s[2])


class PointsFeatures(FeatureSet):
    """s = (y1, x2, y3, x4), eq. 55; k = 4 > m = 3 with W of eq. 56."""

    name = "points"
    k = 4
    batched = True
    _idx = (1, 2, 5, 6)

    def value(self, x, ctx):
        xf = x.reshape(8)
        return np.array([xf[i] for i in self._idx])

    def value_batch(self, x, ctx):
        x = np.asarray(x, float)
        return x.reshape(-1, 8)[:, list(self._idx)], np.zeros(len(x), bool)

    def jacobian(self, x, ctx):
        J = np.zeros((4, 8))
        for r, i in enumerate(self._idx):
            J[r, i] = 1.0
        return J


class PointsCombinationFeatures(FeatureSet):
    """f = Q (y1, x2, y3, x4): by default (x4 - x2, y1 + y3, x2 + x4) of eq. 74.

    ``Q`` may be any constant 3x4 combination, e.g. Q = D W L_s*^+ of eq. 83,
    which is NOT the f of eq. 74 (their first rows differ, see the README).
    """

    name = "points-combination"
    Q_EQ74 = np.array([[0, -1, 0, 1], [1, 0, 1, 0], [0, 1, 0, 1]], dtype=float)

    def __init__(self, Q: np.ndarray | None = None):
        Q = self.Q_EQ74 if Q is None else np.asarray(Q, float)
        self.Q_x = Q @ PointsFeatures().jacobian(None, None)

    batched = True

    def value(self, x, ctx):
        return self.Q_x @ x.reshape(8)

    def value_batch(self, x, ctx):
        x = np.asarray(x, float)
        return x.reshape(-1, 8) @ self.Q_x.T, np.zeros(len(x), bool)

    def jacobian(self, x, ctx):
        return self.Q_x.copy()


def _area(x1, y1, x2, y2, x3, y3, x4, y4):
    """Area of the quadrilateral (eq. 87) from the coordinates (scalars or arrays of a batch)."""
    return 0.5 * ((x3 - x1) * (y4 - y2) + (x2 - x4) * (y3 - y1))


def _angle_terms(u, v):
    """(N, M) = (u x v, u . v) of two segments (last axis: x, y), so that the angle is arctan2(N, M) (eq. 93)."""
    return u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0], u[..., 0] * v[..., 0] + u[..., 1] * v[..., 1]


def _angle_neighbours(j):
    """(k, i) of vertex j: k = j - 1, i = j + 1 (cyclic), see :func:`_vertex_angle`."""
    return (j - 1) % 4, (j + 1) % 4


def _polygon_area(p):
    """Area a of the quadrilateral of the four points (eq. 87) and da/dx (8)."""
    (x1, y1), (x2, y2), (x3, y3), (x4, y4) = p
    a = _area(x1, y1, x2, y2, x3, y3, x4, y4)
    da = 0.5 * np.array([-(y4 - y2), -(x2 - x4), (y3 - y1), -(x3 - x1), (y4 - y2), (x2 - x4), -(y3 - y1), (x3 - x1)])
    return a, da


def _vertex_angle(p, j):
    """Angle alpha_j between segments l_jk and l_ji (eq. 93) and its gradient (8).

    k = j - 1 and i = j + 1 (cyclic; the points are in counter-clockwise order),
    so every angle is -90 deg when the camera is parallel to the plane. Fig. 14
    does not fix the orientation; this one reproduces the signs of eqs. 100/106
    (the opposite one flips both rows).
    """
    k, i = _angle_neighbours(j)
    u = p[k] - p[j]
    v = p[i] - p[j]
    N, M = _angle_terms(u, v)
    den = N * N + M * M
    d_u = (M * np.array([v[1], -v[0]]) - N * v) / den
    d_v = (M * np.array([-u[1], u[0]]) - N * u) / den
    grad = np.zeros(8, dtype=np.result_type(d_u, d_v))
    grad = grad + 0.0 * den
    grad[2 * k : 2 * k + 2] += d_u
    grad[2 * i : 2 * i + 2] += d_v
    grad[2 * j : 2 * j + 2] -= d_u + d_v
    return np.arctan2(N, M), grad


class AreaAnglesFeatures(FeatureSet):
    """s = (a_n, alpha13n, alpha24n) = (1, alpha13, alpha24) / sqrt(a) (eqs. 87-99)."""

    name = "area-angles"

    def _parts(self, x):
        p = x.reshape(4, 2)
        a, da = _polygon_area(p)
        if float(value(a)) <= 0.0:
            raise ServoTermination("singular_features", f"image polygon area {float(value(a)):.3g} is not positive")
        al = [_vertex_angle(p, j) for j in range(4)]
        return a, da, al

    batched = True

    @staticmethod
    def _features(a, alpha):
        """(a_n, alpha13n, alpha24n) from the area and the four vertex angles (eqs. 97-99)."""
        r = 1.0 / np.sqrt(a)
        return [r, (alpha[0] - alpha[2]) * r, (alpha[1] - alpha[3]) * r]

    def value(self, x, ctx):
        a, _, al = self._parts(x)
        return np.array(self._features(a, [angle for angle, _ in al]))

    def value_batch(self, x, ctx):
        p = np.asarray(x, float).reshape(-1, 4, 2)
        a = _area(*p.reshape(-1, 8).T)
        singular = ~(a > 0.0)
        alpha = []
        for j in range(4):
            k, i = _angle_neighbours(j)
            alpha.append(np.arctan2(*_angle_terms(p[:, k] - p[:, j], p[:, i] - p[:, j])))
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.stack(self._features(np.where(singular, 1.0, a), alpha), axis=-1), singular

    def jacobian(self, x, ctx):
        a, da, al = self._parts(x)
        r = 1.0 / np.sqrt(a)
        dr = -0.5 * r / a * da
        a13, a24 = al[0][0] - al[2][0], al[1][0] - al[3][0]
        d13, d24 = al[0][1] - al[2][1], al[1][1] - al[3][1]
        return np.vstack([dr, r * d13 + a13 * dr, r * d24 + a24 * dr])


class DecoupledFeatures(FeatureSet):
    """s = (1/y1 - 1/y3, 1/y1 + 1/y3, 1/x2 + 1/x4), eq. 115."""

    name = "decoupled"
    batched = True

    @staticmethod
    def _from_points(p):
        y1, x2, y3, x4 = p[0, 1], p[1, 0], p[2, 1], p[3, 0]
        _check_nonzero([y1, x2, y3, x4], "(y1, x2, y3, x4)")
        return y1, x2, y3, x4

    @staticmethod
    def _inverses(y1, x2, y3, x4):
        """The three features of eq. 115 from the four coordinates (scalars or arrays of a batch)."""
        return [1.0 / y1 - 1.0 / y3, 1.0 / y1 + 1.0 / y3, 1.0 / x2 + 1.0 / x4]

    def value(self, x, ctx):
        return np.array(self._inverses(*self._from_points(self.corrected_points(x, ctx))))

    def value_batch(self, x, ctx):
        p = self.corrected_points(np.asarray(x, float).reshape(-1, 4, 2), ctx)
        c = [p[:, 0, 1], p[:, 1, 0], p[:, 2, 1], p[:, 3, 0]]
        singular = np.any(np.abs(np.stack(c)) < SINGULAR_EPS, axis=0)
        c = [np.where(singular, 1.0, ci) for ci in c]
        return np.stack(self._inverses(*c), axis=-1), singular

    def corrected_points(self, x, ctx):
        """The points the inverses are taken of (identity here); x (4, 2) or a batch (N, 4, 2)."""
        return x if x.ndim == 3 else x.reshape(4, 2)

    def corrected_points_jacobian(self, ctx):
        """d x' / d x (8x8); identity here."""
        return np.eye(8)

    def jacobian(self, x, ctx):
        y1, x2, y3, x4 = self._from_points(self.corrected_points(x, ctx))
        zero = 0.0 * y1
        d1, d2, d3, d4 = -1.0 / (y1 * y1), -1.0 / (x2 * x2), -1.0 / (y3 * y3), -1.0 / (x4 * x4)
        J = np.array(
            [
                [zero, d1, zero, zero, zero, -d3, zero, zero],
                [zero, d1, zero, zero, zero, d3, zero, zero],
                [zero, zero, d2, zero, zero, zero, d4, zero],
            ]
        )
        return J @ self.corrected_points_jacobian(ctx)

    def interaction_model(self, n_C, D, ctx):
        """Eq. 116 (ideal sensor, any plane)."""
        A, B, C = n_C
        L = ctx.L
        z = 0.0 * A
        return np.array(
            [
                [-2 * A / (L * C), -2 * B / (L * C), z - 2.0 / L, -2 * B * D / (L * C * C), 2 * A * D / (L * C * C), z],
                [z, z, z, -2 * (1 - A * A) / (C * C), 2 * A * B / (C * C), 2 * A / C],
                [z, z, z, -2 * A * B / (C * C), 2 * (1 - B * B) / (C * C), -2 * B / C],
            ]
        )

    def interaction_from_error(self, e, ctx):
        """Eq. 125: L_s(e), the ideal-model interaction matrix written in e = s - s*."""
        e1, e2, e3 = e
        L, Zs = ctx.L, ctx.Z_star
        z = 0.0 * e1
        return np.array(
            [
                [e3 / L, e2 / L, z - 2.0 / L, -e2 * (e1 * L + 2 * Zs) / (2 * L), e3 * (e1 * L + 2 * Zs) / (2 * L), z],
                [z, z, z, -0.5 * e2 * e2 - 2.0, 0.5 * e2 * e3, -e3],
                [z, z, z, -0.5 * e2 * e3, 2.0 + 0.5 * e3 * e3, e2],
            ]
        )

    def estimate_plane(self, x, s, e, ctx):
        """Eqs. 122-124: the plane from the task error e = s - s*."""
        e1, e2, e3 = e
        h = np.sqrt(e2 * e2 + e3 * e3 + 4.0)
        return np.array([-e3 / h, -e2 / h, 2.0 / h]), -(e1 * ctx.L + 2.0 * ctx.Z_star) / h


def correction_transform(x_star: np.ndarray) -> np.ndarray:
    """T of eq. 170 from the desired points (unit vectors of eq. 169); x_star (4, 2) -> (2, 2), (N, 4, 2) -> (N, 2, 2)."""
    d42 = x_star[..., 3, :] - x_star[..., 1, :]
    d13 = x_star[..., 0, :] - x_star[..., 2, :]
    x42 = d42 / np.linalg.norm(d42, axis=-1, keepdims=True)
    x13 = d13 / np.linalg.norm(d13, axis=-1, keepdims=True)
    return np.linalg.inv(np.stack([x42, x13], axis=-1))


class CorrectedFeatures(DecoupledFeatures):
    """s' of eqs. 169-176: decoupled features of x'_i = T x_i - x_g."""

    name = "corrected"

    @staticmethod
    def _T(ctx):
        """T of eq. 170, cached on the context (x* is constant during a run)."""
        cache = getattr(ctx, "_T_cache", None)
        if cache is None or cache[0] is not ctx.x_star:
            cache = (ctx.x_star, correction_transform(value(ctx.x_star)))
            ctx._T_cache = cache
        return cache[1]

    def corrected_points(self, x, ctx):
        T = self._T(ctx)
        if x.ndim == 3:  # a batch (N, 4, 2); T (2, 2) or one per image (N, 2, 2)
            pp = x @ np.swapaxes(T, -1, -2)
            return pp - 0.5 * (pp[:, [0, 1], [0, 1]] + pp[:, [2, 3], [0, 1]])[:, None, :]
        pp = x.reshape(4, 2) @ T.T
        x_g = 0.5 * np.array([pp[0, 0] + pp[2, 0], pp[1, 1] + pp[3, 1]])
        return pp - x_g

    def corrected_points_jacobian(self, ctx):
        T = self._T(ctx)
        big_T = np.kron(np.eye(4), T)
        G = np.zeros((2, 8))
        G[0, 0] = G[0, 4] = 0.5
        G[1, 3] = G[1, 7] = 0.5
        return big_T - np.tile(np.eye(2), (4, 1)) @ G @ big_T


FEATURE_SETS = {
    cls.name: cls
    for cls in (
        PlaneFeatures,
        PointsFeatures,
        PointsCombinationFeatures,
        AreaAnglesFeatures,
        DecoupledFeatures,
        CorrectedFeatures,
    )
}


def make_feature_set(name: str) -> FeatureSet:
    """The feature set called ``name``; ConfigError lists the valid names."""
    try:
        return FEATURE_SETS[name]()
    except KeyError:
        raise ConfigError(f"features: unknown feature set {name!r}; choose one of {', '.join(FEATURE_SETS)}") from None
