"""The simulated autopilot flies like ArduCopter in GUIDED: hover, velocity steps, yaw rate,
take-off, landing and the set-point time-out."""

import math

import numpy as np
import pytest

from aircatch.errors import InvalidStateError
from aircatch.experiments.simulation import Simulation
from aircatch.messages import BodyVelocityCommand, EventKind, PositionCommand
from aircatch.vehicle.interface import FlightMode


def _airborne(sc, altitude=5.0, settle=8.0):
    sim = Simulation(sc)
    g = sim.vehicles["grabber"]
    g.arm_and_takeoff(altitude)
    sim.run_for(settle)
    return sim, g


def _stream(g, v, yaw_rate=0.0):
    return lambda s: g.send_body_velocity(BodyVelocityCommand(s.t, np.asarray(v, float), yaw_rate))


def test_takeoff_reaches_altitude_and_hover_holds_within_5cm_rms(make_scenario):
    sim, g = _airborne(make_scenario())
    assert g.mode() == FlightMode.HOLD
    assert sim.world.body_state("grabber").p[2] == pytest.approx(5.0 + sim.world.layout.gear_height["grabber"], abs=0.1)
    ps = []
    sim.run_for(10.0, lambda s: ps.append(s.world.body_state("grabber").p))
    ps = np.array(ps)
    rms = math.sqrt(((ps - ps.mean(axis=0)) ** 2).sum(axis=1).mean())
    assert rms < 0.05


def test_forward_velocity_step_rise_time_and_overshoot(make_scenario):
    sim, g = _airborne(make_scenario())
    t0, out = sim.t, []

    def tick(s):
        _stream(g, [3.0, 0.0, 0.0])(s)
        st = s.world.body_state("grabber")
        R = np.array(st.R).reshape(3, 3)
        yaw = math.atan2(R[1, 0], R[0, 0])
        heading = np.array([math.cos(yaw), math.sin(yaw), 0.0])
        out.append((s.t - t0, float(np.dot(st.v, heading))))

    sim.run_for(4.0, tick)
    t, v = np.array(out).T
    assert t[np.argmax(v >= 0.9 * 3.0)] <= 1.5
    assert v.max() <= 3.0 * 1.15
    assert v[-50:].mean() == pytest.approx(3.0, abs=0.1)


def test_body_velocity_is_in_the_heading_frame(make_scenario):
    sc = make_scenario(uavs=[{"name": "grabber", "manipulator": {}, "start_yaw_deg": 90.0}])
    sim, g = _airborne(sc)
    sim.run_for(4.0, _stream(g, [0.0, 2.0, 0.0]))
    v = sim.world.body_state("grabber").v
    # Facing +y (yaw 90 deg), "left" is world -x.
    assert v[0] == pytest.approx(-2.0, abs=0.15) and abs(v[1]) < 0.15


def test_yaw_rate_command_is_tracked_within_10_percent_after_1s(make_scenario):
    sim, g = _airborne(make_scenario())
    t0, out = sim.t, []
    sim.run_for(3.0, lambda s: (_stream(g, [0, 0, 0], 0.5)(s),
                                out.append((s.t - t0, s.world.body_state("grabber").omega[2]))))
    t, w = np.array(out).T
    late = w[t > 1.0]
    assert np.all(np.abs(late - 0.5) <= 0.05)


def test_vertical_and_horizontal_speed_limits_hold(make_scenario):
    sim, g = _airborne(make_scenario())
    vz, vh = [], []
    sim.run_for(3.0, lambda s: (_stream(g, [30.0, 0.0, 10.0])(s),
                                vz.append(s.world.body_state("grabber").v[2])))
    assert max(vz) <= 3.0 * 1.05
    sim.run_for(6.0, lambda s: (_stream(g, [30.0, 0.0, 0.0])(s),
                                vh.append(math.hypot(*s.world.body_state("grabber").v[:2]))))
    assert max(vh) <= 12.0 * 1.05


