"""ArmController FMU: the robust internal-force impedance law of one arm (controllers/).

Adapter only: the variables below, ControllerParams from their values, and calls of
controllers.impedance.ArmController.

A sampled controller that holds its output, for any calling order of a host:

* after ``doStep(t_k, h)`` the outputs (tau and the diagnostics) hold sample k until an
  input or a tunable parameter is set: a get with the inputs unchanged returns tau_k;
* setting an input makes the next get evaluate sample k+1 from the inputs as they are
  (lazily, once per change);
* ``doStep(t_k+1, h)`` commits sample k+1: evaluated from the inputs it holds if nobody read
  it since the last input change.

So rifi's master (set inputs at t_k, read tau, doStep) gives the paper's one-sample delay of
eqs. 27 and 31, and a Jacobi engine (doStep, get, set; OSP libcosim) one sample more, the
same run as rifi's ``algorithm = "jacobi"``.  ``h`` must equal ``sample_period``.

share_wrench (= the own sensor wrench) and share_ee_pose (nominal forward kinematics) are
a separate lazy group that depends on q and wrench only, so the master can pass them to
the peer before the peer data of this arm are known.
"""

from __future__ import annotations

import numpy as np

from controllers.impedance import ArmController as _Law
from controllers.impedance import ControllerParams
from controllers.impedance_params import IMPEDANCE_FORMS, MODES, TDE_STARTS
from fmus._table import (JOINT_LABELS, M6_LABELS, M6_UNITS, POSE_LABELS, POSE_UNITS,
                         WRENCH_LABELS, WRENCH_UNITS, TableSlave, Var)
from fmus.errors import FmuError
from plant.layout import SURFACE_Q0
from plant.poses import se3_to_pose
from plant.robot import bundled_robots

__all__ = ["ArmController", "params_from_values"]

_D = ControllerParams()                      # the library's defaults are the FMU's start values
_POSE = lambda M: se3_to_pose(M).tolist()     # noqa: E731
_M_DIAG = np.diag([_D.m_trans] * 3 + [_D.m_rot] * 3).ravel().tolist()
_INPUTS = ("q", "wrench", "peer_wrench", "peer_ee_pose", "xi", "setpoint")
_ROBOT_DOC = ("a robot's URDF + TOML bundled in this FMU's resources (plant/robots/; "
              "rifi build --robot NAME=PATH.urdf adds one)")
_R = "Real"

