"""The LCM blocks of the hardware loop: messages in, the safe joint command out, frames out of the cell.

* :class:`StatusDecoder`: ``lcmt_iiwa_status`` -> measured joint positions ``q`` and ``utime``.
* :class:`ImageDecoder`: ``lcmt_image_array`` -> the grey frame (ImageGrey8U) the SpotSensor detects in.
* :class:`JointCommand`: the differential IK's joint velocities -> the ``lcmt_iiwa_command`` answering each status,
  within the joint position and velocity limits and never farther than ``v_max dt`` from the measured position
  (:func:`safe_command`); it holds the measured position while ``hold`` is set or a spot is not identified.
* :class:`ImageEncoder`: the cell's formed frame -> ``lcmt_image_array`` stamped with its exposure time.

The servo runs them event by event (hardware/loop.py): the decoders accept a subscriber's message by a forced
update, or refuse it (MessageError) and keep the last accepted one.
"""

from __future__ import annotations

import numpy as np
from drake import lcmt_iiwa_command, lcmt_iiwa_status, lcmt_image_array
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, EventStatus, LeafSystem
from pydrake.systems.sensors import ImageGrey8U

from .messages import command_message, image_frame, image_message, status_positions


def safe_command(q_cmd_prev, q_measured, qdot, dt: float, q_lower, q_upper, v_max) -> np.ndarray:
    """The next position command: the previous one moved by ``qdot dt``, within the position limits, then within
    ``v_max dt`` of the measured position (that bound wins: a command never jumps)."""
    q_next = np.clip(np.asarray(q_cmd_prev, float) + np.asarray(qdot, float) * dt, q_lower, q_upper)
    step = np.asarray(v_max, float) * dt
    return np.clip(q_next, q_measured - step, q_measured + step)


class StatusDecoder(LeafSystem):
    """Input ``status`` (lcmt_iiwa_status); outputs ``q`` (num_joints, rad) and ``utime`` (1, microseconds) of the
    last accepted status (zero before the first).

    A forced discrete update accepts the input's message (status_positions: MessageError, state unchanged, when it
    is malformed); the subscriber's state may hold a refused message, the outputs never show it."""

    def __init__(self, num_joints: int = 6):
        super().__init__()
        self.num_joints = num_joints
        self._in = self.DeclareAbstractInputPort("status", AbstractValue.Make(lcmt_iiwa_status()))
        self._q = self.DeclareDiscreteState(num_joints)
        self._utime = self.DeclareDiscreteState(1)
        self.DeclareForcedDiscreteUpdateEvent(self._accept)
        self.DeclareStateOutputPort("q", self._q)
        self.DeclareStateOutputPort("utime", self._utime)

    def _accept(self, context, discrete_state):
        msg = self._in.Eval(context)
        discrete_state.get_mutable_vector(self._q).SetFromVector(status_positions(msg, self.num_joints))
        discrete_state.get_mutable_vector(self._utime).SetFromVector([float(msg.utime)])
        return EventStatus.Succeeded()


class ImageDecoder(LeafSystem):
    """Input ``images`` (lcmt_image_array); outputs ``image`` (ImageGrey8U, width x height; black before the first)
    and ``utime`` (1, its exposure time in microseconds) of the last accepted frame.

    A forced unrestricted update accepts the input's message (image_frame: MessageError, state unchanged, when it
    is malformed)."""

    def __init__(self, width: int, height: int):
        super().__init__()
        self.width, self.height = width, height
        self._in = self.DeclareAbstractInputPort("images", AbstractValue.Make(lcmt_image_array()))
        self._frame = self.DeclareAbstractState(AbstractValue.Make(ImageGrey8U(width, height)))
        self._utime = self.DeclareDiscreteState(1)
        self.DeclareForcedUnrestrictedUpdateEvent(self._accept)
        self.DeclareStateOutputPort("image", self._frame)
        self.DeclareStateOutputPort("utime", self._utime)

    def _accept(self, context, state):
        msg = self._in.Eval(context)
        frame = image_frame(msg, self.width, self.height)
        state.get_mutable_abstract_state(int(self._frame)).get_mutable_value().mutable_data[:, :, 0] = frame
        state.get_mutable_discrete_state(int(self._utime)).SetFromVector([float(msg.images[0].header.utime)])
        return EventStatus.Succeeded()


