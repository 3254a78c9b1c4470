"""Test images of the four laser spots made with numpy and OpenCV alone (never the project's renderer).

A frame: a grey panel (level, a linear shading, an optional blotchy texture: Gaussian-filtered white noise at three
scales, normalized to a given std in grey levels), four pixel-integrated Gaussian spots (erf) at the TRUE pixels of
a plane pose (the scenario's true cross and intrinsics, the ray-plane intersection written here), read noise, 8
bits. Colour frames: the panel grey in R, G and B, a red laser (the spot in R, a tenth of it in G and B), RGB order;
``jpeg420`` encodes that frame with OpenCV's JPEG writer (quality 90, 4:2:0 chroma subsampling) and decodes it.

Conditions (:data:`CONDITIONS`): clean, texture4, texture8 (texture std 4 and 8 grey levels), rgb, jpeg420, dim
(spot peaks 30-60 grey levels), defocus (2.5 px Gaussian blur added to the spot) and border (one spot's centre 1.5
px from the image's edge).
"""

from __future__ import annotations

import cv2
import numpy as np
from scipy.special import erf

from ptp_drake.config import load_scenario

CONDITIONS = ("clean", "texture4", "texture8", "rgb", "jpeg420", "dim", "defocus", "border")
#: Panel level, read noise (grey levels) and the spots' peak range (grey levels; ``dim``: 30-60).
PANEL, READ_NOISE, PEAK, DIM_PEAK = 70.0, 2.0, (120.0, 200.0), (30.0, 60.0)
#: Blur (px) of an in-focus spot and the extra defocus of ``defocus``.
BLUR_PX, DEFOCUS_PX = 0.8, 2.5


def true_rays(sc):
    """The scenario's true laser rays (p_CO, u_C), its true intrinsics."""
    p, u = sc.cross.rays_C()
    return np.asarray(p, float), np.asarray(u, float) / np.linalg.norm(u, axis=1, keepdims=True), sc.intrinsics


def spots_on_plane(sc, n_C, d):
    """True pixels (4, 2) and depths (4,) of the spots on the plane n.X = d (camera frame)."""
    p, u, k = true_rays(sc)
    mu = (d - p @ n_C) / (u @ n_C)
    P = p + mu[:, None] * u
    px = np.column_stack([k.fku * P[:, 0] / P[:, 2] + k.u0, k.fkv * P[:, 1] / P[:, 2] + k.v0])
    return px, P[:, 2]


def plane_normal(tilt_x_deg, tilt_y_deg):
    """Unit normal (camera frame, towards the camera's +Z) of a plane tilted about x then y."""
    a, b = np.radians(tilt_x_deg), np.radians(tilt_y_deg)
    n = np.array([np.sin(b), -np.sin(a) * np.cos(b), np.cos(a) * np.cos(b)])
    return n / np.linalg.norm(n)


def _texture(rng, shape, std):
    t = np.zeros(shape, np.float32)
    for s in (1.5, 3.0, 6.0):
        t += cv2.GaussianBlur(rng.standard_normal(shape).astype(np.float32), (0, 0), s) * s
    return t * np.float32(std / max(float(t.std()), 1e-9))


def _spot(img, c, sigma, amp):
    """Add a pixel-integrated round Gaussian of peak ``amp`` (at a pixel centre) centred at c (OpenCV convention)."""
    H, W = img.shape
    r = int(np.ceil(5 * sigma)) + 2
    x0, x1 = max(int(c[0]) - r, 0), min(int(c[0]) + r + 1, W)
    y0, y1 = max(int(c[1]) - r, 0), min(int(c[1]) + r + 1, H)
    if x0 >= x1 or y0 >= y1:
        return
    s2 = np.sqrt(2.0) * sigma
    xs, ys = np.arange(x0, x1), np.arange(y0, y1)
    gx = 0.5 * (erf((xs + 0.5 - c[0]) / s2) - erf((xs - 0.5 - c[0]) / s2))
    gy = 0.5 * (erf((ys + 0.5 - c[1]) / s2) - erf((ys - 0.5 - c[1]) / s2))
    norm = (0.5 * (erf(0.5 / s2) - erf(-0.5 / s2))) ** 2
    img[y0:y1, x0:x1] += np.float32(amp / norm) * np.outer(gy, gx).astype(np.float32)


