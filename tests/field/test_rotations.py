"""Quaternion order and rotation helpers: golden values pin the conventions."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from field.rotations import (
    CAMERA_FORWARD_MOUNT,
    look_at,
    matrix_to_quat_wxyz,
    quat_wxyz_to_matrix,
    so3_exp,
    wxyz_to_xyzw,
    xyzw_to_wxyz,
    yaw_to_matrix,
)

RZ90 = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])


def test_golden_quaternion_order():
    h = math.sqrt(0.5)
    q_wxyz = np.array([h, 0.0, 0.0, h])  # +90 deg about z, scalar first
    np.testing.assert_allclose(quat_wxyz_to_matrix(q_wxyz), RZ90, atol=1e-15)
    np.testing.assert_allclose(wxyz_to_xyzw(q_wxyz), [0.0, 0.0, h, h])
    np.testing.assert_allclose(xyzw_to_wxyz([0.0, 0.0, h, h]), q_wxyz)
    # scipy is scalar-last: the named helper converts at the boundary.
    np.testing.assert_allclose(Rotation.from_quat(wxyz_to_xyzw(q_wxyz)).as_matrix(), RZ90, atol=1e-15)
    np.testing.assert_allclose(matrix_to_quat_wxyz(RZ90), q_wxyz, atol=1e-15)


@given(st.integers(0, 2**31))
@settings(max_examples=30, deadline=None)
def test_round_trip_against_scipy(seed):
    rng = np.random.default_rng(seed)
    R = Rotation.random(16, random_state=seed).as_matrix()
    q = matrix_to_quat_wxyz(R)
    assert np.all(q[:, 0] >= 0)
    np.testing.assert_allclose(quat_wxyz_to_matrix(q), R, atol=1e-12)
    np.testing.assert_allclose(Rotation.from_quat(wxyz_to_xyzw(q)).as_matrix(), R, atol=1e-12)
    phi = rng.normal(size=(16, 3))
    np.testing.assert_allclose(so3_exp(phi), Rotation.from_rotvec(phi).as_matrix(), atol=1e-12)


def test_yaw_and_mounting():
    # Forward camera: optical axis along body +x; at yaw 90 deg it looks along world +y.
    R = yaw_to_matrix(math.pi / 2)
    np.testing.assert_allclose(R[:, 2], [0.0, 1.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(yaw_to_matrix(0.0), CAMERA_FORWARD_MOUNT)
    np.testing.assert_allclose(np.linalg.det(CAMERA_FORWARD_MOUNT), 1.0)
    assert yaw_to_matrix(np.zeros(5)).shape == (5, 3, 3)


def test_look_at():
    R = look_at([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.3, -2.0, 0.5]])
    for Ri, z in zip(R, [[1.0, 0, 0], [0, 0, 1.0], [0.3, -2.0, 0.5]]):
        np.testing.assert_allclose(Ri.T @ Ri, np.eye(3), atol=1e-12)
        assert np.linalg.det(Ri) == pytest.approx(1.0)
        np.testing.assert_allclose(Ri[:, 2], np.array(z) / np.linalg.norm(z), atol=1e-12)
    np.testing.assert_allclose(look_at([1.0, 0.0, 0.0]), CAMERA_FORWARD_MOUNT, atol=1e-15)


def test_bad_quaternion():
    with pytest.raises(ValueError, match="q_wxyz"):
        quat_wxyz_to_matrix([0.0, 0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="q_wxyz"):
        quat_wxyz_to_matrix([1.0, 0.0, 0.0])
