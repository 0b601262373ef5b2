"""Frame conversions between aircatch's conventions and MAVLink/ArduPilot's.  NED and FRD exist
only here and in the MAVLink bridge (DESIGN.md, conventions).

aircatch                                   MAVLink / ArduPilot
-----------------------------------------  -------------------------------------------------
world ``W``: ENU (x east, y north, z up)   local: NED (x north, y east, z down), origin the EKF
                                           origin
body ``B``: FLU (x forward, y left, z up)  body: FRD (x forward, y right, z down)
heading frame: FLU with roll and pitch     MAV_FRAME_BODY_OFFSET_NED velocities: forward,
removed (``BodyVelocityCommand.v_B``)      right, down with roll and pitch removed
yaw: from world x (east), counter-         yaw: from north, clockwise seen from above
clockwise seen from above
yaw rate: counter-clockwise positive       yaw rate: clockwise positive (``yaw_rate`` of
                                           SET_POSITION_TARGET_LOCAL_NED, ATTITUDE.yawspeed)
quaternion (w, x, y, z): body FLU -> ENU   ATTITUDE_QUATERNION (q1..q4 = w, x, y, z):
                                           body FRD -> NED

All conversions are their own inverses except the yaw (``yaw_ned = pi/2 - yaw_enu`` is one too,
up to wrapping) and the attitude, which has a function each way.
"""

from __future__ import annotations

import math

import numpy as np

from aircatch.geometry.rotations import euler_to_matrix, matrix_to_euler, quat_to_matrix, wrap_angle

# Vector coordinates NED -> ENU (and back): swap x and y, negate z.  Symmetric and orthogonal,
# so it is its own inverse.
T_ENU_NED = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
# Body coordinates FRD -> FLU (and back): negate y and z.
T_FLU_FRD = np.diag([1.0, -1.0, -1.0])


def ned_to_enu(v_ned) -> np.ndarray:
    """(3,) or (N, 3) NED coordinates -> ENU: (n, e, d) -> (e, n, -d)."""
    v = np.asarray(v_ned, float)
    return np.stack([v[..., 1], v[..., 0], -v[..., 2]], axis=-1)


def enu_to_ned(v_enu) -> np.ndarray:
    """(3,) or (N, 3) ENU coordinates -> NED: (e, n, u) -> (n, e, -u)."""
    return ned_to_enu(v_enu)


def frd_to_flu(v_frd) -> np.ndarray:
    """Body (or heading-frame) FRD coordinates -> FLU: (f, r, d) -> (f, -r, -d)."""
    v = np.asarray(v_frd, float)
    return np.stack([v[..., 0], -v[..., 1], -v[..., 2]], axis=-1)


def flu_to_frd(v_flu) -> np.ndarray:
    """Body (or heading-frame) FLU coordinates -> FRD: (f, l, u) -> (f, -l, -u)."""
    return frd_to_flu(v_flu)


def yaw_rate_enu_to_ned(rate_ccw: float) -> float:
    """Yaw rate (rad/s) counter-clockwise positive (ENU, about up) -> clockwise positive (NED,
    about down)."""
    return -float(rate_ccw)


def yaw_rate_ned_to_enu(rate_cw: float) -> float:
    """Yaw rate (rad/s) clockwise positive (NED) -> counter-clockwise positive (ENU)."""
    return -float(rate_cw)


def yaw_enu_to_ned(yaw_enu: float) -> float:
    """Heading (rad) from east counter-clockwise -> from north clockwise, wrapped to [-pi, pi)."""
    return wrap_angle(math.pi / 2 - float(yaw_enu))


def yaw_ned_to_enu(yaw_ned: float) -> float:
    """Heading (rad) from north clockwise -> from east counter-clockwise, wrapped to [-pi, pi)."""
    return wrap_angle(math.pi / 2 - float(yaw_ned))


def rotation_ned_frd_to_enu_flu(R_NED_FRD: np.ndarray) -> np.ndarray:
    """Attitude matrix (3, 3) body FRD -> NED  ->  body FLU -> ENU:
    R_ENU_FLU = T_ENU_NED R_NED_FRD T_FRD_FLU."""
    return T_ENU_NED @ np.asarray(R_NED_FRD, float) @ T_FLU_FRD


def rotation_enu_flu_to_ned_frd(R_ENU_FLU: np.ndarray) -> np.ndarray:
    """Inverse of :func:`rotation_ned_frd_to_enu_flu`."""
    return T_ENU_NED @ np.asarray(R_ENU_FLU, float) @ T_FLU_FRD


def matrix_to_quat(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z), w >= 0, of a rotation matrix (Shepperd's method)."""
    R = np.asarray(R, float)
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    if tr > 0:
        s = 2.0 * math.sqrt(1.0 + tr)
        q = np.array([0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s])
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        q = np.array([(R[2, 1] - R[1, 2]) / s, 0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s])
    elif R[1, 1] > R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2])
        q = np.array([(R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s])
    else:
        s = 2.0 * math.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1])
        q = np.array([(R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s])
    q /= np.linalg.norm(q)
    return -q if q[0] < 0 else q


def euler_ned_to_quat_enu(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """ArduPilot's ATTITUDE (roll, pitch, yaw in rad; ZYX Euler angles of body FRD in NED) ->
    aircatch's ``q_WB`` (w, x, y, z), body FLU -> world ENU."""
    return matrix_to_quat(rotation_ned_frd_to_enu_flu(euler_to_matrix(roll, pitch, yaw)))


def quat_enu_to_euler_ned(q_WB) -> tuple[float, float, float]:
    """aircatch's ``q_WB`` -> (roll, pitch, yaw) (rad) as ATTITUDE reports them."""
    return matrix_to_euler(rotation_enu_flu_to_ned_frd(quat_to_matrix(np.asarray(q_WB, float))))


def quat_ned_to_enu(q_NED_FRD) -> np.ndarray:
    """ATTITUDE_QUATERNION's (q1, q2, q3, q4) = (w, x, y, z), FRD -> NED  ->  aircatch's q_WB."""
    return matrix_to_quat(rotation_ned_frd_to_enu_flu(quat_to_matrix(np.asarray(q_NED_FRD, float))))


def quat_enu_to_ned(q_WB) -> np.ndarray:
    """aircatch's q_WB -> ATTITUDE_QUATERNION's (w, x, y, z), FRD -> NED."""
    return matrix_to_quat(rotation_enu_flu_to_ned_frd(quat_to_matrix(np.asarray(q_WB, float))))


def body_rates_frd_to_flu(p: float, q: float, r: float) -> np.ndarray:
    """ATTITUDE's (rollspeed, pitchspeed, yawspeed) (rad/s, FRD) -> ``omega_B`` (rad/s, FLU)."""
    return frd_to_flu((p, q, r))


def heading_to_world(v_H, yaw_enu: float) -> np.ndarray:
    """Heading-frame (forward, left, up) vector -> world ENU, rotating by the heading only."""
    c, s = math.cos(yaw_enu), math.sin(yaw_enu)
    f, l, u = (float(x) for x in v_H)
    return np.array([c * f - s * l, s * f + c * l, u])


def world_to_heading(v_W, yaw_enu: float) -> np.ndarray:
    """World ENU vector -> heading frame (forward, left, up)."""
    c, s = math.cos(yaw_enu), math.sin(yaw_enu)
    x, y, z = (float(a) for a in v_W)
    return np.array([c * x + s * y, -s * x + c * y, z])
