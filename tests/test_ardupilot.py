"""The MAVLink bridge against ArduPilot's own ArduCopter (SITL, its built-in physics): the real
EKF, GUIDED and its set-point time-out.  The bridge's parameters take and are put back, a take-off
reaches its altitude, a body-velocity command is flown at its sign and size, and a companion that
stops dead (its threads gone, as a stalled or crashed process) is stopped by the autopilot
within 1.5 s of its last command.  Skipped where the SITL build is not present."""

import math
import os
import random
import socket
import subprocess
import threading
import time
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml
from pymavlink import mavutil
from test_runner_safety import _sky_video

from aircatch.config.models import Role
from aircatch.messages import BodyVelocityCommand
from aircatch.onboard.runner import OnboardRunner
from aircatch.vehicle.clock import ScaledClock
from aircatch.vehicle.interface import FlightMode
from aircatch.vehicle.mavlink_config import ArmServoConfig, CalibrationConfig, FlyConfig, MavlinkConfig
from aircatch.vehicle.frames import world_to_heading
from aircatch.vehicle.mavlink_vehicle import MavlinkVehicle, VehicleLinkError

SITL = Path(os.environ.get("AIRCATCH_ARDUPILOT_SITL",
                           Path(__file__).resolve().parents[2] / "shared" / "ardupilot-sitl"))
SPEEDUP = 5.0
pytestmark = [pytest.mark.slow,
              pytest.mark.skipif(not (SITL / "arducopter").is_file(), reason=f"no ArduCopter SITL at {SITL}")]


def _free_instance() -> int:
    """An instance number N whose TCP ports (SERIAL0-2 at 5760 + 10 N + 0, 2, 3) are free."""
    # SITL keeps the instance in a byte: -I 277 listens where -I 21 does.
    for inst in random.Random().sample(range(1, 250), 249):
        socks = []
        try:
            for off in (0, 2, 3):
                s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
                socks.append(s)
                s.bind(("127.0.0.1", 5760 + 10 * inst + off))
            return inst
        except OSError:
            continue
        finally:
            for s in socks:
                s.close()
    raise RuntimeError("no free SITL instance ports")


@pytest.fixture(scope="module")
def arducopter(tmp_path_factory):
    """One ArduCopter SITL on free ports (SERIAL0 for the bridge, SERIAL1 for the test's own eyes)."""
    inst = _free_instance()
    work = tmp_path_factory.mktemp("arducopter")
    log = open(work / "sitl.log", "w")
    proc = subprocess.Popen([str(SITL / "arducopter"), "--model", "quad", "--defaults", str(SITL / "copter.parm"),
                             f"-I{inst}", "--speedup", str(SPEEDUP), "--wipe"], cwd=work, stdout=log,
                            stderr=subprocess.STDOUT)
    yield 5760 + 10 * inst
    proc.terminate()
    try:
        proc.wait(timeout=10)
    except subprocess.TimeoutExpired:
        proc.kill()
    log.close()


def _connect(cfg, clock, **kw):
    """The bridge on SERIAL0, which SITL opens a moment after it starts (and only SERIAL0 until
    a client has come)."""
    end = time.monotonic() + 30
    while True:
        try:
            return MavlinkVehicle("uav", cfg, clock=clock, **kw).connect()
        except VehicleLinkError:
            if time.monotonic() > end:
                raise
            time.sleep(0.5)


def _monitor(port):
    """A second, independent link (SERIAL1) streaming the local position: the test's own eyes."""
    end = time.monotonic() + 30
    while True:
        try:
            c = mavutil.mavlink_connection(f"tcp:127.0.0.1:{port}", source_system=250, autoreconnect=False)
            break
        except OSError:
            if time.monotonic() > end:
                raise
            time.sleep(0.5)
    c.wait_heartbeat(timeout=30)
    c.mav.command_long_send(c.target_system, c.target_component, mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                            mavutil.mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 20000, 0, 0, 0, 0, 0)
    return c


class _SpeedLog:
    """(wall time, autopilot time, horizontal speed) of every LOCAL_POSITION_NED, read on a thread."""

    def __init__(self, mon):
        self.mon, self.samples, self._stop = mon, [], threading.Event()
        self._th = threading.Thread(target=self._run, daemon=True)
        self._th.start()

    def _run(self):
        while not self._stop.is_set():
            m = self.mon.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=0.2)
            if m is not None:
                self.samples.append((time.monotonic(), m.time_boot_ms / 1000.0, math.hypot(m.vx, m.vy)))

    def boot_time_at(self, wall):
        return max(tb for w, tb, _ in self.samples if w <= wall)

    def close(self):
        self._stop.set()
        self._th.join(timeout=2)
        self.mon.close()


