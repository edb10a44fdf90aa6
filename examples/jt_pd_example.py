"""A third-party controller for micbench: a Jacobian-transpose spring-damper at each end-effector.

Use it without installing anything, from the folder that holds this file's
package (here the repository root):

    micbench check-controller examples.jt_pd_example:JacobianTransposePD
    micbench run scenarios/impact.yaml --controller examples.jt_pd_example:JacobianTransposePD
"""

from dataclasses import dataclass

import numpy as np

from micbench.controllers import register
from micbench.controllers.base import Controller


@dataclass(frozen=True)
class JacobianTransposeGains:
    """Gains of :class:`JacobianTransposePD`: one stiffness and damping for every controlled coordinate."""

    K_p: float = 400.0  # N/m (N m/rad for angle rows)
    K_d: float = 60.0  # N s/m

    def __post_init__(self):
        if self.K_p < 0 or self.K_d < 0:
            raise ValueError("K_p and K_d must be >= 0")


@register("jt_pd")
class JacobianTransposePD(Controller):
    """tau = J_C^T (K_p e~ + K_d ed~): a spring-damper at each end-effector, no model, no estimate.

    Uses the shared helpers: the desired end-effector motion from the object's
    desired motion and the grasps (``task_desired``), the controlled
    coordinates and J_C (``task_jacobian``), wrapped errors (``task_error``).
    """

    name = "jt_pd"
    summary = "Jacobian-transpose PD at each end-effector (example plug-in)"
    Gains = JacobianTransposeGains
    uses_estimator = False  # the state is empty: this law has no memory

    def step(self, t, m, state):
        x_des, xd_des, xdd_des = self.trajectory(t)
        self.robot.update(m.q, m.v)
        x, J, _ = self.task_jacobian(t, m.q)
        p_des, v_des, _ = self.task_desired(x_des, xd_des, xdd_des)
        wrench = self.gains.K_p * self.task_error(p_des, x) + self.gains.K_d * (v_des - J @ m.v)
        return self.actuated(J.T @ wrench), state, {"contact_force_estimate": np.full(3, np.nan)}
