"""The grabber's state machine on its own: scripted camera frames and a recording vehicle, no
physics.  Transitions: report -> take-off -> transit -> track -> approach, a miss and a retry,
the attempt limit, stale reports, a lost link and a ball that leaves the view."""

import math

import numpy as np
import pytest

from aircatch.config.models import CommsConfig
from aircatch.errors import ScenarioError
from aircatch.geometry.pinhole import intrinsics_from_fovy
from aircatch.geometry.rotations import R_BC_FORWARD
from aircatch.messages import BallDetection, BallReport, CameraObservation, GrabReport, PeerState, VehicleState
from aircatch.mission.agent import TargetKnowledge
from aircatch.mission.comms import MessageBus
from aircatch.mission.grabber import GrabberAgent, GrabberOutcome, GrabberState
from aircatch.vehicle.interface import FlightMode, Vehicle

K = intrinsics_from_fovy(640, 480, 43.3)
KNOW = TargetKnowledge(0.18, 1.5)


class RecordingVehicle(Vehicle):
    """Holds still at a pose and records what it is told; the test sets its mode."""

    name = "grabber"

    def __init__(self):
        self.p = np.array([0.0, 0.0, 6.0])
        self.flight_mode = FlightMode.DISARMED
        self.commands, self.positions, self.arm = [], [], 0.0
        self.switch = False
        self.landed_called = False
        self.wind = None
        self.v = np.zeros(3)
        self.q = np.array([1.0, 0, 0, 0])

    def state(self):
        return VehicleState(0.0, self.p.copy(), self.v.copy(), self.q.copy(), np.zeros(3))

    def mode(self):
        return self.flight_mode

    def arm_and_takeoff(self, altitude_m):
        self.flight_mode = FlightMode.TAKEOFF

    def send_body_velocity(self, cmd):
        self.commands.append(cmd)

    def send_position(self, cmd):
        self.positions.append(cmd)

    def hold(self):
        pass

    def land(self):
        self.landed_called = True
        self.flight_mode = FlightMode.LAND

    def lidar_altitude(self):
        return 6.0

    def set_arm_extension(self, extension_m):
        self.arm = extension_m

    def wind_estimate(self):
        return self.wind

    def grab_switch(self):
        return self.switch


class FlyingVehicle(RecordingVehicle):
    """A :class:`RecordingVehicle` that flies its velocity commands at once (level, facing +x)
    when :meth:`fly` is called each tick."""

    def send_body_velocity(self, cmd):
        super().send_body_velocity(cmd)
        self.v = np.array(cmd.v_B, float)

    def fly(self, dt):
        self.p = self.p + self.v * dt

    def lidar_altitude(self):
        return self.p[2]  # over flat ground at the EKF's origin


class ScriptedCamera:
    """Sees the ball at range ``r(t)`` ahead and ``y(t)`` to its left while ``visible(t)``."""

    def __init__(self, name, r, visible, y=lambda t: 0.0, z=lambda t: 0.0):
        self.name, self.r, self.visible, self.y, self.z = name, r, visible, y, z
        self.next_t = 0.0

    def observe(self, t):
        if t + 1e-9 < self.next_t:
            return None
        self.next_t += 1 / 30
        dets = ()
        if self.visible(t):
            r, y, z = self.r(t), self.y(t), self.z(t)
            d = 2 * K.fy * math.tan(math.asin(0.09 / math.hypot(r, y, z)))
            dets = (BallDetection(t, K.cx - K.fx * y / r, K.cy - K.fy * z / r, d, 1.0, False, np.eye(2) * 0.25, 0.3),)
        # The scripted vehicle sits level at the origin facing +x: so does each camera.
        return CameraObservation(t, self.name, dets, K, R_BC_FORWARD, np.zeros(3), R_WB=np.eye(3), p_WB=np.zeros(3))


# The landing's look round its footprint off, for the tests of what comes before it.
NO_SURVEY = {"survey_radius_m": 0.0}


def _grabber(make_scenario, body_visible, ee_visible, r_body=lambda t: 3.5, r_ee=lambda t: 1.5,
             wait=True, y=lambda t: 0.0, body_camera=None, landing=None, z_body=lambda t: 0.0, know=KNOW, **mission):
    sc = make_scenario(uavs=[{"name": "grabber", "role": "grabber", "manipulator": {},
                              "grabber": {"time_limit_s": 60.0, **mission}, "landing": landing or {},
                              "cameras": [{"name": "body", "position_m": [0.1, 0, 0.2]},
                                          {"name": "ee", "mount": "end_effector"}]}],
                       comms=CommsConfig(drop_rate=0.0, latency_jitter_s=0.0).model_dump())
    bus = MessageBus(sc.comms, np.random.default_rng(0))
    veh = RecordingVehicle()
    cams = {"body": body_camera or ScriptedCamera("body", r_body, body_visible, y, z_body),
            "ee": ScriptedCamera("ee", r_ee, ee_visible, y)}
    agent = GrabberAgent(sc.uavs[0], veh, cams, bus, know, 20.0, initial_guess_W=np.array([8.0, 0, 6.0]),
                         wait_for_report=wait)
    bus.register("tracker")
    return agent, veh, bus


def _run(agent, veh, t0, t1, before=None):
    t = t0
    while t < t1:
        if before:
            before(t)
        agent.tick(t)
        if veh.flight_mode == FlightMode.TAKEOFF:
            veh.flight_mode = FlightMode.HOLD
        if veh.flight_mode == FlightMode.LAND:
            veh.flight_mode = FlightMode.LANDED
        t = round(t + 0.01, 6)
    return t


def _states(agent):
    return [s.split(":")[0] for _, s in agent.log]


@pytest.mark.parametrize("in_air", [True, False])
def test_waits_for_a_report_then_flies_to_it_and_tracks(make_scenario, in_air):
    agent, veh, bus = _grabber(make_scenario, body_visible=lambda t: t > 3.0, ee_visible=lambda t: False,
                               wait_in_air=in_air)
    _run(agent, veh, 0.0, 1.0)
    # In the air it has climbed and holds there (the test's autopilot ends a take-off at once);
    # on the ground it has not armed.
    assert agent.state == GrabberState.WAIT
    assert veh.flight_mode == (FlightMode.HOLD if in_air else FlightMode.DISARMED)
    bus.send(1.0, "tracker", BallReport(1.0, "tracker", np.array([30.0, 0, 6]), np.zeros(3), np.eye(3) * 0.1, 1))
    t = _run(agent, veh, 1.0, 2.0)
    assert "takeoff" in _states(agent) and agent.state == GrabberState.TRANSIT
    goal = veh.positions[-1].p_W
    assert goal[0] == pytest.approx(30.0 - 5.5, abs=0.3)  # stops the stand-off short of the ball
    assert not veh.commands
    _run(agent, veh, t, 4.0)
    assert agent.state == GrabberState.TRACK


