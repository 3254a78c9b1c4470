"""Poses of a free-camera scene as a function of its scenario: the world plane and the camera at t = 0."""

from __future__ import annotations

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix

from .config import Scenario
from .geometry import plane_from_tilt

#: World plane of the free-camera scenes: z_W = 0, normal pointing away from the camera (-z_W).
N_W = np.array([0.0, 0.0, -1.0])
D_W = 0.0


def initial_camera_pose(scenario: Scenario) -> RigidTransform:
    """X_WC(0): camera at `initial_distance` from the plane, tilted per Appendix A (eq. 196)."""
    alpha_x, alpha_y = np.radians(scenario.initial_tilt_deg)
    n_C, D = plane_from_tilt(alpha_x, alpha_y, scenario.initial_distance)
    # R_WC must map n_C to N_W: looking down (Rot_X(pi)) composed with the
    # minimal rotation taking n_C to +z (the transpose of cR_o, eq. 222).
    R_down = RotationMatrix.MakeXRotation(np.pi)
    R_tilt = RotationMatrix.MakeFromOneVector(n_C, 2).inverse()
    R_WC = R_down @ R_tilt
    return RigidTransform(R_WC, np.array([0.0, 0.0, -D]))
