"""The referee judges the world's contact reports and distances: a rod or a ball striking a UAV's
airframe is a collision, the ball in the basket is not; two airborne UAVs too close are a
separation failure, two on the ground are not."""

import numpy as np

from aircatch.experiments.referee import Cause, Referee, collision
from aircatch.experiments.simulation import Simulation
from aircatch.messages import BodyVelocityCommand, EventKind, Part, Touch

IDLE_UAV = {"role": "idle", "cameras": []}


def _judged(sim, seconds, command=None):
    """Run ``seconds`` with a referee watching every step (``command(sim)`` before each)."""
    ref = Referee(sim.world, sim.scenario.referee)

    def tick(s):
        if command is not None:
            command(s)
        ref.observe()

    sim.run_for(seconds, tick)
    return ref


def test_the_grabber_flown_into_the_rod_strikes_it_with_a_propeller(make_scenario):
    # The rod hangs 0.25 m to the grabber's left, across its front-left propeller's disc and
    # clear of the body (0.235 m half width), the legs and the ring; the props sit at mid-rod.
    sc = make_scenario(target={"pattern": {"type": "hover", "center_m": [6.0, 0.25, 7.8]}})
    sim = Simulation(sc)
    g = sim.vehicles["grabber"]
    g.arm_and_takeoff(7.0)
    ref = _judged(sim, 8.0)
    assert not ref.verdicts
    ref = _judged(sim, 7.0, lambda s: g.send_body_velocity(BodyVelocityCommand(s.t, np.array([1.0, 0, 0]), 0.0)))
    strike = ref.foul
    assert strike is not None and strike.kind == EventKind.COLLISION and strike.subject == "grabber"
    us, rod = strike.contact
    assert (us.part, rod.part) == (Part.AIRFRAME, Part.ROD) and "prop" in us.geom
    assert "rod" in strike.detail and "prop" in strike.detail
    # The world reported the contact, with its parts; the verdict is the referee's, once.
    reported = [e for e in sim.world.events if e.kind == EventKind.CONTACT]
    assert reported and reported[0].contact == strike.contact
    assert len([v for v in ref.verdicts if v.contact == strike.contact]) == 1
    assert not [e for e in sim.world.events if e.kind == EventKind.COLLISION]


def test_the_ball_dropped_on_the_airframe_is_a_collision(make_scenario):
    sim = Simulation(make_scenario())
    g, w = sim.vehicles["grabber"], sim.world
    g.arm_and_takeoff(5.0)
    sim.run_for(6.0)
    w.release_ball()
    p, _ = w.pose("grabber")
    w.set_ball_motion(p + np.array([0.0, 0.0, 0.5]), np.array([0.0, 0.0, -1.0]))
    ref = _judged(sim, 1.0)
    assert ref.foul is not None and ref.foul.kind == EventKind.COLLISION
    assert ref.foul.contact[0] == Touch("grabber", Part.AIRFRAME, "grabber_body")
    assert ref.foul.contact[1].part == Part.BALL
    assert ref.verdict(None, 0) == Cause.COLLISION


def test_contact_rules_part_by_part():
    prop = Touch("grabber", Part.AIRFRAME, "grabber_prop0")
    ring = Touch("grabber", Part.MANIPULATOR, "grabber_ring0")
    rod = Touch("target", Part.ROD, "target_rod")
    drone = Touch("target", Part.DRONE, "target_body")
    ball = Touch("ball", Part.BALL, "ball")
    other = Touch("tracker", Part.AIRFRAME, "tracker_leg0")
    assert collision(prop, rod, False) and collision(ring, drone, False) and collision(prop, other, False)
    assert collision(ring, rod, False) is None            # the rod in the basket's slot
    assert collision(ring, ball, False) is None           # the ball in the ring and basket
    assert collision(prop, ball, False) and collision(prop, ball, True) is None
    assert collision(prop, Touch("ground", Part.GROUND, "ground"), False) is None
    pole = Touch("object", Part.OBJECT, "red_pole_ball_pole")
    assert collision(ring, pole, False) and collision(Touch("grabber", Part.AIRFRAME, "grabber_leg1"), pole, True)
    assert collision(ball, pole, False) is None and collision(rod, pole, False) is None


def _pair(make_scenario, gap_m):
    return make_scenario(uavs=[{"name": "a", **IDLE_UAV, "start_m": [0.0, 0.0, 0.0]},
                               {"name": "b", **IDLE_UAV, "start_m": [gap_m, 0.0, 0.0]}])


def test_two_uavs_closing_in_are_a_separation_failure(make_scenario):
    sim = Simulation(_pair(make_scenario, 6.0))
    a, b = sim.vehicles["a"], sim.vehicles["b"]
    for v in (a, b):
        v.arm_and_takeoff(5.0)
    ref = _judged(sim, 7.0)
    assert not ref.verdicts and 5.9 < ref.min_separation_m < 6.1

    def close_in(s):
        # 1 m/s each for 2.2 s, then stop: about 1.4 m apart, short of touching (0.76 m).
        v = 1.0 if s.t < 9.2 else 0.0
        a.send_body_velocity(BodyVelocityCommand(s.t, np.array([v, 0.0, 0.0]), 0.0))
        b.send_body_velocity(BodyVelocityCommand(s.t, np.array([-v, 0.0, 0.0]), 0.0))

    ref2 = _judged(sim, 5.0, close_in)
    foul = ref2.foul
    assert foul is not None and foul.kind == EventKind.SEPARATION and foul.value < 2.0
    assert "a and b" in foul.detail
    assert [v.kind for v in ref2.verdicts] == [EventKind.SEPARATION]   # called once, no touch
    assert ref2.verdict(None, 0) == Cause.SEPARATION


def test_two_uavs_standing_close_on_the_ground_are_not_judged(make_scenario):
    sim = Simulation(_pair(make_scenario, 1.5))
    ref = _judged(sim, 0.5)
    assert not ref.verdicts and ref.min_separation_m is None
