"""One servo run as data: :class:`RunConfig`, validated once; overrides applied in one place.

A run is a scenario (the world: plane, sensor, camera, faults, rendering) and how it is run (feature set, law,
plant, arm, sensing, the estimated sensor model, the origin of s*, the camera model, logging, accuracy, saved
frames). ``ptp-drake simulate`` writes the resolved run as ``run.yaml`` beside ``summary.json``; ``simulate
--config run.yaml`` runs it again. Overrides (command-line flags, campaign draws) are merged into a run with
:func:`apply_overrides`, Drake's ``yaml_load_typed(..., defaults=run)`` overlay, the way Drake's
``hardware_sim.py`` applies its scenario overrides: fields not mentioned keep the run's values.
"""

import copy
import dataclasses as dc
import math
from pathlib import Path

from pydrake.common.yaml import yaml_dump, yaml_dump_typed, yaml_load_typed

from ..choices import ARM_MODES, DESIRED, FEEDFORWARDS, LAWS, PLANTS, SENSING, check_choice
from ..errors import ConfigError
from ..inputs import read_yaml_input
from ..validation import check_fields, check_number, is_integer, show
from .arm import ArmConfig
from .layout import LaserLayout, cross_layout
from .scenario import MAX_SAMPLES, Scenario, load_scenario
from .sensor import SensorFile, load_sensor_file
from .surface import sphere_depth_offset

#: ``sensor`` values that name a model derived from the scenario: its ideal cross (what a user assumes before
#: calibrating, with the estimated intrinsics) or its true sensor. "" is the paper's ideal model (no sensor model).
SCENARIO_SENSORS = ("nominal", "true")
#: Logger period of a continuous run (period 0) when ``log_period`` is not given (s).
CONTINUOUS_LOG_PERIOD = 0.04
#: Rendered camera (``sensing: rendered``): the largest image side and image (pixels). Drake's renderer holds
#: about 46 bytes a pixel (colour, depth and label images and their copies: 1.0 GB of RSS at 4096 x 4096 against
#: 0.25 GB at 782 x 582) and takes 0.33-0.54 s a frame there; 20000 x 20000 ended in std::bad_alloc. docs/reliability.md#limits.
MAX_RENDER_SIDE = 8192
MAX_RENDER_PIXELS = 4096 * 4096
#: Frames a rendered run keeps for ``frames/`` (each a W x H byte image in memory until written), and their bytes.
MAX_SAVED_FRAMES = 1000
MAX_SAVED_FRAME_BYTES = 2 * 2**30


