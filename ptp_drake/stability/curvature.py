"""Curvature analysis: where the goal stays locally stable on a sphere or a cylinder, and where the loop settles.

For each feature set, law, surface family (sphere or cylinder along either arm, convex or concave) and radius:
Drake's Linearize at the curved equilibrium (linearize.curved_goal_state: the closed form on a sphere, the
settled pose on a cylinder, found with scipy) gives the verdict and the pose errors at the equilibrium; a run of
the sampled loop started near the goal gives the simulated verdict (its twist decays, or it does not) and the
final normal and depth errors. docs/surfaces.md holds the table (benchmarks/curvature_table.py prints it).
"""

from __future__ import annotations

import dataclasses as dc

import numpy as np

from ..config import load_scenario
from ..config.surface import SurfaceConfig
from ..errors import ConfigError
from .config import CURVED_FIRST_OFFSET, CURVED_FIRST_TILT_DEG, NoEquilibriumError, StabilityConfig
from .linearize import goal_state, linearized_sigma

#: The surface families of the table: (kind, concave, cylinder axis).
FAMILIES = {
    "sphere": ("sphere", False, "y"),
    "sphere, concave": ("sphere", True, "y"),
    "cylinder y": ("cylinder", False, "y"),
    "cylinder y, concave": ("cylinder", True, "y"),
    "cylinder x": ("cylinder", False, "x"),
    "cylinder x, concave": ("cylinder", True, "x"),
}
#: Radii of the table (m).
RADII = (0.3, 0.5, 0.8, 1.0, 2.0, 5.0)
#: The simulated verdict: stable when ||v(T)|| < SETTLED_RATIO ||v(0)|| and the run did not end early.
SETTLED_RATIO = 0.05


def surface_of(family: str, radius: float) -> SurfaceConfig:
    """The SurfaceConfig of a family (FAMILIES) and radius."""
    try:
        kind, concave, axis = FAMILIES[family]
    except KeyError:
        raise ConfigError(f"family: {family!r} is not one of {', '.join(FAMILIES)}") from None
    return SurfaceConfig(kind=kind, radius=float(radius), concave=concave, axis=axis).validate()


@dc.dataclass
class CurvatureRow:
    """One configuration of the curvature table (None where there is no equilibrium or no run)."""

    features: str
    law: str
    family: str
    radius: float
    #: Linearize's verdict at the equilibrium, its sigma, and the equilibrium's depth (axis distance - Z*, mm) and
    #: normal errors (deg).
    linearized_stable: bool | None
    sigma: list[complex] | None
    goal_depth_error_mm: float | None
    goal_normal_error_deg: float | None
    #: The run from near the goal: its end reason, verdict, final depth (mm) and normal (deg) errors.
    reason: str
    simulated_stable: bool
    final_depth_error_mm: float | None
    final_normal_error_deg: float | None
    note: str = ""

    @property
    def agree(self) -> bool:
        """Linearize's verdict equals the simulated one (no equilibrium counts as not stable)."""
        return bool(self.linearized_stable) == self.simulated_stable


def goal_errors(surface: SurfaceConfig, q_star, depth: float) -> tuple[float, float]:
    """(axis distance - Z* in mm, normal error in deg) at the camera state q* = (p_WC, rpy_WC)."""
    from pydrake.math import RigidTransform, RollPitchYaw

    from ..simulate import surface_pose_errors
    from ..surfaces import make_surface

    X = RigidTransform(RollPitchYaw(q_star[3:]), q_star[:3])
    vec = np.concatenate([X.rotation().matrix().ravel(order="F"), X.translation()])
    e = surface_pose_errors(vec[None, :], make_surface(surface), 0.0, depth)
    return 1e3 * (e["axis_distance_m"] - depth), e["normal_error_deg"]


