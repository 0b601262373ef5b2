"""One simulated UAV as a MAVLink endpoint that answers like ArduCopter: the autopilot emulator
behind `aircatch sitl` (:mod:`aircatch.experiments.sitl` steps the world and serves one per UAV).

It listens on a UDP port with its system id, component 1 (the autopilot), and speaks the subset
of ArduCopter's protocol the bridge uses:

* HEARTBEAT at 1 Hz: MAV_TYPE_QUADROTOR, MAV_AUTOPILOT_ARDUPILOTMEGA, custom_mode the ArduCopter
  mode number, base_mode with CUSTOM_MODE_ENABLED, GUIDED_ENABLED (GUIDED, RTL, LOITER, BRAKE)
  and SAFETY_ARMED;
* SET_MODE and MAV_CMD_DO_SET_MODE: STABILIZE (on the ground), GUIDED, LOITER and BRAKE (hold),
  RTL (climb to RTL_ALT, fly to the take-off point, land), LAND;
* MAV_CMD_COMPONENT_ARM_DISARM (GUIDED only; auto-disarm after DISARM_DELAY s on the ground;
  disarming in flight needs the 21196 force code), MAV_CMD_NAV_TAKEOFF (param7, m);
* SET_POSITION_TARGET_LOCAL_NED in MAV_FRAME_LOCAL_NED, LOCAL_OFFSET_NED, BODY_NED and
  BODY_OFFSET_NED with ArduCopter's type_mask rules (velocity and/or position, yaw or yaw rate;
  accelerations are not simulated); GUID_TIMEOUT (3 s unless set) is the simulated autopilot's
  set-point time-out;
* MAV_CMD_SET_MESSAGE_INTERVAL, REQUEST_DATA_STREAM, MAV_CMD_REQUEST_MESSAGE;
* MAV_CMD_DO_SET_SERVO on the arm's channel (PWM mapped linearly onto the stroke);
* telemetry: LOCAL_POSITION_NED (relative to the EKF origin, which is the UAV's start position),
  ATTITUDE, ATTITUDE_QUATERNION, GLOBAL_POSITION_INT (around ArduPilot SITL's default home),
  DISTANCE_SENSOR (the downward lidar, orientation 25), SYS_STATUS, HOME_POSITION, WIND (the
  simulated EKF's wind estimate, none on the ground), and the grab switch as BUTTON_CHANGE
  (bit 0) and NAMED_VALUE_INT "GRAB"; COMMAND_ACK for every command;
  STATUSTEXT; a few PARAM_VALUEs and an empty mission so ground stations settle.

The endpoint answers every address that sends to it (and any ``--out`` address): MAVProxy
``--master=udpout:127.0.0.1:14550``, the bridge ``udpout:127.0.0.1:14550``.
"""

from __future__ import annotations

import logging
import math
import socket
import time
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from aircatch.config.airframe_geometry import boot_position
from aircatch.config.loader import with_changes
from aircatch.errors import AircatchError
from aircatch.messages import BodyVelocityCommand, PositionCommand
from aircatch.vehicle import mavlink_messages as mm
from aircatch.vehicle.frames import (
    enu_to_ned, flu_to_frd, frd_to_flu, heading_to_world, ned_to_enu, quat_enu_to_euler_ned,
    quat_enu_to_ned, world_to_heading, yaw_enu_to_ned, yaw_ned_to_enu, yaw_rate_ned_to_enu)
from aircatch.vehicle.interface import FlightMode
from aircatch.vehicle.mavlink_config import ArmServoConfig
from aircatch.vehicle.sim_vehicle import SimVehicle

mav = mm.mav
log = logging.getLogger("aircatch.sitl")


class SimClock(Protocol):
    """What the endpoint reads of the simulation it serves: its time and step (s)."""

    t: float
    dt: float


# ArduPilot SITL's default home (CMAC, Canberra): the world origin's latitude, longitude, altitude.
HOME_LLA = (-35.363261, 149.165230, 584.0)
_EARTH_R = 6378137.0
# A client not heard from for this long (s) is no longer sent telemetry.
CLIENT_TIMEOUT_S = 10.0
# Default telemetry rates (Hz) before anyone asks: about ArduPilot's SRx_* defaults (WIND and
# DISTANCE_SENSOR are both in the EXTRA3 group).
_DEFAULT_RATES = {"HEARTBEAT": 1.0, "SYS_STATUS": 1.0, "LOCAL_POSITION_NED": 4.0, "ATTITUDE": 4.0,
                  "GLOBAL_POSITION_INT": 4.0, "DISTANCE_SENSOR": 2.0, "WIND": 2.0, "NAMED_VALUE_INT": 5.0,
                  "BUTTON_CHANGE": 1.0}
