"""Spot detector: adaptive threshold, connected components (OpenCV), intensity-weighted sub-pixel centroids.

Pixel convention: OpenCV's, the centre of the top-left pixel is (0, 0); a centroid (u, v) is (column, row)
(the convention of ``ptp_drake.camera.project`` and of the rendered frames, render.camera_info).

Steps (:func:`detect_blobs`): the local background is the grey opening of the image by a
``BACKGROUND_KERNEL``-pixel square (it follows the ambient level, the panel's shading and its edges;
the white top-hat is the image minus it); the noise std is the MAD of neighbouring-pixel differences;
a pixel is a candidate when its top-hat exceeds ``threshold_sigmas`` noise stds, the clutter of the
top-hat (its median plus CLUTTER_SIGMAS robust stds: a textured panel's blobs) and ``min_contrast``;
8-connected components (OpenCV) of ``min_area_px`` to ``max_area_px`` pixels are blobs; each blob is cut to
its spot (_peak_part: not merged with a dimmer neighbour it touches) and its centre is the centroid of
(top-hat - the plane through a ring around the spot) over the spot grown by ``MARGIN_PX`` pixels, so the
blurred tails count. A blob cut by the image border is measured in a window mirrored at the border (iterated:
the window is symmetric about the centre found), and dropped if its centre is within BORDER_MIN_PX of the
image's edge. A blob whose peak above its ring is below the threshold (a lit band beside a shadow, which the
top-hat lifts), more elongated than ``max_elongation`` (ratio of the principal standard deviations of its
intensity), flat-topped below saturation (more than MAX_PLATEAU of its pixels above half its peak) or a
sidelobe of a brighter blob (_drop_sidelobes) is not a beam and is dropped. :func:`detect` adds the
identification (identify.py, with its plane test): image in, per-laser pixels and validity out.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from ..choices import CHANNELS, check_choice
from ..config.sensing import SensingConfig
from ..errors import ConfigError
from .identify import EpipolarModel, Identification, identify

#: Side (px) of the square of the grey opening giving the local background (wider than any spot).
BACKGROUND_KERNEL = 31
#: Pixels added around a thresholded blob for its centroid (the blurred tails below the threshold).
MARGIN_PX = 2
#: Width (px) of the ring around a blob whose median is the blob's own background.
RING_PX = 3
#: A blob cut by the image border is measured (mirrored window) only if its centre is this far from the
#: image's edge (px; the edge is half a pixel outside the outer pixel centres).
BORDER_MIN_PX = 1.5
#: The threshold is at least the median of the looked top-hat plus CLUTTER_SIGMAS of its robust spread
#: (1.4826 MAD): a textured panel's blobs set it, not the pixel noise alone.
CLUTTER_SIGMAS = 5.0
#: A blob is measured on the disc a round spot of its peak and of its area above SPLIT_FRACTION of the peak would
#: cover down to the threshold (_peak_part): a spot is not merged with a dimmer neighbour it touches.
SPLIT_FRACTION = 0.5
#: A blob within SIDELOBE_PX (px; a 4:2:0 JPEG's 16 px block) of one SIDELOBE_RATIO times brighter is dropped.
SIDELOBE_PX = 16.0
SIDELOBE_RATIO = 4.0
#: Largest fraction of a blob's pixels at or above half its peak, unless it reaches saturation: a Gaussian
#: beam thresholded at 1/7 of its peak has 0.36, a flat patch close to 1 (a saturated beam is flat too).
MAX_PLATEAU = 0.8
#: The flat-top test applies to blobs whose peak is at least this many thresholds: a Gaussian beam thresholded
#: at T has ln 2 / ln(peak / T) of its pixels above half its peak, under MAX_PLATEAU from peak = 2.4 T; a
#: dimmer one may have them all (a beam of peak 2 to 2.4 T can be taken for flat).
PLATEAU_MIN_PEAK = 2.0
#: A ring of at least this many pixels gives a blob a plane background (ring_background), else its mean.
RING_MIN_PLANE = 12
#: The noise std is estimated on every NOISE_STRIDE-th row.
NOISE_STRIDE = 4
_KERNEL_BACKGROUND = cv2.getStructuringElement(cv2.MORPH_RECT, (BACKGROUND_KERNEL, BACKGROUND_KERNEL))
_KERNEL_3 = np.ones((3, 3), np.uint8)
_KERNEL_MARGIN = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * MARGIN_PX + 1,) * 2)
_KERNEL_RING = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * (MARGIN_PX + RING_PX) + 1,) * 2)


@dataclass
class DetectorParams:
    """Thresholds of the detector (from a SensingConfig with :meth:`from_sensing`)."""

    min_area_px: int = 3
    max_area_px: int = 2000
    threshold_sigmas: float = 6.0
    min_contrast: float = 0.03
    #: Largest ratio of a blob's principal standard deviations (its intensity moments): a round beam on a
    #: plane tilted by theta gives 1 / cos(theta), 2.9 at 70 deg.
    max_elongation: float = 3.0

    @classmethod
    def from_sensing(cls, sensing: SensingConfig) -> DetectorParams:
        """The detector settings of a scenario's sensing block."""
        return cls(
            sensing.min_area_px, sensing.max_area_px, sensing.threshold_sigmas, sensing.min_contrast,
            sensing.max_elongation,
        )  # fmt: skip


