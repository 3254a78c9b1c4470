"""Image formation beyond the renderer: blur, ambient light, exposure, noise and saturation (seeded).

The sensor is monochrome behind a filter passing the lasers' colour (SensingConfig.channel). With
intensities as fractions of full scale (x = that channel of the rendering / 255):

    y = clip(exposure * G_sigma * (x + ambient) + n, 0, saturation) / saturation,   quantized to 8 bits,

G_sigma a Gaussian blur of ``blur_sigma_px`` (defocus and the beam profile), n Gaussian with the
variance ``noise_std**2 + shot_noise**2 * signal`` (read and shot noise). The noise of frame k
(t = k * period) is a function of (seed, k) (NoiseBank): the same seed gives the same images,
whatever was rendered before.
"""

from __future__ import annotations

import cv2
import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem
from pydrake.systems.sensors import ImageGrey8U, ImageRgba8U

from ..config import Scenario
from ..config.sensing import SensingConfig


class NoiseBank:
    """Standard Gaussian noise for the frames: one seeded bank, read by each frame from its own offset.

    The bank holds BANK_FRAMES frames' worth of N(0, 1) samples drawn once from
    ``numpy.random.default_rng(seed)``; frame k reads ``size`` consecutive samples from an offset drawn
    from ``default_rng((seed, k))``. Every pixel's noise is N(0, 1) and independent of its neighbours;
    two frames see the same field shifted by a random offset, which the servo loop cannot tell from fresh
    noise, at the cost of a slice instead of 1.4 million draws per frame. Same seed, same images.
    """

    BANK_FRAMES = 4

    def __init__(self, seed: int, size: int):
        self.seed, self.size = int(seed), int(size)
        self._bank = np.random.default_rng(self.seed).standard_normal(self.BANK_FRAMES * self.size, np.float32)

    def frame(self, k: int) -> np.ndarray:
        """The noise (``size`` samples, a read-only view) of frame k."""
        off = int(np.random.default_rng((self.seed, int(k))).integers(0, len(self._bank) - self.size))
        view = self._bank[off : off + self.size]
        view.flags.writeable = False
        return view


def _luts(sensing: SensingConfig) -> tuple[np.ndarray, np.ndarray]:
    """Mean and noise std (8-bit levels, float32) of the formed image for each blurred 8-bit level."""
    y = sensing.exposure * (np.arange(256) / 255.0 + sensing.ambient)  # fractions of full scale
    std = np.sqrt(sensing.noise_std**2 + sensing.shot_noise**2 * np.maximum(y, 0.0))
    scale = 255.0 / sensing.saturation
    return (y * scale).astype(np.float32), (std * scale).astype(np.float32)


def form_image(rendered: np.ndarray, sensing: SensingConfig, noise: np.ndarray | None) -> np.ndarray:
    """The formed (H, W) uint8 image of the sensor from a rendered RGBA, RGB or grey uint8 image.

    The sensor is monochrome behind a filter passing the lasers' ``channel`` (red, green, or gray: no
    filter), so the formed image is that channel of the rendering, blurred, exposed, noisy and saturated.
    ``noise``: standard Gaussian samples, one per pixel (H * W, e.g. NoiseBank.frame), or None for no
    noise. The blur runs on the 8-bit channel (OpenCV's fixed-point Gaussian: rounding below half a
    level, under the sensor noise); the mean and the std of each blurred level are look-up tables.
    """
    from .detect import to_channel

    img = to_channel(rendered, sensing.channel)  # uint8 stays uint8
    if img.dtype != np.uint8:
        img = cv2.convertScaleAbs(img, alpha=255.0)
    if sensing.blur_sigma_px > 0:
        img = cv2.GaussianBlur(img, (0, 0), sensing.blur_sigma_px, borderType=cv2.BORDER_REPLICATE)
    mean_lut, std_lut = _luts(sensing)
    x = cv2.LUT(img, mean_lut)
    if noise is not None and (sensing.noise_std > 0 or sensing.shot_noise > 0):
        n = np.asarray(noise, np.float32).reshape(x.shape)
        x = cv2.add(x, cv2.multiply(cv2.LUT(img, std_lut), n))
    x = cv2.max(x, 0.0)  # convertScaleAbs then saturates at 255 (full scale) and rounds
    return cv2.convertScaleAbs(x)


