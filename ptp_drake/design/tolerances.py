"""The layout designer's input: the user's tolerances (a uniform box of sensor errors, start poses, curvature) and
the bounds of the searched family (config.layout.ring_layout), read from YAML with ``yaml_load_typed``.

The box is centred on the nominal sensor: the base scenario's start pose, period, gain, depth, camera and
duration are kept, its cross pose, laser direction errors, intrinsics errors and lens error are set to zero,
and every run adds one draw of the box (campaign.spec.UniformBox) to them.
"""

import copy
import dataclasses as dc
import hashlib
import json
import math
from pathlib import Path

import numpy as np
from pydrake.common.yaml import yaml_dump_typed, yaml_load_typed

from ..campaign.spec import CampaignSpec, UniformBox, validated_scenario
from ..choices import DESIGN_OBJECTIVES, LAWS, check_choice
from ..config import LaserCross, Scenario, load_scenario, ring_layout
from ..config.layout import MAX_SLANT_DEG
from ..config.surface import SurfaceConfig
from ..errors import ConfigError
from ..features import FEATURE_SETS
from ..inputs import read_yaml_input
from ..validation import show

#: Objectives of the search (choices.DESIGN_OBJECTIVES).
OBJECTIVES = DESIGN_OBJECTIVES
#: Names of the searched parameters, in the order of the parameter vector.
PARAMETERS = ("n_lasers", "radius", "aspect", "rotation_deg", "slant_deg", "central")
#: Parameters that take integer values (differential_evolution's ``integrality``).
INTEGER_PARAMETERS = ("n_lasers", "central")
#: Fewest and most lasers of the searched ring (a central beam adds one).
RING_LASERS = (3, 6)
#: Most runs of one evaluation and of the verification campaign (each evaluation holds its runs in memory).
MAX_RUNS = 10_000
#: Most radii of a curvature range evaluated per layout.
MAX_CURVATURE_SAMPLES = 9


@dc.dataclass
class DesignBounds:
    """[low, high] of each parameter of ring_layout (low == high: fixed, not searched)."""

    n_lasers: list[int] = dc.field(default_factory=lambda: [3, 6])
    radius: list[float] = dc.field(default_factory=lambda: [0.06, 0.2])
    aspect: list[float] = dc.field(default_factory=lambda: [0.5, 1.0])
    rotation_deg: list[float] = dc.field(default_factory=lambda: [0.0, 180.0])
    slant_deg: list[float] = dc.field(default_factory=lambda: [-15.0, 15.0])
    central: list[int] = dc.field(default_factory=lambda: [0, 1])

    def validate(self) -> "DesignBounds":
        """Each field two finite numbers low <= high inside the family's range; ConfigError naming it."""
        ranges = {
            "n_lasers": RING_LASERS,
            "radius": (1e-3, 1.0),
            "aspect": (0.1, 10.0),
            "rotation_deg": (-360.0, 360.0),
            "slant_deg": (-MAX_SLANT_DEG + 1e-6, MAX_SLANT_DEG - 1e-6),
            "central": (0, 1),
        }
        for name, (lo, hi) in ranges.items():
            v = getattr(self, name)
            ok = len(v) == 2 and all(isinstance(a, (int, float)) and math.isfinite(a) for a in v)
            if not ok or not lo <= v[0] <= v[1] <= hi:
                raise ConfigError(
                    f"bounds.{name}: takes [low, high] with {lo:g} <= low <= high <= {hi:g}, got {show(v)}"
                )
            if name in INTEGER_PARAMETERS and any(float(a) != int(a) for a in v):
                raise ConfigError(f"bounds.{name}: takes integers, got {show(v)}")
        return self

    def searched(self) -> list[str]:
        """The parameters whose low < high, in PARAMETERS' order."""
        return [p for p in PARAMETERS if getattr(self, p)[0] < getattr(self, p)[1]]


