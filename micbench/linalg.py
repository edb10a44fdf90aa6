"""Small dense solves without numpy.linalg's per-call overhead.

``numpy.linalg.solve``/``det``/``inv`` cost several microseconds each on
the tiny (<= 10 x 10) systems of the control loop; LAPACK's ``dgesv`` through
SciPy's direct binding costs about one, and its LU factors give the
determinant for free. Used on the hot path only.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import lapack

__all__ = ["solve", "solve_with_abs_det"]

_dgesv = lapack.dgesv


def solve(A, b):
    """x with A x = b (b may be a matrix). Raises numpy.linalg.LinAlgError if A is singular."""
    _, _, x, info = _dgesv(A, b)
    if info != 0:
        raise np.linalg.LinAlgError(f"singular matrix (LAPACK dgesv info = {info})")
    return x


def solve_with_abs_det(A, b):
    """``(x, |det A|)`` from one LU factorisation. Singular A gives 0 and x = NaN."""
    lu, _, x, info = _dgesv(A, b)
    if info > 0:
        return np.full(np.shape(b), np.nan), 0.0
    if info < 0:
        raise ValueError(f"invalid argument {-info} to dgesv")
    # np.multiply.reduce is np.prod without its Python wrapper (the same reduction)
    return x, float(np.abs(np.multiply.reduce(lu.diagonal())))
