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

The sensor model is an explicit input (:class:`EpipolarModel`: a :class:`ptp_drake.sensor.Sensor`, its
laser rays p_CO, u_C in the camera frame and intrinsics, with a depth range), so a calibrated model can
replace the scenario's (:meth:`EpipolarModel.from_scenario`: the paper's ideal model, Sensor.ideal: the
scenario's cross and laser directions with the ESTIMATED intrinsics).
"""

from __future__ import annotations

import dataclasses as dc
from dataclasses import dataclass, field

import numpy as np

from ..camera import project, undistort_pixels
from ..config import Intrinsics, Scenario
from ..sensor import Sensor

#: A blob's size may differ from a spot's at its depth by this factor (identify).
SIZE_RATIO = 2.0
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
        """Pixel end points (4, 2, 2) of each laser's segment: [i, 0] at Z_min, [i, 1] at Z_max (a copy), in the
        undistorted image (:meth:`undistorted`)."""
        return self._segments.copy()

    def image_segments(self, n: int = 65) -> np.ndarray:
        """(4, n, 2) pixels along each laser's segment as the camera sees it (through the estimated lens, a curve
        when it distorts): the projections of its ray's points at n depths from Z_min to Z_max (1/Z affine)."""
        s = np.linspace(0.0, 1.0, n)
        z0, z1 = self.depth_range
        depths = 1.0 / ((1.0 - s) / z0 + s / z1)
        return np.stack([project(self.intrinsics, self.sensor.points_at_depth(z)) for z in depths], axis=1)

    def vanishing_points(self) -> np.ndarray:
        """Pixels (4x2) of the lasers' vanishing points (the end of each half-line of positive depth)."""
        return self.sensor.vanishing_points()

    def focal_px(self) -> float:
        """Mean focal length (px) of the intrinsics."""
        return 0.5 * (self.intrinsics.fku + self.intrinsics.fkv)

    def depths(self, pixels: np.ndarray) -> np.ndarray:
        """Camera depth Z (4, n) of each laser's ray point nearest (in the image) to each pixel (n, 2), from its
        place along the segment (perspective: 1/Z is affine along the image of the ray), clipped to depth_range."""
        px = self.undistorted(pixels)
        seg = self._segments
        a, d = seg[:, 0], seg[:, 1] - seg[:, 0]
        s = np.clip(np.einsum("inj,ij->in", px[None] - a[:, None], d) / np.einsum("ij,ij->i", d, d)[:, None], 0, 1)
        z0, z1 = self.depth_range
        return 1.0 / ((1 - s) / z0 + s / z1)

    def distances(self, pixels: np.ndarray) -> np.ndarray:
        """Distance (px, shape (4, n)) of each pixel (n, 2) of the image to each laser's segment (undistorted)."""
        px = self.undistorted(pixels)
        seg = self._segments
        a, d = seg[:, 0], seg[:, 1] - seg[:, 0]  # (4, 2)
        rel = px[None, :, :] - a[:, None, :]  # (4, n, 2)
        s = np.clip(np.einsum("inj,ij->in", rel, d) / np.einsum("ij,ij->i", d, d)[:, None], 0.0, 1.0)
        return np.linalg.norm(rel - s[..., None] * d[:, None, :], axis=2)


@dataclass
class Identification:
    """Blobs assigned to lasers 1-4: pixels (4, 2) (NaN where not valid), valid flags and a status each."""

    pixels: np.ndarray
    valid: np.ndarray
    status: list[str]
    #: Index of the blob given to each laser (-1: none) and the blobs near no segment.
    blob_of_laser: np.ndarray
    rejected: list[int] = field(default_factory=list)
    #: Distances (4, n) of the blobs to the segments (px).
    distances: np.ndarray = field(default_factory=lambda: np.zeros((4, 0)))

    @property
    def all_valid(self) -> bool:
        """True when all four lasers were identified."""
        return bool(np.all(self.valid))

    def message(self) -> str:
        """One line: which lasers were found, missing or ambiguous, and how many blobs were rejected."""
        bad = [f"laser {i + 1} {s}" for i, s in enumerate(self.status) if s != STATUS_OK]
        text = "all four spots identified" if not bad else "; ".join(bad)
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
) -> Identification:
    """Assign blob centroids (n, 2) to the four lasers by their epipolar segments (see the module docstring).

    With ``blob_sigma_px`` (each blob's minor standard deviation, px) and ``beam_sigma_m`` (the beam's, m:
    a quarter of its 1/e^2 diameter), a blob is a laser's candidate only if its size fits a spot at the
    depth its place on the segment implies: sigma within SIZE_RATIO of sqrt((f sigma_beam / Z)^2 + blur^2
    + 1/12) (the minor axis is not stretched by the plane's tilt).
    """
    c = np.asarray(centroids, float).reshape(-1, 2)
    n = len(c)
    dist = model.distances(c) if n else np.zeros((4, 0))
    cand = dist <= tolerance_px
    if blob_sigma_px is not None and beam_sigma_m is not None and n:
        expected = np.sqrt((model.focal_px() * beam_sigma_m / model.depths(c)) ** 2 + blur_sigma_px**2 + 1 / 12)
        ratio = np.asarray(blob_sigma_px, float)[None, :] / expected
        cand &= (ratio <= SIZE_RATIO) & (ratio >= 1.0 / SIZE_RATIO)
    pixels = np.full((4, 2), np.nan)
    valid = np.zeros(4, bool)
    status, blob_of = [], np.full(4, -1, int)
    for i in range(4):
        blobs_i = np.flatnonzero(cand[i])
        if len(blobs_i) == 0:
            status.append(STATUS_MISSING)
        elif len(blobs_i) == 1 and cand[:, blobs_i[0]].sum() == 1:
            status.append(STATUS_OK)
            valid[i], blob_of[i] = True, blobs_i[0]
            pixels[i] = c[blobs_i[0]]
        else:
            status.append(STATUS_AMBIGUOUS)
    rejected = [int(b) for b in range(n) if not cand[:, b].any()]
    return Identification(pixels, valid, status, blob_of, rejected, dist)
