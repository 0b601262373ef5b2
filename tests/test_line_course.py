"""The ball's line and its ends, learned from its turn-rounds (perception/line_course.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from aircatch.perception.line_course import LineCourse, LineCourseParams


def _line(t: float, length=16.0, speed=1.5, accel=1.0, heading_deg=30.0, centre=(4.0, -2.0)):
    """Position and velocity (2,) of a target flying back and forth on a line with turns of
    ``accel`` at its ends: along-line position by integrating a trapezoidal speed profile."""
    u = np.array([math.cos(math.radians(heading_deg)), math.sin(math.radians(heading_deg))])
    t_turn = 2 * speed / accel           # slow down and speed up again at an end
    d_turn = speed ** 2 / accel          # distance covered inside the turn, half each side
    t_leg = (length - d_turn) / speed    # the steady part of a leg
    period = 2 * (t_leg + t_turn)
    tau = t % period
    s, sign = -length / 2 + d_turn / 2, 1.0
    for _ in range(2):
        if tau < t_leg:
            return np.array(centre) + u * (s + sign * speed * tau), u * sign * speed
        tau -= t_leg
        s += sign * speed * t_leg
        if tau < t_turn:
            v = sign * speed - sign * accel * tau
            return np.array(centre) + u * (s + sign * speed * tau - sign * 0.5 * accel * tau ** 2), u * v
        tau -= t_turn
        s, sign = s + sign * speed * t_turn - sign * 0.5 * accel * t_turn ** 2, -sign
    raise AssertionError("unreachable")


def _feed(course, times, noise=0.0, rng=None):
    for t in times:
        p, v = _line(t)
        if noise:
            p = p + rng.normal(scale=noise, size=2)
            v = v + rng.normal(scale=noise, size=2)
        course.update(t, np.r_[p, 8.0], np.r_[v, 0.0])


def test_the_ends_are_learned_from_two_turns_and_give_the_distance_to_go():
    course = LineCourse()
    rng = np.random.default_rng(1)
    times = np.arange(0.0, 30.0, 0.05)
    # Before it has turned at both ends, nothing is promised.
    _feed(course, times[:100], 0.1, rng)
    assert course.distance_to_turn(*_line(5.0)) is None
    _feed(course, times[100:], 0.1, rng)
    ends = sorted(course.ends.values(), key=lambda e: e[0])
    u = np.array([math.cos(math.radians(30)), math.sin(math.radians(30))])
    truth = sorted([np.array([4.0, -2.0]) + u * 8.0, np.array([4.0, -2.0]) - u * 8.0], key=lambda e: e[0])
    for e, e_true in zip(ends, truth):
        assert np.linalg.norm(e - e_true) < 0.4
    # Mid-leg, the distance to go is what the line says, whichever way the ball flies.
    for t in (31.0, 33.0, 45.0):
        p, v = _line(t)
        ahead = truth[1] if v @ u > 0 else truth[0]
        assert course.distance_to_turn(p, v) == pytest.approx(float((ahead - p) @ u * np.sign(v @ u)), abs=0.5)


def test_a_figure_of_eight_or_a_circle_has_no_line():
    course = LineCourse()
    for t in np.arange(0.0, 60.0, 0.05):
        w = 2 * math.pi / 20.0
        p = np.array([10 * math.sin(w * t), 5 * math.sin(2 * w * t), 8.0])
        v = np.array([10 * w * math.cos(w * t), 10 * w * math.cos(2 * w * t), 0.0])
        course.update(t, p, v)
        assert course.distance_to_turn(p, v) is None


def test_a_ball_off_the_line_or_too_slow_gets_no_promise():
    course = LineCourse()
    _feed(course, np.arange(0.0, 40.0, 0.05))
    p, v = _line(40.0)
    assert course.distance_to_turn(p, v) is not None
    across = np.array([-v[1], v[0]])
    assert course.distance_to_turn(p, across) is None
    assert course.distance_to_turn(p, 0.1 * v / np.linalg.norm(v)) is None


def test_a_moments_swing_of_the_estimate_neither_resets_the_line_nor_ends_a_leg():
    # The world estimate's velocity swings for a second now and then (the rod, a track taken up
    # again): across the line, or the other way along it.  The ends stay as learned.
    course = LineCourse()
    times = np.arange(0.0, 40.0, 0.05)
    _feed(course, times)
    ends = course.ends
    for t in np.arange(40.0, 70.0, 0.05):
        p, v = _line(t)
        if 45.0 <= t < 46.0:
            v = np.array([-v[1], v[0]])
        elif 55.0 <= t < 56.0:
            v = -v
        course.update(t, np.r_[p, 8.0], np.r_[v, 0.0])
        if np.linalg.norm(_line(t)[1]) >= course.params.min_speed_mps:
            assert course.distance_to_turn(*_line(t)) is not None
    for k, e in ends.items():
        assert np.linalg.norm(course.ends[k] - e) < 0.4


def test_a_course_that_leaves_the_line_for_good_is_no_line():
    course = LineCourse()
    _feed(course, np.arange(0.0, 40.0, 0.05))
    p, v = _line(40.0)
    for t in np.arange(40.0, 42.0, 0.05):
        course.update(t, np.r_[p, 8.0], np.r_[-v[1], v[0], 0.0])
    assert course.distance_to_turn(p, v) is None and not course.ends


def test_bad_parameters_are_refused():
    with pytest.raises(ValueError, match="line course"):
        LineCourseParams(max_off_line_deg=95.0)
    with pytest.raises(ValueError, match="line course"):
        LineCourseParams(persist_s=-1.0)