@dataclass
class Blobs:
    """Detected blobs: centroids (n, 2) as (u, v) px, areas (px), peak and summed intensity above background."""

    centroids: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    areas: np.ndarray = field(default_factory=lambda: np.zeros(0, int))
    peaks: np.ndarray = field(default_factory=lambda: np.zeros(0))
    sums: np.ndarray = field(default_factory=lambda: np.zeros(0))
    #: Estimated noise std and the threshold above background used (fractions of full scale).
    noise_std: float = 0.0
    threshold: float = 0.0
    #: Blobs dropped because their centre is within BORDER_MIN_PX of the image border, or because they are
    #: not beams (peak above their ring below the threshold, longer than max_elongation times their width, or
    #: flat-topped below saturation).
    truncated: int = 0
    not_beam: int = 0
    #: Principal standard deviations (n, 2: minor, major) of each blob's intensity (px).
    sigmas: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))

    def __len__(self) -> int:
        return len(self.centroids)


def check_finite(image: np.ndarray, what: str = "image") -> None:
    """ConfigError naming the count and the first (row, column) of the non-finite (NaN or inf) pixels of a float
    image: such an image is refused, not searched (a NaN would hide a spot, an inf break the threshold)."""
    img = np.asarray(image)
    if not np.issubdtype(img.dtype, np.floating):
        return
    bad = ~np.isfinite(img)
    if bad.ndim == 3:
        bad = bad.any(axis=2)
    n = int(np.count_nonzero(bad))
    if n:
        r, c = (int(k) for k in np.argwhere(bad)[0])
        raise ConfigError(f"{what}: {n} non-finite pixel(s) (NaN or inf), the first at row {r}, column {c}: refused")


def to_channel(image: np.ndarray, channel: str = "red") -> np.ndarray:
    """A (H, W) image of one channel: uint8 stays uint8 (full scale 255), anything else float32 in [0, 1].

    ``image``: grey (H, W), RGB or RGBA (H, W, 3|4), uint8, uint16 or float in [0, 1], colour in RGB
    order (convert OpenCV's BGR first); a float image with a non-finite pixel is refused (check_finite).
    ``channel``: ``red``, ``green``, ``gray`` (ITU-R 601 luma), ``red-excess`` (red - max(green, blue), 0 where
    negative) or ``green-excess`` (green - max(red, blue)); a grey image is used as it is.
    """
    check_choice(channel, CHANNELS, "channel")
    img = np.asarray(image)
    if img.ndim == 3 and img.shape[2] == 1:
        img = img[..., 0]
    if img.ndim not in (2, 3) or (img.ndim == 3 and img.shape[2] not in (3, 4)):
        raise ConfigError(f"image: expected a grey, RGB or RGBA image, got an array of shape {img.shape}")
    if img.dtype == np.uint16:
        img = img.astype(np.float32) * np.float32(1.0 / 65535.0)
    elif np.issubdtype(img.dtype, np.floating):
        img = img.astype(np.float32)
    elif img.dtype != np.uint8:
        raise ConfigError(f"image: unsupported pixel type {img.dtype} (uint8, uint16 or float)")
    check_finite(img)
    if img.ndim == 3:
        if channel in ("red", "green"):
            img = img[..., 0 if channel == "red" else 1]
        elif channel in ("red-excess", "green-excess"):  # the colour's excess over the two others, clipped at 0
            k = 0 if channel == "red-excess" else 1
            others = [c for c in range(3) if c != k]
            img = cv2.subtract(np.ascontiguousarray(img[..., k]), cv2.max(img[..., others[0]], img[..., others[1]]))
        else:
            img = cv2.cvtColor(np.ascontiguousarray(img[..., :3]), cv2.COLOR_RGB2GRAY)
    return np.ascontiguousarray(img)


