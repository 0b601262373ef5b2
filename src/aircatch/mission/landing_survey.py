"""A look at a landing spot's footprint with the downward rangefinder before the descent.

The rangefinder sees the one point under the vehicle's centre.  A UAV stopped beside a roof or a
box sees the ground, and its legs, propellers or basket come down on the object's edge
(collaborative_decoys: the grabber on the red roof's edge in 4 of 200 trials, its propeller
against the building's wall in one).  So before LAND the vehicle flies out to the footprint's
radius, once round the spot and back, and an object the rangefinder sees on the way rules the
spot out: the landing's way out then moves clear of where it was seen and looks again.

Why by hand: no library flies a rangefinder survey for a multirotor; the path is a circle.
"""

from __future__ import annotations

import math

import numpy as np

from aircatch.config.models import LandingCheckConfig

# How hard the survey's velocity pulls the vehicle back onto the path (1/s): the path's own
# velocity leads, and the estimate's drift over the few seconds of the survey is centimetres.
_PATH_GAIN_1PS = 1.0
# The survey's points are reached, and it ends, stopped within this (m) of them; at the latest
# this long (s) after its path would take at full speed: LAND comes down where the vehicle stops.
_CENTRE_REACHED_M = 0.15
_SETTLE_S = 5.0
# Share of the acceleration the circle's turning takes at the survey's speed: the rest keeps the
# vehicle on it (all of it spirals out, a command that cannot turn any faster).
_CENTRIPETAL_SHARE = 0.5
# The survey's legs: out to the circle, round it, back to the centre.
_OUT, _ROUND, _BACK = "out", "round", "back"


class LandingSurvey:
    """One survey of the footprint round ``centre_W`` (m, world, estimated), started at ``t0``
    heading out along ``yaw`` (rad); :meth:`velocity` gives the level velocity to fly and
    :meth:`note` takes the rangefinder's verdict at each step; ``v0_W`` is the velocity the
    vehicle flies as it begins (m/s, world).

    The vehicle's acceleration stays within ``accel_mps2`` (the grabber carries the ball in
    its basket at the egress's gentle braking): it goes out to the circle and back on the
    braking curve sqrt(a d), gathers speed round the circle at a and keeps it at most
    sqrt(a r / 2), and the command changes by at most a dt per step of ``dt`` s."""

    def __init__(self, cfg: LandingCheckConfig, centre_W: np.ndarray, yaw: float, t0: float,
                 accel_mps2: float, dt: float, v0_W: np.ndarray) -> None:
        self.centre = np.array([centre_W[0], centre_W[1], 0.0])
        self.yaw = yaw
        self.t0 = t0
        self.radius = cfg.survey_radius_m
        self.speed = min(cfg.survey_speed_mps, math.sqrt(_CENTRIPETAL_SHARE * accel_mps2 * self.radius))
        self._accel = accel_mps2
        self._dt = dt
        self._step = accel_mps2 * dt
        # The command, from the velocity the vehicle flies as the survey begins.
        self._cmd = np.array([v0_W[0], v0_W[1], 0.0])
        self._phase = _OUT
        # Arc flown round the circle (m) and the speed along it (m/s).
        self._arc = 0.0
        self._arc_speed = 0.0
        # The latest time the survey may end (s): its path at full speed, with time to settle.
        path_m = 2.0 * self.radius + 2.0 * math.pi * self.radius
        self.deadline = t0 + path_m / self.speed + 2.0 * self.speed / accel_mps2 + _SETTLE_S
        # Where the rangefinder saw something standing on the ground (m, world).
        self.objects: list[np.ndarray] = []

    def _towards(self, goal: np.ndarray, p: np.ndarray) -> np.ndarray | None:
        """Velocity to ``goal`` on the braking curve, zero within reach; None once stopped there."""
        e = goal - p
        d = float(np.linalg.norm(e))
        if d < _CENTRE_REACHED_M:
            return None if not np.any(self._cmd) else np.zeros(3)
        return e / d * min(self.speed, math.sqrt(self._accel * d))

    def velocity(self, t: float, p_W: np.ndarray) -> np.ndarray | None:
        """The level world velocity (m/s) that flies the path: out along the heading to the
        circle, once round it counter-clockwise (cut short where something is seen) and back to
        the centre; None once stopped there (or at the deadline)."""
        if t >= self.deadline:
            return None
        p = np.array([p_W[0], p_W[1], 0.0])
        r = self.radius
        if self.objects and self._phase != _BACK:
            # Something seen: straight back over the centre, ground known to be clear, from
            # where the way out can tell which side the object is on.
            self._phase = _BACK
        want = None
        if self._phase == _OUT:
            want = self._towards(self.centre + r * np.array([math.cos(self.yaw), math.sin(self.yaw), 0.0]), p)
            if want is None:
                self._phase = _ROUND
        if self._phase == _ROUND:
            self._arc_speed = min(self.speed, self._arc_speed + self._accel * self._dt)
            self._arc += self._arc_speed * self._dt
            if self._arc >= 2.0 * math.pi * r:
                self._phase = _BACK
            else:
                phi = self.yaw + self._arc / r
                radial = np.array([math.cos(phi), math.sin(phi), 0.0])
                want = np.array([-radial[1], radial[0], 0.0]) * self._arc_speed \
                    + _PATH_GAIN_1PS * (self.centre + radial * r - p)
        if self._phase == _BACK:
            want = self._towards(self.centre, p)
            if want is None:
                return None
        step = want - self._cmd
        n = float(np.linalg.norm(step))
        if n > self._step:
            step *= self._step / n
        self._cmd = self._cmd + step
        return self._cmd.copy()

    def note(self, p_W: np.ndarray, object_below: bool) -> None:
        """Take the rangefinder's verdict at ``p_W``: something stands on the ground there."""
        if object_below:
            self.objects.append(np.array([p_W[0], p_W[1], 0.0]))
