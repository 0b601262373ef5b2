"""The tracker's mission on its own: scripted camera frames and a recording vehicle, no physics."""

import math

import numpy as np
import pytest

from aircatch.config.models import CommsConfig
from aircatch.messages import BallDetection, CameraObservation, GrabReport
from aircatch.mission.comms import MessageBus
from aircatch.mission.tracker import TrackerAgent, TrackerState
from aircatch.vehicle.interface import FlightMode
from test_grabber_states import KNOW, K, R_BC_FORWARD, FlyingVehicle, RecordingVehicle


class LowBallCamera:
    """Sees the ball ``r`` m ahead and ``drop`` m below the camera."""

    def __init__(self, name, r, drop):
        self.name, self.r, self.drop = name, r, drop
        self.next_t = 0.0

    def observe(self, t):
        if t + 1e-9 < self.next_t:
            return None
        self.next_t += 1 / 30
        d = 2 * K.fy * math.tan(math.asin(0.09 / math.hypot(self.r, self.drop)))
        det = BallDetection(t, K.cx, K.cy + K.fy * self.drop / self.r, d, 1.0, False, np.eye(2) * 0.25, 0.3)
        return CameraObservation(t, self.name, (det,), K, R_BC_FORWARD, np.array([0.0, 0.0, 6.0]),
                                 R_WB=np.eye(3), p_WB=np.array([0.0, 0.0, 6.0]))


def _tracker(make_scenario, camera, position_m=(0.1, 0.0, 0.0)):
    """A tracker agent with one camera pitched 20 deg down, a recording vehicle and its bus."""
    sc = make_scenario(uavs=[{"name": "tracker", "role": "tracker",
                              "cameras": [{"name": "cam", "position_m": list(position_m), "pitch_up_deg": -20.0}]}],
                       comms=CommsConfig(drop_rate=0.0, latency_jitter_s=0.0).model_dump())
    bus = MessageBus(sc.comms, np.random.default_rng(0))
    veh = RecordingVehicle()
    agent = TrackerAgent(sc.uavs[0], veh, {"cam": camera}, bus, KNOW, 20.0, arena_size=(60.0, 40.0))
    bus.register("grabber")
    return sc, agent, veh, bus


def _fly(agent, veh, t1, before=None):
    """Tick the agent at 100 Hz from 0 to ``t1``, completing take-offs at once."""
    t = 0.0
    while t < t1:
        if before:
            before(t)
        agent.tick(t)
        if veh.flight_mode == FlightMode.TAKEOFF:
            veh.flight_mode = FlightMode.HOLD
        t = round(t + 0.01, 6)


def test_a_ball_close_below_never_draws_the_tracker_down_to_the_target_drone(make_scenario):
    """A ball 3 m ahead and 1 m below sits far under the image aim (3 m below at 8 m): the aim
    alone would descend onto the drone that carries it, 1.5 m over the ball."""
    sc, agent, veh, _ = _tracker(make_scenario, LowBallCamera("cam", 3.0, 1.0))
    _fly(agent, veh, 2.0)
    assert agent.state == TrackerState.TRACK
    floor = 6.0 - 1.0 + KNOW.rod_length_m + sc.uavs[0].tracker.min_height_above_drone_m
    late = [c for c in veh.commands if c.t > 1.0]
    assert late
    # The tracker sits 1 m over the ball, under the floor 1 m over the drone: every command climbs
    # at the altitude loop's rate towards it.
    for c in late:
        assert c.v_B[2] >= (floor - 6.0) - 0.2


class BlindCamera:
    """Delivers frames with nothing in them."""

    def __init__(self, name):
        self.name, self.next_t = name, 0.0

    def observe(self, t):
        if t + 1e-9 < self.next_t:
            return None
        self.next_t += 1 / 30
        return CameraObservation(t, self.name, (), K, R_BC_FORWARD, np.array([0.0, 0.0, 6.0]),
                                 R_WB=np.eye(3), p_WB=np.array([0.0, 0.0, 6.0]))


