"""What a robustness campaign draws: the campaign file (YAML through ``yaml_load_typed``) and the per-run draws.

Each run's draws come from ``numpy.random.SeedSequence([seed, run])`` alone, always in the same order and
always at unit scale (then multiplied by the deviations), so a run can be replayed from its index and the
results do not depend on the chunking or on the number of workers.

Conventions (those of ``ptp-drake stability``): the cross translation in metres and its roll-pitch-yaw in
degrees (Drake's RollPitchYaw, R_CL = Rz(yaw) Ry(pitch) Rx(roll)), both *added* to the scenario's;
each laser's direction error about X and Y of L in degrees (added to the scenario's, if any); the
intrinsic errors (K_u, K_v, U_0, V_0) of eq. 68, added to the scenario's; the initial tilt as the two
Appendix A angles (alpha_x, alpha_y) in degrees and the initial distance in metres; the estimated lens's
coefficients (OpenCV's k1 k2 p1 p2 k3 [k4 k5 k6], absolute) added to the scenario's estimate.

A ``box`` (:class:`UniformBox`) draws the same unit stream and maps each standard normal z to a uniform value
2 Phi(z) - 1 in [-1, 1], scaled by the box's half-widths: a uniform box of tolerances with the same random numbers
(common random numbers: the layout designer compares layouts on the same draws). A scenario whose
``cross.layout`` has N lasers draws N x 2 direction errors: lasers 1-4 (or 1-3) from the stream's 8 direction
normals, lasers 5..N from 2 (N - 4) more at the end of the run's stream, so the other draws do not depend on N.
"""

import copy
import dataclasses as dc
import math
import typing
from pathlib import Path

import numpy as np
from pydrake.common.yaml import yaml_load_typed
from scipy.special import ndtr

from ..choices import CAMPAIGN_ROUTES, LAWS, SENSING, check_choice
from ..config import Scenario, load_scenario
from ..config.camera_file import apply_camera_file
from ..errors import ConfigError
from ..features import FEATURE_SETS
from ..inputs import read_yaml_input
from .executor import available_cores, check_scheduler_address

#: Draw stream of one run, in order: translation (3), rpy (3), directions (4 x 2), intrinsics (4): standard
#: normals; tilt (2), distance (1): uniform in [0, 1); the noise seed: an integer in [0, 2^31 - 1); then, only
#: when ``distortion_std`` has a non-zero entry, one standard normal per coefficient of ``distortion_std`` (after
#: every other draw: the others are those of a campaign without it, bit for bit).
NOISE_SEED_BOUND = 2**31 - 1
#: Most rows (runs x feature sets x laws) of one campaign: the client assembles runs.csv, the summary and the
#: figures in memory, about 2.5 kB a row (measured), so 1,000,000 rows take about 2.5 GB (docs/campaign.md).
MAX_ROWS = 1_000_000
#: Most runs per chunk: the batched route holds about 100 kB per run of 750 steps while a chunk runs (measured),
#: so 10,000 runs take about 1 GB on each worker.
MAX_CHUNK_SIZE = 10_000
#: Most chunks of one campaign: each is a Dask task and two files, verified one by one on resume.
MAX_CHUNKS = 100_000
#: ``distortion_std``: every estimate of the box of +-DISTORTION_SIGMAS deviations around the scenario's estimate
#: must be invertible over the image (camera.check_undistortion), so that a drawn estimate is one in 370 per
#: coefficient beyond the checked range.
DISTORTION_SIGMAS = 3.0
#: Direction errors drawn in the run's first 18 normals (lasers 1-4); more lasers draw theirs at the end.
STREAM_LASERS = 4


@dc.dataclass
class UniformBox:
    """Half-widths of a uniform box of sensor errors around the scenario's values (``CampaignSpec.box``).

    ``translation`` (m) and ``rpy_deg`` (deg) per axis of the cross pose, ``direction_deg`` per laser and axis,
    ``intrinsics`` on K_u, K_v, U_0, V_0 (eq. 68), ``distortion`` (absolute, 5 or 8 coefficients; empty: the
    scenario's estimated lens in every run).
    """

    translation: list[float] = dc.field(default_factory=lambda: [0.0, 0.0, 0.0])
    rpy_deg: list[float] = dc.field(default_factory=lambda: [0.0, 0.0, 0.0])
    direction_deg: float = 0.0
    intrinsics: list[float] = dc.field(default_factory=lambda: [0.0, 0.0, 0.0, 0.0])
    distortion: list[float] = dc.field(default_factory=list)

    def validate(self, what: str = "box") -> "UniformBox":
        """Each half-width finite and >= 0, with 3, 3, 4 and 0, 5 or 8 entries; ConfigError naming the field."""
        for name, n in (("translation", (3,)), ("rpy_deg", (3,)), ("intrinsics", (4,)), ("distortion", (0, 5, 8))):
            v = getattr(self, name)
            ok = len(v) in n and all(isinstance(a, (int, float)) and math.isfinite(a) and a >= 0 for a in v)
            if not ok:
                raise ConfigError(
                    f"{what}.{name}: takes {' or '.join(map(str, n))} half-widths, each finite and >= 0, got {v}"
                )
        d = self.direction_deg
        if not (isinstance(d, (int, float)) and math.isfinite(d) and d >= 0):
            raise ConfigError(f"{what}.direction_deg: a half-width must be finite and >= 0 deg, got {d}")
        return self


