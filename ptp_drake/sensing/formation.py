"""Image formation beyond the renderer: blur, ambient light, exposure, noise and saturation (seeded).

For each colour channel, with intensities as fractions of full scale (x = rendered / 255):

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
from pydrake.systems.sensors import ImageRgba8U

from ..scenarios import Scenario
from .config import SensingConfig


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


def form_image(rendered: np.ndarray, sensing: SensingConfig, noise: np.ndarray | None) -> np.ndarray:
    """The formed (H, W, 4) uint8 RGBA image from a rendered RGBA (or RGB) uint8 image.

    ``noise``: standard Gaussian samples, one per pixel and colour (H * W * 3, e.g. NoiseBank.frame),
    or None for no noise. The blur runs on the 8-bit rendering (OpenCV's fixed-point Gaussian: rounding
    below half a level, under the sensor noise).
    """
    img = rendered
    if sensing.blur_sigma_px > 0:
        img = cv2.GaussianBlur(img, (0, 0), sensing.blur_sigma_px, borderType=cv2.BORDER_REPLICATE)
    rgb = cv2.cvtColor(img, cv2.COLOR_RGBA2RGB) if img.shape[-1] == 4 else np.ascontiguousarray(img)
    x = rgb.astype(np.float32)
    # y = exposure (x / 255 + ambient) in fractions of full scale
    x *= np.float32(sensing.exposure / 255.0)
    x += np.float32(sensing.exposure * sensing.ambient)
    if noise is not None and (sensing.noise_std > 0 or sensing.shot_noise > 0):
        n = np.asarray(noise, np.float32).reshape(x.shape)
        if sensing.shot_noise > 0:
            std = np.maximum(x, 0.0)
            std *= np.float32(sensing.shot_noise**2)
            std += np.float32(sensing.noise_std**2)
            cv2.sqrt(std, std)
            std *= n
            x += std
        else:
            x += np.float32(sensing.noise_std) * n
    x *= np.float32(255.0 / sensing.saturation)
    np.clip(x, 0.0, 255.0, out=x)  # saturation at full scale
    return cv2.cvtColor(cv2.convertScaleAbs(x), cv2.COLOR_RGB2RGBA)  # rounds; alpha 255


def frame_index(t: float, period: float) -> int:
    """Index k of the frame at time t = k period."""
    return int(round(t / period))


class ImageFormation(LeafSystem):
    """Input ``rendered`` (ImageRgba8U, the RgbdSensor's colour image); output ``image`` (ImageRgba8U).

    Applies :func:`form_image` with the scenario's SensingConfig; the noise of the frame at time t is
    NoiseBank(scenario.seed).frame(t / period), so the output is a function of the input and the time only.
    """

    def __init__(self, scenario: Scenario, with_noise: bool = True):
        super().__init__()
        self.sensing, self.seed, self.with_noise = scenario.sensing, scenario.seed, with_noise
        self.period = scenario.period if scenario.period > 0 else 0.04
        w, h = scenario.intrinsics.width, scenario.intrinsics.height
        self._noise = None
        self._size = w * h * 3
        self._in = self.DeclareAbstractInputPort("rendered", AbstractValue.Make(ImageRgba8U(w, h)))
        self.DeclareAbstractOutputPort(
            "image",
            lambda: AbstractValue.Make(ImageRgba8U(w, h)),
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
        output.get_mutable_value().mutable_data[:] = form_image(rendered, self.sensing, noise)
