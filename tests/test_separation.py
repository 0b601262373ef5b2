"""The separation guard: a command closing on a peer is held under a braking curve, and inside the
guard distance loses all closing and gains a push away; the UAV with the right of way keeps its
course and the other gives way, climbing; two UAVs sent head-on at each other stay more than the
referee's 2 m apart, in a kinematic loop and in the simulator."""

import math

import numpy as np
import pytest

from aircatch.config.models import SeparationConfig
from aircatch.experiments.referee import Referee
from aircatch.experiments.simulation import Simulation
from aircatch.messages import BodyVelocityCommand, EventKind, PeerState
from aircatch.mission.agent import Agent, TargetKnowledge
from aircatch.mission.comms import MessageBus
from aircatch.mission.separation import PeerPrediction, PeerTable, guard_velocity
from aircatch.mission.separation import landing_escape
from aircatch.mission.comms_schema import decode_message, encode_message

CFG = SeparationConfig()


def _peer(p, v=(0.0, 0.0, 0.0), right_of_way=False):
    return PeerPrediction("peer", np.array(p, float), np.array(v, float), right_of_way)


def test_far_from_a_peer_or_opening_the_distance_the_command_passes_unchanged():
    v = np.array([3.0, 0.0, 0.0])
    # 3 m/s towards a peer is allowed where braking at a sheds it before the guard distance.
    far = CFG.guard_distance_m + 3.0 ** 2 / CFG.braking_decel_mps2 + 0.1
    assert np.array_equal(guard_velocity(v, np.zeros(3), [_peer([far, 0.0, 0.0])], CFG, False), v)
    near = CFG.guard_distance_m + 1.0
    assert np.array_equal(guard_velocity(v, np.zeros(3), [_peer([-near, 0.0, 0.0])], CFG, False), v)


def test_outside_the_guard_distance_closing_is_held_under_the_braking_curve():
    d = CFG.guard_distance_m + 2.0
    out = guard_velocity(np.array([3.0, 0.5, 0.0]), np.zeros(3), [_peer([d, 0.0, 0.0])], CFG, False)
    assert out[0] == pytest.approx(math.sqrt(CFG.braking_decel_mps2 * 2.0))
    assert out[1] == 0.5 and out[2] == 0.0        # across the line to the peer: untouched, no push


def test_a_uav_still_accelerating_towards_a_peer_is_held_further_under_the_curve():
    # Accelerating at 4 m/s^2 towards the peer, the autopilot's jerk-limited shaping (5 m/s^3)
    # adds 1.6 m/s of closing before it can brake: the command leaves room for it.  Accelerating
    # away, or across the line to the peer, changes nothing.
    d, jerk = CFG.guard_distance_m + 6.0, 5.0
    v = np.array([3.0, 0.0, 0.0])
    peer = [_peer([d, 0.0, 0.0])]
    steady = guard_velocity(v, np.zeros(3), peer, CFG, False)
    towards = guard_velocity(v, np.zeros(3), peer, CFG, False, a_W=np.array([4.0, 0.0, 0.0]), jerk_mps3=jerk)
    assert steady[0] == pytest.approx(math.sqrt(CFG.braking_decel_mps2 * 6.0))
    assert towards[0] == pytest.approx(steady[0] - 4.0 ** 2 / (2 * jerk))
    for a in ([-4.0, 0.0, 0.0], [0.0, 4.0, 0.0]):
        assert np.array_equal(guard_velocity(v, np.zeros(3), peer, CFG, False, a_W=np.array(a), jerk_mps3=jerk),
                              steady)


def test_inside_it_the_closing_part_goes_and_a_push_away_comes():
    # Peer 3 m ahead at the same height; we are told to fly at it and a little to the left.
    out = guard_velocity(np.array([2.0, 1.0, 0.0]), np.zeros(3), [_peer([3.0, 0.0, 0.0])], CFG, False)
    push = min(CFG.push_gain_1ps * (CFG.guard_distance_m - 3.0), CFG.max_push_mps)
    # Along the line to the peer: backwards at the push's horizontal share; across it: kept.
    assert out[0] == pytest.approx(-push / math.sqrt(2))
    assert out[1] == pytest.approx(1.0)
    # Not below the peer: the push climbs too.
    assert out[2] == pytest.approx(push / math.sqrt(2))


