"""Contact-force estimators (Eq. 13-14), a pluggable part shared by all controllers.

Every estimator computes

    Fc_hat = M xdd_hat + F_omega - F_o - G F_e        (Eq. 13)

and differs only in where ``xdd_hat`` (or the estimate itself) comes from.
Its memory is explicit: a flat state vector passed in and returned, so that a
closed loop containing it can be linearised like any other state.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

__all__ = ["ContactEstimator", "FiniteDifferenceEstimator", "RotationFiniteDifferenceEstimator", "LowPassEstimator", "ExactEstimator",
           "make_estimator"]


class ContactEstimator:
    """Interface of a contact-force estimator.

    Attributes
    ----------
    state_size : int
        Length of the flat state vector.
    """

    def engine_spec(self):
        """What the compiled engine needs of this estimator (:mod:`micbench.engine.compiled`), or None where it has no
        twin of it (a subclass, a plug-in's)."""
        return None

    state_size = 0

    def initial_state(self, x0, xd0):
        """State before the first sample, shape (state_size,)."""
        return np.zeros(0)

    def estimate(self, state, *, x, xd, M, F_omega, F_o, G_Fe, true_force):
        """Return ``(Fc_hat, new_state)``; ``Fc_hat`` shape (3,).

        Parameters
        ----------
        state : ndarray, shape (state_size,)
        x, xd : ndarray, shape (3,)
            Measured object pose and rate at this sample.
        M : ndarray, shape (3, 3)
        F_omega, F_o, G_Fe : ndarray, shape (3,)
            Eq. 7's terms; ``G_Fe`` from the measured end-effector forces.
        true_force : ndarray, shape (3,)
            The true contact wrench (used only by :class:`ExactEstimator`).
        """
        raise NotImplementedError


class FiniteDifferenceEstimator(ContactEstimator):
    """Eq. 13 with xdd_hat from a finite difference (Eq. 14).

    ``second_difference`` (Eq. 14b): xdd_hat = (x_t - 2 x_(t-dt) + x_(t-2dt)) / dt^2.
    ``velocity_difference`` (Eq. 14a): xdd_hat = (xd_t - xd_(t-dt)) / dt.

    The state is the ring of past samples, newest first: ``2 m`` past poses
    (14b) or ``m`` past rates (14a), ``m = dt / T`` control periods; before
    t = 0 the history is the t = 0 sample (assumption A4: at rest before).

    Parameters
    ----------
    dt : float
        Difference spacing (s), a whole number of control periods.
    period : float
        Control period T (s).
    formula : {"second_difference", "velocity_difference"}
    """

    def engine_spec(self):
        if type(self) not in (FiniteDifferenceEstimator, RotationFiniteDifferenceEstimator):
            return None
        return {"type": "finite_difference", "formula": self.formula, "m": self.m, "dt": self.dt, "alpha": 0.0, "dim": self.dim,
                "rotation": type(self) is RotationFiniteDifferenceEstimator}

    def __init__(self, dt, period, formula="second_difference", dim=3):
        self.dt = float(dt)
        self.m = int(round(dt / period))
        self.formula = formula
        self.dim = int(dim)  # size of the pose (or rate) sample: 3 in the plane, 6 in space
        self.history = 2 * self.m if formula == "second_difference" else self.m
        self.state_size = self.dim * self.history
        self.wrench_size = 3 if self.dim == 3 else 6

    def initial_state(self, x0, xd0):
        sample = x0 if self.formula == "second_difference" else xd0
        return np.tile(np.asarray(sample, float), self.history)

    def acceleration(self, state, x, xd):
        """xdd_hat and the updated ring, from the state and this sample."""
        d = self.dim
        ring = state.reshape(self.history, d)
        m = self.m
        if self.formula == "second_difference":
            xdd = (x - 2.0 * ring[m - 1] + ring[2 * m - 1]) / self.dt**2
            new = np.concatenate([x, state[:-d]])
        else:
            xdd = (xd - ring[m - 1]) / self.dt
            new = np.concatenate([xd, state[:-d]])
        return xdd, new

    def estimate(self, state, *, x, xd, M, F_omega, F_o, G_Fe, true_force):
        xdd, new = self.acceleration(state, x, xd)
        return M @ xdd + F_omega - F_o - G_Fe, new


class LowPassEstimator(ContactEstimator):
    """A finite-difference estimate followed by a first-order low-pass filter.

    y_k = y_(k-1) + alpha (Fc_hat_k - y_(k-1)), alpha = 1 - exp(-2 pi f_c T):
    the exact discretisation of 1 / (1 + s / (2 pi f_c)) for a held input.
    State: the finite-difference ring, then y (3).
    """

    def engine_spec(self):
        inner = self.inner.engine_spec() if type(self) is LowPassEstimator else None
        if inner is None or inner["type"] != "finite_difference":
            return None
        return {**inner, "type": "low_pass", "alpha": float(self.alpha)}

    def __init__(self, dt, period, cutoff, formula="second_difference", inner=None):
        self.inner = inner or FiniteDifferenceEstimator(dt, period, formula)
        self.cutoff = float(cutoff)
        self.alpha = 1.0 - math.exp(-2.0 * math.pi * cutoff * period)
        self.wrench_size = getattr(self.inner, "wrench_size", 3)
        self.state_size = self.inner.state_size + self.wrench_size

    def initial_state(self, x0, xd0):
        return np.concatenate([self.inner.initial_state(x0, xd0), np.zeros(self.wrench_size)])

    def estimate(self, state, *, x, xd, M, F_omega, F_o, G_Fe, true_force):
        n = self.inner.state_size
        raw, ring = self.inner.estimate(state[:n], x=x, xd=xd, M=M, F_omega=F_omega, F_o=F_o, G_Fe=G_Fe, true_force=true_force)
        y = state[n:] + self.alpha * (raw - state[n:])
        return y, np.concatenate([ring, y])


class ExactEstimator(ContactEstimator):
    """The true contact wrench, for ideal-case runs (no memory)."""

    def engine_spec(self):
        if type(self) is not ExactEstimator:
            return None
        return {"type": "exact", "formula": "second_difference", "m": 1, "dt": 1.0, "alpha": 0.0, "dim": 6, "rotation": False}

    def estimate(self, state, *, x, xd, M, F_omega, F_o, G_Fe, true_force):
        return np.array(true_force, float), state


class RotationFiniteDifferenceEstimator(FiniteDifferenceEstimator):
    """Eq. 14 on SE(3)-like samples, with no Euler angles: pose samples (x_G, R) and rates (v, omega).

    ``x`` is (x_G (3), R (9, row-major)) and ``xd`` is (v (3), omega (3)),
    world frame; ``xdd_hat`` is (a, alpha). Eq. 14b's second difference, for
    the rotation: the mean angular velocities over the two intervals,
    omega = R_(t-dt) log(R_(t-dt)^T R_t) / dt (world frame), differenced
    once more. Eq. 14a differences the measured (v, omega). No chart of
    SO(3) is involved, so nothing is singular.
    """

    def __init__(self, dt, period, formula="second_difference"):
        super().__init__(dt, period, formula, dim=12 if formula == "second_difference" else 6)

    def acceleration(self, state, x, xd):
        if self.formula != "second_difference":
            return super().acceleration(state, x, xd)
        d, m, dt = self.dim, self.m, self.dt
        ring = state.reshape(self.history, d)
        p0, p1, p2 = x[:3], ring[m - 1, :3], ring[2 * m - 1, :3]
        R0, R1, R2 = (np.asarray(r, float).reshape(3, 3) for r in (x[3:], ring[m - 1, 3:], ring[2 * m - 1, 3:]))
        w_new = R1 @ pin.log3(R1.T @ R0) / dt
        w_old = R2 @ pin.log3(R2.T @ R1) / dt
        xdd = np.concatenate([(p0 - 2.0 * p1 + p2) / dt**2, (w_new - w_old) / dt])
        return xdd, np.concatenate([x, state[:-d]])


def make_estimator(spec, period, *, dim=3, rotation=False):
    """Build the estimator of an :class:`~micbench.scenario.EstimatorSpec`.

    ``dim`` is the pose size (3 planar, 6 spatial with Euler angles);
    ``rotation`` picks :class:`RotationFiniteDifferenceEstimator` (spatial,
    singularity-free) for the finite differences.
    """
    def differences():
        if rotation:
            return RotationFiniteDifferenceEstimator(spec.dt, period, spec.formula)
        return FiniteDifferenceEstimator(spec.dt, period, spec.formula, dim=dim)

    if spec.type == "finite_difference":
        return differences()
    if spec.type == "low_pass":
        return LowPassEstimator(spec.dt, period, spec.cutoff, spec.formula, inner=differences())
    if spec.type == "exact":
        return ExactEstimator()
    raise ValueError(f"unknown estimator type {spec.type!r}")
