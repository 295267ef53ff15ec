from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from radcal import geometry as g
from radcal.errors import RadcalError

angles = st.floats(-np.pi + 1e-3, np.pi - 1e-3)
small = st.floats(-10, 10)


def _Rx(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _Ry(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _Rz(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


@given(angles, st.floats(-1.5, 1.5), angles)
def test_euler_is_rz_ry_rx_and_round_trips(roll, pitch, yaw):
    R = g.euler_to_matrix([roll, pitch, yaw])
    np.testing.assert_allclose(R, _Rz(yaw) @ _Ry(pitch) @ _Rx(roll), atol=1e-12)
    np.testing.assert_allclose(g.matrix_to_euler(R), [roll, pitch, yaw], atol=1e-9)


@given(st.lists(small, min_size=3, max_size=3), st.lists(angles, min_size=3, max_size=3))
@settings(max_examples=50)
def test_invert_and_compose(xyz, rpy):
    T = g.transform_from_xyz_rpy(xyz, np.degrees(rpy))
    assert g.is_proper_transform(T)
    np.testing.assert_allclose(g.compose(T, g.invert_transform(T)), np.eye(4), atol=1e-9)
    p = np.array([[1.0, 2.0, 3.0]])
    np.testing.assert_allclose(g.transform_points(g.invert_transform(T), g.transform_points(T, p)), p, atol=1e-9)


@given(st.lists(st.floats(-3, 3), min_size=3, max_size=3))
def test_axis_angle_and_quaternion_round_trip(rotvec):
    rotvec = np.asarray(rotvec)
    if np.linalg.norm(rotvec) >= np.pi - 1e-6:
        rotvec = rotvec / np.linalg.norm(rotvec) * 3.0
    R = g.axis_angle_to_matrix(rotvec)
    np.testing.assert_allclose(g.matrix_to_axis_angle(R), rotvec, atol=1e-8)
    q = g.matrix_to_quaternion(R)
    assert q[3] >= 0
    np.testing.assert_allclose(g.quaternion_to_matrix(q), R, atol=1e-12)


def test_axis_angle_at_zero_is_identity():
    np.testing.assert_allclose(g.axis_angle_to_matrix([0.0, 0.0, 0.0]), np.eye(3))
    np.testing.assert_allclose(g.matrix_to_axis_angle(np.eye(3)), [0.0, 0.0, 0.0])


def test_non_unit_quaternion_is_refused():
    with pytest.raises(RadcalError, match="not a unit quaternion"):
        g.quaternion_to_matrix([0.0, 0.0, 0.0, 2.0])


def test_check_transform_names_the_problem():
    bad = np.eye(4)
    bad[0, 0] = 2.0
    with pytest.raises(RadcalError, match="not a rigid transform"):
        g.check_transform(bad, "T_radar_lidar")
    with pytest.raises(RadcalError, match="must be 4x4"):
        g.check_transform(np.eye(3))
    nan = np.eye(4)
    nan[0, 3] = np.nan
    with pytest.raises(RadcalError, match="NaN"):
        g.check_transform(nan)


def test_polar_convention_matches_design():
    # A bin at azimuth theta and range r lies at (r cos theta, r sin theta, 0), theta CCW from above.
    r, az, el = g.cartesian_to_polar(np.array([[0.0, 2.0, 0.0]]))
    assert r[0] == pytest.approx(2.0) and az[0] == pytest.approx(np.pi / 2) and el[0] == 0.0
    np.testing.assert_allclose(g.wrap_angle([np.pi, -np.pi, 3 * np.pi, 0.1]), [np.pi, np.pi, np.pi, 0.1])
