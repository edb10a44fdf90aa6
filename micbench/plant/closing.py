"""Grasps closed at t = 0: the initial joint angles of the arms whose ``q0`` is left out (or ``auto``).

The base and the object start where the scenario puts them (``base.pose``;
``object.initial.pose``, or ``at_grasp``: see below), so every grasp is a
target for its own arm's end-effector and the closed chain's inverse
kinematics is one damped least-squares problem over every arm joint whose
Jacobian is block diagonal: each arm's block is solved on its own, by the
same iteration. For each arm:

* the error e(q) stacks its grasp's constraint rows, as the plant's check at
  t = 0 reads them: the position gap p_E - p_g (minus an RCC's given rest
  offset), in the space's linear rows, and, where the grasp gives an
  ``orientation``, the rotation error log3(R_t^T R_E) of the end-effector
  frame from the target frame R_t = R_o R(orientation), R_o the object's
  axes (in the plane, the wrapped angle); its Jacobian from Pinocchio's frame Jacobian (with
  Jlog3 for the rotation rows), the arm's columns only;
* Levenberg-Marquardt steps dq = (J^T J + lambda I)^-1 J^T (-e) with
  Sugihara's damping lambda = e^T e / 2 + 1e-9, which is quadratic near a
  solution and bounded near singularities and unreachable targets;
* the posture as a secondary task in the null space of J:
  dq += (I - J^+ J) k (q_posture - q), k = 0.5, so that on a redundant
  arm (or a grasp with free orientation) the solution is the closed
  configuration nearest the posture, each step leaving the closure alone to
  first order;
* joint limits respected: a joint at a limit that the step would push
  beyond is held there (its column left out of that step) and every step
  is clipped into the limits;
* converged when the error is below a hundredth of the tolerance and the
  posture step below 1e-9 rad; then Gauss-Newton steps without the posture
  or the damping polish the closure to rounding. An arm that does not close
  from its posture is started again from up to eight configurations drawn
  from a generator of fixed seed (uniform within the limits; within
  +-pi of the posture where a joint has none): same scenario, same numbers.

The posture is the arm's ``posture``, else a robot's neutral posture
(:data:`micbench.scenario.robots.ROBOTS`), else the middle of each joint's
limits (zero where a joint has none, as a DH or planar joint has).

``object.initial.at_grasp`` places the object at an arm's end-effector: if
that arm's ``q0`` is left out, it stands at its posture (it is not solved:
its grasp closes by the object's placement) and the other arms are solved
onto the object so placed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from micbench.errors import ScenarioError
from micbench.plant.model import _LWA, free_coordinates, free_rates, pose_se3, wrap_angle
from micbench.rotations import cross, rpy_matrix, rpy_of
from micbench.scenario.robots import ROBOTS

__all__ = ["Closure", "close_grasps", "initial_coordinates", "arm_posture", "grasp_angle", "CLOSING_TOLERANCE"]

#: every grasp closes at t = 0 to this (m, and rad for an orientation)
CLOSING_TOLERANCE = 1e-10
#: a limit this large is no limit (Pinocchio's default for a joint added without one is the largest double)
_NO_LIMIT = 1e100
_POSTURE_GAIN = 0.5
_RESTARTS = 8


@dataclass(frozen=True)
class Closure:
    """The initial joint angles of every arm and how well each grasp closes at them.

    Attributes
    ----------
    q0 : tuple of ndarray
        Each arm's joint angles (given, or solved), in arm order.
    solved : tuple of bool
        Whether each arm's angles were solved.
    position : tuple of float
        Each arm's grasp's position gap at ``q0`` (m).
    angle : tuple of float
        Each arm's grasp's orientation gap (rad; 0 where its grasp gives no
        ``orientation``).
    iterations : tuple of int
        The solver's iterations for each arm, every start counted (0 where not solved).
    tolerance : float
    """

    q0: tuple
    solved: tuple
    position: tuple
    angle: tuple
    iterations: tuple
    tolerance: float = CLOSING_TOLERANCE

    @property
    def residuals(self):
        """Each arm's grasp residual: the larger of its position (m) and orientation (rad) gaps."""
        return tuple(max(p, a) for p, a in zip(self.position, self.angle))

    @property
    def closed(self):
        """Whether every solved arm's grasp closes to the tolerance."""
        return all(r <= self.tolerance for r, s in zip(self.residuals, self.solved) if s)

    def check(self, scenario, *, source=None):
        """Raise a one-line :class:`ScenarioError` naming the first solved grasp that does not close, and by how much."""
        for a, (solved, p, ang) in enumerate(zip(self.solved, self.position, self.angle)):
            if not solved or max(p, ang) <= self.tolerance:
                continue
            k = next(i for i, g in enumerate(scenario.grasps) if g.arm == a + 1)
            g = scenario.grasps[k]
            off = f" and {ang:.4g} rad from the grasp's orientation" if g.orientation is not None else ""
            raise ScenarioError(f"arm {g.arm} cannot reach grasp point {g.point}: the closest its end-effector comes (within its "
                                f"joint limits) is {p:.4g} m{off}, not {self.tolerance:g}; move the point, the object "
                                f"(object.initial) or the arm's mount, or give its posture", source=source or scenario.name,
                                field=f"grasps.{k}")