def test_a_thing_kept_off_level_only_is_braked_short_of_in_the_horizontal_plane_alone():
    # The ball 3 m ahead and 2 m above, estimated coming at us and down at 3 m/s: inside the guard
    # distance all horizontal closing goes, its own included, and the climb is left alone: no
    # push away and up towards its rod and drone, and no braking along the line to it that
    # would send us down (collaborative_decoys trial 42: into the ground).
    ball = _peer([3.0, 0.0, 2.0], v=(-2.0, 0.0, -3.0), right_of_way=True)
    v = np.array([1.0, 0.5, 0.2])
    out = guard_velocity(v, np.zeros(3), [ball], CFG, False, level_only=True)
    assert out[0] == pytest.approx(-2.0)
    assert out[1] == pytest.approx(0.5) and out[2] == pytest.approx(0.2)
    # Treated as a peer, the same command is turned down and pushed.
    full = guard_velocity(v, np.zeros(3), [ball], CFG, False)
    assert full[2] < 0.0


def test_the_lower_uav_moves_aside_the_higher_one_climbs():
    above, below = np.array([0.0, 0.0, 10.0]), np.array([1.0, 0.0, 7.0])
    v_up = guard_velocity(np.zeros(3), above, [_peer(below)], CFG, False)
    v_down = guard_velocity(np.zeros(3), below, [_peer(above)], CFG, False)
    assert v_up[2] > 0.5 and v_up[0] < 0.0
    assert v_down[2] == pytest.approx(0.0) and v_down[0] > 0.5


def test_right_of_way_keeps_the_grabbers_course_and_the_tracker_takes_the_closing_speed():
    grabber, tracker = np.array([0.0, 0.0, 6.0]), np.array([3.0, 0.0, 8.0])
    v_g = np.array([1.4, 0.0, 0.0])
    # The grabber in its terminal phase is not turned aside by a tracker that gives way ...
    assert np.array_equal(guard_velocity(v_g, grabber, [_peer(tracker)], CFG, True), v_g)
    # ... and the tracker, told to hold still, opens the distance at least as fast as the
    # grabber closes it, climbing away.
    v_t = guard_velocity(np.zeros(3), tracker, [_peer(grabber, v_g, right_of_way=True)], CFG, False)
    n = (tracker - grabber) / np.linalg.norm(tracker - grabber)
    assert (v_t - v_g) @ n > 0.0 and v_t[2] > 0.0
    # Where both claim the right of way, both give way.
    assert not np.array_equal(guard_velocity(v_g, grabber, [_peer(tracker, right_of_way=True)], CFG, True), v_g)


def test_peer_reports_are_extrapolated_over_their_age_and_dropped_when_stale():
    table = PeerTable(CFG)
    table.ingest(PeerState(10.0, "tracker", np.array([1.0, 2.0, 9.0]), np.array([2.0, 0.0, 0.0]), False, 1))
    table.ingest(PeerState(9.0, "tracker", np.zeros(3), np.zeros(3), False, 0))   # late, older: ignored
    (q,) = table.predictions(10.25)
    assert np.allclose(q.p_W, [1.5, 2.0, 9.0])
    assert table.predictions(10.0 + CFG.stale_s + 0.1) == []


def test_peer_state_crosses_the_network_link_intact():
    msg = PeerState(3.0, "grabber", np.array([1.0, 2.0, 6.0]), np.array([0.5, 0.0, 0.0]), True, 4)
    back = decode_message(*encode_message(msg))
    assert back.sender == "grabber" and back.right_of_way and np.array_equal(back.p_W, msg.p_W)


def _head_on(guard: bool) -> float:
    """Two UAVs 20 m apart commanded straight at each other at the guidance's 3 m/s; each sees
    the other only through 5 Hz reports 50 ms late and reaches its command at 4 m/s^2 (the
    autopilot's acceleration limit).  Returns the closest they came (m)."""
    dt, accel, latency = 0.05, 4.0, 0.05
    p = [np.array([0.0, 0.0, 6.0]), np.array([20.0, 0.0, 6.0])]
    v = [np.zeros(3), np.zeros(3)]
    sent: list[tuple[float, int, PeerState]] = []
    tables = [PeerTable(CFG), PeerTable(CFG)]
    closest = math.inf
    commanded = [np.array([3.0, 0.0, 0.0]), np.array([-3.0, 0.0, 0.0])]
    for k in range(300):
        t = k * dt
        for i in (0, 1):
            if k % 4 == 0:
                sent.append((t + latency, 1 - i, PeerState(t, str(i), p[i].copy(), v[i].copy(), False, k)))
        for _, to, msg in [s for s in sent if s[0] <= t]:
            tables[to].ingest(msg)
        sent = [s for s in sent if s[0] > t]
        for i in (0, 1):
            cmd = commanded[i]
            if guard:
                cmd = guard_velocity(cmd, p[i], tables[i].predictions(t), CFG, False)
            dv = cmd - v[i]
            n = np.linalg.norm(dv)
            v[i] = v[i] + (dv if n <= accel * dt else dv / n * accel * dt)
        for i in (0, 1):
            p[i] = p[i] + v[i] * dt
        closest = min(closest, float(np.linalg.norm(p[0] - p[1])))
    return closest


