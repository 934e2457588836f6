"""The dual-arm loop for the exact linearisation of cosim.theory.linearise (its numerical core, one
implementation for both loops: jacobian, operating_point, choose_step, linearise, radius_bound).

The loop is the master's, in-process: plant.dual_arm_object.DualArmObject (its sub-steps, the
compliant or rigid grasp, the free or clamped rod, flexible joints if set) and one
controllers.impedance.ArmController per arm (eq. 19 with the estimator of eq. 8 and the internal
force of eqs. 14-17). At t_k (cosim.schedule's feedthrough order of scenarios/dual_arm_step.toml)
each controller reads its own encoders and wrench sensor, y_i(t_{k - e_s,i}), and the peer's
share_wrench / share_ee_pose, which the peer's FMU computes from ITS OWN inputs (fmus/
arm_controller.py: share_wrench = the wrench input, share_ee_pose = the nominal forward kinematics
of the q input), so arm i's peer data are y_j(t_{k - e_s,j - e_p,i}); tau_i reaches the plant
after e_t,i samples. cosim.rig.loop_delays gives e_s (CommsDelay samples on the sensor path,
plus one with algorithm = "jacobi"), e_t and e_p (CommsDelay samples on the peer path, plus one
with Jacobi: the peer's share output read at t_k is the input it got at t_{k-1}).

State: the plant's (cosim.theory.linearise.PLANT_STATES: q, v, motor theta, w, series-sensor
deflections) and both sensor readings; each controller's estimator history; the delay lines
(one line of plant outputs per arm, as long as the longest delay that reads it, and one torque
line per arm). A free rod's configuration is a pose (position, quaternion): the state holds its
tangent coordinates about a reference configuration q_ref (pin.difference / pin.integrate on the
plant's model), so that no perturbation leaves the unit quaternion sphere and the map has no
spurious eigenvalue of the quaternion's norm.
"""

from __future__ import annotations

import numpy as np

from cosim.theory.linearise import NEWTON, RAD, History, LoopBase, adapter_values, check_encoders

__all__ = ["DualLoop"]

#: slices of DualArmObject.outputs_flat: arm 1's encoders and wrench reading, arm 2's
_Q1, _W1, _Q2, _W2 = slice(0, 6), slice(12, 18), slice(18, 24), slice(30, 36)


class DualLoop(LoopBase):
    """The closed dual-arm loop in-process (see the module docstring)."""

    def __init__(self, sc):
        from fmus.dual_arm_object_plant import VARIABLES, params_from_values
        from plant.dual_arm_object import DualArmObject

        from cosim import rig
        arms, plant = rig.arms(sc), rig.plant(sc)
        if len(arms) != 2 or sc.instances[plant].model.model_name != "DualArmObjectPlant":
            raise ValueError("cosim.theory.linearise_dual: dual-arm scenarios (two ArmControllers, a "
                             "DualArmObjectPlant) only")
        super().__init__(sc, arms)
        self.plant = DualArmObject(params_from_values(adapter_values(sc, plant, VARIABLES)))
        check_encoders([self.plant.params.sensors1, self.plant.params.sensors2])
        import pinocchio as pin
        self._pin, self._model = pin, self.plant.model
        self.q_ref = self.plant.q
        d = rig.loop_delays(sc)
        jac = 1 if sc.algorithm == "jacobi" else 0
        self.e_sensor = [d[a]["sensor"] + jac for a in self.arms]
        self.e_torque = [d[a]["torque"] for a in self.arms]
        self.e_peer = [d[a]["peer"] for a in self.arms]
        # line i holds y_i back to the longest delay that reads it: own sensor path, or the
        # peer's (arm j = 1 - i reads y_i at e_s,i + e_p,j)
        depth = [self.e_sensor[i] + self.e_peer[1 - i] for i in range(2)]     # e_p >= 0
        self.delayed = any(depth)
        y, tau0 = self._outputs(), self.plant.tau_held
        sens = np.r_[np.full(6, RAD), np.full(6, NEWTON)]
        for i, a in enumerate(self.arms):
            self.lines[f"{a}.sensor"] = (History(depth[i], y[i]), sens)
            self.lines[f"{a}.torque"] = (History(self.e_torque[i], tau0[6 * i:6 * i + 6]), np.full(6, NEWTON))

    def _outputs(self):
        """(q_i, wrench_i) of both arms as 12-vectors, from the plant's flat outputs (``self.y``)."""
        y = self.y = self.plant.outputs_flat() if self.y is None else self.y
        return np.array(y[_Q1] + y[_W1]), np.array(y[_Q2] + y[_W2])

    # --- the configuration chart ------------------------------------------------------------
    def q_to_x(self, q):
        return self._pin.difference(self._model, self.q_ref, np.asarray(q, dtype=float))

    def x_to_q(self, x):
        return self._pin.integrate(self._model, self.q_ref, np.asarray(x, dtype=float))

    # --- one macro step, as the master does it ------------------------------------------------
    def sample(self):
        if self.delayed:
            y = self._outputs()
            seq = [self.lines[f"{a}.sensor"][0].advance(y[i]) for i, a in enumerate(self.arms)]
            own = [seq[i][self.e_sensor[i]].tolist() for i in range(2)]          # y_i(t_{k - e_s,i})
            # the peer's share outputs, y_j(t_{k - e_s,j - e_p,i})
            peer = [seq[1 - i][self.e_sensor[1 - i] + self.e_peer[i]].tolist() for i in range(2)]
        else:        # no line: the FMUs' own lists (the benchmark times this path as the models)
            y = self.y = self.plant.outputs_flat() if self.y is None else self.y
            own = [y[_Q1] + y[_W1], y[_Q2] + y[_W2]]
            peer = own[::-1]
        # share_ee_pose of the peer's FMU: the nominal kinematics of its q input, computed (as
        # the master reads it) before the law of the arm that receives it
        self.out = []
        for i in range(2):
            pose = self.ctrls[1 - i].ee_pose_list(peer[i][:6])
            self.out.append(self.ctrls[i].evaluate_flat(
                own[i][:6], own[i][6:], peer[i][6:], pose,
                self.setpoint[i].tolist(), self.xi[i].tolist()))                # eq. 19
        return self.out

    def advance(self):
        taus = []
        for i, a in enumerate(self.arms):
            self.ctrls[i].commit()
            tau = self.out[i][0]
            taus.append(self.lines[f"{a}.torque"][0].advance(tau)[self.e_torque[i]]
                        if self.e_torque[i] else tau)
        self.plant.advance(taus[0], taus[1], self.h)
        self.y = None
        self.k += 1
