"""Geometry of the paper's two scenes (section V), shared by plant and controller defaults.

World frame = base frame of arm 1 (the paper's "right PUMA"), no pedestal: z = 0 at the shoulder.

Dual arm (Fig. 6, eqs. 41, 42): a 0.38 m rod, object frame at its centre with x along the rod,
bolted at its two ends to the force sensors: each flange's z axis (the approach axis) lies
along the rod, pointing from the arm into the rod; tool x along the object's -z. GRASP_TOOL
puts the grasp point (the sensor face, the tool point of J and of the wrench) 0.05 m out along
the flange z. Arm 2 faces arm 1 (base turned by pi about z) at BASE2 = (1.28, 0.50, 0). Both
arms are in the "elbow up, forearm forward" branch over the whole straight-line/slerp path
(41) -> (42) (36 samples):

    arm 1: min singular value of J 0.134, max condition number 12.9, >= 26.1 deg from any limit
    arm 2: min singular value of J 0.197, max condition number 9.2,  >= 13.3 deg from any limit

Why this layout (Theorem 2, diagonal M = s diag(m1 I3, m2 I3), both arms alike): the loop gain
I6 - A11 of eq. 37 is the mean of the two arms' gains moved to the object frame,
G = 1/2 sum_i J_oi^T L_i M^-1 J_oi^-T with L_i = J_i^-T D_bar J_i^-1. Its (fz, fz) entry, the
internal shear of the rod (vertical forces of opposite sign at the two ends, with the bending
moments that keep the object-frame moment zero), is exactly

    G_zz = 1/2 sum_i L_i,zz (1/m1 - b l_i / m2),   b = |p_i| = 0.19 m,

l_i = -(u_i x e_z) . L_i[m, fz] / L_i,zz (u_i = p_i / b): the lever, along the rod behind the
tool point, of the coupling between arm i's vertical inertia and its pitch inertia. With the
paper's D_bar the wrist joints are light (0.18-0.2) against the elbow (1.16) and shoulder (6.79),
so the pitch axis of the Cartesian inertia sits well behind the wrist, towards the elbow. When
the mean l exceeds (m2/m1)/b = (0.6/18)/0.19 = 0.175 m, G_zz < 0 and G has a real negative
eigenvalue: no scale s is stable (diagonal_bound = inf). The previous layout (tool 0.10 m,
BASE2 (1.45, 0.30)) had l = 0.221 and 0.285 m (eigenvalue -0.26 along (18, 0.6)). Rolling the
grasp about the rod only moves joint 6 (the tool point lies on its axis): L_i is unchanged.
Arm 1's geometry is fixed by the world frame and eq. 41 (l_1 = 0.199 m at 0.05 m); a short
tool and arm 2 reaching the rod end obliquely (its elbow 0.29 m off the rod axis) bring
l_2 to 0.120 m. Then along (18, 0.6) the dual bound is s = 1.35 at (41), i.e. (24.3, 0.81),
and <= 1.35 along the path; along (36, 1.3) s = 0.67 (24.2, 0.87). The bound is finite for
m2/m1 above 0.0311 along the whole path (ray (18, 0.6): 0.0333; the old layout needed 0.0533).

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
# eq. 42: the printed matrix _R42 (not quite orthonormal) made a rotation: its nearest rotation,
# about y by atan2(0.287, 0.958). The quaternion is written out as scipy's
# Rotation.from_matrix(_R42).as_quat() gives it (to the bit; tests/test_startup.py checks both),
# so that this module does not import scipy.spatial (0.15-0.4 s of every process's start-up).
_R42 = np.array([[0.958, 0.0, 0.287], [0.0, 1.0, 0.0], [-0.287, 0.0, 0.958]])
_QUAT_42 = (0.0, 0.14502361987954066, 0.0, 0.98942819328996)   # [x, y, z, w]
OBJECT_POSE_42 = np.array([0.800, 0.150, 0.250, *_QUAT_42])

BASE1 = pin.SE3.Identity()
BASE2 = pin.SE3(pin.utils.rotate("z", math.pi), np.array([1.28, 0.50, 0.0]))  # facing arm 1

GRASP_TOOL_LENGTH = 0.05  # m, flange -> grasp point (sensor face) along flange z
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
Q1_SEED = np.deg2rad(np.array([40.0, 93.0, -178.0, -84.0, -40.0, 82.0]))
Q2_SEED = np.deg2rad(np.array([58.0, 81.0, -165.0, 94.0, 59.0, -97.0]))
