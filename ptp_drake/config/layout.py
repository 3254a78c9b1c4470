"""Laser layouts as data: N >= 3 lasers, each a point and a unit direction in the sensor frame L.

The paper's sensor is one layout, four parallel lasers on a cross of baseline L (Table 1): a
:class:`~ptp_drake.config.cross.LaserCross` without a ``layout`` is that cross, computed as before
(geometry.LASER_AXES_L), so its numbers are unchanged. A ``layout`` replaces it by any lasers in L,
mounted at the same pose C M_L and tilted by the same per-laser ``direction_errors_deg``.
:func:`ring_layout` is the parametrised family the layout designer searches (lasers on an ellipse,
rotated, slanted, with an optional central beam).
"""

import dataclasses as dc
import math

import numpy as np

from ..errors import ConfigError
from ..geometry import LASER_AXES_L
from ..validation import show

#: Fewest lasers of a layout: three spots fix a plane.
MIN_LASERS = 3
#: Most lasers of a layout (each is a blob to detect and identify in every frame).
MAX_LASERS = 16
#: Largest angle (deg) between a laser and the sensor's Z axis.
MAX_SLANT_DEG = 60.0


@dc.dataclass
class Laser:
    """One laser: ``point`` (m) it leaves from and its ``direction`` (normalised on use, Z > 0), in the frame L."""

    point: list[float] = dc.field(default_factory=lambda: [0.0, 0.0, 0.0])
    direction: list[float] = dc.field(default_factory=lambda: [0.0, 0.0, 1.0])


@dc.dataclass
class LaserLayout:
    """N >= 3 lasers in the sensor frame L, numbered 1..N in list order."""

    lasers: list[Laser] = dc.field(default_factory=list)

    @property
    def n_lasers(self) -> int:
        """N, the number of lasers."""
        return len(self.lasers)

    def p_LO(self) -> np.ndarray:
        """(N, 3) laser origins in L (m)."""
        return np.array([laser.point for laser in self.lasers], float).reshape(-1, 3)

    def u_L(self) -> np.ndarray:
        """(N, 3) unit laser directions in L."""
        u = np.array([laser.direction for laser in self.lasers], float).reshape(-1, 3)
        return u / np.linalg.norm(u, axis=1, keepdims=True)

    def is_parallel(self, tol_rad: float = 1e-9) -> bool:
        """Every laser has the direction of laser 1 (to ``tol_rad``)."""
        u = self.u_L()
        return bool(np.all(np.linalg.norm(np.cross(u, u[0]), axis=1) <= tol_rad))

    def validate(self, what: str = "cross.layout") -> "LaserLayout":
        """Check the number of lasers, finiteness, directions and distinct lines; ConfigError naming the laser."""
        if not MIN_LASERS <= self.n_lasers <= MAX_LASERS:
            raise ConfigError(f"{what}.lasers: needs {MIN_LASERS} to {MAX_LASERS} lasers, got {self.n_lasers}")
        for i, laser in enumerate(self.lasers, start=1):
            p, u = np.asarray(laser.point, float), np.asarray(laser.direction, float)
            if p.shape != (3,) or u.shape != (3,) or not (np.all(np.isfinite(p)) and np.all(np.isfinite(u))):
                raise ConfigError(f"{what}.lasers[{i}]: point and direction take 3 finite numbers each")
            norm = float(np.linalg.norm(u))
            if norm < 1e-9:
                raise ConfigError(f"{what}.lasers[{i}].direction: must not be zero")
            slant = math.degrees(math.acos(max(-1.0, min(1.0, u[2] / norm))))
            if slant >= MAX_SLANT_DEG:
                raise ConfigError(
                    f"{what}.lasers[{i}].direction: must be within {MAX_SLANT_DEG:g} deg of the sensor's Z axis, "
                    f"got {slant:.3g} deg ({show(laser.direction)})"
                )
        X0 = self.p_LO() - (self.p_LO()[:, 2:3] / self.u_L()[:, 2:3]) * self.u_L()  # each line on Z_L = 0
        for i in range(self.n_lasers):
            for j in range(i):
                same = np.linalg.norm(X0[i] - X0[j]) < 1e-6 and np.linalg.norm(self.u_L()[i] - self.u_L()[j]) < 1e-9
                if same:
                    raise ConfigError(f"{what}.lasers[{i + 1}]: the same line as laser {j + 1}")
        return self


def cross_layout(baseline: float) -> LaserLayout:
    """The paper's cross (Table 1) as a layout: laser 1 on +Y, 2 on -X, 3 on -Y, 4 on +X at ``baseline``."""
    return LaserLayout([Laser([float(v) for v in baseline * a], [0.0, 0.0, 1.0]) for a in LASER_AXES_L])


def ring_layout(
    n: int,
    radius: float,
    *,
    aspect: float = 1.0,
    rotation_deg: float = 0.0,
    slant_deg: float = 0.0,
    central: bool = False,
) -> LaserLayout:
    """``n`` lasers on an ellipse of semi-axes (radius, aspect * radius) in the plane Z_L = 0, the first at angle
    ``rotation_deg`` from +X_L and the others every 360/n deg, each tilted by ``slant_deg`` away from the axis in
    its own radial plane (negative: towards it), plus, if ``central``, a beam along +Z_L from the origin (last).

    ``ring_layout(4, L, rotation_deg=90)`` is the paper's cross (to rounding; :func:`cross_layout` is exact).
    """
    if not (isinstance(n, int) and MIN_LASERS - int(central) <= n <= MAX_LASERS - int(central)):
        raise ConfigError(f"layout: n must be an integer in [{MIN_LASERS - int(central)}, {MAX_LASERS}], got {n}")
    for name, v, lo, hi in (("radius", radius, 0.0, 10.0), ("aspect", aspect, 0.0, 10.0)):
        if not (math.isfinite(v) and lo < v <= hi):
            raise ConfigError(f"layout.{name}: must be in ({lo:g}, {hi:g}], got {show(v)}")
    if not (math.isfinite(slant_deg) and abs(slant_deg) < MAX_SLANT_DEG):
        raise ConfigError(
            f"layout.slant_deg: must be in (-{MAX_SLANT_DEG:g}, {MAX_SLANT_DEG:g}), got {show(slant_deg)}"
        )
    if not math.isfinite(rotation_deg):
        raise ConfigError(f"layout.rotation_deg: must be finite, got {show(rotation_deg)}")
    a = np.radians(rotation_deg) + 2.0 * np.pi * np.arange(n) / n
    p = np.column_stack([radius * np.cos(a), aspect * radius * np.sin(a), np.zeros(n)])
    r_hat = p / np.linalg.norm(p, axis=1, keepdims=True)
    s = math.radians(slant_deg)
    u = np.column_stack([math.sin(s) * r_hat[:, :2], np.full(n, math.cos(s))])
    p, u = (np.where(np.abs(v) < 1e-15, 0.0, v) + 0.0 for v in (p, u))  # no -0.0 or 6e-18 from cos(pi / 2)
    lasers = [Laser([float(v) for v in p[i]], [float(v) for v in u[i]]) for i in range(n)]
    if central:
        lasers.append(Laser([0.0, 0.0, 0.0], [0.0, 0.0, 1.0]))
    return LaserLayout(lasers)
