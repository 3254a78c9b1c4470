"""Camera intrinsics as data (eq. 64)."""

import dataclasses as dc
import math

import numpy as np

from ..errors import ConfigError

#: Experimental camera of Section 9: 8.5 mm lens, 8.3 um pixels, 782 x 582 image.
FOCAL_PX = 8.5e-3 / 8.3e-6


@dc.dataclass
class Intrinsics:
    """Pinhole intrinsics (eq. 64), in pixels."""

    fku: float = FOCAL_PX
    fkv: float = FOCAL_PX
    u0: float = 391.0
    v0: float = 291.0
    width: int = 782
    height: int = 582

    def matrix(self) -> np.ndarray:
        """The matrix A of eq. 64."""
        return np.array([[self.fku, 0.0, self.u0], [0.0, self.fkv, self.v0], [0.0, 0.0, 1.0]])

    def with_errors(self, KU: float, KV: float, U0: float, V0: float) -> "Intrinsics":
        """Estimated intrinsics whose ratios to these ones are (K_u, K_v, U_0, V_0) of eq. 68."""
        fku_t, fkv_t = self.fku / KU, self.fkv / KV
        return dc.replace(self, fku=fku_t, fkv=fkv_t, u0=self.u0 - U0 * fku_t, v0=self.v0 - V0 * fkv_t)

    def validate(self, what: str = "intrinsics") -> None:
        """Check the focal lengths and principal point; ConfigError names ``what``.field."""
        for name in ("fku", "fkv"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ConfigError(f"{what}.{name}: focal length in pixels must be > 0, got {v}")
        for name in ("u0", "v0"):
            if not math.isfinite(getattr(self, name)):
                raise ConfigError(f"{what}.{name}: principal point must be finite")
        if self.width <= 0 or self.height <= 0:
            raise ConfigError(f"{what}: image size must be positive, got {self.width}x{self.height}")