def test_a_ball_seen_far_off_is_flown_to_in_transit_and_tracked_once_near(make_scenario):
    """The body camera sees the ball 20 m out: the transit flies on towards it (position
    set-points at the autopilot's speed, aimed at our own sighting of it), and eq. 3 takes over
    inside the hand-over range (8 m).  Handed over at first sight, eq. 3 closed at 1-2 m/s."""
    closing, handover_m = 1.5, 8.0
    agent, veh, bus = _grabber(make_scenario, body_visible=lambda t: True, ee_visible=lambda t: False,
                               r_body=lambda t: 20.0 - closing * max(t - 2.0, 0.0), wait=False)
    t = _run(agent, veh, 0.0, 2.0)
    assert agent.state == GrabberState.TRANSIT and not veh.commands
    goal = veh.positions[-1].p_W
    assert goal[0] == pytest.approx(20.0 - 5.5, abs=0.5)  # the stand-off short of what it sees
    at = 2.0 + (20.0 - handover_m) / closing  # when the range is the hand-over range
    t = _run(agent, veh, t, at - 0.5)
    assert agent.state == GrabberState.TRANSIT
    _run(agent, veh, t, at + 0.5)
    assert agent.state == GrabberState.TRACK


def test_a_transit_onto_a_ball_coming_its_way_brakes_on_the_guards_curve(make_scenario):
    """Flying to the stand-off at 5 m/s with the ball coming the other way at 2 m/s, 9 m apart:
    the position set-point would be met at 7 m/s of closing (collaborative trial 181).  The
    command becomes a velocity that closes on the ball no faster than braking at the separation
    guard's deceleration sheds before the minimum tracking range."""
    agent, veh, bus = _grabber(make_scenario, body_visible=lambda t: False, ee_visible=lambda t: False)
    ball, v_ball = np.array([9.0, 0.0, 6.0]), np.array([-2.0, 0.0, 0.0])
    bus.send(1.0, "tracker", BallReport(1.0, "tracker", ball, v_ball, np.eye(3) * 0.01, 1))
    moving = VehicleState(0.0, veh.p.copy(), np.array([5.0, 0.0, 0.0]), np.array([1.0, 0, 0, 0]), np.zeros(3))
    veh.state = lambda: moving
    _run(agent, veh, 1.0, 1.2)
    assert agent.state == GrabberState.TRANSIT and veh.commands
    d = float(np.linalg.norm(ball + v_ball * 0.2 - veh.p))
    allowed = math.sqrt(agent.cfg.separation.braking_decel_mps2 * (d - agent.mc.track_min_range_m))
    v = veh.commands[-1].v_B
    assert v[0] - v_ball[0] <= allowed + 0.05
    # Far from the ball, the same transit is a position set-point for the autopilot.
    far = _grabber(make_scenario, body_visible=lambda t: False, ee_visible=lambda t: False)
    far[2].send(1.0, "tracker", BallReport(1.0, "tracker", np.array([40.0, 0.0, 6.0]), v_ball, np.eye(3) * 0.01, 1))
    far[1].state = lambda: moving
    _run(far[0], far[1], 1.0, 1.2)
    assert far[1].positions and not far[1].commands


def test_a_transit_within_reach_of_the_balls_guard_is_shaped_by_it_from_the_start(make_scenario):
    """At rest 15 m from a ball coming its way at 2 m/s, nothing breaks the guard's curve yet;
    a position set-point would have the autopilot accelerate at 4 m/s^2 towards it, and its jerk
    limit carry the vehicle 2-3 m/s past the guard's command once that took over
    (collaborative_windy 181, 198).  Within the distance at which the curve allows the
    guidance's top speed, the transit is flown as guarded velocities from the start."""
    agent, veh, bus = _grabber(make_scenario, body_visible=lambda t: False, ee_visible=lambda t: False)
    ball, v_ball = np.array([15.0, 0.0, 6.0]), np.array([-2.0, 0.0, 0.0])
    bus.send(1.0, "tracker", BallReport(1.0, "tracker", ball, v_ball, np.eye(3) * 0.01, 1))
    _run(agent, veh, 1.0, 1.5)
    assert agent.state == GrabberState.TRANSIT and veh.commands and not veh.positions
    for c in veh.commands:
        d = float(np.linalg.norm(ball + v_ball * (c.t - 1.0) - veh.p))
        allowed = math.sqrt(agent.cfg.separation.braking_decel_mps2 * (d - agent.mc.track_min_range_m))
        assert c.v_B[0] - v_ball[0] <= allowed + 0.05


def test_a_ball_long_out_of_sight_is_looked_for_near_where_it_was_and_at_its_height(make_scenario):
    """The last estimate says the ball sinks and flies off at 3.5 m/s: flying after it for the
    whole transit memory sent a grabber tens of metres away and into the ground."""
    agent, veh, bus = _grabber(make_scenario, body_visible=lambda t: False, ee_visible=lambda t: False)
    p0, v0 = np.array([20.0, 0.0, 6.5]), np.array([-3.5, -0.6, -3.6])
    bus.send(1.0, "tracker", BallReport(1.0, "tracker", p0, v0, np.eye(3) * 0.01, 1))
    _run(agent, veh, 1.0, 16.0)
    goals = [c.p_W for c in veh.positions if c.t > 1.0 + agent.mc.stale_report_s]
    assert goals
    stale = agent.mc.stale_report_s
    ahead = p0[:2] + v0[:2] * stale
    for goal in goals:
        # Level, at the ball's last height less the body camera's (which transit aims at) ...
        assert goal[2] == pytest.approx(p0[2] - agent.body_cam_height, abs=1e-6)
        # ... and no further along its last velocity than a report stays fresh.
        assert np.hypot(*(goal[:2] - ahead)) <= agent.mc.track_range_m + 2.0 + 1e-6


def test_stale_report_does_not_start_the_mission_and_lost_link_times_out(make_scenario):
    agent, veh, bus = _grabber(make_scenario, body_visible=lambda t: False, ee_visible=lambda t: False,
                               time_limit_s=20.0, landing=NO_SURVEY)
    bus.send(9.0, "tracker", BallReport(1.0, "tracker", np.array([10.0, 0, 6]), np.zeros(3), np.eye(3), 1))
    # The time limit runs from the agent's first tick (9 s).
    _run(agent, veh, 9.0, 30.0)
    assert agent.perception.reports_rejected == 1
    assert "takeoff" not in _states(agent)
    assert agent.outcome == GrabberOutcome.LOST and veh.landed_called


def test_miss_backs_off_and_retries_until_the_attempt_limit(make_scenario):
    # The ball is always in the body camera at the stand-off; the end-effector camera sees it
    # for a while, then it slips out of view without the switch closing: a miss, every time.
    agent, veh, _ = _grabber(make_scenario, body_visible=lambda t: True,
                             ee_visible=lambda t: (t % 8.0) < 5.0, wait=False, max_attempts=2)
    _run(agent, veh, 0.0, 50.0)
    states = _states(agent)
    assert states.count("approach") == 2 and states.count("backoff") == 2
    assert agent.outcome == GrabberOutcome.MISSED and agent.attempts == 2
    assert veh.arm == 0.0 and veh.landed_called


