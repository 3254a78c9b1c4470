"""The motion of a surface frame: X_WS(t) = X_WS(0) X_S0S(t), for a constant twist or keyframes.

A constant body twist gives X_S0S(t) = exp(t [twist]^) (se3.se3_exp_body, generic over float and AutoDiffXd);
keyframes give X_S0S(t) from Drake's ``PiecewisePose.MakeLinear`` (position linear, rotation slerped; the first
keyframe held before its time, the last after). The keyframed pose is a float function of time: an AutoDiffXd
time is read as its value (no derivative with respect to time; a moving surface has no equilibrium to linearize).
"""

from __future__ import annotations

import numpy as np
from pydrake.math import RigidTransform, RollPitchYaw

from ..config.surface import SurfaceMotion
from ..scalar import scalar_value
from ..se3 import se3_exp_body, se3_exp_body_batch


class SurfaceMotionModel:
    """X_WS(t) from the pose at t = 0 and a SurfaceMotion (validated); ``moving``: the pose depends on time."""

    def __init__(self, motion: SurfaceMotion, R0: np.ndarray, p0: np.ndarray):
        self.motion = motion.validate()
        self.R0, self.p0 = np.asarray(R0, float), np.asarray(p0, float)
        self.twist = np.asarray(motion.twist, float)
        self.moving = not motion.is_still()
        self.trajectory = None
        kf = motion.keyframes
        if kf is not None:
            from pydrake.trajectories import PiecewisePose

            poses = [
                RigidTransform(RollPitchYaw(np.radians(r)), np.asarray(p, float)) for p, r in zip(kf.xyz, kf.rpy_deg)
            ]
            self.trajectory = PiecewisePose.MakeLinear(list(map(float, kf.times)), poses)

    def _keyframed(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        traj = self.trajectory
        assert traj is not None
        X = traj.GetPose(float(np.clip(t, traj.start_time(), traj.end_time())))
        return self.R0 @ X.rotation().matrix(), self.p0 + self.R0 @ X.translation()

    def pose(self, t) -> tuple[np.ndarray, np.ndarray]:
        """(R_WS, p_WS) at t: a float, an AutoDiffXd (its value for keyframes) or a float array (N,) (batched)."""
        if self.trajectory is not None:
            if np.ndim(t) > 0:
                Rs, ps = zip(*(self._keyframed(float(ti)) for ti in np.asarray(t, float)))
                return np.stack(Rs), np.stack(ps)
            return self._keyframed(float(scalar_value(t)))
        w, v = self.twist[:3], self.twist[3:]
        if np.ndim(t) > 0:
            t = np.asarray(t, float)[:, None]
            R0 = np.broadcast_to(self.R0, t.shape[:1] + (3, 3))
            p0 = np.broadcast_to(self.p0, t.shape[:1] + (3,))
            return se3_exp_body_batch(R0, p0, t * v, t * w, 1.0)
        return se3_exp_body(self.R0, self.p0, v, w, t)

    def velocity_S(self, t: float) -> np.ndarray:
        """The body twist (w, v) of S in S at t (rad/s, m/s): the constant twist, or the keyframes' segment's."""
        if self.trajectory is None:
            return self.twist.copy()
        traj = self.trajectory
        if not traj.start_time() <= t < traj.end_time():
            return np.zeros(6)
        R_S0S = traj.GetPose(t).rotation().matrix()
        V = traj.GetVelocity(t)  # (w, v) of S in S0
        return np.concatenate([R_S0S.T @ V[:3], R_S0S.T @ V[3:]])
