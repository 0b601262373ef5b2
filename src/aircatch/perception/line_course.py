"""Where a ball flying back and forth along a line turns round next, learned from its turns.

A target on a line pattern (the paper's moving target; ``config/models.py`` ``PatternConfig``
``line``) flies its leg at a steady speed, slows at the line's end, turns round and flies back.
A grabber in its wake that starts a run-in just before the turn meets the ball coming back at
twice the closing speed and knocks it off (``max_receding_mps``), so without more it waits for
the turn, most of a leg.  The ends of the line are where the ball turned round before: each turn
seen is remembered as the furthest point along the line that the ball reached in the leg that
ended there.  Once both ends are known, the distance to the end ahead says how long the ball
will fly on; :meth:`LineCourse.distance_to_turn` gives it, or None while the ends are not both
known or the ball is not flying along the line (a figure of eight, a circle: no two fixed
turn-round points, and the course is reset).  A turn-round or a departure from the line counts
once it has lasted ``persist_s``: the world estimate's velocity swings for moments (the rod, a
track taken up again, a turn-round seen through a lagging filter), and a course that reset on
each swing never learned its ends (``moving`` trial 95: reset 17 times in 75 s).

Written here rather than taken from a library: it is a few comparisons on the world filter's
estimate per guidance step; a general pattern fit (lemniscate, circle) is issue 10's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class LineCourseParams:
    """Thresholds of the line's learning."""

    # The ball's course counts above this horizontal speed (m/s): slower, in a turn or on a
    # hover, its direction is noise.
    min_speed_mps: float = 0.5
    # The course may wander this far off the line (deg) and still be on it: the world
    # estimate's velocity swings with the rod and the frames of two UAVs.
    max_off_line_deg: float = 25.0
    # Two ends nearer than this (m) are no line: the pattern is not a back-and-forth one.
    min_length_m: float = 4.0
    # A reversal or a course off the line counts once it has lasted this long (s): a line's
    # turn-round at the pattern's 1 m/s^2 gives the other way at speed for a whole leg, a swing
    # of the estimate lasts about a second.
    persist_s: float = 1.5

    def __post_init__(self) -> None:
        if not (self.min_speed_mps > 0 and 0 < self.max_off_line_deg < 90 and self.min_length_m > 0
                and self.persist_s >= 0):
            raise ValueError(f"line course parameters out of range: {self}")


class LineCourse:
    """The line and its two ends, from the ball's estimated position and velocity (world, m
    and m/s) fed with their time (s) once per guidance step to :meth:`update`."""

    def __init__(self, params: LineCourseParams | None = None) -> None:
        self.params = params or LineCourseParams()
        self._cos_off = math.cos(math.radians(self.params.max_off_line_deg))
        self.reset()

    def reset(self) -> None:
        # The line's direction (unit, horizontal), the way the ball flies along it (+1, -1),
        # the furthest point of the current leg, and the ends reached flying each way.
        self._axis: np.ndarray | None = None
        self._sign = 0
        self._furthest: np.ndarray | None = None
        self._ends: dict[int, np.ndarray] = {}
        # Since when the course has been off the line, and flying the other way along it.
        self._off_since: float | None = None
        self._flip_since: float | None = None

    @property
    def ends(self) -> dict[int, np.ndarray]:
        """The ends known: +1 the one reached flying along the axis, -1 the other (m, (2,))."""
        return dict(self._ends)

    def update(self, t: float, p_W: np.ndarray, v_W: np.ndarray) -> None:
        h = np.asarray(v_W, float)[:2]
        p = np.asarray(p_W, float)[:2]
        speed = math.hypot(h[0], h[1])
        if self._furthest is not None and self._sign:
            if (p - self._furthest) @ self._axis * self._sign > 0.0:
                self._furthest = p
        if not speed >= self.params.min_speed_mps:
            return
        d = h / speed
        if self._axis is None:
            self._axis, self._sign, self._furthest = d, 1, p
            return
        along = float(d @ self._axis)
        if abs(along) < self._cos_off:
            if self._off_since is None:
                self._off_since = t
            if t - self._off_since >= self.params.persist_s:
                self.reset()  # not flying along the line: no line, or another one
            return
        self._off_since = None
        sign = 1 if along > 0.0 else -1
        if sign == self._sign:
            self._flip_since = None
            return
        if self._flip_since is None:
            self._flip_since = t
        if t - self._flip_since < self.params.persist_s:
            return
        self._flip_since = None
        self._ends[self._sign] = self._furthest
        self._sign, self._furthest = sign, p
        if len(self._ends) == 2:
            span = self._ends[1] - self._ends[-1]
            length = math.hypot(span[0], span[1])
            if length < self.params.min_length_m:
                self.reset()
                return
            # The line through its two ends is a steadier direction than any one velocity.
            self._axis = span / length

    def distance_to_turn(self, p_W: np.ndarray, v_W: np.ndarray) -> float | None:
        """How far (m) the ball at ``p_W`` flying at ``v_W`` has to go along the line to the end
        ahead of it, where it turns round; None unless both ends are known and it flies along
        the line, faster than ``min_speed_mps``.  Negative past the end (it is turning)."""
        if len(self._ends) < 2:
            return None
        h = np.asarray(v_W, float)[:2]
        speed = math.hypot(h[0], h[1])
        if not speed >= self.params.min_speed_mps:
            return None
        along = float(h @ self._axis) / speed
        if abs(along) < self._cos_off:
            return None
        sign = 1 if along > 0.0 else -1
        return float((self._ends[sign] - np.asarray(p_W, float)[:2]) @ self._axis * sign)
