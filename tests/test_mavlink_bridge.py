"""The MAVLink bridge: every message it sends, decoded by pymavlink and checked field by field
against ArduPilot's documentation (frame, type_mask, units, signs); its reading of telemetry into
the simulator's types; the take-off sequence; the velocity watchdog; the servo and the grab
switch."""

import logging
import math
import socket
import time

import numpy as np
import pytest
from mavlink_fakes import FakeAutopilot

from aircatch.geometry.rotations import quat_to_matrix
from aircatch.messages import BodyVelocityCommand, PositionCommand
from aircatch.vehicle import mavlink_messages as mm
from aircatch.vehicle.interface import FlightMode
from aircatch.vehicle.mavlink_config import ArmServoConfig, GrabSource, GrabSwitchConfig, MavlinkConfig
from aircatch.vehicle.mavlink_vehicle import MavlinkVehicle, VehicleCommandError, VehicleLinkError

mav = mm.mav


def _roundtrip(msg):
    """Pack with one MAVLink instance, decode with another: what the autopilot would read."""
    buf = msg.pack(mm.parser(245, 191))
    out = mm.parser(1, 1).parse_buffer(buf)
    assert out and len(out) == 1
    return out[0]


def _bits(mask):
    names = [n for n in dir(mav) if n.startswith("POSITION_TARGET_TYPEMASK_") and not n.endswith("ENUM_END")]
    return {n[len("POSITION_TARGET_TYPEMASK_"):] for n in names if mask & getattr(mav, n)}


# ------------------------------------------------------------------------------ messages
def test_velocity_type_mask_bit_by_bit():
    # Documented "Use Velocity" 0x0DC7 minus the yaw-rate-ignore bit: velocity and yaw rate used.
    assert mm.MASK_VELOCITY_YAW_RATE == 0x0DC7 & ~mav.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE == 1479
    assert _bits(mm.MASK_VELOCITY_YAW_RATE) == {"X_IGNORE", "Y_IGNORE", "Z_IGNORE", "AX_IGNORE", "AY_IGNORE",
                                                "AZ_IGNORE", "YAW_IGNORE"}
    # 0x07C7 would add FORCE_SET (bit 10), which the documentation's masks never set.
    assert _bits(0x07C7) - _bits(mm.MASK_VELOCITY_YAW_RATE) == {"FORCE_SET"}
    assert _bits(mm.MASK_POSITION) == {"VX_IGNORE", "VY_IGNORE", "VZ_IGNORE", "AX_IGNORE", "AY_IGNORE",
                                       "AZ_IGNORE", "YAW_IGNORE", "YAW_RATE_IGNORE"}
    assert mm.MASK_POSITION == 3576  # the documentation's "Use Position"


def test_body_velocity_message_fields_frame_and_signs():
    cmd = BodyVelocityCommand(0.0, np.array([1.5, 0.4, 0.3]), math.radians(10.0))  # fwd, left, up; CCW
    m = _roundtrip(mm.body_velocity_message(cmd, 7, 1, 123456))
    assert m.get_type() == "SET_POSITION_TARGET_LOCAL_NED"
    assert (m.target_system, m.target_component, m.time_boot_ms) == (7, 1, 123456)
    assert m.coordinate_frame == mav.MAV_FRAME_BODY_OFFSET_NED == 9
    assert m.type_mask == 1479
    # forward, right, down (m/s): left 0.4 -> right -0.4; up 0.3 -> down -0.3
    assert (m.vx, m.vy, m.vz) == pytest.approx((1.5, -0.4, -0.3))
    # rad/s, clockwise positive: 10 deg/s counter-clockwise -> -0.1745
    assert m.yaw_rate == pytest.approx(-math.radians(10.0), rel=1e-6)
    assert (m.x, m.y, m.z, m.afx, m.afy, m.afz, m.yaw) == (0, 0, 0, 0, 0, 0, 0)


