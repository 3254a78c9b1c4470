"""The loop on pixels: detection, identification and the lost-spot policy as Drake systems.

Lost-spot policy (:class:`SpotSensor`): a frame in which any of the N spots (four for the paper's cross) is not
identified (missing, ambiguous, hidden) is a lost frame; the sensor then outputs the pixels of the last frame in
which all N were found, so the feature extractor and the controller -- functions of the pixels
alone -- repeat the last command exactly. Before the first good frame that is the desired image (zero
error, zero twist). When the last good frame is older than ``spot_timeout`` at a control instant, the
run ends with ``spot_lost`` (ServoTermination), or with ``never_measured`` when no frame of the run had
all N spots (the errors were never measured: the summary's error norms are null, not zero). With the
40 ms period and the default 0.2 s, five lost frames in a row are tolerated and the sixth ends the run.
"""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, EventStatus, LeafSystem
from pydrake.systems.sensors import ImageGrey8U

from ..config import Scenario
from ..errors import ServoTermination
from .detect import Blobs, SpotDetection, detect
from .identify import EpipolarModel, Identification, count_word

#: Slack on the timeout comparison (s), against round-off in the event times.
TIME_EPS = 1e-9


def _empty_detection(n: int = 4) -> SpotDetection:
    ident = Identification(np.full((n, 2), np.nan), np.zeros(n, bool), ["missing"] * n, np.full(n, -1))
    return SpotDetection(ident.pixels, ident.valid, ident, Blobs())


class SpotSensor(LeafSystem):
    """Image -> per-laser pixels with the lost-spot policy (module docstring).

    Input ``image`` (ImageGrey8U, the formed frame); ``look``: the (H, W) bool mask of the pixels the
    detector looks at (look.LookWindows.mask), None for all. With N = ``model.n_lasers`` (4 for the paper's cross):
    outputs ``detection`` (a SpotDetection: pixels, valid flags, blobs), ``pixels`` (2N: this frame's if all N
    spots are valid, else the last good frame's), ``valid`` (N: this frame's flags) and ``time_since_good`` (1, s).
    Discrete state: the last good pixels (2N) and [the time of that frame, 1 once a frame had all N spots else 0]
    (2), updated every ``period``.
    """

    def __init__(
        self,
        scenario: Scenario,
        model: EpipolarModel,
        initial_pixels: np.ndarray,
        period: float,
        look: np.ndarray | None = None,
    ):
        super().__init__()
        self.sensing, self.model, self.look = scenario.sensing, model, look
        self.period, self.timeout = float(period), float(scenario.sensing.spot_timeout)
        w, h = scenario.intrinsics.width, scenario.intrinsics.height
        self._image = self.DeclareAbstractInputPort("image", AbstractValue.Make(ImageGrey8U(w, h)))
        n = self.n_lasers = model.n_lasers
        self._held = self.DeclareDiscreteState(BasicVector(np.asarray(initial_pixels, float).reshape(2 * n)))
        self._t_good = self.DeclareDiscreteState(BasicVector([0.0, 0.0]))
        self._detection = self.DeclareAbstractOutputPort(
            "detection",
            lambda: AbstractValue.Make(_empty_detection(n)),
            self._calc_detection,
            {self._image.ticket(), self.time_ticket()},
        )
        self.DeclareVectorOutputPort("pixels", 2 * n, self._calc_pixels)
        self.DeclareVectorOutputPort("valid", n, self._calc_valid)
        self.DeclareVectorOutputPort(
            "time_since_good", 1, self._calc_since, {self.time_ticket(), self.discrete_state_ticket(self._t_good)}
        )
        self.DeclarePeriodicDiscreteUpdateEvent(self.period, 0.0, self._update)

    def _calc_detection(self, context, output):
        image = self._image.Eval(context).data[:, :, 0]
        output.set_value(detect(image, self.model, self.sensing, look=self.look))

    def _calc_pixels(self, context, output):
        det = self._detection.Eval(context)
        if det.all_valid:
            output.SetFromVector(det.pixels.reshape(-1))
        else:
            output.SetFromVector(context.get_discrete_state(self._held).get_value())

    def _calc_valid(self, context, output):
        output.SetFromVector(self._detection.Eval(context).valid.astype(float))

    def _calc_since(self, context, output):
        output.SetFromVector([context.get_time() - context.get_discrete_state(self._t_good).get_value()[0]])

    def _update(self, context, discrete_state):
        det = self._detection.Eval(context)
        t = context.get_time()
        if det.all_valid:
            discrete_state.get_mutable_vector(self._held).SetFromVector(det.pixels.reshape(-1))
            discrete_state.get_mutable_vector(self._t_good).SetFromVector([t, 1.0])
            return EventStatus.Succeeded()
        t_good, ever = context.get_discrete_state(self._t_good).get_value()
        word = count_word(self.n_lasers)
        if t - t_good > self.timeout + TIME_EPS and not ever:
            raise ServoTermination(
                "never_measured",
                f"{det.identification.message()} at t = {t:.3f} s; no frame had all {word} spots since t = 0 "
                f"(timeout {self.timeout:g} s): the errors were never measured",
            )
        if t - t_good > self.timeout + TIME_EPS:
            raise ServoTermination(
                "spot_lost",
                f"{det.identification.message()} at t = {t:.3f} s; last frame with all {word} spots at "
                f"t = {t_good:.3f} s (timeout {self.timeout:g} s)",
            )
        return EventStatus.Succeeded()


def frame_indices(n_frames: int, duration: float, period: float) -> set[int]:
    """Indices k (t = k period) of ``n_frames`` frames evenly spread over [0, duration]."""
    last = int(np.floor(duration / period + 1e-9))
    if n_frames <= 0:
        return set()
    if n_frames == 1:
        return {0}
    return {int(round(j * last / (n_frames - 1))) for j in range(n_frames)}


class FrameRecorder(LeafSystem):
    """Keeps copies of chosen frames (a recorder, like a logger): inputs ``image`` and ``detection``.

    Publishes every ``period``; stores (t, (H, W) uint8 array, SpotDetection) for the frame indices in ``keep`` in
    ``self.frames`` and always the latest one in ``self.last`` (the frame a run ended on).
    """

    def __init__(self, scenario: Scenario, period: float, keep: set[int], n_lasers: int = 4):
        super().__init__()
        self.period, self.keep = float(period), set(keep)
        self.frames: list = []
        self.last = None
        w, h = scenario.intrinsics.width, scenario.intrinsics.height
        self._image = self.DeclareAbstractInputPort("image", AbstractValue.Make(ImageGrey8U(w, h)))
        self._detection = self.DeclareAbstractInputPort("detection", AbstractValue.Make(_empty_detection(n_lasers)))
        self.DeclarePeriodicPublishEvent(self.period, 0.0, self._publish)

    def _publish(self, context):
        t = context.get_time()
        k = int(round(t / self.period))
        record = (t, np.array(self._image.Eval(context).data[:, :, 0], copy=True), self._detection.Eval(context))
        self.last = record
        if k in self.keep and all(abs(f[0] - t) > 1e-9 for f in self.frames):
            self.frames.append(record)
        return EventStatus.Succeeded()
