"""Discrete fault systems of the sensor chain: lost frames (FrameDrop) and latency (CommandDelay).

Both are discrete at the control period T, so the sampled free-camera loop (DiscreteFreeCameraPlant
and a feedthrough controller) stays purely discrete and linearizable (faults/stability.py).
:func:`AddFrameDrop` and :func:`AddCommandDelay` are the hooks of ``diagrams.AddSensorAndController``::

    projection ─pixels─▶ frame_drop ─▶ features ─▶ controller ─V_C─▶ command_delay ─V_C─▶ plant
                            ▲
    drop_draw (RandomSource, uniform, period T)

A lost frame never reaches the feature extractor: it sees the last received image again, so the
controller (a function of the image) gives its last command again, exactly. Dropping the image
rather than the command keeps that true with a zero-order-hold controller too (the command it holds
at an update instant is one period old, the image is not).
"""

from __future__ import annotations

import numpy as np
from pydrake.autodiffutils import AutoDiffXd
from pydrake.common import RandomDistribution
from pydrake.systems.framework import BasicVector_, LeafSystem_, SystemBase
from pydrake.systems.primitives import LogVectorOutput, RandomSource
from pydrake.systems.scalar_conversion import TemplateSystem

from ..errors import ConfigError

SCALARS = [float, AutoDiffXd]
#: Name of the logger of the lost-frame flag (fault_summary finds it by name).
DROP_LOG = "fault_log_dropped"


def _value(x) -> float:
    """The float value of a float or AutoDiffXd scalar."""
    return float(x.value()) if isinstance(x, AutoDiffXd) else float(x)


@TemplateSystem.define("CommandDelay_", T_list=SCALARS)
def CommandDelay_(T):
    class Impl(LeafSystem_[T]):
        """A delay line of ``latency`` periods: output V_C(t_k) = input V_C(t_(k-N)), zero before t_N.

        Discrete state: the last N inputs (N x size, newest first), shifted at every period (first
        update at t = 0). Input ``V_C`` (size); output ``V_C`` (size, the oldest stored input; no
        direct feedthrough). The twist applied on [t_k, t_k+1) is the one computed from the image of
        t_(k-N), with a feedthrough controller and the DiscreteFreeCameraPlant (which reads the delay
        before its update at t_k) and with a zero-order-hold controller (whose output the delay reads
        before the controller's update at t_k) alike.
        """

        def _construct(self, latency: int = 1, period: float = 0.04, size: int = 6, converter=None):
            LeafSystem_[T].__init__(self, converter)
            self.latency, self.period, self.size = int(latency), float(period), int(size)
            if self.latency < 1 or not self.period > 0:
                raise ConfigError(f"latency: the delay line needs N >= 1 frames and T > 0, got {latency}, {period}")
            state = self.DeclareDiscreteState(BasicVector_[T](np.zeros(self.latency * self.size)))
            self._state = state
            self.DeclarePeriodicDiscreteUpdateEvent(self.period, 0.0, self._update)
            self._u = self.DeclareVectorInputPort("V_C", self.size)
            self.DeclareVectorOutputPort("V_C", self.size, self._calc, prerequisites_of_calc={SystemBase.xd_ticket()})

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, other.latency, other.period, other.size, converter=converter)

        def _update(self, context, discrete_state):
            x = context.get_discrete_state_vector().CopyToVector()
            u = self._u.Eval(context)
            discrete_state.set_value(0, np.concatenate([u, x[: -self.size]]))

        def _calc(self, context, output):
            output.SetFromVector(context.get_discrete_state_vector().CopyToVector()[-self.size :])

    return Impl