@dc.dataclass
class RunConfig:
    """One servo run: the scenario and how it is run.

    ``features``: a registered feature-set name (``ptp_drake.features.FEATURE_SETS``; checked when the diagram
    resolves it). ``plant``: ``camera`` (free-flying camera) or ``arm`` (the 6-DOF arm of ``arm``, in ``arm_mode``
    ``kinematic`` or ``dynamic``). ``sensing``: ``analytic`` (pixels from the geometry) or ``rendered`` (frames
    rendered by Drake, formed and detected). ``sensor``: the estimated sensor model the feature side uses while the
    world keeps the scenario's: "" the paper's ideal model, ``nominal``/``true`` from the scenario, or the name of
    the file whose contents are ``sensor_file``. ``desired``: s* from the image at the desired pose (``image``) or
    from the sensor model alone (``model``). ``discrete_camera`` (free camera): True the purely discrete camera
    (needs period > 0), False the continuous one, None the default (discrete when sampled). ``log_period``: the
    loggers' period (None: the control period, 40 ms if continuous; 0: every step). ``accuracy``: integrator
    target accuracy (continuous states). ``save_frames`` (rendered): frames kept for the output's ``frames/``.
    ``feedforward``: the estimate of the target-motion term de/dt the constant law adds (``none``, ``kalman``: a
    constant-velocity Kalman filter on e and the applied twist, ``integral``: an integral of e; feedforward.py,
    docs/tracking.md), on the free camera's discrete sampled loop.
    """

    scenario: Scenario = dc.field(default_factory=Scenario)
    features: str = "corrected"
    law: str = "constant"
    plant: str = "camera"
    arm_mode: str = "kinematic"
    arm: ArmConfig = dc.field(default_factory=ArmConfig)
    sensing: str = "analytic"
    sensor: str = ""
    sensor_file: SensorFile | None = None
    desired: str = "image"
    discrete_camera: bool | None = None
    log_period: float | None = None
    accuracy: float | None = None
    save_frames: int = 0
    feedforward: str = "none"
    #: Prior knowledge of the part: a sphere's radius (m; > 0 convex, < 0 concave; 0: none). The desired image is
    #: taken at Z* - config.surface.sphere_depth_offset(R, L), so the surface on the optical axis ends at Z* (not at the
    #: sagitta R - sqrt(R^2 - L^2) from it); docs/surfaces.md.
    surface_radius: float = 0.0

    def validate(self) -> "RunConfig":
        """Check every field once; ConfigError naming the field and its range. Returns self."""
        check_fields(self)
        self._check_layout()
        self.scenario.validate()
        check_choice(self.law, LAWS, "law")
        check_choice(self.plant, PLANTS, "plant")
        check_choice(self.arm_mode, ARM_MODES, "arm_mode")
        check_choice(self.sensing, SENSING, "sensing")
        check_choice(self.desired, DESIRED, "desired")
        if self.plant == "arm":
            self.arm.validate()
        self._check_sensor()
        self._check_timing()
        self._check_frames()
        self._check_feedforward()
        r, L = self.surface_radius, self.scenario.cross.baseline
        if not (isinstance(r, (int, float)) and math.isfinite(r) and (r == 0 or abs(r) > L)):
            raise ConfigError(
                f"surface_radius: 0 (none) or a radius |R| > the baseline L = {L} m (negative: concave), got {r}"
            )
        return self

    def desired_scenario(self) -> Scenario:
        """The scenario the desired image is taken in: ``scenario`` with Z* moved by the prior ``surface_radius``."""
        if not self.surface_radius:
            return self.scenario
        offset = float(sphere_depth_offset(self.surface_radius, self.scenario.cross.baseline))
        return dc.replace(self.scenario, depth=self.scenario.depth - offset)

    def _check_layout(self) -> None:
        """The scenario's direction errors and the sensor file have one row, one line, per laser of its layout."""
        cross = self.scenario.cross
        n, rows = cross.n_lasers, len(cross.direction_errors_deg)
        if cross.layout is not None and rows and rows != n:
            raise ConfigError(
                f"layout: the sensor has {n} lasers but scenario.cross.direction_errors_deg has {rows} rows; "
                "give one row per laser (or none)"
            )
        if self.sensor_file is not None and self.sensor_file.cross is not None:
            m = self.sensor_file.cross.n_lasers
        else:
            m = len(self.sensor_file.lines) if self.sensor_file is not None else n
        if m != n:
            raise ConfigError(
                f"sensor ({self.sensor}): a model of {m} lasers, the scenario's sensor has {n}; give a model of its lasers"
            )

    def _check_feedforward(self) -> None:
        if check_choice(self.feedforward, FEEDFORWARDS, "feedforward") == "none":
            return
        if self.law != "constant":
            raise ConfigError(f"feedforward: {self.feedforward} is added to the constant law; got law {self.law}")
        if self.plant != "camera" or not self.scenario.period > 0 or self.discrete_camera is False:
            raise ConfigError(
                f"feedforward: {self.feedforward} runs on the free camera's discrete sampled loop (plant camera, "
                f"period > 0, discrete_camera not False); got plant {self.plant}, period {self.scenario.period}"
            )

    def _check_sensor(self) -> None:
        if self.sensor_file is not None:
            if not self.sensor or self.sensor in SCENARIO_SENSORS:
                raise ConfigError("sensor: a sensor_file needs the name it was read from in `sensor`")
            self.sensor_file.validate(f"sensor ({self.sensor})")
            if self.scenario.estimated_camera is not None:
                raise ConfigError(
                    "camera: a sensor file holds its own estimated intrinsics; give one of --camera, --sensor"
                )
        elif self.sensor not in ("",) + SCENARIO_SENSORS:
            raise ConfigError(
                f"sensor: {self.sensor!r} is neither {', '.join(SCENARIO_SENSORS)} nor given with its sensor_file "
                "(read a sensor YAML file with with_sensor)"
            )

    def _check_timing(self) -> None:
        sc = self.scenario
        if self.log_period is not None:
            lp = check_number(self.log_period, "log_period", 0.0, sc.duration)
            if lp > 0 and sc.duration / lp > MAX_SAMPLES:
                raise ConfigError(
                    f"log_period: at most {MAX_SAMPLES} samples per run (duration / log_period), got "
                    f"{sc.duration:g} s / {lp:g} s"
                )
        if self.accuracy is not None:
            check_number(self.accuracy, "accuracy", 0.0, 1.0, lo_open=True, hi_open=True)
            if self.plant == "arm" and self.arm_mode == "dynamic":
                raise ConfigError(
                    "accuracy: the dynamic arm integrates with fixed-step RK2 at the plant period; "
                    "an integrator accuracy does not apply"
                )
        if self.discrete_camera and self.plant == "arm":
            raise ConfigError("discrete_camera: the discrete camera model is for the free camera (plant camera) only")
        if self.discrete_camera and not sc.period > 0:
            raise ConfigError(f"discrete_camera: the sampled camera needs period > 0 s, got {show(sc.period)}")
        if self.sensing == "rendered" and not sc.period > 0:
            raise ConfigError(
                f"period: the rendered camera takes frames at the control period, needs > 0 s, got {show(sc.period)}"
            )

    def _check_frames(self) -> None:
        n = self.save_frames
        if not is_integer(n) or n < 0 or (n and self.sensing != "rendered"):
            raise ConfigError(f"save_frames: a count >= 0 of rendered frames (needs sensing rendered), got {show(n)}")
        if self.sensing == "rendered":
            self._check_render_size()
        frames = int(self.scenario.duration / self.scenario.period) + 1 if self.scenario.period > 0 else 0
        if n > frames:
            raise ConfigError(f"save_frames: at most the run's {frames} frames (duration / period + 1), got {show(n)}")
        w, h = self.scenario.intrinsics.width, self.scenario.intrinsics.height
        if n > MAX_SAVED_FRAMES or n * w * h > MAX_SAVED_FRAME_BYTES:
            raise ConfigError(
                f"save_frames: at most {MAX_SAVED_FRAMES} frames and {MAX_SAVED_FRAME_BYTES >> 30} GiB of them "
                f"({min(MAX_SAVED_FRAMES, MAX_SAVED_FRAME_BYTES // (w * h))} frames of {w} x {h} px), got {show(n)}"
            )

    def _check_render_size(self) -> None:
        w, h = self.scenario.intrinsics.width, self.scenario.intrinsics.height
        if max(w, h) > MAX_RENDER_SIDE or w * h > MAX_RENDER_PIXELS:
            raise ConfigError(
                f"intrinsics: the rendered camera takes images of at most {MAX_RENDER_SIDE} px a side and "
                f"{MAX_RENDER_PIXELS:,} px (4096 x 4096), got {w} x {h}"
            )

    def resolved_log_period(self) -> float:
        """The loggers' period: ``log_period``, else the control period (40 ms for a continuous loop)."""
        if self.log_period is not None:
            return float(self.log_period)
        return self.scenario.period if self.scenario.period > 0 else CONTINUOUS_LOG_PERIOD

    def with_sensor(self, spec: str) -> "RunConfig":
        """A copy whose sensor model is ``spec``: "", ``nominal``, ``true`` or a sensor YAML file (read now)."""
        run = copy.deepcopy(self)
        if spec in ("",) + SCENARIO_SENSORS:
            run.sensor, run.sensor_file = spec, None
        elif Path(spec).suffix in (".yaml", ".yml"):
            run.sensor, run.sensor_file = str(spec), load_sensor_file(spec)
        else:
            raise ConfigError(f"sensor: {spec!r} is neither {' nor '.join(SCENARIO_SENSORS)} nor a .yaml sensor file")
        return run

    def with_camera(self, path: str | Path) -> "RunConfig":
        """A copy whose scenario's estimated camera (intrinsics and distortion) is the camera_info file ``path``
        (config.camera_file: ROS or OpenCV YAML, read now)."""
        from .camera_file import apply_camera_file

        run = copy.deepcopy(self)
        run.scenario = apply_camera_file(self.scenario, path)
        return run


