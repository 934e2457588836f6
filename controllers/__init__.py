"""The paper's control law as plain Python (no FMI): TDE (eq. 8), internal force
(eqs. 14-17), impedance law (eqs. 11, 18, 19, 24), trajectories (section V-C).
The stability theory is in controllers.rigid_theory (Theorems 1 and 2) and controllers.stability
(the compliant contact loop, with the rigid names re-exported).

The names below are imported on first use (PEP 562): ``import controllers.stability`` (the
theory, in every `rifi run`) then does not import the law, pinocchio and the plant with it
(a process's start-up).
"""

import importlib

# name -> submodule that defines it (relative: the FMUs bundle this package under another name)
_EXPORTS = {
    "ControllerError": "errors", "ControllerWarning": "errors",
    "ArmController": "impedance", "ControllerParams": "impedance",
    "ControllerState": "impedance", "PeerData": "impedance", "make_D_bar": "impedance",
    "SECTION_V_D_BAR": "impedance", "TUNABLE": "impedance",
    "object_jacobian_T": "internal_force", "projector": "internal_force",
    "internal_wrenches": "internal_force", "internal_basis": "internal_force",
    "desired_internal_wrenches": "internal_force", "measured_xi": "internal_force",
    "TimeDelayEstimator": "tde",
    "ObjectTrajectory": "trajectory", "ee_from_object": "trajectory", "quintic": "trajectory",
}

__all__ = list(_EXPORTS)


def __getattr__(name):
    if name not in _EXPORTS:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{_EXPORTS[name]}", __name__), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(__all__))