@TemplateSystem.define("FrameDrop_", T_list=SCALARS)
def FrameDrop_(T):
    class Impl(LeafSystem_[T]):
        """Lost frames: a lost image is replaced by the last received one.

        Inputs ``pixels`` (size, the image of this instant) and ``draw`` (1, uniform in [0, 1) at the
        control period, a Drake RandomSource); the frame is lost when draw < rate. Discrete state: the
        last received image (the first image is never lost: the state starts at NaN and is replaced).
        Outputs ``pixels`` (size: the held image or the input, direct feedthrough) and ``dropped`` (1:
        1.0 for a lost frame).
        """

        def _construct(self, rate: float = 0.0, period: float = 0.04, size: int = 8, converter=None):
            LeafSystem_[T].__init__(self, converter)
            self.rate, self.period, self.size = float(rate), float(period), int(size)
            if not (0.0 <= self.rate < 1.0 and self.period > 0):
                raise ConfigError(f"drop_rate: must be in [0, 1) with a period > 0, got {rate}, {period}")
            self.DeclareDiscreteState(BasicVector_[T](np.full(self.size, np.nan)))
            self.DeclarePeriodicDiscreteUpdateEvent(self.period, 0.0, self._update)
            self._u = self.DeclareVectorInputPort("pixels", self.size)
            self._draw = self.DeclareVectorInputPort("draw", 1)
            self._out = self.DeclareVectorOutputPort("pixels", self.size, self._calc)
            self.DeclareVectorOutputPort("dropped", 1, self._calc_dropped)

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, other.rate, other.period, other.size, converter=converter)

        def _lost(self, context) -> bool:
            held = context.get_discrete_state_vector().CopyToVector()
            return _value(self._draw.Eval(context)[0]) < self.rate and not np.isnan(_value(held[0]))

        def _calc(self, context, output):
            if self._lost(context):
                output.SetFromVector(context.get_discrete_state_vector().CopyToVector())
            else:
                output.SetFromVector(self._u.Eval(context))

        def _calc_dropped(self, context, output):
            output.SetFromVector([1.0 if self._lost(context) else 0.0])

        def _update(self, context, discrete_state):
            discrete_state.set_value(0, self._out.Eval(context))

    return Impl


CommandDelay = CommandDelay_[None]
FrameDrop = FrameDrop_[None]


def AddFrameDrop(builder, scenario, pixels_port, log: bool = True) -> dict:
    """Lost frames (``scenario.faults.drop_rate``) between the image ``pixels_port`` and the features.

    Returns ``frame_drop``, ``drop_draw`` and ``pixels`` (the port the feature extractor reads). The
    lost-frame flag is logged (``DROP_LOG``) at the control period when ``log``.
    """
    T = scenario.period
    drop = builder.AddNamedSystem("frame_drop", FrameDrop(scenario.faults.drop_rate, T, pixels_port.size()))
    draw = builder.AddNamedSystem("drop_draw", RandomSource(RandomDistribution.kUniform, 1, T))
    builder.Connect(pixels_port, drop.GetInputPort("pixels"))
    builder.Connect(draw.get_output_port(0), drop.GetInputPort("draw"))
    if log:
        LogVectorOutput(drop.GetOutputPort("dropped"), builder, T).set_name(DROP_LOG)
    return {"frame_drop": drop, "drop_draw": draw, "pixels": drop.GetOutputPort("pixels")}


def AddCommandDelay(builder, scenario, V_C_port) -> dict:
    """``scenario.faults.latency_frames`` periods of latency after the controller output ``V_C_port``.

    Returns ``command_delay`` and ``V_C`` (the port of the command the plant receives).
    """
    delay = CommandDelay(scenario.faults.latency_frames, scenario.period, V_C_port.size())
    delay = builder.AddNamedSystem("command_delay", delay)
    builder.Connect(V_C_port, delay.GetInputPort("V_C"))
    return {"command_delay": delay, "V_C": delay.GetOutputPort("V_C")}


def fault_summary(diagram, root_context, scenario) -> dict:
    """``{"faults": {latency_frames, drop_rate[, dropped_frames, frames]}}`` for summary.json."""
    out = scenario.faults.to_json()
    if diagram is not None and scenario.faults.drop_rate > 0 and diagram.HasSubsystemNamed(DROP_LOG):
        logger = diagram.GetSubsystemByName(DROP_LOG)
        flags = logger.FindLog(root_context).data()[0]
        out.update(dropped_frames=int(np.sum(flags > 0.5)), frames=int(flags.size))
    return {"faults": out}