def estimate_noise(gray: np.ndarray, look: np.ndarray | None = None) -> float:
    """Noise std of an image (its units): MAD of the differences of horizontal neighbours on every
    NOISE_STRIDE-th row, / sqrt 2 (smooth shading and edges barely move the median).

    ``look``: optional (H, W) bool mask; only pairs of neighbours both inside it count.
    """
    rows = gray[::NOISE_STRIDE]
    pairs = None if look is None else (look[::NOISE_STRIDE, 1:] & look[::NOISE_STRIDE, :-1])
    if rows.dtype == np.uint8:
        d = cv2.absdiff(rows[:, 1:], rows[:, :-1])  # exact in uint8
        hist_mask = None if pairs is None else pairs.astype(np.uint8)
        counts = cv2.calcHist([d], [0], hist_mask, [256], [0, 256]).ravel()
        cdf = np.cumsum(counts)
        half = cdf[-1] / 2.0
        k = int(np.searchsorted(cdf, half))  # the median's integer level, interpolated in its bin
        below = cdf[k - 1] if k > 0 else 0.0
        med = max(k - 0.5, 0.0) + (half - below) / counts[k] * (1.0 if k > 0 else 0.5)
    else:
        d = np.abs(np.diff(rows.astype(np.float32), axis=1))
        med = float(np.median(d if pairs is None else d[pairs]))
    return 1.4826 * med / np.sqrt(2.0)


def _hist_quantile(counts: np.ndarray, q: float) -> float:
    """The q-quantile of an integer histogram (counts per level), interpolated within its level."""
    cdf = np.cumsum(counts)
    target = q * cdf[-1]
    k = int(np.searchsorted(cdf, target))
    below = cdf[k - 1] if k > 0 else 0.0
    return k - 0.5 + (target - below) / max(counts[k], 1.0)


def clutter_threshold(top: np.ndarray, look: np.ndarray | None = None) -> float:
    """Median of the top-hat plus CLUTTER_SIGMAS robust stds (1.4826 MAD), over the pixels of ``look`` (where the
    top-hat is defined; None: all) of every NOISE_STRIDE-th row (its units): on a plain panel about the noise
    threshold, on a textured one above the texture's blobs."""
    rows = top[::NOISE_STRIDE]
    sel = None if look is None else look[::NOISE_STRIDE]
    if rows.dtype == np.uint8:
        counts = cv2.calcHist([rows], [0], None if sel is None else sel.astype(np.uint8), [256], [0, 256]).ravel()
        if counts.sum() == 0:
            return 0.0
        med = _hist_quantile(counts, 0.5)
        dev = np.abs(np.arange(256) - np.floor(med + 0.5)).astype(int)  # |level - median| histogram
        mad = max(_hist_quantile(np.bincount(dev, weights=counts, minlength=256), 0.5), 0.5)
    else:
        vals = rows if sel is None else rows[sel]
        if vals.size == 0:
            return 0.0
        med = float(np.median(vals))
        mad = float(np.median(np.abs(vals - med)))
    return float(med + CLUTTER_SIGMAS * 1.4826 * max(mad, 0.0))


def background_tophat(g: np.ndarray, look: np.ndarray | None = None) -> np.ndarray:
    """White top-hat of ``g`` by the BACKGROUND_KERNEL square: g minus its grey opening.

    With ``look`` (an (H, W) bool mask) the opening uses the looked pixels only (the others are ignored by the
    erosion and the dilation, as OpenCV ignores the outside of the image), and the top-hat is 0 but at the
    pixels whose BACKGROUND_KERNEL square lies in the looked region (or the image border): a strip of panel
    narrower than the kernel between a look edge and a dark object would stand out otherwise.
    """
    return _tophat(g, look)[0]