def test_closed_switch_confirms_the_grab_and_reports_it(make_scenario):
    agent, veh, bus = _grabber(make_scenario, body_visible=lambda t: True, ee_visible=lambda t: True, wait=False)
    t = _run(agent, veh, 0.0, 10.0)
    assert agent.state == GrabberState.APPROACH
    # A short bounce of the switch is not a grab.
    veh.switch = True
    t = _run(agent, veh, t, t + 0.1)
    veh.switch = False
    t = _run(agent, veh, t, t + 0.5)
    assert agent.state == GrabberState.APPROACH
    veh.switch = True
    t = _run(agent, veh, t, t + 0.6)
    assert agent.state == GrabberState.EGRESS and agent.outcome == GrabberOutcome.CAPTURED
    got = bus.receive(t + 1.0, "tracker")
    assert any(isinstance(m, GrabReport) and m.grabbed for m in got)
    # Egress brakes gently: forward speed commands never increase.
    t = _run(agent, veh, t, t + 2.0)
    fwd = [c.v_B[0] for c in veh.commands if c.t >= agent.capture_t]
    assert len(fwd) > 10
    assert all(b <= a + 1e-9 for a, b in zip(fwd, fwd[1:]))
    # The report is a datagram: it is sent again while the grabber is still on its way down.
    again = [m for m in bus.receive(t + 1.0, "tracker") if isinstance(m, GrabReport)]
    assert len(again) >= 2 and all(m.grabbed for m in again)


def test_a_ball_that_falls_into_the_basket_while_tracking_is_a_capture(make_scenario):
    """Knocked off its rod close in, a ball can land in the basket outside any run-in: the
    switch says so, and the grabber reports the grab, sinks under the rod and lands."""
    agent, veh, bus = _grabber(make_scenario, body_visible=lambda t: True, ee_visible=lambda t: False,
                               wait=False)
    t = _run(agent, veh, 0.0, 6.0)
    assert agent.state == GrabberState.TRACK and agent.outcome is None
    veh.switch = True
    t = _run(agent, veh, t, t + 1.0)
    assert agent.outcome == GrabberOutcome.CAPTURED and agent.state == GrabberState.EGRESS
    assert any(isinstance(m, GrabReport) and m.grabbed for m in bus.receive(t + 1.0, "tracker"))
    assert veh.commands[-1].v_B[2] < 0.0
    _run(agent, veh, t, t + 40.0)  # the egress, then the look round the landing spot
    assert veh.landed_called and agent.state == GrabberState.DONE


def test_a_ball_settling_in_the_basket_is_a_grab_and_the_grabber_sinks_under_the_rod_at_once(make_scenario):
    agent, veh, bus = _grabber(make_scenario, body_visible=lambda t: True, ee_visible=lambda t: True, wait=False)
    t = _run(agent, veh, 0.0, 10.0)
    assert agent.state == GrabberState.APPROACH
    n0 = len(veh.commands)
    # The switch closes, opens for a moment as the ball rolls in the basket, and closes again:
    # 0.15 s + 0.2 s closed within the window is a grab.
    veh.switch = True
    t = _run(agent, veh, t, t + 0.15)
    # From the first closing, before any confirmation, the grabber is sinking.
    assert all(c.v_B[2] < 0 for c in veh.commands[n0 + 1:])
    veh.switch = False
    t = _run(agent, veh, t, t + 0.1)
    assert agent.state == GrabberState.APPROACH and agent.outcome is None
    veh.switch = True
    t = _run(agent, veh, t, t + 0.25)
    assert agent.state == GrabberState.EGRESS and agent.outcome == GrabberOutcome.CAPTURED


class RunIn:
    """The end-effector camera's view of a run-in: the ball closes at the closing speed from
    the start of the approach and leaves the view at ``lost_at_m``."""

    def __init__(self, closing_mps=1.4, lost_at_m=0.5):
        self.agent, self.t0 = None, None
        self.closing, self.lost_at = closing_mps, lost_at_m

    def _since(self, t):
        if self.t0 is None and self.agent is not None and self.agent.state == GrabberState.APPROACH:
            self.t0 = t
        return 0.0 if self.t0 is None else t - self.t0

    def r(self, t):
        return max(1.5 - self.closing * self._since(t), 0.2)

    def visible(self, t):
        return self.r(t) > self.lost_at


def test_a_ball_not_in_the_basket_when_due_is_a_miss_at_once_and_the_grabber_backs_off_downwards(make_scenario):
    run_in = RunIn(lost_at_m=0.3)
    agent, veh, _ = _grabber(make_scenario, body_visible=lambda t: True, ee_visible=run_in.visible, r_ee=run_in.r,
                             wait=False)
    run_in.agent = agent
    _run(agent, veh, 0.0, 14.0)
    assert "approach" in _states(agent) and "backoff" in _states(agent)
    lost = run_in.t0 + (1.5 - run_in.lost_at) / run_in.closing
    backoff_t = next(t for t, s in agent.log if s.startswith("backoff"))
    # The ball, 0.3 m out when last seen at 1.3 m/s, was due at the switch (6 cm behind this
    # camera) about 0.3 s later; the miss is called within the margin after that, not a second
    # after the ball was lost.
    assert lost + 0.3 < backoff_t < lost + 0.8
    # Backing off goes back and down, under where the freed rod swings.
    first = [c for c in veh.commands if backoff_t <= c.t < backoff_t + 0.5]
    assert first and all(c.v_B[0] < 0 and c.v_B[2] < 0 for c in first)


def test_guidance_keeps_its_rate_on_a_clock_that_starts_late(make_scenario):
    # An onboard clock starts at the computer's time, not at 0: the agent runs one guidance step
    # at 20 Hz from there, not the thousands it "missed" back to back.
    agent, veh, _ = _grabber(make_scenario, lambda t: False, lambda t: False, wait=False)
    steps = []
    agent.step = lambda t: steps.append(t)
    _run(agent, veh, 5000.0, 5001.0)
    assert 19 <= len(steps) <= 21
    assert min(np.diff(steps)) > 0.04


def test_a_ball_closing_inside_the_minimum_range_while_tracking_backs_the_grabber_off(make_scenario):
    # The stand-off is 3.5 m; a ball seen at 1.5 m is coming in faster than the range loop backs
    # away (a target turning round at its line's end): back off before it reaches the arm.
    agent, veh, _ = _grabber(make_scenario, body_visible=lambda t: True, ee_visible=lambda t: False,
                             r_body=lambda t: 1.5, wait=False)
    _run(agent, veh, 0.0, 3.0)
    why = [s for _, s in agent.log if s.startswith("backoff")]
    assert why and "from the body camera while tracking" in why[0]
    assert agent.attempts == 0


