"""Rotations in the paper's notation: Euler angles (roll, pitch, yaw), S(delta) of Eq. 10, skew matrices.

R(delta) = Rz(yaw) Ry(pitch) Rx(roll) (URDF's ``rpy``), omega = S(delta) delta'
with omega in the world frame. det S = cos(pitch): the set is singular at
pitch = +-90 deg.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

__all__ = ["skew", "cross", "rpy_matrix", "rpy_of", "euler_rate_matrix", "euler_rate_matrix_dot", "euler_rates", "log3"]


def skew(r):
    """skew(r) @ f = r x f, shape (3, 3)."""
    x, y, z = r
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def cross(a, b):
    """a x b of two 3-vectors, shape (3,) (``np.cross``'s arithmetic without its general-axis machinery, ~20x faster here)."""
    a0, a1, a2 = a
    b0, b1, b2 = b
    return np.array((a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0))


def rpy_matrix(rpy):
    """R(delta) = Rz(yaw) Ry(pitch) Rx(roll), shape (3, 3)."""
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


def rpy_of(R):
    """(roll, pitch, yaw) of a rotation matrix, shape (3,), pitch in [-pi/2, pi/2] (Pinocchio's ``matrixToRpy``)."""
    return np.asarray(pin.rpy.matrixToRpy(np.asarray(R, float)), float)


def euler_rate_matrix(rpy):
    """S(delta) of Eq. 10: omega (world) = S delta' for delta = (roll, pitch, yaw), shape (3, 3)."""
    _, p, y = rpy
    cp, sp, cy, sy = math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return np.array([[cy * cp, -sy, 0.0], [sy * cp, cy, 0.0], [-sp, 0.0, 1.0]])


def euler_rates(rpy, omega):
    """S(delta)^-1 omega: the Euler-angle rates of an angular velocity, shape (3,) (closed form; singular at cos(pitch) = 0).

    From S's rows: roll' cos(pitch) = cos(yaw) w_x + sin(yaw) w_y,
    pitch' = -sin(yaw) w_x + cos(yaw) w_y, yaw' = w_z + sin(pitch) roll'.
    """
    _, p, y = rpy
    cy, sy = math.cos(y), math.sin(y)
    wx, wy, wz = omega
    roll_rate = (cy * wx + sy * wy) / math.cos(p)
    return np.array((roll_rate, -sy * wx + cy * wy, wz + math.sin(p) * roll_rate))


def euler_rate_matrix_dot(rpy, rates):
    """dS/dt at delta moving with rates delta', shape (3, 3) (so alpha = S delta'' + S' delta')."""
    _, p, y = rpy
    _, dp, dy = rates
    cp, sp, cy, sy = math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return np.array([[-sy * cp * dy - cy * sp * dp, -cy * dy, 0.0],
                     [cy * cp * dy - sy * sp * dp, -sy * dy, 0.0],
                     [-cp * dp, 0.0, 0.0]])


def log3(R):
    """The rotation vector of R (axis times angle), shape (3,) (Pinocchio's ``log3``)."""
    return np.asarray(pin.log3(np.asarray(R, float)), float)
