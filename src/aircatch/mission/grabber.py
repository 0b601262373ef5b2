"""The grabber's mission: a small explicit state machine (the paper's sections 2.2-2.6).

take-off -> transit to the reported ball -> search if nothing is in view -> track the ball with
the body camera (eqs. 1-3 at a stand-off, circling onto a moving ball's line of motion:
guidance/path_alignment.py) -> extend the arm -> line the ring up with the end-effector camera
-> once the ball flies a steady course that does not take it away from the ring, approach,
driving the ring through the ball at a set closing speed -> the grab switch
confirms -> brake gently, retract, land.  A miss backs off and tries again, up to the configured
number of attempts or the time limit.  The estimated clearance to the target drone is watched all
along, and the ball coming in inside the stand-off while tracking or lining up: either backs off.
"""

from __future__ import annotations

import enum
import math
from dataclasses import replace

import numpy as np

from aircatch.config.models import SeparationConfig
from aircatch.errors import AircatchError
from aircatch.geometry.rotations import camera_rotation
from aircatch.guidance.image_pd import ImageTarget, add_target_velocity, camera_to_heading_frame, image_pd
from aircatch.guidance.path_alignment import (air_past_ball_window, course_bearing_error, intersect, orbit_velocity,
                                              standoff_error)
from aircatch.guidance.target_switch import TargetSwitch, VisualTarget
from aircatch.messages import BallReport, BodyVelocityCommand, GrabReport, PositionCommand, TrackState
from aircatch.mission.agent import Agent, image_target
from aircatch.mission.separation import PeerPrediction
from aircatch.perception.ball_perception import BELOW_LOWEST_MARGIN_M
from aircatch.perception.ball_world_filter import OWN_FRAME
from aircatch.perception.line_course import LineCourse
from aircatch.sensors.camera_pose import EE_CAMERA_AHEAD_OF_BASE_M
from aircatch.vehicle.interface import FlightMode

# After the grab the grabber lands anyway this long (s) after it began to clear a peer's column:
# at the guard's 1.5 m/s push, the guard distance's 4 m take under 3 s.
_CLEAR_LANDING_TIMEOUT_S = 10.0
# The look round the landing spot keeps this much (m) beyond the freed rod's reach: its swing
# after the ball left it, and the two position estimates the distance is taken between.
_ROD_SURVEY_MARGIN_M = 1.5
# A target flying at least this fast (m/s) leaves the landing spot behind, and the look round
# it waits for that this long at most (s): at the scenarios' slowest 1 m/s, 4 m take 4 s.
_TARGET_LEAVING_MPS = 0.5
_ROD_WAIT_S = 8.0
# Body radius of our UAV and of the target drone, propellers included (m): for the clearance.
_OWN_RADIUS = 0.36
_TARGET_RADIUS = 0.28
# Floor of the closing speed in the time the ball is due (m/s): the run-in starts from rest.
_MIN_CLOSING_MPS = 0.2
# The outcome is sent again this often (s) until the grabber is down: one lost datagram left
# the tracker flying its stand-off after the capture (collaborative nominal, seed 3).
_GRAB_REPORT_REPEAT_S = 1.0


class GrabberState(enum.Enum):
    WAIT = "wait_for_report"
    TAKEOFF = "takeoff"
    TRANSIT = "transit"
    SEARCH = "search"
    TRACK = "track_ball"
    ALIGN = "align"
    APPROACH = "approach"
    EGRESS = "egress"
    BACKOFF = "backoff"
    LAND = "land"
    DONE = "done"
    FAILED = "failed"


class GrabberOutcome(enum.Enum):
    CAPTURED = "captured"
    LOST = "ball_lost_from_view"
    MISSED = "missed_in_terminal_phase"
    TIMEOUT = "time_out"


# Where a closed grab switch is not the run-in's own: a ball can still end up in the basket there.
_OUTSIDE_RUN_IN = (GrabberState.TRANSIT, GrabberState.SEARCH, GrabberState.TRACK, GrabberState.ALIGN,
                   GrabberState.BACKOFF)
# Where the grabber closes on the ball no faster than it can brake short of it: on its way there.
# Tracking has eq. 3's range loop and its minimum range, and the guard on top of them, holding
# the range while the ball came in, cost the line-up (moving trials 26, 95, 163: missed or out of
# time with it, caught without).
_KEEP_OFF_BALL = (GrabberState.TRANSIT, GrabberState.SEARCH)


