"""ArduPilot's JSON physics interface, without ArduPilot: its servo packets, our motors in its
order and spin, the state line in its frames, the lock-step's handling of a re-sent or restarted
frame, and a world stepped one physics step at a time as ArduPilot steps it."""

import json
import math
import socket
import struct
import time

import numpy as np
import pytest

from aircatch.config import load_scenario
from aircatch.config.airframe_geometry import boot_position
from aircatch.control.multirotor import max_rotor_thrust, rotor_layout
from aircatch.experiments.ardupilot_json import (FRAME_RATE_HZ, PWM_MAX, PWM_MIN, SERVO_MAGIC_16, SERVO_MAGIC_32,
                                                 ArdupilotLinkError, PhysicsState, ServoFrame, parse_servo_packet,
                                                 rotor_thrusts, state_line)
from aircatch.experiments.ardupilot_sitl import JsonLink, for_ardupilot, rate_gains
from aircatch.experiments.simulation import Simulation
from aircatch.geometry.rotations import euler_to_matrix

G = 9.81


def test_servo_packets_of_16_and_32_channels_parse_and_anything_else_is_refused():
    f = parse_servo_packet(struct.pack("<HHI16H", SERVO_MAGIC_16, 800, 7, *range(1000, 1016)))
    assert (f.frame_rate_hz, f.frame_count, f.pwm[0], f.pwm[15], len(f.pwm)) == (800, 7, 1000, 1015, 16)
    f = parse_servo_packet(struct.pack("<HHI32H", SERVO_MAGIC_32, 800, 8, *range(1100, 1132)))
    assert len(f.pwm) == 32 and f.pwm[31] == 1131
    for bad in (b"", b"\x00" * 40, struct.pack("<HHI16H", 1234, 800, 7, *[1500] * 16),
                struct.pack("<HHI16H", SERVO_MAGIC_16, 800, 7, *[1500] * 16)[:-2]):
        with pytest.raises(ArdupilotLinkError):
            parse_servo_packet(bad)


# ArduCopter's quad H frame (AP_MotorsMatrix.cpp, MOTOR_FRAME_TYPE_H): motor number -> (angle from
# the nose, clockwise positive, deg; spin seen from above, +1 counter-clockwise).
_H_FRAME = {1: (45.0, -1), 2: (-135.0, -1), 3: (-45.0, +1), 4: (135.0, +1)}


def test_each_arducopter_motor_drives_our_rotor_at_its_place_and_with_its_spin():
    af = load_scenario("static").uavs[0].airframe
    pos, spin = rotor_layout(af)
    for k, (angle, turn) in _H_FRAME.items():
        pwm = [PWM_MIN] * 16
        pwm[k - 1] = PWM_MAX
        thrust = rotor_thrusts(ServoFrame(800, 1, tuple(pwm)), af)
        i = int(np.argmax(thrust))
        assert thrust[i] == pytest.approx(max_rotor_thrust(af)) and sorted(thrust)[-2] == 0.0
        # Our body frame is FLU: the rotor's bearing clockwise from the nose is -atan2(y, x).
        assert math.degrees(-math.atan2(pos[i][1], pos[i][0])) == pytest.approx(angle)
        assert spin[i] == turn


def test_thrust_follows_the_curve_arducopter_linearises():
    af = load_scenario("static").uavs[0].airframe
    t_max = max_rotor_thrust(af)
    at = [rotor_thrusts(ServoFrame(800, 1, tuple([p] * 4 + [0] * 12)), af)[0] for p in (900, 1000, 1500, 2000, 2100)]
    assert at[0] == at[1] == 0.0 and at[3] == at[4] == pytest.approx(t_max)
    # Half the command gives less than half the thrust (a propeller's thrust grows faster than
    # its ESC command): what MOT_THST_EXPO undoes.
    assert 0.25 * t_max < at[2] < 0.5 * t_max


def test_the_state_line_is_arducopters_frames():
    # Level, nose to world y (ENU yaw 90 deg), which is north: ArduPilot's identity attitude.
    R = euler_to_matrix(0.0, 0.0, math.pi / 2)
    s = PhysicsState(t=12.5, p_W=(3.0, 4.0, 7.0), v_W=(1.0, 2.0, 0.5), R_WB=tuple(R.ravel()),
                     omega_B=(0.1, 0.2, 0.3), f_B=(0.0, 0.0, G), range_m=6.6)
    line = state_line(s, (1.0, 1.0, 0.5))
    assert line.startswith(b"\n") and line.endswith(b"\n")
    d = json.loads(line)
    assert d["timestamp"] == 12.5
    assert d["position"] == pytest.approx([3.0, 2.0, -6.5])         # north = y, east = x, down = -z
    assert d["velocity"] == pytest.approx([2.0, 1.0, -0.5])
    assert d["quaternion"] == pytest.approx([1.0, 0.0, 0.0, 0.0], abs=1e-9)
    assert d["imu"]["accel_body"] == pytest.approx([0.0, 0.0, -G])  # at rest an IMU reads -g on FRD z
    assert d["imu"]["gyro"] == pytest.approx([0.1, -0.2, -0.3])     # FLU rates -> FRD
    assert d["rng_1"] == pytest.approx(6.6)
    # No ground in range: no rangefinder field, so ArduPilot reads "out of range".
    assert "rng_1" not in json.loads(state_line(s.__class__(**{**s.__dict__, "range_m": math.inf}), (0, 0, 0)))


