"""Passivity of a port's admittance: does the robot, seen from the port the environment touches, only absorb energy?

A port admittance ``Y`` maps the wrench the environment applies at a port to
the port's velocity. The coupled-stability argument of interaction control
(Colgate and Hogan) is that a robot whose port admittance is passive stays
stable in contact with any passive environment. ``Y`` is passive when the
Hermitian part of its frequency response is positive semidefinite at every
frequency:

    (Y(jw) + Y(jw)^H) / 2 >= 0        for every w >= 0   (continuous time)
    (Y(e^{jwT}) + Y(e^{jwT})^H) / 2 >= 0   for 0 <= w <= pi / T   (sampled)

For a sampled loop this is checked on a dense grid up to the Nyquist
frequency, which is exact for the sampled system up to the grid's
resolution (python-control's ``ispassive`` solves an LMI instead and needs
cvxopt, which micbench does not depend on; it also takes continuous systems
only). The smallest eigenvalue of the Hermitian part over the grid is the
port's passivity index: positive, the port is strictly passive by that much
(input-strictly passive, in units of velocity per wrench); negative, it
gives energy back by that much where it fails.

:func:`port_passivity` takes any ``control.StateSpace`` or
``control.TransferFunction`` with as many inputs as outputs (wrench rows in,
velocity rows out, in the same order), so it serves the closed loop's port
models and any model of one's own.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["PassivityResult", "port_passivity", "passivity_grid", "frequency_response_array"]

#: the grid's default number of frequencies (logarithmically spaced, plus 0 and, for a sampled system, Nyquist)
DEFAULT_POINTS = 2000


@dataclass(frozen=True)
class PassivityResult:
    """The verdict of :func:`port_passivity`.

    Attributes
    ----------
    passive : bool
        The Hermitian part is positive semidefinite (within ``tolerance``) at every frequency of the grid.
    index : float
        The smallest eigenvalue of the Hermitian part over the grid (velocity per wrench, the admittance's unit):
        the passivity index where positive, the largest shortfall where negative.
    worst_frequency : float
        Where ``index`` is reached (rad/s).
    failing_bands : tuple of (float, float)
        The frequency intervals (rad/s, grid points at both ends) where the smallest eigenvalue is below
        ``-tolerance``; empty when passive.
    omega : ndarray, shape (n_points,)
        The grid (rad/s), ascending.
    min_eigenvalue : ndarray, shape (n_points,)
        The smallest eigenvalue of the Hermitian part at each grid frequency.
    tolerance : float
        The shortfall below which a frequency counts as failing: a relative tolerance times the largest
        magnitude of the response over the grid.
    """

    passive: bool
    index: float
    worst_frequency: float
    failing_bands: tuple
    omega: np.ndarray
    min_eigenvalue: np.ndarray
    tolerance: float


def passivity_grid(sys, points=DEFAULT_POINTS, omega_limits=None):
    """The frequencies (rad/s) :func:`port_passivity` checks ``sys`` at: 0, ``points`` log-spaced ones, and Nyquist.

    For a sampled system (``sys.dt`` a number) the grid ends at the Nyquist
    frequency pi / dt and starts five decades below it (a closed loop's slow
    impedance modes lie three or four decades below a 1 kHz loop's Nyquist); for a continuous
    one it spans the decade below the slowest pole or zero to the decade
    above the fastest (``omega_limits`` overrides either).

    Returns
    -------
    ndarray, shape (points + 1,) or (points + 2,)
    """
    dt = sys.dt
    sampled = dt not in (None, 0) and dt is not True
    if omega_limits is not None:
        low, high = (float(w) for w in omega_limits)
    elif sampled:
        high = np.pi / float(dt)
        low = high * 1e-5
    else:
        roots = np.abs(np.concatenate([np.atleast_1d(sys.poles()), np.atleast_1d(sys.zeros())]))
        roots = roots[roots > 0]
        low, high = (0.1 * roots.min(), 10.0 * roots.max()) if roots.size else (1e-2, 1e2)
    if not (0 < low < high):
        raise ValueError(f"omega_limits must be 0 < low < high, got ({low}, {high})")
    grid = np.geomspace(low, high, int(points))
    if sampled:
        grid = np.append(grid[grid < np.pi / float(dt)], np.pi / float(dt))
    return np.concatenate([[0.0], grid])


def frequency_response_array(sys, omega):
    """The frequency response of a state-space (or transfer-function) model at ``omega`` (rad/s), shape
    (n_points, outputs, inputs), complex; infinite where a pole lies on the grid.

    The same numbers as ``control.frequency_response``, computed from one complex Schur form A = Q U Q^H, so each
    frequency costs a triangular solve (all of them at once) instead of a dense one: a closed loop with a sensor delay line has hundreds of
    states, where python-control's dense solve per frequency (without slycot) takes minutes over a fine grid.
    """
    import control  # noqa: PLC0415 (python-control costs a second to import: only for an analysis)
    from scipy.linalg import schur  # noqa: PLC0415

    ss = sys if isinstance(sys, control.StateSpace) else control.ss(sys)
    A, B, C, D = (np.asarray(m, dtype=float) for m in (ss.A, ss.B, ss.C, ss.D))
    omega = np.asarray(omega, float)
    dt = ss.dt
    sampled = dt not in (None, 0) and dt is not True
    points = np.exp(1j * omega * float(dt)) if sampled else 1j * omega
    out = np.empty((len(omega), C.shape[0], B.shape[1]), complex)
    if A.shape[0] == 0:
        out[:] = D
        return out
    U, Q = schur(A, output="complex")
    QhB, CQ = Q.conj().T @ B, C @ Q
    n = A.shape[0]
    # (z I - U) X = Q^H B by back substitution, every frequency at once: X[k, i] = (Q^H B[i] + U[i, i+1:] X[k, i+1:]) /
    # (z_k - U[i, i])
    X = np.zeros((len(points), n, B.shape[1]), complex)
    with np.errstate(divide="ignore", invalid="ignore"):  # (a pole on the grid: an infinite response, refused by the caller)
        for i in range(n - 1, -1, -1):
            X[:, i] = (QhB[i] + np.einsum("j,kjm->km", U[i, i + 1:], X[:, i + 1:])) / (points - U[i, i])[:, None]
    out = np.einsum("pi,kim->kpm", CQ, X) + D
    out[~np.isfinite(out)] = np.inf
    return out


def port_passivity(sys, *, points=DEFAULT_POINTS, omega_limits=None, rtol=1e-9):
    """Whether the port admittance ``sys`` is passive over :func:`passivity_grid`, with its index and failing bands.

    Parameters
    ----------
    sys : control.StateSpace or control.TransferFunction
        The admittance, square (wrench rows in, velocity rows out, in the
        same order); continuous, or sampled with ``dt`` the period.
    points : int
        How many log-spaced frequencies the grid holds (besides 0 and Nyquist).
    omega_limits : (float, float), optional
        The grid's lowest and highest nonzero frequency (rad/s).
    rtol : float
        A frequency fails where the smallest eigenvalue of the Hermitian part
        is below ``-rtol`` times the largest magnitude of the response over
        the grid (rounding of a lossless port is not a failure).

    Returns
    -------
    PassivityResult

    Raises
    ------
    ValueError
        ``sys`` is not square, or has a pole on the stability boundary at a
        grid frequency (its response is infinite there: passivity is then
        decided by the residue, which this grid check cannot see).
    """
    if sys.ninputs != sys.noutputs:
        raise ValueError(f"a port admittance is square (a velocity row per wrench row), got {sys.noutputs} outputs and "
                         f"{sys.ninputs} inputs")
    omega = passivity_grid(sys, points, omega_limits)
    Y = frequency_response_array(sys, omega)
    if not np.isfinite(Y).all():
        raise ValueError("the admittance's response is infinite at a grid frequency (a pole on the stability boundary); "
                         "check passivity there from the pole's residue")
    hermitian = 0.5 * (Y + np.conj(np.swapaxes(Y, 1, 2)))
    min_eig = np.linalg.eigvalsh(hermitian)[:, 0]
    scale = float(np.abs(Y).max()) or 1.0
    tolerance = rtol * scale
    failing = min_eig < -tolerance
    bands, start = [], None
    for i, bad in enumerate(failing):
        if bad and start is None:
            start = i
        if start is not None and (not bad or i == len(failing) - 1):
            stop = i if bad else i - 1
            bands.append((float(omega[start]), float(omega[stop])))
            start = None
    worst = int(np.argmin(min_eig))
    return PassivityResult(passive=not failing.any(), index=float(min_eig[worst]), worst_frequency=float(omega[worst]),
                           failing_bands=tuple(bands), omega=omega, min_eigenvalue=min_eig, tolerance=tolerance)
