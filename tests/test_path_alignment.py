"""Standing off on a moving ball's line of motion: the course-to-bearing error, and the circling
that it drives, flown kinematically around a ball on a straight course.  From beside the ball the
grabber reaches the nearer end of the line (its wake or ahead of it) and stays at the stand-off;
in wind it keeps the rod's lean inside the ring's slot, on the ball's line where it can."""

import math

import numpy as np
import pytest

from aircatch.guidance.path_alignment import (Window, air_past_ball_window, course_bearing_error, intersect, lean_window,
                                              orbit_velocity, rod_lean, standoff_error)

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


def _window(v_ball, wind, half_deg) -> Window:
    into = math.atan2(v_ball[1] - wind[1], v_ball[0] - wind[0])
    return Window(into, math.radians(half_deg))


def _circle(start_bearing_deg: float, seconds: float = 20.0, dt: float = 0.05, wind=None, half_window_deg=180.0):
    """A grabber at the stand-off from a ball flying +x at 1.5 m/s, starting at the given
    bearing to the ball; the ball's velocity fed forward, range held by P along the line of
    sight, the circling across it (onto the ball's line, or with ``wind`` into the window).
    Returns the final bearing (deg) and range (m)."""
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
        v3 = np.array([*v_ball, 0.0])
        err = course_bearing_error(v3, bearing) if wind is None else \
            standoff_error(v3, bearing, _window(v3, wind, half_window_deg), 0.4)
        lateral = orbit_velocity(err, r, ORBIT_GAIN, ORBIT_MAX)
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


def test_the_rod_leans_with_the_square_of_the_air_speed_and_the_window_narrows():
    ref = math.radians(30.0)
    assert rod_lean(6.0, 6.0, ref) == pytest.approx(ref)
    assert math.tan(rod_lean(3.0, 6.0, ref)) == pytest.approx(math.tan(ref) / 4)
    # A rod leaning no more than the slot allows fits it from anywhere.
    assert lean_window(math.radians(10.0), math.radians(12.5), 0.0).half_rad == math.pi
    half = lean_window(ref, math.radians(12.5), 0.0).half_rad
    # At the window's edge the rod stands exactly at the limit in the ring's plane.
    assert math.degrees(math.atan(math.tan(ref) * math.sin(half))) == pytest.approx(12.5)
    assert lean_window(math.radians(60.0), math.radians(12.5), 0.0).half_rad < half
    # Air moving south at 6 m/s past a still ball: the window faces north, into it.
    w = air_past_ball_window(np.zeros(3), np.array([0.0, -6.0, 0.0]), math.radians(12.5), 6.0, ref)
    assert w.centre_rad == pytest.approx(math.pi / 2) and w.half_rad == pytest.approx(half)


def test_windows_intersect_where_they_overlap():
    a, b = Window(0.0, math.radians(30.0)), Window(math.radians(40.0), math.radians(20.0))
    both = intersect(a, b)
    assert math.degrees(both.centre_rad) == pytest.approx(25.0) and math.degrees(both.half_rad) == pytest.approx(5.0)
    # Across the +-180 deg seam too.
    seam = intersect(Window(math.radians(170.0), math.radians(20.0)), Window(math.radians(-170.0), math.radians(20.0)))
    assert abs(math.remainder(seam.centre_rad - math.pi, 2 * math.pi)) < 1e-9
    assert math.degrees(seam.half_rad) == pytest.approx(10.0)
    assert intersect(a, Window(math.radians(90.0), math.radians(20.0))) is None
    assert intersect(Window(0.0, math.pi), b) == b


BALL_EAST = np.array([1.5, 0.0, 0.0])


@pytest.mark.parametrize("wind, bearing_deg, half_deg, turn_deg", [
    ((0.0, 0.0, 0.0), 30.0, 180.0, -30.0),     # calm, full window: onto the nearer end, the wake
    ((0.0, 0.0, 0.0), 150.0, 180.0, 30.0),     # ... or ahead of the ball
    ((-6.0, 0.0, 0.0), 150.0, 25.0, -150.0),   # air moving west: the wake, facing into the air
    ((6.0, 0.0, 0.0), 30.0, 25.0, 150.0),      # air moving east: ahead of the ball, facing it
    # Air moving south past a ball flying east: into the air is 76 deg; neither end of the line
    # is in the window, so its edge towards the end the ball comes from (180 deg): 101 deg.
    ((0.0, -6.0, 0.0), 0.0, 25.0, math.degrees(math.atan2(6.0, 1.5)) + 25.0),
])
def test_the_standoff_keeps_to_the_window_and_the_line_where_it_can(wind, bearing_deg, half_deg, turn_deg):
    err = standoff_error(BALL_EAST, math.radians(bearing_deg), _window(BALL_EAST, wind, half_deg), 0.4)
    assert math.remainder(math.degrees(err) - turn_deg, 360.0) == pytest.approx(0.0, abs=1e-6)


def test_a_still_ball_in_wind_is_approached_from_the_nearer_edge_of_the_window():
    still = np.zeros(3)
    # Air moving south: into it is 90 deg; from 0 deg the window's nearer edge (65 deg) is the goal.
    north = Window(math.pi / 2, math.radians(25.0))
    err = standoff_error(still, 0.0, north, 0.4)
    assert math.degrees(err) == pytest.approx(65.0)
    assert standoff_error(still, math.radians(80.0), north, 0.4) == 0.0
    assert standoff_error(still, 0.0, Window(0.0, math.pi), 0.4) is None


@pytest.mark.parametrize("start_deg", [0.0, 90.0, 170.0, -100.0])
def test_in_wind_circling_reaches_the_window_edge_ahead_of_the_ball_from_anywhere(start_deg):
    # Air moving south at 6 m/s past a ball flying east at 1.5, a 25 deg window: the grabber
    # ends 25 deg round from facing into the air, on the side the ball comes towards.
    bearing, r = _circle(start_deg, seconds=40.0, wind=(0.0, -6.0, 0.0), half_window_deg=25.0)
    into = math.degrees(math.atan2(6.0, 1.5))
    assert math.remainder(bearing - (into + 25.0), 360.0) == pytest.approx(0.0, abs=2.0)
    assert r == pytest.approx(STANDOFF_M, abs=0.1)
