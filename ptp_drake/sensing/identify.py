"""Identification of the blobs: each laser's epipolar segment, from the sensor model (paper Figs. 6, 9).

A laser's spot moves, as the depth of the plane changes, along the image of its ray p_CO + mu u_C: a
straight line through the laser's vanishing point (the image of u_C). Only the part of positive depth
is seen, a half-line ending at the vanishing point; for lasers parallel to the optical axis lasers 1
and 3 (and 2 and 4) share one line, on opposite sides of the vanishing point (the principal point).
We use the segment of the ray between the camera depths Z_min and Z_max of ``depth_range``, which
keeps those half-lines apart.

Assignment (:func:`identify`): a blob is a candidate for laser i when it lies within
``tolerance_px`` of i's segment. Laser i gets blob b iff b is i's only candidate and i is b's only
laser; a laser with no candidate is ``missing``, one with several, or whose blob is also another
laser's candidate, is ``ambiguous``; blobs near no segment are rejected. Nothing is ever guessed: an
ambiguous laser is reported invalid, not assigned.

The sensor's redundancy (with ``plane_tolerance_px``): N rays on one plane of three parameters leave N - 3
conditions the N spots must meet besides their epipolar lines (one for the paper's four lasers, none for three).
When every laser has a candidate, each set of N distinct candidates (at most MAX_CANDIDATES per laser, the
brightest, fewer when the sets would exceed MAX_SETS) is triangulated on the model's
rays and fitted with one plane (Sensor.triangulate, Sensor.fit_plane); its residual is, per laser, the
distance along the segment (px) between the blob and the fitted plane's spot (Sensor.spots), and a set is
consistent when its largest residual is within ``plane_tolerance_px``. A laser is ``ok`` when every
consistent set gives it the same blob, else ``ambiguous``; with no consistent set every laser is
``ambiguous`` and :attr:`Identification.reason` says why (one residual condition cannot tell which of the
four spots is wrong). A frame with a laser without candidate has no redundancy left: the rule above applies.

The sensor model is an explicit input (:class:`EpipolarModel`: a :class:`ptp_drake.sensor.Sensor`, its
laser rays p_CO, u_C in the camera frame and intrinsics, with a depth range), so a calibrated model can
replace the scenario's (:meth:`EpipolarModel.from_scenario`: the paper's ideal model, Sensor.ideal: the
scenario's cross and laser directions with the ESTIMATED intrinsics).
"""

from __future__ import annotations

import dataclasses as dc
import itertools
from dataclasses import dataclass, field

import numpy as np

from ..camera import normalize, project, undistort_pixels
from ..config import Intrinsics, Scenario
from ..errors import ServoTermination
from ..sensor import Sensor

#: A blob's size may be this factor smaller than a spot's at its depth, or SIZE_RATIO_MAX larger (a defocused
#: spot; identify).
SIZE_RATIO = 2.0
SIZE_RATIO_MAX = 3.0
#: Largest ratio of the principal standard deviations of a blob larger than SIZE_RATIO times a spot (a defocused
#: spot is round; a spot half hidden by an edge is not).
DEFOCUS_MAX_ELONGATION = 1.5
#: Candidates per laser tried by the plane test (the brightest ones).
MAX_CANDIDATES = 4
#: Most sets of candidates the plane test triangulates (4^4 = 256 for the paper's cross); with more lasers the
#: lasers with the most candidates keep fewer of them until the product fits.
MAX_SETS = 1024
#: Words for the number of lasers in the messages ("all four spots identified").
_WORDS = {3: "three", 4: "four", 5: "five", 6: "six", 7: "seven", 8: "eight", 9: "nine", 10: "ten"}


def count_word(n: int) -> str:
    """``n`` in words up to ten ("four"), else in digits."""
    return _WORDS.get(int(n), str(int(n)))


#: Status of a laser after identification.
STATUS_OK, STATUS_MISSING, STATUS_AMBIGUOUS = "ok", "missing", "ambiguous"


