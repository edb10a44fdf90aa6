"""Small dense solves without numpy.linalg's per-call overhead.

``numpy.linalg.solve``/``det``/``inv`` cost several microseconds each on
the tiny (<= 10 x 10) systems of the control loop; LAPACK's ``dgesv`` through
SciPy's direct binding costs about one, and its LU factors give the
determinant for free. Used on the hot path only.
"""

from __future__ import annotations

import numpy as np

__all__ = ["solve", "solve_with_abs_det"]

_dgesv = None


def _load_dgesv():
    """SciPy's dgesv, imported at the first solve: scipy.linalg costs 0.16 s to import, and a run on the compiled
    engine never solves here (the command line's first run is the faster for it)."""
    global _dgesv
    from scipy.linalg import lapack  # noqa: PLC0415 (start-up: see above)

    _dgesv = lapack.dgesv
    return _dgesv


def solve(A, b):
    """x with A x = b (b may be a matrix). Raises numpy.linalg.LinAlgError if A is singular."""
    _, _, x, info = (_dgesv or _load_dgesv())(A, b)
    if info != 0:
        raise np.linalg.LinAlgError(f"singular matrix (LAPACK dgesv info = {info})")
    return x


def solve_with_abs_det(A, b):
    """``(x, |det A|)`` from one LU factorisation. Singular A gives 0 and x = NaN."""
    lu, _, x, info = (_dgesv or _load_dgesv())(A, b)
    if info > 0:
        return np.full(np.shape(b), np.nan), 0.0
    if info < 0:
        raise ValueError(f"invalid argument {-info} to dgesv")
    # np.multiply.reduce is np.prod without its Python wrapper (the same reduction)
    return x, float(np.abs(np.multiply.reduce(lu.diagonal())))