def test_two_uavs_sent_head_on_stay_more_than_two_metres_apart():
    assert _head_on(guard=True) > 2.0
    # Without the guard they fly into each other.
    assert _head_on(guard=False) < 0.5


class _Charger(Agent):
    """An agent that flies at a fixed point at the guidance's top speed: a bad plan the guard
    must keep from ending in the other UAV."""

    def __init__(self, *args, goal_W, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.goal = np.asarray(goal_W, float)

    def step(self, t: float) -> None:
        st = self.vehicle.state()
        d = self.goal - st.p_W
        d[2] = 0.0
        v_W = self.cfg.guidance.max_forward_mps * d / max(float(np.linalg.norm(d)), 1e-6)
        c, s = math.cos(st.yaw), math.sin(st.yaw)
        self.send(BodyVelocityCommand(t, np.array([c * v_W[0] + s * v_W[1], -s * v_W[0] + c * v_W[1], 0.0]), 0.0))

    @property
    def done(self) -> bool:
        return False


@pytest.mark.parametrize("guard", [True, False])
def test_in_the_simulator_two_agents_sent_at_each_other_keep_apart(make_scenario, guard):
    sep = {"enabled": guard}
    sc = make_scenario(uavs=[{"name": "a", "start_m": [-10.0, 0.0, 0.0], "separation": sep},
                             {"name": "b", "start_m": [10.0, 0.0, 0.0], "start_yaw_deg": 180.0,
                              "separation": sep}])
    sim = Simulation(sc)
    bus = MessageBus(sc.comms, np.random.default_rng(0))
    know = TargetKnowledge(0.18, 1.5)
    agents = [_Charger(u, sim.vehicles[u.name], {}, bus, know, sc.sim.guidance_rate_hz,
                       goal_W=(-u.start_m[0], 0.0, 6.0)) for u in sc.uavs]
    for a in agents:
        a.vehicle.arm_and_takeoff(6.0)
    ref = Referee(sim.world, sc.referee)
    sim.run_for(8.0, lambda s: ref.observe())
    sim.run_for(12.0, lambda s: ([a.tick(s.t) for a in agents], ref.observe()))
    fouls = {v.kind for v in ref.verdicts}
    if guard:
        assert not fouls and ref.min_separation_m > sc.referee.min_separation_m
    else:
        assert EventKind.SEPARATION in fouls


def test_the_tracker_lands_only_where_its_way_down_meets_no_peer_and_not_the_targets_track():
    me = np.array([0.0, 0.0, 11.0])
    # A peer 2 m to the east below: move west first.
    d = landing_escape(me, 0.0, [np.array([2.0, 0.0, 6.0])], 4.0, None, 5.0)
    assert np.allclose(d, [-1.0, 0.0, 0.0])
    assert landing_escape(me, 0.0, [np.array([4.5, 0.0, 6.0])], 4.0, None, 5.0) is None
    # The target flying along x, 1 m to our south: step north off its line, whatever the
    # distance along it (it is coming).
    track = (np.array([-30.0, -1.0, 6.4]), np.array([1.0, 0.0, 0.0]))
    assert np.allclose(landing_escape(me, 0.0, [], 4.0, track, 5.0), [0.0, 1.0, 0.0])
    assert landing_escape(me + [0.0, 6.0, 0.0], 0.0, [], 4.0, track, 5.0) is None
    # A hovering target is a point: 8 m from it the way down is clear.
    still = (np.array([8.0, 0.0, 6.4]), np.zeros(3))
    assert landing_escape(me, 0.0, [], 4.0, still, 5.0) is None
    # A roof under us, nothing else: back, away from where it was heading.
    assert np.allclose(landing_escape(me, 0.0, [], 4.0, None, 5.0, ground_below=False), [-1.0, 0.0, 0.0])
    # Straight above it: backwards, away from where we look.
    assert np.allclose(landing_escape(np.array([8.0, 0.0, 11.0]), 0.0, [], 4.0, still, 5.0), [-1.0, 0.0, 0.0])