@dc.dataclass
class CampaignSpec:
    """A campaign: feature sets x laws, a base scenario, N runs and the distributions of the draws.

    Deviations are standard deviations of zero-mean Gaussians added to the scenario's values
    (``translation_std`` in m per axis, ``rotation_std`` in deg per angle, ``direction_std`` in deg per laser
    and axis, ``intrinsics_std`` on each of K_u, K_v, U_0, V_0, ``distortion_std`` one absolute deviation per
    lens coefficient k1 k2 p1 p2 k3 [k4 k5 k6] of the estimated camera, 5 or 8 numbers, empty: the scenario's
    estimate in every run); ``max_tilt`` (deg) draws each Appendix A angle
    uniformly in [-max_tilt, max_tilt] and ``distance`` = [A, B] the initial distance uniformly in [A, B]
    (None / empty: the scenario's). ``noise`` (px), ``duration`` (s) and the faults ``latency_frames``,
    ``drop_rate`` (Scenario.faults: image latency in frames, probability of a lost frame) override the
    scenario's for every run. ``sensing``: ``analytic`` or ``rendered`` (rendered, formed and detected
    frames of ``ptp_drake.sensing``; Drake route only).
    ``route``: ``batched``, ``drake`` or None (batched where supported, else drake).
    ``surface``: a SurfaceConfig YAML file (config.surface.load_surface) replacing the scenario's part ("": keep it).
    The execution fields (``workers``, ``scheduler``, ``chunk_size``) do not change any result.
    """

    features: list[str] = dc.field(default_factory=lambda: ["corrected"])
    laws: list[str] = dc.field(default_factory=lambda: ["constant"])
    scenario: str = "ideal"
    #: A camera_info file (config.camera_file): the estimated camera of every run; "": the scenario's.
    camera: str = ""
    runs: int = 100
    seed: int = 0
    translation_std: float = 0.0
    rotation_std: float = 0.0
    direction_std: float = 0.0
    intrinsics_std: float = 0.0
    distortion_std: list[float] = dc.field(default_factory=list)
    noise: float | None = None
    max_tilt: float | None = None
    distance: list[float] = dc.field(default_factory=list)
    duration: float | None = None
    latency_frames: int | None = None
    drop_rate: float | None = None
    sensing: str = "analytic"
    route: str | None = None
    workers: int | None = None
    scheduler: str | None = None
    chunk_size: int = 0
    surface: str = ""
    #: A uniform box of sensor errors (half-widths) in place of the Gaussian deviations (which must then be 0).
    box: UniformBox | None = None

    #: Fields that change no result (a resumed campaign may change them).
    EXECUTION_FIELDS: typing.ClassVar[tuple] = ("workers", "scheduler", "chunk_size")

    def __post_init__(self):
        if isinstance(self.box, dict):  # campaign.json stores the box as a dict
            self.box = UniformBox(**self.box)

    def validate(self) -> "CampaignSpec":
        """Check every field (ConfigError naming it and its range) and the base scenario; returns self."""
        if not self.features:
            raise ConfigError("features: give at least one feature set")
        for f in self.features:
            if f not in FEATURE_SETS:
                raise ConfigError(f"features: unknown feature set {f!r}; choose among {', '.join(FEATURE_SETS)}")
        if not self.laws:
            raise ConfigError("law: give at least one law")
        for law in self.laws:
            check_choice(law, LAWS, "law")
        if len(set(self.features)) != len(self.features) or len(set(self.laws)) != len(self.laws):
            raise ConfigError("features/law: each feature set and law may be given once")
        if not (isinstance(self.runs, int) and not isinstance(self.runs, bool) and self.runs > 0):
            raise ConfigError(f"runs: N must be a positive integer, got {self.runs}")
        groups = len(self.features) * len(self.laws)
        if self.runs * groups > MAX_ROWS:
            raise ConfigError(
                f"runs: {self.runs} runs x {groups} feature set x law make {self.runs * groups} rows; at most "
                f"{MAX_ROWS:,} (runs.csv is assembled in memory, about 2.5 kB a row)"
            )
        if not (isinstance(self.seed, int) and self.seed >= 0):
            raise ConfigError(f"seed: must be a non-negative integer, got {self.seed}")
        for name, unit in (
            ("translation_std", "m"),
            ("rotation_std", "deg"),
            ("direction_std", "deg"),
            ("intrinsics_std", "(relative)"),
        ):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ConfigError(f"{name.replace('_', '-')}: a standard deviation must be >= 0 {unit}, got {v}")
        if self.noise is not None and not (math.isfinite(self.noise) and self.noise >= 0):
            raise ConfigError(f"noise: the pixel noise deviation must be >= 0 px, got {self.noise}")
        if self.max_tilt is not None and not (math.isfinite(self.max_tilt) and 0 <= self.max_tilt < 90):
            raise ConfigError(f"max-tilt: must be in [0, 90) deg, got {self.max_tilt}")
        if self.distance:
            if len(self.distance) != 2:
                raise ConfigError(f"distance: takes two numbers A B (m), got {self.distance}")
            a, b = self.distance
            if not (math.isfinite(a) and math.isfinite(b) and 0 < a <= b):
                raise ConfigError(f"distance: needs 0 < A <= B (m), got A = {a}, B = {b}")
        if self.duration is not None and not (math.isfinite(self.duration) and self.duration > 0):
            raise ConfigError(f"duration: must be > 0 s, got {self.duration}")
        if self.route is not None:
            check_choice(self.route, CAMPAIGN_ROUTES, "route")
        check_choice(self.sensing, SENSING, "sensing")
        self._validate_execution()
        self._check_box()
        self._check_distortion_std(self.base_scenario())
        return self

    def _check_box(self) -> None:
        """A box replaces the Gaussian deviations of the sensor: they must be 0 (or empty) with it."""
        if self.box is None:
            return
        self.box.validate()
        given = [n for n in ("translation_std", "rotation_std", "direction_std", "intrinsics_std") if getattr(self, n)]
        if given or self.distortion_std:
            raise ConfigError(
                f"box: replaces the Gaussian deviations; leave {', '.join(given) or 'distortion_std'} out with a box"
            )

    def lens_deviations(self) -> list[float]:
        """The deviations (or box half-widths) of the estimated lens's coefficients; empty: not drawn."""
        return list(self.box.distortion) if self.box is not None else list(self.distortion_std)

    def draws_distortion(self) -> bool:
        """True when the runs draw their estimated lens (a ``distortion_std`` or ``box.distortion`` entry > 0)."""
        return any(v > 0 for v in self.lens_deviations())

    def _check_distortion_std(self, base: Scenario) -> None:
        """5 or 8 finite deviations >= 0, and the estimates within DISTORTION_SIGMAS of the scenario's invertible."""
        from itertools import product

        from ..camera import check_undistortion

        d = self.lens_deviations()
        if not d:
            return
        if len(d) not in (5, 8) or not all(isinstance(v, (int, float)) and math.isfinite(v) and v >= 0 for v in d):
            raise ConfigError(
                f"distortion-std: takes 5 (k1 k2 p1 p2 k3) or 8 (k1 ... k6) absolute deviations >= 0, got {d}"
            )
        est = base.estimated_intrinsics()
        drawn = [j for j, v in enumerate(d) if v > 0]
        reach = 1.0 if self.box is not None else DISTORTION_SIGMAS  # a box's half-width is its farthest draw
        for signs in product((-1.0, 1.0), repeat=len(drawn)):
            e = [0.0] * len(d)
            for j, sgn in zip(drawn, signs):
                e[j] = sgn * reach * d[j]
            try:
                check_undistortion(est.with_distortion_error(e), "distortion-std")
            except ConfigError as exc:
                raise ConfigError(
                    f"distortion-std: the estimated lens {DISTORTION_SIGMAS:g} deviations off ({e}) is not "
                    f"invertible over the {est.width}x{est.height} image; use smaller deviations ({exc})"
                ) from None

    def _validate_execution(self) -> None:
        """The execution fields: workers within the cores, a scheduler address's form, the chunk size."""
        cores = available_cores()
        if self.workers is not None and not (
            isinstance(self.workers, int) and not isinstance(self.workers, bool) and 0 <= self.workers <= cores
        ):
            raise ConfigError(
                f"workers: must be in [0, {cores}] (0 = in this process; at most the {cores} cores this process may "
                f"use: each worker is a single-threaded process; for more, --scheduler a cluster), got {self.workers}"
            )
        if self.workers is not None and self.scheduler is not None:
            raise ConfigError("workers/scheduler: give either --workers N (a local cluster) or --scheduler ADDRESS")
        if self.scheduler is not None:
            check_scheduler_address(self.scheduler)
        if not (isinstance(self.chunk_size, int) and 0 <= self.chunk_size <= MAX_CHUNK_SIZE):
            raise ConfigError(
                f"chunk-size: must be in [0, {MAX_CHUNK_SIZE}] runs (0 = the route's default; a batched chunk holds "
                f"about 100 kB per run on its worker), got {self.chunk_size}"
            )

    def base_scenario(self) -> Scenario:
        """The scenario every run starts from, with ``noise`` and ``duration`` applied (validated)."""
        sc = load_scenario(self.scenario)
        if self.camera:
            sc = apply_camera_file(sc, self.camera)
        if self.noise is not None:
            sc.pixel_noise_std = float(self.noise)
        if self.duration is not None:
            sc.duration = float(self.duration)
        if self.latency_frames is not None:
            sc.faults.latency_frames = self.latency_frames
        if self.drop_rate is not None:
            sc.faults.drop_rate = float(self.drop_rate)
        return validated_scenario(sc, self.surface, self.scenario)

    def identity(self) -> dict:
        """The fields that determine the results (everything but the execution fields)."""
        d = dc.asdict(self)
        for k in self.EXECUTION_FIELDS:
            d.pop(k)
        if not self.draws_distortion():  # the campaigns without it keep their hash
            d.pop("distortion_std")
        if self.box is None:  # likewise the campaigns without a box
            d.pop("box")
        return d