def _border_plane(sc, rng):
    """A tilted plane whose distance puts one laser's spot centre 1.5 px inside the image edge it crosses."""
    k = sc.intrinsics
    while True:
        n = plane_normal(*rng.uniform(-15.0, 15.0, 2))
        i = int(rng.integers(4))
        edge = {
            0: ("v", k.height - 0.5 - 1.5),
            1: ("u", -0.5 + 1.5),
            2: ("v", -0.5 + 1.5),
            3: ("u", k.width - 0.5 - 1.5),
        }
        axis, target = edge[i]
        lo, hi = 0.25, 2.4  # bisection on the plane's distance along the optical axis

        def f(d):
            px, _ = spots_on_plane(sc, n, d * n[2])
            return px[i, 0 if axis == "u" else 1] - target

        if np.sign(f(lo)) == np.sign(f(hi)):
            continue
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if np.sign(f(mid)) == np.sign(f(lo)) else (lo, mid)
        d = 0.5 * (lo + hi) * n[2]
        px, z = spots_on_plane(sc, n, d)
        inside = (px[:, 0] >= 1.0) & (px[:, 0] <= k.width - 2.0) & (px[:, 1] >= 1.0) & (px[:, 1] <= k.height - 2.0)
        if inside.all():
            return px, z


def make_frame(condition: str, seed: int, scenario: str = "coarse"):
    """(image, true pixels (4, 2)) of one frame of ``condition``: uint8 grey (H, W), or RGB (H, W, 3) for rgb and
    jpeg420."""
    sc = load_scenario(scenario)
    rng = np.random.default_rng([seed, CONDITIONS.index(condition)])
    k = sc.intrinsics
    if condition == "border":
        px, z = _border_plane(sc, rng)
    else:
        while True:
            px, z = spots_on_plane(sc, plane_normal(*rng.uniform(-20.0, 20.0, 2)), rng.uniform(0.5, 1.3))
            if np.all((px > 12) & (px < np.array([k.width, k.height]) - 12)):
                break
    H, W = int(k.height), int(k.width)
    yy, xx = np.mgrid[0:H, 0:W].astype(np.float32)
    panel = PANEL + 20.0 * (xx / W - 0.5) + 10.0 * (yy / H - 0.5)
    if condition.startswith("texture"):
        panel = panel + _texture(rng, (H, W), float(condition[len("texture") :]))
    spots = np.zeros((H, W), np.float32)
    blur = np.hypot(BLUR_PX, DEFOCUS_PX) if condition == "defocus" else BLUR_PX
    lo, hi = DIM_PEAK if condition == "dim" else PEAK
    for c, zi in zip(px, z):
        sigma = np.hypot(k.fku * sc.sensing.beam_diameter / 4.0 / zi, blur)
        _spot(spots, c, sigma, rng.uniform(lo, hi))
    if condition in ("rgb", "jpeg420"):
        grey = panel[..., None] + np.stack([spots, 0.1 * spots, 0.1 * spots], axis=2)
        img = np.clip(np.round(grey + rng.normal(0.0, READ_NOISE, grey.shape)), 0, 255).astype(np.uint8)
        if condition == "jpeg420":
            img = jpeg420(img)
        return img, px
    img = panel + spots + rng.normal(0.0, READ_NOISE, (H, W)).astype(np.float32)
    return np.clip(np.round(img), 0, 255).astype(np.uint8), px


def jpeg420(rgb: np.ndarray, quality: int = 90) -> np.ndarray:
    """An RGB frame through OpenCV's JPEG writer at ``quality`` with 4:2:0 chroma subsampling, decoded (RGB)."""
    params = [cv2.IMWRITE_JPEG_QUALITY, quality]
    if hasattr(cv2, "IMWRITE_JPEG_SAMPLING_FACTOR"):
        params += [cv2.IMWRITE_JPEG_SAMPLING_FACTOR, cv2.IMWRITE_JPEG_SAMPLING_FACTOR_420]
    ok, buf = cv2.imencode(".jpg", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), params)
    assert ok
    return cv2.cvtColor(cv2.imdecode(buf, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
