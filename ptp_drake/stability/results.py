"""Typed results of the stability analysis: one configuration, and a batch of them."""

from __future__ import annotations

import dataclasses as dc

import numpy as np

#: Status codes of a batch entry (maps): stable, unstable, no equilibrium at the goal.
STABLE, UNSTABLE, NO_EQUILIBRIUM = 0, 1, 2
STATUS_NAMES = ("stable", "unstable", "no_equilibrium")


def sort_eigenvalues(ev) -> np.ndarray:
    """Eigenvalues sorted by real part (to 1e-9), then imaginary part."""
    ev = np.asarray(ev, complex)
    return np.array(sorted(ev, key=lambda z: (round(z.real, 9), z.imag)))


def pairs(ev) -> list:
    """[[re, im], ...] for JSON (+ 0.0 turns -0.0 into 0.0)."""
    return [[float(z.real) + 0.0, float(z.imag) + 0.0] for z in np.asarray(ev, complex)]


def max_stable_gain(sigma, period: float) -> float:
    """Largest lambda keeping |1 - lambda T sigma_i| < 1 for all i: min 2 Re(sigma_i) / (T |sigma_i|^2).

    |1 - lambda T sigma|^2 < 1 <=> lambda T |sigma|^2 < 2 Re(sigma) for lambda > 0; 0.0 if some
    Re(sigma_i) <= 0 (then the sampled loop is unstable at every gain, like the continuous one).
    """
    sigma = np.asarray(sigma, complex)
    if np.any(sigma.real <= 0):
        return 0.0
    return float(np.min(2.0 * sigma.real / (period * np.abs(sigma) ** 2)))


@dc.dataclass
class StabilityResult:
    """Local stability of one configuration at the goal.

    Attributes:
        sigma: (3,) complex task eigenvalues of M(e*) (eq. 61), sorted.
        stable: continuous loop: all Re(sigma) > 0; sampled loop: all |z| < 1.
        A_eigenvalues: eigenvalues of the linearized A (continuous: -lambda sigma and 3 zeros;
            sampled: the 12 of A_d), sorted.
        route: ``linearize``, ``linearize-discrete`` or ``direct``.
        z, max_stable_gain, period: the sampled loop's z = 1 - lambda T sigma, the largest stable
            lambda and T (None for the continuous loop).
        extra: route-specific fields.
    """

    sigma: np.ndarray
    stable: bool
    A_eigenvalues: np.ndarray
    route: str
    z: np.ndarray | None = None
    max_stable_gain: float | None = None
    period: float | None = None
    #: Route-specific fields (the arm: ``q_goal``, ``min_singular_value``), serialised as they are.
    extra: dict = dc.field(default_factory=dict)

    @classmethod
    def continuous(cls, sigma, A_eig, route: str) -> StabilityResult:
        """Result of the continuous loop: stable iff every Re(sigma) > 0."""
        sigma = sort_eigenvalues(sigma)
        return cls(sigma, bool(np.all(sigma.real > 0)), sort_eigenvalues(A_eig), route)

    @classmethod
    def sampled(cls, sigma, A_eig, route: str, gain: float, period: float) -> StabilityResult:
        """Result of the sampled loop: z = 1 - lambda T sigma, stable iff every |z| < 1."""
        sigma = sort_eigenvalues(sigma)
        z = sort_eigenvalues(1.0 - gain * period * sigma)
        return cls(
            sigma,
            bool(np.all(np.abs(z) < 1.0)),
            sort_eigenvalues(A_eig),
            route,
            z,
            max_stable_gain(sigma, period),
            float(period),
        )

    def to_json(self) -> dict:
        """JSON-ready dict: complex arrays as [[re, im], ...]; the sampled fields only when sampled."""
        out = {
            "sigma": pairs(self.sigma),
            "stable": bool(self.stable),
            "A_eigenvalues": pairs(self.A_eigenvalues),
            "route": self.route,
        }
        if self.z is not None and self.max_stable_gain is not None and self.period is not None:
            out.update(z=pairs(self.z), max_stable_gain=float(self.max_stable_gain), period=float(self.period))
        out.update(self.extra)
        return out


@dc.dataclass
class BatchStabilityResult:
    """The direct route over N configurations (maps, Table 2, campaigns).

    Attributes:
        sigma: (N, 3) complex, NaN where there is no equilibrium.
        stable: (N,) bool.
        errors: {index: reason} of the configurations without an equilibrium at the goal.
        M: (N, 3, 3) closed-loop matrices M(e*), NaN without equilibrium.
    """

    sigma: np.ndarray
    stable: np.ndarray
    errors: dict
    M: np.ndarray

    @property
    def valid(self) -> np.ndarray:
        """(N,) bool: an equilibrium exists (finite sigma)."""
        return np.all(np.isfinite(self.sigma), axis=1)

    @property
    def status(self) -> np.ndarray:
        """(N,) STABLE / UNSTABLE / NO_EQUILIBRIUM."""
        st = np.where(self.stable, STABLE, UNSTABLE)
        st[list(self.errors)] = NO_EQUILIBRIUM
        return st

    def __len__(self) -> int:
        return len(self.stable)
