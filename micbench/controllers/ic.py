"""Standard impedance control at each end-effector (Hogan 1985; rebuilt)."""

from __future__ import annotations

import numpy as np

from micbench.controllers.base import Controller, ImpedanceGains
from micbench.controllers.registry import register

__all__ = ["ImpedanceController"]


@register("ic")
class ImpedanceController(Controller):
    r"""Standard impedance control: each end-effector follows its own desired motion with its own impedance.

    For end-effector i, with its measured interaction wrench F_ext,i = -F_e,i
    (the wrist sensor reads the force the end-effector applies to the
    object; the object pushes back with its negative)::

        a_Ei,cmd = xdd_Ei,des + M_d^-1 (K_d ed_i + K_p e_i + F_ext,i)
        Qt_i     = Ht_i a_Ei,cmd + Ct_i - F_ext,i,      tau = J_C^T Qt

    so that each end-effector obeys M_d edd_i + K_d ed_i + K_p e_i + F_ext,i = 0
    (docs/control-laws.md, "IC"). Base rows, when the base is actuated: the same
    impedance about the initial base pose with no force term (a PD hold with
    dynamics compensation). The desired end-effector motion comes from the
    object's desired motion and the grasp (shared helper). No object model
    and no contact estimate: the object's inertia acts as a disturbance, so
    ``contact_force_estimate`` is reported as NaN.

    In 3-D the same law runs in the representation's coordinates (with
    Euler angles the moment enters as S^T n of the end-effector's angles).

    For a rigid grasp, translation only and n equal arms, summing the
    end-effector laws gives (n M_d + m) edd + n K_d ed + n K_p e = m xdd_des - F_c:
    under a constant desired acceleration a the steady error is m a / (n K_p),
    and in steady contact the wall sees the sum of the end-effectors' -K_p e_i.
    """

    name = "ic"
    engine_kind = "ic"  # the compiled engine runs this class (not its subclasses) itself
    summary = "Standard impedance control at each end-effector (Hogan), no object model"
    Gains = ImpedanceGains
    uses_estimator = False

    def step(self, t, m, state):
        x_des, xd_des, xdd_des = self._desired_object(t)  # self.trajectory(t), tabulated at the sample times
        self.robot.update(m.q, m.v)
        x_t, J, Jdv = self.task_jacobian(t, m.q)
        xt_des, vt_des, at_des = self.task_desired(x_des, xd_des, xdd_des)
        F_ext = self.task_wrench([-np.asarray(f, float) for f in m.grasp_forces])
        a_t = self.task_impedance(t, xt_des, vt_des, at_des, x_t, J @ m.v, self.task_generalised(F_ext, x_t))
        u = self.task_acceleration_to_command(t, J, Jdv, a_t, -F_ext, m)
        return u, state, {"contact_force_estimate": np.full(self.space.pose_size, np.nan)}
