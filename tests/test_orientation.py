"""The orientation representations: the plane's angle is Euler angles and the rotation vector about z; Eq. 10's maps invert."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from micbench.controllers.orientation import EulerAngles, PlanarAngle, RotationVector
from micbench.rotations import rpy_matrix

pytestmark = pytest.mark.unit

angles = st.floats(-3.1, 3.1)


def _rz(a):
    return rpy_matrix([0.0, 0.0, a])


@settings(max_examples=80, deadline=None)
@given(a=angles, b=angles)
def test_in_the_plane_the_three_representations_agree(a, b):
    planar, euler, rotvec = PlanarAngle(), EulerAngles(), RotationVector()
    e = planar.matrix_error(_rz(a), _rz(b))[0]
    assert -np.pi <= e < np.pi and np.isclose(np.cos(e), np.cos(a - b)) and np.isclose(np.sin(e), np.sin(a - b))
    assert np.isclose(euler.matrix_error(_rz(a), _rz(b))[2], e, atol=1e-9)
    if abs(abs(e) - np.pi) > 1e-6:  # (log is ambiguous at pi)
        np.testing.assert_allclose(rotvec.matrix_error(_rz(a), _rz(b)), [0.0, 0.0, e], atol=1e-9)
    np.testing.assert_allclose(planar.matrix(planar.coordinates(_rz(a))), _rz(a), atol=1e-12)


@settings(max_examples=80, deadline=None)
@given(rpy=st.tuples(angles, st.floats(-1.4, 1.4), angles), rate=st.tuples(*[st.floats(-2, 2)] * 3),
       acc=st.tuples(*[st.floats(-2, 2)] * 3))
def test_euler_rates_and_accelerations_invert(rpy, rate, acc):
    """alpha = S delta'' + S' delta' (Eq. 10 differentiated) and its inverse are one map and its inverse."""
    euler = EulerAngles()
    c, rate, acc = np.array(rpy), np.array(rate), np.array(acc)
    alpha = euler.angular_acceleration(c, rate, acc)
    np.testing.assert_allclose(euler.coordinate_acceleration(c, rate, alpha), acc, atol=1e-8)
    omega = euler.rate_matrix(c) @ rate
    np.testing.assert_allclose(euler.rates(c, omega), rate, atol=1e-8)


@settings(max_examples=40, deadline=None)
@given(rpy=st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.floats(-1, 1)))
def test_the_rotation_vector_coordinates_round_trip(rpy):
    rotvec = RotationVector()
    R = rpy_matrix(rpy)
    np.testing.assert_allclose(rotvec.matrix(rotvec.coordinates(R)), R, atol=1e-12)
    np.testing.assert_allclose(rotvec.error(rotvec.coordinates(R), rotvec.coordinates(R)), 0.0, atol=1e-12)


def test_the_euler_singularity_names_the_body_and_the_way_out():
    from micbench.errors import NumericalError

    with pytest.raises(NumericalError, match=r"S\(delta\) of end-effector 2 is singular at t = 0.500 s .*rotation_vector"):
        EulerAngles().check(np.array([0.0, np.pi / 2, 0.0]), "end-effector 2", "mic", 0.5)
    EulerAngles().check(np.array([0.0, 1.5, 0.0]), "end-effector 2", "mic", 0.5)  # 4.7 deg away: fine