def test_the_bridge_flies_arducopter_and_its_guided_timeout_stops_a_dead_companion(arducopter):
    clock = ScaledClock(SPEEDUP)
    cfg = MavlinkConfig(url=f"tcp:127.0.0.1:{arducopter}", heartbeat_timeout_s=30.0)
    untouched = cfg.model_copy(update={"autopilot_params": {}})
    # Set at connect and put back at close, for the next user of this autopilot.
    v = _connect(cfg, clock)
    assert v.param("GUID_TIMEOUT") == pytest.approx(1.0)
    v.close()
    v = _connect(untouched, clock)
    assert v.param("GUID_TIMEOUT") == pytest.approx(3.0)
    v.close()
    v = _connect(cfg, clock, arm=ArmServoConfig(channel=10, pwm_retracted=1100, pwm_extended=1900), stroke_m=0.45)
    try:
        # The arm's output taken by another function: ArduPilot refuses DO_SET_SERVO.  Logged
        # with its reason, not the end of the flight.
        v.set_param("SERVO10_FUNCTION", 33)  # motor 1
        v.set_arm_extension(0.45)
        end = time.monotonic() + 20
        while not v.refusals:
            assert time.monotonic() < end, "DO_SET_SERVO was not refused"
            time.sleep(0.1)
        assert "servo 10 to 1900 us refused" in v.refusals[0] and v.error is None
        v.set_param("SERVO10_FUNCTION", 0)
        end = time.monotonic() + 120
        while not any("is using GPS" in x[2] for x in v.status_texts):
            assert time.monotonic() < end, "the EKF never started using GPS"
            time.sleep(0.2)
        time.sleep(2.0)
        # ArduCopter streams WIND on the ground too (its EKF's held wind states): no estimate.
        assert v.intervals_ok["WIND"] and v._wind_W is not None
        assert v.wind_estimate() is None
        v.arm_and_takeoff(5.0, wait=True)
        end = time.monotonic() + 60
        while v.mode() != FlightMode.HOLD:
            assert time.monotonic() < end and v.error is None, (v.mode(), v.error)
            time.sleep(0.1)
        assert v.state().p_W[2] == pytest.approx(5.0, abs=0.3)
        # In the air it is the estimate; copter.parm sets no drag model (EK3_DRAG_*), so EKF3
        # never learns the wind and reports a calm it did not measure (docs/flying.md).
        assert v.wind_estimate() == pytest.approx([0.0, 0.0, 0.0], abs=1e-6)
        speeds = _SpeedLog(_monitor(arducopter + 2))
        # Forward at 1.3 m/s on the current heading: flown at that speed and sign.
        st = v.state()
        t_end = clock() + 6.0
        while clock() < t_end:
            v.send_body_velocity(BodyVelocityCommand(clock(), np.array([1.3, 0.0, 0.0]), 0.0))
            clock.sleep(0.05)
        st2 = v.state()
        fwd = np.array([math.cos(st.yaw), math.sin(st.yaw), 0.0])
        assert float(st2.v_W @ fwd) == pytest.approx(1.3, abs=0.1)
        assert abs(float(st2.v_W[2])) < 0.1
        # The companion dies mid-stream: nothing more is sent, not even its own watchdog's stop.
        v._stop.set()
        t_last = speeds.boot_time_at(time.monotonic())
        time.sleep(3.0 / SPEEDUP + 1.0)
        speeds.close()
        still = [sp for _, t, sp in speeds.samples if t_last + 0.2 < t < t_last + 0.6]
        stopped = [sp for _, t, sp in speeds.samples if t > t_last + 1.5 + 0.8]
        assert still and min(still) > 1.0  # nothing stops it before the time-out
        assert stopped and max(stopped) < 0.3  # GUID_TIMEOUT (1 s), then braking
    finally:
        v.close()
    # A companion that died could not put the parameter back: the autopilot keeps the safe value.
    v2 = _connect(untouched, clock)
    try:
        assert v2.param("GUID_TIMEOUT") == pytest.approx(1.0)
        v2.land(wait=True)
    finally:
        v2.close()


