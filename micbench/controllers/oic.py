"""Object Impedance Control (Schneider & Cannon 1992; rebuilt)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from micbench.controllers.base import ObjectLevelController, ObjectLevelGains
from micbench.controllers.registry import register

__all__ = ["OICGains", "ObjectImpedanceController"]


@dataclass(frozen=True)
class OICGains(ObjectLevelGains):
    """OIC options beyond the scenario's target impedance: M_d, K_d, K_p (own object impedance;
    raising M_d is Meer & Rock's remedy for flexible objects), W (Eq. 12), F_int (Eq. 15)."""


@register("oic")
class ObjectImpedanceController(ObjectLevelController):
    r"""Object Impedance Control: the impedance is enforced at the object only.

    Object level (as MIC)::

        a_cmd   = xdd_des + M_d^-1 (K_d ed + K_p e + Fc_hat)
        F_e,req = G# [M a_cmd + F_omega - Fc_hat - F_o] + (1 - G# G) F_int

    Arm level: each end-effector is driven with the acceleration the
    object's commanded motion implies through rigid-grasp kinematics, from
    the measured object angle and rate (a_Ei = a_cmd + alpha_cmd x r_i +
    omega x (omega x r_i); phi_Ei'' = alpha_cmd for rigid grasps), with
    dynamics compensation and no end-effector error feedback::

        Qt = Ht a~_cmd + Ct + F_e,req,     tau = J_C^T Qt

    Base rows, when the base is actuated: the target impedance about the
    initial base pose (a PD hold with dynamics compensation). The object
    error is the only feedback: end-effector errors from an RCC or a
    flexible object go uncorrected, and Fc_hat carries the flexible modes'
    inertial forces back with gain M M_d^-1 (docs/control-laws.md, "The two-mass flexible object").
    """

    name = "oic"
    engine_kind = "oic"  # the compiled engine runs this class (not its subclasses) itself
    summary = "Object Impedance Control (Schneider & Cannon): impedance at the object only"
    Gains = OICGains

    def step(self, t, m, state):
        ol = self.object_level(t, m, state)

        self.robot.update(m.q, m.v)
        x_t, J, Jdv = self.task_jacobian(t, m.q)
        # end-effector accelerations implied by the commanded object motion (rigid-grasp kinematics)
        a_t = self.grasp_point_accelerations(m, ol.acceleration).ravel().take(self._ee_index)
        nb = self._n_base_rows
        if nb:  # hold the base with the target impedance, no force term
            x_des = x_t.copy()
            x_des[:nb] = self.base_hold
            zero = np.zeros(len(x_t))
            a_base = self.task_impedance(t, x_des, zero, zero, x_t, J @ m.v, zero, bodies=self.bodies[:1])
            a_t = np.concatenate([a_base[:nb], a_t])
        u = self.task_acceleration_to_command(t, J, Jdv, a_t, self.task_wrench([ol.F_e_req]), m)
        return u, ol.state, {"contact_force_estimate": ol.contact_force_estimate, "F_e_req": ol.F_e_req}