def test_position_message_is_ned_from_the_ekf_origin():
    origin = np.array([-12.0, -4.0, 0.0])
    m = _roundtrip(mm.position_message([-2.0, 1.0, 6.0], math.pi / 2, origin, 3, 1, 0))
    assert m.coordinate_frame == mav.MAV_FRAME_LOCAL_NED == 1
    assert m.type_mask == mm.MASK_POSITION_YAW == 2552
    # 10 m east and 5 m north of the origin, 6 m up -> n 5, e 10, d -6
    assert (m.x, m.y, m.z) == pytest.approx((5.0, 10.0, -6.0))
    assert m.yaw == pytest.approx(0.0, abs=1e-6)  # facing north
    m = _roundtrip(mm.position_message([0.0, 0.0, 5.0], None, np.zeros(3), 3, 1, 0))
    assert m.type_mask == 3576


def test_commands():
    m = _roundtrip(mm.set_mode_command(mm.COPTER_MODE_GUIDED, 1, 1))
    assert (m.command, m.param1, m.param2) == (mav.MAV_CMD_DO_SET_MODE, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4)
    assert _roundtrip(mm.set_mode_command(mm.COPTER_MODE_LAND, 1, 1)).param2 == 9
    assert _roundtrip(mm.set_mode_command(mm.COPTER_MODE_RTL, 1, 1)).param2 == 6
    m = _roundtrip(mm.arm_command(True, 1, 1))
    assert (m.command, m.param1, m.param2) == (400, 1.0, 0.0)
    assert _roundtrip(mm.arm_command(False, 1, 1, force=True)).param2 == 21196
    m = _roundtrip(mm.takeoff_command(6.5, 1, 1))
    assert (m.command, m.param7) == (mav.MAV_CMD_NAV_TAKEOFF, 6.5)
    m = _roundtrip(mm.set_servo_command(9, 1900, 1, 1))
    assert (m.command, m.param1, m.param2) == (183, 9, 1900)
    m = _roundtrip(mm.message_interval_command(mm.message_id("LOCAL_POSITION_NED"), 30.0, 1, 1, confirmation=2))
    assert (m.command, m.param1, m.confirmation) == (511, 32, 2)
    assert m.param2 == pytest.approx(1e6 / 30.0)


# ------------------------------------------------------------------------- with a vehicle
@pytest.fixture
def fake():
    ap = FakeAutopilot()
    yield ap
    ap.close()


def _vehicle(ap, **kw):
    cfg = MavlinkConfig(url=ap.url, command_timeout_s=0.3, command_retries=1, heartbeat_timeout_s=3.0,
                        **kw.pop("cfg", {}))
    return MavlinkVehicle("uav", cfg, origin_W=kw.pop("origin", (0.0, 0.0, 0.0)), **kw)