def arm_posture(scenario, model, layout, a):
    """Arm ``a``'s posture (0-based): its ``posture``, a robot's neutral one, or the middle of its joints' limits.

    Returns
    -------
    ndarray
        Within the joints' limits.
    """
    arm, idx = scenario.arms[a], layout.arms[a]
    lo, hi = _limits(model, idx)
    if arm.posture is not None:
        posture = np.asarray(arm.posture, float)
    elif arm.robot is not None and ROBOTS[arm.robot].joints == len(idx):
        posture = np.asarray(ROBOTS[arm.robot].posture, float)
    else:
        finite_lo, finite_hi = np.where(np.isfinite(lo), lo, 0.0), np.where(np.isfinite(hi), hi, 0.0)
        both = np.isfinite(lo) & np.isfinite(hi)
        # the middle of two limits; zero where a joint has none (clipped into a one-sided limit below)
        posture = np.where(both, 0.5 * (finite_lo + finite_hi), 0.0)
    return np.clip(posture, lo, hi)


def _limits(model, idx):
    lo = np.array(model.lowerPositionLimit[idx], float)
    hi = np.array(model.upperPositionLimit[idx], float)
    lo[lo <= -_NO_LIMIT] = -np.inf
    hi[hi >= _NO_LIMIT] = np.inf
    return lo, hi


def initial_coordinates(model, data, layout, frames, scenario, arm_q):
    """The state at t = 0, ``(q, v)``, with each arm at ``arm_q[a]`` and the object placed as the scenario says.

    ``object.initial.pose``, or ``at_grasp``: x_G = p_E - R r_e at that grasp's arm (docs/paper-scenario.md:
    x_G(0) = p_E1(0) - r_e1), R from ``object.initial`` (``theta``; ``orientation``), else from the grasp's
    ``orientation`` (R = R_E R(orientation)^T), else the end-effector's for a weld, else the identity. Every segment
    of a flexible object at rest in the object frame; the velocities as the scenario gives them (rates zero where an
    arm's ``qd0`` is left out).
    """
    q, v = np.zeros(model.nq), np.zeros(model.nv)
    L = layout
    if len(L.base):
        q[L.base] = free_coordinates(scenario.base.pose)
        v[L.base] = free_rates(q[L.base], scenario.base.velocity)
    for a, arm in enumerate(scenario.arms):
        q[L.arms[a]] = arm_q[a]
        if arm.qd0 is not None:
            v[L.arms[a]] = arm.qd0
    init = scenario.object.initial
    planar = scenario.space == "planar"
    grasps = scenario.grasp_of_arm
    if init.pose is not None:
        pose = np.asarray(init.pose, float)
    else:
        point = init.at_grasp - 1
        arm = next(i for i, g in enumerate(grasps) if g.point - 1 == point)
        pin.framesForwardKinematics(model, data, q)
        Me = data.oMf[frames["ee"][arm]]
        g = grasps[arm]
        if planar:
            R = pose_se3((0.0, 0.0, init.theta)).rotation
        elif init.orientation is not None:
            R = rpy_matrix(init.orientation)
        elif g.orientation is not None:
            R = Me.rotation @ rpy_matrix(g.orientation).T
        elif g.type == "rigid":
            R = Me.rotation
        else:
            R = np.eye(3)
        r = np.zeros(3)
        r[:len(scenario.object.grasp_points[point])] = scenario.object.grasp_points[point]
        p = Me.translation - R @ r
        pose = np.array([p[0], p[1], init.theta]) if planar else np.concatenate([p, rpy_of(R)])
    flex = scenario.object.flexible
    coms = [np.zeros(scenario.geometry.dim)] if flex is None else [np.asarray(sg.com, float) for sg in flex.segments]
    vel = np.asarray(init.velocity, float)
    if planar:
        c, s = np.cos(pose[2]), np.sin(pose[2])
        for idx, com in zip(L.segments, coms):
            rc = np.array([c * com[0] - s * com[1], s * com[0] + c * com[1]])
            q[idx] = [*(pose[:2] + rc), pose[2]]
            v[idx] = [vel[0] - vel[2] * rc[1], vel[1] + vel[2] * rc[0], vel[2]]
    else:
        R = rpy_matrix(pose[3:])
        for idx, com in zip(L.segments, coms):
            rc = R @ com
            q[idx] = free_coordinates(np.concatenate([pose[:3] + rc, pose[3:]]))
            v[idx] = free_rates(q[idx], np.concatenate([vel[:3] + cross(vel[3:], rc), vel[3:]]))
    return q, v


