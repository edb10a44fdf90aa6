"""Object Impedance Control (Schneider & Cannon 1992; rebuilt)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import ScenarioError
from ..task import rigid_point_motion
from .base import Controller, ImpedanceGains, grasp_matrix, weighted_pseudoinverse
from .registry import register

__all__ = ["OICGains", "ObjectImpedanceController"]


@dataclass(frozen=True)
class OICGains(ImpedanceGains):
    """OIC options beyond the scenario's target impedance.

    Attributes
    ----------
    M_d, K_d, K_p : tuple of float or None
        This controller's own object impedance (default: the scenario's);
        raising M_d is Meer & Rock's remedy for flexible objects.
    W, F_int : tuple of float or None
        Grasp weighting (Eq. 12, default identity) and internal force
        (Eq. 15, default zero), one entry per end-effector force component.
    """

    W: tuple | None = None
    F_int: tuple | None = None

    def __post_init__(self):
        super().__post_init__()
        if self.W is not None and any(w <= 0 for w in self.W):
            raise ValueError("W must be a positive diagonal (all entries > 0)")


@register("oic")
class ObjectImpedanceController(Controller):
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
    inertial forces back with gain M M_d^-1 (``controllers.md``).
    """

    name = "oic"
    summary = "Object Impedance Control (Schneider & Cannon): impedance at the object only"
    Gains = OICGains

    def __init__(self, scenario, **kwargs):
        super().__init__(scenario, **kwargs)
        k = sum(3 if t == "rigid" else 2 for t in self.grasp_types)
        source = kwargs.get("source") or scenario.name
        for name in ("W", "F_int"):
            value = getattr(self.gains, name)
            if value is not None and len(value) != k:
                raise ScenarioError(f"must have {k} entries (one per end-effector force component), got {len(value)}",
                                    source=source, field=f"controllers.{self.name}.{name}")
        self._W = np.asarray(self.gains.W, float) if self.gains.W is not None else np.ones(k)
        F_int = self.gains.F_int
        self._F_int = np.asarray(F_int, float) if F_int is not None and any(F_int) else None

    def step(self, t, m, state):
        x_des, xd_des, xdd_des, e, ed = self.object_errors(t, m)
        G = grasp_matrix(m.x[2], self.grasp_points, self.grasp_types)
        Fc_hat, state = self.contact_estimate(m, state, G)
        a_cmd = xdd_des + (self.K_d * ed + self.K_p * e + Fc_hat) / self.M_d
        M = self.object.mass_matrix(m.x)
        F_w = self.object.nonlinear_terms(m.x, m.xd)
        G_pinv = weighted_pseudoinverse(G, self._W)
        F_e_req = G_pinv @ (M @ a_cmd + F_w - Fc_hat - self.F_o)
        if self._F_int is not None:  # Eq. 15
            F_e_req = F_e_req + self._F_int - G_pinv @ (G @ self._F_int)

        rob = self.robot
        rob.update(m.q, m.v)
        x_t, J, Jdv = self.task_jacobian(t, m.q)
        # end-effector accelerations implied by the commanded object motion (rigid-grasp kinematics)
        _, _, a_pts = rigid_point_motion(m.x[2], m.xd[2], a_cmd[2], self.grasp_points)
        a_ee = np.empty((len(a_pts), 3))
        a_ee[:, :2] = a_cmd[:2] + a_pts
        a_ee[:, 2] = a_cmd[2]
        a_t = a_ee.ravel()[self._ee_index]
        if self._n_base_rows:  # hold the base with the target impedance
            base_e = self.base_hold - x_t[:3]
            base_ed = -(J[:3] @ m.v)
            a_t = np.concatenate([(self.K_d * base_ed + self.K_p * base_e) / self.M_d, a_t])
        u = self.task_acceleration_to_command(t, J, Jdv, a_t, self.task_wrench([F_e_req]), m)
        return u, state, {"contact_force_estimate": Fc_hat, "F_e_req": F_e_req}
