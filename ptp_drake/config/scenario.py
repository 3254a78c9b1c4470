"""Scenarios as data: dataclasses loadable from YAML with Drake's ``yaml_load_typed``.

Built-in: ``ideal`` (paper Sections 5.1, 5.1.1), ``misaligned`` (Section 5.1.2) and the
Section 9 experiments ``coarse`` (9.0.3) and ``large-misalignment`` (9.0.4).
"""

import copy
import dataclasses as dc
import math
from pathlib import Path

from pydrake.common.yaml import yaml_load_typed

from ..errors import ConfigError
from ..inputs import read_yaml_input
from ..validation import check_fields, check_seed, show
from .camera import Intrinsics, check_distortion
from .cross import LaserCross
from .faults import FaultConfig
from .sensing import SensingConfig
from .surface import SurfaceConfig

#: Largest number of control periods (or 40 ms log samples of a continuous run) in one run: the
#: histories are kept in memory (about 240 bytes a sample), so ``duration / period`` is bounded.
MAX_SAMPLES = 250_000


@dc.dataclass
class Scenario:
    """One servoing experiment (paper Section 5.1 and 9)."""

    name: str = "ideal"
    period: float = 0.04
    duration: float = 30.0
    gain: float = 0.12
    depth: float = 0.60
    initial_distance: float = 1.05
    initial_tilt_deg: list[float] = dc.field(default_factory=lambda: [-30.0, 15.0])
    intrinsics: Intrinsics = dc.field(default_factory=Intrinsics)
    intrinsics_error: list[float] = dc.field(default_factory=lambda: [1.0, 1.0, 0.0, 0.0])
    #: Error of the estimated distortion coefficients, added to ``intrinsics.distortion`` (the true lens's; the
    #: shorter padded with zeros): empty, the distortion is known exactly.
    distortion_error: list[float] = dc.field(default_factory=list)
    #: The estimated camera itself (intrinsics and distortion, e.g. read from a camera_info file by ``--camera``);
    #: None: the true ``intrinsics`` with ``intrinsics_error`` and ``distortion_error`` applied. When given,
    #: ``intrinsics_error`` applies to it (its ratios to this camera) and ``distortion_error`` must be empty.
    estimated_camera: Intrinsics | None = None
    cross: LaserCross = dc.field(default_factory=LaserCross)
    pixel_noise_std: float = 0.0
    #: Stop with `spot_left_image` when a spot leaves the image. The paper's
    #: misaligned simulation (Section 5.1.2) cannot have enforced it: its
    #: desired image already puts spot 1 at v = 981 px in a 582 px image.
    image_bounds: bool = True
    seed: int = 0
    convergence_ratio: float = 0.10
    #: Image latency and lost frames (config/faults.py); none by default.
    faults: FaultConfig = dc.field(default_factory=FaultConfig)
    #: Rendered scene, image formation and detector (``--sensing rendered``, ``ptp-drake detect``).
    sensing: SensingConfig = dc.field(default_factory=SensingConfig)
    #: The surface the lasers hit (config/surface.py); default: the still plane z_W = 0.
    surface: SurfaceConfig = dc.field(default_factory=SurfaceConfig)

    def estimated_intrinsics(self) -> Intrinsics:
        """Intrinsics and distortion used by the feature extractor (eq. 68 ratios applied to the base estimate)."""
        return self.estimated_base().with_errors(*self.intrinsics_error)

    def estimated_base(self) -> Intrinsics:
        """The estimate the ratios of eq. 68 apply to: ``estimated_camera``, else the true intrinsics with
        ``distortion_error`` added to their distortion."""
        if self.estimated_camera is not None:
            return self.estimated_camera
        return self.intrinsics.with_distortion_error(self.distortion_error)

    def validate(self) -> "Scenario":
        """Check every field; raise ConfigError naming the field and its range."""

        def positive(name, v):
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ConfigError(f"{name}: must be a positive number, got {show(v)}")

        check_fields(self)
        if not (math.isfinite(self.period) and self.period >= 0):
            raise ConfigError(f"period: must be >= 0 s (0 = continuous), got {show(self.period)}")
        positive("duration", self.duration)
        positive("gain", self.gain)
        positive("depth", self.depth)
        positive("initial_distance", self.initial_distance)
        if len(self.initial_tilt_deg) != 2 or any(not (abs(a) < 90.0) for a in self.initial_tilt_deg):
            raise ConfigError(
                f"initial_tilt_deg: alpha_x, alpha_y must be in (-90, 90) deg, got {show(self.initial_tilt_deg)}"
            )
        self.intrinsics.validate("intrinsics")
        if len(self.intrinsics_error) != 4 or not all(math.isfinite(v) for v in self.intrinsics_error):
            raise ConfigError("intrinsics_error: takes 4 finite numbers KU KV U0 V0 (eq. 68)")
        if self.intrinsics_error[0] <= 0 or self.intrinsics_error[1] <= 0:
            raise ConfigError(f"intrinsics_error: KU and KV must be > 0 (eq. 68), got {show(self.intrinsics_error)}")
        KU, KV, U0, V0 = self.intrinsics_error
        if not (0.1 <= KU <= 10 and 0.1 <= KV <= 10 and abs(U0) <= 1 and abs(V0) <= 1):
            raise ConfigError(
                f"intrinsics_error: KU, KV must be in [0.1, 10] and |U0|, |V0| <= 1 (eq. 68), got {show(self.intrinsics_error)}"
            )
        self._check_estimated_camera()
        self.cross.validate()
        if not (math.isfinite(self.pixel_noise_std) and self.pixel_noise_std >= 0):
            raise ConfigError(f"pixel_noise_std: must be >= 0 px, got {show(self.pixel_noise_std)}")
        if self.pixel_noise_std > 0 and self.period == 0:
            raise ConfigError("pixel_noise_std: image noise needs a sampled loop (period > 0)")
        if not (0 < self.convergence_ratio < 1):
            raise ConfigError(f"convergence_ratio: must be in (0, 1), got {show(self.convergence_ratio)}")
        check_seed(self.seed, "seed")
        self._check_length()
        self.faults.validate(self.period)
        self.sensing.validate()
        if self.sensing.distractor and int(self.sensing.distractor[0]) > self.cross.n_lasers:
            raise ConfigError(
                f"sensing.distractor: laser {int(self.sensing.distractor[0])} of a sensor of {self.cross.n_lasers} lasers"
            )
        self.surface.validate()
        return self

    def _check_estimated_camera(self) -> None:
        """The distortion error and the estimated camera: finite coefficients, the image size of the camera."""
        check_distortion(self.distortion_error, "distortion_error")
        est = self.estimated_camera
        if est is None:
            return
        est.validate("estimated_camera")
        if self.distortion_error:
            raise ConfigError("distortion_error: the estimated_camera holds the estimated distortion; drop one")
        if (est.width, est.height) != (self.intrinsics.width, self.intrinsics.height):
            raise ConfigError(
                f"estimated_camera: image size {est.width}x{est.height} is not the camera's "
                f"{self.intrinsics.width}x{self.intrinsics.height}"
            )

    def _check_length(self) -> None:
        """``period`` <= ``duration`` (a sampled run needs one period), at most MAX_SAMPLES periods."""
        if self.period > self.duration:
            raise ConfigError(
                f"period: the control period ({self.period:g} s) must not exceed the duration ({self.duration:g} s)"
            )
        step = self.period if self.period > 0 else 0.04
        if self.duration / step > MAX_SAMPLES:
            raise ConfigError(
                f"duration: at most {MAX_SAMPLES} control periods ({MAX_SAMPLES * step:g} s at {step:g} s), "
                f"got {self.duration:g} s"
            )