class _Target:
    """One arm's grasp as rows of an error and its Jacobian over the arm's joints (the object and base held)."""

    def __init__(self, model, data, frames, scenario, a, idx):
        self.model, self.data, self.idx = model, data, np.asarray(idx, int)
        g = scenario.grasp_of_arm[a]
        self.planar = scenario.space == "planar"
        self.dim = scenario.geometry.dim
        self.fe, self.fg = frames["ee"][a], frames["grasp"][g.point - 1]
        self.offset = np.zeros(self.dim)
        if g.type == "rcc" and g.rest_offset != "initial":
            self.offset = np.asarray(g.rest_offset, float)
        self.orientation = g.orientation
        if g.orientation is not None and not self.planar:
            self.R_rel = rpy_matrix(g.orientation)
        # the grasp frame's own rotation on its segment (a weld's, once the plant has fixed it): the object's axes at the
        # grasp are the frame's turned back by it
        self.R_local_T = model.frames[self.fg].placement.rotation.T.copy()

    def error(self, q, jacobian=True, position_only=False):
        """``(e, J, position gap, angle gap)`` at ``q`` (J None unless asked; the orientation rows left out of e and J
        with ``position_only``)."""
        model, data = self.model, self.data
        if jacobian:
            pin.computeJointJacobians(model, data, q)
        pin.framesForwardKinematics(model, data, q)
        Me, Mg = data.oMf[self.fe], data.oMf[self.fg]
        d = self.dim
        e_pos = Me.translation[:d] - Mg.translation[:d] - self.offset
        rows, jrows = [e_pos], []
        J6 = pin.getFrameJacobian(model, data, self.fe, _LWA)[:, self.idx] if jacobian else None
        if jacobian:
            jrows.append(J6[:d])
        angle = 0.0
        if self.orientation is not None:
            Ro = Mg.rotation @ self.R_local_T
            if self.planar:
                phi = np.arctan2(Me.rotation[1, 0], Me.rotation[0, 0]) - np.arctan2(Ro[1, 0], Ro[0, 0])
                e_rot = np.array([wrap_angle(phi - self.orientation)])
                if jacobian:
                    jrows.append(J6[5:6])
            else:
                E = (Ro @ self.R_rel).T @ Me.rotation
                e_rot = pin.log3(E)
                if jacobian:
                    jrows.append(pin.Jlog3(E) @ Me.rotation.T @ J6[3:])
            angle = float(np.linalg.norm(e_rot))
            if position_only:
                jrows = jrows[:1]
            else:
                rows.append(e_rot)
        e = np.concatenate(rows)
        return e, (np.vstack(jrows) if jacobian else None), float(np.linalg.norm(e_pos)), angle


def grasp_angle(model, data, frames, scenario, a, q):
    """How far arm ``a``'s end-effector is at ``q`` from the orientation its grasp gives (rad; 0 where it gives none)."""
    if scenario.grasp_of_arm[a].orientation is None:
        return 0.0
    return _Target(model, data, frames, scenario, a, []).error(q, jacobian=False)[3]