def simulated_verdict(features: str, law: str, surface: SurfaceConfig, depth: float, gain: float, duration: float):
    """(reason, stable, depth error mm, normal error deg) of a run from CURVED_FIRST_OFFSET (2 cm) and
    CURVED_FIRST_TILT_DEG ((2, -1.5) deg) off the plane's goal (the first image of the linearized loop)."""
    from ..simulate import simulate

    sc = load_scenario("ideal")
    sc.surface, sc.depth, sc.gain, sc.duration, sc.image_bounds = surface, depth, gain, duration, False
    sc.initial_distance, sc.initial_tilt_deg = depth + CURVED_FIRST_OFFSET, list(CURVED_FIRST_TILT_DEG)
    sc.pixel_noise_std = 0.0
    r = simulate(sc.validate(), features, law)
    if len(r.v) < 2:
        return r.reason, False, None, None
    early = r.reason not in ("converged", "diverged", "time_limit")
    settled = np.linalg.norm(r.v[-1]) < SETTLED_RATIO * np.linalg.norm(r.v[0])
    d = r.extra["axis_distance_m"]
    return r.reason, bool(settled and not early), None if d is None else 1e3 * (d - depth), r.extra["normal_error_deg"]


def analyse(
    features: str, law: str, family: str, radius: float, depth: float = 0.6, gain: float = 0.5, duration: float = 60.0
) -> CurvatureRow:
    """One row: Linearize at the equilibrium and a run from near the goal (see the module docstring)."""
    surface = surface_of(family, radius)
    cfg = StabilityConfig(features=features, law=law, depth=depth, gain=gain, surface=surface)
    lin, sigma, gd, gn, note = None, None, None, None, ""
    try:
        out = linearized_sigma(cfg)
        lin, sigma = out.stable, [complex(z) for z in out.sigma]
        gd, gn = goal_errors(surface, np.asarray(out.extra.get("goal_state", goal_state(depth))), depth)
    except NoEquilibriumError as exc:
        note = str(exc)
    reason, stable, fd, fn = simulated_verdict(features, law, surface, depth, gain, duration)
    return CurvatureRow(features, law, family, float(radius), lin, sigma, gd, gn, reason, stable, fd, fn, note)


def curvature_table(features, laws, families=tuple(FAMILIES), radii=RADII, on_row=None, **kw) -> list[CurvatureRow]:
    """Every row of features x laws x families x radii (``on_row(row)`` after each; ``kw``: :func:`analyse`'s)."""
    rows = []
    for f in features:
        for law in laws:
            for fam in families:
                for R in radii:
                    rows.append(analyse(f, law, fam, R, **kw))
                    if on_row is not None:
                        on_row(rows[-1])
    return rows


def _cell(row: CurvatureRow) -> str:
    """'S -11.3' (stable, depth error at the equilibrium in mm), 'U', '-' (no equilibrium); '!' on disagreement."""
    verdict = "-" if row.linearized_stable is None else ("S" if row.linearized_stable else "U")
    depth = f" {row.goal_depth_error_mm:+.1f}" if row.linearized_stable and row.goal_depth_error_mm is not None else ""
    tilt = (
        f" {row.goal_normal_error_deg:.2f}°"
        if row.linearized_stable and row.goal_normal_error_deg is not None and row.goal_normal_error_deg > 0.005
        else ""
    )
    return verdict + depth + tilt + ("" if row.agree else " !")


def curvature_markdown(rows: list[CurvatureRow]) -> str:
    """The Markdown table: one line per feature set, law and family, one column per radius."""
    radii = sorted({r.radius for r in rows})
    keys = list(dict.fromkeys((r.features, r.law, r.family) for r in rows))
    by = {(r.features, r.law, r.family, r.radius): r for r in rows}
    head = "| features | law | surface | " + " | ".join(f"R = {R:g} m" for R in radii) + " |"
    lines = [head, "|" + "---|" * (3 + len(radii))]
    for f, law, fam in keys:
        cells = [_cell(by[(f, law, fam, R)]) if (f, law, fam, R) in by else "" for R in radii]
        lines.append(f"| {f} | {law} | {fam} | " + " | ".join(cells) + " |")
    return "\n".join(lines)