_BUILTIN = {
    "ideal": Scenario(),
    "misaligned": Scenario(
        name="misaligned",
        initial_tilt_deg=[-25.0, 15.0],
        pixel_noise_std=0.5,
        image_bounds=False,
        cross=LaserCross(translation=[0.04, 0.10, 0.09], rpy_deg=[-15.0, 9.0, 12.0]),
    ),
    #: The same sensor with the rotation about X of the opposite sign (+15 deg). In every one of the
    #: 6 rotation orders `points` then leaves the plane after 7-8 s (the paper's "rapidly diverged",
    #: Section 6.4.2), while with -15 deg it converges in 23 of the 24 order/sign readings of the
    #: other two angles (docs/paper_differences.md).
    "misaligned-flipped-x": Scenario(
        name="misaligned-flipped-x",
        initial_tilt_deg=[-25.0, 15.0],
        pixel_noise_std=0.5,
        image_bounds=False,
        cross=LaserCross(translation=[0.04, 0.10, 0.09], rpy_deg=[15.0, 9.0, 12.0]),
    ),
}

#: A cross misaligned by centimetres and degrees whose four spots stay inside the 782x582 image at every depth from
#: 0.6 to 1.2 m and every tilt up to 15 deg (the Section 5.1.2 misalignment puts spot 1 outside it at every depth):
#: the image-compatible misalignment of the calibration study (docs/calibration.md).
_BUILTIN["misaligned-in-image"] = Scenario(
    name="misaligned-in-image",
    initial_tilt_deg=[-25.0, 15.0],
    pixel_noise_std=0.5,
    cross=LaserCross(translation=[-0.03, 0.01, 0.03], rpy_deg=[2.0, 4.0, 10.0]),
)