def load_campaign(path: str | Path) -> CampaignSpec:
    """A CampaignSpec from a YAML file (checked by inputs.read_yaml_input, then Drake's ``yaml_load_typed``: an
    unknown field is bad input)."""
    text = read_yaml_input(path, "config")  # missing, binary, repeated keys, syntax: one line
    try:
        return yaml_load_typed(schema=CampaignSpec, data=text)
    except Exception as exc:  # Drake raises RuntimeError naming the YAML location and the field
        raise ConfigError(f"config: cannot read {path}: {exc}") from None


@dc.dataclass
class Draws:
    """The draws of a set of runs (one row per run), in the units of runs.csv."""

    run: np.ndarray  # (N,) int
    translation: np.ndarray  # (N, 3) m, the cross translation (scenario's + drawn)
    rpy_deg: np.ndarray  # (N, 3) deg
    direction_deg: np.ndarray | None  # (N, lasers, 2) deg, or None (parallel lasers in every run)
    intrinsics_error: np.ndarray  # (N, 4) K_u, K_v, U_0, V_0
    tilt_deg: np.ndarray  # (N, 2) alpha_x, alpha_y
    distance: np.ndarray  # (N,) m
    seed: np.ndarray  # (N,) int, seed of the run's pixel noise
    #: (N, 5 or 8) drawn error of the estimated lens coefficients, added to the scenario's estimate; None: not drawn.
    distortion_error: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.run)

    def scenario(self, base: Scenario, i: int) -> Scenario:
        """The Scenario of row ``i`` (for the Drake route; not validated)."""
        sc = copy.deepcopy(base)
        sc.cross.translation = [float(v) for v in self.translation[i]]
        sc.cross.rpy_deg = [float(v) for v in self.rpy_deg[i]]
        if self.direction_deg is not None:
            sc.cross.direction_errors_deg = [[float(a), float(b)] for a, b in self.direction_deg[i]]
        sc.intrinsics_error = [float(v) for v in self.intrinsics_error[i]]
        sc.initial_tilt_deg = [float(v) for v in self.tilt_deg[i]]
        sc.initial_distance = float(self.distance[i])
        sc.seed = int(self.seed[i])
        if self.distortion_error is not None:
            e = [float(v) for v in self.distortion_error[i]]
            if sc.estimated_camera is not None:
                sc.estimated_camera = sc.estimated_camera.with_distortion_error(e)
            else:
                n = max(len(e), len(sc.distortion_error))
                base_error = list(sc.distortion_error) + [0.0] * (n - len(sc.distortion_error))
                sc.distortion_error = [a + b for a, b in zip(base_error, e + [0.0] * (n - len(e)))]
        return sc