def _untouched_link(port, clock):
    """A bridge that sets no parameters: the test's own look at the vehicle."""
    return _connect(MavlinkConfig(url=f"tcp:127.0.0.1:{port}", heartbeat_timeout_s=30.0, autopilot_params={}),
                    clock)


def _ready_on_the_ground(port, clock):
    """Disarmed and with its EKF on GPS before the runner takes over, as an operator starts it
    (a previous test's landing may still be finishing)."""
    v = _untouched_link(port, clock)
    try:
        # LOCAL_POSITION_NED flows once the EKF has its origin; GPS is in use a moment later.
        end = time.monotonic() + 120
        while v.armed or not v.has_state():
            assert time.monotonic() < end, f"armed {v.armed}, EKF position {v.has_state()}"
            time.sleep(0.2)
        time.sleep(1.0)
    finally:
        v.close()


def _assert_landed_and_disarmed(port, clock):
    """ArduPilot's own word, on a fresh link."""
    v = _untouched_link(port, clock)
    try:
        time.sleep(0.5)
        assert not v.armed and v.state().p_W[2] < 0.5
    finally:
        v.close()


def _runner(port, make_scenario, tmp_path, video_s, **cfg):
    """The grabber's runner on a grey-sky video of ``video_s`` mission seconds."""
    (tmp_path / "scenario.yaml").write_text(yaml.safe_dump(make_scenario().model_dump(mode="json")))
    _sky_video(tmp_path / "sky.mp4", video_s)
    fly = FlyConfig.model_validate({
        "scenario": str(tmp_path / "scenario.yaml"), "drone_detector": False, "time_scale": SPEEDUP,
        "max_duration_s": 150.0, "mavlink": {"url": f"tcp:127.0.0.1:{port}", "heartbeat_timeout_s": 30.0}, **cfg})
    return OnboardRunner(fly, Role.GRABBER, cameras=[f"grabber_body={tmp_path / 'sky.mp4'}"])


def test_the_runner_on_arducopter_lands_when_its_video_ends_in_flight(arducopter, make_scenario, tmp_path):
    clock = ScaledClock(SPEEDUP)
    _ready_on_the_ground(arducopter, clock)
    res = _runner(arducopter, make_scenario, tmp_path, 20.0,
                  safety={"camera_timeout_s": 1.0, "land_after_s": 3.0}).run()
    events = [e for _, e in res.safety_events]
    assert res.error is None, res.error
    assert any(s.startswith("transit") for _, s in res.mission_log), res.mission_log
    assert any("holding (camera_lost)" in e for e in events) and any("landing" in e for e in events), events
    _assert_landed_and_disarmed(arducopter, clock)


def test_sigint_on_arducopter_retracts_the_arm_and_lands(arducopter, make_scenario, tmp_path):
    clock = ScaledClock(SPEEDUP)
    _ready_on_the_ground(arducopter, clock)
    runner = _runner(arducopter, make_scenario, tmp_path, 120.0, arm_servo={"channel": 10})

    def operator():
        # In the air after the take-off, the arm out, the operator presses Ctrl-C.
        end = time.monotonic() + 60
        while time.monotonic() < end:
            a = runner.agent
            if a is not None and a.state is not None and a.state.value not in ("wait_for_report", "takeoff"):
                break
            time.sleep(0.05)
        runner.safe.set_arm_extension(0.45)
        time.sleep(0.5)
        runner.request_abort("SIGINT")

    th = threading.Thread(target=operator, daemon=True)
    th.start()
    res = runner.run()
    th.join(timeout=5)
    events = [e for _, e in res.safety_events]
    assert res.error is None, res.error
    assert any("abort (SIGINT): land" in e for e in events), events
    assert runner.vehicle.arm_extension_commanded == 0.0
    _assert_landed_and_disarmed(arducopter, clock)


# A command held this long (mission s) has been reached by ArduCopter's velocity loop.
STEADY_S = 1.5


def _ball_video(path, seconds, centre_px, radius_px, fps=30):
    """A red ball held still in the image on a grey sky, at the calibration's 640x480."""
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps, (640, 480))
    try:
        frame = np.full((480, 640, 3), 185, np.uint8)
        cv2.circle(frame, centre_px, radius_px, (30, 30, 200), -1, lineType=cv2.LINE_AA)
        for _ in range(int(seconds * fps)):
            w.write(frame)
    finally:
        w.release()


