"""Camera intrinsics as data (eq. 64) and OpenCV's lens distortion."""

import dataclasses as dc
import math

import numpy as np

from ..errors import ConfigError

#: Experimental camera of Section 9: 8.5 mm lens, 8.3 um pixels, 782 x 582 image.
FOCAL_PX = 8.5e-3 / 8.3e-6

#: OpenCV's distortion models by their number of coefficients (ROS camera_info names): none (the pinhole of
#: eq. 64), ``plumb_bob`` (k1, k2, p1, p2, k3) and ``rational_polynomial`` (k1, k2, p1, p2, k3, k4, k5, k6).
DISTORTION_MODELS = {0: "none", 5: "plumb_bob", 8: "rational_polynomial"}


@dc.dataclass
class Intrinsics:
    """Pinhole intrinsics (eq. 64), in pixels, and the lens distortion of OpenCV's camera model.

    ``distortion``: OpenCV's coefficients in its order, 5 (``plumb_bob``) or 8 (``rational_polynomial``);
    empty (or all zero) is the pinhole of eq. 64 exactly.
    """

    fku: float = FOCAL_PX
    fkv: float = FOCAL_PX
    u0: float = 391.0
    v0: float = 291.0
    width: int = 782
    height: int = 582
    distortion: list[float] = dc.field(default_factory=list)

    def matrix(self) -> np.ndarray:
        """The matrix A of eq. 64."""
        return np.array([[self.fku, 0.0, self.u0], [0.0, self.fkv, self.v0], [0.0, 0.0, 1.0]])

    def with_errors(self, KU: float, KV: float, U0: float, V0: float) -> "Intrinsics":
        """Estimated intrinsics whose ratios to these ones are (K_u, K_v, U_0, V_0) of eq. 68 (same distortion)."""
        fku_t, fkv_t = self.fku / KU, self.fkv / KV
        return dc.replace(self, fku=fku_t, fkv=fkv_t, u0=self.u0 - U0 * fku_t, v0=self.v0 - V0 * fkv_t)

    def with_distortion_error(self, error) -> "Intrinsics":
        """These intrinsics with ``error`` added to the distortion coefficients (the shorter padded with zeros)."""
        if not len(error):
            return dc.replace(self)
        n = max(len(error), len(self.distortion))
        d = list(self.distortion) + [0.0] * (n - len(self.distortion))
        e = list(error) + [0.0] * (n - len(error))
        return dc.replace(self, distortion=[a + b for a, b in zip(d, e)])

    def pinhole(self) -> "Intrinsics":
        """The same camera without distortion (the pinhole of eq. 64 that undistorted pixels belong to)."""
        return dc.replace(self, distortion=[])

    @property
    def distortion_model(self) -> str:
        """``none``, ``plumb_bob`` or ``rational_polynomial`` (DISTORTION_MODELS)."""
        return DISTORTION_MODELS.get(len(self.distortion), "unknown")

    def has_distortion(self) -> bool:
        """True when a distortion coefficient is non-zero (the projection is then not the pinhole's)."""
        return any(bool(np.any(np.asarray(c) != 0.0)) for c in self.distortion)

    def validate(self, what: str = "intrinsics") -> None:
        """Check the focal lengths, principal point and distortion; ConfigError names ``what``.field."""
        for name in ("fku", "fkv"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ConfigError(f"{what}.{name}: focal length in pixels must be > 0, got {v}")
        for name in ("u0", "v0"):
            if not math.isfinite(getattr(self, name)):
                raise ConfigError(f"{what}.{name}: principal point must be finite")
        if self.width <= 0 or self.height <= 0:
            raise ConfigError(f"{what}: image size must be positive, got {self.width}x{self.height}")
        check_distortion(self.distortion, f"{what}.distortion")


def check_distortion(d, what: str = "distortion") -> None:
    """ConfigError unless ``d`` holds 0, 5 or 8 finite coefficients (DISTORTION_MODELS)."""
    if len(d) not in DISTORTION_MODELS:
        raise ConfigError(
            f"{what}: takes 0, 5 (plumb_bob: k1 k2 p1 p2 k3) or 8 (rational_polynomial: k1 k2 p1 p2 k3 k4 k5 k6) "
            f"coefficients, got {len(d)}"
        )
    if not all(math.isfinite(float(c)) for c in d):
        raise ConfigError(f"{what}: coefficients must be finite, got {list(d)}")