@dataclass
class EpipolarModel:
    """The identification's view of a sensor: its laser rays and intrinsics with a depth range (m).

    Treat it as immutable: the segments (Sensor.segments) are computed once.
    """

    sensor: Sensor
    depth_range: tuple[float, float] = (0.2, 2.5)

    def __post_init__(self):
        self.depth_range = (float(self.depth_range[0]), float(self.depth_range[1]))
        pinhole = self.sensor
        if self.sensor.intrinsics.has_distortion():  # the segments are straight in the undistorted image
            pinhole = dc.replace(self.sensor, intrinsics=self.sensor.intrinsics.pinhole())
        self._segments = pinhole.segments(self.depth_range)  # checks the range and the directions

    @property
    def n_lasers(self) -> int:
        """N, the number of lasers of the sensor."""
        return self.sensor.n_lasers

    def undistorted(self, pixels: np.ndarray) -> np.ndarray:
        """Pixels (n, 2) of the image undistorted with the sensor's estimated camera, in the pixels of its pinhole
        K (camera.undistort_pixels): where the segments are straight. The pixels themselves without distortion."""
        return undistort_pixels(self.intrinsics, np.asarray(pixels, float).reshape(-1, 2))

    @classmethod
    def from_scenario(cls, scenario: Scenario) -> EpipolarModel:
        """The paper's ideal model of the scenario (Sensor.ideal: its cross, estimated intrinsics), its depth range."""
        z = scenario.sensing.depth_range
        return cls(Sensor.ideal(scenario), (float(z[0]), float(z[1])))

    @property
    def intrinsics(self) -> Intrinsics:
        """The sensor's (estimated) intrinsics."""
        return self.sensor.intrinsics

    def segments(self) -> np.ndarray:
        """Pixel end points (N, 2, 2) of each laser's segment: [i, 0] at Z_min, [i, 1] at Z_max (a copy), in the
        undistorted image (:meth:`undistorted`)."""
        return self._segments.copy()

    def image_segments(self, n: int = 65) -> np.ndarray:
        """(N, n, 2) pixels along each laser's segment as the camera sees it (through the estimated lens, a curve
        when it distorts): the projections of its ray's points at n depths from Z_min to Z_max (1/Z affine)."""
        s = np.linspace(0.0, 1.0, n)
        z0, z1 = self.depth_range
        depths = 1.0 / ((1.0 - s) / z0 + s / z1)
        return np.stack([project(self.intrinsics, self.sensor.points_at_depth(z)) for z in depths], axis=1)

    def vanishing_points(self) -> np.ndarray:
        """Pixels (N x 2) of the lasers' vanishing points (the end of each half-line of positive depth)."""
        return self.sensor.vanishing_points()

    def focal_px(self) -> float:
        """Mean focal length (px) of the intrinsics."""
        return 0.5 * (self.intrinsics.fku + self.intrinsics.fkv)

    def depths(self, pixels: np.ndarray) -> np.ndarray:
        """Camera depth Z (N, n) of each laser's ray point nearest (in the image) to each pixel (n, 2), from its
        place along the segment (perspective: 1/Z is affine along the image of the ray), clipped to depth_range."""
        px = self.undistorted(pixels)
        seg = self._segments
        a, d = seg[:, 0], seg[:, 1] - seg[:, 0]
        s = np.clip(np.einsum("inj,ij->in", px[None] - a[:, None], d) / np.einsum("ij,ij->i", d, d)[:, None], 0, 1)
        z0, z1 = self.depth_range
        return 1.0 / ((1 - s) / z0 + s / z1)

    def plane_residuals(self, pixels: np.ndarray) -> np.ndarray:
        """Per laser, the distance along its segment (px) between pixels (N, 2) and the spot of the plane fitted to
        their triangulated points (Sensor.triangulate, Sensor.fit_plane, Sensor.spots); inf if no plane fits."""
        sensor = self.sensor
        x = normalize(sensor.intrinsics, np.asarray(pixels, float).reshape(-1, 2))
        try:
            Z = sensor.triangulate(x)[:, 2]
            a, b, g = sensor.fit_plane(x)[:3]
            Z_fit = sensor.spots(np.array([-a, -b, 1.0]), -g)[:, 2]  # the plane Z = g + b Y + a X (eq. 41)
        except ServoTermination:  # no plane in front of every laser
            return np.full(self.n_lasers, np.inf)
        if not (np.all(Z > 0) and np.all(Z_fit > 0)):
            return np.full(self.n_lasers, np.inf)
        z0, z1 = self.depth_range
        length = np.linalg.norm(self._segments[:, 1] - self._segments[:, 0], axis=1)
        return length * np.abs(1.0 / Z - 1.0 / Z_fit) / (1.0 / z0 - 1.0 / z1)  # 1/Z is affine along a segment

    def distances(self, pixels: np.ndarray) -> np.ndarray:
        """Distance (px, shape (N, n)) of each pixel (n, 2) of the image to each laser's segment (undistorted)."""
        px = self.undistorted(pixels)
        seg = self._segments
        a, d = seg[:, 0], seg[:, 1] - seg[:, 0]  # (N, 2)
        rel = px[None, :, :] - a[:, None, :]  # (N, n, 2)
        s = np.clip(np.einsum("inj,ij->in", rel, d) / np.einsum("ij,ij->i", d, d)[:, None], 0.0, 1.0)
        return np.linalg.norm(rel - s[..., None] * d[:, None, :], axis=2)


