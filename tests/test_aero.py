"""Drag loads: the quadratic drag laws of the airframes, the ball and the rod, read from a state
laid out as MuJoCo's and written where the world applies them."""

import math

import numpy as np
import pytest

from aircatch.geometry.rotations import euler_to_matrix, matrix_to_quat
from aircatch.world.aero import AirLoads, rod_drag_constant, sphere_drag_constant

# Bodies: 0 world, 1 airframe, 2 ball, 3 rod.  qpos: airframe (7) then ball (7); qvel: 6 + 6.
FRAME_C = (0.10, 0.20, 0.40)


def _loads(q_frame, v_frame, v_ball, rod_axis):
    qpos = np.zeros(14)
    qpos[3:7] = q_frame
    qpos[10] = 1.0
    qvel = np.zeros(12)
    qvel[0:3] = v_frame
    qvel[6:9] = v_ball
    xmat = np.tile(np.eye(3).ravel(), (4, 1))
    # Any rotation whose third column is the rod's axis.
    z = np.asarray(rod_axis, float) / np.linalg.norm(rod_axis)
    x = np.cross([0.0, 1.0, 0.0], z) if abs(z[1]) < 0.9 else np.cross([1.0, 0.0, 0.0], z)
    x /= np.linalg.norm(x)
    xmat[3] = np.column_stack([x, np.cross(z, x), z]).ravel()
    drag = np.zeros((4, 6))
    loads = AirLoads(qpos, qvel, xmat, drag, np.array([0], np.intc), np.array([0], np.intc),
                     np.array([1], np.intc), np.array([FRAME_C]), 6, 2, sphere_drag_constant(0.5, 0.18),
                     3, rod_drag_constant(1.2, 0.01, 1.5))
    return loads, qvel, drag


def test_ball_drag_opposes_the_air_relative_velocity_with_its_square():
    loads, _, drag = _loads((1, 0, 0, 0), (0, 0, 0), (3.0, 0.0, 4.0), (0, 0, 1))
    air = np.array([[1.0, 0.0, 0.0]])
    loads.apply(air, np.zeros(6))
    rel = np.array([2.0, 0.0, 4.0])
    k = 0.5 * 1.225 * 0.5 * math.pi * 0.18 ** 2 / 4
    np.testing.assert_allclose(drag[2, :3], -k * np.linalg.norm(rel) * rel, rtol=1e-12)


def test_airframe_drag_uses_the_body_axes_coefficients():
    R = euler_to_matrix(0.0, 0.0, math.pi / 2)  # body x along world y
    loads, _, drag = _loads(matrix_to_quat(R), (0.0, 2.0, 0.0), (0, 0, 0), (0, 0, 1))
    loads.apply(np.zeros((1, 3)), np.zeros(6))
    # Moving along its own x at 2 m/s: F_B = -c_x |v| v along body x, i.e. world -y.
    np.testing.assert_allclose(drag[1, :3], [0.0, -FRAME_C[0] * 4.0, 0.0], atol=1e-12)
    loads2, _, drag2 = _loads(matrix_to_quat(R), (2.0, 0.0, 0.0), (0, 0, 0), (0, 0, 1))
    loads2.apply(np.zeros((1, 3)), np.zeros(6))
    # Along world x is its body -y: the y coefficient, twice as large.
    np.testing.assert_allclose(drag2[1, :3], [-FRAME_C[1] * 4.0, 0.0, 0.0], atol=1e-12)


def test_rod_feels_only_the_cross_flow():
    loads, _, drag = _loads((1, 0, 0, 0), (0, 0, 0), (0, 0, 0), (0.0, 0.0, 1.0))
    rod_vel = np.array([0, 0, 0, 0.0, 0.0, 5.0])  # angular, then linear: along its axis
    loads.apply(np.zeros((1, 3)), rod_vel)
    np.testing.assert_allclose(drag[3, :3], 0.0, atol=1e-15)
    rod_vel[3:] = (3.0, 0.0, 5.0)
    loads.apply(np.zeros((1, 3)), rod_vel)
    k = 0.5 * 1.225 * 1.2 * 0.01 * 1.5
    np.testing.assert_allclose(drag[3, :3], [-k * 9.0, 0.0, 0.0], rtol=1e-12)


def test_turbulence_inputs_floor_the_altitude_and_measure_speed_against_the_mean_wind():
    loads, qvel, _ = _loads((1, 0, 0, 0), (4.0, 3.0, 0.0), (0, 0, 0), (0, 0, 1))
    alt, speed = np.empty(1), np.empty(1)
    loads.turbulence_inputs(np.array([1.0, -1.0, 0.0]), alt, speed)
    assert alt[0] == 0.5  # the frame sits at z = 0
    assert speed[0] == pytest.approx(5.0)
