"""The laser sensor as data: its lasers (the paper's cross of baseline L, or any layout) and its pose C M_L in the
camera frame (Table 1, Appendix B)."""

import dataclasses as dc
import math

import numpy as np
from pydrake.math import RigidTransform, RollPitchYaw

from ..errors import ConfigError
from ..geometry import laser_rays_C
from ..validation import show
from .layout import LaserLayout


@dc.dataclass
class LaserCross:
    """The laser cross: baseline L and its pose in the camera frame (C M_L, Appendix B).

    ``rpy_deg`` is (roll about X, pitch about Y, yaw about Z), composed as
    Drake's RollPitchYaw: R_CL = Rz(yaw) Ry(pitch) Rx(roll).
    ``direction_errors_deg`` optionally tilts each laser about X and Y of L (one row per laser).
    ``layout``: None, the paper's four lasers at ``baseline`` (Table 1); otherwise its N lasers in L, and
    ``baseline`` is only the L of the cross-specific feature sets' ideal model.
    """

    baseline: float = 0.15
    translation: list[float] = dc.field(default_factory=lambda: [0.0, 0.0, 0.0])
    rpy_deg: list[float] = dc.field(default_factory=lambda: [0.0, 0.0, 0.0])
    direction_errors_deg: list[list[float]] = dc.field(default_factory=list)
    layout: LaserLayout | None = None

    @property
    def n_lasers(self) -> int:
        """N, the number of lasers (4 for the paper's cross)."""
        return 4 if self.layout is None else self.layout.n_lasers

    def layout_arrays(self) -> tuple[np.ndarray, np.ndarray] | None:
        """(p_LO, u_L) (N x 3 each) of the layout, or None for the paper's cross."""
        return None if self.layout is None else (self.layout.p_LO(), self.layout.u_L())

    def X_CL(self) -> RigidTransform:
        """Pose of the cross frame L in the camera frame C."""
        return RigidTransform(RollPitchYaw(np.radians(self.rpy_deg)), np.asarray(self.translation, float))

    def rays_C(self) -> tuple[np.ndarray, np.ndarray]:
        """Origins p_CO and unit directions u_C (N x 3 each) of the lasers in the camera frame (eqs. 202-203)."""
        X_CL = self.X_CL()
        R_CL, p_CL = X_CL.rotation().matrix(), X_CL.translation()
        return laser_rays_C(self.baseline, R_CL, p_CL, self.direction_errors(), layout=self.layout_arrays())

    def direction_errors(self) -> np.ndarray | None:
        """(N, 2) laser direction errors in radians, or None."""
        if not self.direction_errors_deg:
            return None
        return np.radians(np.asarray(self.direction_errors_deg, float))

    def validate(self) -> None:
        """Check the baseline, pose and direction errors of the cross; raise ConfigError naming the field."""
        if not (math.isfinite(self.baseline) and self.baseline > 0):
            raise ConfigError(f"cross.baseline: L must be > 0 m, got {show(self.baseline)}")
        if len(self.translation) != 3 or len(self.rpy_deg) != 3:
            raise ConfigError("cross.translation and cross.rpy_deg take 3 numbers each")
        for name, v in (
            ("translation", self.translation),
            ("rpy_deg", self.rpy_deg),
            ("direction_errors_deg", self.direction_errors_deg),
        ):
            if len(v) and not np.all(np.isfinite(np.asarray(v, float))):
                raise ConfigError(f"cross.{name}: every entry must be a finite number, got {show(v)}")
        if any(abs(a) >= 90.0 for a in self.rpy_deg[:2]):
            raise ConfigError(f"cross.rpy_deg: roll and pitch must be in (-90, 90) deg, got {show(self.rpy_deg)}")
        if self.layout is not None:
            self.layout.validate()
        n = self.n_lasers
        if self.direction_errors_deg and np.shape(self.direction_errors_deg) != (n, 2):
            raise ConfigError(f"cross.direction_errors_deg must be {n} rows (one per laser) of 2 angles (deg)")