@dataclass
class Identification:
    """Blobs assigned to lasers 1..N: pixels (N, 2) (NaN where not valid), valid flags and a status each."""

    pixels: np.ndarray
    valid: np.ndarray
    status: list[str]
    #: Index of the blob given to each laser (-1: none) and the blobs near no segment.
    blob_of_laser: np.ndarray
    rejected: list[int] = field(default_factory=list)
    #: Distances (N, n) of the blobs to the segments (px).
    distances: np.ndarray = field(default_factory=lambda: np.zeros((4, 0)))
    #: Why the lasers are not ok beyond their candidates (the plane test), "" if nothing to add.
    reason: str = ""
    #: Largest along-segment residual (px) of the plane through the N reported spots (None: not tested).
    plane_residual_px: float | None = None

    @property
    def all_valid(self) -> bool:
        """True when every laser was identified."""
        return bool(np.all(self.valid))

    def message(self) -> str:
        """One line: which lasers were found, missing or ambiguous, and how many blobs were rejected."""
        bad = [f"laser {i + 1} {s}" for i, s in enumerate(self.status) if s != STATUS_OK]
        text = f"all {count_word(len(self.status))} spots identified" if not bad else "; ".join(bad)
        if self.reason:
            text += f" ({self.reason})"
        if self.rejected:
            text += f"; {len(self.rejected)} blob(s) far from every epipolar line rejected"
        return text


def identify(
    centroids: np.ndarray,
    model: EpipolarModel,
    tolerance_px: float = 20.0,
    blob_sigma_px: np.ndarray | None = None,
    beam_sigma_m: float | None = None,
    blur_sigma_px: float = 0.0,
    plane_tolerance_px: float | None = None,
    peaks: np.ndarray | None = None,
    blob_major_px: np.ndarray | None = None,
) -> Identification:
    """Assign blob centroids (n, 2) to the N lasers of the model by their epipolar segments (see the module docstring).

    With ``blob_sigma_px`` (each blob's minor standard deviation, px) and ``beam_sigma_m`` (the beam's, m:
    a quarter of its 1/e^2 diameter), a blob is a laser's candidate only if its size fits a spot at the
    depth its place on the segment implies: sigma within SIZE_RATIO of s = sqrt((f sigma_beam / Z)^2 + blur^2
    + 1/12) (the minor axis is not stretched by the plane's tilt). ``plane_tolerance_px``: the plane test (module
    docstring; None: off), trying the MAX_CANDIDATES brightest candidates by ``peaks`` (n,); it also tries blobs up
    to SIZE_RATIO_MAX s (a defocused spot) that are round (major / minor standard deviation at most
    DEFOCUS_MAX_ELONGATION, ``blob_major_px``), which it alone can accept: without a consistent set of N they
    are dropped and the identification is made again on the others.
    """
    c = np.asarray(centroids, float).reshape(-1, 2)
    n = len(c)
    dist = model.distances(c) if n else np.zeros((model.n_lasers, 0))
    cand = dist <= tolerance_px
    strict = cand.copy()
    if blob_sigma_px is not None and beam_sigma_m is not None and n:
        expected = np.sqrt((model.focal_px() * beam_sigma_m / model.depths(c)) ** 2 + blur_sigma_px**2 + 1 / 12)
        ratio = np.asarray(blob_sigma_px, float)[None, :] / expected
        strict &= (ratio <= SIZE_RATIO) & (ratio >= 1.0 / SIZE_RATIO)
        round_ = True if blob_major_px is None else np.asarray(blob_major_px) <= DEFOCUS_MAX_ELONGATION * blob_sigma_px
        cand &= strict | ((ratio <= SIZE_RATIO_MAX) & round_)
    if plane_tolerance_px is not None:
        rejected = [int(b) for b in range(n) if not cand[:, b].any()]
        for k, trial in enumerate((cand, strict)):
            last = k == 1 or not (cand != strict).any()
            if trial.any(axis=1).all():
                ident = _plane_identify(c, trial, model, float(plane_tolerance_px), peaks, rejected, dist)
                if ident.valid.any() or last:
                    return ident
            if last:
                break
    return _unique_identify(c, strict, dist)