def test_a_world_stepped_by_physics_steps_is_the_world_stepped_by_control_periods():
    sc = for_ardupilot(load_scenario("static"))
    a, b = Simulation(sc, seed=3).world, Simulation(sc, seed=3).world
    name = sc.uavs[0].name
    for w in (a, b):
        w.set_rotor_thrusts(name, [max_rotor_thrust(sc.uavs[0].airframe) * 0.5] * 4)
    for _ in range(100):
        a.step()
        for _ in range(b.substeps):
            b.step_physics()
    assert a.t == pytest.approx(b.t)
    for n in (name, a.target_name):
        assert a.body_state(n).p == b.body_state(n).p


def test_an_accelerometer_on_the_ground_reads_gravity_up_and_in_a_climb_more():
    sc = for_ardupilot(load_scenario("static"))
    w = Simulation(sc, seed=0).world
    u = sc.uavs[0]
    for _ in range(400):
        w.step_physics()
    assert w.specific_force(u.name) == pytest.approx((0.0, 0.0, G), abs=0.05)
    assert w.body_state(u.name).p[2] == pytest.approx(boot_position(u)[2], abs=0.01)
    w.set_rotor_thrusts(u.name, [max_rotor_thrust(u.airframe)] * 4)
    for _ in range(160):  # 0.2 s: ten motor time constants
        w.step_physics()
    # Full thrust: the accelerometer reads thrust over mass along the body's z axis.
    fx, fy, fz = w.specific_force(u.name)
    assert fz == pytest.approx(u.airframe.thrust_to_weight * G, rel=0.05)
    assert math.hypot(fx, fy) < 0.05 * fz


def test_the_physics_runs_at_the_frame_rate_arducopter_needs():
    sc = for_ardupilot(load_scenario("collaborative"))
    assert sc.sim.physics_rate_hz == FRAME_RATE_HZ >= 1.8 * 400  # ArduCopter's "Gyro rate" arming check


def test_the_grabbers_pitch_loop_is_scaled_to_its_inertia():
    sc = load_scenario("static")
    g = rate_gains(sc.uavs[0])
    # The arm forward and the battery aft: pitch needs several times roll's gain.
    assert g["ATC_RAT_PIT_P"] > 4 * g["ATC_RAT_RLL_P"]
    assert g["ATC_RAT_PIT_P"] / g["ATC_RAT_PIT_I"] == pytest.approx(1.0)


def _packet(count):
    return struct.pack("<HHI16H", SERVO_MAGIC_16, 800, count, *[1500] * 16)


def test_the_link_steps_each_frame_once_answers_a_resend_and_refuses_a_restart():
    link = JsonLink("127.0.0.1", 0)
    ap = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    ap.settimeout(1.0)
    try:
        port = link.sock.getsockname()[1]
        ap.sendto(_packet(5), ("127.0.0.1", port))
        _poll_until(link, lambda: link.pending)
        assert link.started and link.frame.frame_count == 5
        link.reply(b"\n{\"state\":1}\n")
        assert ap.recv(100) == b"\n{\"state\":1}\n" and not link.pending
        # ArduPilot re-sends a frame whose reply it lost: answered again, not a new step.
        ap.sendto(_packet(5), ("127.0.0.1", port))
        time.sleep(0.05)
        link.poll()
        assert ap.recv(100) == b"\n{\"state\":1}\n"
        assert not link.pending
        ap.sendto(_packet(6), ("127.0.0.1", port))
        _poll_until(link, lambda: link.pending)
        # Garbage is counted and ignored.
        ap.sendto(b"hello", ("127.0.0.1", port))
        time.sleep(0.05)
        link.poll()
        assert link.bad_packets == 1
        ap.sendto(_packet(2), ("127.0.0.1", port))
        with pytest.raises(ArdupilotLinkError, match="restarted"):
            _poll_until(link, lambda: False)
    finally:
        ap.close()
        link.close()


def _poll_until(link, cond, timeout=2.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        link.poll()
        if cond():
            return
        time.sleep(0.01)
    raise AssertionError("condition not reached")