_GUIDED_LIKE = (mm.COPTER_MODE_GUIDED, mm.COPTER_MODE_RTL, mm.COPTER_MODE_LOITER, mm.COPTER_MODE_BRAKE)
# ArduCopter's range for GUID_TIMEOUT (s), from its parameter documentation.
_GUID_TIMEOUT_RANGE_S = (0.1, 5.0)


class SitlError(AircatchError):
    """The simulator's endpoints could not start (a port in use, a bad option)."""


@dataclass
class SitlOptions:
    base_port: int = 14550
    camera_base_port: int | None = None  # None: base_port + 100
    host: str = "127.0.0.1"
    speedup: float = 1.0
    camera_mode: str = "model"  # model | render | none
    outs: tuple[tuple[str, int], ...] = ()
    arm_servo: ArmServoConfig = field(default_factory=ArmServoConfig)
    wait_clients: bool = False
    rtl_alt_m: float = 15.0
    disarm_delay_s: float = 10.0


def open_udp(host: str, port: int) -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        s.bind((host, port))
    except OSError as e:
        s.close()
        raise SitlError(f"cannot listen on udp {host}:{port}: {e}") from None
    s.setblocking(False)
    return s


class CopterEndpoint:
    """One simulated UAV as an ArduCopter-like MAVLink endpoint over its :class:`SimVehicle`."""

    def __init__(self, sim: SimClock, vehicle: SimVehicle, sysid: int, opts: SitlOptions, port: int) -> None:
        self.sim = sim
        self.veh = vehicle
        self.name = vehicle.name
        self.sysid = sysid
        self.opts = opts
        self.port = port
        self.sock = open_udp(opts.host, port)
        self.mav = mm.parser(sysid, mav.MAV_COMP_ID_AUTOPILOT1)
        self.clients: dict[tuple[str, int], float] = {}
        # As ArduPilot's: where the IMU stood at boot (vehicle/mavlink_config.py local_origin_W_m).
        self.origin_W = np.array(boot_position(vehicle.cfg), float)
        self.custom_mode = mm.COPTER_MODE_STABILIZE
        self.armed = False
        self._armed_at = 0.0
        self._rtl_goal: np.ndarray | None = None
        self._rtl_landing = False
        self._was_flying = False
        self.rates = {mm.message_id(k): v for k, v in _DEFAULT_RATES.items()}
        self._next_due: dict[int, float] = {}
        self._grab = False
        self._grab_change_t = 0.0
        # Parameter names as on current ArduPilot (MAV_SYSID, once SYSID_THISMAV).  GUID_TIMEOUT
        # is the simulated autopilot's set-point time-out, as ArduCopter's is.
        self.params = {"MAV_SYSID": float(sysid), "RTL_ALT": opts.rtl_alt_m * 100.0,
                       "GUID_TIMEOUT": vehicle.autopilot.cfg.setpoint_timeout_s,
                       "DISARM_DELAY": opts.disarm_delay_s, "WPNAV_SPEED": 1000.0, "GUID_OPTIONS": 0.0,
                       "BTN_ENABLE": 1.0, "BTN_PIN1": 50.0, "BTN_REPORT_SEND": 10.0,
                       f"SERVO{opts.arm_servo.channel}_FUNCTION": 0.0, "RNGFND1_TYPE": 8.0,
                       "RNGFND1_ORIENT": 25.0, "RNGFND1_MAX_CM": 10000.0, "RNGFND1_MIN_CM": 20.0}
        self.servo_pwm: dict[int, int] = {}
        self.received: dict[str, int] = {}
        self.setpoints = 0
        self._status: list[tuple[int, str]] = []

    # ------------------------------------------------------------------------------- sending
    def _send(self, msg) -> None:
        buf = msg.pack(self.mav)
        now = time.monotonic()
        dead = [a for a, seen in self.clients.items() if now - seen > CLIENT_TIMEOUT_S]
        for a in dead:
            del self.clients[a]
        for addr in list(self.clients) + [a for a in self.opts.outs if a not in self.clients]:
            try:
                self.sock.sendto(buf, addr)
            except OSError:
                pass

    def statustext(self, text: str, severity: int = mav.MAV_SEVERITY_INFO) -> None:
        log.info("%s: %s", self.name, text)
        self._send(mav.MAVLink_statustext_message(severity, text.encode()[:50]))

    def _ack(self, msg, command: int, result: int) -> None:
        self._send(mav.MAVLink_command_ack_message(command, result, 0, 0, msg.get_srcSystem(),
                                                   msg.get_srcComponent()))

    # ------------------------------------------------------------------------------ receiving
    def poll(self) -> None:
        """Read and handle everything that has arrived."""
        while True:
            try:
                data, addr = self.sock.recvfrom(4096)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                return
            new = addr not in self.clients
            self.clients[addr] = time.monotonic()
            if new:
                log.info("%s: client %s:%d", self.name, *addr)
                self._send(self._heartbeat())
            try:
                msgs = self.mav.parse_buffer(data) or []
            except mav.MAVError:
                continue
            for m in msgs:
                self.received[m.get_type()] = self.received.get(m.get_type(), 0) + 1
                try:
                    self.handle(m)
                except (ValueError, TypeError, AttributeError) as e:
                    log.warning("%s: cannot handle %s: %s", self.name, m.get_type(), e)

    def _for_me(self, target: int) -> bool:
        return target in (0, self.sysid)

    def handle(self, m) -> None:
        typ = m.get_type()
        if typ == "COMMAND_LONG":
            if self._for_me(m.target_system):
                params = (m.param1, m.param2, m.param3, m.param4, m.param5, m.param6, m.param7)
                self._ack(m, m.command, self._command(m.command, params))
        elif typ == "COMMAND_INT":
            if self._for_me(m.target_system):
                params = (m.param1, m.param2, m.param3, m.param4, m.x, m.y, m.z)
                self._ack(m, m.command, self._command(m.command, params))
        elif typ == "SET_MODE":
            if self._for_me(m.target_system):
                self._ack(m, mav.MAV_CMD_DO_SET_MODE, self._set_mode(int(m.custom_mode)))
        elif typ == "SET_POSITION_TARGET_LOCAL_NED":
            if self._for_me(m.target_system):
                self._setpoint(m)
        elif typ == "REQUEST_DATA_STREAM":
            if self._for_me(m.target_system) and m.start_stop:
                for name in ("LOCAL_POSITION_NED", "ATTITUDE", "GLOBAL_POSITION_INT", "DISTANCE_SENSOR",
                             "WIND", "SYS_STATUS"):
                    self.rates[mm.message_id(name)] = float(max(m.req_message_rate, 1))
        elif typ == "PARAM_REQUEST_LIST":
            for i, (k, v) in enumerate(sorted(self.params.items())):
                self._send(mav.MAVLink_param_value_message(k.encode(), v, mav.MAV_PARAM_TYPE_REAL32,
                                                           len(self.params), i))
        elif typ == "PARAM_REQUEST_READ":
            self._param_value(m.param_id if m.param_index < 0 else sorted(self.params)[m.param_index]
                              if m.param_index < len(self.params) else "")
        elif typ == "PARAM_SET":
            name = mm_text(m.param_id)
            if name in self.params:
                value = float(m.param_value)
                if name == "GUID_TIMEOUT":
                    # ArduCopter's range for it: 0.1-5 s; outside, the old value stays.
                    if not _GUID_TIMEOUT_RANGE_S[0] <= value <= _GUID_TIMEOUT_RANGE_S[1]:
                        value = self.params[name]
                    ap = self.veh.autopilot
                    ap.cfg = with_changes(ap.cfg, setpoint_timeout_s=value)
                self.params[name] = value
                self._param_value(name)
        elif typ == "MISSION_REQUEST_LIST":
            self._send(mav.MAVLink_mission_count_message(m.get_srcSystem(), m.get_srcComponent(), 0,
                                                         getattr(m, "mission_type", 0)))

    def _param_value(self, pid) -> None:
        name = mm_text(pid)
        if name in self.params:
            keys = sorted(self.params)
            self._send(mav.MAVLink_param_value_message(name.encode(), self.params[name], mav.MAV_PARAM_TYPE_REAL32,
                                                       len(keys), keys.index(name)))

    # ------------------------------------------------------------------------------ commands
    def _on_ground(self) -> bool:
        return self.veh.mode() in (FlightMode.DISARMED, FlightMode.LANDED)

    def _command(self, command: int, p: tuple) -> int:
        A = mav
        if command == A.MAV_CMD_DO_SET_MODE:
            if not int(p[0]) & A.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                return A.MAV_RESULT_UNSUPPORTED
            return self._set_mode(int(p[1]))
        if command == A.MAV_CMD_COMPONENT_ARM_DISARM:
            return self._arm(p[0] > 0.5, int(p[1]) == 21196)
        if command == A.MAV_CMD_NAV_TAKEOFF:
            return self._takeoff(float(p[6]))
        if command == A.MAV_CMD_NAV_LAND:
            return self._set_mode(mm.COPTER_MODE_LAND)
        if command == A.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            return self._set_mode(mm.COPTER_MODE_RTL)
        if command == A.MAV_CMD_DO_SET_SERVO:
            return self._servo(int(p[0]), int(p[1]))
        if command == A.MAV_CMD_SET_MESSAGE_INTERVAL:
            mid, interval_us = int(p[0]), float(p[1])
            if interval_us < 0:
                self.rates[mid] = 0.0
            elif interval_us == 0:
                name = mav.mavlink_map[mid].msgname if mid in mav.mavlink_map else ""
                self.rates[mid] = _DEFAULT_RATES.get(name, 0.0)
            else:
                self.rates[mid] = 1e6 / interval_us
            self._next_due.pop(mid, None)
            return A.MAV_RESULT_ACCEPTED
        if command == A.MAV_CMD_REQUEST_MESSAGE:
            msg = self._build(int(p[0]))
            if msg is None:
                return A.MAV_RESULT_UNSUPPORTED
            self._send(msg)
            return A.MAV_RESULT_ACCEPTED
        if command in (A.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, A.MAV_CMD_GET_HOME_POSITION):
            mid = A.MAVLINK_MSG_ID_AUTOPILOT_VERSION if command == A.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES \
                else A.MAVLINK_MSG_ID_HOME_POSITION
            self._send(self._build(mid))
            return A.MAV_RESULT_ACCEPTED
        return A.MAV_RESULT_UNSUPPORTED

    def _set_mode(self, mode: int) -> int:
        A = mav
        flying = not self._on_ground()
        if mode == self.custom_mode:
            return A.MAV_RESULT_ACCEPTED
        if mode == mm.COPTER_MODE_GUIDED:
            if flying and self.veh.mode() == FlightMode.LAND:
                # Back to GUIDED from a landing: hold where it is (the simulated autopilot has
                # no public way out of LAND but a new hold).
                self.veh.autopilot.mode = FlightMode.HOLD
                self.veh.hold()
            elif flying:
                self.veh.hold()
        elif mode == mm.COPTER_MODE_LAND:
            if flying:
                self.veh.land()
        elif mode == mm.COPTER_MODE_RTL:
            if not flying:
                self.statustext("Flight mode change failed: RTL needs to be flying", A.MAV_SEVERITY_WARNING)
                return A.MAV_RESULT_FAILED
            self._start_rtl()
        elif mode in (mm.COPTER_MODE_LOITER, mm.COPTER_MODE_BRAKE):
            if flying:
                if self.veh.mode() == FlightMode.LAND:
                    self.veh.autopilot.mode = FlightMode.HOLD
                self.veh.hold()
        elif mode == mm.COPTER_MODE_STABILIZE:
            if flying:
                self.statustext("Flight mode change failed: manual flight is not simulated", A.MAV_SEVERITY_WARNING)
                return A.MAV_RESULT_DENIED
        else:
            self.statustext(f"Flight mode change failed: mode {mode} is not simulated", A.MAV_SEVERITY_WARNING)
            return A.MAV_RESULT_UNSUPPORTED
        if mode != mm.COPTER_MODE_RTL:
            self._rtl_goal = None
        self.custom_mode = mode
        self.statustext(f"Mode {mm.COPTER_MODE_NAMES.get(mode, mode)}")
        self._send(self._heartbeat())
        return A.MAV_RESULT_ACCEPTED

    def _arm(self, arm: bool, force: bool) -> int:
        A = mav
        if arm:
            if self.armed:
                return A.MAV_RESULT_ACCEPTED
            if self.custom_mode != mm.COPTER_MODE_GUIDED:
                self.statustext("Arm: only GUIDED arming is simulated", A.MAV_SEVERITY_CRITICAL)
                return A.MAV_RESULT_DENIED
            self.armed = True
            self._armed_at = self.sim.t
            self.statustext("Arming motors")
            self._send(self._heartbeat())
            return A.MAV_RESULT_ACCEPTED
        if not self.armed:
            return A.MAV_RESULT_ACCEPTED
        if not self._on_ground() and not force:
            self.statustext("Disarm: vehicle is flying", A.MAV_SEVERITY_CRITICAL)
            return A.MAV_RESULT_DENIED
        if not self._on_ground():
            self.veh.autopilot.mode = FlightMode.DISARMED  # forced: motors stop, it falls
        self.armed = False
        self.statustext("Disarming motors")
        self._send(self._heartbeat())
        return A.MAV_RESULT_ACCEPTED

    def _takeoff(self, alt: float) -> int:
        A = mav
        if not (self.armed and self.custom_mode == mm.COPTER_MODE_GUIDED):
            self.statustext("Takeoff: not armed in GUIDED", A.MAV_SEVERITY_WARNING)
            return A.MAV_RESULT_FAILED
        if not self._on_ground():
            return A.MAV_RESULT_FAILED
        if not (math.isfinite(alt) and alt > 0):
            return A.MAV_RESULT_DENIED
        self.veh.arm_and_takeoff(alt)
        self._was_flying = True
        self.statustext(f"Takeoff to {alt:.1f} m")
        return A.MAV_RESULT_ACCEPTED

    def _servo(self, channel: int, pwm: int) -> int:
        self.servo_pwm[channel] = pwm
        a = self.opts.arm_servo
        if channel == a.channel and self.veh.cfg.manipulator is not None:
            self.veh.set_arm_extension(a.extension_m(pwm, self.veh.cfg.manipulator.stroke_m))
        return mav.MAV_RESULT_ACCEPTED

    def _start_rtl(self) -> None:
        st = self.veh.state()
        self._rtl_goal = np.array([self.origin_W[0], self.origin_W[1],
                                   max(st.p_W[2], self.origin_W[2] + self.params["RTL_ALT"] / 100.0)])
        self._rtl_climbed = False
        self._rtl_landing = False
        if self.veh.mode() == FlightMode.LAND:
            self.veh.autopilot.mode = FlightMode.HOLD

    # ----------------------------------------------------------------------------- setpoints
    def _setpoint(self, m) -> None:
        if self.custom_mode != mm.COPTER_MODE_GUIDED or self._on_ground() or self.veh.mode() == FlightMode.LAND:
            return  # ArduCopter ignores set-points outside GUIDED
        frame = m.coordinate_frame
        if frame not in (mav.MAV_FRAME_LOCAL_NED, mav.MAV_FRAME_LOCAL_OFFSET_NED, mav.MAV_FRAME_BODY_NED,
                         mav.MAV_FRAME_BODY_OFFSET_NED):
            return
        mask = m.type_mask
        pos_ignore = bool(mask & mm.IGNORE_POS)
        vel_ignore = bool(mask & mm.IGNORE_VEL)
        acc_ignore = bool(mask & mm.IGNORE_ACC)
        yaw_ignore = bool(mask & mm.IGNORE_YAW)
        rate_ignore = bool(mask & mm.IGNORE_YAW_RATE)
        if not acc_ignore:
            return  # accelerations are not simulated
        body = frame in (mav.MAV_FRAME_BODY_NED, mav.MAV_FRAME_BODY_OFFSET_NED)
        st = self.veh.state()
        yaw = st.yaw
        t = self.sim.t
        self.setpoints += 1
        if not pos_ignore:
            v = np.array([m.x, m.y, m.z], float)
            if body:
                # forward, right, down in the heading frame
                d_W = heading_to_world(frd_to_flu(v), yaw)
            else:
                d_W = ned_to_enu(v)
            if frame == mav.MAV_FRAME_LOCAL_NED:
                p_W = self.origin_W + d_W
            elif frame == mav.MAV_FRAME_BODY_NED:
                p_W = self.origin_W + ned_to_enu(v)  # ArduCopter: positions from the origin
            else:
                p_W = st.p_W + d_W
            yaw_t = None
            if not yaw_ignore:
                yaw_t = yaw - float(m.yaw) if body else yaw_ned_to_enu(float(m.yaw))
            self.veh.send_position(PositionCommand(t, p_W, yaw_t))
        elif not vel_ignore:
            v = np.array([m.vx, m.vy, m.vz], float)
            v_H = frd_to_flu(v) if body else world_to_heading(ned_to_enu(v), yaw)
            rate = 0.0 if rate_ignore else yaw_rate_ned_to_enu(float(m.yaw_rate))
            self.veh.send_body_velocity(BodyVelocityCommand(t, v_H, rate))
        self._rtl_goal = None

    # ------------------------------------------------------------------------------- update
    def update(self, t: float) -> None:
        """After a physics step: RTL progress, landing and auto-disarm, the grab switch."""
        fm = self.veh.mode()
        if self.armed and fm == FlightMode.LANDED and self._was_flying:
            self.armed = False
            self._was_flying = False
            self.statustext("Land complete: disarming motors")
        if self.armed and fm == FlightMode.DISARMED and t - self._armed_at > self.params["DISARM_DELAY"]:
            self.armed = False
            self.statustext("Disarming motors: auto disarm")
        if self._rtl_goal is not None and self.custom_mode == mm.COPTER_MODE_RTL and not self._rtl_landing:
            st = self.veh.state()
            g = self._rtl_goal
            if not self._rtl_climbed:
                self.veh.send_position(PositionCommand(t, np.array([st.p_W[0], st.p_W[1], g[2]]), None))
                self._rtl_climbed = st.p_W[2] > g[2] - 0.5
            else:
                self.veh.send_position(PositionCommand(t, g, None))
                if np.linalg.norm(st.p_W[:2] - g[:2]) < 1.0 and np.linalg.norm(st.v_W) < 0.5:
                    self.veh.land()
                    self._rtl_landing = True
        if self.veh.cfg.manipulator is not None:
            g = self.veh.grab_switch()
            if g != self._grab:
                self._grab = g
                self._grab_change_t = t
                self._send(self._build(mav.MAVLINK_MSG_ID_BUTTON_CHANGE))
                self._send(self._build(mav.MAVLINK_MSG_ID_NAMED_VALUE_INT))

    def telemetry(self, now_s: float) -> None:
        """Send what is due at ``now_s`` (the endpoint's schedule clock, s)."""
        for mid, hz in self.rates.items():
            if hz <= 0:
                continue
            due = self._next_due.get(mid, 0.0)
            if now_s + 1e-9 >= due:
                self._next_due[mid] = max(due + 1.0 / hz, now_s) if due > 0 else now_s + 1.0 / hz
                msg = self._build(mid)
                if msg is not None:
                    self._send(msg)

    # ------------------------------------------------------------------------------ builders
    def _boot_ms(self) -> int:
        """time_boot_ms of the state the vehicle reports: its estimate is measured at the start of
        the control tick, one control period before the world's time after the step."""
        return int(round(max(self.sim.t - self.sim.dt, 0.0) * 1000)) & 0xFFFFFFFF

    def _heartbeat(self):
        A = mav
        base = A.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | A.MAV_MODE_FLAG_STABILIZE_ENABLED | \
            A.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
        if self.custom_mode in _GUIDED_LIKE:
            base |= A.MAV_MODE_FLAG_GUIDED_ENABLED
        if self.armed:
            base |= A.MAV_MODE_FLAG_SAFETY_ARMED
        status = A.MAV_STATE_ACTIVE if self.armed and not self._on_ground() else A.MAV_STATE_STANDBY
        return A.MAVLink_heartbeat_message(A.MAV_TYPE_QUADROTOR, A.MAV_AUTOPILOT_ARDUPILOTMEGA, base,
                                           self.custom_mode, status, 3)

    def _build(self, mid: int):
        A = mav
        if mid == A.MAVLINK_MSG_ID_HEARTBEAT:
            return self._heartbeat()
        st = self.veh.state()
        if mid == A.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
            p = enu_to_ned(st.p_W - self.origin_W)
            v = enu_to_ned(st.v_W)
            return A.MAVLink_local_position_ned_message(self._boot_ms(), *map(float, p), *map(float, v))
        if mid == A.MAVLINK_MSG_ID_ATTITUDE:
            r, pch, y = quat_enu_to_euler_ned(st.q_WB)
            w = flu_to_frd(st.omega_B)
            return A.MAVLink_attitude_message(self._boot_ms(), r, pch, y, *map(float, w))
        if mid == A.MAVLINK_MSG_ID_ATTITUDE_QUATERNION:
            q = quat_enu_to_ned(st.q_WB)
            w = flu_to_frd(st.omega_B)
            return A.MAVLink_attitude_quaternion_message(self._boot_ms(), *map(float, q), *map(float, w))
        if mid == A.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
            lat, lon, alt = self._lla(st.p_W)
            v = enu_to_ned(st.v_W) * 100.0
            hdg = int(round(math.degrees(yaw_enu_to_ned(st.yaw)) % 360.0 * 100)) % 36000
            return A.MAVLink_global_position_int_message(
                self._boot_ms(), lat, lon, alt, int(round((st.p_W[2] - self.origin_W[2]) * 1000)),
                *(int(round(x)) for x in v), hdg)
        if mid == A.MAVLINK_MSG_ID_HOME_POSITION:
            lat, lon, alt = self._lla(self.origin_W)
            return A.MAVLink_home_position_message(lat, lon, alt, 0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0)
        if mid == A.MAVLINK_MSG_ID_DISTANCE_SENSOR:
            s = self.veh.cfg.sensors
            r = self.veh.lidar_altitude()
            lo, hi = int(s.lidar_min_m * 100), int(s.lidar_max_m * 100)
            d = hi + 1 if not math.isfinite(r) else int(round(r * 100))
            return A.MAVLink_distance_sensor_message(self._boot_ms(), lo, hi, min(d, 65535),
                                                     A.MAV_DISTANCE_SENSOR_LASER, 0, mm.ROTATION_DOWN, 1)
        if mid == A.MAVLINK_MSG_ID_WIND:
            # No estimate (on the ground, or no drag model): nothing is sent.  ArduCopter sends
            # WIND only while its AHRS has an airspeed estimate (GCS_MAVLINK_Copter::send_wind),
            # which EKF3 refuses with its wind states inhibited in the versions whose
            # getAirSpdVec checks them; other versions send the held states, which the bridge
            # ignores on the ground anyway.  Zeros here would be a calm nobody measured.
            wind_W = self.veh.wind_estimate()
            return None if wind_W is None else mm.wind_message(wind_W)
        if mid == A.MAVLINK_MSG_ID_SYS_STATUS:
            return A.MAVLink_sys_status_message(0, 0, 0, 200, 16000, 1000, 80, 0, 0, 0, 0, 0, 0)
        if mid == A.MAVLINK_MSG_ID_BUTTON_CHANGE:
            if self.veh.cfg.manipulator is None or self.sim.t - self._grab_change_t > self.params["BTN_REPORT_SEND"]:
                return None
            return A.MAVLink_button_change_message(self._boot_ms(), int(self._grab_change_t * 1000),
                                                   1 if self._grab else 0)
        if mid == A.MAVLINK_MSG_ID_NAMED_VALUE_INT:
            if self.veh.cfg.manipulator is None:
                return None
            return A.MAVLink_named_value_int_message(self._boot_ms(), b"GRAB", 1 if self._grab else 0)
        if mid == A.MAVLINK_MSG_ID_RC_CHANNELS:
            ch = [1500] * 18
            ch[7] = 1900 if self._grab else 1100
            return A.MAVLink_rc_channels_message(self._boot_ms(), 8, *ch, 255)
        if mid == A.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            caps = (A.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | A.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                    | A.MAV_PROTOCOL_CAPABILITY_COMMAND_INT | A.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT)
            return A.MAVLink_autopilot_version_message(caps, (4 << 24) | (5 << 16) | (0xFF), 0, 0, 0,
                                                       [0] * 8, [0] * 8, [0] * 8, 0, 0, self.sysid)
        return None

    def _lla(self, p_W) -> tuple[int, int, int]:
        lat0, lon0, alt0 = HOME_LLA
        lat = lat0 + math.degrees(p_W[1] / _EARTH_R)
        lon = lon0 + math.degrees(p_W[0] / (_EARTH_R * math.cos(math.radians(lat0))))
        return int(round(lat * 1e7)), int(round(lon * 1e7)), int(round((alt0 + p_W[2]) * 1000))

    def close(self) -> None:
        self.sock.close()


def mm_text(x) -> str:
    if isinstance(x, bytes):
        x = x.decode("utf-8", "replace")
    return str(x).rstrip("\x00")