def test_lost_setpoint_stream_stops_the_vehicle_after_3s(make_scenario):
    sim, g = _airborne(make_scenario())
    g.send_body_velocity(BodyVelocityCommand(sim.t, np.array([2.0, 0.0, 0.0]), 0.0))
    sim.run_for(2.5)
    assert g.mode() == FlightMode.GUIDED_VELOCITY
    assert math.hypot(*sim.world.body_state("grabber").v[:2]) > 1.5
    sim.run_for(4.0)
    assert g.mode() == FlightMode.HOLD
    assert math.hypot(*sim.world.body_state("grabber").v[:2]) < 0.2


def test_position_target_is_reached_and_land_disarms(make_scenario):
    sim, g = _airborne(make_scenario())
    g.send_position(PositionCommand(sim.t, np.array([4.0, -3.0, 4.0]), yaw=1.0))
    sim.run_for(10.0)
    st = g.state()
    assert np.linalg.norm(st.p_W - [4.0, -3.0, 4.0]) < 0.15
    assert st.yaw == pytest.approx(1.0, abs=0.05)
    g.land()
    sim.run_for(15.0)
    assert g.mode() == FlightMode.LANDED and not g.state().armed
    assert sim.world.body_state("grabber").p[2] < sim.world.layout.gear_height["grabber"] + 0.05
    assert g.lidar_altitude() < 0.6
    touchdown = [e for e in sim.world.events if e.kind == EventKind.GROUND_CONTACT]
    assert len(touchdown) == 1 and touchdown[0].subject == "grabber"


@pytest.mark.parametrize("moving", [False, True])
def test_land_comes_down_where_it_was_engaged_in_gusty_wind(make_scenario, moving):
    """LAND holds its place horizontally, as ArduCopter's and PX4's do, rather than zero
    velocity only, which in a 5 m/s wind with gusts drifted up to 0.2 m in a 6 m descent and,
    sent at 1.5 m/s, ran on 0.8-0.9 m.  From 1.5 m/s it comes down at its stopping point (the
    jerk-limited stop runs on about 0.3 m).  With a true estimate, so that what is measured is
    the autopilot: an EKF's own drift moves the vehicle with it in any mode."""
    sim, g = _airborne(make_scenario(wind={"mean_speed_mps": 5.0, "direction_deg": 60.0}, seed=0), altitude=6.0)
    if moving:
        sim.run_for(3.0, _stream(g, [1.5, 0.0, 0.0]))
    engaged = np.array(sim.world.body_state("grabber").p)
    g.land()
    sim.run_for(20.0)
    assert g.mode() == FlightMode.LANDED
    drift = math.hypot(*(np.array(sim.world.body_state("grabber").p) - engaged)[:2])
    assert drift < (0.4 if moving else 0.1), drift


def test_with_a_gnss_estimate_land_disarms_soon_after_touchdown_and_not_before(make_scenario):
    """The land detector keys on the throttle at its lower limit, as ArduCopter's does: the
    estimate's vertical velocity wandering on the ground must not keep the motors running (a
    vehicle fighting the ground tips over), and a steady descent in the air is not a landing.
    Eight seeds: a detector on the climb rate alone waited 6 s on one of them."""
    uav = make_scenario().uavs[0].model_dump(mode="json")
    uav["sensors"]["estimator"] = {"preset": "gnss"}
    for seed in range(8):
        sim, g = _airborne(make_scenario(uavs=[uav], seed=seed), altitude=6.0)
        g.land()
        landed_at = []
        sim.run_for(17.0, lambda s: landed_at.append(s.t) if g.mode() == FlightMode.LANDED
                    and not landed_at else None)
        touchdown = [e.t for e in sim.world.events if e.kind == EventKind.GROUND_CONTACT]
        assert touchdown and landed_at, (seed, touchdown, g.mode())
        assert touchdown[0] < landed_at[0] < touchdown[0] + 2.0, (seed, touchdown, landed_at)
        assert not g.state().armed


