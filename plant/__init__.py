"""PUMA 560 plant: arm model, the paper's two scenes (surface contact, dual arm + rod), sensors.

Plain classes with a step-style API; no FMI code here (fmus/ adapts them).
"""

from .dual_arm_object import DualArmObject, DualArmObjectParams, DualOutputs
from .errors import PlantError
from .puma560 import PAPER_D_BAR, QN, QR, QS, QZ, TORQUE_LIMITS, Puma560, pose_to_se3, se3_to_pose
from .sensors import Encoder, ForceTorqueSensor, SensorParams
from .surface_contact import SurfaceContact, SurfaceContactParams, SurfaceOutputs

__all__ = [
    "PlantError", "Puma560", "QZ", "QR", "QS", "QN", "TORQUE_LIMITS", "PAPER_D_BAR", "pose_to_se3",
    "se3_to_pose", "SensorParams", "ForceTorqueSensor", "Encoder", "SurfaceContactParams",
    "SurfaceContact", "SurfaceOutputs", "DualArmObjectParams", "DualArmObject", "DualOutputs",
]
