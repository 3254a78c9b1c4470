"""Local stability at the goal on the arm: Drake ``Linearize`` of the continuous kinematic arm loop.

The state is q (6 joint angles); at a non-singular goal configuration q* the
joint-space A = J^-1 A_cam J is similar to the free-camera A (the camera pose is
a local diffeomorphism of q), so it has the same 3 task eigenvalues
-lambda sigma_i and 3 structural zeros.
"""

from __future__ import annotations

from pydrake.math import RigidTransform, RollPitchYaw

from ..servo import MakeArmServoDiagram
from ..stability import StabilityConfig, StabilityResult, goal_state, linearize_continuous_goal, sensor_and_law
from .model import ArmConfig, ArmModel


def goal_camera_pose_W(arm: ArmModel, depth: float) -> RigidTransform:
    """X_WC* = X_WP X_PC*: the camera parallel to the panel at Z* (stability.goal_state in the panel frame)."""
    g = goal_state(depth)
    return arm.X_WP @ RigidTransform(RollPitchYaw(g[3:]), g[:3])


def arm_linearized_sigma(cfg: StabilityConfig, arm_config: ArmConfig | None = None) -> StabilityResult:
    """sigma from Linearize of the kinematic arm diagram at the goal configuration q* (IK of X_WC*).

    A StabilityResult as stability.linearized_sigma (route ``linearize-arm``), with ``extra``
    holding ``q_goal`` and ``min_singular_value`` of J_V_WC(q*).
    Raises ConfigError when q* is unreachable/singular, NoEquilibriumError when
    the goal is not an equilibrium.
    """
    sc, sensor, _ = sensor_and_law(cfg)
    arm = ArmModel(arm_config or ArmConfig(limits=False))
    q_goal = arm.solve_ik(goal_camera_pose_W(arm, sc.depth), what="goal camera pose")
    sd = MakeArmServoDiagram(
        sc,
        cfg.features,
        cfg.law,
        arm.config,
        "kinematic",
        log_period=None,
        with_noise=False,
        with_scene_graph=False,
        q0=q_goal,
        model=sensor.estimate,
    )
    ctx = sd.diagram.CreateDefaultContext()
    sd.joints.GetMyMutableContextFromRoot(ctx).get_mutable_continuous_state_vector().SetFromVector(q_goal)
    out = linearize_continuous_goal(sd.diagram, ctx, sc.gain, "linearize-arm")
    out.extra = {"q_goal": [float(v) for v in q_goal], "min_singular_value": arm.min_singular_value(q_goal)}
    return out
