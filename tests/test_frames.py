"""NED/ENU and FRD/FLU conversions of the MAVLink bridge, checked against physical meaning."""

import math

import numpy as np
import pytest

from aircatch.geometry.rotations import euler_to_matrix, quat_to_matrix
from aircatch.messages import VehicleState
from aircatch.vehicle import frames as F


def test_vectors_swap_north_east_and_flip_down():
    # 1 m north, 2 m east, 3 m down is 2 m east (x), 1 m north (y), 3 m below (z = -3).
    assert np.allclose(F.ned_to_enu([1.0, 2.0, 3.0]), [2.0, 1.0, -3.0])
    assert np.allclose(F.enu_to_ned([2.0, 1.0, -3.0]), [1.0, 2.0, 3.0])
    v = np.random.default_rng(0).normal(size=(5, 3))
    assert np.allclose(F.enu_to_ned(F.ned_to_enu(v)), v)


def test_body_frd_flu_flip_right_and_down():
    # forward 1, right 2, down 3 -> forward 1, left -2, up -3
    assert np.allclose(F.frd_to_flu([1.0, 2.0, 3.0]), [1.0, -2.0, -3.0])
    assert np.allclose(F.flu_to_frd(F.frd_to_flu([0.3, -0.2, 0.1])), [0.3, -0.2, 0.1])


@pytest.mark.parametrize("yaw_enu, yaw_ned", [(0.0, math.pi / 2), (math.pi / 2, 0.0),
                                              (math.pi, -math.pi / 2), (-math.pi / 2, -math.pi)])
def test_headings(yaw_enu, yaw_ned):
    # ENU yaw 0 faces east = NED heading 90 deg; facing north is ENU 90 deg = NED 0.
    assert math.isclose(math.remainder(F.yaw_enu_to_ned(yaw_enu) - yaw_ned, 2 * math.pi), 0.0, abs_tol=1e-12)
    assert math.isclose(math.remainder(F.yaw_ned_to_enu(yaw_ned) - yaw_enu, 2 * math.pi), 0.0, abs_tol=1e-12)


def test_yaw_rates_flip_sign():
    # Counter-clockwise seen from above is positive in ENU, negative (anticlockwise) in NED.
    assert F.yaw_rate_enu_to_ned(0.3) == -0.3
    assert F.yaw_rate_ned_to_enu(-0.3) == 0.3


def _state(q):
    return VehicleState(0.0, np.zeros(3), np.zeros(3), np.asarray(q), np.zeros(3))


def test_attitude_from_ardupilot_euler_has_the_right_physical_meaning():
    # Yaw 0.3 rad east of north, level: the nose points north-north-east.
    q = F.euler_ned_to_quat_enu(0.0, 0.0, 0.3)
    fwd = quat_to_matrix(q)[:, 0]
    assert np.allclose(fwd, [math.sin(0.3), math.cos(0.3), 0.0])
    assert math.isclose(_state(q).yaw, math.pi / 2 - 0.3, abs_tol=1e-12)
    # Pitch +0.2 (nose up in ArduPilot's convention): the nose points up in ENU.
    R = quat_to_matrix(F.euler_ned_to_quat_enu(0.0, 0.2, 0.0))
    assert R[2, 0] == pytest.approx(math.sin(0.2))
    # Roll +0.1 (right wing down): the body's left axis points up.
    R = quat_to_matrix(F.euler_ned_to_quat_enu(0.1, 0.0, 0.0))
    assert R[2, 1] == pytest.approx(math.sin(0.1))
    assert R[2, 2] == pytest.approx(math.cos(0.1))


def test_attitude_round_trips_and_quaternions_agree_with_euler():
    rng = np.random.default_rng(1)
    for _ in range(50):
        r, p, y = rng.uniform(-0.6, 0.6), rng.uniform(-0.6, 0.6), rng.uniform(-math.pi, math.pi)
        q = F.euler_ned_to_quat_enu(r, p, y)
        assert np.isclose(np.linalg.norm(q), 1.0)
        r2, p2, y2 = F.quat_enu_to_euler_ned(q)
        assert np.allclose([r2, p2], [r, p]) and math.isclose(math.remainder(y2 - y, 2 * math.pi), 0, abs_tol=1e-9)
        # ATTITUDE_QUATERNION path gives the same attitude as ATTITUDE.
        q_ned = F.matrix_to_quat(euler_to_matrix(r, p, y))
        assert np.allclose(quat_to_matrix(F.quat_ned_to_enu(q_ned)), quat_to_matrix(q))
        assert np.allclose(quat_to_matrix(F.quat_enu_to_ned(q)), euler_to_matrix(r, p, y))


def test_body_rates():
    # Roll right, pitch up, yaw clockwise (all positive in FRD) -> +x, -y, -z in FLU.
    assert np.allclose(F.body_rates_frd_to_flu(0.1, 0.2, 0.3), [0.1, -0.2, -0.3])


def test_heading_frame():
    # Facing north (ENU yaw 90 deg), forward is +y and left is -x.
    assert np.allclose(F.heading_to_world([1.0, 0.0, 0.5], math.pi / 2), [0.0, 1.0, 0.5])
    assert np.allclose(F.heading_to_world([0.0, 1.0, 0.0], math.pi / 2), [-1.0, 0.0, 0.0])
    v = np.array([0.3, -1.2, 0.4])
    assert np.allclose(F.world_to_heading(F.heading_to_world(v, 2.1), 2.1), v)


def test_matrix_to_quat_all_branches():
    for R in (np.eye(3), euler_to_matrix(math.pi, 0, 0), euler_to_matrix(0, 0, math.pi),
              euler_to_matrix(0, math.pi / 2 - 1e-9, 0) @ euler_to_matrix(math.pi, 0, 0)):
        assert np.allclose(quat_to_matrix(F.matrix_to_quat(R)), R, atol=1e-7)