def test_a_distant_position_target_is_flown_to_without_overshoot(make_scenario):
    """Like AC_PosControl, the vehicle slows in time for a point 20 m away: it passes it by at
    most half a metre (a transit that overshoots flies into what it was told to stop short of)."""
    sim, g = _airborne(make_scenario())
    goal = np.array([20.0, 0.0, 5.0])
    g.send_position(PositionCommand(sim.t, goal, yaw=0.0))
    furthest, fastest = -np.inf, 0.0
    for _ in range(150):
        sim.run_for(0.1)
        st = g.state()
        furthest, fastest = max(furthest, st.p_W[0]), max(fastest, float(np.linalg.norm(st.v_W[:2])))
    assert fastest > 5.0                       # it does cruise, not creep
    assert furthest - goal[0] < 0.5
    assert np.linalg.norm(g.state().p_W - goal) < 0.15


def test_non_finite_commands_are_refused(make_scenario):
    sim, g = _airborne(make_scenario(), settle=1.0)
    with pytest.raises(InvalidStateError):
        g.send_body_velocity(BodyVelocityCommand(sim.t, np.array([np.nan, 0, 0]), 0.0))
    with pytest.raises(InvalidStateError):
        g.arm_and_takeoff(float("nan"))
    with pytest.raises(InvalidStateError):
        sim.world.set_rotor_thrusts("grabber", [1.0, 1.0, float("inf"), 1.0])


def test_a_non_finite_state_estimate_stops_the_autopilot_with_a_clear_error():
    from aircatch.config.models import AirframeConfig, AutopilotConfig
    from aircatch.vehicle.autopilot import Autopilot

    ap = Autopilot(AirframeConfig(), AutopilotConfig(), 0.01)
    level = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)
    ap.arm_and_takeoff(0.0, (0.0, 0.0, 0.0), 0.0, 5.0)
    thrusts = ap.update(0.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), level, (0.0, 0.0, 0.0), 0.0)
    assert all(f > 0.0 for f in thrusts)  # climbing
    # The cascade's limits alone would clamp a NaN to one of their bounds and fly on.
    with pytest.raises(InvalidStateError, match="not finite"):
        ap.update(0.01, (0.0, float("nan"), 0.0), (0.0, 0.0, 0.0), level, (0.0, 0.0, 0.0), 0.0)


def test_rate_integrator_holds_while_the_torque_is_clipped():
    """Anti-windup in the rate loop (as ArduCopter's AC_PID under a motor limit): a rate error
    the rotors cannot answer must not charge the integrator, or unwinding it later throws the
    vehicle the other way."""
    from aircatch.config.models import AirframeConfig, AutopilotConfig
    from aircatch.control.multirotor import ControlTarget, MultirotorController

    c = MultirotorController(AirframeConfig(), AutopilotConfig(), 0.01)
    level = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)
    hover = ControlTarget(v_W=(0.0, 0.0, 0.0), yaw=0.0)
    for _ in range(20):          # a small rate error: the integrator moves
        c.update(hover, (0, 0, 5), (0, 0, 0), level, (0.0, 0.02, 0.0))
    small = c.i_rate[1]
    assert small != 0.0
    for _ in range(50):          # pitching at 10 rad/s: the pitch torque is at its clip
        c.update(hover, (0, 0, 5), (0, 0, 0), level, (0.0, 10.0, 0.0))
    assert c.i_rate[1] == small


def _mixer():
    from aircatch.config.models import AirframeConfig, AutopilotConfig
    from aircatch.control.multirotor import MultirotorController, max_rotor_thrust, mixer_matrix

    af = AirframeConfig()
    c = MultirotorController(af, AutopilotConfig(), 0.01)
    allocation = np.linalg.inv(mixer_matrix(af))   # rotor thrusts -> [T, tau_x, tau_y, tau_z]
    return c, allocation, max_rotor_thrust(af), af.mass_kg * 9.81


def test_the_mixer_gives_the_asked_thrust_and_torques_where_the_rotors_can():
    c, allocation, _, hover = _mixer()
    asked = np.array([hover, 0.3, -0.2, 0.05])
    got = allocation @ np.array(c.mix(*asked, 0.5))
    assert got == pytest.approx(asked, abs=1e-9)


