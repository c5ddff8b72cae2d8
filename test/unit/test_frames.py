"""core.frames: axes, rotations, angle wrapping and gravity (closed forms, scipy, core's wraps)."""
import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from shepf_ros.core import frames


def test_rotation_helpers():
    q2m, m2q = frames.quaternion_to_matrix, frames.matrix_to_quaternion
    rng = np.random.default_rng(1)
    for _ in range(50):
        r = frames.rpy_to_matrix(*rng.uniform(-math.pi, math.pi, 3))
        np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
        np.testing.assert_allclose(q2m(*m2q(r)), r, atol=1e-12)
    half_turn = np.diag([-1.0, 1.0, -1.0])  # trace -1: the non-trace branch
    np.testing.assert_allclose(q2m(*m2q(half_turn)), half_turn, atol=1e-12)
    # yaw 90 deg about z (down in NED) turns north (x) into east (y)
    r = frames.quaternion_to_matrix(*frames.yaw_quaternion(math.pi / 2))
    np.testing.assert_allclose(r @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], atol=1e-12)


def test_frame_conversions_to_ros():
    np.testing.assert_array_equal(frames.ned_to_enu([1.0, 2.0, 3.0]), [2.0, 1.0, -3.0])
    np.testing.assert_array_equal(frames.frd_to_flu([1.0, 2.0, 3.0]), [1.0, -2.0, -3.0])
    # Facing north, level (NED yaw 0) is ENU yaw +90 deg about up; facing east is ENU yaw 0.
    for yaw_ned, yaw_enu in ((0.0, 90.0), (90.0, 0.0), (-45.0, 135.0)):
        r = frames.ned_frd_to_enu_flu(frames.rpy_to_matrix(0.0, 0.0, math.radians(yaw_ned)))
        np.testing.assert_allclose(r, Rotation.from_euler("z", yaw_enu, degrees=True).as_matrix(), atol=1e-12)
    # Nose up (NED pitch +10 deg) is a negative rotation about FLU y (left) in ROS, i.e. pitch -10.
    r = frames.ned_frd_to_enu_flu(frames.rpy_to_matrix(0.0, math.radians(10.0), math.pi / 2))
    assert r[2, 0] == pytest.approx(math.sin(math.radians(10.0)))  # forward axis points up


def test_euler_angles_round_trip_and_bad_quaternion():
    rng = np.random.default_rng(2)
    for _ in range(50):
        rpy = rng.uniform([-math.pi, -1.5, -math.pi], [math.pi, 1.5, math.pi])
        np.testing.assert_allclose(frames.matrix_to_rpy(frames.rpy_to_matrix(*rpy)), rpy, atol=1e-12)
    with pytest.raises(ValueError, match="quaternion"):
        frames.quaternion_to_matrix(0.0, 0.0, 0.0, 0.0)
    with pytest.raises(ValueError):
        frames.quaternion_to_matrix(math.nan, 0.0, 0.0, 1.0)


def test_axes_matrices_are_their_own_inverse_and_match_the_vector_forms():
    v = np.array([1.0, 2.0, 3.0])
    np.testing.assert_array_equal(frames.ENU_NED @ frames.ENU_NED, np.eye(3))
    np.testing.assert_array_equal(frames.FLU_FRD @ frames.FLU_FRD, np.eye(3))
    np.testing.assert_array_equal(frames.ENU_NED @ v, frames.ned_to_enu(v))
    np.testing.assert_array_equal(frames.FLU_FRD @ v, frames.frd_to_flu(v))


def test_angle_wrapping_ranges():
    a = np.concatenate([np.linspace(-20.0, 20.0, 4001), [-math.pi, math.pi, 0.0, 2 * math.pi]])
    w = frames.wrap_pi(a)
    assert ((w >= -math.pi) & (w < math.pi)).all()
    np.testing.assert_allclose(np.cos(w), np.cos(a), atol=1e-12)
    np.testing.assert_allclose(np.sin(w), np.sin(a), atol=1e-12)
    assert frames.wrap_pi(math.pi) == -math.pi
    w2 = frames.wrap_2pi(a)
    assert ((w2 >= 0.0) & (w2 < 2 * math.pi)).all()
    np.testing.assert_allclose(np.cos(w2), np.cos(a), atol=1e-12)
    deg = np.array([0.0, 190.0, -190.0, 360.0, 540.0, -180.0, 180.0])
    np.testing.assert_allclose(frames.wrap_deg(deg), [0.0, -170.0, 170.0, 0.0, 180.0, 180.0, 180.0])


def test_standard_gravity():
    assert frames.GRAVITY == 9.80665