def _tophat(g: np.ndarray, look: np.ndarray | None) -> tuple[np.ndarray, np.ndarray | None]:
    """(background_tophat, the uint8 mask of the pixels where it is defined: None for all)."""
    if look is None:
        return cv2.morphologyEx(g, cv2.MORPH_TOPHAT, _KERNEL_BACKGROUND), None
    inside = np.asarray(look, bool).view(np.uint8) * np.uint8(255)
    inner = cv2.erode(inside, _KERNEL_BACKGROUND)  # outside the image counts as looked
    if g.dtype == np.uint8:  # the same with OpenCV's bitwise operations: 255 ignored by erode, 0 by dilate
        eroded = cv2.bitwise_and(cv2.erode(cv2.bitwise_or(g, cv2.bitwise_not(inside)), _KERNEL_BACKGROUND), inside)
        return cv2.bitwise_and(cv2.subtract(g, cv2.dilate(eroded, _KERNEL_BACKGROUND)), inner), inner
    outside = ~look
    eroded = cv2.erode(np.where(outside, np.float32(np.inf), g).astype(g.dtype), _KERNEL_BACKGROUND)
    eroded[outside] = 0
    top = cv2.subtract(g, cv2.dilate(eroded, _KERNEL_BACKGROUND))
    top[inner == 0] = 0
    return top, inner


def _mirrored_centroid(wts, cols, rows, centre, cut, W: int, H: int):
    """Centroid of a blob cut by the image border: the weights are windowed to the interval symmetric about
    the estimate whose edge is the border (pixel coverage), iterated to the fixed point, where the window is
    symmetric about the true centre of a symmetric spot. Returns (u, v, windowed weights), or None when the
    centre is within BORDER_MIN_PX."""
    u, v = centre
    left, right, top, bottom = cut
    for _ in range(30):
        wu = np.ones_like(cols)
        wv = np.ones_like(rows)
        if left or right:
            hu = (u + 0.5) if left else (W - 0.5 - u)  # distance from the centre to the border (pixel edges)
            if hu < BORDER_MIN_PX:
                return None
            wu = np.clip(hu + 0.5 - np.abs(cols - u), 0.0, 1.0)
        if top or bottom:
            hv = (v + 0.5) if top else (H - 0.5 - v)
            if hv < BORDER_MIN_PX:
                return None
            wv = np.clip(hv + 0.5 - np.abs(rows - v), 0.0, 1.0)
        ww = wts * wv[:, None] * wu[None, :]
        total = float(ww.sum())
        if total <= 0:
            return None
        u_new, v_new = float(ww.sum(axis=0) @ cols) / total, float(ww.sum(axis=1) @ rows) / total
        if abs(u_new - u) < 1e-4 and abs(v_new - v) < 1e-4:
            return u_new, v_new, ww
        u, v = u_new, v_new
    return u, v, ww


def _bands(mask: np.ndarray) -> list[tuple[int, int, int, int]]:
    """(r0, r1, c0, c1) of each band of consecutive rows holding candidate pixels, cropped to its columns.

    Blobs cannot cross a band's edge, so the connected components of the bands are those of the whole mask,
    on far fewer pixels.
    """
    pts = cv2.findNonZero(mask)
    if pts is None:
        return []
    pts = pts.reshape(-1, 2)
    xs, ys = pts[:, 0], pts[:, 1]  # row-major order: ys sorted
    rows = np.unique(ys)
    breaks = np.flatnonzero(np.diff(rows) > 1)
    starts, ends = np.r_[rows[0], rows[breaks + 1]], np.r_[rows[breaks], rows[-1]] + 1
    first: np.ndarray = np.asarray(np.searchsorted(ys, starts))
    last: np.ndarray = np.asarray(np.searchsorted(ys, ends))
    return [
        (r0, r1, int(xs[i0:i1].min()), int(xs[i0:i1].max()) + 1)
        for r0, r1, i0, i1 in zip(starts.tolist(), ends.tolist(), first.tolist(), last.tolist())
    ]


