"""SensingConfig: the rendered scene, the image formation and the detector settings of a scenario.

A field of :class:`ptp_drake.config.scenario.Scenario` (``sensing:``), so it round-trips through YAML with
``yaml_load_typed`` / ``yaml_dump_typed``. Intensities are fractions of the sensor's full scale
(1.0 = the saturation level, 255 in the 8-bit image).
"""

import dataclasses as dc
import math

import numpy as np

from ..choices import CHANNELS, check_choice
from ..errors import ConfigError
from ..validation import show
from .layout import MAX_LASERS

#: Choices of SensingConfig.look_region.
LOOK_REGIONS: tuple[str, ...] = ("epipolar", "full")


@dc.dataclass
class SensingConfig:
    """How the camera sees the spots (used by ``--sensing rendered`` and ``ptp-drake detect``)."""

    #: Free camera: size (m) of the finite panel (x_W, y_W) centred at ``panel_center`` on the plane z_W = 0.
    #: On the arm the panel is the arm scene's (ArmConfig.panel_size).
    panel_size: list[float] = dc.field(default_factory=lambda: [2.0, 2.0])
    panel_center: list[float] = dc.field(default_factory=lambda: [0.0, 0.0])
    #: Diffuse grey level of the panel (0..1) and an optional texture image (PNG path, Drake's diffuse_map).
    panel_gray: float = 0.25
    panel_texture: str = ""
    #: Diameter (m) of a laser spot on the panel (a disc of that diameter is rendered).
    beam_diameter: float = 0.006
    #: Image channel the lasers show in: ``red``/``green`` lasers are rendered in that colour, ``gray`` white;
    #: ``red-excess``/``green-excess``: a red/green laser seen in its colour's excess over the two other channels
    #: (red - max(green, blue)), which a grey texture does not have (colour frames, demosaiced or 4:2:0 JPEG).
    channel: str = "red"
    #: Image formation (formation.py): Gaussian blur (px, defocus and beam profile), ambient light added
    #: to the scene, exposure gain, saturation level, Gaussian read noise and shot noise (std at full scale).
    blur_sigma_px: float = 0.8
    ambient: float = 0.05
    exposure: float = 1.0
    saturation: float = 1.0
    noise_std: float = 0.01
    shot_noise: float = 0.01
    #: Optional specular reflection of a spot elsewhere on the panel: [laser 1..N, dx (m), dy (m), intensity
    #: relative to the spot]; (dx, dy) in the panel frame. Empty: none.
    distractor: list[float] = dc.field(default_factory=list)
    #: Optional occluder in front of the lens: a black sphere [x_C, y_C, z_C (m), radius (m), t_start (s),
    #: t_end (s)] in the camera frame, present for t_start <= t < t_end. Empty: none.
    occluder: list[float] = dc.field(default_factory=list)
    #: Detector: smallest and largest blob area (px) and threshold in units of the estimated noise std
    #: above the local background (and of the clutter of that background, detect.py; at least ``min_contrast`` of
    #: full scale).
    min_area_px: int = 3
    max_area_px: int = 2000
    threshold_sigmas: float = 6.0
    min_contrast: float = 0.03
    #: Largest ratio of a blob's principal standard deviations (a round beam on a plane tilted by theta: 1/cos).
    max_elongation: float = 3.0
    #: Identification: a blob farther than this (px) from every laser's epipolar segment is rejected; the
    #: segment is the image of the ray between the depths ``depth_range`` (m, camera Z).
    epipolar_tolerance_px: float = 20.0
    depth_range: list[float] = dc.field(default_factory=lambda: [0.2, 2.5])
    #: The plane test of the identification (identify.py): the four spots must lie on one plane within this
    #: distance along their segments (px); 0 turns it off. It must cover the sensor model's error: a few tenths
    #: of a pixel with an exact or calibrated model, up to 12 px with the ideal model of intrinsics 3 % off
    #: (``coarse``, ``large-misalignment``: 20 px).
    plane_tolerance_px: float = 3.0
    #: Where the rendered loop's camera renders and the detector looks (and the accuracy sweep): ``epipolar``
    #: (the windows around the lasers' epipolar segments outside which identification accepts no blob, look.py;
    #: the frames kept by --save-frames show those windows, black elsewhere) or ``full`` (the whole image).
    #: ``ptp-drake detect`` and FrameRenderer.render (unless ``windowed``) look at whole frames.
    look_region: str = "epipolar"
    #: Lost-spot policy: the run ends with ``spot_lost`` when a spot stays lost longer than this (s).
    spot_timeout: float = 0.2

    def laser_rgba(self) -> np.ndarray:
        """Diffuse colour of the rendered spots (the laser's colour in ``channel``)."""
        return {"red": np.array([1.0, 0.0, 0.0, 1.0]), "green": np.array([0.0, 1.0, 0.0, 1.0])}.get(
            self.channel.removesuffix("-excess"), np.array([1.0, 1.0, 1.0, 1.0])
        )

    def _check_distractor(self, what: str) -> None:
        d = self.distractor
        ok = len(d) == 4 and int(d[0]) == d[0] and 1 <= d[0] <= MAX_LASERS and bool(np.all(np.isfinite(d)))
        if not (ok and d[3] > 0):
            raise ConfigError(
                f"{what}.distractor: takes [laser 1..{MAX_LASERS}, dx (m), dy (m), relative intensity > 0], got {show(d)}"
            )

    def validate(self, what: str = "sensing") -> "SensingConfig":
        """Check every field; ConfigError naming the field and its range."""

        def finite(name, lo=None, lo_open=False, hi=None):
            v = getattr(self, name)
            ok = isinstance(v, (int, float)) and math.isfinite(v)
            if ok and lo is not None:
                ok = v > lo if lo_open else v >= lo
            if ok and hi is not None:
                ok = v <= hi
            if not ok:
                rng = f"{'>' if lo_open else '>='} {lo}" if lo is not None else "finite"
                rng += f" and <= {hi}" if hi is not None else ""
                raise ConfigError(f"{what}.{name}: must be {rng}, got {show(v)}")

        for name, n in (("panel_size", 2), ("panel_center", 2), ("depth_range", 2)):
            v = getattr(self, name)
            if len(v) != n or not np.all(np.isfinite(np.asarray(v, float))):
                raise ConfigError(f"{what}.{name}: takes {n} finite numbers, got {show(v)}")
        if min(self.panel_size) <= 0:
            raise ConfigError(f"{what}.panel_size: must be > 0 m, got {show(self.panel_size)}")
        if not (0 < self.depth_range[0] < self.depth_range[1]):
            raise ConfigError(f"{what}.depth_range: needs 0 < Z_min < Z_max (m), got {show(self.depth_range)}")
        finite("panel_gray", 0.0, hi=1.0)
        finite("beam_diameter", 0.0, lo_open=True, hi=0.1)
        check_choice(self.channel, CHANNELS, f"{what}.channel")
        check_choice(self.look_region, LOOK_REGIONS, f"{what}.look_region")
        finite("blur_sigma_px", 0.0, hi=20.0)
        finite("ambient", 0.0, hi=1.0)
        finite("exposure", 0.0, lo_open=True)
        finite("saturation", 0.0, lo_open=True)
        finite("noise_std", 0.0, hi=0.5)
        finite("shot_noise", 0.0, hi=0.5)
        finite("threshold_sigmas", 0.0, lo_open=True)
        finite("min_contrast", 0.0, lo_open=True, hi=1.0)
        finite("max_elongation", 1.0)
        finite("epipolar_tolerance_px", 0.0, lo_open=True)
        finite("plane_tolerance_px", 0.0)
        finite("spot_timeout", 0.0)
        if not (isinstance(self.min_area_px, int) and 1 <= self.min_area_px <= self.max_area_px):
            raise ConfigError(
                f"{what}.min_area_px/max_area_px: need integers 1 <= min <= max, got {show(self.min_area_px)}, "
                f"{self.max_area_px}"
            )
        if self.panel_texture:
            from pathlib import Path

            if not Path(self.panel_texture).is_file():
                raise ConfigError(f"{what}.panel_texture: file {self.panel_texture} does not exist")
        if self.distractor:
            self._check_distractor(what)
        if self.occluder:
            o = self.occluder
            if len(o) != 6 or not np.all(np.isfinite(o)) or o[2] <= 0 or o[3] <= 0 or o[5] < o[4]:
                raise ConfigError(
                    f"{what}.occluder: takes [x_C, y_C, z_C > 0, radius > 0 (m), t_start, t_end >= t_start (s)], "
                    f"got {show(o)}"
                )
        return self