@pytest.mark.parametrize("y, sense", [(-10.0, 1.0), (10.0, -1.0)])
def test_the_search_turns_first_towards_the_arenas_centre(make_scenario, y, sense):
    """Facing along +x from beside the arena's centre, the tracker turns the short way round
    to face it: anticlockwise with the centre on its left, clockwise with it on its right."""
    _, agent, veh, _ = _tracker(make_scenario, BlindCamera("cam"))
    veh.p = np.array([20.0, y, 12.0])
    _fly(agent, veh, 1.0)
    assert agent.state == TrackerState.SEARCH
    turns = [c.yaw_rate for c in veh.commands]
    assert turns and all(r * sense > 0.0 for r in turns)


class SinkingBallCamera:
    """Sees the ball 8 m ahead, first 3 m below the camera, sinking down the image at
    ``rate_px_s`` until ``gone_t``; nothing after."""

    def __init__(self, name, rate_px_s, gone_t):
        self.name, self.rate, self.gone_t = name, rate_px_s, gone_t
        self.next_t = 0.0

    def observe(self, t):
        if t + 1e-9 < self.next_t:
            return None
        self.next_t += 1 / 30
        dets = ()
        if t < self.gone_t:
            d = 2 * K.fy * math.tan(math.asin(0.09 / math.hypot(8.0, 3.0)))
            dets = (BallDetection(t, K.cx, K.cy + K.fy * 3.0 / 8.0 + self.rate * t, d, 1.0, False,
                                  np.eye(2) * 0.25, 0.3),)
        return CameraObservation(t, self.name, dets, K, R_BC_FORWARD, np.array([0.0, 0.0, 6.0]),
                                 R_WB=np.eye(3), p_WB=np.array([0.0, 0.0, 6.0]))


def test_a_ball_lost_from_view_is_not_chased_down_its_coasting_prediction(make_scenario):
    """Its track's rates run on after the last detection (hundreds of pixels a second down the
    image): guided on them, the tracker dived after a ball it no longer saw, into the target
    (collaborative_windy trial 49).  Until the ball is seen again it holds station."""
    _, agent, veh, _ = _tracker(make_scenario, SinkingBallCamera("cam", 60.0, 1.5), position_m=(0.0, 0.0, 0.0))
    _fly(agent, veh, 2.5)
    assert agent.state == TrackerState.TRACK
    seeing = [c for c in veh.commands if 1.0 < c.t < 1.5]
    coasting = [c for c in veh.commands if c.t > 1.6]
    assert seeing and coasting
    # While it saw the ball sink, the tracker followed it down; unseen, it holds its height.
    assert max(c.v_B[2] for c in seeing) < -0.2
    for c in coasting:
        assert abs(c.v_B[2]) < 0.05 and abs(c.yaw_rate) < 1e-6


def test_a_tracker_in_the_autopilots_descent_claims_the_right_of_way(make_scenario):
    """No guard filters the autopilot's descent, so the tracker cannot give way then: it says so,
    and a grabber keeping its own course with the ball gives way to it (collaborative trial 96)."""
    _, agent, veh, bus = _tracker(make_scenario, LowBallCamera("cam", 8.0, 3.0))

    def before(t):
        if t == 1.5:
            assert agent.state == TrackerState.TRACK and not agent.right_of_way
        if t == 2.0:
            bus.send(t, "grabber", GrabReport(t, "grabber", True, 1))

    # After the look round its landing spot (its survey's deadline: this vehicle does not move).
    _fly(agent, veh, 30.0, before=before)
    assert agent.state == TrackerState.LAND and veh.landed_called and agent.right_of_way


