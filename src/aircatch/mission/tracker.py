"""The tracker's mission: explore until the ball is seen, broadcast its world position at a
fixed rate, keep it in view from a stand-off, and land once the grabber reports the grab.

Before it lands the tracker moves level until its way down is clear: no peer within the
separation guard distance of its column, and the column off the target's track (the line of the
ball's estimate along its velocity, as it was before the grab), for the target drone flies on with
its rod through the heights the descent crosses.  The descent is the autopilot's, which no guard
filters.
"""

from __future__ import annotations

import enum
import math
from collections import deque

import numpy as np

from aircatch.guidance.image_pd import ImageTarget, add_target_velocity, camera_to_heading_frame, image_pd
from aircatch.messages import BallReport, BodyVelocityCommand, GrabReport, PositionCommand
from aircatch.mission.agent import Agent, image_target
from aircatch.vehicle.interface import FlightMode


# The target's track is taken from the ball's estimate this long (s) before the grab is reported:
# the report comes grab_confirm_s (0.3 s) after the ball is pulled off, and the ball world filter's
# velocity takes about a second to follow the ball from its drone into the grabber's basket.
# Taken at the report, it was the grabber's egress (collaborative trial 179: the tracker stepped
# off a line 135 deg from the target's, landed on that, and the rod struck it).
_GRAB_LOOKBACK_S = 1.5


# Turn on the spot when the search starts (deg/s): the ball stays over a second inside the
# camera's 58 deg width, the frames the detector needs to confirm a track.
_SEARCH_TURN_RATE_DEG_S = 45.0


class TrackerState(enum.Enum):
    TAKEOFF = "takeoff"
    SEARCH = "search"
    TRACK = "track_ball"
    LAND = "land"
    DONE = "done"


def lawnmower(size_x: float, size_y: float, lane: float, margin: float = 5.0) -> list[np.ndarray]:
    """Waypoints (x, y) of lanes along x across the arena, ``lane`` apart."""
    ys = np.arange(-size_y / 2 + margin, size_y / 2 - margin + 1e-9, lane)
    pts = []
    for i, y in enumerate(ys):
        xs = (-size_x / 2 + margin, size_x / 2 - margin)
        for x in (xs if i % 2 == 0 else xs[::-1]):
            pts.append(np.array([x, y]))
    return pts