def test_tracking_a_ball_on_video_arducopter_flies_the_commanded_velocity(arducopter, make_scenario, tmp_path):
    # A ball held in the image at about 6 m: the body camera's guidance (eqs. 1-3) commands
    # the approach (here at the 2 m/s the test allows), and ArduCopter flies every command at
    # its sign and size.
    clock = ScaledClock(SPEEDUP)
    _ready_on_the_ground(arducopter, clock)
    # At most 2 m/s, the speeds of tracking and approach (not of a dash after a moving ball).
    base = make_scenario().model_dump(mode="json")
    base["uavs"][0]["guidance"]["max_speed_mps"] = 2.0
    sc = make_scenario(uavs=base["uavs"])
    (tmp_path / "scenario.yaml").write_text(yaml.safe_dump(sc.model_dump(mode="json")))
    fx = CalibrationConfig().fx  # a video source without its own calibration is taken as the C920
    _ball_video(tmp_path / "ball.mp4", 90.0, (320, 200), round(fx * sc.target.rod.ball_diameter_m / 2 / 6.0))
    fly = FlyConfig.model_validate({
        "scenario": str(tmp_path / "scenario.yaml"), "drone_detector": False, "time_scale": SPEEDUP,
        "max_duration_s": 150.0, "mavlink": {"url": f"tcp:127.0.0.1:{arducopter}", "heartbeat_timeout_s": 30.0}})
    runner = OnboardRunner(fly, Role.GRABBER, cameras=[f"grabber_body={tmp_path / 'ball.mp4'}"])
    commands, flown = [], []
    sent = MavlinkVehicle.send_body_velocity

    def record(self, cmd):
        commands.append((self.clock(), cmd.v_B.copy(), cmd.yaw_rate))
        st = self.state()
        flown.append((self.clock(), world_to_heading(st.v_W, st.yaw), st.omega_B[2]))
        sent(self, cmd)

    def operator():
        # Twelve mission seconds of tracking, then the operator lands it.
        end = time.monotonic() + 120
        while time.monotonic() < end:
            a = runner.agent
            if a is not None and a.state is not None and a.state.value == "track_ball":
                break
            time.sleep(0.05)
        t0 = clock()
        while clock() - t0 < 12.0:
            time.sleep(0.05)
        runner.request_abort("test over")

    MavlinkVehicle.send_body_velocity = record
    try:
        th = threading.Thread(target=operator, daemon=True)
        th.start()
        res = runner.run()
        th.join(timeout=5)
    finally:
        MavlinkVehicle.send_body_velocity = sent
    assert res.error is None, res.error
    assert any(s.startswith("track_ball") for _, s in res.mission_log), res.mission_log
    # The scene cannot move (a still image of a ball the vehicle flies towards), so the agent's
    # world filter sees the ball move with it and the commands wander; where one axis's command
    # has held for 1.5 s, the vehicle's velocity on that axis must be it. A window in which the
    # agent's loop stalled past the link's watchdog (a loaded CI machine) is not a held command:
    # the vehicle was rightly told to stop in it.
    t_cmd = np.array([t for t, _, _ in commands])
    cmd = np.array([[*v, r] for _, v, r in commands])
    got = np.array([[*v, r] for _, v, r in flown])
    stall = np.r_[False, np.diff(t_cmd) > fly.mavlink.watchdog_timeout_s]
    checked = 0
    for axis, name in enumerate(("forward", "left", "up", "yaw rate")):
        for k in range(len(t_cmd)):
            held = (t_cmd > t_cmd[k] - STEADY_S) & (t_cmd <= t_cmd[k])
            if t_cmd[k] - t_cmd[0] < STEADY_S or np.ptp(cmd[held, axis]) > 0.05 or stall[held].any():
                continue
            checked += 1
            assert abs(got[k, axis] - cmd[k, axis]) < 0.1, (name, t_cmd[k], cmd[k, axis], got[k, axis])
            assert np.sign(got[k, axis]) == np.sign(cmd[k, axis]) or abs(cmd[k, axis]) < 0.1
    assert checked > 40, checked
    assert cmd[-1, 0] > 1.0  # the approach was flown, not only a hover
    _assert_landed_and_disarmed(arducopter, clock)