VARIABLES = (
    # fixed parameters: they fix the structure (kinematics, sampling, TDE)
    Var("mode", "String", "parameter", "fixed", "", "'single' (eq. 24, one arm on a surface) or "
        "'dual' (eq. 19, two arms holding an object)", _D.mode, choices=MODES),
    Var("arm_index", "Integer", "parameter", "fixed", "", "this arm's place 1 or 2 in eqs. 15-17",
        _D.arm_index, min=1, max=2),
    Var("sample_period", _R, "parameter", "fixed", "s", "controller sample period h = lambda, the "
        "one-sample delay of eqs. 27, 31; must equal the communication step size",
        _D.sample_period, min=0.0, min_exclusive=True),
    Var("base", _R, "parameter", "fixed", POSE_UNITS, "arm base pose in world", _POSE(_D.base), 7,
        labels=POSE_LABELS),
    Var("tool", _R, "parameter", "fixed", POSE_UNITS, "tool point pose in the flange frame",
        _POSE(_D.tool), 7, labels=POSE_LABELS),
    Var("pedestal", "Boolean", "parameter", "fixed", "", "the arm on its pedestal (its robot "
        "TOML's [pedestal]: the PUMA 560's 0.67183 m)",
        _D.pedestal),
    Var("grasp", _R, "parameter", "fixed", POSE_UNITS, "object frame in the tool frame (dual mode)",
        _POSE(_D.grasp), 7, labels=POSE_LABELS),
    Var("D_bar", _R, "parameter", "fixed", "kg.m2", "diagonal of the constant inertia D-bar (eq. 2) "
        "of the time-delay estimate (eq. 8)", _D.D_bar.tolist(), 6, min=0.0, min_exclusive=True,
        labels=JOINT_LABELS),
    Var("tau_max", _R, "parameter", "fixed", "N.m", "joint torque saturation |tau| <= tau_max",
        _D.tau_max.tolist(), 6, min=0.0, min_exclusive=True,
        labels=JOINT_LABELS),
    Var("tde_start", "String", "parameter", "fixed", "", "first time-delay estimate H_hat_0: "
        "'static' = g(q0) + J^T f0 from the nominal gravity model and the measured wrench, "
        "'tau_initial' = zero (the bare start of eq. 8)", _D.tde_start, choices=TDE_STARTS),
    Var("motion_duration", _R, "parameter", "fixed", "s", "duration of the quintic/slerp motion "
        "after a set-point change", _D.motion_duration, min=0.0),
    # tunable parameters: the impedance (eqs. 13, 18) may change during a run
    Var("impedance_form", "String", "parameter", "tunable", "", "target inertia M of eq. 13: "
        "'kappa' (M = kappa J^-T D_bar J^-1), 'diagonal' (m_trans, m_rot) or 'full' (M_full)",
        _D.impedance_form, choices=IMPEDANCE_FORMS),
    Var("kappa", _R, "parameter", "tunable", "1", "kappa of M = kappa J^-T D_bar J^-1 (eq. 13)",
        _D.kappa, min=0.0, min_exclusive=True),
    Var("m_trans", _R, "parameter", "tunable", "kg", "translational target inertia (eq. 13, "
        "diagonal form)", _D.m_trans, min=0.0, min_exclusive=True),
    Var("m_rot", _R, "parameter", "tunable", "kg.m2", "rotational target inertia (eq. 13, "
        "diagonal form)", _D.m_rot, min=0.0, min_exclusive=True),
    Var("M_full", _R, "parameter", "tunable", M6_UNITS, "full 6x6 SPD target inertia M of eq. 13, "
        "row-major (used when impedance_form = 'full')", _M_DIAG, 36, labels=M6_LABELS),
    Var("b_ratio", _R, "parameter", "tunable", "1/s", "damping ratio: B = b_ratio M in eq. 18 "
        "(paper 62.9)", _D.b_ratio, min=0.0),
    Var("k_ratio", _R, "parameter", "tunable", "1/s2", "stiffness ratio: K = k_ratio M in eq. 18 "
        "(paper 631)", _D.k_ratio, min=0.0),
    # inputs
    # start: the paper's single-arm configuration (rod down on the surface), so that a lone
    # FMU runs with its defaults (q = 0 is the PUMA's wrist singularity: J is singular)
    Var("q", _R, "input", "continuous", "rad", "joint positions q_k (encoders; eqs. 8, 11)",
        SURFACE_Q0.tolist(), 6, labels=JOINT_LABELS),
    Var("wrench", _R, "input", "continuous", WRENCH_UNITS, "own force/torque sensor: wrench f the "
        "end effector exerts, world axes, about the tool point (f of eq. 24; f_i of eq. 14 in dual "
        "mode)", [0.0] * 6, 6, labels=WRENCH_LABELS),
    Var("peer_wrench", _R, "input", "continuous", WRENCH_UNITS, "the peer arm's sensor wrench, "
        "world axes (dual mode, eqs. 14, 33)", [0.0] * 6, 6, labels=WRENCH_LABELS),
    Var("peer_ee_pose", _R, "input", "continuous", POSE_UNITS, "the peer arm's end-effector pose, "
        "world (dual mode; p_peer of eq. 16)", [0.0] * 6 + [1.0], 7, labels=POSE_LABELS),
    Var("xi", _R, "input", "continuous", WRENCH_UNITS, "dual: desired internal wrench, object "
        "axes (eq. 17); single: desired end-point wrench f_d, world axes (eq. 24)", [0.0] * 6, 6,
        labels=WRENCH_LABELS),
    Var("setpoint", _R, "input", "continuous", POSE_UNITS, "pose goal (object in dual mode, tool "
        "in single mode); all zeros = hold the pose of the first sample", [0.0] * 7, 7,
        labels=POSE_LABELS),
    # outputs
    Var("tau", _R, "output", "discrete", "N.m", "joint torque command tau_k (eq. 19 / 24), "
        "saturated", size=6, labels=JOINT_LABELS, depends=_INPUTS, group="law"),
    Var("share_wrench", _R, "output", "discrete", WRENCH_UNITS, "own sensor wrench forwarded to "
        "the peer", size=6, labels=WRENCH_LABELS, depends=("wrench",), elementwise=True,
        group="share"),
    Var("share_ee_pose", _R, "output", "discrete", POSE_UNITS, "own end-effector pose (nominal "
        "kinematics) forwarded to the peer", size=7, labels=POSE_LABELS, depends=("q",),
        group="share"),
    Var("internal_wrench", _R, "output", "discrete", WRENCH_UNITS, "measured internal wrench "
        "f_I of this arm, world axes (eq. 14)", size=6, labels=WRENCH_LABELS, depends=_INPUTS,
        group="law"),
    Var("internal_wrench_desired", _R, "output", "discrete", WRENCH_UNITS, "desired internal "
        "wrench f_Id, world axes (eq. 17)", size=6, labels=WRENCH_LABELS, depends=_INPUTS,
        group="law"),
    Var("xi_measured", _R, "output", "discrete", WRENCH_UNITS, "measured internal wrench xi, "
        "object axes (eq. 17 inverted)", size=6, labels=WRENCH_LABELS, depends=_INPUTS,
        group="law"),
    Var("desired_pose", _R, "output", "discrete", POSE_UNITS, "desired pose x_d of eq. 18 "
        "(object in dual mode, tool in single mode)", size=7, labels=POSE_LABELS,
        depends=_INPUTS, group="law"),
    Var("position_error", _R, "output", "discrete", "m", "desired minus measured position "
        "(dx of eq. 18)", size=3, labels=("x", "y", "z"), depends=_INPUTS, group="law"),
    Var("orientation_error", _R, "output", "discrete", "rad", "angle of R_d R^T (the orientation "
        "part of dx, eq. 18)", depends=_INPUTS, group="law"),
    Var("H_hat", _R, "output", "discrete", "N.m", "time-delay estimate H-hat of the unknown "
        "dynamics (eq. 8)", size=6, labels=JOINT_LABELS, depends=_INPUTS, group="law"),
    Var("force_error", _R, "output", "discrete", WRENCH_UNITS, "wrench error df of eq. 18 "
        "(internal in dual mode, total in single mode)", size=6, labels=WRENCH_LABELS,
        depends=_INPUTS, group="law"),
    # appended after the outputs, so that the value references of the rows above are unchanged
    Var("robot", "String", "parameter", "fixed", "", "the arm whose nominal kinematics the law "
        "uses (J, the end-point pose, g of the static start): " + _ROBOT_DOC, _D.robot,
        choices=tuple(bundled_robots())),
)

