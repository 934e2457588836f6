"""Geometry of the paper's two scenes (section V), shared by plant and controller defaults.

World frame = base frame of arm 1 (the paper's "right PUMA"), no pedestal: z = 0 at the shoulder.

Dual arm (Fig. 6, eqs. 41, 42): a 0.38 m rod, object frame at its centre with x along the rod,
bolted at its two ends to the force sensors: each flange's z axis (the approach axis) lies
along the rod, pointing from the arm into the rod. GRASP_TOOL puts the grasp point 0.10 m
out along the flange z (sensor plus adapter). Arm 2 faces arm 1: its base is turned by pi about
z and placed at BASE2 = (1.45, 0.30, 0). This was chosen by a scan over base positions
(x 1.3..1.7, y 0..0.3) and grasp tilts, checking ikine over the straight-line/slerp path from
(41) to (42): both arms stay in the "elbow up, forearm forward" branch (upper arm near
vertical, forearm near horizontal) with

    arm 1: min singular value of J 0.144, max condition number 12.1, >= 25.8 deg from any limit
    arm 2: min singular value of J 0.139, max condition number 12.7, >= 14.0 deg from any limit

(the other elbow branch runs joint 5 to within 2 deg of its 100 deg limit).

Single arm (Fig. 5): a ball-tipped rod 0.20 m long along the flange z. SURFACE_Q0 =
(0, 40, -190, 0, -30, 0) deg points the rod straight down (tip at (0.529, -0.150, -0.307) m);
the plane z = tip height is the surface. There J has smallest singular value 0.238 and
condition number 8.0, and with D-bar = diag(2.57*0.5, 6.79, 1.16, 0.2, 0.19, 0.18) the
largest eigenvalue of J^-T D-bar J^-1 diag(I3/36, I3/1.3) is 1.99: the diagonal-M bound of
Theorem 1 along the ray (36, 1.3) falls at (35.8, 1.29), the paper's (36, 1.3).
"""

import math

import numpy as np
import pinocchio as pin
from scipy.spatial.transform import Rotation

__all__ = [
    "BALL_TIP_LENGTH", "BALL_TIP_TOOL", "SURFACE_Q0", "OBJECT_POSE_41", "OBJECT_POSE_42",
    "OBJECT_LENGTH", "BASE1", "BASE2", "GRASP_TOOL_LENGTH", "GRASP_TOOL", "GRASP1", "GRASP2",
    "Q1_SEED", "Q2_SEED", "grasp_frames",
]

BALL_TIP_LENGTH = 0.20  # m, flange -> ball centre along flange z
BALL_TIP_TOOL = pin.SE3(np.eye(3), np.array([0.0, 0.0, BALL_TIP_LENGTH]))
SURFACE_Q0 = np.deg2rad(np.array([0.0, 40.0, -190.0, 0.0, -30.0, 0.0]))

OBJECT_LENGTH = 0.38  # m
# eq. 41: object frame in world, identity rotation
OBJECT_POSE_41 = np.array([0.650, 0.150, 0.450, 0.0, 0.0, 0.0, 1.0])
# eq. 42: rotation about y by asin(0.287) (the printed matrix, re-orthonormalised)
_R42 = np.array([[0.958, 0.0, 0.287], [0.0, 1.0, 0.0], [-0.287, 0.0, 0.958]])
OBJECT_POSE_42 = np.concatenate([[0.800, 0.150, 0.250], Rotation.from_matrix(_R42).as_quat()])

BASE1 = pin.SE3.Identity()
BASE2 = pin.SE3(pin.utils.rotate("z", math.pi), np.array([1.45, 0.30, 0.0]))

GRASP_TOOL_LENGTH = 0.10  # m, flange -> grasp point (sensor face) along flange z
GRASP_TOOL = pin.SE3(np.eye(3), np.array([0.0, 0.0, GRASP_TOOL_LENGTH]))


def grasp_frames(length=OBJECT_LENGTH):
    """(GRASP1, GRASP2): tool frame of arm i -> object frame, for a rod of `length`.

    Tool z of arm 1 is the object's +x (at the -x end); tool x of arm 1 points along the object's
    -z. Arm 2 is arm 1's grasp turned by pi about the object's z, at the +x end.
    """
    oMt1 = pin.SE3(pin.utils.rotate("y", math.pi / 2), np.array([-length / 2, 0.0, 0.0]))
    oMt2 = pin.SE3(pin.utils.rotate("z", math.pi) @ pin.utils.rotate("y", math.pi / 2),
                   np.array([length / 2, 0.0, 0.0]))
    return oMt1.inverse(), oMt2.inverse()


GRASP1, GRASP2 = grasp_frames(OBJECT_LENGTH)

# Seeds that pick the "elbow up, forearm forward" branch at pose (41) (rad).
Q1_SEED = np.deg2rad(np.array([45.0, 100.0, -184.0, -84.0, -46.0, 82.0]))
Q2_SEED = np.deg2rad(np.array([33.0, 80.0, -164.0, 99.0, 33.0, -101.0]))
