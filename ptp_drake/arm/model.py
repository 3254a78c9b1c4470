"""The 6-DOF arm: model loading, FK/Jacobian/IK helpers and the arm LeafSystems.

Frames: W robot world (base at its origin, z_W up), C the camera frame at the
flange (``camera_link`` of models/ptp_arm.urdf, z_C along the tool axis), P the
panel frame: the object plane is z_P = 0 and P plays the role of the world of
the free-camera scenes (``diagrams.initial_camera_pose`` gives X_PC).

Twists on ports are the paper's (V, Omega) in the camera frame (eq. 1); Drake's
spatial velocities are (omega, v), hence the row swap in :meth:`ArmModel.J_C`.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.inverse_kinematics import (
    DifferentialInverseKinematicsParameters,
    DifferentialInverseKinematicsStatus,
    DoDifferentialInverseKinematics,
    InverseKinematics,
)
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import JacobianWrtVariable
from pydrake.solvers import Solve
from pydrake.systems.framework import LeafSystem_
from pydrake.systems.scalar_conversion import TemplateSystem

import ptp_drake

from ..config.arm import ArmConfig
from ..errors import ConfigError, ServoTermination
from ..scalar import solve
from ..systems import SCALARS, pose_to_vector

#: The models directory: ``models/`` of the source tree (editable install), else the copy a regular
#: install puts in ``<prefix>/share/ptp_drake/models`` (pyproject data-files).
_MODEL_DIRS = (
    Path(ptp_drake.__file__).resolve().parents[1] / "models",
    Path(sys.prefix) / "share" / "ptp_drake" / "models",
)
MODELS_DIR = next((d for d in _MODEL_DIRS if (d / "ptp_arm.urdf").is_file()), _MODEL_DIRS[0])
ARM_URDF = MODELS_DIR / "ptp_arm.urdf"
JOINT_NAMES = (
    "shoulder_pan_joint",
    "shoulder_lift_joint",
    "elbow_joint",
    "wrist_1_joint",
    "wrist_2_joint",
    "wrist_3_joint",
)
CAMERA_FRAME = "camera_link"
#: The arm starts (IK target) no closer than this to a singularity: sigma_min of the 6x6 J_V_WC.
MIN_SINGULAR_VALUE = 0.02
#: Largest accepted IK pose error (m, rad).
IK_TOLERANCE = 1e-6


def AddArm(plant: MultibodyPlant, config: ArmConfig | None = None):
    """Parse the arm's description (``config.urdf``, default models/ptp_arm.urdf) into ``plant`` and weld its
    ``config.base_frame`` to the world; returns the model instance (ConfigError naming the field if it fails)."""
    config = config or ArmConfig()
    path = Path(config.urdf) if config.urdf else ARM_URDF
    if not path.is_file():
        raise ConfigError(f"arm.urdf: {path} is missing")
    try:
        (instance,) = Parser(plant).AddModels(str(path))
        plant.WeldFrames(plant.world_frame(), plant.GetFrameByName(config.base_frame, instance))
    except (RuntimeError, ValueError) as exc:
        raise ConfigError(f"arm.urdf: {path}: {str(exc).splitlines()[0]}") from None
    return instance


class ArmModel:
    """A standalone float MultibodyPlant of the arm (and its AutoDiffXd conversion) for FK, J and IK."""

    def __init__(self, config: ArmConfig | None = None):
        self.config = (config or ArmConfig()).validate()
        self.plant = MultibodyPlant(0.0)
        self.instance = AddArm(self.plant, self.config)
        self.plant.Finalize()
        if self.plant.num_positions() != 6 or not self.plant.HasFrameNamed(self.config.camera_frame):
            raise ConfigError(
                f"arm.urdf: the arm must have 6 joints and a frame {self.config.camera_frame!r} (arm.camera_frame), "
                f"got {self.plant.num_positions()} positions"
            )
        default = not self.config.urdf
        self.joints = [self.plant.GetJointByName(n) for n in JOINT_NAMES] if default else [
            self.plant.get_joint(i) for i in self.plant.GetJointIndices(self.instance)
            if self.plant.get_joint(i).num_positions() == 1
        ]  # fmt: skip
        self.joint_names = [j.name() for j in self.joints]
        lo, hi = self.plant.GetPositionLowerLimits(), self.plant.GetPositionUpperLimits()
        vmax = self.plant.GetVelocityUpperLimits()
        c = self.config
        self.q_lower = np.asarray(c.position_lower if c.position_lower is not None else lo, float)
        self.q_upper = np.asarray(c.position_upper if c.position_upper is not None else hi, float)
        self.v_max = np.asarray(c.velocity_limit if c.velocity_limit is not None else vmax, float)
        if np.any(self.q_lower >= self.q_upper):
            raise ConfigError(f"arm.position_lower/upper: lower must be < upper, got {self.q_lower} / {self.q_upper}")
        self.X_WP = c.X_WP()
        self._per_T: dict = {}

    # --- per-scalar plant, context, frames (template lookups and contexts are cached) ---
    def for_scalar(self, T):
        """The plant, context and frames for scalar type T (float or AutoDiffXd), built once per type."""
        if T not in self._per_T:
            plant = self.plant if T is float else self.plant.ToAutoDiffXd()
            self._per_T[T] = dict(
                plant=plant,
                context=plant.CreateDefaultContext(),
                frame_C=plant.GetFrameByName(self.config.camera_frame),
                frame_W=plant.world_frame(),
                last_q=None,
            )
        return self._per_T[T]

    def _set_q(self, d, q):
        if d["plant"] is self.plant:
            q = np.asarray(q, float)
            if d["last_q"] is not None and np.array_equal(q, d["last_q"]):
                return
            d["last_q"] = q.copy()
        d["plant"].SetPositions(d["context"], q)

    def X_WC(self, q, T=float):
        """Camera pose in the world by forward kinematics (RigidTransform_[T])."""
        d = self.for_scalar(T)
        self._set_q(d, q)
        return d["frame_C"].CalcPoseInWorld(d["context"])

    def J_C(self, q, T=float) -> np.ndarray:
        """6x6 Jacobian of the camera twist (V, Omega) expressed in C (paper order) w.r.t. qdot."""
        d = self.for_scalar(T)
        self._set_q(d, q)
        J = d["plant"].CalcJacobianSpatialVelocity(
            d["context"], JacobianWrtVariable.kV, d["frame_C"], np.zeros(3), d["frame_W"], d["frame_C"]
        )
        return np.vstack([J[3:], J[:3]])

    def min_singular_value(self, q) -> float:
        """Smallest singular value of the camera Jacobian J_C(q) (distance to a singularity)."""
        return float(np.linalg.svd(self.J_C(q), compute_uv=False)[-1])

    def solve_ik(self, X_WC_target: RigidTransform, q_seed=None, what: str = "initial pose") -> np.ndarray:
        """Joint angles putting C at ``X_WC_target`` (Drake InverseKinematics + Solve, seeded at q_nominal).

        Raises ConfigError when IK fails, the pose error exceeds IK_TOLERANCE, or
        the configuration is (near) singular (sigma_min(J) < MIN_SINGULAR_VALUE).
        """
        seed = np.asarray(self.config.q_nominal if q_seed is None else q_seed, float)
        ik = InverseKinematics(self.plant, with_joint_limits=True)
        frame_C = self.plant.GetFrameByName(self.config.camera_frame)
        p = X_WC_target.translation()
        ik.AddPositionConstraint(frame_C, np.zeros(3), self.plant.world_frame(), p, p)
        ik.AddOrientationConstraint(self.plant.world_frame(), X_WC_target.rotation(), frame_C, RotationMatrix(), 0.0)
        prog = ik.get_mutable_prog()
        prog.AddQuadraticErrorCost(np.eye(6), seed, ik.q())
        prog.AddBoundingBoxConstraint(self.q_lower, self.q_upper, ik.q())
        prog.SetInitialGuess(ik.q(), seed)
        result = Solve(prog)
        q = self._polish(result.GetSolution(ik.q()), X_WC_target)
        err_p, err_R = self.pose_error(q, X_WC_target)
        if err_p > IK_TOLERANCE or err_R > IK_TOLERANCE:
            raise ConfigError(
                f"{what}: the camera pose p_WC = {np.round(p, 4).tolist()} m is not reachable by the arm within "
                f"its joint limits (IK {'failed' if not result.is_success() else 'succeeded'}, position error "
                f"{err_p:.3g} m, rotation error {err_R:.3g} rad); change arm.panel_xyz, initial_distance, "
                f"depth or initial_tilt_deg"
            )
        outside = self.outside_limits(q)  # the pose is reached: a failed solve means a joint limit
        if outside:
            raise ConfigError(
                f"{what}: the camera pose p_WC = {np.round(p, 4).tolist()} m is reachable only outside the "
                f"joint limits ({outside}); change arm.panel_xyz, initial_distance, depth or initial_tilt_deg"
            )
        smin = self.min_singular_value(q)
        if smin < MIN_SINGULAR_VALUE:
            raise ConfigError(
                f"{what}: the arm configuration q = {np.round(q, 4).tolist()} is singular "
                f"(smallest singular value of J_V_WC {smin:.3g} < {MIN_SINGULAR_VALUE}); "
                f"change arm.panel_xyz or the initial pose"
            )
        return q

    def _polish(self, q, X_WC_target: RigidTransform, iterations: int = 4) -> np.ndarray:
        """Newton steps on the pose error with J_V_WC (the IK solver stops at ~1e-6 in rotation)."""
        q = np.asarray(q, float).copy()
        for _ in range(iterations):
            X = self.X_WC(q)
            X_CT = X.inverse() @ X_WC_target  # target in C: twist (V, Omega) in C moving C onto it
            aa = X_CT.rotation().ToAngleAxis()
            twist = np.concatenate([X_CT.translation(), aa.axis() * aa.angle()])
            J = self.J_C(q)
            if np.linalg.svd(J, compute_uv=False)[-1] < 1e-6:
                break
            q = q + np.linalg.solve(J, twist)
        return q

    def pose_error(self, q, X_WC_target: RigidTransform) -> tuple[float, float]:
        """(|p_WC(q) - p_target| in m, rotation angle between R_WC(q) and R_target in rad)."""
        X = self.X_WC(q)
        dp = float(np.linalg.norm(X.translation() - X_WC_target.translation()))
        R_CT = X.rotation().inverse() @ X_WC_target.rotation()
        return dp, float(R_CT.ToAngleAxis().angle())  # in [0, pi] (via the quaternion: accurate near 0 and pi)

    def joint_limit_binding(self, q, qdot, dt) -> str | None:
        """A message naming the first joint whose position (q + qdot dt) or velocity limit binds, or None."""
        q, qdot = np.asarray(q, float), np.asarray(qdot, float)
        q_next = q + dt * qdot
        for i, name in enumerate(self.joint_names):
            if abs(qdot[i]) > self.v_max[i]:
                return f"{name}: |qdot| = {abs(qdot[i]):.4g} rad/s exceeds the velocity limit {self.v_max[i]:.4g} rad/s"
            if q_next[i] > self.q_upper[i] or q_next[i] < self.q_lower[i]:
                side, lim = ("upper", self.q_upper[i]) if q_next[i] > self.q_upper[i] else ("lower", self.q_lower[i])
                return (
                    f"{name}: q = {q[i]:.4f} rad, {abs(lim - q[i]):.3g} rad from its {side} position limit "
                    f"{lim:.4f} rad, would pass it within {dt:g} s at qdot = {qdot[i]:.4g} rad/s"
                )
        return None

    def outside_limits(self, q) -> str:
        """The joints of ``q`` outside their position limits, as ``name q = .. rad not in [lo, hi]``; '' if none."""
        q = np.asarray(q, float)
        bad = [
            f"{name} q = {q[i]:.4f} rad not in [{self.q_lower[i]:.4f}, {self.q_upper[i]:.4f}]"
            for i, name in enumerate(self.joint_names)
            if not self.q_lower[i] - 1e-9 <= q[i] <= self.q_upper[i] + 1e-9
        ]
        return "; ".join(bad)


@TemplateSystem.define("CameraForwardKinematics_", T_list=SCALARS)
def CameraForwardKinematics_(T):
    class Impl(LeafSystem_[T]):
        """X_WC from the joint positions by the arm's MultibodyPlant_[T] (FK).

        Input ``q`` (6, or the 12-vector plant state (q, v) with ``state_input``);
        output ``X_WC`` (12, the systems.py layout).
        """

        def _construct(self, arm: ArmModel = None, state_input: bool = False, converter=None):
            LeafSystem_[T].__init__(self, converter)
            self.arm, self.state_input = arm, state_input
            self._T = T
            assert arm is not None, "arm: an ArmModel is required"
            arm.for_scalar(T)
            self._q = self.DeclareVectorInputPort("q", 12 if state_input else 6)
            self.DeclareVectorOutputPort("X_WC", 12, self._calc)

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, other.arm, other.state_input, converter=converter)

        def _calc(self, context, output):
            q = self._q.Eval(context)[:6]
            X = self.arm.X_WC(q, self._T)
            output.SetFromVector(pose_to_vector(X.rotation().matrix(), X.translation()))

    return Impl


@TemplateSystem.define("DifferentialIK_", T_list=SCALARS)
def DifferentialIK_(T):
    class Impl(LeafSystem_[T]):
        """Commanded camera twist V_C -> joint velocities: qdot = J_V_WC(q)^-1 V_C (J expressed in C).

        Inputs ``V_C`` (6, (V, Omega) in C) and ``q`` (6); outputs ``qdot`` (6) and
        ``limit_active`` (1: 1.0 while a joint limit binds, else 0.0).

        With ``limits`` (float only) the joint position limits (over the horizon
        ``dt``: q + qdot dt) and velocity limits are respected: when the exact
        solution violates one, Drake's DoDifferentialInverseKinematics QP gives
        the limit-respecting velocity, which realises only a fraction alpha of V_C.
        ``on_limit = "stop"`` then raises ServoTermination('joint_limit') naming the
        joint; ``"saturate"`` outputs the QP's velocities and the run goes on. While
        no limit binds, the QP's solution is the exact one (J is square and
        invertible, alpha = 1), so it is not solved.
        """

        def _construct(
            self, arm: ArmModel = None, limits: bool = True, dt: float = 1e-3, on_limit: str = "stop", converter=None
        ):
            LeafSystem_[T].__init__(self, converter)
            self.arm, self.limits, self.dt, self.on_limit = arm, bool(limits), float(dt), on_limit
            self._T = T
            assert arm is not None, "arm: an ArmModel is required"
            arm.for_scalar(T)
            self._V = self.DeclareVectorInputPort("V_C", 6)
            self._q = self.DeclareVectorInputPort("q", 6)
            self.DeclareVectorOutputPort("qdot", 6, self._calc)
            self.DeclareVectorOutputPort("limit_active", 1, self._calc_active)
            self.qp_calls = 0
            self._last = (None, None, None)  # (q, V) -> (qdot, active): the QP is solved once per input

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, other.arm, other.limits, other.dt, other.on_limit, converter=converter)

        def _solve(self, context):
            q, V = self._q.Eval(context), self._V.Eval(context)
            if (
                self._T is float
                and self._last[0] is not None
                and np.array_equal(q, self._last[0])
                and np.array_equal(V, self._last[1])
            ):
                return self._last[2]
            J = self.arm.J_C(q, self._T)
            qdot, active = solve(J, V), False
            if self.limits and self._T is float:
                why = self.arm.joint_limit_binding(q, qdot, self.dt)
                if why is not None:
                    qdot, active = self._limited(q, V, J, why), True
            if self._T is float:
                self._last = (np.array(q), np.array(V), (qdot, active))
            return qdot, active

        def _calc(self, context, output):
            output.SetFromVector(self._solve(context)[0])

        def _calc_active(self, context, output):
            output.SetFromVector([1.0 if self._solve(context)[1] else 0.0])

        def _limited(self, q, V, J, why):
            """Drake's limit-aware diff IK: its velocities (``saturate``) or the end of the run (``stop``)."""
            self.qp_calls += 1
            p = DifferentialInverseKinematicsParameters(6, 6)
            p.set_time_step(self.dt)
            p.set_joint_position_limits((self.arm.q_lower, self.arm.q_upper))
            p.set_joint_velocity_limits((-self.arm.v_max, self.arm.v_max))
            p.set_nominal_joint_position(np.asarray(q, float))
            p.set_joint_centering_gain(np.zeros((6, 6)))
            V_drake = np.concatenate([V[3:], V[:3]])
            J_drake = np.vstack([J[3:], J[:3]])
            res = DoDifferentialInverseKinematics(np.asarray(q, float), np.zeros(6), V_drake, J_drake, p)
            found = (
                res.status == DifferentialInverseKinematicsStatus.kSolutionFound and res.joint_velocities is not None
            )
            if found and self.on_limit == "saturate":
                return np.asarray(res.joint_velocities, float)
            if found:
                achieved = J @ res.joint_velocities
                alpha = float(np.linalg.norm(achieved) / max(np.linalg.norm(V), 1e-300))
                detail = f"limit-aware diff IK scales the twist to {alpha:.3f} of V_C"
            else:
                detail = f"limit-aware diff IK: {res.status}"
            raise ServoTermination("joint_limit", f"{why}; {detail}; q = {np.round(q, 4).tolist()}")

    return Impl


CameraForwardKinematics = CameraForwardKinematics_[None]
DifferentialIK = DifferentialIK_[None]
