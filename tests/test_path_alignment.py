"""Standing off on a moving ball's line of motion: the course-to-bearing error, and the circling
that it drives, flown kinematically around a ball on a straight course.  From beside the ball the
grabber reaches the nearer end of the line (its wake or ahead of it) and stays at the stand-off."""

import math

import numpy as np
import pytest

from aircatch.guidance.path_alignment import course_bearing_error, orbit_velocity

STANDOFF_M, RANGE_GAIN, ORBIT_GAIN, ORBIT_MAX = 3.5, 0.6, 0.6, 1.5


@pytest.mark.parametrize("bearing_deg, expected_deg", [
    (0.0, 0.0),      # in the wake
    (180.0, 0.0),    # straight ahead of it
    (-30.0, 30.0),   # course anticlockwise of the line of sight
    (150.0, 30.0),   # the same line, from ahead
    (90.0, -90.0),   # beside it: a quarter turn either way
])
def test_course_bearing_error_is_taken_modulo_a_half_turn(bearing_deg, expected_deg):
    v_ball = np.array([1.5, 0.0, 0.0])
    err = course_bearing_error(v_ball, math.radians(bearing_deg))
    assert abs(math.degrees(err)) == pytest.approx(abs(expected_deg), abs=1e-9)
    if abs(expected_deg) < 90.0:
        assert math.degrees(err) == pytest.approx(expected_deg, abs=1e-9)


def _circle(start_bearing_deg: float, seconds: float = 20.0, dt: float = 0.05):
    """A grabber at the stand-off from a ball flying +x at 1.5 m/s, starting at the given
    bearing to the ball; the ball's velocity fed forward, range held by P along the line of
    sight, the circling across it.  Returns the final bearing (deg) and range (m)."""
    v_ball = np.array([1.5, 0.0])
    ball = np.zeros(2)
    b0 = math.radians(start_bearing_deg)
    p = ball - STANDOFF_M * np.array([math.cos(b0), math.sin(b0)])
    for _ in range(round(seconds / dt)):
        d = ball - p
        r = float(np.hypot(*d))
        los = d / r
        left = np.array([-los[1], los[0]])
        bearing = math.atan2(d[1], d[0])
        lateral = orbit_velocity(course_bearing_error(np.array([*v_ball, 0.0]), bearing), r,
                                 ORBIT_GAIN, ORBIT_MAX)
        v = v_ball + RANGE_GAIN * (r - STANDOFF_M) * los + lateral * left
        p = p + v * dt
        ball = ball + v_ball * dt
    d = ball - p
    return math.degrees(math.atan2(d[1], d[0])), float(np.hypot(*d))


@pytest.mark.parametrize("start_deg, end_deg", [(60.0, 0.0), (-60.0, 0.0), (120.0, 180.0), (-120.0, -180.0)])
def test_circling_reaches_the_nearer_end_of_the_line_at_the_standoff(start_deg, end_deg):
    bearing, r = _circle(start_deg)
    assert math.remainder(bearing - end_deg, 360.0) == pytest.approx(0.0, abs=2.0)
    assert r == pytest.approx(STANDOFF_M, abs=0.1)


def test_circling_speed_is_limited():
    assert orbit_velocity(math.pi / 2, 3.5, ORBIT_GAIN, ORBIT_MAX) == -ORBIT_MAX
    assert orbit_velocity(-math.pi / 2, 3.5, ORBIT_GAIN, ORBIT_MAX) == ORBIT_MAX
    assert orbit_velocity(0.0, 3.5, ORBIT_GAIN, ORBIT_MAX) == 0.0
