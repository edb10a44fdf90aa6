"""Multiple Impedance Control (Moosavian & Papadopoulos, Eqs. 8-19)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import ScenarioError
from .base import Controller, ImpedanceGains, grasp_matrix, weighted_pseudoinverse
from .registry import register

__all__ = ["MICGains", "MultipleImpedanceController"]


@dataclass(frozen=True)
class MICGains(ImpedanceGains):
    """MIC options beyond the scenario's target impedance.

    Attributes
    ----------
    M_d, K_d, K_p : tuple of float or None
        This controller's own target impedance (default: the scenario's).
    W : tuple of float or None
        Diagonal of the grasp-matrix weighting W of Eq. 12, one entry per
        end-effector force component (default: identity).
    F_int : tuple of float or None
        Internal force F_int of Eq. 15, same size (default: zero).
    """

    W: tuple | None = None
    F_int: tuple | None = None

    def __post_init__(self):
        super().__post_init__()
        if self.W is not None and any(w <= 0 for w in self.W):
            raise ValueError("W must be a positive diagonal (all entries > 0)")


@register("mic")
class MultipleImpedanceController(Controller):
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
    """

    name = "mic"
    summary = "Multiple Impedance Control: one impedance at object, end-effectors and base (Eqs. 8-19)"
    Gains = MICGains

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
        # a zero internal force adds nothing (Eq. 15): skip its projection
        self._F_int = np.asarray(F_int, float) if F_int is not None and any(F_int) else None

    def step(self, t, m, state):
        x_des, xd_des, xdd_des, e, ed = self.object_errors(t, m)
        G = grasp_matrix(m.x[2], self.grasp_points, self.grasp_types)
        Fc_hat, state = self.contact_estimate(m, state, G)
        M_d, K_d, K_p = self.M_d, self.K_d, self.K_p
        M = self.object.mass_matrix(m.x)
        F_w = self.object.nonlinear_terms(m.x, m.xd)
        G_pinv = weighted_pseudoinverse(G, self._W)
        # Eq. 11: the object's target impedance, inverted through its own dynamics
        F_e_req = G_pinv @ (M @ ((M_d * xdd_des + K_d * ed + K_p * e + Fc_hat) / M_d) + F_w - (Fc_hat + self.F_o))
        if self._F_int is not None:  # Eq. 15
            F_e_req = F_e_req + self._F_int - G_pinv @ (G @ self._F_int)

        # System level, Eq. 18-19
        rob = self.robot
        rob.update(m.q, m.v)
        x_t, J, Jdv = self.task_jacobian(t, m.q)
        xt_des, vt_des, at_des = self.task_desired(x_des, xd_des, xdd_des)
        md, kd, kp = self._md_t, self._kd_t, self._kp_t
        e_t = self.task_error(xt_des, x_t)
        ed_t = vt_des - J @ m.v
        a_t = at_des + (kd * ed_t + kp * e_t + Fc_hat[self._ufc_index]) / md
        # Eq. 16: F_e,req in the end-effector rows, nothing in the base rows
        u = self.task_acceleration_to_command(t, J, Jdv, a_t, self.task_wrench([F_e_req]), m)
        return u, state, {"contact_force_estimate": Fc_hat, "F_e_req": F_e_req}