def test_at_saturation_the_mixer_keeps_roll_and_pitch_and_gives_up_yaw():
    """ArduCopter's priorities (AP_MotorsMatrix): a hard yaw demand on top of a strong roll
    demand must not drive rotors to zero and lose the roll, which is what tips a vehicle over."""
    c, allocation, t_max, hover = _mixer()
    roll = 0.3 * t_max * allocation[1].max() * 2      # a strong roll: 0.15 of a rotor's range each way
    yaw = allocation[3] @ np.where(allocation[3] > 0, t_max, 0.0) * 0.8
    f = np.array(c.mix(hover, roll, 0.0, yaw, 0.5))
    got = allocation @ f
    assert np.all(f >= 0.0) and np.all(f <= t_max)
    assert got[1] == pytest.approx(roll, rel=1e-9)
    assert got[2] == pytest.approx(0.0, abs=1e-9)
    assert 0.0 < got[3] < 0.7 * yaw        # the yaw gets what is left, in its own sense


def test_a_roll_and_pitch_demand_beyond_the_rotors_is_scaled_down_keeping_its_direction():
    c, allocation, t_max, hover = _mixer()
    big = 2.0 * t_max * allocation[1].max() * 2
    f = np.array(c.mix(hover, big, -0.5 * big, 0.0, 0.5))
    got = allocation @ f
    assert np.all(f >= 0.0) and np.all(f <= t_max)
    assert got[2] / got[1] == pytest.approx(-0.5, rel=1e-9)
    assert got[1] < big


@pytest.mark.slow
def test_grabber_with_its_arm_out_stays_within_its_tilt_limit_through_a_mission():
    """Collaborative seed 38 flies a long arm-out track while yawing in gusty wind: with a stiff
    attitude loop and a winding rate integrator the grabber fell into a torque-saturated pitch
    oscillation that grew past 60 degrees and tumbled it to the ground."""
    from aircatch.config.loader import load_scenario
    from aircatch.experiments.mission_run import CameraMode, MissionRun

    # At the scenario's nominal geometry: seed 38's gusts on the flight this test was written for.
    run = MissionRun(load_scenario("collaborative").model_copy(update={"randomize": None}), 38, CameraMode.MODEL)
    limit = next(u for u in run.scenario.uavs if u.name == run.grabber.name).autopilot.max_tilt_deg
    worst = 0.0
    try:
        while not run.finished:
            run.step()
            R = run.sim.world.body_state(run.grabber.name).R
            worst = max(worst, math.degrees(math.acos(max(-1.0, min(1.0, R[8])))))
    finally:
        run.close()
    assert worst < limit + 5.0
    assert run.result(0.0).captured


def test_land_disarms_on_the_ground_while_the_position_loop_asks_for_a_lean_it_cannot_have():
    """Tipped nose-down 15 deg on the ball in its basket and 3 m short of where LAND was
    engaged, a grabber cannot move, and its position loop asks for more lean.  As in
    ArduCopter's update_throttle_mix, landing that request does not hold the collective up for
    the attitude, so the throttle falls and the land detector fires in about 1.5 s; counted, it
    took 3.2 s (moving trial 199 stood on its basket for 3 s and rolled over)."""
    from aircatch.config.models import AirframeConfig, AutopilotConfig
    from aircatch.vehicle.autopilot import Autopilot

    ap = Autopilot(AirframeConfig(), AutopilotConfig(), 0.01)
    ap.arm_and_takeoff(0.0, (0.0, 0.0, 0.0), 0.0, 5.0)
    ap.land((0.0, 0.0, 0.4), (0.0, 0.0, 0.0))
    c, s = math.cos(math.radians(15.0)), math.sin(math.radians(15.0))
    nose_down = (c, 0.0, s, 0.0, 1.0, 0.0, -s, 0.0, c)
    k = 0
    while ap.mode == FlightMode.LAND and k < 600:
        ap.update(0.01 * k, (-3.0, 0.0, 0.4), (0.0, 0.0, 0.0), nose_down, (0.0, 0.0, 0.0), 0.0)
        k += 1
    assert ap.mode == FlightMode.LANDED and 0.01 * k < 2.0, k
