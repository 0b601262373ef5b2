"""Where to stand off from a moving ball: on its line of motion, ahead of it or in its wake.

Eqs. 1-3 (Tony et al. 2020) fix the range and keep the ball centred and leave free where around
the ball the grabber stands: it stays wherever it arrived from.  Beside a ball that flies across
the basket's axis at 1-2 m/s, the run-in has to match that speed sideways to the centimetre, and
a target that slows or turns round in those seconds (a line's end: 1 m/s^2 for 2-4 s) sweeps the
ball a metre off the ring's line.  On the ball's line of motion its velocity lies along the
basket's axis, and a slow-down or a turn-round changes the range the run-in closes, not the line
the ring holds.  In the target's frame the ball is the same from either end of that line (the
drone straight above it), so of the two places the nearer is taken: the grabber circles at most a
quarter turn, and a turn-round that puts it ahead of the ball instead of behind needs none.
(The paper's moving target flew slowly along a line and was chased from behind; circling onto
the line from wherever the grabber arrived, and taking either end of it, are ours.)
"""

from __future__ import annotations

import math

import numpy as np


def course_bearing_error(v_ball_W: np.ndarray, bearing_rad: float) -> float:
    """The ball's course less our bearing to it, modulo a half turn, in [-pi/2, pi/2] (rad):
    zero in its wake and straight ahead of it, positive when the course lies anticlockwise of
    the line of sight."""
    course = math.atan2(float(v_ball_W[1]), float(v_ball_W[0]))
    return math.remainder(course - bearing_rad, math.pi)


def orbit_velocity(error_rad: float, range_m: float, gain: float, max_speed_mps: float) -> float:
    """Sideways velocity (m/s, heading frame, left positive) that turns the line of sight onto
    the ball's course.  A step to the left turns the bearing to a ball ahead clockwise, so a
    course anticlockwise of the line of sight (a positive error) is flown to the right.
    Proportional to the arc still to go (range times error), limited to ``max_speed_mps``."""
    v = -gain * range_m * error_rad
    return max(-max_speed_mps, min(max_speed_mps, v))
