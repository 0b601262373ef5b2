"""`aircatch sitl`: the simulated UAVs answer ArduCopter's protocol.  First with raw MAVLink
written from ArduPilot's documentation (as MAVProxy would send it), so the endpoint is checked
independently of the bridge; then flown by the bridge itself."""

import math
import time

import numpy as np
import pytest
from mavlink_fakes import running_sitl
from pymavlink import mavutil

from aircatch.config.airframe_geometry import boot_position
from aircatch.messages import BodyVelocityCommand, PositionCommand
from aircatch.vehicle import mavlink_messages as mm
from aircatch.vehicle.clock import ScaledClock
from aircatch.vehicle.interface import FlightMode
from aircatch.vehicle.mavlink_config import GrabSwitchConfig, MavlinkConfig
from aircatch.vehicle.mavlink_vehicle import MavlinkVehicle

mav = mm.mav
SPEEDUP = 4.0


@pytest.fixture
def sitl(make_scenario):
    with running_sitl(make_scenario(), SPEEDUP, 300.0) as (srv, port):
        yield srv, port


def _sim_wait(srv, pred, sim_s, what="", conn=None):
    """Wait until pred() or sim_s of simulated time have passed (bounded in wall time too).
    With ``conn``, keep reading it meanwhile, as a ground station does: unread telemetry at four
    times real time fills the socket's buffer within a second, and the next command's
    COMMAND_ACK would be dropped on arrival."""
    t_end = srv.sim.t + sim_s
    wall_end = time.monotonic() + sim_s / SPEEDUP * 8 + 10  # a loaded machine runs slower
    while srv.sim.t < t_end and time.monotonic() < wall_end:
        if pred():
            return True
        if conn is not None:
            _drain(conn)
        time.sleep(0.02)
    ok = pred()
    assert ok or not what, f"timed out waiting for {what} (simulation at {srv.sim.t:.1f} s)"
    return ok


def _recv(conn, typ, timeout=6.0, cond=lambda m: True):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        m = conn.recv_match(type=typ, blocking=True, timeout=0.1)
        if m is not None and cond(m):
            return m
    raise AssertionError(f"no {typ} in {timeout} s")


def _latest(conn, typ, timeout=3.0):
    """The newest message of a type: drain what is queued, then wait for a fresh one."""
    _drain(conn)
    return _recv(conn, typ, timeout)


def _drain(conn):
    """Read and drop whatever the connection has queued."""
    while conn.recv_match(blocking=False) is not None:
        pass


def _ack(conn, command):
    return _recv(conn, "COMMAND_ACK", cond=lambda m: m.command == command).result