def test_a_ball_that_leaves_the_frame_closing_in_while_tracking_backs_the_grabber_off(make_scenario):
    # Held at the stand-off, the ball comes in at 2 m/s and leaves the body camera's frame at
    # 2.6 m (above it, as the grabber arrives from transit below it: collaborative_windy trial
    # 110).  Unseen, it is no further: the world estimate of our own sightings carries it in,
    # and the grabber backs off before the ball is within a metre (the old guard needed a
    # sighting, and the grabber held station until the ball struck it).
    def r(t):
        return 3.5 - 2.0 * max(t - 3.0, 0.0)

    agent, veh, _ = _grabber(make_scenario, body_visible=lambda t: r(t) > 2.6, ee_visible=lambda t: False,
                             r_body=r, wait=False)
    # The scripted cameras sit at the origin: so does the vehicle here.
    veh.p = np.zeros(3)
    _run(agent, veh, 0.0, 4.5)
    backoffs = [(t, s) for t, s in agent.log if s.startswith("backoff")]
    assert backoffs, agent.log
    t_back, why = backoffs[0]
    assert "from the body camera while tracking" in why
    assert 3.45 < t_back < 3.0 + (3.5 - 1.0) / 2.0


def test_minimum_ranges_above_their_setpoints_are_rejected_by_name(make_scenario):
    with pytest.raises(ScenarioError, match="track_min_range_m"):
        _grabber(make_scenario, lambda t: False, lambda t: False, track_min_range_m=4.0)
    with pytest.raises(ScenarioError, match="align_min_range_m"):
        _grabber(make_scenario, lambda t: False, lambda t: False, align_min_range_m=2.5)
    with pytest.raises(ScenarioError, match="path_realign_deg"):
        _grabber(make_scenario, lambda t: False, lambda t: False, path_realign_deg=10.0)
    with pytest.raises(ScenarioError, match="approach_abort_across_m"):
        _grabber(make_scenario, lambda t: False, lambda t: False, approach_abort_across_m=0.05)


def test_no_run_in_on_a_ball_flying_away_from_the_ring_until_it_comes_back(make_scenario):
    # Lined up behind a ball that recedes at 0.8 m/s: at its line's end it would turn round
    # into the ring faster than the fed-forward velocity follows, so the grabber holds the
    # line.  Once the ball has turned and comes back at 0.5 m/s, the run-in starts.
    def r(t):
        return 2.8 + 0.8 * min(max(t - 6.0, 0.0), 3.0) - 0.5 * max(t - 9.0, 0.0)

    agent, veh, _ = _grabber(make_scenario, body_visible=lambda t: t < 8.0, ee_visible=lambda t: t > 7.5,
                             r_body=r, r_ee=r, wait=False)
    t = _run(agent, veh, 0.0, 9.0)
    assert agent.state == GrabberState.ALIGN and "approach" not in _states(agent)
    _run(agent, veh, t, 13.0)
    start = next(t for t, s in agent.log if s.startswith("approach"))
    assert 9.0 < start < 13.0


def _learn_line(agent, samples):
    """Feed the grabber's line course each (x, vx) of the ball for two of its persistence
    times, as a minute of flight before the test's own."""
    t = -60.0
    for x, vx in samples:
        for _ in range(2):
            agent.course.update(t, np.array([x, 0.0, 6.0]), np.array([vx, 0.0, 0.0]))
            t += agent.course.params.persist_s


def test_a_run_in_from_behind_goes_ahead_when_the_lines_far_end_is_far(make_scenario):
    # The same ball receding at 0.8 m/s, on a line whose ends the grabber has seen it turn at
    # (40 m ahead and 10 m behind): the end ahead is a minute away, the run-in starts at once
    # instead of after the turn.
    def r(t):
        return 2.8 + 0.8 * min(max(t - 6.0, 0.0), 3.0) - 0.5 * max(t - 9.0, 0.0)

    agent, veh, _ = _grabber(make_scenario, body_visible=lambda t: t < 8.0, ee_visible=lambda t: t > 7.5,
                             r_body=r, r_ee=r, wait=False)
    _learn_line(agent, [(-5.0, -1.0), (-10.0, -0.6), (-5.0, 1.0), (40.0, 0.6), (30.0, -1.0)])
    agent.course.update(0.0, np.array([5.0, 0.0, 6.0]), np.array([1.0, 0.0, 0.0]))
    assert agent.course.distance_to_turn(np.array([5.0, 0.0]), np.array([0.8, 0.0])) == pytest.approx(35.0)
    _run(agent, veh, 0.0, 9.0)
    assert "approach" in _states(agent)


@pytest.mark.parametrize("end_x, goes", [(2.5, False), (-30.0, True)])
def test_no_run_in_on_a_ball_coming_up_to_its_lines_end(make_scenario, end_x, goes):
    # A ball coming our way at 0.6 m/s along a line whose ends the grabber has seen it turn at.
    # With the end ahead 1.4 m beyond it as the end-effector camera takes it (2.3 s), it would
    # slow into its turn during the run-in: the grabber holds the line.  With the end 34 m on,
    # the run-in starts.
    def r(t):
        return 6.0 - 0.6 * max(t - 4.0, 0.0)

    agent, veh, _ = _grabber(make_scenario, body_visible=lambda t: t < 8.0, ee_visible=lambda t: t > 7.5,
                             r_body=r, r_ee=r, wait=False)
    _learn_line(agent, [(20.0, 1.0), (25.0, 0.6), (20.0, -1.0), (end_x, -0.6), (10.0, 1.0)])
    _run(agent, veh, 0.0, 10.0)
    assert ("approach" in _states(agent)) == goes, agent.log


@pytest.mark.parametrize("wind, lines_up", [(None, True), ((-6.0, 0.0, 0.0), True), ((0.0, -6.0, 0.0), False),
                                             ((1.5, 0.0, 0.0), True)])
def test_in_wind_the_grabber_lines_up_only_downwind_of_the_ball(make_scenario, wind, lines_up):
    # A still ball 3.5 m ahead (+x).  In calm air, in a head wind (the air moving west, past the
    # ball towards us) or in a tail wind too light to lean the rod, the grabber lines up where it
    # is.  With the air moving south, the rod leans across the basket: it circles to the south
    # of the ball (to its right) and does not line up from here.
    agent, veh, _ = _grabber(make_scenario, body_visible=lambda t: True, ee_visible=lambda t: True, r_ee=lambda t: 2.8,
                             wait=False)
    veh.wind = None if wind is None else np.array(wind)
    _run(agent, veh, 0.0, 8.0)
    assert ("align" in _states(agent)) == lines_up
    sideways = [c.v_B[1] for c in veh.commands[-50:]]
    if lines_up:
        assert max(abs(v) for v in sideways) < 0.2
    else:
        assert max(sideways) < -1.0


def test_no_run_in_on_a_ball_whose_speed_keeps_changing(make_scenario):
    # A ball surging 0.6 m to and fro the run-in's line (a rod swinging along it, a target
    # speeding up out of its turn-round): the fed-forward velocity cannot keep up with it, so
    # the ring is held at the alignment range however well it lines up.
    def r(t):
        return 3.0 + 0.6 * math.sin(math.pi * t)

    agent, veh, _ = _grabber(make_scenario, body_visible=lambda t: t < 6.0, ee_visible=lambda t: t > 5.5,
                             r_body=r, r_ee=r, wait=False, max_receding_mps=100.0)
    _run(agent, veh, 0.0, 20.0)
    assert agent.state == GrabberState.ALIGN and "approach" not in _states(agent)