def _solve_arm(target, q, posture, lo, hi, tol, max_iterations):
    """Levenberg-Marquardt with the posture in the null space, from ``q`` (the full state; the arm's part changed).

    Returns ``(arm angles, position gap, angle gap, iterations)``.
    """
    idx = target.idx
    x = np.clip(q[idx].copy(), lo, hi)
    it = total = 0
    # with an orientation to reach, the position first (the orientation free, the posture deciding it), then both: a
    # far orientation otherwise often stops the iteration at a wrist singularity short of the point
    stages = [(True, max_iterations // 3), (False, max_iterations)] if target.orientation is not None else [(False, max_iterations)]
    for position_only, iterations in stages:
        x, it = _iterate(target, q, x, posture, lo, hi, tol, iterations, position_only)
        total += it
    return _polish(target, q, x, lo, hi) + (total,)


def _iterate(target, q, x, posture, lo, hi, tol, max_iterations, position_only):
    """Levenberg-Marquardt steps with the posture in the null space; returns ``(x, iterations)``."""
    idx, n = target.idx, len(target.idx)
    it = 0
    for it in range(1, max_iterations + 1):
        q[idx] = x
        e, J, _, _ = target.error(q, position_only=position_only)
        # joints held at a limit the error's descent would push beyond
        grad = -(J.T @ e)
        held = ((x <= lo) & (grad < 0)) | ((x >= hi) & (grad > 0))
        Jf = J.copy()
        Jf[:, held] = 0.0
        lam = 0.5 * float(e @ e) + 1e-9
        dq = np.linalg.solve(Jf.T @ Jf + lam * np.eye(n), -(Jf.T @ e))
        N = np.eye(n) - np.linalg.pinv(Jf, rcond=1e-10) @ Jf
        N[held] = 0.0
        N[:, held] = 0.0
        step_posture = N @ (_POSTURE_GAIN * (posture - x))
        x = np.clip(x + dq + step_posture, lo, hi)
        if np.max(np.abs(e)) < 1e-2 * tol and np.max(np.abs(step_posture)) < 1e-9 and np.max(np.abs(dq)) < 1e-9:
            break
    return x, it


def _polish(target, q, x, lo, hi):
    """Gauss-Newton steps on the constraint alone (no posture, no damping) while they lower the error; returns
    ``(x, position gap, angle gap)``."""
    idx = target.idx
    for _ in range(5):
        q[idx] = x
        e, J, _, _ = target.error(q)
        if np.max(np.abs(e)) < 1e-15:
            break
        held = ((x <= lo) | (x >= hi))
        Jf = J.copy()
        Jf[:, held] = 0.0
        x_new = np.clip(x - np.linalg.pinv(Jf, rcond=1e-10) @ e, lo, hi)
        q[idx] = x_new
        e_new = target.error(q, jacobian=False)[0]
        if np.linalg.norm(e_new) >= np.linalg.norm(e):
            break
        x = x_new
    q[idx] = x
    _, _, pos, ang = target.error(q, jacobian=False)
    return x, pos, ang


def close_grasps(model, layout, frames, scenario, *, solve=None, tol=CLOSING_TOLERANCE, max_iterations=300):
    """Solve the initial joint angles that close every grasp at t = 0 (the module notes).

    Parameters
    ----------
    model, layout, frames
        The scenario's model (:func:`~micbench.plant.model.build_model`, the object included).
    scenario : Scenario
    solve : iterable of int, optional
        The arms (0-based) to solve; default every arm whose ``q0`` is left
        out, but for an ``at_grasp`` arm (it stands at its posture and places
        the object). The others keep their ``q0`` (their posture where it is
        left out).
    tol : float
        The residual every solved grasp must close to (m, rad).

    Returns
    -------
    Closure
        Its :meth:`Closure.check` raises for a grasp that did not close.
    """
    data = model.createData()
    arms = scenario.arms
    placing = None
    if scenario.object.initial.at_grasp is not None:
        placing = next(i for i, g in enumerate(scenario.grasp_of_arm) if g.point == scenario.object.initial.at_grasp)
    if solve is None:
        solve = [a for a, arm in enumerate(arms) if arm.q0 is None and a != placing]
    solve = sorted(set(solve) - {placing})  # (the arm that places the object is never moved: its grasp closes by placement)
    postures = [arm_posture(scenario, model, layout, a) for a in range(len(arms))]
    start = [np.asarray(arm.q0, float) if arm.q0 is not None and a not in solve else postures[a] for a, arm in enumerate(arms)]
    q, _ = initial_coordinates(model, data, layout, frames, scenario, start)
    result = [np.array(s, float) for s in start]
    position, angle, iterations = [], [], []
    rng = np.random.default_rng(0)
    for a in range(len(arms)):
        target = _Target(model, data, frames, scenario, a, layout.arms[a])
        if a not in solve:
            q[layout.arms[a]] = result[a]
            _, _, pos, ang = target.error(q, jacobian=False)
            position.append(pos)
            angle.append(ang)
            iterations.append(0)
            continue
        lo, hi = _limits(model, layout.arms[a])
        best, total = None, 0
        starts = [postures[a]]
        for k in range(_RESTARTS + 1):
            if k >= len(starts):
                low = np.where(np.isfinite(lo), lo, postures[a] - np.pi)
                high = np.where(np.isfinite(hi), hi, postures[a] + np.pi)
                starts.append(rng.uniform(low, high))
            q[layout.arms[a]] = starts[k]
            x, pos, ang, it = _solve_arm(target, q, postures[a], lo, hi, tol, max_iterations)
            total += it
            if best is None or max(pos, ang) < max(best[1], best[2]):
                best = (x, pos, ang)
            if max(pos, ang) <= tol:
                break
        result[a] = best[0]
        q[layout.arms[a]] = best[0]
        position.append(best[1])
        angle.append(best[2])
        iterations.append(total)
    return Closure(tuple(result), tuple(a in solve for a in range(len(arms))), tuple(position), tuple(angle), tuple(iterations), tol)