def _moments(wts: np.ndarray, cols: np.ndarray, rows: np.ndarray, u: float, v: float, cut=(False,) * 4):
    """Principal standard deviations (minor, major) of the weights about (u, v). Along an axis cut by the border
    (``cut``: left, right, top, bottom) only the inner half (away from the border) counts: a symmetric spot's
    half has its whole variance."""
    left, right, top, bottom = cut
    keep_u = (cols >= u) if left else (cols <= u) if right else np.ones(cols.shape, bool)
    keep_v = (rows >= v) if top else (rows <= v) if bottom else np.ones(rows.shape, bool)
    w = wts * keep_v[:, None] * keep_u[None, :]
    total = float(w.sum())
    if total <= 0:
        return 0.0, 0.0
    du, dv = cols - u, rows - v
    cuu = float(w.sum(axis=0) @ (du * du)) / total
    cvv = float(w.sum(axis=1) @ (dv * dv)) / total
    cuv = 0.0 if any(cut) else float(dv @ w @ du) / total  # a half spot's cross moment is not the spot's
    tr, det = cuu + cvv, cuu * cvv - cuv * cuv
    lam = np.sqrt(max(tr * tr / 4.0 - det, 0.0))
    return float(np.sqrt(max(tr / 2.0 - lam, 0.0))), float(np.sqrt(tr / 2.0 + lam))


def _own_mask(labels: np.ndarray, lab: int, box: tuple[int, int, int, int], origin: tuple[int, int]) -> np.ndarray:
    """The pixels of label ``lab`` in the window box = (x0, y0, x1, y1) of the image; labels start at origin."""
    x0, y0, x1, y1 = box
    own = np.zeros((y1 - y0, x1 - x0), np.uint8)
    ly0, lx0 = y0 - origin[0], x0 - origin[1]  # window origin in the band's label image
    sub = labels[max(ly0, 0) : ly0 + (y1 - y0), max(lx0, 0) : lx0 + (x1 - x0)]
    oy, ox = max(-ly0, 0), max(-lx0, 0)
    own[oy : oy + sub.shape[0], ox : ox + sub.shape[1]] = sub == lab
    return own


def _ring_background(win: np.ndarray, ring: np.ndarray) -> tuple[float, np.ndarray | float]:
    """The blob's own background: the least-squares plane through its ring's pixels (the mean, if the ring has
    fewer than RING_MIN_PLANE pixels): (its value at the ring's centre, the plane over the window)."""
    ys, xs = np.nonzero(ring)
    if len(xs) == 0:
        return 0.0, 0.0
    vals = win[ys, xs]
    if len(xs) < RING_MIN_PLANE:
        return float(vals.mean()), float(vals.mean())
    xm, ym = xs.mean(), ys.mean()
    A = np.column_stack([np.ones(len(xs)), xs - xm, ys - ym])
    c = np.linalg.lstsq(A, vals, rcond=None)[0]
    rows, cols = np.arange(win.shape[0])[:, None] - ym, np.arange(win.shape[1])[None, :] - xm
    return float(c[0]), c[0] + c[1] * cols + c[2] * rows


def _peak_part(win: np.ndarray, own: np.ndarray, thr: float) -> np.ndarray:
    """The part of a blob (``own``, uint8 0/1 in the window ``win`` of the top-hat) that is its spot: its pixels
    within the radius where a round Gaussian spot of the blob's peak P and half-peak area A falls to the
    threshold T, sqrt(A / pi) sqrt(ln(P / T) / ln 2) + 1 px, of the peak, connected to it (all of an isolated
    spot's pixels; not a neighbour it touches). All of the blob when P < 2 T (no half-peak level above T)."""
    vals = np.where(own > 0, win, -np.inf)
    at = np.unravel_index(int(np.argmax(vals)), vals.shape)
    peak = float(vals[at])
    if SPLIT_FRACTION * peak <= thr:
        return own
    _, labels = cv2.connectedComponents((vals > SPLIT_FRACTION * peak).astype(np.uint8), connectivity=8)
    r_half = np.sqrt(np.count_nonzero(labels == labels[at]) / np.pi)
    r = r_half * np.sqrt(np.log(peak / thr) / np.log(2.0)) + 1.0
    rows, cols = np.ogrid[: win.shape[0], : win.shape[1]]
    disc = ((rows - at[0]) ** 2 + (cols - at[1]) ** 2 <= r * r).astype(np.uint8) & own
    _, labels = cv2.connectedComponents(disc, connectivity=8)
    return (labels == labels[at]).astype(np.uint8)