def test_lining_up_gives_way_to_circling_when_the_ball_sets_off_across_the_line_of_sight(make_scenario):
    # Lining up began on a ball too slow for its course to count; it sets off sideways at
    # 0.8 m/s.  The ring cannot hold a ball crossing its line at that speed: the grabber goes
    # back to tracking (which circles onto the ball's line) instead of waiting in vain.
    agent, veh, _ = _grabber(make_scenario, body_visible=lambda t: t < 7.6, ee_visible=lambda t: t > 7.5,
                             r_body=lambda t: 2.8, r_ee=lambda t: 2.8, y=lambda t: 0.8 * max(t - 7.5, 0.0),
                             wait=False)
    _run(agent, veh, 0.0, 9.5)
    states = _states(agent)
    assert states[-2:] == ["align", "track_ball"] and "approach" not in states
    assert "off the line of sight" in agent.log[-1][1]


class DroneAndBallCamera(ScriptedCamera):
    """A :class:`ScriptedCamera` that also finds the ball's drone, its rod's length above it, in
    every frame, and misses the ball in every third."""

    def observe(self, t):
        obs = super().observe(t)
        if obs is None:
            return None
        r = self.r(t)
        w = K.fx * KNOW.drone_width_m / r
        v = K.cy - K.fy * KNOW.rod_length_m / r
        box = (K.cx - w / 2, v - w / 4, K.cx + w / 2, v + w / 4, 0.9)
        frame = round(t * 30)
        return CameraObservation(obs.t, obs.camera, () if frame % 3 == 0 else obs.detections, K, obs.R_WC,
                                 obs.p_W, drone_boxes=(box,), drone_checked=True, R_WB=obs.R_WB, p_WB=obs.p_WB)


def test_a_ball_missed_for_a_frame_is_still_the_target_while_its_drone_is_in_view(make_scenario):
    # At 3.5 m the ball is well inside the switch's range: a frame in which the detector misses
    # it must not hand the guidance to the drone's box (a range from its width, known to 25 %).
    agent, veh, _ = _grabber(make_scenario, body_visible=lambda t: True, ee_visible=lambda t: False, wait=False,
                             body_camera=DroneAndBallCamera("body", lambda t: 3.5, lambda t: True))
    targets = []

    def watch(t):
        if agent.state == GrabberState.TRACK:
            targets.append(agent.switch.current.value)

    _run(agent, veh, 0.0, 4.0, before=watch)
    ball_since = targets.index("ball")
    assert len(targets) - ball_since > 200
    assert set(targets[ball_since:]) == {"ball"}


def test_a_ball_lost_from_view_as_it_comes_in_while_lining_up_backs_the_grabber_off(make_scenario):
    # Lined up behind a receding ball that turns round and comes back at 3 m/s: the end-effector
    # camera loses it 2 m out.  Its coasting track still says where it is going: inside the
    # minimum range the grabber backs off, rather than holding station on a ball about to hit
    # the ring (moving trial 23: struck by the rod 1.5 s after the camera lost it).
    def r(t):
        return 2.8 + 0.8 * min(max(t - 6.0, 0.0), 3.0) - 3.0 * max(t - 9.0, 0.0)

    lost_t = 9.0 + (5.2 - 2.0) / 3.0
    agent, veh, _ = _grabber(make_scenario, body_visible=lambda t: t < 8.0,
                             ee_visible=lambda t: 7.5 < t < lost_t, r_body=r, r_ee=r, wait=False)
    _run(agent, veh, 0.0, lost_t + 1.0)
    states = _states(agent)
    assert "approach" not in states and states[-1] == "backoff"
    t_back, why = agent.log[-1]
    assert "coasting" in why and lost_t < t_back < lost_t + 0.6


@pytest.mark.parametrize("body_sees, backs_off", [(False, True), (True, False)])
def test_a_ball_out_of_both_cameras_view_while_lining_up_is_not_flown_on_blind(make_scenario, body_sees,
                                                                              backs_off):
    # Lined up 2.8 m from a still ball, the end-effector camera loses it for a second (a pitch
    # that puts it out of frame).  Unseen by both cameras, the coasting track is only the ball's
    # last motion: the grabber backs off within align_blind_s.  With the body camera still on
    # it, it holds the line.
    lost = (8.0, 9.0)
    agent, veh, _ = _grabber(make_scenario, body_visible=lambda t: body_sees or t < 7.0,
                             ee_visible=lambda t: t > 6.5 and not lost[0] <= t < lost[1],
                             r_body=lambda t: 3.5, r_ee=lambda t: 2.8, wait=False, align_settle_s=5.0)
    _run(agent, veh, 0.0, lost[1])
    backoffs = [(t, why) for t, why in agent.log if why.startswith("backoff")]
    assert bool(backoffs) == backs_off, agent.log
    if backs_off:
        t_back, why = backoffs[0]
        assert "unseen by both cameras" in why
        assert t_back == pytest.approx(lost[0] + agent.mc.align_blind_s, abs=0.1)


def test_tracking_sinks_no_lower_than_a_ball_of_the_targets_could_hang(make_scenario):
    # The body camera's track is 1.5 m below it at the stand-off: lower than the rules let the
    # target's ball hang (5.4 m over the ground, less perception's 1 m margin, the body camera
    # 0.2 m above the vehicle's origin: a floor at 4.2 m).  Perception refutes such a track after
    # its patience; until then the grabber follows it down no further than the floor (the decoy
    # on the pole led a grabber 3 m down onto a roof: collaborative_decoys 178).
    know = TargetKnowledge(0.18, 1.5, lowest_ball_m=5.4)
    for z, floored in [(4.3, True), (9.0, False)]:
        agent, veh, _ = _grabber(make_scenario, body_visible=lambda t: True, ee_visible=lambda t: False,
                                 z_body=lambda t: -1.5, wait=False, know=know)
        veh.p = np.array([0.0, 0.0, z])
        veh.lidar_altitude = lambda z=z: z
        tracked = set()
        _run(agent, veh, 0.0, 4.0, before=lambda t: agent.state == GrabberState.TRACK and tracked.add(round(t, 6)))
        tracking = [c for c in veh.commands if round(c.t, 6) in tracked]
        floor = 5.4 - 1.0 - agent.body_cam_height
        least = agent.cfg.autopilot.pos_z_p * (floor - z)
        assert tracking
        if floored:
            assert all(c.v_B[2] >= least - 1e-9 for c in tracking) and min(c.v_B[2] for c in tracking) < 0.0
        else:
            assert min(c.v_B[2] for c in tracking) == pytest.approx(-agent.cfg.guidance.max_climb_mps)