def _unit_stream(spec: CampaignSpec, runs: np.ndarray, n_lasers: int) -> tuple:
    """(z (n, 18), u (n, 3), noise seeds (n,), lens normals or None, extra direction normals (n, 2 (N - 4)))
    of each run, from SeedSequence([seed, run]) in the order of NOISE_SEED_BOUND's comment."""
    n, n_lens, extra = len(runs), len(spec.lens_deviations()), 2 * max(0, n_lasers - STREAM_LASERS)
    z, u, more = np.empty((n, 18)), np.empty((n, 3)), np.empty((n, extra))
    seeds = np.empty(n, np.int64)
    lens = np.empty((n, n_lens)) if spec.draws_distortion() else None
    for i, r in enumerate(runs):
        rng = np.random.default_rng(np.random.SeedSequence([spec.seed, int(r)]))
        z[i] = rng.standard_normal(18)
        u[i] = rng.random(3)
        seeds[i] = rng.integers(0, NOISE_SEED_BOUND)
        if lens is not None:  # after every other draw of the run (NOISE_SEED_BOUND's comment)
            lens[i] = rng.standard_normal(n_lens)
        if extra:  # lasers 5..N: after every other draw (the draws of lasers 1-4 do not depend on N)
            more[i] = rng.standard_normal(extra)
    return z, u, seeds, lens, more


