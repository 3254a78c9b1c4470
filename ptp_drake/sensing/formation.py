"""Image formation beyond the renderer: blur, ambient light, exposure, noise and saturation (seeded).

For each colour channel, with intensities as fractions of full scale (x = rendered / 255):

    y = clip(exposure * G_sigma * (x + ambient) + n, 0, saturation) / saturation,   quantized to 8 bits,

G_sigma a Gaussian blur of ``blur_sigma_px`` (defocus and the beam profile), n Gaussian with the
variance ``noise_std**2 + shot_noise**2 * signal`` (read and shot noise). The noise of frame k
(t = k * period) is drawn by OpenCV's generator reseeded with a hash of (seed, k) (frame_seed): the
same seed gives the same images, whatever was rendered before.
"""

from __future__ import annotations

import cv2
import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem
from pydrake.systems.sensors import ImageRgba8U

from ..scenarios import Scenario
from .config import SensingConfig


def form_image(rendered: np.ndarray, sensing: SensingConfig, noise_seed: int | None) -> np.ndarray:
    """The formed (H, W, 4) uint8 RGBA image from a rendered RGBA (or RGB) uint8 image.

    ``noise_seed``: seed of the frame's noise (frame_seed), None for no noise.
    """
    rgb = cv2.cvtColor(rendered, cv2.COLOR_RGBA2RGB) if rendered.shape[-1] == 4 else np.ascontiguousarray(rendered)
    x = rgb.astype(np.float32)
    x *= np.float32(1.0 / 255.0)
    if sensing.blur_sigma_px > 0:
        x = cv2.GaussianBlur(x, (0, 0), sensing.blur_sigma_px, borderType=cv2.BORDER_REPLICATE)
    # exposure * (x + ambient), the ambient light blurred with the scene (a constant stays constant).
    x = cv2.addWeighted(x, sensing.exposure, x, 0.0, sensing.exposure * sensing.ambient)
    if noise_seed is not None and (sensing.noise_std > 0 or sensing.shot_noise > 0):
        n = np.empty_like(x)
        cv2.setRNGSeed(noise_seed)  # reseeded every frame: the noise is a function of (seed, frame)
        cv2.randn(n, 0.0, 1.0)
        if sensing.shot_noise > 0:
            var = cv2.threshold(x, 0.0, 0.0, cv2.THRESH_TOZERO)[1]
            var = cv2.addWeighted(var, sensing.shot_noise**2, var, 0.0, sensing.noise_std**2)
            x = cv2.add(x, cv2.multiply(n, cv2.sqrt(var)))
        else:
            x = cv2.scaleAdd(n, sensing.noise_std, x)
    x = cv2.threshold(x, 0.0, 0.0, cv2.THRESH_TOZERO)[1]  # clip below 0; convertScaleAbs saturates at 255
    out = np.empty(rendered.shape[:2] + (4,), np.uint8)
    out[..., :3] = cv2.convertScaleAbs(x, alpha=255.0 / sensing.saturation)
    out[..., 3] = 255
    return out


def frame_seed(seed: int, t: float, period: float) -> int:
    """The noise seed of the frame at time t: a function of (seed, frame index round(t / period))."""
    k = int(round(t / period)) if period > 0 else int(round(t * 1e6))
    return int(np.random.SeedSequence((int(seed), k)).generate_state(1)[0] & 0x7FFFFFFF)


class ImageFormation(LeafSystem):
    """Input ``rendered`` (ImageRgba8U, the RgbdSensor's colour image); output ``image`` (ImageRgba8U).

    Applies :func:`form_image` with the scenario's SensingConfig; the noise of the frame at time t is
    seeded by (scenario.seed, t / period) (:func:`frame_seed`), so the output is a function of the input
    and the time only.
    """

    def __init__(self, scenario: Scenario, with_noise: bool = True):
        super().__init__()
        self.sensing, self.seed, self.with_noise = scenario.sensing, scenario.seed, with_noise
        self.period = scenario.period if scenario.period > 0 else 0.04
        w, h = scenario.intrinsics.width, scenario.intrinsics.height
        self._in = self.DeclareAbstractInputPort("rendered", AbstractValue.Make(ImageRgba8U(w, h)))
        self.DeclareAbstractOutputPort(
            "image",
            lambda: AbstractValue.Make(ImageRgba8U(w, h)),
            self._calc,
            {self.time_ticket(), self._in.ticket()},
        )

    def _calc(self, context, output):
        rendered = self._in.Eval(context).data
        t = context.get_time()
        seed = frame_seed(self.seed, t, self.period) if self.with_noise else None
        output.get_mutable_value().mutable_data[:] = form_image(rendered, self.sensing, seed)