def test_a_report_of_a_ball_under_the_ground_does_not_fly_the_grabber_into_it(make_scenario):
    # A wrong estimate (moving trial 32: 4 m under the ground) makes a transit goal no lower than
    # the guidance floor over the ground beneath the grabber: far off, as the autopilot's
    # position set-point; near, where the ball's guard shapes the flight, as the velocity that
    # closes on the floor and no lower.
    for x, as_positions in [(30.0, True), (12.0, False)]:
        agent, veh, bus = _grabber(make_scenario, body_visible=lambda t: False, ee_visible=lambda t: False)
        bus.send(1.0, "tracker", BallReport(1.0, "tracker", np.array([x, 0, -4.0]), np.zeros(3), np.eye(3) * 0.1, 1))
        _run(agent, veh, 1.0, 4.0)
        floor = veh.p[2] - veh.lidar_altitude() + agent.cfg.guidance.min_altitude_m
        if as_positions:
            assert veh.positions and not veh.commands
            assert min(c.p_W[2] for c in veh.positions) == pytest.approx(floor)
        else:
            assert veh.commands and not veh.positions
            sink = agent.cfg.autopilot.pos_z_p * (floor - veh.p[2])
            assert min(c.v_B[2] for c in veh.commands) == pytest.approx(max(sink, -agent.cfg.guidance.max_climb_mps))


def test_a_run_in_with_the_ball_drifting_off_its_line_is_abandoned(make_scenario):
    # Lined up on a still ball, the run-in starts; then the ball sets off sideways at 1 m/s (a
    # target turning round, a gust): past 0.25 m off the line the ring cannot make up the
    # offset before it arrives, and the grabber backs off instead of flying on into it.
    drift_from = [math.inf]
    agent, veh, _ = _grabber(make_scenario, body_visible=lambda t: t < 8.0, ee_visible=lambda t: t > 7.5,
                             r_body=lambda t: 2.8, r_ee=lambda t: 2.8, wait=False,
                             y=lambda t: 1.0 * max(t - drift_from[0], 0.0))
    t = _run(agent, veh, 0.0, 10.0)
    start = next(ts for ts, s in agent.log if s.startswith("approach"))
    drift_from[0] = t + 0.2
    _run(agent, veh, t, 12.0)
    back = [(ts, s) for ts, s in agent.log if s.startswith("backoff")]
    assert back and "off the run-in line" in back[0][1]
    assert start < t and drift_from[0] < back[0][0] < drift_from[0] + 0.5


def test_after_the_grab_the_grabber_levels_out_of_a_peers_column_before_it_lands(make_scenario):
    # The autopilot's descent is filtered by no guard: with the tracker 1.5 m beside it (coming
    # down over the target, collaborative trial 96), the grabber first moves level away from it.
    agent, veh, bus = _grabber(make_scenario, body_visible=lambda t: True, ee_visible=lambda t: True, wait=False,
                               landing=NO_SURVEY)
    t = _run(agent, veh, 0.0, 10.0)
    assert agent.state == GrabberState.APPROACH
    veh.switch = True
    t = _run(agent, veh, t, t + 0.6)
    assert agent.state == GrabberState.EGRESS

    def tracker_beside(tt):
        # Broadcast at 10 Hz, as the peers' own-state stream.
        if abs(tt * 10 - round(tt * 10)) < 1e-6:
            bus.send(tt, "tracker", PeerState(tt, "tracker", veh.p + np.array([0.0, 1.5, 2.0]), np.zeros(3),
                                              False, round(tt * 10)))

    t = _run(agent, veh, t, t + 8.0, before=tracker_beside)
    assert not veh.landed_called
    # The last command of each tick is the one flown.
    flown = {c.t: c for c in veh.commands if c.t > t - 2.0}
    # Heading +x: away from a peer on its left is to the right, level.
    assert flown and all(c.v_B[1] < -1.0 and c.v_B[2] == 0.0 for c in flown.values())
    # Once the peer has gone from its column, it lands.
    _run(agent, veh, t, t + 5.0)
    assert veh.landed_called


def test_after_the_grab_the_grabber_does_not_come_down_on_a_roof(make_scenario):
    # The rangefinder sees something 3 m under a grabber 6 m over the EKF's origin: a building's
    # roof (collaborative_decoys: a capture, then a landing on the red roof).  It moves back
    # level until the ground is under it, half a second more, and lands.
    agent, veh, bus = _grabber(make_scenario, body_visible=lambda t: True, ee_visible=lambda t: True, wait=False,
                               landing=NO_SURVEY)
    t = _run(agent, veh, 0.0, 10.0)
    veh.switch = True
    t = _run(agent, veh, t, t + 0.6)
    assert agent.state == GrabberState.EGRESS
    roof = {"until": math.inf}
    veh.lidar_altitude = lambda: 3.0 if agent_t["t"] < roof["until"] else 6.0
    agent_t = {"t": t}
    t = _run(agent, veh, t, t + 8.0, before=lambda tt: agent_t.update(t=tt))
    assert not veh.landed_called
    flown = {c.t: c for c in veh.commands if c.t > t - 2.0}
    assert flown and all(c.v_B[0] < -1.0 and c.v_B[2] == 0.0 for c in flown.values())
    roof["until"] = t + 1.0
    _run(agent, veh, t, t + 1.4, before=lambda tt: agent_t.update(t=tt))
    assert not veh.landed_called
    _run(agent, veh, t + 1.4, t + 3.0, before=lambda tt: agent_t.update(t=tt))
    assert veh.landed_called


def _landing_after_a_spell(make_scenario, spell=None):
    """When a grabber over flat ground 6 m down sends LAND after its grab, having first flown
    a 4 s spell in which ``spell(veh, s)`` sets its vehicle at ``s`` seconds in (None: not
    within 10 s of the grab).  After the spell it flies level, its rangefinder on the ground."""
    agent, veh, bus = _grabber(make_scenario, body_visible=lambda t: True, ee_visible=lambda t: True, wait=False,
                               landing=NO_SURVEY)
    t = _run(agent, veh, 0.0, 1.0)
    t = _run(agent, veh, t, t + 4.0, before=lambda tt: spell and spell(veh, tt - 1.0))
    veh.q = np.array([1.0, 0, 0, 0])
    veh.lidar_altitude = lambda: 6.0
    t = _run(agent, veh, t, 10.0)
    assert agent.state == GrabberState.APPROACH
    veh.switch = True
    end = t + 10.0
    while not veh.landed_called and t < end:
        t = _run(agent, veh, t, t + 0.01)
    return t if veh.landed_called else None


@pytest.mark.parametrize("pitch_deg", [30.0, 50.0])
def test_a_tilted_rangefinder_does_not_sink_the_ground_and_turn_it_into_a_roof(make_scenario, pitch_deg):
    # The rangefinder measures along the body's -z: pitched in a hard transit (32 deg in
    # collaborative_decoys 125) it reads the slant range to the ground.  Taken as a height, the
    # ground the grabber follows sank 1.4 m, the true ground then read as a roof, and the
    # landing's way out flew it 10 s away from that "roof" onto the real one.  Corrected by the
    # tilt (and past 45 deg not taken at all), the ground stays put: after the grab the grabber
    # lands when it would have without the tilted spell.
    pitch = math.radians(pitch_deg)

    def pitched(veh, s):
        veh.q = np.array([math.cos(pitch / 2), 0.0, math.sin(pitch / 2), 0.0])
        veh.lidar_altitude = lambda: 6.0 / math.cos(pitch)

    level = _landing_after_a_spell(make_scenario)
    assert level is not None
    assert _landing_after_a_spell(make_scenario, pitched) == pytest.approx(level, abs=0.015)