def apply_overrides(run: RunConfig, overrides: dict) -> RunConfig:
    """``run`` with the nested ``overrides`` merged in (Drake's yaml_load_typed overlay); ``run`` is unchanged.

    ``overrides`` mirrors RunConfig: ``{"features": "points", "scenario": {"duration": 5.0, "faults":
    {"latency_frames": 2}}, "arm": {"limits": False}}``. A continuous run (period 0) has no pixel noise (the
    noise is drawn at the control period), so the override of a period to 0 also sets the noise to 0.
    """
    if not overrides:
        return copy.deepcopy(run)
    try:
        out = yaml_load_typed(schema=RunConfig, data=yaml_dump(_plain(overrides)), defaults=run)
    except Exception as exc:  # Drake raises RuntimeError/TypeError naming the field
        raise ConfigError(f"override: {exc}") from None
    if overrides.get("scenario", {}).get("period") == 0:
        out.scenario.pixel_noise_std = 0.0
    return out


def _plain(d):
    """Nested dict of lists and numbers (tuples, numpy scalars, config dataclasses) that yaml_dump_typed writes."""
    if dc.is_dataclass(d) and not isinstance(d, type):
        return _plain(dc.asdict(d))
    if isinstance(d, dict):
        return {k: _plain(v) for k, v in d.items()}
    if isinstance(d, (list, tuple)):
        return [_plain(v) for v in d]
    if hasattr(d, "item"):
        return d.item()
    return d