class GrabberAgent(Agent):
    """The grabber.  ``initial_guess_W`` is where to look before any report (the operator's
    prior: the target's area); ``wait_for_report`` holds it, in the air or on the ground
    (``grabber.wait_in_air``), until a report."""

    State = GrabberState

    def __init__(self, *args, initial_guess_W: np.ndarray | None = None, wait_for_report: bool = False,
                 **kwargs) -> None:
        super().__init__(*args, **kwargs)
        m = self.cfg.manipulator
        self.mc = self.cfg.grabber
        self.body_cam = next(c.name for c in self.cfg.cameras if c.mount.value == "body")
        self.ee_cam = next(c.name for c in self.cfg.cameras if c.mount.value == "end_effector")
        cams = {c.name: c for c in self.cfg.cameras}
        # The ring's centre lies this far ahead of the end-effector camera along the basket's
        # axis (m): the camera sits just in front of the base.
        ee = cams[self.ee_cam]
        self._ring_ahead_of_ee_cam = m.basket_depth_m - EE_CAMERA_AHEAD_OF_BASE_M - ee.position_m[0]
        # ... and here in the camera's own axes (m): on the basket's axis, which the camera, pitched
        # inside the basket by its pitch_up_deg, does not look along.  Taken on the optical axis,
        # the ring was placed 2.5 cm under its place (12 deg over 0.12 m) and every run-in aimed
        # the ball that much low in it (moving: 2.7 cm on average over 30 trials).
        self._ring_in_ee_cam = camera_rotation(ee.pitch_up_deg).T @ np.array(
            [self._ring_ahead_of_ee_cam, -ee.position_m[1], -ee.position_m[2]])
        # Where the ball's centre is when the grab switch at the basket's floor closes.
        self._switch_ahead_of_ee_cam = self._ring_ahead_of_ee_cam - m.basket_depth_m + m.switch_gap_m \
            + self.know.ball_diameter_m / 2
        # Height of the body camera on its mast (m): transit puts the camera at the ball's height.
        self.body_cam_height = cams[self.body_cam].position_m[2]
        self.arm_out = m.stroke_m
        self._arm_travel_s = m.stroke_m / m.speed_mps
        self._arm_out_since: float | None = None
        self.initial_guess = None if initial_guess_W is None else np.asarray(initial_guess_W, float)
        self.wait_for_report = wait_for_report
        self.switch = TargetSwitch()
        # The ball's line and its ends, where it turned round before: a ball receding from the
        # ring may be run in on while the end ahead is far enough.
        self.course = LineCourse()
        self.attempts = 0
        self.outcome: GrabberOutcome | None = None
        self.capture_t: float | None = None
        self._grab_W = np.zeros(3)
        # Since when the landing has waited for the target to leave its spot (s).
        self._rod_wait_from: float | None = None
        # Whether LAND has been sent, and the target's track (position, velocity) when the
        # mission was given up, which the way down keeps out of.
        self._land_sent = False
        self._target_track: tuple[np.ndarray, np.ndarray] | None = None
        # When the outcome was last sent to the other UAVs (s).
        self._grab_report_t = -math.inf
        self.min_clearance_est = math.inf
        self._switch_since: float | None = None
        self._seen_ee_t = -math.inf
        self._last_ee_range = math.inf
        self._ball_due_t = math.inf
        self._aligned_since: float | None = None
        self._seen_body_t = -math.inf
        # Tracks perception has refuted as decoys, and when this agent saw the last of them (s).
        self._refutations = 0
        self._refuted_at = -math.inf
        self._t_start = 0.0
        self._egress_v0 = 0.0
        self._v_target = np.zeros(3)
        # The ball velocity the terminal phase last fed forward (m/s, world).
        self._v_fed = np.zeros(3)
        self._closed_s = 0.0
        self._stray_closed_s = 0.0
        self._search_origin = None
        # When the landing after the grab began to clear the way down (s; None: not yet).
        # The ball as a thing to brake short of (Agent.keep_off): at the minimum tracking range,
        # on the separation guard's braking curve.  A transit flown at the autopilot's 5 m/s
        # onto a ball coming the other way met it at 7 m/s of closing 9 m out, as the body
        # camera took over, and the vehicle's second of braking ended on the claws
        # (collaborative trial 181).
        self._ball_guard = SeparationConfig(guard_distance_m=self.mc.track_min_range_m,
                                            braking_decel_mps2=self.cfg.separation.braking_decel_mps2)

    # ------------------------------------------------------------------------------- inputs
    def begin_step(self, t: float) -> None:
        # A refutation in this tick's frames: the reports of this very step are the first to
        # be fused (``_own_view``).
        if self.perception.refuted != self._refutations:
            self._refutations, self._refuted_at = self.perception.refuted, t

    def on_message(self, t: float, msg: object) -> None:
        # While its own cameras see the ball, the grabber flies on them alone: the tracker's
        # report comes from 8 m away and through the tracker's own position error (decimetres
        # with GNSS), and fused in, it drags the estimate the terminal phase feeds forward.
        # It still goes to the decoy dispute, which needs it then most: dropped, the dispute of
        # a ball on a pole outlived the last report by under the check's patience, and the
        # grabber lined up on the decoy and ran its ring into the pole (collaborative_decoys 16).
        if isinstance(msg, BallReport):
            self.perception.ingest_report(msg, t, self.mc.stale_report_s, fuse=not self._own_view(t))

    @property
    def done(self) -> bool:
        return self.state in (GrabberState.DONE, GrabberState.FAILED)

    @property
    def right_of_way(self) -> bool:
        """From lining up to braking with the ball (a sidestep there misses or drops it), and in
        the autopilot's descent, which no guard filters."""
        return self.state in (GrabberState.ALIGN, GrabberState.APPROACH, GrabberState.EGRESS, GrabberState.LAND)

    def keep_off(self, t: float) -> tuple[list[PeerPrediction], SeparationConfig] | None:
        """The ball's fresh estimate, keeping its course, in the states that keep off it, and on
        the way down from a mission given up (after a capture the estimate is of our basket)."""
        given_up = self.state == GrabberState.LAND and self.outcome != GrabberOutcome.CAPTURED
        est = self._fresh_estimate(t) if self.state in _KEEP_OFF_BALL or given_up else None
        if est is None:
            return None
        return [PeerPrediction("ball", est[0], est[1], right_of_way=True)], self._ball_guard

    def _fresh_estimate(self, t: float):
        w = self.perception.world
        if w.initialised and w.age(t) < self.mc.stale_report_s:
            return w.estimate(t)
        return None

    # ---------------------------------------------------------------------------------- step
    def step(self, t: float) -> None:
        self._repeat_grab_report(t)
        if self.state is None:
            # The time limit runs from here: on a vehicle the runner may have waited long for the
            # autopilot's EKF before the mission's first tick.
            self._t_start = t
            self.set_state(t, GrabberState.WAIT if self.wait_for_report else GrabberState.TAKEOFF)
        st = self.vehicle.state()
        body, ee = self.perception.view(self.body_cam), self.perception.view(self.ee_cam)
        est = self._fresh_estimate(t)
        if est is not None:
            self.course.update(t, est[0], est[1])
        if body is not None and body.seen:
            self._seen_body_t = t
        if ee is not None and ee.seen:
            self._seen_ee_t = t
        self._watch_clearance(t, st)
        if self.state in _OUTSIDE_RUN_IN and self._stray_grab(t):
            return
        # A run-in under way is flown to its end (2-3 s): given up at the moment the ball entered
        # the basket, the grabber braked into the rod (collaborative_windy 175).
        if self.state not in (GrabberState.APPROACH, GrabberState.EGRESS, GrabberState.LAND, GrabberState.DONE,
                              GrabberState.FAILED) and t - self._t_start > self.mc.time_limit_s:
            seen = max(self._seen_body_t, self._seen_ee_t)
            lost = t - seen > self.mc.lost_timeout_s
            self._give_up(t, GrabberOutcome.LOST if lost else GrabberOutcome.TIMEOUT,
                          "time limit, ball not in view" if lost else "time limit")
        handler = getattr(self, f"_{self.state.name.lower()}")
        handler(t, st, body, ee)

    def _stray_grab(self, t: float) -> bool:
        """A ball in the basket outside a run-in: knocked off its rod while the grabber tracks
        or lines up close, it can fall into the basket (``moving`` trial 20: it lay there with
        the switch closed for 140 s while the grabber searched for it).  Held closed for
        ``grab_confirm_s``, it is a capture like any other, and the grabber clears the rod as
        after one; the target's velocity is not known then, so it stops as it sinks."""
        self._stray_closed_s = self._stray_closed_s + self.dt if self.vehicle.grab_switch() else 0.0
        if self._stray_closed_s < self.mc.grab_confirm_s:
            return False
        self._switch_since = t
        self._v_target = np.zeros(3)
        self._egress_v0 = 0.0
        self._captured(t, "grab switch closed outside a run-in")
        return True

    def _captured(self, t: float, why: str) -> None:
        self.outcome = GrabberOutcome.CAPTURED
        self.capture_t = t
        # Where the ball was taken from its rod (m, world): the target drone above it flies on
        # at the velocity it had then.
        fresh = self._fresh_estimate(t)
        self._grab_W = np.array(fresh[0] if fresh is not None else self.vehicle.state().p_W, float)
        self._send_grab_report(t)
        self.set_state(t, GrabberState.EGRESS, why)

    def _send_grab_report(self, t: float) -> None:
        self.bus.send(t, self.name, GrabReport(t, self.name, self.outcome == GrabberOutcome.CAPTURED,
                                               seq=self.attempts))
        self._grab_report_t = t

    def _repeat_grab_report(self, t: float) -> None:
        """The outcome again while the grabber is still on its way down: reports are datagrams."""
        if self.outcome is not None and self.state not in (GrabberState.DONE, GrabberState.FAILED) \
                and t - self._grab_report_t >= _GRAB_REPORT_REPEAT_S:
            self._send_grab_report(t)

    def _give_up(self, t, outcome: GrabberOutcome, why: str) -> None:
        self.outcome = outcome
        self.vehicle.set_arm_extension(0.0)
        self._arm_out_since = None
        self._send_grab_report(t)
        fresh = self._fresh_estimate(t)
        # The target flies on with its ball: the descent keeps out of its track's column.
        self._target_track = None if fresh is None else (np.array(fresh[0], float), np.array(fresh[1], float))
        self.set_state(t, GrabberState.LAND, why)

    def _watch_clearance(self, t, st) -> None:
        est = self._fresh_estimate(t)
        if est is None:
            return
        drone = est[0] + np.array([0.0, 0.0, self.know.rod_length_m + self.know.ball_diameter_m / 2])
        c = float(np.linalg.norm(st.p_W - drone)) - _OWN_RADIUS - _TARGET_RADIUS
        self.min_clearance_est = min(self.min_clearance_est, c)
        # With the ball in the basket the estimate is of our own basket, not of the drone's ball.
        if c < self.mc.min_clearance_m and self.state in (GrabberState.TRACK, GrabberState.APPROACH) \
                and self._switch_since is None:
            self._start_backoff(t, f"clearance {c:.2f} m to the target drone")

    # ------------------------------------------------------------------------------ states
    def _wait(self, t, st, body, ee) -> None:
        if self.mc.wait_in_air:
            self.take_off_once(self.mc.takeoff_altitude_m)
        if self._fresh_estimate(t) is not None:
            # A report, or the ball seen by its own camera.
            self.set_state(t, GrabberState.TAKEOFF, "ball located")

    def _takeoff(self, t, st, body, ee) -> None:
        self.take_off_once(self.mc.takeoff_altitude_m)
        if self.vehicle.mode() == FlightMode.HOLD:
            self.set_state(t, GrabberState.TRANSIT)

    def _transit(self, t, st, body, ee) -> None:
        if body is not None and (body.seen or body.drone_seen) and not self._far_in_view(body):
            self.set_state(t, GrabberState.TRACK, "ball in view" if body.seen else "drone in view")
            return
        est = self._fresh_estimate(t)
        w = self.perception.world
        # An estimate too old to guide on still says where to fly: the ball moves at a few
        # m/s at most, the stand-off and the search on arrival cover the rest.
        recent = w.initialised and w.age(t) < self.mc.transit_memory_s
        goal = self._last_known_place(t) if recent else self.initial_guess
        if goal is None:
            self.set_state(t, GrabberState.SEARCH, "no estimate")
            return
        d = goal - st.p_W
        horiz = math.hypot(d[0], d[1])
        yaw = math.atan2(d[1], d[0])
        # Stop short of the ball by the tracking stand-off, at its height: it is then in view.
        stand = self.mc.track_range_m + 2.0
        if horiz > stand:
            p = goal - np.array([d[0], d[1], 0.0]) / horiz * stand
        else:
            p = st.p_W.copy()
        p[2] = goal[2] - self.body_cam_height
        self.send_position(PositionCommand(t, p, yaw=yaw))
        # Arrived means there and stopped: searching hands over to velocity commands, and a
        # vehicle still at transit speed would brake through the spot (and the ball).
        arrived = horiz <= stand + 0.5 and math.hypot(st.v_W[0], st.v_W[1]) < 0.5
        if arrived and est is None:
            self.set_state(t, GrabberState.SEARCH, "at the expected spot, nothing in view")

    def _far_in_view(self, body) -> bool:
        """The body camera sees the ball beyond the transit's hand-over range: the transit
        flies on, towards our own sightings of it."""
        return body.seen and body.estimate.range_m > self.mc.transit_handover_m

    def _last_known_place(self, t: float) -> np.ndarray:
        """Where the world estimate puts the ball now, carried on at its last velocity for no
        longer than a report stays fresh and level: the target flies its pattern at one height,
        and a constant velocity held for the whole transit memory, or a vertical one from a
        bad last sighting, sent the grabber after a point tens of metres off and underground
        (``moving`` trial 3: into the ground at 3.6 m/s of estimated sink)."""
        w = self.perception.world
        p, v, _ = w.estimate(w.last_update_t)
        ahead = min(t - w.last_update_t, self.mc.stale_report_s)
        return p + np.array([v[0], v[1], 0.0]) * ahead

    def _search(self, t, st, body, ee) -> None:
        if body is not None and (body.seen or body.drone_seen):
            self.set_state(t, GrabberState.TRACK, "ball in view" if body.seen else "drone in view")
            return
        if self._fresh_estimate(t) is not None and t - self.state_since > 2.0:
            self.set_state(t, GrabberState.TRANSIT, "new estimate")
            return
        # Turn on the spot, at the height where the ball was last known and far enough from
        # there that it fits in the camera's vertical field of view.
        v = np.zeros(3)
        w = self.perception.world
        if w.initialised:
            last = w.estimate(w.last_update_t)[0]
            d = st.p_W - last
            v[2] = min(max(self.cfg.guidance.kp_z * 100.0 * (last[2] - self.body_cam_height - st.p_W[2]), -1.0), 1.0)
            horiz = math.hypot(d[0], d[1])
            if horiz < self.mc.track_range_m + 2.0:
                away = np.array([d[0], d[1], 0.0]) / max(horiz, 1e-6)
                c, s = math.cos(st.yaw), math.sin(st.yaw)
                v[0], v[1] = c * away[0] + s * away[1], -s * away[0] + c * away[1]
        self.send(BodyVelocityCommand(t, v, math.radians(self.mc.search_yaw_rate_deg_s)))

    def _track(self, t, st, body, ee) -> None:
        if body is None:
            return
        if body.drone_seen:
            self._seen_body_t = t
        near = self._range_while_tracking(t, st, body)
        if near is not None and near < self.mc.track_min_range_m:
            self._start_backoff(t, f"ball {near:.2f} m from the body camera while tracking")
            return
        # A ball missed for a frame or two is still the ball for the target switch: a coasting
        # track keeps it on the ball, or every missed detection within the ball's range would
        # hand the guidance to the drone's box (its range from a width known to 25 %).
        ball_r = body.estimate.range_m if _held(body.track) and body.estimate is not None else None
        drone_r = None
        if body.drone_seen:
            drone_r = body.obs.intrinsics.fx * self.know.drone_width_m / max(body.drone.d, 1.0)
        target = self.switch.update(ball_r, drone_r)
        if target != VisualTarget.DRONE and not body.seen and t - self._seen_body_t > self.mc.lost_timeout_s:
            self._lost(t)
            return
        if target == VisualTarget.NONE:
            if body.track is not None and body.estimate is not None:
                target = VisualTarget.BALL  # a tentative track: keep guiding on the prediction
            else:
                self.send(BodyVelocityCommand(t, np.zeros(3), 0.0))
                return
        coasting = target == VisualTarget.BALL and not body.seen
        K = body.obs.intrinsics
        if target == VisualTarget.DRONE:
            # Guide on the drone, aiming at where its ball hangs: the rod's length below it.
            d = body.drone
            below = K.fy * (self.know.rod_length_m + self.know.ball_diameter_m) / drone_r
            tgt = ImageTarget(d.u, d.v + below, d.du, d.dv, drone_r, 0.0)
        else:
            tgt = image_target(body)
            if coasting:
                # A coasted track's size drifts, and its range with it (a metre in a second):
                # closed on, it flies the grabber into a ball coming its way.  Hold station on
                # the fed-forward velocity until the ball is seen again.
                tgt = replace(tgt, range_m=self.mc.track_range_m, range_rate_mps=0.0)
        # The ball at the image centre: the camera above the ring then looks over the basket,
        # whose ring and claws would hide a ball aimed at the ring's height.
        cmd = image_pd(tgt, K, self.cfg.guidance, self.mc.track_range_m)
        v_ball = self._ball_velocity(t)
        cmd = add_target_velocity(camera_to_heading_frame(cmd, body.R_WV, st.yaw, t), v_ball, st.yaw)
        path_err = self._path_error(t, st, v_ball)
        if path_err is not None:
            v_H = np.array(cmd.v_B, float)
            v_H[1] += orbit_velocity(path_err, tgt.range_m, self.mc.path_gain, self.mc.path_max_mps)
            cmd = BodyVelocityCommand(t, v_H, cmd.yaw_rate)
        self.send(self._above_the_lowest_ball(cmd, st))
        on_path = path_err is None or abs(path_err) < math.radians(self.mc.path_tolerance_deg)
        settled = target == VisualTarget.BALL and abs(tgt.range_m - self.mc.track_range_m) < 1.0 \
            and abs(tgt.u - K.cx) < 40
        if settled and self._arm_out_since is None:
            self.vehicle.set_arm_extension(self.arm_out)
            self._arm_out_since = t
        # The arm moves the centre of mass: let the autopilot settle on it before lining up.
        arm_ready = self._arm_out_since is not None and t - self._arm_out_since > self._arm_travel_s + 1.0
        if ee is not None and ee.seen and settled and on_path and arm_ready:
            self.set_state(t, GrabberState.ALIGN, "end-effector camera on the ball")

    def _above_the_lowest_ball(self, cmd: BodyVelocityCommand, st) -> BodyVelocityCommand:
        """``cmd`` with its climb rate raised to keep the grabber no lower than it would fly
        level with a ball at the lowest the rules let it hang, less the margin perception refutes
        a lower ball by (over the ground the rangefinder last saw, in the estimate's frame).  The track it follows may be no ball of the
        target's before perception has refuted it: the decoy on the pole, lost 0.4 s after its
        track was confirmed, led a grabber following its coasted place 3 m down in 2 s and onto
        the red roof (collaborative_decoys 178)."""
        if self.know.lowest_ball_m is None or self._ground_z_W is None:
            return cmd
        floor = self._ground_z_W + self.know.lowest_ball_m - BELOW_LOWEST_MARGIN_M - self.body_cam_height
        return self.climbing_to(cmd, st.p_W[2], floor)

    def _range_while_tracking(self, t, st, body) -> float | None:
        """The ball's range from the body camera's sighting, or, while the camera has lost it,
        from the world estimate where that is of our own sightings: a ball that leaves the
        frame close in (above it, as the grabber arrives below it from transit, collaborative_windy
        trial 110) is no further for being unseen, and the coasting track's size, which drifts,
        would not say so.  A peer's report is of its frame, a metre off: no range then."""
        if body.seen:
            return body.estimate.range_m
        est = self._fresh_estimate(t)
        if est is None or self.perception.world.frame != OWN_FRAME:
            return None
        return float(np.linalg.norm(est[0] - st.p_W))

    def _align(self, t, st, body, ee) -> None:
        if ee is None or ee.estimate is None or t - self._seen_ee_t > self.mc.lost_timeout_s:
            self.set_state(t, GrabberState.TRACK, "end-effector camera lost the ball")
            return
        if not ee.seen:
            # A ball lost from the end-effector camera close in is most often one that came too
            # close for it (the camera's near limit): the coasting track still tells which.
            along = self._ring_offset(ee)[1]
            if along < self.mc.align_min_range_m:
                self._start_backoff(t, f"ball unseen, coasting {along:.2f} m from the ring while lining up")
                return
            # Out of both cameras' view the coasting track flies on the ball's last motion, which
            # a turn-round at its line's end reverses (moving 13: the rod struck the airframe
            # after 1.4 s blind).
            blind_s = t - max(self._seen_ee_t, self._seen_body_t)
            if blind_s > self.mc.align_blind_s:
                self._start_backoff(t, f"ball unseen by both cameras for {blind_s:.1f} s while lining up")
                return
            # A coasting track's prediction is no measurement: keep station on the ball's
            # last known motion until it is seen again.
            fresh = self._fresh_estimate(t)
            v = fresh[1] if fresh is not None else np.zeros(3)
            c, s_ = math.cos(st.yaw), math.sin(st.yaw)
            self.send(BodyVelocityCommand(t, np.array([c * v[0] + s_ * v[1], -s_ * v[0] + c * v[1], v[2]]), 0.0))
            self._aligned_since = None
            return
        across, along, _ = self._terminal(t, st, ee, closing=False)
        if along < self.mc.align_min_range_m:
            self._start_backoff(t, f"ball {along:.2f} m from the ring while lining up")
            return
        path_err = self._path_error(t, st, self._ball_velocity(t))
        if path_err is not None and abs(path_err) > math.radians(self.mc.path_realign_deg):
            self.set_state(t, GrabberState.TRACK, f"the ball's course {math.degrees(abs(path_err)):.0f} deg "
                                                  "off the line of sight")
            return
        if across > self.mc.align_tolerance_m or not self._ball_steady_or_coming(t, st):
            self._aligned_since = None
        elif self._aligned_since is None:
            self._aligned_since = t
        elif t - self._aligned_since >= self.mc.align_settle_s:
            self.attempts += 1
            # Not due until the run-in has seen the ball: a previous attempt's times are past.
            self._ball_due_t = math.inf
            self.set_state(t, GrabberState.APPROACH, f"attempt {self.attempts}")

    def _approach(self, t, st, body, ee) -> None:
        self._aligned_since = None
        closed = self.vehicle.grab_switch()
        if closed and self._switch_since is None:
            self._switch_since = t
            self._closed_s = 0.0
            # The target's velocity as last seen with the ball on it: from now on the "ball"
            # the cameras see is in our own basket.
            self._v_target = self._v_fed.copy()
            self._egress_v0 = self._heading_speed(st, st.v_W - self._v_target)
        if self._switch_since is not None:
            # A ball settling in the basket as the grabber sinks opens the switch for moments:
            # what counts is how long it was closed since it first closed.
            self._closed_s += self.dt if closed else 0.0
            if self._closed_s >= self.mc.grab_confirm_s:
                self._captured(t, "grab switch closed")
                return
            if t - self._switch_since <= self.mc.grab_window_s:
                # Clear the rod at once: the debounce is no reason to fly on level into it.
                self._clear_rod(t, st, t - self._switch_since)
                return
            self._switch_since = None
        if ee is None or not ee.seen:
            # Out of the end-effector camera's view: close in, the ball fills or leaves the
            # frame as it enters the ring; hold the last command (the closing speed must not
            # drop, or the ball is nudged off at the mouth and falls) and let the switch tell.
            # Far out, or past the time the ball was due in the basket, it is a miss: a claw
            # has knocked it off or it passed by, and flying on runs the freed rod into the
            # propellers.
            if t > self._ball_due_t + self.mc.miss_margin_s or \
                    (self._last_ee_range > 2.0 and t - self._seen_ee_t > 0.3):
                if self._switch_since is None:
                    self._start_backoff(t, "ball left the end-effector camera without a grab")
                    return
            if self.last_command is not None:
                self.send(BodyVelocityCommand(t, self.last_command.v_B, 0.0))
            return
        self._last_ee_range = ee.estimate.range_m
        across, _, speed = self._terminal(t, st, ee, closing=True)
        if across > self.mc.approach_abort_across_m:
            self._start_backoff(t, f"ball {across:.2f} m off the run-in line")
            return
        # When the ball reaches the basket's switch at the speed it is closing at now.
        to_go = max(self._last_ee_range - self._switch_ahead_of_ee_cam, 0.0)
        self._ball_due_t = t + to_go / max(speed, _MIN_CLOSING_MPS)

    def _ring_offset(self, ee) -> tuple[np.ndarray, float, np.ndarray, float]:
        """The end-effector camera's ball estimate relative to the ring: its offset across the
        level run-in line (m, world), its distance ahead of the ring along it (m), the line's
        direction and the vehicle's heading at the frame (rad)."""
        est, obs = ee.estimate, ee.obs
        if obs.R_WB is None or obs.p_WB is None:
            raise AircatchError(f"camera {obs.camera}: the observation does not carry the vehicle pose "
                                "its camera pose was computed from")
        # Everything below is of the frame's exposure, and all of it estimated by this UAV: the
        # ball's place comes from the same camera pose as the ring's, so the vehicle's own
        # position error cancels in their difference.
        ring_W = obs.p_W + obs.R_WC @ self._ring_in_ee_cam
        # Where the ring would be with the vehicle level: 1 m ahead of the centre of mass, the
        # ring rises and sinks by 17 cm per 10 degrees of pitch, and a loop closed on that
        # would fight the vehicle's own acceleration.
        R_WB, p_WB = obs.R_WB, obs.p_WB
        ring_B = R_WB.T @ (ring_W - p_WB)
        yaw_f = math.atan2(R_WB[1, 0], R_WB[0, 0])
        cf, sf = math.cos(yaw_f), math.sin(yaw_f)
        R_yaw = np.array([[cf, -sf, 0.0], [sf, cf, 0.0], [0.0, 0.0, 1.0]])
        e = est.p_W - (p_WB + R_yaw @ ring_B)
        # The run-in is level, along the vehicle's heading: the error across it is the ball's
        # offset to the left and up.  (Across the basket's own tilted axis it would move with
        # the vehicle's pitch and couple the vertical loop to the horizontal one.)
        fwd = np.array([cf, sf, 0.0])
        along = float(e @ fwd)
        return e - fwd * along, along, fwd, yaw_f

    def _terminal(self, t, st, ee, closing: bool) -> tuple[float, float, float]:
        """Line the ring up with the ball and, when ``closing``, put it through at the closing
        speed; returns the distance of the ball from the run-in line through the ring (m), its
        distance ahead of the ring along that line (m) and the speed commanded along it
        relative to the ball (m/s).

        The ball's offset from the ring centre is taken in the world frame, from the
        end-effector camera's range-and-bearing estimate and its pose at the frame, so the
        vehicle's own pitching does not enter the error.  The command is the ball's velocity
        (world filter, in the velocity loop's frame: guidance/ball_feedforward.py) plus a
        correction across the basket's axis, and along it either the closing speed or a P term
        holding the alignment range.  The heading turns the basket
        towards the ball (eq. 1 in bearing form).
        """
        est, obs = ee.estimate, ee.obs
        across, along, fwd, yaw_f = self._ring_offset(ee)
        p_WB = obs.p_WB
        c, s = math.cos(st.yaw), math.sin(st.yaw)
        # All three axes, in the velocity loop's frame (guidance/ball_feedforward.py).  Across
        # the line low-passed less than while tracking: the ball's apparent velocity carries
        # our own velocity error, which the correction across the line alone would leave as an
        # offset of e_v / align_gain.  Along it the lower of the two: the slow one where the
        # fast one seems to draw away, which is the range's lag while the vehicle closes in (a
        # surge then pitches the ring off the line as the ball comes in); the fast one where
        # the ball slows or comes our way, a target turning round at its line's end, which the
        # slow one would follow a second late and meet at twice the closing speed.
        v_slow = self._ball_velocity(t)
        v_fast = self._ball_velocity(t, self.mc.terminal_velocity_filter_s)
        fast_along = float(v_fast @ fwd)
        v_ball = v_fast + fwd * (min(float(v_slow @ fwd), fast_along) - fast_along)
        self._v_fed = v_ball
        # The run-in's speed is ramped up: a step would pitch the vehicle and dip its height
        # just as the ring has to hold the line.
        ramp = min(1.0, (t - self.state_since) / self.mc.closing_ramp_s)
        speed = self.mc.closing_speed_mps * ramp if closing else \
            self.cfg.guidance.kp_r * (along - self.mc.align_range_m)
        # Sideways the heading's turn towards the ball closes the offset too (config
        # ``align_heading_gain``): the translation adds only the rest of the gain.
        up = np.array([0.0, 0.0, across[2]])
        v_W = v_ball + self.mc.align_gain * up + (self.mc.align_gain - self.mc.align_heading_gain) * (across - up) \
            + speed * fwd
        v_H = np.array([c * v_W[0] + s * v_W[1], -s * v_W[0] + c * v_W[1], v_W[2]])
        # Eq. 1 in bearing form keeps the basket facing the ball: the ball's horizontal bearing
        # from the vehicle rather than its pixel column, which the arm's lever arm would distort.
        b = est.p_W - p_WB
        wmax = math.radians(self.cfg.guidance.max_yaw_rate_deg_s)
        bearing_err = math.remainder(math.atan2(b[1], b[0]) - yaw_f, 2 * math.pi)
        yaw_rate = max(-wmax, min(wmax, self.mc.align_heading_gain * bearing_err))
        self.send(BodyVelocityCommand(t, v_H, yaw_rate))
        return float(np.linalg.norm(across)), along, speed

    def _egress(self, t, st, body, ee) -> None:
        since = t - self._switch_since
        self._clear_rod(t, st, since)
        stop = max(self._egress_v0, 0.0) / self.mc.egress_decel_mps2
        if since > max(stop, self.mc.egress_sink_s) + 1.0:
            self.vehicle.set_arm_extension(0.0)
            self._arm_out_since = None
            down = max(stop, self.mc.egress_sink_s) + 3.0
            if since > down:
                # Back over the take-off spot first, at the egress's gentle braking; then, as
                # the descent is the autopilot's, which no guard filters, out of a peer's column
                # (collaborative trial 96: the grabber, carried on at the target's speed, landed
                # 2.0 m beside the tracker coming down over the target).
                home = self.mc.land_at_home and since < down + self.mc.return_timeout_s
                if self.return_and_land(t, st, self.mc.egress_decel_mps2,
                                        self.mc.return_speed_mps if home else None, _CLEAR_LANDING_TIMEOUT_S,
                                        survey=self._clear_of_the_rod(t, st)):
                    self._land_sent = True
                    self.set_state(t, GrabberState.LAND)

    def _clear_of_the_rod(self, t, st) -> bool | None:
        """Whether the look round the landing spot keeps clear of the freed rod: the target drone
        (where the ball was taken, carried on at its velocity then) farther off horizontally
        than the rod's length, the look's radius and a margin.  Under a hovering target the
        look flew a propeller into the rod (static 50, 82, 88), and the grabber lands without it
        (its descent, straight down and away from the rod's end, does not); a target flying on
        is waited for, ``_ROD_WAIT_S`` at most (None: wait)."""
        target = self._grab_W + self._v_target * (t - self.capture_t)
        reach = self.know.rod_length_m + self.cfg.landing.survey_radius_m + _ROD_SURVEY_MARGIN_M
        if math.hypot(st.p_W[0] - target[0], st.p_W[1] - target[1]) > reach:
            return True
        if self._rod_wait_from is None:
            self._rod_wait_from = t
        leaving = math.hypot(self._v_target[0], self._v_target[1]) >= _TARGET_LEAVING_MPS
        return None if leaving and t - self._rod_wait_from < _ROD_WAIT_S else False

    def _clear_rod(self, t, st, since: float) -> None:
        """After the grab: brake gently relative to the target (the basket's floor holds the
        ball only under g sin(tilt)) and sink under the rod's end, away from the target drone."""
        rel = max(0.0, self._egress_v0 - self.mc.egress_decel_mps2 * since)
        c, s = math.cos(st.yaw), math.sin(st.yaw)
        v_T = self._v_target
        v = np.array([c * v_T[0] + s * v_T[1] + rel, -s * v_T[0] + c * v_T[1],
                      -self.mc.egress_sink_mps if since < self.mc.egress_sink_s else 0.0])
        self.send(BodyVelocityCommand(t, v, 0.0))

    def _backoff(self, t, st, body, ee) -> None:
        est = self._fresh_estimate(t)
        far = est is None or math.hypot(*(est[0] - st.p_W)[:2]) > self.mc.backoff_range_m
        if (far and t - self.state_since > 1.0) or t - self.state_since > 8.0:
            if self.attempts >= self.mc.max_attempts:
                self._give_up(t, GrabberOutcome.MISSED, f"{self.attempts} attempts")
            else:
                self.set_state(t, GrabberState.TRACK, "retry")
            return
        # Straight back at the ball's pace plus 1 m/s, and first down under the rod's end as
        # after a grab: a ball knocked off leaves its rod swinging at the propellers' height.
        # Then holding height, so as not to lose the ball below the camera's view.
        v_ball = self._ball_velocity(t)
        c, s = math.cos(st.yaw), math.sin(st.yaw)
        fwd_ball = c * v_ball[0] + s * v_ball[1]
        sink = self.mc.egress_sink_mps if t - self.state_since < self.mc.egress_sink_s else 0.0
        self.send(BodyVelocityCommand(t, np.array([min(fwd_ball, 0.0) - 1.0, 0.0, -sink]), 0.0))

    def _land(self, t, st, body, ee) -> None:
        if self.vehicle.mode() == FlightMode.DISARMED:
            # Given up before it took off: nothing to bring down.
            self._land_sent = True
        if not self._land_sent:
            # A mission given up (out of time, of attempts, the ball lost) comes down as one that
            # ends in a capture: out of the peers' columns, of the target's track and off the
            # roofs first.  Sent LAND where it gave up, the grabber came down on the red roof's
            # edge it was flying over (collaborative_decoys 26).
            home = self.mc.land_at_home and t - self.state_since < self.mc.return_timeout_s
            self._land_sent = self.return_and_land(
                t, st, self.cfg.separation.braking_decel_mps2, self.mc.return_speed_mps if home else None,
                _CLEAR_LANDING_TIMEOUT_S, track=self._target_track,
                track_clearance_m=self.cfg.landing.track_clearance_m)
            return
        if self.vehicle.mode() in (FlightMode.LANDED, FlightMode.DISARMED):
            self.set_state(t, GrabberState.DONE if self.outcome == GrabberOutcome.CAPTURED else GrabberState.FAILED)

    def _done(self, t, st, body, ee) -> None:
        pass

    _failed = _done

    # ----------------------------------------------------------------------------- helpers
    def _lost(self, t) -> None:
        if self._fresh_estimate(t) is not None:
            self.set_state(t, GrabberState.TRANSIT, "ball lost from view, flying to the estimate")
        else:
            self.set_state(t, GrabberState.SEARCH, "ball lost from view")

    def _start_backoff(self, t, why: str) -> None:
        self.vehicle.set_arm_extension(self.arm_out)
        self.set_state(t, GrabberState.BACKOFF, why)

    def _ball_velocity(self, t, tau_s: float | None = None) -> np.ndarray:
        """The ball's velocity for feed-forward, low-passed with ``tau_s`` (default the
        tracking filter's): our own cameras' (odometry frame, guidance/ball_feedforward.py)
        while they see the ball, else the fresh world estimate's."""
        fresh = self._fresh_estimate(t)
        v = fresh[1] if fresh is not None else np.zeros(3)
        return self.low_passed_ball_velocity(t, v, self.mc.ball_velocity_filter_s if tau_s is None else tau_s,
                                             self._own_view(t))

    def _ball_steady_or_coming(self, t, st) -> bool:
        """The ball flies a steady course that does not take it away from the ring, or away
        from it along a line whose end ahead it will not reach before the run-in is done, and
        whose end ahead, where known, it will not reach during the run-in whichever way it
        flies: a run-in may start (config ``max_receding_mps``, ``receding_turn_clear_s``,
        ``turn_clear_s``, ``steady_ball_mps``)."""
        v_slow = self._ball_velocity(t)
        v_fast = self._ball_velocity(t, self.mc.terminal_velocity_filter_s)
        to_turn = self._time_to_turn(t, v_slow)
        if self._heading_speed(st, v_slow) > self.mc.max_receding_mps:
            if to_turn is None or to_turn < self.mc.receding_turn_clear_s:
                return False
        elif to_turn is not None and to_turn < self.mc.turn_clear_s:
            return False
        return math.hypot(*(v_fast - v_slow)[:2]) <= self.mc.steady_ball_mps

    def _time_to_turn(self, t, v_ball: np.ndarray) -> float | None:
        """How long (s) the ball flies on at its speed before the end of its line ahead, where
        both ends are known (perception/line_course.py); None otherwise."""
        est = self._fresh_estimate(t)
        if est is None:
            return None
        to_go = self.course.distance_to_turn(est[0], v_ball)
        if to_go is None:
            return None
        return to_go / math.hypot(v_ball[0], v_ball[1])

    def _path_error(self, t, st, v_ball: np.ndarray) -> float | None:
        """How far round the ball the stand-off still has to circle (rad), or None where it may
        stay (guidance/path_alignment.py): onto the ball's line, modulo a half turn, in calm air
        or with no wind estimate; in wind within the window that keeps the rod's lean in the
        ring's slot on both legs of the ball's line where there is one, else on this leg, or on
        the next one once this one is too near its end for a run-in (``turn_clear_s``): the
        circling round to it is done while no run-in could start anyway, and not after the
        turn, in the few seconds the next leg leaves."""
        est = self._fresh_estimate(t)
        if est is None:
            return None
        to_turn = self._time_to_turn(t, v_ball)
        if to_turn is not None and to_turn < self.mc.turn_clear_s:
            v_ball = -v_ball
        d = est[0] - st.p_W
        bearing = math.atan2(d[1], d[0])
        wind = self.vehicle.wind_estimate()
        if wind is None:
            if math.hypot(v_ball[0], v_ball[1]) < self.mc.path_min_speed_mps:
                return None
            return course_bearing_error(v_ball, bearing)
        max_across = math.radians(self.cfg.manipulator.slot_half_angle_deg - self.mc.lean_margin_deg)
        legs = [air_past_ball_window(v, wind, max_across, self.mc.lean_ref_airspeed_mps, math.radians(self.mc.lean_ref_deg))
                for v in (v_ball, -v_ball)]
        return standoff_error(v_ball, bearing, intersect(*legs) or legs[0], self.mc.path_min_speed_mps)

    def _own_view(self, t) -> bool:
        """One of our own cameras has seen the ball within the lost time-out, and since
        perception last refuted a track: what they saw until then was a decoy, and the peers'
        reports are the ball to fly on."""
        seen = max(self._seen_body_t, self._seen_ee_t)
        return t - seen < self.mc.lost_timeout_s and seen > self._refuted_at

    @staticmethod
    def _heading_speed(st, v_W: np.ndarray) -> float:
        """The component of v_W along the vehicle's heading (m/s)."""
        return float(v_W[0] * math.cos(st.yaw) + v_W[1] * math.sin(st.yaw))


def _held(track) -> bool:
    """A track confirmed by detections, seen in this frame or coasting since."""
    return track is not None and track.state in (TrackState.CONFIRMED, TrackState.COASTING)