class TrackerAgent(Agent):
    State = TrackerState

    def __init__(self, *args, arena_size: tuple[float, float], **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.tc = self.cfg.tracker
        self.cam = self.cfg.cameras[0].name
        self.route = lawnmower(*arena_size, self.tc.search_lane_m)
        self._leg = 0
        self._route_started = False
        self._spun = 0.0
        # Sense of the turn on the spot (+1 anticlockwise), chosen when the search starts.
        self._spin_sense = 0.0
        self._seq = 0
        self._next_report = 0.0
        self._seen_t = -math.inf
        self.grab_reported = False
        self._landing = False
        # When the landing began to clear the way down (s; None: not yet).
        # The target's position and velocity (m, m/s, world) before the grab, kept at its report ...
        self._target_track: tuple[np.ndarray, np.ndarray] | None = None
        # ... from the ball's estimates at its sightings (t, p, v) over the look-back.
        self._track_history: deque[tuple[float, np.ndarray, np.ndarray]] = deque()
        self.first_seen_t: float | None = None

    @property
    def done(self) -> bool:
        return self.state == TrackerState.DONE

    @property
    def right_of_way(self) -> bool:
        """In the autopilot's descent: no guard filters it, so it cannot give way (collaborative
        trial 96: the grabber, keeping its course with the ball, flew to 2.0 m of it)."""
        return self._landing

    def on_message(self, t: float, msg: object) -> None:
        if isinstance(msg, GrabReport) and msg.grabbed:
            self.grab_reported = True

    def step(self, t: float) -> None:
        if self.state is None:
            self.set_state(t, TrackerState.TAKEOFF)
        st = self.vehicle.state()
        view = self.perception.view(self.cam)
        if view is not None and view.seen:
            self._seen_t = t
            if self.first_seen_t is None:
                self.first_seen_t = t
        self._record_track(t)
        if self.grab_reported and self.state in (TrackerState.SEARCH, TrackerState.TRACK):
            self._target_track = self._track_before(t - _GRAB_LOOKBACK_S)
            self.set_state(t, TrackerState.LAND, "grab reported")
        getattr(self, f"_{self.state.name.lower()}")(t, st, view)
        self._report(t)

    def _record_track(self, t: float) -> None:
        w = self.perception.world
        if not w.initialised or (self._track_history and self._track_history[-1][0] >= w.last_update_t):
            return
        p, v, _ = w.estimate(w.last_update_t)
        self._track_history.append((w.last_update_t, p, v))
        while len(self._track_history) > 1 and self._track_history[1][0] <= t - 2 * _GRAB_LOOKBACK_S:
            self._track_history.popleft()

    def _track_before(self, t: float) -> tuple[np.ndarray, np.ndarray] | None:
        """The ball's estimate (position, velocity) at its last sighting at or before ``t``, still
        under its drone: the track the drone flies on; the oldest kept if none is that old."""
        h = self._track_history
        if not h:
            return None
        before = [e for e in h if e[0] <= t]
        _, p, v = before[-1] if before else h[0]
        return p, v

    def _report(self, t: float) -> None:
        w = self.perception.world
        if t < self._next_report or not w.initialised or w.age(t) > 1.0:
            return
        self._next_report = t + 1.0 / self.tc.report_rate_hz
        p, v, cov = w.estimate(t)
        self._seq += 1
        self.bus.send(t, self.name, BallReport(t, self.name, p, v, cov, self._seq))

    def _takeoff(self, t, st, view) -> None:
        self.take_off_once(self.tc.takeoff_altitude_m)
        if self.vehicle.mode() == FlightMode.HOLD:
            self.set_state(t, TrackerState.SEARCH)

    def _search(self, t, st, view) -> None:
        if view is not None and view.seen:
            self.set_state(t, TrackerState.TRACK, "ball in view")
            return
        w = self.perception.world
        if w.initialised and w.age(t) < 10.0:
            # Lost it lately: turn towards where it was.
            p, _, _ = w.estimate(t)
            d = p - st.p_W
            self.send_position(PositionCommand(t, st.p_W, yaw=math.atan2(d[1], d[0])))
            return
        # First a turn on the spot, then the lanes of the lawnmower.
        if self._spun < 2 * math.pi:
            if self._spin_sense == 0.0:
                # The target flies inside the arena (centred on the origin): turning the short way
                # towards the centre brings the likeliest bearings into view first (half a turn
                # less, at worst, than a fixed sense).
                to_centre = math.atan2(-st.p_W[1], -st.p_W[0])
                self._spin_sense = 1.0 if math.remainder(to_centre - st.yaw, 2 * math.pi) >= 0.0 else -1.0
            rate = math.radians(_SEARCH_TURN_RATE_DEG_S)
            self._spun += rate * self.dt
            self.send(BodyVelocityCommand(t, np.zeros(3), self._spin_sense * rate))
            return
        if self._leg == 0 and not self._route_started:
            # Start the lanes at the waypoint nearest to where the turn on the spot ended.
            near = int(np.argmin([np.hypot(*(w - st.p_W[:2])) for w in self.route]))
            self.route = self.route[near:] + self.route[:near]
            self._route_started = True
        goal = self.route[self._leg % len(self.route)]
        d = goal - st.p_W[:2]
        dist = float(np.hypot(*d))
        if dist < 2.0:
            self._leg += 1
            return
        yaw = math.atan2(d[1], d[0])
        step = min(dist, self.tc.search_speed_mps * 2.0)
        p = np.array([st.p_W[0] + d[0] / dist * step, st.p_W[1] + d[1] / dist * step,
                      self.tc.takeoff_altitude_m])
        self.send_position(PositionCommand(t, p, yaw=yaw))

    def _track(self, t, st, view) -> None:
        if view is None or view.track is None or view.estimate is None or t - self._seen_t > 2.0:
            self.set_state(t, TrackerState.SEARCH, "ball lost from view")
            return
        K = view.obs.intrinsics
        # The ball held below the image centre: the tracker stays above it, out of the grabber's way.
        aim_v = K.cy + K.fy * self.tc.height_above_ball_m / self.tc.standoff_m
        tgt = image_target(view)
        if not view.seen:
            # A coasted track's rates run on unchecked: 1300 px below the image in 3 s, with the
            # ball's range held and the guidance diving after it into the target
            # (collaborative_windy trial 49).  Hold station on the ball's fed-forward velocity
            # until the ball is seen again.
            tgt = ImageTarget(K.cx, aim_v, 0.0, 0.0, self.tc.standoff_m, 0.0)
        cmd = image_pd(tgt, K, self.cfg.guidance, self.tc.standoff_m, aim_px=(K.cx, aim_v))
        w = self.perception.world
        p_ball, v_ball = w.estimate(t)[:2] if w.initialised else (None, np.zeros(3))
        v_ball = self.low_passed_ball_velocity(t, v_ball, self.tc.ball_velocity_filter_s)
        cmd = add_target_velocity(camera_to_heading_frame(cmd, view.R_WV, st.yaw, t), v_ball, st.yaw)
        if p_ball is not None:
            # The floor from the higher of the ball's last measured height and its extrapolation:
            # the filter's climb rate, run on through a gap, would take the floor down with it.
            z_ball = max(p_ball[2], w.estimate(w.last_update_t)[0][2])
            cmd = self._above_the_drone(cmd, st.p_W[2], z_ball)
        self.send(cmd)

    def _above_the_drone(self, cmd: BodyVelocityCommand, z: float, z_ball: float) -> BodyVelocityCommand:
        """``cmd`` with its climb rate raised to keep the tracker ``min_height_above_drone_m``
        over the target drone.  A target turning towards the tracker faster than it backs away
        drew it down into the drone's height (collaborative trial 64: struck 2 s after the turn)."""
        floor = z_ball + self.know.rod_length_m + self.tc.min_height_above_drone_m
        return self.climbing_to(cmd, z, floor)

    def _land(self, t, st, view) -> None:
        if not self._landing:
            # Back over the take-off spot first, at the search's height: above the target
            # drone's highest, which it may cross on the way.
            home = self.tc.land_at_home and t - self.state_since < self.tc.return_timeout_s
            g = self.cfg.guidance
            climb = self.cfg.autopilot.pos_z_p * (self.tc.takeoff_altitude_m - st.p_W[2])
            climb = max(-g.max_climb_mps, min(g.max_climb_mps, climb))
            self._landing = self.return_and_land(
                t, st, self.cfg.separation.braking_decel_mps2, self.tc.return_speed_mps if home else None,
                self.tc.clear_landing_timeout_s, climb, self._target_track, self.cfg.landing.track_clearance_m)
            return
        if self.vehicle.mode() == FlightMode.LANDED:
            self.set_state(t, TrackerState.DONE)

    def _done(self, t, st, view) -> None:
        pass