def test_the_estimates_height_drifting_over_a_roof_does_not_make_the_ground_a_roof(make_scenario):
    # Over a roof 3 m high for 4 s the estimated height rises 0.6 m that the vehicle did not fly
    # (an EKF's velocity error carried into its height: collaborative_decoys 3).  Past the roof's
    # edge the ground lies 0.6 m higher in the estimate's frame than before the roof: it is the
    # ground all the same, and the grabber lands as it would have without the roof.
    def over_roof(veh, s):
        veh.lidar_altitude = lambda: 3.0
        veh.p = np.array([0.0, 0.0, 6.0 + 0.15 * s])

    level = _landing_after_a_spell(make_scenario)
    assert _landing_after_a_spell(make_scenario, over_roof) == pytest.approx(level, abs=0.015)


def test_a_rounded_object_passed_over_without_an_edge_back_down_is_not_taken_for_a_roof(make_scenario):
    # The rangefinder sweeps over a rounded top (a ball on a pole seen from beside it): the
    # surface steps up 0.35 m, rises to 2 m and falls back smoothly, with no step down at its
    # far side.  Back at the ground's height it is the ground again: over an "object" from then
    # on, a grabber flew its landing's way out onto the roof (collaborative_decoys 89).
    def over_ball(veh, s):
        h = 0.35 + 1.65 * math.sin(math.pi * s / 4.0) - 0.15 * s / 4.0
        veh.lidar_altitude = lambda: 6.0 - h

    level = _landing_after_a_spell(make_scenario)
    assert _landing_after_a_spell(make_scenario, over_ball) == pytest.approx(level, abs=0.015)


def test_a_run_in_under_way_when_time_runs_out_is_flown_to_its_end(make_scenario):
    # Given up the moment the ball entered the basket, the grabber braked into the rod
    # (collaborative_windy 175).  A run-in begun before the time limit ends as run-ins do.
    def grabber(limit):
        return _grabber(make_scenario, body_visible=lambda t: True, ee_visible=lambda t: True, wait=False,
                        time_limit_s=limit, landing=NO_SURVEY)

    agent, veh, _ = grabber(60.0)
    _run(agent, veh, 0.0, 10.0)
    started = next(ts for ts, s in agent.log if s.startswith("approach"))
    limit = started + 0.3
    agent, veh, _ = grabber(limit)
    t = _run(agent, veh, 0.0, limit + 0.5)
    assert agent.state == GrabberState.APPROACH and agent.outcome is None
    veh.switch = True
    _run(agent, veh, t, t + 1.0)
    assert agent.outcome == GrabberOutcome.CAPTURED


def test_a_grabber_out_of_time_over_a_roof_moves_off_it_before_it_lands(make_scenario):
    # The time limit runs out while the grabber tracks the ball over a building (the rangefinder
    # steps up 3 m): sent LAND there, it came down on the roof's edge (collaborative_decoys 26).
    # It lands as after a capture: level off the roof first, then down once over the ground (the
    # ball 8 m ahead, its column far enough off).
    agent, veh, bus = _grabber(make_scenario, body_visible=lambda t: True, ee_visible=lambda t: False,
                               r_body=lambda t: 8.0, wait=False, time_limit_s=8.0, landing=NO_SURVEY)
    clock = {"t": 0.0}
    roof = {"until": math.inf}
    veh.lidar_altitude = lambda: 3.0 if 6.0 <= clock["t"] < roof["until"] else 6.0
    tick = lambda tt: clock.update(t=tt)  # noqa: E731
    t = _run(agent, veh, 0.0, 12.0, before=tick)
    assert agent.outcome == GrabberOutcome.TIMEOUT and agent.state == GrabberState.LAND
    assert not veh.landed_called
    flown = {c.t: c for c in veh.commands if c.t > t - 2.0}
    assert flown and all(math.hypot(*c.v_B[:2]) > 1.0 and c.v_B[2] == 0.0 for c in flown.values())
    roof["until"] = t
    _run(agent, veh, t, t + 3.0, before=tick)
    assert veh.landed_called


def _egress_until_landing(make_scenario, v_W=(0.0, 0.0, 0.0), moving_from=0.0, until=40.0):
    """A grabber after its grab that lands where it stops, its vehicle moving at ``v_W`` from
    ``moving_from`` (s): when LAND was sent (None: not by ``until``), the agent and the vehicle."""
    agent, veh, bus = _grabber(make_scenario, body_visible=lambda t: True, ee_visible=lambda t: True, wait=False,
                               landing=NO_SURVEY)
    t = _run(agent, veh, 0.0, 10.0)
    veh.switch = True
    while not veh.landed_called and t < until:
        if t >= moving_from:
            veh.v = np.array(v_W, float)
        t = _run(agent, veh, t, t + 0.01)
    return (t if veh.landed_called else None), agent, veh


@pytest.mark.parametrize("slows_down", [True, False])
def test_the_grabber_comes_to_a_stop_before_its_descent(make_scenario, slows_down):
    # LAND comes down where the autopilot stops, not where it is sent: sent at the egress's
    # 1.4 m/s, the grabber braked 0.7 m on, onto a roof its rangefinder had not yet seen
    # (collaborative_decoys 43).  Over clear ground it first brakes level, on a ramp of the
    # egress's gentle deceleration (a stop at once pitched it up 27 deg and overshot to 1.6 m/s
    # backwards: collaborative_decoys 65), and lands once slow, or a second after the ramp
    # where its speed estimate stays high.
    due, _, _ = _egress_until_landing(make_scenario)
    assert due is not None  # hovering, it lands as soon as the egress is over
    ramp_s = 1.4 / 0.5  # the egress's deceleration, egress_decel_mps2
    landed, agent, veh = _egress_until_landing(make_scenario, [1.4, 0.0, 0.0], moving_from=due - 0.5,
                                               until=due + ramp_s - 0.1)
    assert landed is None
    flown = [c for c in {c.t: c for c in veh.commands if c.t >= due}.values()]  # last set-point per step
    speeds = [c.v_B[0] for c in flown]
    assert all(c.v_B[2] == 0.0 and c.yaw_rate == 0.0 and abs(c.v_B[1]) < 1e-9 for c in flown)
    assert speeds[0] == pytest.approx(1.4, abs=0.05) and speeds[-1] < 0.1
    assert all(b <= a for a, b in zip(speeds, speeds[1:]))
    t = due + ramp_s + 0.1
    _run(agent, veh, due + ramp_s - 0.1, t)
    assert not veh.landed_called
    if slows_down:
        veh.v = np.array([0.1, 0.05, 0.0])
        _run(agent, veh, t, t + 0.06)  # the next guidance step
    else:
        _run(agent, veh, t, due + ramp_s + 0.9)
        assert not veh.landed_called
        _run(agent, veh, due + ramp_s + 0.9, due + ramp_s + 1.1)
    assert veh.landed_called