def _unique_identify(c, cand, dist) -> Identification:
    """identify without the plane test: laser i gets blob b iff b is i's only candidate and i is b's only laser."""
    rejected = [int(b) for b in range(len(c)) if not cand[:, b].any()]
    N = len(cand)
    pixels = np.full((N, 2), np.nan)
    valid = np.zeros(N, bool)
    status, blob_of = [], np.full(N, -1, int)
    for i in range(N):
        blobs_i = np.flatnonzero(cand[i])
        if len(blobs_i) == 0:
            status.append(STATUS_MISSING)
        elif len(blobs_i) == 1 and cand[:, blobs_i[0]].sum() == 1:
            status.append(STATUS_OK)
            valid[i], blob_of[i] = True, blobs_i[0]
            pixels[i] = c[blobs_i[0]]
        else:
            status.append(STATUS_AMBIGUOUS)
    return Identification(pixels, valid, status, blob_of, rejected, dist)


def _candidate_lists(cand, peaks) -> list[list[int]]:
    """Each laser's candidates tried by the plane test: the MAX_CANDIDATES brightest, and fewer (one at a time off
    the laser with the most) while the sets would exceed MAX_SETS."""
    order = np.zeros(cand.shape[1]) if peaks is None else -np.asarray(peaks, float)
    lists = [[int(b) for b in sorted(np.flatnonzero(row), key=lambda b: order[b])[:MAX_CANDIDATES]] for row in cand]
    while np.prod([len(x) for x in lists], dtype=float) > MAX_SETS:
        longest = max(range(len(lists)), key=lambda i: len(lists[i]))
        lists[longest] = lists[longest][:-1]
    return lists


def _plane_identify(c, cand, model: EpipolarModel, tol: float, peaks, rejected, dist) -> Identification:
    """identify's plane test (module docstring): every laser has a candidate."""
    N = len(cand)
    lists = _candidate_lists(cand, peaks)
    consistent, best = [], np.inf
    for combo in itertools.product(*lists):
        if len(set(combo)) < N:
            continue
        r = float(model.plane_residuals(c[list(combo)]).max())
        best = min(best, r)
        if r <= tol:
            consistent.append((combo, r))
    pixels, valid = np.full((N, 2), np.nan), np.zeros(N, bool)
    status, blob_of = [STATUS_AMBIGUOUS] * N, np.full(N, -1, int)
    word = count_word(N)
    if not consistent:
        why = f"no set of {word} candidates lies on one plane: residual {best:.2f} px > {tol:g} px"
        return Identification(pixels, valid, status, blob_of, rejected, dist, why if np.isfinite(best) else
                              f"no set of {word} candidates fits a plane in front of the camera")  # fmt: skip
    for i in range(N):
        mine = {combo[i] for combo, _ in consistent}
        if len(mine) == 1:
            status[i], valid[i], blob_of[i] = STATUS_OK, True, mine.pop()
            pixels[i] = c[blob_of[i]]
    why = "" if valid.all() else f"{len(consistent)} sets of {word} candidates lie on one plane within {tol:g} px"
    res = min(r for _, r in consistent) if valid.all() and len(consistent) == 1 else None
    return Identification(pixels, valid, status, blob_of, rejected, dist, why, res)
