"""The 6-DOF arm: model (FK, camera Jacobian, IK) and its LeafSystems, the arm servo diagrams, their stability."""

from .model import ARM_URDF, AddArm, ArmConfig, ArmModel, CameraForwardKinematics, DifferentialIK

__all__ = ["ARM_URDF", "AddArm", "ArmConfig", "ArmModel", "CameraForwardKinematics", "DifferentialIK"]