@dc.dataclass
class Tolerances:
    """The tolerances a layout must survive and the search's settings (the ``--tolerances`` file).

    ``translation`` (m), ``rpy_deg`` (deg): half-widths of the cross pose errors per axis; ``direction_deg``: of
    each laser's direction error about X and Y of L; ``intrinsics``: of K_u, K_v, U_0, V_0 (eq. 68); ``distortion``:
    of the estimated lens's coefficients (5 or 8; empty: known lens); ``noise``: pixel noise (px; None: the
    scenario's); ``max_tilt`` (deg) and ``distance`` [A, B] (m): the start poses (None / empty: the scenario's);
    ``surface_radius`` [A, B] (m): the curvature range, a convex sphere of ``curvature_samples`` radii evenly spaced
    in it, the runs split between them (empty: the scenario's surface); ``runs`` per evaluation, ``seed`` of the
    draws (the same for every layout), ``verify_runs`` of the final Drake-route campaign per layout; ``scenario``:
    the base scenario (name or YAML); ``surface``: a SurfaceConfig YAML file replacing its part ("": keep it).
    """

    scenario: str = "large-misalignment"
    features: str = "corrected"
    law: str = "constant"
    translation: list[float] = dc.field(default_factory=lambda: [0.0, 0.0, 0.0])
    rpy_deg: list[float] = dc.field(default_factory=lambda: [0.0, 0.0, 0.0])
    direction_deg: float = 0.0
    intrinsics: list[float] = dc.field(default_factory=lambda: [0.0, 0.0, 0.0, 0.0])
    distortion: list[float] = dc.field(default_factory=list)
    noise: float | None = None
    max_tilt: float | None = None
    distance: list[float] = dc.field(default_factory=list)
    surface: str = ""
    surface_radius: list[float] = dc.field(default_factory=list)
    curvature_samples: int = 3
    runs: int = 100
    seed: int = 0
    verify_runs: int = 200
    bounds: DesignBounds = dc.field(default_factory=DesignBounds)

    def box(self) -> UniformBox:
        """The campaign's UniformBox of these tolerances."""
        return UniformBox(
            translation=list(self.translation),
            rpy_deg=list(self.rpy_deg),
            direction_deg=self.direction_deg,
            intrinsics=list(self.intrinsics),
            distortion=list(self.distortion),
        )

    def validate(self) -> "Tolerances":
        """Every field (ConfigError naming it and its range), the base scenario and the bounds; returns self."""
        if self.features not in FEATURE_SETS:
            raise ConfigError(
                f"features: unknown feature set {self.features!r}; choose among {', '.join(FEATURE_SETS)}"
            )
        check_choice(self.law, LAWS, "law")
        self.box().validate("tolerances")
        for name in ("runs", "verify_runs"):
            v = getattr(self, name)
            if not (isinstance(v, int) and not isinstance(v, bool) and 1 <= v <= MAX_RUNS):
                raise ConfigError(f"{name}: must be an integer in [1, {MAX_RUNS}], got {show(v)}")
        if not (isinstance(self.seed, int) and self.seed >= 0):
            raise ConfigError(f"seed: must be a non-negative integer, got {show(self.seed)}")
        self._validate_curvature()
        self.bounds.validate()
        for spec in self.campaign_specs(self.base_scenario()):
            spec.validate()  # noise, max_tilt, distance, the lens box
        return self

    def _validate_curvature(self) -> None:
        r = self.surface_radius
        if r and not (len(r) == 2 and all(isinstance(a, (int, float)) and math.isfinite(a) for a in r)):
            raise ConfigError(f"surface_radius: takes [A, B] (m), got {show(r)}")
        if r and not 0 < r[0] <= r[1]:
            raise ConfigError(f"surface_radius: needs 0 < A <= B (m), got {show(r)}")
        n = self.curvature_samples
        if not (isinstance(n, int) and 1 <= n <= MAX_CURVATURE_SAMPLES):
            raise ConfigError(f"curvature_samples: must be an integer in [1, {MAX_CURVATURE_SAMPLES}], got {show(n)}")

    def base_scenario(self) -> Scenario:
        """The base scenario centred on the nominal sensor (module docstring), validated."""
        sc = load_scenario(self.scenario)
        sc.cross = LaserCross(baseline=sc.cross.baseline, layout=sc.cross.layout)
        sc.intrinsics_error = [1.0, 1.0, 0.0, 0.0]
        sc.distortion_error = []
        return validated_scenario(sc, self.surface, self.scenario)

    def radii(self) -> list[float]:
        """The sphere radii of the curvature range (empty: the scenario's surface)."""
        if not self.surface_radius:
            return []
        a, b = self.surface_radius
        n = 1 if a == b else self.curvature_samples
        return [float(v) for v in np.linspace(a, b, n)]

    def surfaces(self, base: Scenario) -> list[tuple[SurfaceConfig, int]]:
        """(surface, runs) of each part of an evaluation: the curvature range's spheres or the scenario's surface."""
        radii = self.radii()
        if not radii:
            return [(base.surface, self.runs)]
        share = [self.runs // len(radii) + (i < self.runs % len(radii)) for i in range(len(radii))]
        return [(SurfaceConfig(kind="sphere", radius=r), n) for r, n in zip(radii, share) if n > 0]

    def campaign_specs(self, base: Scenario, runs: int | None = None) -> list[CampaignSpec]:
        """One CampaignSpec per surface of :meth:`surfaces` (``runs``: the verification's, split the same way),
        the box and start poses of these tolerances (its ``scenario`` is filled by the caller)."""
        out = []
        total = self.runs if runs is None else runs
        tol = dc.replace(self, runs=total)
        for _, n in tol.surfaces(base):
            out.append(
                CampaignSpec(
                    features=[self.features],
                    laws=[self.law],
                    scenario=self.scenario,
                    runs=n,
                    seed=self.seed,
                    noise=self.noise,
                    max_tilt=self.max_tilt,
                    distance=list(self.distance),
                    box=self.box(),
                    workers=0,
                )
            )
        return out

    def identity(self) -> str:
        """SHA-256 of the fields that determine an evaluation (all but ``verify_runs`` and ``bounds``) and of the
        base scenario."""
        d = dc.asdict(self)
        for k in ("verify_runs", "bounds"):
            d.pop(k)
        blob = json.dumps({"tolerances": d, "scenario": yaml_dump_typed(self.base_scenario())}, sort_keys=True)
        return hashlib.sha256(blob.encode()).hexdigest()


def load_tolerances(path: str | Path) -> Tolerances:
    """Tolerances from a YAML file (inputs.read_yaml_input, then ``yaml_load_typed``: an unknown field is bad input),
    validated."""
    text = read_yaml_input(path, "tolerances")
    try:
        tol = yaml_load_typed(schema=Tolerances, data=text)
    except Exception as exc:  # Drake names the YAML location and the field
        raise ConfigError(f"tolerances: cannot read {path}: {' '.join(str(exc).split())}") from None
    return tol.validate()


def layout_params(x, bounds: DesignBounds) -> dict:
    """{parameter: value} of a search vector ``x`` (the searched parameters in order; the fixed ones from
    ``bounds``), integers rounded."""
    it = iter(np.asarray(x, float).reshape(-1))
    params: dict = {}
    for p in PARAMETERS:
        lo, hi = getattr(bounds, p)
        v = float(next(it)) if lo < hi else float(lo)
        params[p] = int(round(v)) if p in INTEGER_PARAMETERS else v
    return params


def cross_params() -> dict:
    """The paper's cross as ring_layout parameters (ring_layout(4, 0.15, rotation_deg=90))."""
    return {"n_lasers": 4, "radius": 0.15, "aspect": 1.0, "rotation_deg": 90.0, "slant_deg": 0.0, "central": 0}


def layout_scenario(base: Scenario, params: dict, surface: SurfaceConfig | None = None) -> Scenario:
    """``base`` with the ring layout of ``params`` (its cross baseline = the radius: the ideal model's L) and
    ``surface`` (None: the base's). The paper's cross (cross_params) keeps ``layout = None``: its exact numbers."""
    sc = copy.deepcopy(base)
    if params == cross_params():
        sc.cross = LaserCross(baseline=0.15)
    else:
        n = params["n_lasers"]
        layout = ring_layout(
            n,
            params["radius"],
            aspect=params["aspect"],
            rotation_deg=params["rotation_deg"],
            slant_deg=params["slant_deg"],
            central=bool(params["central"]),
        )
        sc.cross = LaserCross(baseline=params["radius"], layout=layout)
    if surface is not None:
        sc.surface = copy.deepcopy(surface)
    return sc


def scenario_yaml(sc: Scenario) -> str:
    """The scenario as a YAML file ``load_scenario`` reads back."""
    return yaml_dump_typed(sc)