def _measure(g, top, mask, own, box, cut, thr: float, full: float, p: DetectorParams):
    """(status, (u, v, sigma_minor, sigma_major, peak, total)) of one blob; status ``ok``, ``truncated`` or
    ``not_beam`` (module docstring)."""
    x0, y0, x1, y1 = box
    H, W = g.shape
    win = top[y0:y1, x0:x1].astype(np.float64)
    part = _peak_part(win, own, thr)
    other = mask[y0:y1, x0:x1].astype(bool) & (own == 0)  # other blobs
    whole = own > 0
    rest = whole & (part == 0)  # a neighbour the spot touches: in its ring (its pedestal), not its centroid
    own = part
    core = cv2.dilate(own, _KERNEL_MARGIN) > 0
    ring = (cv2.dilate(own, _KERNEL_RING) > 0) & ~core & ~other
    core &= ~rest
    b, plane = _ring_background(win, ring)
    wts = np.where(core & ~other, np.maximum(win - plane, 0.0), 0.0)
    total = float(wts.sum())
    if total <= 0:
        return "not_beam", None
    cols, rows = np.arange(x0, x1, dtype=np.float64), np.arange(y0, y1, dtype=np.float64)
    u, v = float(wts.sum(axis=0) @ cols) / total, float(wts.sum(axis=1) @ rows) / total
    s_minor, s_major = _moments(wts, cols, rows, u, v)
    if any(cut):
        centre = _mirrored_centroid(wts, cols, rows, (u, v), cut, W, H)
        if centre is None:
            return "truncated", None  # its centre is within BORDER_MIN_PX of the border: not measurable
        u, v, windowed = centre
        total = float(windowed.sum())
        s_minor, s_major = _moments(wts, cols, rows, u, v, cut)
    vals = (win - plane)[own > 0]
    peak = float(vals.max())
    # the flat-top test on the whole blob above its ring's mean (a flat patch cut to a disc is not a spot)
    above = win[whole] - (float(win[ring].mean()) if ring.any() else 0.0)
    plateau = float(np.mean(above >= 0.5 * above.max()))
    saturated = float(g[y0:y1, x0:x1][own > 0].max()) >= 0.999 * full  # a clipped beam is flat-topped
    flat = plateau > MAX_PLATEAU and not saturated and above.max() >= PLATEAU_MIN_PEAK * thr  # a dim beam: all "top"
    if peak < thr or s_major / max(s_minor, 1e-6) > p.max_elongation or flat:
        # not a beam: no contrast above its own surroundings (a lit band next to a shadow, which the top-hat
        # lifts), a ridge or a strip, or a flat bright patch (e.g. panel between a dark object and the image
        # border, which the top-hat cannot tell from a spot by its level)
        return "not_beam", None
    return "ok", (u, v, s_minor, s_major, peak, total)


def _drop_sidelobes(f: np.ndarray) -> np.ndarray:
    """The rows (u, v, ..., peak at 4, ...) of the measured blobs without the sidelobes: a blob within SIDELOBE_PX
    of one SIDELOBE_RATIO times brighter or more (a JPEG frame's ringing around a spot, a dim patch of texture
    touching it) is not a beam."""
    if len(f) < 2:
        return f
    d = np.linalg.norm(f[:, None, :2] - f[None, :, :2], axis=2)
    brighter = (d <= SIDELOBE_PX) & (f[None, :, 4] >= SIDELOBE_RATIO * f[:, None, 4])
    return f[~brighter.any(axis=1)]


