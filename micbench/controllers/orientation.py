"""How a controller writes an orientation, its error and its rate: the plane's angle, Euler angles, or the rotation vector.

A controller's coordinates x~ hold each controlled body's position and its
orientation in one of three representations (``impedance.orientation`` picks
it in 3-D; the plane has one):

================  =========================  ==============================  ======================
                  coordinates                error e (desired vs actual)     rate rows of Eq. 8
================  =========================  ==============================  ======================
plane             theta (about z)            theta_des - theta, wrapped      theta' = omega_z
``euler``         delta = (roll, pitch, yaw)  delta_des - delta, wrapped     delta' = S(delta)^-1 omega
``rotation_vector``  log(R)                  log(R_des R^T)                  omega
================  =========================  ==============================  ======================

In the plane the three coincide (S = 1 and log(R_des R^T) is the wrapped
angle difference), which is why the plane needs no choice. The Euler form is
the paper's (Eq. 10): the target impedance (Eq. 8) then acts on the Euler
angles and their rates, and a wrench enters as the generalised force
(f, S^T n); it is singular where cos(pitch) = 0, which is reported as a
:class:`~micbench.errors.NumericalError` naming the body.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

from micbench.errors import NumericalError
from micbench.plant.model import wrap_angle
from micbench.rotations import euler_rate_matrix, euler_rate_matrix_dot, euler_rates, log3, rpy_matrix, rpy_of

__all__ = ["Orientation", "PlanarAngle", "EulerAngles", "RotationVector", "orientation_of", "wrap_angle", "EULER_SINGULARITY_MARGIN"]

#: |cos(pitch)| below this is "S(delta) singular" (pitch within about 0.6 deg of +-90 deg)
EULER_SINGULARITY_MARGIN = 0.01


class Orientation:
    """A representation of orientations: its coordinates, their error, and how rates and accelerations map to omega, alpha.

    Attributes
    ----------
    name : str
    size : int
        Coordinates of one orientation (1 in the plane, 3 in space).
    uses_rates : bool
        True where the coordinates' rates are not omega itself (Euler
        angles): Eq. 8 then acts on the rates, and :meth:`rates`,
        :meth:`rate_matrix` and :meth:`angular_acceleration` convert.
    """

    name = ""
    size = 3
    uses_rates = False

    def coordinates(self, R):
        """The coordinates of a rotation matrix, shape (size,)."""
        raise NotImplementedError

    def matrix(self, c):
        """The rotation matrix of coordinates ``c``, shape (3, 3)."""
        raise NotImplementedError

    def error(self, c_des, c):
        """The orientation error e of desired coordinates ``c_des`` against ``c``, shape (size,)."""
        raise NotImplementedError

    def matrix_error(self, R_des, R):
        """The orientation error of rotation matrices: :meth:`error` of their coordinates (log(R_des R^T) itself for the
        rotation vector)."""
        return self.error(self.coordinates(R_des), self.coordinates(R))

    def check(self, c, body, who, t):
        """Raise :class:`~micbench.errors.NumericalError` where the coordinates ``c`` of ``body`` are singular (Euler angles)."""

    def rates(self, c, omega):
        """The coordinates' rates of an angular velocity ``omega`` (omega itself unless :attr:`uses_rates`)."""
        return omega

    def rate_matrix(self, c):
        """S with omega = S c' (the identity unless :attr:`uses_rates`)."""
        return np.eye(self.size)

    def angular_acceleration(self, c, rate, acc):
        """alpha of a body whose coordinates ``c`` move with ``rate`` and accelerate with ``acc`` (``acc`` unless :attr:`uses_rates`)."""
        return acc

    def coordinate_acceleration(self, c, rate, alpha):
        """The coordinates' second derivative for an angular acceleration ``alpha`` (inverse of :meth:`angular_acceleration`)."""
        return alpha

    def body_errors(self, R, omega, alpha, R_des, omega_des, alpha_des):
        """One body's orientation error, its rate and its acceleration in these coordinates, each shape (size,).

        NaN rates where the coordinates are singular (the record's view: it
        reports, it does not stop).
        """
        if not self.uses_rates:
            return self.matrix_error(R_des, R), omega_des - omega, alpha_des - alpha
        c, c_des = self.coordinates(R), self.coordinates(R_des)
        if min(abs(math.cos(c[1])), abs(math.cos(c_des[1]))) < 1e-9:
            nan = np.full(self.size, np.nan)
            return self.error(c_des, c), nan, nan
        rate, rate_des = self.rates(c, omega), self.rates(c_des, omega_des)
        acc = self.coordinate_acceleration(c, rate, alpha)
        acc_des = self.coordinate_acceleration(c_des, rate_des, alpha_des)
        return self.error(c_des, c), rate_des - rate, acc_des - acc


class PlanarAngle(Orientation):
    """The plane's orientation: the angle theta about z (Euler angles and the rotation vector coincide with it)."""

    name = "planar"
    size = 1

    def coordinates(self, R):
        return np.array((math.atan2(R[1][0], R[0][0]),))

    def matrix(self, c):
        cth, sth = math.cos(c[0]), math.sin(c[0])
        return np.array(((cth, -sth, 0.0), (sth, cth, 0.0), (0.0, 0.0, 1.0)))

    def error(self, c_des, c):
        return wrap_angle(c_des - c)


class EulerAngles(Orientation):
    """(roll, pitch, yaw) of R = Rz Ry Rx, the paper's coordinates (Eq. 10): omega = S(delta) delta'."""

    name = "euler"
    uses_rates = True

    def coordinates(self, R):
        return rpy_of(R)

    def matrix(self, c):
        return rpy_matrix(c)

    def error(self, c_des, c):
        return wrap_angle(c_des - c)

    def check(self, c, body, who, t):
        if abs(math.cos(c[1])) < EULER_SINGULARITY_MARGIN:
            raise NumericalError(f"{who}: S(delta) of {body} is singular at t = {t:.3f} s (pitch {math.degrees(c[1]):.2f} deg; "
                                 f"Euler angles, Eq. 10); use impedance.orientation: rotation_vector")

    def rates(self, c, omega):
        return euler_rates(c, omega)

    def rate_matrix(self, c):
        return euler_rate_matrix(c)

    def angular_acceleration(self, c, rate, acc):
        # alpha = d/dt (S delta') = S delta'' + S' delta'
        return euler_rate_matrix(c) @ acc + euler_rate_matrix_dot(c, rate) @ rate

    def coordinate_acceleration(self, c, rate, alpha):
        return euler_rates(c, alpha - euler_rate_matrix_dot(c, rate) @ rate)


class RotationVector(Orientation):
    """The rotation vector log(R) (axis times angle): singularity-free, e = log(R_des R^T), rates omega."""

    name = "rotation_vector"

    def coordinates(self, R):
        return log3(R)

    def matrix(self, c):
        return np.asarray(pin.exp3(np.asarray(c, float)), float)

    def error(self, c_des, c):
        return log3(self.matrix(c_des) @ self.matrix(c).T)

    def matrix_error(self, R_des, R):
        return log3(R_des @ R.T)


_REPRESENTATIONS = {"euler": EulerAngles(), "rotation_vector": RotationVector()}
_PLANAR = PlanarAngle()


def orientation_of(scenario):
    """The :class:`Orientation` a scenario's controllers use: the plane's angle, or ``impedance.orientation`` in 3-D."""
    if scenario.geometry.rotation_size == 1:
        return _PLANAR
    return _REPRESENTATIONS[scenario.impedance.orientation]