class GrabbedBallCamera:
    """From a tracker at (0, 0, 6) facing +x: the ball 3 m below, 0.5 m to the right, flying +x
    at 1.5 m/s on its drone until ``grab_t``; then in the grabber's basket, carried off sideways
    (-y) and down as the grabber brakes and sinks."""

    def __init__(self, name, grab_t):
        self.name, self.grab_t, self.next_t = name, grab_t, 0.0

    def ball(self, t):
        on_drone = np.array([5.0 + 1.5 * min(t, self.grab_t), -0.5, 3.0])
        after = max(0.0, t - self.grab_t)
        return on_drone + after * np.array([0.0, -1.5, -0.8])

    def observe(self, t):
        if t + 1e-9 < self.next_t:
            return None
        self.next_t += 1 / 30
        x, y, z = self.ball(t) - np.array([0.0, 0.0, 6.0])
        d = 2 * K.fy * math.tan(math.asin(0.09 / math.sqrt(x * x + y * y + z * z)))
        det = BallDetection(t, K.cx - K.fx * y / x, K.cy - K.fy * z / x, d, 1.0, False, np.eye(2) * 0.25, 0.3)
        return CameraObservation(t, self.name, (det,), K, R_BC_FORWARD, np.array([0.0, 0.0, 6.0]),
                                 R_WB=np.eye(3), p_WB=np.array([0.0, 0.0, 6.0]))


def test_before_landing_the_tracker_steps_off_the_targets_track_not_the_grabbers(make_scenario):
    """The tracker stands 0.5 m beside the line the target drone flies (+x): it must step off
    that line sideways before its descent crosses the drone's height.  By the time the grab is
    reported the ball it sees is in the grabber's basket, carried off across that line: taken
    from the latest estimate, the 'track' is the grabber's, 8 m from the tracker, and it landed
    on the target's line (collaborative trial 179: the rod struck it)."""
    grab_t, report_t = 2.5, 3.2
    _, agent, veh, bus = _tracker(make_scenario, GrabbedBallCamera("cam", grab_t), position_m=(0.0, 0.0, 0.0))

    def before(t):
        if t == report_t:
            bus.send(t, "grabber", GrabReport(t, "grabber", True, 1))

    _fly(agent, veh, report_t + 1.0, before=before)
    assert agent.state == TrackerState.LAND
    assert not veh.landed_called
    stepping = [c for c in veh.commands if c.t > report_t + 0.05]
    assert stepping
    # Level and away from the target's line (+y: it lies to the right), not along it.
    for c in stepping:
        assert c.v_B[1] > 0.5 and abs(c.v_B[0]) < 0.2 and c.v_B[2] == 0.0


def test_after_the_grab_the_tracker_flies_home_at_its_search_height_and_lands_there(make_scenario):
    """Landed where it was, beside the scene's objects that the downward rangefinder does not
    see, the tracker's legs came down on a 0.5 m box (collaborative_decoys).  It climbs to its
    search height, above the target drone's highest, flies back over the spot it took off
    from and lands there."""
    sc = make_scenario(uavs=[{"name": "tracker", "role": "tracker",
                              "cameras": [{"name": "cam", "position_m": [0.1, 0.0, 0.0], "pitch_up_deg": -20.0}]}],
                       comms=CommsConfig(drop_rate=0.0, latency_jitter_s=0.0).model_dump())
    bus = MessageBus(sc.comms, np.random.default_rng(0))
    veh = FlyingVehicle()
    veh.p = np.array([0.0, 0.0, 0.0])
    agent = TrackerAgent(sc.uavs[0], veh, {"cam": LowBallCamera("cam", 8.0, 3.0)}, bus, KNOW, 20.0,
                         arena_size=(60.0, 40.0))
    bus.register("grabber")

    def before(t):
        if t == 1.0:
            veh.p = np.array([18.0, 7.0, 9.0])  # tracking the ball, 1 m over its drone
            bus.send(t, "grabber", GrabReport(t, "grabber", True, 1))
        if t > 1.0 and not veh.landed_called:
            veh.fly(0.01)
            heights.append(veh.p[2])

    heights = []
    _fly(agent, veh, 40.0, before=before)
    assert veh.landed_called
    assert np.hypot(veh.p[0], veh.p[1]) < 1.0
    assert min(heights) >= 9.0 - 1e-6 and max(heights) > agent.tc.takeoff_altitude_m - 0.5
    assert max(np.hypot(c.v_B[0], c.v_B[1]) for c in veh.commands if c.t > 1.0) <= agent.tc.return_speed_mps + 1e-6
