"""The task: the object's desired motion and what it implies for each body.

Shared by every controller and by the records, so that "desired" means the
same thing everywhere (docs/control-laws.md, "Desired EE motion"):

    p_Ei,des = x_G,des + R_des r_i^0 + d_i
    v_Ei,des = v_G,des + omega_des x r_i
    a_Ei,des = a_G,des + alpha_des x r_i + omega_des x (omega_des x r_i)

with d_i a fixed offset (an RCC's rest offset d0, planar; zero for pivot
and rigid grasps) and the end-effector's orientation the object's desired
one composed with its initial relative orientation (in the plane
phi_Ei,des = theta_des + phi_i).

:func:`point_motion` is the general (3-D) form; :func:`rigid_point_motion`
and :func:`desired_ee_motion` are the plane's in closed form, vectorised over
the arms (a test holds the two together).
"""

from __future__ import annotations

import numpy as np

from micbench.rotations import cross, euler_rate_matrix, euler_rate_matrix_dot, rpy_matrix

__all__ = ["ExponentialTrajectory", "QuadraticTrajectory", "make_trajectory", "rigid_point_motion", "grasp_offsets", "desired_ee_motion",
           "object_motion", "point_motion"]


class ExponentialTrajectory:
    """x_des(t) = final + (start - final) exp(-t / tau), each coordinate.

    Parameters
    ----------
    start, final : array_like, shape (3,)
    time_constant : float
    """

    def __init__(self, start, final, time_constant):
        self.start = np.asarray(start, float)
        self.final = np.asarray(final, float)
        self.tau = float(time_constant)

    def __call__(self, t):
        """Return ``(x_des, xd_des, xdd_des)``, each shape (3,)."""
        d = (self.start - self.final) * np.exp(-t / self.tau)
        return self.final + d, -d / self.tau, d / self.tau**2

    def table(self, t):
        """``(x_des, xd_des, xdd_des)`` at every time of the 1-D array ``t``, each shape (len(t), 3).

        Row k equals ``self(t[k])`` bit for bit (the same operations, elementwise).
        """
        d = (self.start - self.final) * np.exp(-np.asarray(t, float) / self.tau)[:, None]
        return self.final + d, -d / self.tau, d / self.tau**2


class QuadraticTrajectory:
    """x_des(t) = start + velocity t + acceleration t^2 / 2 (constant desired acceleration)."""

    def __init__(self, start, velocity, acceleration):
        self.start = np.asarray(start, float)
        self.velocity = np.asarray(velocity, float)
        self.acceleration = np.asarray(acceleration, float)

    def __call__(self, t):
        """Return ``(x_des, xd_des, xdd_des)``, each shape (3,)."""
        return (self.start + self.velocity * t + 0.5 * self.acceleration * t * t,
                self.velocity + self.acceleration * t, self.acceleration.copy())

    def table(self, t):
        """``(x_des, xd_des, xdd_des)`` at every time of the 1-D array ``t``, each shape (len(t), 3).

        Row k equals ``self(t[k])`` bit for bit (the same operations, elementwise).
        """
        t = np.asarray(t, float)[:, None]
        return (self.start + self.velocity * t + 0.5 * self.acceleration * t * t,
                self.velocity + self.acceleration * t, np.tile(self.acceleration, (len(t), 1)))


def trajectory_table(traj, t):
    """``traj`` at every time of ``t``: its :meth:`table` if it has one, else sample by sample."""
    if hasattr(traj, "table"):
        return traj.table(t)
    rows = [traj(tk) for tk in t]
    return tuple(np.array([np.asarray(r[i], float) for r in rows]).reshape(len(t), -1) for i in range(3))


def make_trajectory(spec):
    """The trajectory object of a :class:`~micbench.scenario.TrajectorySpec`."""
    if spec.type == "exponential":
        return ExponentialTrajectory(spec.start, spec.final, spec.time_constant)
    if spec.type == "quadratic":
        return QuadraticTrajectory(spec.start, spec.velocity, spec.acceleration)
    raise ValueError(f"unknown trajectory type {spec.type!r}")  # the loader rejects it first


def object_motion(x, xd, xdd):
    """A 3-D pose, its rate and acceleration (Euler angles, the scenario's coordinates) as a rigid body's motion.

    Returns
    -------
    (p, R, v, omega, a, alpha)
        Position, rotation matrix R(delta), linear velocity, angular
        velocity omega = S(delta) delta' (Eq. 10), linear acceleration and
        alpha = S delta'' + S' delta' (world frame).
    """
    delta, rate = x[3:], xd[3:]
    S = euler_rate_matrix(delta)
    omega = S @ rate
    alpha = S @ xdd[3:] + euler_rate_matrix_dot(delta, rate) @ rate
    return x[:3], rpy_matrix(delta), xd[:3], omega, xdd[:3], alpha


def point_motion(motion, r0):
    """The motion of a point fixed in a rigid body at r0 (body frame): (p + r, R, v + omega x r, omega,
    a + alpha x r + omega x (omega x r), alpha), r = R r0; ``motion`` as :func:`object_motion` gives it."""
    p, R, v, w, a, al = motion
    r = R @ r0
    wr = cross(w, r)
    return p + r, R, v + wr, w, a + cross(al, r) + cross(w, wr), al