def save_run(run: RunConfig) -> str:
    """The YAML text of a run (yaml_dump_typed), as ``simulate`` writes it to ``run.yaml``."""
    return yaml_dump_typed(run)


def load_run(path: Path | str) -> RunConfig:
    """A RunConfig read from a YAML file (``run.yaml``; fields not given keep RunConfig's defaults)."""
    path = Path(path)
    if path.suffix not in (".yaml", ".yml"):
        raise ConfigError(f"config: expected a .yaml run file, got {path}")
    text = read_yaml_input(path, "config")  # one line for a missing, binary or malformed file, a repeated key
    try:
        return yaml_load_typed(schema=RunConfig, data=text, defaults=RunConfig())
    except Exception as exc:  # Drake raises RuntimeError with the YAML location
        raise ConfigError(f"config: cannot read {path}: {exc}") from None


def load_layout(path: Path | str) -> LaserLayout:
    """``--layout FILE.yaml``: a LaserLayout (``lasers: [{point, direction}, ...]``) or a sensor file (SensorFile) whose
    ``cross`` gives it (its ``layout``, or the paper's cross of its baseline); validated. ConfigError naming the file."""
    from pydrake.common.yaml import yaml_load

    path = Path(path)
    if path.suffix not in (".yaml", ".yml"):
        raise ConfigError(f"layout: expected a .yaml layout or sensor file, got {path}")
    text = read_yaml_input(path, "layout")
    data = yaml_load(data=text) if text.strip() else None
    if isinstance(data, dict) and "lasers" in data:
        try:
            layout = yaml_load_typed(schema=LaserLayout, data=text)
        except Exception as exc:  # Drake raises RuntimeError naming the YAML key
            raise ConfigError(f"layout: cannot read {path}: {str(exc).strip().splitlines()[0]}") from None
        return layout.validate(f"layout ({path})")
    if isinstance(data, dict) and isinstance(data.get("cross"), dict):
        cross = load_sensor_file(path).cross
        assert cross is not None
        return cross.layout if cross.layout is not None else cross_layout(cross.baseline)
    raise ConfigError(f"layout: {path} holds neither `lasers` (a laser layout) nor `cross` (a sensor file of a cross)")


def default_run(scenario: str | Path = "ideal") -> RunConfig:
    """The default run of a scenario (a built-in name or a Scenario YAML file)."""
    return RunConfig(scenario=load_scenario(scenario))
