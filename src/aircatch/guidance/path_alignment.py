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

In wind the rod leans: the air moving past the ball (the wind less the ball's velocity) pushes
it downwind of the drone, about 30 deg at 6 m/s (its drag and the rod's against their weights,
growing with the square of the air's speed).  A rod leaning across the basket's axis meets the
ring's rim beside the slot along its top, and one leaning back over the grabber meets the claws
before the ball is in: the ring pulls the ball off and the freed rod swings into the propellers
(collaborative_windy: 21 of 200 trials).  Seen along the basket's axis at an angle d to the
direction the rod leans away in, a rod leaning by L stands atan(tan L sin d) off vertical in the
ring's plane; that must stay inside the slot (less a margin for its swing), which leaves a window
of line-of-sight directions round "into the air" (:func:`lean_window`).  The air past the ball
changes with the ball's own velocity, and a target on a line turns round every 8-16 s: the
window taken is the one that serves both legs (for the ball's velocity and its reverse) where
they overlap, so a turn-round does not send the grabber circling 50 deg round the ball each time.
Inside it the ball's line is still preferred: its nearer end if it lies in the window, else the
window's edge nearest the end the ball comes towards us from.  Not straight into the air: with the ball flying across
the wind that puts the grabber partly in its wake on both legs of its line, where no run-in starts
(the ball recedes from the ring: 15 of 100 windy trials timed out so).  (Ours: the paper names
wind at the terminal phase among its failures and says no more.)
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np


def course_bearing_error(v_ball_W: np.ndarray, bearing_rad: float) -> float:
    """The ball's course less our bearing to it, modulo a half turn, in [-pi/2, pi/2] (rad):
    zero in its wake and straight ahead of it, positive when the course lies anticlockwise of
    the line of sight."""
    course = math.atan2(float(v_ball_W[1]), float(v_ball_W[0]))
    return math.remainder(course - bearing_rad, math.pi)


class Window(NamedTuple):
    """Line-of-sight directions (bearings from us to the ball) within ``half_rad`` of
    ``centre_rad``; a half-width of pi is every direction."""

    centre_rad: float
    half_rad: float

    def contains(self, a: float) -> bool:
        return abs(math.remainder(a - self.centre_rad, 2 * math.pi)) <= self.half_rad

    def clamp(self, a: float) -> float:
        off = math.remainder(a - self.centre_rad, 2 * math.pi)
        return self.centre_rad + max(-self.half_rad, min(self.half_rad, off))


def rod_lean(air_speed_mps: float, ref_speed_mps: float, ref_lean_rad: float) -> float:
    """The rod's lean from vertical (rad) in air moving past the ball at ``air_speed_mps``, from
    its lean at a reference speed: the drag on ball and rod grows with the square of the speed
    against their constant weights, so tan(lean) does."""
    return math.atan(math.tan(ref_lean_rad) * (air_speed_mps / ref_speed_mps) ** 2)


def lean_window(lean_rad: float, max_across_rad: float, into_rad: float) -> Window:
    """The line-of-sight directions, round ``into_rad`` (facing into the air past the ball), from
    which a rod leaning by ``lean_rad`` stands at most ``max_across_rad`` off vertical in the
    ring's plane: a half-width of asin(tan max / tan lean), or every direction for a rod that
    leans no further than that anyway."""
    t = math.tan(lean_rad)
    half = math.pi if t <= math.tan(max_across_rad) else math.asin(math.tan(max_across_rad) / t)
    return Window(into_rad, half)


def air_past_ball_window(v_ball_W: np.ndarray, wind_W: np.ndarray, max_across_rad: float, ref_speed_mps: float,
                         ref_lean_rad: float) -> Window:
    """:func:`lean_window` for a ball flying at ``v_ball_W`` in ``wind_W`` (m/s, world)."""
    ax, ay = float(wind_W[0] - v_ball_W[0]), float(wind_W[1] - v_ball_W[1])
    lean = rod_lean(math.hypot(ax, ay), ref_speed_mps, ref_lean_rad)
    return lean_window(lean, max_across_rad, math.atan2(-ay, -ax))


def intersect(a: Window, b: Window) -> Window | None:
    """The directions in both windows (each narrower than a half turn, or whole), or None."""
    if a.half_rad >= math.pi:
        return b
    if b.half_rad >= math.pi:
        return a
    d = math.remainder(b.centre_rad - a.centre_rad, 2 * math.pi)
    lo, hi = max(-a.half_rad, d - b.half_rad), min(a.half_rad, d + b.half_rad)
    if lo > hi:
        return None
    return Window(a.centre_rad + (lo + hi) / 2, (hi - lo) / 2)


def standoff_error(v_ball_W: np.ndarray, bearing_rad: float, window: Window, min_speed_mps: float) -> float | None:
    """How far round the ball (rad, [-pi, pi], the sign of :func:`course_bearing_error`) our line
    of sight ``bearing_rad`` still has to turn: into ``window``, onto the ball's line where the
    window allows (module docstring).  None where nothing constrains it: a whole window and a ball
    slower than ``min_speed_mps``."""
    moving = math.hypot(float(v_ball_W[0]), float(v_ball_W[1])) >= min_speed_mps
    if not moving:
        if window.half_rad >= math.pi:
            return None
        return math.remainder(window.clamp(bearing_rad) - bearing_rad, 2 * math.pi)
    course = math.atan2(float(v_ball_W[1]), float(v_ball_W[0]))
    ends = [a for a in (course, course + math.pi) if window.contains(a)]
    if ends:
        goal = min(ends, key=lambda a: abs(math.remainder(a - bearing_rad, 2 * math.pi)))
    else:
        # Ahead of the ball (it comes our way, course + pi), as far round as the window allows.
        goal = window.clamp(course + math.pi)
    return math.remainder(goal - bearing_rad, 2 * math.pi)


def orbit_velocity(error_rad: float, range_m: float, gain: float, max_speed_mps: float) -> float:
    """Sideways velocity (m/s, heading frame, left positive) that turns the line of sight onto
    the ball's course.  A step to the left turns the bearing to a ball ahead clockwise, so a
    course anticlockwise of the line of sight (a positive error) is flown to the right.
    Proportional to the arc still to go (range times error), limited to ``max_speed_mps``."""
    v = -gain * range_m * error_rad
    return max(-max_speed_mps, min(max_speed_mps, v))