def grasp_offsets(scenario, ee_poses, object_pose):
    """Fixed offsets of each arm's desired end-effector pose from its grasp point.

    Parameters
    ----------
    scenario : Scenario
    ee_poses : ndarray, shape (n_arms, 3)
        End-effector poses (x, y, phi) at t = 0.
    object_pose : ndarray, shape (3,)
        Object pose at t = 0.

    Returns
    -------
    ndarray, shape (n_arms, 3)
        (d_x, d_y, d_phi): RCC rest offset d0 (translation, world frame) and,
        for rigid grasps, the relative angle phi_Ei - theta.
    """
    out = np.zeros((len(scenario.arms), 3))
    theta = object_pose[2]
    c, s = np.cos(theta), np.sin(theta)
    for i, g in enumerate(scenario.grasp_of_arm):
        r0 = np.asarray(scenario.object.grasp_points[g.point - 1], float)
        p_g = object_pose[:2] + np.array([c * r0[0] - s * r0[1], s * r0[0] + c * r0[1]])
        if g.type == "rcc":
            out[i, :2] = ee_poses[i, :2] - p_g if g.rest_offset == "initial" else g.rest_offset
        elif g.type == "rigid":
            out[i, 2] = ee_poses[i, 2] - theta
    return out


_PERP = np.array((-1.0, 1.0))


def rigid_point_motion(theta, omega, alpha, points):
    """Points fixed in a rigid body: their offsets, and velocity and acceleration relative to the CM.

    Parameters
    ----------
    theta, omega, alpha : float
        The body's angle, rate and angular acceleration.
    points : ndarray, shape (n, 2)
        Points in the body frame (r^0).

    Returns
    -------
    r, v, a : ndarray, each shape (n, 2)
        r = R(theta) r^0, omega x r, and alpha x r + omega x (omega x r).
    """
    c, s = np.cos(theta), np.sin(theta)
    r = np.asarray(points) @ np.array(((c, s), (-s, c)))  # rows R(theta) r_i^0
    r_perp = r[:, ::-1] * _PERP  # z x r
    # in the plane: omega x (omega x r) = -omega^2 r
    return r, omega * r_perp, alpha * r_perp - (omega * omega) * r


def desired_ee_motion(x_des, xd_des, xdd_des, grasp_points, offsets):
    """Desired pose, velocity and acceleration of every end-effector.

    Parameters
    ----------
    x_des, xd_des, xdd_des : ndarray, shape (3,)
        Desired object pose, rate and acceleration.
    grasp_points : ndarray, shape (n_arms, 2)
        r_i^0 of each arm's grasp point, object frame.
    offsets : ndarray, shape (n_arms, 3)
        From :func:`grasp_offsets`.

    Returns
    -------
    p, v, a : ndarray, each shape (n_arms, 3)
        (x, y, phi) of each end-effector and their rates.
    """
    r, v_pts, a_pts = rigid_point_motion(x_des[2], xd_des[2], xdd_des[2], grasp_points)
    n = len(r)
    p = np.empty((n, 3))
    v = np.empty((n, 3))
    a = np.empty((n, 3))
    p[:, :2] = x_des[:2] + r + offsets[:, :2]
    p[:, 2] = x_des[2] + offsets[:, 2]
    v[:, :2] = xd_des[:2] + v_pts
    v[:, 2] = xd_des[2]
    a[:, :2] = xdd_des[:2] + a_pts
    a[:, 2] = xdd_des[2]
    return p, v, a


def desired_ee_motion_table(x_des, xd_des, xdd_des, grasp_points, offsets):
    """:func:`desired_ee_motion` at many samples at once: inputs shape (N, 3), outputs (N, n_arms, 3).

    Sample k equals ``desired_ee_motion(x_des[k], xd_des[k], xdd_des[k], ...)``
    bit for bit: the same elementwise operations, and the rotation through the
    same per-sample 2 x 2 matrix product (numpy's stacked matmul makes one
    BLAS call per sample).
    """
    x_des, xd_des, xdd_des = (np.asarray(a, float) for a in (x_des, xd_des, xdd_des))
    N = len(x_des)
    theta = np.ascontiguousarray(x_des[:, 2])
    omega = np.ascontiguousarray(xd_des[:, 2])[:, None, None]
    alpha = np.ascontiguousarray(xdd_des[:, 2])[:, None, None]
    c, s = np.cos(theta), np.sin(theta)
    R = np.empty((N, 2, 2))
    R[:, 0, 0], R[:, 0, 1], R[:, 1, 0], R[:, 1, 1] = c, s, -s, c
    r = np.asarray(grasp_points) @ R  # rows R(theta) r_i^0, one product per sample
    r_perp = r[:, :, ::-1] * _PERP
    v_pts = omega * r_perp
    a_pts = alpha * r_perp - (omega * omega) * r
    n = r.shape[1]
    p = np.empty((N, n, 3))
    v = np.empty((N, n, 3))
    a = np.empty((N, n, 3))
    p[:, :, :2] = x_des[:, None, :2] + r + offsets[:, :2]
    p[:, :, 2] = x_des[:, 2:3] + offsets[:, 2]
    v[:, :, :2] = xd_des[:, None, :2] + v_pts
    v[:, :, 2] = xd_des[:, 2:3]
    a[:, :, :2] = xdd_des[:, None, :2] + a_pts
    a[:, :, 2] = xdd_des[:, 2:3]
    return p, v, a