_TUNABLE = ("impedance_form", "kappa", "m_trans", "m_rot", "b_ratio", "k_ratio")
# the law's outputs after tau, in table order = the order of ArmController.evaluate_flat()
_DIAGNOSTICS = ("internal_wrench", "internal_wrench_desired", "xi_measured", "desired_pose",
                "position_error", "orientation_error", "H_hat", "force_error")
_N_DIAGNOSTICS = 6 + 6 + 6 + 7 + 3 + 1 + 6 + 6


def _tunables(value) -> dict:
    """The tunable fields of ControllerParams from the variables' values."""
    kw = {k: value(k) for k in _TUNABLE}
    kw["M_full"] = np.reshape(value("M_full"), (6, 6)) if kw["impedance_form"] == "full" else None
    return kw


def params_from_values(value) -> ControllerParams:
    """ControllerParams from ``value(name)`` (the FMU's variables); validated by the library."""
    return ControllerParams(
        mode=value("mode"), arm_index=value("arm_index"), sample_period=value("sample_period"),
        base=np.array(value("base")), tool=np.array(value("tool")), pedestal=value("pedestal"),
        grasp=np.array(value("grasp")), D_bar=np.array(value("D_bar")),
        tau_max=np.array(value("tau_max")), motion_duration=value("motion_duration"),
        tde_start=value("tde_start"), robot=value("robot"),
        **_tunables(value))


class ArmController(TableSlave):
    """Robust internal-force-based impedance controller of one arm (eqs. 8, 11, 18, 19, 24)."""

    VARIABLES = VARIABLES
    MODEL_OPTIONS = dict(TableSlave.MODEL_OPTIONS, canHandleVariableCommunicationStepSize=False)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        w = self._lay.where
        self._in = tuple(w[n] for n in _INPUTS)
        self._tau = w["tau"]
        # the diagnostics are contiguous in the table, in the order evaluate_flat returns
        # them: one slice assignment writes all 41 values
        self._diag = slice(w[_DIAGNOSTICS[0]].start, w[_DIAGNOSTICS[-1]].stop)
        if self._diag.stop - self._diag.start != _N_DIAGNOSTICS:
            raise FmuError(f"ArmController table: the diagnostics {_DIAGNOSTICS} are not "
                           f"contiguous ({self._diag})")
        self._share_w, self._share_p = w["share_wrench"], w["share_ee_pose"]

    def _make_core(self):
        return _Law(params_from_values(self.value))

    def _retune(self):
        law = self._core
        law.set_params(law.params.replace(**_tunables(self.value)))

    def _refresh(self, group):
        law = self._ensure_core()
        rv = self._rv
        if group == "share":
            rv[self._share_w] = rv[self._in[1]]
            rv[self._share_p] = law.ee_pose_list(rv[self._in[0]])
            return
        i_q, i_w, i_pw, i_pp, i_xi, i_sp = self._in
        # the lists as they are: evaluate_flat() converts and checks every input once and
        # returns the outputs as lists (the peer data are ignored in single mode)
        tau, diag = law.evaluate_flat(rv[i_q], rv[i_w], rv[i_pw], rv[i_pp], rv[i_sp], rv[i_xi])
        rv[self._tau] = tau
        rv[self._diag] = diag

    def _step(self, current_time, step_size):
        period = self._core.params.sample_period
        if abs(step_size - period) > 1e-9 * period:
            raise FmuError(f"sample_period = {period!r} s differs from the communication step "
                           f"size {step_size!r} s")
        law = self._core
        if "law" in self._stale or not law.evaluated:
            self._refresh("law")          # sample k from the inputs held at t_k, if nobody read it
            self._stale.discard("law")
        law.commit()                      # q_k, tau_k become history (eq. 8); the outputs hold
        return True                       # tau_k until an input is set (module docstring)
