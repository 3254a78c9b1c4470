"""Task function and proportional control laws (paper Section 4, eqs. 26-33)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .choices import FEEDFORWARDS, LAWS, check_choice  # noqa: F401 (LAWS re-exported)
from .errors import ConfigError, ServoTermination
from .features import FeatureContext, FeatureSet
from .interaction import kernel_projector
from .scalar import pinv_with_kernel


def constant_gain_matrix(L_hat: np.ndarray, W: np.ndarray) -> np.ndarray:
    """K with v = -lambda K (s - s*): K = (C L^)^+ C, C = W L^+ (eqs. 27, 33).

    For k = m, C = I and K = L^+.
    """
    L_pinv = np.linalg.pinv(L_hat)
    if L_hat.shape[0] == W.shape[0]:
        return L_pinv
    C = W @ L_pinv
    return np.linalg.pinv(C @ L_hat) @ C


def combination_matrix(L_hat: np.ndarray, W: np.ndarray) -> np.ndarray:
    """C of eq. 27 (identity for k = m)."""
    if L_hat.shape[0] == W.shape[0]:
        return np.eye(L_hat.shape[0])
    return W @ np.linalg.pinv(L_hat)


@dataclass
class ServoLaw:
    """v = -lambda (C L^)^+ C (s - s*) with L^ = L* (`constant`) or estimated (`current`).

    The `current` estimate is the ideal-model interaction matrix at the plane
    reconstructed by eq. 52, or for the decoupled features eq. 125 written in e.
    With W spanning the row space of L^, (C L^)^+ C = L^+, which is what is
    used (exactly, through the known kernel of L^, so it also runs on AutoDiffXd).
    """

    features: FeatureSet
    ctx: FeatureContext
    law: str = "constant"
    gain: float = 0.12
    #: The estimate of de/dt added to the constant law (choices.FEEDFORWARDS; feedforward.py builds it).
    feedforward: str = "none"

    def __post_init__(self):
        check_choice(self.law, LAWS, "law")
        if check_choice(self.feedforward, FEEDFORWARDS, "feedforward") != "none" and self.law != "constant":
            raise ConfigError(f"feedforward: {self.feedforward} is added to the constant law; got law {self.law}")
        if not (np.isfinite(self.gain) and self.gain > 0):
            raise ConfigError(f"gain: lambda must be a positive number, got {self.gain}")
        self.L_star = self.features.interaction_desired(self.ctx)
        self.W = self.features.W(self.ctx)
        self.K_star = constant_gain_matrix(self.L_star, self.W)

    def interaction_estimate(self, x, s, e) -> tuple[np.ndarray, np.ndarray]:
        """(L^, N N^T) of the `current` law at the current measurement."""
        L_hat, n_hat = self.features.interaction_current(x, s, e, self.ctx)
        return L_hat, kernel_projector(n_hat)

    def twist(self, x, s, e, r_hat=None) -> np.ndarray:
        """Camera twist (V, Omega) in the camera frame (eq. 32); with ``r_hat`` (constant law), the estimate of the
        target-motion term de/dt: v = -(C L^)^+ C (lambda e + r_hat), which cancels it."""
        if self.law == "constant":
            if r_hat is not None:
                return -(self.K_star @ (self.gain * e + r_hat))
            return -self.gain * (self.K_star @ e)
        L_hat, NNt = self.interaction_estimate(x, s, e)
        try:
            return -self.gain * (pinv_with_kernel(L_hat, NNt) @ e)
        except np.linalg.LinAlgError:  # L^T L + N N^T exactly singular: the current features give no twist
            raise ServoTermination("singular_features", "the current interaction matrix is singular") from None