def frame_index(t: float, period: float) -> int:
    """Index k of the frame at time t = k period."""
    return int(round(t / period))


class WindowFormation(LeafSystem):
    """Image formation of the windows of a WindowedCamera (look.py): input ``windows`` (WindowImages), output
    ``image`` (ImageGrey8U): each window formed by :func:`form_image` with the noise of its pixels in the full
    frame (the same noise as ImageFormation's), its inner box (LookWindows.boxes) written into the frame, the
    other pixels 0.
    """

    def __init__(self, scenario: Scenario, look, with_noise: bool = True):
        from .look import WindowImages

        super().__init__()
        self.sensing, self.seed, self.with_noise, self.look = scenario.sensing, scenario.seed, with_noise, look
        self.period = scenario.period if scenario.period > 0 else 0.04
        w, h = scenario.intrinsics.width, scenario.intrinsics.height
        self._noise = None
        self._shape = (h, w)
        self._in = self.DeclareAbstractInputPort("windows", AbstractValue.Make(WindowImages()))
        self.DeclareAbstractOutputPort(
            "image", lambda: AbstractValue.Make(ImageGrey8U(w, h)), self._calc, {self.time_ticket(), self._in.ticket()}
        )

    def _calc(self, context, output):
        windows = self._in.Eval(context)
        noise = None
        if self.with_noise:
            if self._noise is None:
                self._noise = NoiseBank(self.seed, self._shape[0] * self._shape[1])
            noise = self._noise.frame(frame_index(context.get_time(), self.period)).reshape(self._shape)
        out = output.get_mutable_value().mutable_data
        for i, ((x0, y0, x1, y1), (a0, b0, a1, b1)) in enumerate(zip(windows.boxes, self.look.boxes)):
            n = None if noise is None else np.ascontiguousarray(noise[y0:y1, x0:x1])
            formed = form_image(windows.rgba(i), self.sensing, n)
            out[b0:b1, a0:a1, 0] = formed[b0 - y0 : b1 - y0, a0 - x0 : a1 - x0]


class ImageFormation(LeafSystem):
    """Input ``rendered`` (ImageRgba8U, the RgbdSensor's colour image); output ``image`` (ImageGrey8U, the
    monochrome sensor's frame, form_image).

    Applies :func:`form_image` with the scenario's SensingConfig; the noise of the frame at time t is
    NoiseBank(scenario.seed).frame(t / period), so the output is a function of the input and the time only.
    """

    def __init__(self, scenario: Scenario, with_noise: bool = True):
        super().__init__()
        self.sensing, self.seed, self.with_noise = scenario.sensing, scenario.seed, with_noise
        self.period = scenario.period if scenario.period > 0 else 0.04
        w, h = scenario.intrinsics.width, scenario.intrinsics.height
        self._noise = None
        self._size = w * h
        self._in = self.DeclareAbstractInputPort("rendered", AbstractValue.Make(ImageRgba8U(w, h)))
        self.DeclareAbstractOutputPort(
            "image",
            lambda: AbstractValue.Make(ImageGrey8U(w, h)),
            self._calc,
            {self.time_ticket(), self._in.ticket()},
        )

    def _calc(self, context, output):
        rendered = self._in.Eval(context).data
        noise = None
        if self.with_noise:
            if self._noise is None:
                self._noise = NoiseBank(self.seed, self._size)  # built on the first frame, then read-only
            noise = self._noise.frame(frame_index(context.get_time(), self.period))
        output.get_mutable_value().mutable_data[:, :, 0] = form_image(rendered, self.sensing, noise)