def _scales(spec: CampaignSpec) -> tuple:
    """(translation (3,), rpy (3,), direction, intrinsics (4,), lens) multipliers of the unit draws."""
    if spec.box is None:
        t, r, d, k = spec.translation_std, spec.rotation_std, spec.direction_std, spec.intrinsics_std
        return np.full(3, t), np.full(3, r), d, np.full(4, k), np.asarray(spec.distortion_std, float)
    b = spec.box
    half = [np.asarray(v, float) for v in (b.translation, b.rpy_deg, b.intrinsics, b.distortion)]
    return half[0], half[1], float(b.direction_deg), half[2], half[3]


def draw_runs(spec: CampaignSpec, runs, base: Scenario | None = None) -> Draws:
    """The draws of the runs ``runs`` (indices), each from SeedSequence([seed, run]) alone (module docstring:
    N x 2 direction errors for the N lasers of the scenario's layout; a box maps the normals to uniforms)."""
    base = spec.base_scenario() if base is None else base
    runs = np.asarray(runs, int).reshape(-1)
    n, n_lasers = len(runs), base.cross.n_lasers
    z, u, seeds, lens, more = _unit_stream(spec, runs, n_lasers)
    if spec.box is not None:  # the same stream, uniform in [-1, 1]: 2 Phi(z) - 1
        z, more = 2.0 * ndtr(z) - 1.0, 2.0 * ndtr(more) - 1.0
        lens = None if lens is None else 2.0 * ndtr(lens) - 1.0
    t_scale, r_scale, d_scale, k_scale, lens_scale = _scales(spec)
    cross = base.cross
    base_dir = cross.direction_errors_deg
    direction = None
    if d_scale > 0 or base_dir:
        d0 = np.asarray(base_dir, float) if base_dir else np.zeros((n_lasers, 2))
        unit = np.concatenate([z[:, 6:14].reshape(n, 4, 2)[:, : min(n_lasers, 4)], more.reshape(n, -1, 2)], axis=1)
        direction = d0 + d_scale * unit
    if spec.max_tilt is not None:
        tilt = spec.max_tilt * (2.0 * u[:, :2] - 1.0)
    else:
        tilt = np.tile(np.asarray(base.initial_tilt_deg, float), (n, 1))
    if spec.distance:
        a, b = spec.distance
        distance = a + (b - a) * u[:, 2]
    else:
        distance = np.full(n, float(base.initial_distance))
    return Draws(
        run=runs,
        translation=np.asarray(cross.translation, float) + t_scale * z[:, 0:3],
        rpy_deg=np.asarray(cross.rpy_deg, float) + r_scale * z[:, 3:6],
        direction_deg=direction,
        intrinsics_error=np.asarray(base.intrinsics_error, float) + k_scale * z[:, 14:18],
        tilt_deg=tilt,
        distance=distance,
        seed=seeds,
        distortion_error=None if lens is None else lens_scale * lens,
    )


def validated_scenario(sc: Scenario, surface: str, name: str) -> Scenario:
    """``sc`` on the surface file ``surface`` (empty: its own), validated; ConfigError prefixed by ``scenario NAME``."""
    if surface:
        from ..config.surface import load_surface

        sc.surface = load_surface(surface)
    try:
        return sc.validate()
    except ConfigError as exc:
        raise ConfigError(f"scenario {name}: {exc}") from None