#: Section 9 "unknown" sensor errors (the paper gives no values; ours, documented in docs/arm.md):
#: the cross off by (5, -4, 10) mm and (1, -1, 2) deg, each laser tilted by <= 0.5 deg, focal
#: lengths 3 % off and the principal point 10 px off (K_u, K_v, U_0, V_0 of eq. 68), 0.5 px noise.
_S9_DIRECTION_ERRORS_DEG = [[0.5, -0.3], [-0.4, 0.2], [0.3, 0.5], [-0.2, -0.4]]
_S9_INTRINSICS_ERROR = [1.03, 0.97, 0.01, -0.01]


def _section9(name: str, translation, rpy_deg) -> Scenario:
    return Scenario(
        name=name,
        initial_tilt_deg=[-20.0, 20.0],
        depth=0.60,
        initial_distance=1.05,
        intrinsics_error=list(_S9_INTRINSICS_ERROR),
        pixel_noise_std=0.5,
        sensing=SensingConfig(plane_tolerance_px=20.0),  # the ideal model's intrinsics are 3 % off: up to 12 px
        cross=LaserCross(
            translation=list(translation),
            rpy_deg=list(rpy_deg),
            direction_errors_deg=[list(r) for r in _S9_DIRECTION_ERRORS_DEG],
        ),
    )


_BUILTIN["coarse"] = _section9("coarse", [0.005, -0.004, 0.01], [1.0, -1.0, 2.0])
#: Section 9.0.4: additionally the cross 6 cm along -X_C and 7 deg about Z_C.
_BUILTIN["large-misalignment"] = _section9("large-misalignment", [-0.06, -0.004, 0.01], [1.0, -1.0, 7.0])

SCENARIO_NAMES = tuple(_BUILTIN)


def load_scenario(name_or_path: str | Path) -> Scenario:
    """A built-in scenario by name, or one read from a YAML file (yaml_load_typed)."""
    if not isinstance(name_or_path, (str, Path)):
        raise ConfigError(
            f"scenario: expected a name ({', '.join(SCENARIO_NAMES)}) or a .yaml path, got {show(name_or_path)}"
        )
    if isinstance(name_or_path, str) and name_or_path in _BUILTIN:
        return copy.deepcopy(_BUILTIN[name_or_path])
    path = Path(name_or_path)
    if path.suffix in (".yaml", ".yml"):
        text = read_yaml_input(path, "scenario")  # one line for a missing, binary or malformed file, a repeated key
        try:
            return yaml_load_typed(schema=Scenario, data=text)
        except Exception as exc:  # Drake raises RuntimeError with the YAML location
            raise ConfigError(f"scenario: cannot read {path}: {exc}") from None
    raise ConfigError(
        f"scenario: unknown scenario {name_or_path!r}; choose one of {', '.join(SCENARIO_NAMES)} or give a .yaml file"
    )