def detect_blobs(gray: np.ndarray, params: DetectorParams | None = None, look: np.ndarray | None = None) -> Blobs:
    """Bright blobs of a (H, W) image (uint8, or float in [0, 1]): sub-pixel centroids (OpenCV convention).

    Intensities in the result (noise_std, threshold, peaks, sums) are fractions of full scale. ``look``: an
    optional (H, W) bool mask of the pixels to look at (look.py); the others are ignored.
    """
    p = params or DetectorParams()
    g = np.ascontiguousarray(gray)
    if g.dtype != np.uint8:
        g = g.astype(np.float32)
    full = 255.0 if g.dtype == np.uint8 else 1.0
    top, inner = _tophat(g, look)  # g - its grey opening; where it is defined
    noise = estimate_noise(g, look)
    thr = max(
        p.threshold_sigmas * noise, clutter_threshold(top, None if inner is None else inner > 0), p.min_contrast * full
    )
    mask = cv2.threshold(top, thr, 1, cv2.THRESH_BINARY)[1].astype(np.uint8, copy=False)  # top > thr
    H, W = g.shape
    found, counts = [], {"truncated": 0, "not_beam": 0}
    pad = MARGIN_PX + RING_PX
    for r0, r1, c0, c1 in _bands(mask):
        n, labels, stats, _ = cv2.connectedComponentsWithStats(np.ascontiguousarray(mask[r0:r1, c0:c1]), connectivity=8)
        for lab in range(1, n):
            x, y, w, h, area = stats[lab]
            if not (p.min_area_px <= area <= p.max_area_px):
                continue
            x, y = x + c0, y + r0  # image coordinates of the blob's box
            # a blob reaching the border is cut: its centroid uses a window mirrored at the border
            cut = (x < MARGIN_PX, x + w > W - MARGIN_PX, y < MARGIN_PX, y + h > H - MARGIN_PX)
            box = (max(x - pad, 0), max(y - pad, 0), min(x + w + pad, W), min(y + h + pad, H))
            own = _own_mask(labels, lab, box, (r0, c0))
            status, m = _measure(g, top, mask, own, box, cut, thr, full, p)
            if m is None:
                counts[status] += 1
                continue
            found.append((*m, int(area)))
    f = _drop_sidelobes(np.array(found, float).reshape(-1, 7))
    counts["not_beam"] += len(found) - len(f)
    return Blobs(
        f[:, :2].copy(),
        f[:, 6].astype(int),
        f[:, 4] / full,
        f[:, 5] / full,
        noise / full,
        thr / full,
        counts["truncated"],
        counts["not_beam"],
        f[:, 2:4].copy(),
    )


@dataclass
class SpotDetection:
    """Detection and identification of one image: per-laser pixels (N, 2) and validity (N,), with the details."""

    pixels: np.ndarray
    valid: np.ndarray
    identification: Identification
    blobs: Blobs

    @property
    def all_valid(self) -> bool:
        """True when every laser was identified."""
        return bool(np.all(self.valid))


def detect(
    image: np.ndarray,
    model: EpipolarModel,
    sensing: SensingConfig | None = None,
    channel: str | None = None,
    look: np.ndarray | None = None,
    background: np.ndarray | None = None,
) -> SpotDetection:
    """Find the model's N laser spots in an image: pixels (N, 2, OpenCV convention; NaN where invalid) and valid flags.

    Args:
        image: grey (H, W) or RGB/RGBA (H, W, 3|4) array (RGB order), uint8, uint16 or float in [0, 1].
        model: the sensor model giving each laser's epipolar segment (EpipolarModel.from_scenario).
        sensing: detector and identification settings (default SensingConfig()).
        channel: ``red``, ``green``, ``gray``, ``red-excess`` or ``green-excess`` (default ``sensing.channel``).
        look: optional (H, W) bool mask of the pixels to look at (look.LookWindows.mask); None: all.
        background: optional frame of the same scene with the lasers off (same shape and type): the spots are
            found in image - background (that channel, 0 where negative), where the scene's texture cancels.
    """
    s = sensing or SensingConfig()
    gray = to_channel(image, channel or s.channel)
    if background is not None:
        off = to_channel(background, channel or s.channel)
        if off.shape != gray.shape or off.dtype != gray.dtype:
            raise ConfigError(
                f"background: expected a {gray.shape[1]}x{gray.shape[0]} {gray.dtype} frame like the image, got "
                f"{off.shape[1] if off.ndim > 1 else off.size}x{off.shape[0]} {off.dtype}"
            )
        gray = cv2.subtract(gray, off)  # saturating: 0 where the lasers-off frame is brighter
    blobs = detect_blobs(gray, DetectorParams.from_sensing(s), look)
    ident = identify(
        blobs.centroids, model, s.epipolar_tolerance_px, blobs.sigmas[:, 0], s.beam_diameter / 4.0, s.blur_sigma_px,
        s.plane_tolerance_px or None, blobs.peaks, blobs.sigmas[:, 1],
    )  # fmt: skip
    return SpotDetection(ident.pixels, ident.valid, ident, blobs)