def _wait(pred, timeout=3.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(0.01)
    return pred()


def test_connect_requests_streams_and_sends_heartbeats(fake):
    with _vehicle(fake) as v:
        v.connect()
        assert v.target_system == 1
        ivals = {int(m.param1): m.param2 for m in fake.messages("COMMAND_LONG") if m.command == 511}
        assert ivals[mm.message_id("LOCAL_POSITION_NED")] == pytest.approx(1e6 / 50)
        assert mm.message_id("ATTITUDE") in ivals and mm.message_id("DISTANCE_SENSOR") in ivals
        hb = fake.messages("HEARTBEAT")
        assert hb and hb[0].type == mav.MAV_TYPE_ONBOARD_CONTROLLER and hb[0].autopilot == mav.MAV_AUTOPILOT_INVALID
        assert fake.messages("HEARTBEAT")[0].get_srcComponent() == 191


def test_guided_timeout_is_set_in_the_autopilot_checked_and_restored(fake):
    # A stalled companion cannot stop the vehicle from a thread of its own process: ArduPilot's
    # GUIDED time-out must.  Set at connect, read back, put back on close.
    with _vehicle(fake) as v:
        v.connect()
        assert fake.params["GUID_TIMEOUT"] == pytest.approx(1.0)
        assert v.param("GUID_TIMEOUT") == pytest.approx(1.0)
    assert fake.params["GUID_TIMEOUT"] == pytest.approx(3.0)
    # A value the autopilot will not take stops the connection with the parameter named.
    fake.params_fixed.add("GUID_TIMEOUT")
    with _vehicle(fake) as v, pytest.raises(VehicleCommandError, match="GUID_TIMEOUT set to 1 did not take.*3"):
        v.connect()
    # So does a parameter this autopilot does not have.
    with _vehicle(fake, cfg={"autopilot_params": {"NO_SUCH_PARAM": 1.0}}) as v, \
            pytest.raises(VehicleCommandError, match="NO_SUCH_PARAM.*no PARAM_VALUE"):
        v.connect()


def test_no_autopilot_is_a_link_error():
    silent = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    silent.bind(("127.0.0.1", 0))
    try:
        cfg = MavlinkConfig(url=f"udpout:127.0.0.1:{silent.getsockname()[1]}")
        with pytest.raises(VehicleLinkError, match="no autopilot heartbeat"):
            MavlinkVehicle("uav", cfg).connect(timeout_s=0.5)
    finally:
        silent.close()


def test_telemetry_becomes_enu_flu_state(fake):
    fake.stream = [
        lambda: mav.MAVLink_local_position_ned_message(0, 1.0, 2.0, -3.0, 0.5, -0.2, -0.1),
        lambda: mav.MAVLink_attitude_message(0, 0.1, 0.2, 0.3, 0.01, 0.02, 0.03),
        lambda: mav.MAVLink_distance_sensor_message(0, 20, 10000, 312, 0, 0, mm.ROTATION_DOWN, 1),
    ]
    with _vehicle(fake, origin=(10.0, 20.0, 0.0)) as v:
        v.connect()
        assert _wait(lambda: v.has_state() and math.isfinite(v.lidar_altitude()))
        st = v.state()
        assert st.p_W == pytest.approx([12.0, 21.0, 3.0])  # origin + (east 2, north 1, up 3)
        assert st.v_W == pytest.approx([-0.2, 0.5, 0.1])
        R = quat_to_matrix(st.q_WB)
        assert R[2, 0] == pytest.approx(math.sin(0.2))          # nose up
        assert st.yaw == pytest.approx(math.pi / 2 - 0.3)        # 0.3 rad east of north
        assert st.omega_B == pytest.approx([0.01, -0.02, -0.03])
        assert v.lidar_altitude() == pytest.approx(3.12)
        assert v.mode() == FlightMode.DISARMED


def test_lidar_out_of_range_and_sideways_sensors(fake):
    fake.stream = [lambda: mav.MAVLink_distance_sensor_message(0, 20, 10000, 10001, 0, 0, mm.ROTATION_DOWN, 1),
                   lambda: mav.MAVLink_distance_sensor_message(0, 20, 10000, 150, 0, 1, 0, 1)]
    with _vehicle(fake) as v:
        v.connect()
        time.sleep(0.3)
        assert v.lidar_altitude() == math.inf


def test_without_a_rangefinder_the_ekf_height_stands_in(fake):
    # A vehicle with no downward rangefinder: a floor that read inf would never apply.
    fake.stream = [lambda: mav.MAVLink_local_position_ned_message(0, 1.0, 2.0, -4.0, 0, 0, 0),
                   lambda: mav.MAVLink_attitude_message(0, 0, 0, 0, 0, 0, 0)]
    with _vehicle(fake, origin=(0.0, 0.0, 0.5)) as v:
        v.connect()
        assert _wait(v.has_state)
        assert v.lidar_altitude() == pytest.approx(4.5)


def test_takeoff_sequence_guided_arm_takeoff_then_hold(fake):
    z = {"up": 0.0}
    fake.stream = [lambda: mav.MAVLink_local_position_ned_message(0, 0.0, 0.0, -z["up"], 0, 0, 0),
                   lambda: mav.MAVLink_attitude_message(0, 0, 0, 0, 0, 0, 0)]
    with _vehicle(fake) as v:
        v.connect()
        assert _wait(v.has_state)
        v.arm_and_takeoff(5.0)
        assert _wait(lambda: any(m.command == mav.MAV_CMD_NAV_TAKEOFF for m in fake.messages("COMMAND_LONG")))
        cmds = [m.command for m in fake.messages("COMMAND_LONG") if m.command != 511]
        assert cmds == [mav.MAV_CMD_DO_SET_MODE, mav.MAV_CMD_COMPONENT_ARM_DISARM, mav.MAV_CMD_NAV_TAKEOFF]
        assert fake.custom_mode == 4 and fake.armed
        assert v.mode() == FlightMode.TAKEOFF
        z["up"] = 4.9
        assert _wait(lambda: v.mode() == FlightMode.HOLD)
        v.land()
        assert _wait(lambda: fake.custom_mode == mm.COPTER_MODE_LAND)
        assert v.mode() == FlightMode.LAND
        fake.armed = False
        assert _wait(lambda: v.mode() == FlightMode.LANDED)


def test_refused_arming_is_an_error_with_the_autopilots_reason(fake):
    fake.results[mav.MAV_CMD_COMPONENT_ARM_DISARM] = mav.MAV_RESULT_DENIED
    fake.stream = [lambda: mav.MAVLink_local_position_ned_message(0, 0, 0, 0, 0, 0, 0),
                   lambda: mav.MAVLink_attitude_message(0, 0, 0, 0, 0, 0, 0),
                   lambda: mav.MAVLink_statustext_message(mav.MAV_SEVERITY_CRITICAL, b"PreArm: Need Position Estimate")]
    with _vehicle(fake) as v:
        v.connect()
        assert _wait(v.has_state)
        with pytest.raises(VehicleCommandError, match="arming refused.*DENIED.*PreArm"):
            v.arm_and_takeoff(5.0, wait=True)
        assert v.mode() == FlightMode.DISARMED and v.error is not None


def test_a_refusal_quotes_the_text_that_follows_its_ack_not_an_older_one():
    # ArduPilot acknowledges first and explains just after; an older text is about something else.
    ap = FakeAutopilot(results={mav.MAV_CMD_DO_SET_MODE: mav.MAV_RESULT_FAILED},
                       texts_after_ack={mav.MAV_CMD_DO_SET_MODE: b"Mode change to LAND failed: init failed"})
    ap.stream = [lambda: mav.MAVLink_statustext_message(mav.MAV_SEVERITY_INFO, b"EKF3 IMU0 is using GPS")]
    try:
        with _vehicle(ap) as v:
            v.connect()
            assert _wait(lambda: any("using GPS" in x[2] for x in v.status_texts))
            with pytest.raises(VehicleCommandError) as e:
                v.land(wait=True)
            assert "LAND failed: init failed" in str(e.value) and "using GPS" not in str(e.value)
    finally:
        ap.close()


def test_a_refused_arm_servo_is_logged_and_the_vehicle_flies_on(fake):
    # Another function owns the arm's servo output: DO_SET_SERVO is refused.  Ending the run for
    # it would leave the vehicle in the air with nothing commanding it.
    fake.results[mav.MAV_CMD_DO_SET_SERVO] = mav.MAV_RESULT_DENIED
    with _vehicle(fake, arm=ArmServoConfig(channel=10, pwm_retracted=1000, pwm_extended=2000), stroke_m=0.4) as v:
        v.connect()
        v.set_arm_extension(0.4)
        assert _wait(lambda: v.refusals)
        assert "servo 10 to 2000 us refused" in v.refusals[0]
        assert v.error is None
        # A critical command's refusal still is the vehicle's error.
        fake.results[mav.MAV_CMD_DO_SET_MODE] = mav.MAV_RESULT_DENIED
        v.land()
        assert _wait(lambda: v.error is not None)


def test_unacknowledged_command_is_retried_then_an_error():
    ap = FakeAutopilot(ack=False)
    try:
        with _vehicle(ap) as v:
            v.connect()
            with pytest.raises(VehicleCommandError, match="no COMMAND_ACK"):
                v.land(wait=True)
            modes = [m for m in ap.messages("COMMAND_LONG") if m.command == mav.MAV_CMD_DO_SET_MODE]
            assert [m.confirmation for m in modes] == [0, 1]
    finally:
        ap.close()


def test_velocity_is_streamed_then_stopped_by_the_watchdog(fake):
    fake.armed, fake.custom_mode = True, mm.COPTER_MODE_GUIDED  # flying in GUIDED
    fake.stream = [lambda: mav.MAVLink_local_position_ned_message(0, 0, 0, -5, 0, 0, 0),
                   lambda: mav.MAVLink_attitude_message(0, 0, 0, 0, 0, 0, 0)]
    with _vehicle(fake, cfg={"stream_rate_hz": 20.0, "watchdog_timeout_s": 0.5}) as v:
        v.connect()
        assert _wait(v.has_state)
        t0 = time.monotonic()
        v.send_body_velocity(BodyVelocityCommand(v.clock(), np.array([1.0, 0.0, 0.0]), 0.2))
        assert v.mode() == FlightMode.GUIDED_VELOCITY
        # the onboard stack stalls: no further command
        assert _wait(lambda: v.watchdog_trips == 1, timeout=2.0)
        time.sleep(0.2)
        sp = [(t - t0, m) for t, m in fake.timed("SET_POSITION_TARGET_LOCAL_NED") if t >= t0 - 0.01]
        moving = [t for t, m in sp if m.vx == pytest.approx(1.0)]
        stops = [t for t, m in sp if m.vx == 0 and m.yaw_rate == 0 and m.type_mask == 1479]
        # re-sent at about the stream rate while fresh (0.5 s at 20 Hz: about 10), then one stop
        assert 6 <= len(moving) <= 12
        assert stops and 0.45 <= stops[0] <= 1.0 and stops[0] > max(moving)
        assert v.mode() == FlightMode.HOLD
        # a new command resumes the stream
        v.send_body_velocity(BodyVelocityCommand(v.clock(), np.array([0.5, 0.0, 0.0]), 0.0))
        assert v.mode() == FlightMode.GUIDED_VELOCITY


def test_position_and_hold_keep_the_heading(fake):
    fake.armed, fake.custom_mode = True, mm.COPTER_MODE_GUIDED
    fake.stream = [lambda: mav.MAVLink_local_position_ned_message(0, 1.0, 2.0, -5, 0, 0, 0),
                   lambda: mav.MAVLink_attitude_message(0, 0, 0, 0.5, 0, 0, 0)]
    with _vehicle(fake) as v:
        v.connect()
        assert _wait(v.has_state)
        v.send_position(PositionCommand(0.0, np.array([3.0, 4.0, 6.0]), None))
        v.hold()
        assert _wait(lambda: len(fake.messages("SET_POSITION_TARGET_LOCAL_NED")) >= 2)
        pos, hold = fake.messages("SET_POSITION_TARGET_LOCAL_NED")[-2:]
        assert (pos.x, pos.y, pos.z) == pytest.approx((4.0, 3.0, -6.0))
        assert pos.type_mask == 2552 and pos.yaw == pytest.approx(0.5)
        assert (hold.x, hold.y, hold.z, hold.yaw) == pytest.approx((1.0, 2.0, -5.0, 0.5))
        assert v.mode() == FlightMode.HOLD


def test_arm_servo_pwm(fake):
    with _vehicle(fake, arm=ArmServoConfig(channel=10, pwm_retracted=1000, pwm_extended=2000), stroke_m=0.4) as v:
        v.connect()
        v.set_arm_extension(0.1)
        v.set_arm_extension(0.1)  # unchanged: not re-sent at once
        v.set_arm_extension(1.0)  # beyond the stroke: clipped
        assert _wait(lambda: len([m for m in fake.messages("COMMAND_LONG") if m.command == 183]) >= 2)
        servo = [(m.param1, m.param2) for m in fake.messages("COMMAND_LONG") if m.command == 183]
        assert servo == [(10, 1250), (10, 2000)]
        assert v.arm_extension_commanded == pytest.approx(0.4)
    with _vehicle(fake) as v2:
        with pytest.raises(NotImplementedError):
            v2.set_arm_extension(0.1)


@pytest.mark.parametrize("grab, closed, opened", [
    (GrabSwitchConfig(source=GrabSource.BUTTON, button=2),
     lambda: mav.MAVLink_button_change_message(0, 0, 0b10), lambda: mav.MAVLink_button_change_message(0, 0, 0b01)),
    (GrabSwitchConfig(source=GrabSource.BUTTON, button=1, invert=True),
     lambda: mav.MAVLink_button_change_message(0, 0, 0), lambda: mav.MAVLink_button_change_message(0, 0, 1)),
    (GrabSwitchConfig(source=GrabSource.NAMED_VALUE, name="GRAB"),
     lambda: mav.MAVLink_named_value_int_message(0, b"GRAB", 1), lambda: mav.MAVLink_named_value_float_message(0, b"GRAB", 0.0)),
    (GrabSwitchConfig(source=GrabSource.RC_CHANNEL, rc_channel=8, rc_threshold_pwm=1700),
     lambda: mav.MAVLink_rc_channels_message(0, 8, *([1500] * 7 + [1900] + [0] * 10), 255),
     lambda: mav.MAVLink_rc_channels_message(0, 8, *([1500] * 7 + [1100] + [0] * 10), 255)),
])
def test_grab_switch_sources(fake, grab, closed, opened):
    fake.stream = [closed]
    with _vehicle(fake, grab=grab) as v:
        v.connect()
        assert _wait(v.grab_switch)
        fake.stream = [opened]
        assert _wait(lambda: not v.grab_switch())


def test_named_value_of_another_name_is_ignored_and_stale_values_read_open(fake):
    fake.stream = [lambda: mav.MAVLink_named_value_int_message(0, b"OTHER", 1)]
    grab = GrabSwitchConfig(source=GrabSource.NAMED_VALUE, stale_s=0.3)
    with _vehicle(fake, grab=grab) as v:
        v.connect()
        time.sleep(0.3)
        assert not v.grab_switch()
        fake.stream = [lambda: mav.MAVLink_named_value_int_message(0, b"GRAB", 1)]
        assert _wait(v.grab_switch)
        fake.stream = []
        assert _wait(lambda: not v.grab_switch(), timeout=1.5)


def test_state_at_a_frame_time_is_interpolated_in_the_telemetry():
    # Telemetry by the autopilot's clock: 1.00 s at the origin heading north, 1.02 s 0.2 m north
    # and turned 0.2 rad clockwise, moving north at 10 m/s.
    v = MavlinkVehicle("uav", MavlinkConfig(), origin_W=(5.0, 0.0, 0.0))
    v.target_system, v.target_component = 1, 1
    enc, dec = mm.parser(1, 1), mm.parser()

    def feed(m):
        for x in dec.parse_buffer(m.pack(enc)):
            v._on_message(x)

    feed(mav.MAVLink_local_position_ned_message(1000, 0.0, 0.0, -5.0, 10.0, 0.0, 0.0))
    feed(mav.MAVLink_attitude_message(1000, 0.0, 0.0, 0.0, 0.0, 0.0, 10.0))
    feed(mav.MAVLink_local_position_ned_message(1020, 0.2, 0.0, -5.0, 10.0, 0.0, 0.0))
    feed(mav.MAVLink_attitude_message(1020, 0.0, 0.0, 0.2, 0.0, 0.0, 10.0))
    st = v.state_at_boot(1.01)
    assert st.p_W == pytest.approx([5.0, 0.1, 5.0])
    assert st.yaw == pytest.approx(math.pi / 2 - 0.1, abs=1e-6)
    # past the newest sample: extrapolated with the velocity and the body rate
    st = v.state_at_boot(1.03)
    assert st.p_W[1] == pytest.approx(0.3) and st.yaw == pytest.approx(math.pi / 2 - 0.3, abs=1e-3)
    assert v.boot_offset() is not None
    # the autopilot rebooted: its clock restarts and the history with it
    feed(mav.MAVLink_local_position_ned_message(10, 1.0, 0.0, -5.0, 0.0, 0.0, 0.0))
    assert v.state_at_boot(0.01).p_W[1] == pytest.approx(1.0)


# ---------------------------------------------------------------------------------- wind
def test_wind_message_follows_arducopters_convention():
    # ArduPilot's direction is where the wind comes from, clockwise from north: a wind from the
    # north (0 deg) moves the air south, one from the east (90 deg) moves it west.
    assert mm.wind_from_message(_roundtrip(mav.MAVLink_wind_message(0.0, 4.0, 0.0))) == \
        pytest.approx([0.0, -4.0, 0.0], abs=1e-6)
    assert mm.wind_from_message(_roundtrip(mav.MAVLink_wind_message(90.0, 4.0, 0.0))) == \
        pytest.approx([-4.0, 0.0, 0.0], abs=1e-6)
    # Air moving east at 5 m/s comes from the west: atan2f(-wind.y, -wind.x) of the NED wind
    # (0, 5) is -90 deg.
    m = _roundtrip(mm.wind_message([5.0, 0.0, 0.0]))
    assert (m.direction, m.speed, m.speed_z) == pytest.approx((-90.0, 5.0, 0.0))
    assert mm.wind_from_message(m) == pytest.approx([5.0, 0.0, 0.0], abs=1e-6)
    # Air moving north-west comes from the south-east.
    m = _roundtrip(mm.wind_message([-3.0, 3.0, 0.0]))
    assert (m.direction, m.speed) == pytest.approx((135.0, math.hypot(3.0, 3.0)))
    assert mm.wind_from_message(m) == pytest.approx([-3.0, 3.0, 0.0], abs=1e-6)
    for bad in ((math.nan, 3.0), (10.0, math.inf), (10.0, -1.0)):
        with pytest.raises(ValueError, match="not a wind"):
            mm.wind_from_message(mav.MAVLink_wind_message(*bad, 0.0))


class _Feed:
    """A bridge fed decoded messages by hand on a clock the test sets (no link, no threads)."""

    def __init__(self, **cfg) -> None:
        self.t = 0.0
        self.v = MavlinkVehicle("uav", MavlinkConfig(**cfg), clock=lambda: self.t)
        self.v.target_system, self.v.target_component = 1, 1
        self.enc, self.dec = mm.parser(1, 1), mm.parser()

    def __call__(self, msg, enc=None) -> None:
        for x in self.dec.parse_buffer(msg.pack(enc or self.enc)):
            self.v._on_message(x)

    def heartbeat(self, armed: bool, status: int) -> None:
        base = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (mav.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)
        self(mav.MAVLink_heartbeat_message(mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_ARDUPILOTMEGA, base,
                                           mm.COPTER_MODE_GUIDED, status, 3))


def test_wind_is_read_in_flight_and_none_before_stale_or_on_the_ground():
    feed = _Feed(message_rates_hz={"WIND": 2.0})
    v = feed.v
    feed.heartbeat(True, mav.MAV_STATE_ACTIVE)
    assert v.wind_estimate() is None  # no WIND yet
    feed(mav.MAVLink_wind_message(180.0, 6.0, 0.0))  # from the south: the air moves north
    assert v.wind_estimate() == pytest.approx([0.0, 6.0, 0.0], abs=1e-6)
    # Four periods of the 2 Hz stream: a message or two lost keeps it, a silence does not.
    feed.t = 1.9
    assert v.wind_estimate() == pytest.approx([0.0, 6.0, 0.0], abs=1e-6)
    feed.t = 2.1
    assert v.wind_estimate() is None
    feed(mav.MAVLink_wind_message(180.0, 6.0, 0.0))
    assert v.wind_estimate() is not None
    # Landed (ArduCopter's STANDBY while land_complete), or disarmed: EKF3 holds its wind states.
    feed.heartbeat(True, mav.MAV_STATE_STANDBY)
    assert v.wind_estimate() is None
    feed.heartbeat(False, mav.MAV_STATE_STANDBY)
    assert v.wind_estimate() is None
    # A failsafe's CRITICAL says nothing of the ground: the estimate stands.
    feed.heartbeat(True, mav.MAV_STATE_CRITICAL)
    assert v.wind_estimate() is not None


def test_a_malformed_wind_is_ignored_with_one_warning(caplog):
    feed = _Feed(message_rates_hz={"WIND": 2.0})
    v = feed.v
    feed.heartbeat(True, mav.MAV_STATE_ACTIVE)
    with caplog.at_level(logging.WARNING, logger="aircatch.mavlink"):
        feed(mav.MAVLink_wind_message(math.nan, 4.0, 0.0))
        assert v.wind_estimate() is None  # nothing before it: still none
        feed(mav.MAVLink_wind_message(270.0, 4.0, 0.0))  # from the west: the air moves east
        for t, bad in ((0.5, (270.0, math.inf)), (1.0, (math.nan, math.nan)), (1.5, (90.0, -2.0))):
            feed.t = t
            feed(mav.MAVLink_wind_message(*bad, 0.0))
            assert v.wind_estimate() == pytest.approx([4.0, 0.0, 0.0], abs=1e-6)  # the last good one
        warnings = [r for r in caplog.records if "WIND" in r.getMessage()]
        # One for the first bad message, one for the first of the run after the good one.
        assert len(warnings) == 2 and "ignored" in warnings[0].getMessage()
        feed.t = 2.1  # the bad ones did not refresh it: stale, four periods after the good one
        assert v.wind_estimate() is None
        feed(mav.MAVLink_wind_message(0.0, 1.0, 0.0))
        assert v.wind_estimate() == pytest.approx([0.0, -1.0, 0.0], abs=1e-6)
    assert v.error is None


def test_wind_is_requested_and_its_refusal_alone_keeps_the_message_intervals():
    # A firmware that does not send WIND refuses its interval; the other intervals must stand
    # (REQUEST_DATA_STREAM would set every stream group's rate over them).
    ap = FakeAutopilot()
    try:
        with _vehicle(ap) as v:
            v.connect()
            ivals = {int(m.param1): m.param2 for m in ap.messages("COMMAND_LONG") if m.command == 511}
            assert ivals[mm.message_id("WIND")] == pytest.approx(1e6 / 2.0)
            assert not ap.messages("REQUEST_DATA_STREAM")
    finally:
        ap.close()
    ap = FakeAutopilot()
    answer = ap._handle

    def handle(m):
        if m.get_type() == "COMMAND_LONG" and m.command == 511 and int(m.param1) == mm.message_id("WIND"):
            ap.send(mav.MAVLink_command_ack_message(511, mav.MAV_RESULT_FAILED, 0, 0, m.get_srcSystem(),
                                                    m.get_srcComponent()))
            return
        answer(m)

    ap._handle = handle
    try:
        with _vehicle(ap) as v:
            v.connect()
            assert v.intervals_ok["WIND"] is False and v.intervals_ok["LOCAL_POSITION_NED"] is True
            time.sleep(0.1)
            assert not ap.messages("REQUEST_DATA_STREAM")
    finally:
        ap.close()


def test_a_flying_uav_reads_its_wind_over_udp(fake):
    fake.armed, fake.custom_mode, fake.system_status = True, mm.COPTER_MODE_GUIDED, mav.MAV_STATE_ACTIVE
    fake.stream = [lambda: mav.MAVLink_local_position_ned_message(0, 0, 0, -5, 0, 0, 0),
                   lambda: mav.MAVLink_attitude_message(0, 0, 0, 0, 0, 0, 0),
                   lambda: mm.wind_message([-3.0, 3.0, 0.0])]
    with _vehicle(fake) as v:
        v.connect()
        assert _wait(lambda: v.wind_estimate() is not None)
        assert v.wind_estimate() == pytest.approx([-3.0, 3.0, 0.0], abs=1e-5)
        fake.system_status = mav.MAV_STATE_STANDBY  # landed
        assert _wait(lambda: v.wind_estimate() is None)


def test_the_endpoints_wind_reads_back_in_the_bridge_as_the_simulated_estimate(make_scenario, monkeypatch):
    from aircatch.experiments.simulation import Simulation
    from aircatch.vehicle.copter_endpoint import CopterEndpoint, SitlOptions

    wind = {"mean_speed_mps": 5.0, "direction_deg": 120.0, "turbulence": {"enabled": False},
            "gusts": {"enabled": False}}
    sim = Simulation(make_scenario(wind=wind))
    veh = sim.vehicles["grabber"]
    ep = CopterEndpoint(sim, veh, 1, SitlOptions(), port=0)
    feed = _Feed()
    wind_id = mav.MAVLINK_MSG_ID_WIND
    try:
        # On the ground the simulated EKF has no estimate and the endpoint sends no WIND.
        assert veh.wind_estimate() is None and ep._build(wind_id) is None
        assert ep._set_mode(mm.COPTER_MODE_GUIDED) == ep._arm(True, False) == ep._takeoff(4.0) == \
            mav.MAV_RESULT_ACCEPTED
        sim.run_for(3.0)
        feed(ep._heartbeat(), ep.mav)
        est = veh.wind_estimate()
        assert np.linalg.norm(est) > 0.5  # the drag has started to show the wind
        feed(ep._build(wind_id), ep.mav)
        assert feed.v.wind_estimate() == pytest.approx(est, abs=1e-5)
        # Known estimates: towards the east at 5 m/s, towards the north-west.
        for w in ([5.0, 0.0, 0.0], [-2.0, 2.0, 0.0]):
            monkeypatch.setattr(veh, "wind_estimate", lambda w=w: np.array(w))
            feed(ep._build(wind_id), ep.mav)
            assert feed.v.wind_estimate() == pytest.approx(w, abs=1e-5)
    finally:
        ep.close()