def test_a_peers_report_disputes_what_the_grabber_sees_while_it_sees_it(make_scenario):
    # A red ball on a pole 3.5 m ahead, the tracker's reports putting the ball 8 m to the side:
    # while its own cameras see something the grabber does not fuse the reports, but they still
    # dispute what it sees, and after the check's patience its track is refuted as a decoy.
    # Dropped (only the last report before the sighting counted, fresh for a second), the
    # dispute never lasted that long, and the grabber lined up on the decoy and ran its ring
    # into the pole (collaborative_decoys 16).
    agent, veh, bus = _grabber(make_scenario, body_visible=lambda t: True, ee_visible=lambda t: False, wait=False)
    t = _run(agent, veh, 0.0, 3.0)
    assert agent.state == GrabberState.TRACK and agent.perception.refuted == 0
    seq = 0
    while t < 6.0:
        seq += 1
        bus.send(t, "tracker", BallReport(t, "tracker", np.array([3.5, 8.0, 6.0]), np.zeros(3), np.eye(3) * 0.05, seq))
        t = _run(agent, veh, t, t + 0.25)
    assert agent.perception.refuted >= 1
    # The world estimate is not the decoy's: the reports' ball is the one flown to.
    assert np.linalg.norm(agent.perception.world.estimate(t)[0][:2] - [3.5, 8.0]) < 1.0


def test_lining_up_closes_the_ring_sideways_at_the_alignment_gain_with_the_heading_turn_included(make_scenario):
    # A still ball 2.8 m ahead, 0.2 m to the left or to the right.  The ring comes across by
    # the sideways velocity and by the heading's turn towards the ball (which swings the run-in
    # line at the ball by the yaw rate times its distance): together, not each, they close the
    # offset at align_gain.  Each at full gain, the loop swung the ring either side of the ball
    # in gusts.
    closing = {}
    for y in (0.2, -0.2):
        agent, veh, _ = _grabber(make_scenario, body_visible=lambda t: True, ee_visible=lambda t: True,
                                 r_body=lambda t: 2.8, r_ee=lambda t: 2.8, y=lambda t, y=y: y if t > 4.0 else 0.0,
                                 wait=False, align_settle_s=100.0)
        _run(agent, veh, 0.0, 8.0)
        assert _states(agent)[-1] == "align"
        c = veh.commands[-1]
        # The heading turns towards the ball and the translation goes its way as well.
        assert np.sign(c.yaw_rate) == np.sign(c.v_B[1]) == np.sign(y)
        closing[y] = c.v_B[1] + c.yaw_rate * 2.8
    assert (closing[0.2] - closing[-0.2]) / 0.4 == pytest.approx(agent.mc.align_gain, rel=0.03)


def test_a_heading_gain_above_the_alignment_gain_is_rejected_by_name(make_scenario):
    with pytest.raises(ScenarioError, match="align_heading_gain"):
        _grabber(make_scenario, body_visible=lambda t: True, ee_visible=lambda t: True,
                 align_gain=1.0, align_heading_gain=1.5)


def test_told_to_the_grabber_flies_back_gently_after_the_grab_and_lands_where_it_took_off(make_scenario):
    # Landed where it had stopped, the grabber's legs came down on a roof's edge its downward
    # rangefinder had not seen (collaborative_decoys).  With land_at_home it flies back over the
    # spot it took off from, level, the ball in its basket (at most return_speed_mps, its command
    # changing at no more than the egress's braking), and lands there.
    agent, veh, bus = _grabber(make_scenario, body_visible=lambda t: True, ee_visible=lambda t: True, wait=False,
                               land_at_home=True)
    flying = FlyingVehicle()
    flying.__dict__.update(veh.__dict__)
    agent.vehicle = flying
    t = _run(agent, flying, 0.0, 10.0)
    assert agent.state == GrabberState.APPROACH
    home = agent.home.copy()
    flying.p = home + np.array([12.0, -9.0, 0.0])  # where the capture took it
    flying.switch = True
    start = len(flying.commands)
    while not flying.landed_called and t < 80.0:
        t = _run(agent, flying, t, t + 0.01, before=lambda tt: None if flying.landed_called else flying.fly(0.01))
    assert flying.landed_called
    assert np.hypot(*(flying.p - home)[:2]) < 1.0
    mc = agent.mc
    # The last command of each tick is the one flown; the return's are level.
    back = [c for c in {c.t: c for c in flying.commands[start:]}.values() if c.v_B[2] == 0.0]
    assert max(np.hypot(c.v_B[0], c.v_B[1]) for c in back) <= mc.return_speed_mps + 1e-6
    steps = [np.hypot(*(b.v_B - a.v_B)[:2]) for a, b in zip(back, back[1:]) if b.t > a.t]
    assert max(steps) <= mc.egress_decel_mps2 * agent.dt + 1e-6


@pytest.mark.parametrize("survey, height, height_error, off_the_rod_m",
                         [(True, 3.15, 0.0, 6.0), (True, 1.0, 1.6, 6.0), (False, 3.15, 0.0, 6.0), (True, 3.15, 0.0, 0.0)])
def test_the_grabber_looks_round_its_landing_spot_and_moves_off_a_roof_edge_beside_it(make_scenario, survey,
                                                                                       height, height_error,
                                                                                       off_the_rod_m):
    # Stopped 0.5 m beside a roof its rangefinder had not passed over, the grabber came down with
    # a leg on the edge (collaborative_decoys 150).  Flown round the spot at the survey's radius,
    # the rangefinder sees the roof; the grabber moves away from where it saw it and lands
    # farther from the edge than its basket and propellers reach (0.7 m).  A 1 m box is seen
    # too with the EKF's height 1.6 m high (1.5 m seen): the rangefinder is held against the
    # ground it saw last, not the EKF's origin.  Under the hovering target (``off_the_rod_m``
    # 0: the ball taken from its rod where it stops) it does not look round: the look flew a
    # propeller into the freed rod (static 50).
    agent, veh, bus = _grabber(make_scenario, body_visible=lambda t: True, ee_visible=lambda t: True, wait=False,
                               landing=None if survey else NO_SURVEY)
    flying = FlyingVehicle()
    flying.__dict__.update(veh.__dict__)
    agent.vehicle = flying
    edge = {}
    flying.lidar_altitude = lambda: flying.p[2] - height_error - (height if "y" in edge and flying.p[1] > edge["y"]
                                                                  else 0.0)
    t = _run(agent, flying, 0.0, 10.0)
    assert agent.state == GrabberState.APPROACH
    flying.switch = True

    def fly(tt):
        if flying.landed_called:
            return
        flying.fly(0.01)
        if "y" not in edge and agent._landing_from is not None:
            flying.p = flying.p + np.array([0.0, -off_the_rod_m, 0.0])  # where the egress took it
            edge["y"] = flying.p[1] + 0.5  # the roof's edge, 0.5 m to the left of where it stops
    while not flying.landed_called and t < 90.0:
        t = _run(agent, flying, t, t + 0.01, before=fly)
    assert flying.landed_called and "y" in edge
    clear = edge["y"] - flying.p[1]
    if survey and off_the_rod_m:
        assert clear > agent.cfg.landing.survey_radius_m - 0.1
    else:
        assert clear == pytest.approx(0.5, abs=0.05)
