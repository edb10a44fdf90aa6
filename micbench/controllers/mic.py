"""Multiple Impedance Control (Moosavian & Papadopoulos, Eqs. 8-19)."""

from __future__ import annotations

from dataclasses import dataclass

from micbench.controllers.base import ObjectLevelController, ObjectLevelGains
from micbench.controllers.registry import register

__all__ = ["MICGains", "MultipleImpedanceController"]


@dataclass(frozen=True)
class MICGains(ObjectLevelGains):
    """MIC options beyond the scenario's target impedance: M_d, K_d, K_p (own impedance), W (Eq. 12), F_int (Eq. 15)."""


@register("mic")
class MultipleImpedanceController(ObjectLevelController):
    r"""Multiple Impedance Control: the same impedance at the object, every end-effector and the base.

    Object level (Eq. 11-15)::

        F_e,req = G# { M M_d^-1 (M_d xdd_des + K_d ed + K_p e + Fc_hat)
                       + F_omega - (Fc_hat + F_o) } + (1 - G# G) F_int

    System level (Eq. 18-19), controlled coordinates x~ = (base pose if the
    base is actuated, each end-effector's controlled coordinates),
    block-diagonal copies of M_d, K_d, K_p and U_fc stacking Fc_hat into
    every block (full wrench for the base and rigid grasps, its force part
    for pivot and RCC grasps)::

        Qt_m = Ht M~_d^-1 [M~_d xdd~_des + K~_d ed~ + K~_p e~ + U_fc Fc_hat] + Ct
        Qt   = Qt_m + (0 for base rows; F_e,req for end-effector rows)   (Eq. 16)
        Q    = J_C^T Qt

    With Ht = J_C^-T H J_C^-1 and Ct = J_C^-T C - Ht Jdot_C qdot (Eq. 5b),
    J_C^T Qt_m = H J_C^-1 (a~ - Jdot_C qdot) + C, where a~ is the bracket
    divided by M~_d: the same law, computed with one linear solve instead of
    explicit inverses. Eq. 17's reaction -F_e is physics (the plant), not a
    command. Actuator limits are applied by the plant.

    The contact estimate Fc_hat comes from the scenario's estimator
    (Eq. 13-14 by default). Eq. 19 uses the rate of e~ (the paper prints
    e-dot; it means the system-level error rate).

    In 3-D the same law runs in the representation's coordinates
    (:mod:`micbench.controllers.orientation`): with Euler angles the
    impedance acts on each body's angles and their rates and U_fc stacks
    the generalised contact force (f, S^T n); a pivoted end-effector's
    orientation rows hold its orientation relative to the object with no
    contact term.
    """

    name = "mic"
    engine_kind = "mic"  # the compiled engine runs this class (not its subclasses) itself
    summary = "Multiple Impedance Control: one impedance at object, end-effectors and base (Eqs. 8-19)"
    Gains = MICGains

    def step(self, t, m, state):
        # Object level, Eq. 9-15
        ol = self.object_level(t, m, state)

        # System level, Eq. 18-19: every controlled body gets the target impedance with U_fc Fc_hat
        self.robot.update(m.q, m.v)
        x_t, J, Jdv = self.task_jacobian(t, m.q)
        xt_des, vt_des, at_des = self.task_desired(*ol.desired)
        a_t = self.task_impedance(t, xt_des, vt_des, at_des, x_t, J @ m.v, self.task_contact(ol.contact_term))
        # Eq. 16: F_e,req in the end-effector rows, nothing in the base rows
        u = self.task_acceleration_to_command(t, J, Jdv, a_t, self.task_wrench([ol.F_e_req]), m)
        return u, ol.state, {"contact_force_estimate": ol.contact_force_estimate, "F_e_req": ol.F_e_req}
