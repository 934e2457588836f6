"""The paper's control law as plain Python (no FMI): TDE (eq. 8), internal force
(eqs. 14-17), impedance law (eqs. 11, 18, 19, 24), trajectories (section V-C).
The stability theory (Theorems 1 and 2) is in controllers.stability.
"""

from controllers.errors import ControllerError, ControllerWarning
from controllers.impedance import (SECTION_V_D_BAR, TUNABLE, ArmController, ControllerParams,
                                   ControllerState, PeerData, make_D_bar)
from controllers.internal_force import (desired_internal_wrenches, internal_basis,
                                        internal_wrenches, measured_xi, object_jacobian_T,
                                        projector)
from controllers.tde import TimeDelayEstimator
from controllers.trajectory import ObjectTrajectory, ee_from_object, quintic

__all__ = [
    "ControllerError", "ControllerWarning",
    "ArmController", "ControllerParams", "ControllerState", "PeerData", "make_D_bar",
    "SECTION_V_D_BAR", "TUNABLE",
    "object_jacobian_T", "projector", "internal_wrenches", "internal_basis",
    "desired_internal_wrenches", "measured_xi",
    "TimeDelayEstimator",
    "ObjectTrajectory", "ee_from_object", "quintic",
]