@pytest.mark.slow
def test_endpoint_answers_documented_arducopter_messages(sitl):
    srv, port = sitl
    veh = srv.sim.vehicles["grabber"]
    conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255, dialect="ardupilotmega")
    try:
        conn.mav.heartbeat_send(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        hb = _recv(conn, "HEARTBEAT")
        assert (hb.type, hb.autopilot, hb.custom_mode) == (mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_ARDUPILOTMEGA, 0)
        assert hb.get_srcSystem() == 1 and hb.get_srcComponent() == 1
        assert not hb.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED
        # Arming outside GUIDED is refused, as a GCS would see it.
        conn.mav.command_long_send(1, 1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
        assert _ack(conn, mav.MAV_CMD_COMPONENT_ARM_DISARM) == mav.MAV_RESULT_DENIED
        # SET_MODE as MAVProxy's "mode GUIDED" sends it.
        conn.mav.set_mode_send(1, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4)
        assert _ack(conn, mav.MAV_CMD_DO_SET_MODE) == mav.MAV_RESULT_ACCEPTED
        _recv(conn, "HEARTBEAT", cond=lambda m: m.custom_mode == 4 and m.base_mode & mav.MAV_MODE_FLAG_GUIDED_ENABLED)
        conn.mav.command_long_send(1, 1, mav.MAV_CMD_SET_MESSAGE_INTERVAL, 0, 32, 20000, 0, 0, 0, 0, 0)
        assert _ack(conn, mav.MAV_CMD_SET_MESSAGE_INTERVAL) == mav.MAV_RESULT_ACCEPTED
        conn.mav.command_long_send(1, 1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
        assert _ack(conn, mav.MAV_CMD_COMPONENT_ARM_DISARM) == mav.MAV_RESULT_ACCEPTED
        _recv(conn, "HEARTBEAT", cond=lambda m: m.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED)
        conn.mav.command_long_send(1, 1, mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 0, 3.0)
        assert _ack(conn, mav.MAV_CMD_NAV_TAKEOFF) == mav.MAV_RESULT_ACCEPTED
        _sim_wait(srv, lambda: veh.mode() == FlightMode.HOLD, 10.0, "take-off", conn=conn)
        # WIND, unasked, at EXTRA3's rate, in ArduPilot's convention: air moving south is a wind
        # from the north, direction 0.
        veh.wind_estimate = lambda: np.array([0.0, -4.0, 0.0])
        w = _recv(conn, "WIND", cond=lambda m: m.speed > 1.0)  # not one sent before the wind was set
        assert (math.remainder(w.direction, 360.0), w.speed, w.speed_z) == \
            pytest.approx((0.0, 4.0, 0.0), abs=1e-5)
        del veh.wind_estimate
        lp = _latest(conn, "LOCAL_POSITION_NED")
        # NED z from the EKF origin, which is where the body's origin stood at boot (a gear
        # height above the ground point under the start), as ArduPilot's is.
        origin = boot_position(veh.cfg)
        assert origin[2] == pytest.approx(0.39, abs=0.01)
        assert lp.z == pytest.approx(-(veh.state().p_W[2] - origin[2]), abs=0.05)
        assert veh.state().p_W[2] == pytest.approx(3.0 + 0.39, abs=0.2)
        # "fly forward at 1m/s": frame 9, mask 3527; the UAV faces east (ENU yaw 0).
        p0 = veh.state().p_W
        conn.mav.set_position_target_local_ned_send(0, 1, 1, 9, 3527, 0, 0, 0, 1, 0, 0, 0, 0, 0, 0, 0)
        _sim_wait(srv, lambda: False, 2.5, conn=conn)
        d = veh.state().p_W - p0
        assert d[0] > 1.0 and abs(d[1]) < 0.3 * d[0]
        # ArduCopter stops after 3 s without a new set-point.
        _sim_wait(srv, lambda: False, 3.5, conn=conn)
        assert np.linalg.norm(veh.state().v_W) < 0.3
        # "rotate clock-wise at 10deg/sec": frame 1, mask 1479, yaw_rate +0.174.
        y0, t0 = _latest(conn, "ATTITUDE").yaw, srv.sim.t
        for _ in range(8):
            conn.mav.set_position_target_local_ned_send(0, 1, 1, 1, 1479, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0.174)
            _sim_wait(srv, lambda: False, 0.25, conn=conn)
        y1 = _latest(conn, "ATTITUDE").yaw
        dy = math.remainder(y1 - y0, 2 * math.pi)
        assert 0.1 < dy < 0.174 * (srv.sim.t - t0 + 0.5) * 1.2  # clockwise: NED yaw grows
        assert veh.state().yaw < -0.1  # ENU yaw falls
        # Position target "fly 3 m forward of the current position", frame 9, mask 3576.
        p0 = veh.state().p_W
        conn.mav.set_position_target_local_ned_send(0, 1, 1, 9, 3576, 3, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0)
        _sim_wait(srv, lambda: False, 5.0, conn=conn)
        fwd = np.array([math.cos(veh.state().yaw), math.sin(veh.state().yaw)])
        assert (veh.state().p_W - p0)[:2] @ fwd == pytest.approx(3.0, abs=0.4)
        # The arm's servo (channel 9): 1900 us is the full stroke.
        conn.mav.command_long_send(1, 1, mav.MAV_CMD_DO_SET_SERVO, 0, 9, 1900, 0, 0, 0, 0, 0)
        assert _ack(conn, mav.MAV_CMD_DO_SET_SERVO) == mav.MAV_RESULT_ACCEPTED
        _sim_wait(srv, lambda: srv.sim.world.arm_extension("grabber") > 0.4, 4.0, "arm out", conn=conn)
        conn.mav.command_long_send(1, 1, 12345, 0, 0, 0, 0, 0, 0, 0, 0)
        assert _ack(conn, 12345) == mav.MAV_RESULT_UNSUPPORTED
        # LAND: descends, disarms on the ground.
        conn.mav.command_long_send(1, 1, mav.MAV_CMD_DO_SET_MODE, 0, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 9,
                                   0, 0, 0, 0, 0)
        assert _ack(conn, mav.MAV_CMD_DO_SET_MODE) == mav.MAV_RESULT_ACCEPTED
        _sim_wait(srv, lambda: veh.mode() == FlightMode.LANDED, 15.0, "landing", conn=conn)
        _recv(conn, "HEARTBEAT", cond=lambda m: not m.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED and m.custom_mode == 9)
        texts = []
        while (m := conn.recv_match(type="STATUSTEXT", blocking=False)) is not None:
            texts.append(m.text)
        _recv(conn, "DISTANCE_SENSOR")
        _recv(conn, "SYS_STATUS")
        _recv(conn, "GLOBAL_POSITION_INT")
    finally:
        conn.close()


@pytest.mark.slow
def test_bridge_flies_the_simulated_vehicle(sitl):
    srv, port = sitl
    veh = srv.sim.vehicles["grabber"]
    cfg = MavlinkConfig(url=f"udpout:127.0.0.1:{port}", heartbeat_timeout_s=5.0)
    v = MavlinkVehicle("grabber", cfg, origin_W=boot_position(veh.cfg), clock=ScaledClock(SPEEDUP),
                       arm=srv.opts.arm_servo, stroke_m=veh.cfg.manipulator.stroke_m,
                       grab=GrabSwitchConfig())
    with v:
        v.connect()
        assert _sim_wait(srv, v.has_state, 5.0, "telemetry")
        assert v.wind_estimate() is None  # on the ground the endpoint sends no WIND
        v.arm_and_takeoff(4.0)
        assert v.mode() == FlightMode.TAKEOFF
        _sim_wait(srv, lambda: v.mode() == FlightMode.HOLD, 12.0, "take-off complete")
        assert v.state().p_W[2] == pytest.approx(veh.state().p_W[2], abs=0.05)
        assert v.lidar_altitude() == pytest.approx(veh.state().p_W[2], abs=0.6)
        # In the air the simulated EKF's wind estimate arrives as WIND (2 Hz, asked for by the
        # bridge); it moves over seconds, so one half a period old is the same to centimetres.
        _sim_wait(srv, lambda: v.wind_estimate() is not None, 3.0, "WIND")
        assert v.wind_estimate() == pytest.approx(veh.wind_estimate(), abs=0.05)
        veh.wind_estimate = lambda: np.array([-3.0, 4.0, 0.0])  # as if the EKF had found a wind
        _sim_wait(srv, lambda: v.wind_estimate() == pytest.approx([-3.0, 4.0, 0.0], abs=1e-5), 3.0,
                  "the new WIND")
        # Forward and left with a counter-clockwise turn, as the guidance commands it.
        p0, y0, t0 = v.state().p_W, v.state().yaw, srv.sim.t
        for _ in range(40):  # about 2 s at 20 Hz
            v.send_body_velocity(BodyVelocityCommand(v.clock(), np.array([1.0, 0.6, 0.0]), math.radians(15)))
            _sim_wait(srv, lambda: False, 0.05)
        d = v.state().p_W - p0
        assert d[0] > 0.6 and d[1] > 0.3  # facing east: forward is +x, left is +y
        assert 0.2 < v.state().yaw - y0 < math.radians(15) * (srv.sim.t - t0) * 1.1  # counter-clockwise
        assert v.mode() == FlightMode.GUIDED_VELOCITY
        # The world state the bridge reports is the simulator's own (ENU, origin-shifted).
        assert np.allclose(v.state().p_W, veh.state().p_W, atol=0.15)
        # Position target in the world frame.
        goal = veh.state().p_W + np.array([-2.0, 1.0, 1.0])
        # Streamed, as the mission's transit does at its guidance rate: one datagram alone can be
        # lost on a link that carries four times real time's telemetry.
        def at_goal():
            v.send_position(PositionCommand(v.clock(), goal, 0.0))
            return np.linalg.norm(veh.state().p_W - goal) < 0.3

        _sim_wait(srv, at_goal, 10.0, "position reached")
        assert v.mode() == FlightMode.GUIDED_POSITION
        assert abs(veh.state().yaw) < 0.1
        # Arm and grab switch.
        v.set_arm_extension(veh.cfg.manipulator.stroke_m)
        _sim_wait(srv, lambda: srv.sim.world.arm_extension("grabber") > 0.4, 4.0, "arm out")
        srv.sim.world.grab_switch = lambda name: True  # as if the ball lay in the basket
        _sim_wait(srv, v.grab_switch, 2.0, "grab switch over BUTTON_CHANGE")
        # RTL: back over the start point, then down.
        v.rtl()
        start = np.array(veh.cfg.start_m)
        # Up to RTL_ALT (15 m), back over the start, down at LAND_SPEED (0.5 m/s: 30 s) and the land
        # detector's second once the throttle is at its lower limit: about 39 s of simulated time.
        _sim_wait(srv, lambda: v.mode() == FlightMode.LANDED, 50.0, "RTL and landing")
        assert np.linalg.norm(veh.state().p_W[:2] - start[:2]) < 1.0
        assert v.wind_estimate() is None  # landed, though the endpoint still sends the wind set above
        assert v.error is None and v.watchdog_trips <= 1


def test_a_malformed_camera_feed_datagram_is_refused_never_raised_into_the_runner():
    import json as _json

    from aircatch.messages import BallDetection, CameraIntrinsics, CameraObservation
    from aircatch.onboard.camera_feed import FeedError, decode_frame, encode_frame

    det = BallDetection(t=1.0, u=320.0, v=240.0, diameter_px=12.0, score=0.9, border_cut=False,
                        cov_uv=np.eye(2) * 0.2, diameter_sigma_px=0.5)
    obs = CameraObservation(t=1.0, camera="grabber_body", detections=(det,),
                            intrinsics=CameraIntrinsics(640, 480, 500.0, 500.0, 320.0, 240.0),
                            R_WC=np.eye(3), p_W=np.zeros(3))
    good = encode_frame(obs, with_image=False)
    f = decode_frame(good)
    assert f.camera == "grabber_body" and f.detections[0].u == pytest.approx(320.0)
    head = _json.loads(good.partition(b"\n")[0])

    def with_(**kw):
        return _json.dumps({**head, **kw}).encode() + b"\n"

    bad = [b"[1, 2]\n", b"null\n", b"[" * 3000 + b"\n", with_(t=float("nan")), with_(t="abc"),
           with_(K=[640, 480, float("inf"), 500, 320, 240]), with_(K=[0, 480, 500, 500, 320, 240]),
           with_(dets=[[1, 2, 3]]), with_(dets=[[float("nan")] * 9]), with_(cam=None), with_(boxes=[["x"]]),
           good.replace(b'"v":1', b'"v":7')]
    for data in bad:
        with pytest.raises(FeedError):
            decode_frame(data)