class JointCommand(LeafSystem):
    """The safe position command (module docstring); updated by a forced discrete update, once per status.

    Inputs ``q`` (measured, 6), ``qdot`` (the differential IK's, 6), ``utime`` (1, the status's), ``valid`` (N,
    the spot sensor's flags, one per laser) and ``hold`` (1, set by the loop: a lost or refused message, the end of the run).
    State: the last command (6) and the utime of the status it answered (1; -1 before the first). Outputs
    ``command`` (lcmt_iiwa_command with the answered status's utime), ``q_command`` (6) and ``holding`` (1).
    The time step of a status is the utime difference to the previous one, at most ``max_dt`` s (the cell's status
    period): after a gap the command goes on from where it was (the arm paused), never jumps to catch up.
    """

    def __init__(self, q_lower, q_upper, v_max, max_dt: float, n_lasers: int = 4):
        super().__init__()
        self.q_lower, self.q_upper = np.asarray(q_lower, float), np.asarray(q_upper, float)
        self.v_max, self.max_dt = np.asarray(v_max, float), float(max_dt)
        n = len(self.q_lower)
        self._q = self.DeclareVectorInputPort("q", n)
        self._qdot = self.DeclareVectorInputPort("qdot", n)
        self._utime = self.DeclareVectorInputPort("utime", 1)
        self._valid = self.DeclareVectorInputPort("valid", int(n_lasers))
        self._hold = self.DeclareVectorInputPort("hold", 1)
        self._cmd = self.DeclareDiscreteState(n)
        self._last = self.DeclareDiscreteState(BasicVector([-1.0, 1.0]))  # (utime answered, holding)
        self.DeclareForcedDiscreteUpdateEvent(self._update)
        self.DeclareVectorOutputPort("q_command", n, self._calc_q, {self.xd_ticket()})
        self.DeclareVectorOutputPort("holding", 1, self._calc_holding, {self.xd_ticket()})
        self.DeclareAbstractOutputPort(
            "command", lambda: AbstractValue.Make(lcmt_iiwa_command()), self._calc_command, {self.xd_ticket()}
        )

    def _update(self, context, discrete_state):
        q, utime = self._q.Eval(context), float(self._utime.Eval(context)[0])
        last_utime = context.get_discrete_state(self._last).get_value()[0]
        holding = self._hold.Eval(context)[0] > 0.5 or last_utime < 0
        if not holding:
            holding = bool(np.any(self._valid.Eval(context) < 0.5))
        if holding:
            q_cmd = q
        else:
            dt = float(np.clip((utime - last_utime) * 1e-6, 0.0, self.max_dt))
            q_prev = context.get_discrete_state(self._cmd).get_value()
            q_cmd = safe_command(q_prev, q, self._qdot.Eval(context), dt, self.q_lower, self.q_upper, self.v_max)
        discrete_state.get_mutable_vector(self._cmd).SetFromVector(q_cmd)
        discrete_state.get_mutable_vector(self._last).SetFromVector([utime, 1.0 if holding else 0.0])
        return EventStatus.Succeeded()

    def _calc_q(self, context, output):
        output.SetFromVector(context.get_discrete_state(self._cmd).get_value())

    def _calc_holding(self, context, output):
        output.SetFromVector([context.get_discrete_state(self._last).get_value()[1]])

    def _calc_command(self, context, output):
        utime = context.get_discrete_state(self._last).get_value()[0]
        q = context.get_discrete_state(self._cmd).get_value()
        output.set_value(command_message(max(int(round(utime)), 0), q))


class ImageEncoder(LeafSystem):
    """Input ``image`` (ImageGrey8U); output ``images`` (lcmt_image_array, one grey image, ``header.utime`` = the
    context time in microseconds: the exposure time), compressed with ``compression``."""

    def __init__(self, width: int, height: int, compression: str = "none"):
        super().__init__()
        self.compression = compression
        self._in = self.DeclareAbstractInputPort("image", AbstractValue.Make(ImageGrey8U(width, height)))
        self.DeclareAbstractOutputPort("images", lambda: AbstractValue.Make(lcmt_image_array()), self._calc)

    def _calc(self, context, output):
        frame = self._in.Eval(context).data[:, :, 0]
        output.set_value(image_message(int(round(context.get_time() * 1e6)), frame, self.compression))
