"""Rotations between the project's frames (quaternions are (w, x, y, z), Hamilton convention).

Written with numpy rather than scipy.spatial.transform because the autopilot calls these at its
loop rate on single 3-vectors, where scipy's object overhead costs more than the arithmetic.
"""

from __future__ import annotations

import math

import numpy as np

# Camera axes (x right, y down, z forward) expressed in the body FLU frame for a camera whose
# optical axis is body x: columns are the camera axes in body coordinates.
R_BC_FORWARD = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrix R (3, 3) of a unit quaternion q = (w, x, y, z)."""
    return np.array(quat_to_rows(q)).reshape(3, 3)


def camera_rotation(pitch_up_deg: float) -> np.ndarray:
    """OpenCV camera axes in the mount frame for an optical axis along mount x pitched up."""
    return euler_to_matrix(0.0, -np.radians(pitch_up_deg), 0.0) @ R_BC_FORWARD


def camera_in_body(pitch_up_deg: float, on_end_effector: bool, basket_tilt_deg: float = 0.0) -> np.ndarray:
    """R_BC of a camera: on the body, or inside the basket whose axis is pitched up by the
    basket's tilt."""
    R = camera_rotation(pitch_up_deg)
    if on_end_effector:
        R = euler_to_matrix(0.0, -np.radians(basket_tilt_deg), 0.0) @ R
    return R


def level_rotation(R_WC: np.ndarray) -> np.ndarray:
    """Axes of a virtual camera at the same place looking the same way horizontally but level
    (no pitch, no roll): the frame in which image errors do not move with the vehicle's tilt.

    On floats: perception calls it on every frame.  The products and sums are numpy's (norm
    and cross product of 3-vectors), zeros included, so the bits are theirs.
    """
    f0, f1, f2 = float(R_WC[0, 2]), float(R_WC[1, 2]), 0.0
    n = math.sqrt(f0 * f0 + f1 * f1 + f2 * f2)
    if n < 1e-6:
        # Looking straight up or down: keep the camera's own x as "right".
        f0, f1, f2 = _cross_z(float(R_WC[0, 0]), float(R_WC[1, 0]), float(R_WC[2, 0]))
        n = math.sqrt(f0 * f0 + f1 * f1 + f2 * f2)
    f0, f1, f2 = f0 / n, f1 / n, f2 / n
    x0, x1, x2 = _cross_z(f0, f1, f2)
    # y = f x x
    y0, y1, y2 = f1 * x2 - f2 * x1, f2 * x0 - f0 * x2, f0 * x1 - f1 * x0
    return np.array([[x0, y0, f0], [x1, y1, f1], [x2, y2, f2]])


def _cross_z(a0: float, a1: float, a2: float) -> tuple[float, float, float]:
    """a x (0, 0, 1), written out as the general cross product."""
    return a1 * 1.0 - a2 * 0.0, a2 * 0.0 - a0 * 1.0, a0 * 0.0 - a1 * 0.0


def quat_to_rows(q) -> tuple[float, ...]:
    """R of a unit quaternion as a row-major 9-tuple of floats: the fast path for loops that
    run per control tick on single vehicles."""
    w, x, y, z = q
    return (1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
            2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
            2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y))


def yaw_to_quat(yaw: float) -> np.ndarray:
    """Quaternion of a pure rotation by ``yaw`` (rad) about world z."""
    return np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])


def euler_to_matrix(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """R = Rz(yaw) Ry(pitch) Rx(roll), the aerospace ZYX convention."""
    cr, sr, cp, sp, cy, sy = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch), np.cos(yaw), np.sin(yaw)
    return np.array([
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ])


def matrix_to_euler(R: np.ndarray) -> tuple[float, float, float]:
    """(roll, pitch, yaw) of R in the ZYX convention."""
    pitch = float(np.arcsin(np.clip(-R[2, 0], -1.0, 1.0)))
    roll = float(np.arctan2(R[2, 1], R[2, 2]))
    yaw = float(np.arctan2(R[1, 0], R[0, 0]))
    return roll, pitch, yaw


def wrap_angle(a: float) -> float:
    """Angle wrapped to [-pi, pi)."""
    return float((a + math.pi) % _TWO_PI - math.pi)


_TWO_PI = 2 * math.pi


def matrix_to_quat(R: np.ndarray) -> np.ndarray:
    """(w, x, y, z) of a rotation matrix (Shepperd's method)."""
    t = float(np.trace(R))
    if t > 0:
        s = math.sqrt(t + 1.0) * 2
        q = [0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s]
    else:
        i = int(np.argmax(np.diag(R)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = math.sqrt(max(1.0 + R[i, i] - R[j, j] - R[k, k], 1e-12)) * 2
        q = [0.0, 0.0, 0.0, 0.0]
        q[0] = (R[k, j] - R[j, k]) / s
        q[1 + i] = 0.25 * s
        q[1 + j] = (R[j, i] + R[i, j]) / s
        q[1 + k] = (R[k, i] + R[i, k]) / s
    q = np.array(q)
    return q / np.linalg.norm(q)
