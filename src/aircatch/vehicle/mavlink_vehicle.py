"""The MAVLink bridge: the :class:`Vehicle` interface over a real ArduCopter (or ``aircatch
sitl``), so the mission code flies it unchanged.

What it does, as ArduPilot documents it for Copter in GUIDED
(https://ardupilot.org/dev/docs/copter-commands-in-guided-mode.html, see
:mod:`aircatch.vehicle.mavlink_messages` for the message facts):

* connects over UDP, TCP or serial (pymavlink connection strings), waits for the autopilot's
  heartbeat, sends its own at 1 Hz (MAV_TYPE_ONBOARD_CONTROLLER), and asks for telemetry with
  MAV_CMD_SET_MESSAGE_INTERVAL (REQUEST_DATA_STREAM where that is refused);
* take-off: GUIDED (custom mode 4), MAV_CMD_COMPONENT_ARM_DISARM, MAV_CMD_NAV_TAKEOFF, each
  acknowledged (COMMAND_ACK), run on a worker thread so the agent's loop never blocks;
* velocity: SET_POSITION_TARGET_LOCAL_NED in MAV_FRAME_BODY_OFFSET_NED with type_mask 0x05C7,
  (forward, right, down) m/s and a clockwise yaw rate; re-sent at ``stream_rate_hz`` while the
  last command is fresh, and a zero-velocity stop once no new command came for
  ``watchdog_timeout_s`` (a stalled onboard stack; ArduPilot would only stop after 3 s);
* position: MAV_FRAME_LOCAL_NED relative to the EKF origin, with the heading;
* LAND (mode 9) and RTL (mode 6);
* reads LOCAL_POSITION_NED, ATTITUDE (or ATTITUDE_QUATERNION), DISTANCE_SENSOR (the downward
  lidar), HEARTBEAT (mode, armed, landed), STATUSTEXT, SYS_STATUS, WIND (the EKF's wind
  estimate) and the grab switch (BUTTON_CHANGE, NAMED_VALUE_INT/FLOAT or RC_CHANNELS) into the
  simulator's types: ENU positions and winds, FLU rates, q_WB body FLU -> world ENU;
* drives the arm's rack servo with MAV_CMD_DO_SET_SERVO.

Threads: a reader (all incoming messages), a ticker (heartbeat, velocity stream and watchdog,
take-off completion) and a command worker (acknowledged commands in order).  Public methods may be
called from the agent's thread; state is guarded by one lock.
"""

from __future__ import annotations

import enum
import logging
import math
import queue
import threading
import time
from collections import deque
from typing import Callable

import numpy as np

from aircatch.errors import AircatchError, InvalidStateError
from aircatch.messages import BodyVelocityCommand, PositionCommand, VehicleState
from aircatch.vehicle import mavlink_messages as mm
from aircatch.vehicle.clock import ScaledClock
from aircatch.vehicle.frames import body_rates_frd_to_flu, euler_ned_to_quat_enu, ned_to_enu, quat_ned_to_enu
from aircatch.vehicle.interface import FlightMode, Vehicle
from aircatch.vehicle.mavlink_config import ArmServoConfig, GrabSource, GrabSwitchConfig, MavlinkConfig

mav = mm.mav
log = logging.getLogger("aircatch.mavlink")


class VehicleLinkError(AircatchError):
    """The autopilot link is down, or never came up."""


class VehicleCommandError(AircatchError):
    """The autopilot refused a command, or never acknowledged it."""


# How long a refusal waits for the STATUSTEXT that explains it (s, mission time): ArduPilot sends
# it within milliseconds of the COMMAND_ACK; this covers a telemetry radio's latency and jitter.
_REFUSAL_TEXT_WAIT_S = 0.3
# A text this shortly before the ack (s) may still be the explanation (a pre-arm check's report).
_REFUSAL_TEXT_BEFORE_S = 1.0
# WIND older than this many of its stream periods is stale: a telemetry radio drops one or two in
# a row, and EKF3's wind states move over seconds (EK3_WIND_P_NSE), so a message a few periods
# old still holds the wind; a longer silence means the autopilot stopped sending it (ArduCopter
# sends WIND only while its AHRS has an airspeed estimate, GCS_MAVLINK_Copter::send_wind).
_WIND_STALE_PERIODS = 4
# The stream rate assumed when mavlink.message_rates_hz does not ask for WIND (Hz): the slowest
# at which an estimate that moves over seconds is still worth reading.
_WIND_UNREQUESTED_HZ = 1.0
# Messages whose refused SET_MESSAGE_INTERVAL does not call for the stream-group fallback: a
# firmware that refuses WIND alone does not send it at all (older ArduCopter left MSG_WIND
# "unused" in its try_send_message; builds without AP_MAVLINK_MSG_WIND_ENABLED), so no stream
# group would bring it, and REQUEST_DATA_STREAM would set every group's rate over the intervals
# just set for the messages that matter.
_OPTIONAL_MESSAGES = frozenset({"WIND"})


class _Phase(enum.Enum):
    IDLE = "idle"
    STARTING = "starting"     # GUIDED, arm and take-off commands in flight
    CLIMBING = "climbing"     # take-off accepted, below the take-off altitude
    FLYING = "flying"
    FAILED = "failed"


class _Kind(enum.Enum):
    NONE = "none"
    VELOCITY = "velocity"
    POSITION = "position"
    HOLD = "hold"


def _result_name(result: int) -> str:
    try:
        return mav.enums["MAV_RESULT"][result].name
    except (KeyError, AttributeError):
        return str(result)


def _command_name(command: int) -> str:
    try:
        return mav.enums["MAV_CMD"][command].name
    except (KeyError, AttributeError):
        return str(command)


def _bracket(hist, tb: float):
    """(older, newer) samples around ``tb`` (either may be the same sample at the ends)."""
    if tb <= hist[0][0]:
        return hist[0], hist[0]
    if tb >= hist[-1][0]:
        return hist[-1], hist[-1]
    lo, hi = 0, len(hist) - 1
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if hist[mid][0] <= tb:
            lo = mid
        else:
            hi = mid
    return hist[lo], hist[hi]


def _interp_pos(hist, tb: float):
    a, b = _bracket(hist, tb)
    if a is b:
        dt = min(max(tb - a[0], 0.0), 0.25)
        return a[1] + a[2] * dt, a[2]
    f = (tb - a[0]) / (b[0] - a[0])
    return a[1] + f * (b[1] - a[1]), a[2] + f * (b[2] - a[2])


def _quat_mul(a, b):
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return np.array([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                     w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2])


def _interp_att(hist, tb: float):
    a, b = _bracket(hist, tb)
    if a is b:
        dt = min(max(tb - a[0], 0.0), 0.25)
        half = 0.5 * a[2] * dt  # body rates: q_WB <- q_WB * exp(omega dt / 2)
        q = _quat_mul(a[1], np.array([1.0, *half]))
        return q / np.linalg.norm(q), a[2]
    f = (tb - a[0]) / (b[0] - a[0])
    qb = b[1] if float(a[1] @ b[1]) >= 0 else -b[1]
    q = (1 - f) * a[1] + f * qb
    return q / np.linalg.norm(q), a[2] + f * (b[2] - a[2])


def _text(x) -> str:
    if isinstance(x, bytes):
        x = x.decode("utf-8", "replace")
    return str(x).rstrip("\x00")


class MavlinkVehicle(Vehicle):
    """One ArduCopter over MAVLink.

    Parameters
    ----------
    name : the UAV's name (the scenario's).
    cfg : the link settings.
    origin_W : (3,) where the autopilot's EKF origin lies in the mission's world frame (m, ENU).
    arm : the manipulator servo, None for a UAV without one; ``stroke_m`` is its full stroke (m).
    grab : where the grab switch is read, None for a UAV without one.
    clock : mission time (s); defaults to a monotonic clock from construction.
    connection : an open pymavlink connection to use instead of opening ``cfg.url`` (tests).
    """

    def __init__(self, name: str, cfg: MavlinkConfig, origin_W=(0.0, 0.0, 0.0), *,
                 arm: ArmServoConfig | None = None, stroke_m: float | None = None,
                 grab: GrabSwitchConfig | None = None, clock: Callable[[], float] | None = None,
                 connection=None) -> None:
        self.name = name
        self.cfg = cfg
        self.origin_W = np.asarray(origin_W, float)
        self.arm_cfg = arm
        self.stroke_m = stroke_m if arm is None or arm.stroke_m is None else arm.stroke_m
        if arm is not None and not (self.stroke_m and self.stroke_m > 0):
            raise InvalidStateError(f"{name}: the arm servo needs a positive stroke_m")
        self.grab_cfg = grab
        self.clock = clock or ScaledClock()
        self._scale = getattr(self.clock, "scale", 1.0)
        self._conn = connection
        self._t0_wall = time.monotonic()
        self.target_system = cfg.target_system
        self.target_component = cfg.target_component
        self._lock = threading.RLock()
        self._tx_lock = threading.Lock()
        self._ack_cv = threading.Condition(self._lock)
        self._acks: dict[int, tuple[int, float]] = {}
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._jobs: queue.Queue = queue.Queue()
        # Telemetry (guarded by _lock).
        self._hb_t = -math.inf
        self._custom_mode: int | None = None
        self._armed = False
        self._system_status: int | None = None
        self._p_ned = None
        self._v_ned = None
        self._pos_t = -math.inf
        self._q_WB = None
        self._omega_B = None
        self._att_t = -math.inf
        self._quat_t = -math.inf
        # Recent telemetry by autopilot time (s since its boot), for the pose at a camera frame.
        self._pos_hist: deque = deque(maxlen=128)   # (t_boot, p_ned, v_ned)
        self._att_hist: deque = deque(maxlen=128)   # (t_boot, q_WB, omega_B)
        self._offsets: deque = deque(maxlen=64)     # (t_local, t_boot - t_local)
        self._lidar_m = math.inf
        self._lidar_t = -math.inf
        self._warned_no_lidar = False
        self._grab = False
        self._grab_t = -math.inf
        self._wind_W: np.ndarray | None = None
        self._wind_t = -math.inf
        self._wind_stale_s = _WIND_STALE_PERIODS / cfg.message_rates_hz.get("WIND", _WIND_UNREQUESTED_HZ)
        self._warned_bad_wind = False
        self.battery_remaining_pct: int | None = None
        self.status_texts: deque[tuple[float, int, str]] = deque(maxlen=100)
        # Commanding state.
        self._phase = _Phase.IDLE
        self._airborne = False
        self._takeoff_z = math.nan
        self._takeoff_alt = math.nan
        self._kind = _Kind.NONE
        self._vel_cmd: BodyVelocityCommand | None = None
        self._vel_t = -math.inf
        self._vel_sent_t = -math.inf
        self._stopped = False
        self._servo_pwm: int | None = None
        self._servo_t = -math.inf
        self._last_hb_sent = -math.inf
        self.error: AircatchError | None = None
        # Refusals of non-critical commands (the arm's servo), flown on.
        self.refusals: list[str] = []
        # PARAM_VALUEs as they come (guarded by _lock), and the old values of what we set.
        self._param_values: dict[str, float] = {}
        self._params_to_restore: dict[str, float] = {}
        self.watchdog_trips = 0
        self.sent: dict[str, int] = {}
        self.intervals_ok: dict[str, bool] = {}

    # ============================================================================ lifecycle
    def connect(self, timeout_s: float | None = None) -> "MavlinkVehicle":
        """Open the link, wait for the autopilot's heartbeat, start the threads and request the
        telemetry.  Raises :class:`VehicleLinkError` if no autopilot answers in time."""
        if self._conn is None:
            from pymavlink import mavutil

            try:
                self._conn = mavutil.mavlink_connection(
                    self.cfg.url, baud=self.cfg.baud, source_system=self.cfg.source_system,
                    source_component=self.cfg.source_component, dialect="ardupilotmega",
                    autoreconnect=True)
            except (OSError, ValueError) as e:
                raise VehicleLinkError(f"{self.name}: cannot open {self.cfg.url}: {e}") from None
        timeout = self.cfg.heartbeat_timeout_s if timeout_s is None else timeout_s
        deadline = time.monotonic() + timeout
        hb = None
        while time.monotonic() < deadline and hb is None:
            self._send_heartbeat(force=time.monotonic() - self._last_hb_sent > 1.0)
            m = self._conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.2)
            if m is not None and self._is_autopilot(m):
                hb = m
        if hb is None:
            raise VehicleLinkError(f"{self.name}: no autopilot heartbeat on {self.cfg.url} within {timeout:g} s")
        self.target_system = hb.get_srcSystem()
        self.target_component = hb.get_srcComponent()
        self._on_message(hb)
        for fn, nm in ((self._reader, "reader"), (self._ticker, "ticker"), (self._worker, "commands")):
            th = threading.Thread(target=fn, name=f"{self.name}-mavlink-{nm}", daemon=True)
            th.start()
            self._threads.append(th)
        self._request_streams()
        self._set_autopilot_params()
        log.info("%s: connected to system %d on %s", self.name, self.target_system, self.cfg.url)
        return self

    def close(self) -> None:
        self._restore_autopilot_params()
        self._stop.set()
        for th in self._threads:
            th.join(timeout=2.0)
        self._threads.clear()
        if self._conn is not None:
            try:
                self._conn.close()
            except OSError:
                pass

    def __enter__(self) -> "MavlinkVehicle":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _is_autopilot(self, m) -> bool:
        if m.autopilot == mav.MAV_AUTOPILOT_INVALID or m.type in (mav.MAV_TYPE_GCS, mav.MAV_TYPE_ONBOARD_CONTROLLER):
            return False
        if self.cfg.target_system is not None and m.get_srcSystem() != self.cfg.target_system:
            return False
        return True

    # ================================================================================ sending
    def _boot_ms(self) -> int:
        return int((time.monotonic() - self._t0_wall) * 1000)

    def _send(self, msg) -> None:
        with self._tx_lock:
            self._conn.mav.send(msg)
        name = msg.get_type()
        self.sent[name] = self.sent.get(name, 0) + 1

    def _send_heartbeat(self, force: bool = False) -> None:
        now = time.monotonic()
        if force or now - self._last_hb_sent >= 1.0:
            self._last_hb_sent = now
            self._send(mav.MAVLink_heartbeat_message(mav.MAV_TYPE_ONBOARD_CONTROLLER, mav.MAV_AUTOPILOT_INVALID,
                                                     0, 0, mav.MAV_STATE_ACTIVE, 3))

    def _command(self, factory: Callable[[int], object], command: int, what: str,
                 accept=(mav.MAV_RESULT_ACCEPTED,)) -> int:
        """Send a COMMAND_LONG (``factory(confirmation)``) until acknowledged; raise unless the
        result is in ``accept``."""
        tries = self.cfg.command_retries + 1
        for attempt in range(tries):
            ack = self._request(self._acks, command, factory(attempt))
            if ack is not None:
                result = ack[0]
                if result == mav.MAV_RESULT_IN_PROGRESS:
                    continue
                if result not in accept:
                    raise VehicleCommandError(
                        f"{self.name}: {what} refused ({_result_name(result)}){self._refusal_hint(ack[1])}")
                return result
        raise VehicleCommandError(f"{self.name}: no COMMAND_ACK for {what} ({_command_name(command)}) "
                                  f"after {tries} tries")

    def _request(self, replies: dict, key, msg):
        """Send ``msg`` and wait up to the command time-out for the reader to file its reply
        under ``key`` in ``replies`` (the acks, the parameter values); the reply, or None."""
        with self._lock:
            replies.pop(key, None)
        self._send(msg)
        deadline = time.monotonic() + self._wall(self.cfg.command_timeout_s)
        with self._ack_cv:
            while key not in replies and not self._stop.is_set():
                left = deadline - time.monotonic()
                if left <= 0:
                    break
                self._ack_cv.wait(timeout=min(left, 0.1))
            return replies.get(key)

    # ============================================================================ parameters
    def param(self, name: str) -> float:
        """Read one autopilot parameter (PARAM_REQUEST_READ, answered by PARAM_VALUE)."""
        return self._param_exchange(name, mav.MAVLink_param_request_read_message(
            self.target_system, self.target_component, name.encode(), -1), "read")

    def set_param(self, name: str, value: float) -> float:
        """Set one autopilot parameter and return the value the autopilot reports back; raise
        :class:`VehicleCommandError` unless it took (an unknown name, a value out of range)."""
        got = self._param_exchange(name, mav.MAVLink_param_set_message(
            self.target_system, self.target_component, name.encode(), float(value), mav.MAV_PARAM_TYPE_REAL32),
            f"set to {value:g}")
        if abs(got - value) > 1e-4 * max(1.0, abs(value)):
            raise VehicleCommandError(f"{self.name}: parameter {name} set to {value:g} did not take: the autopilot "
                                      f"reports {got:g}")
        return got

    def _param_exchange(self, name: str, msg, what: str) -> float:
        """Send ``msg`` until a PARAM_VALUE of ``name`` arrives after it (retried as a command is)."""
        for _ in range(self.cfg.command_retries + 1):
            got = self._request(self._param_values, name, msg)
            if got is not None:
                return got
        raise VehicleCommandError(f"{self.name}: parameter {name} ({what}): no PARAM_VALUE after "
                                  f"{self.cfg.command_retries + 1} tries; does this autopilot have it?")

    def _set_autopilot_params(self) -> None:
        for name, value in self.cfg.autopilot_params.items():
            old = self.param(name)
            self.set_param(name, value)
            self._params_to_restore[name] = old
            log.info("%s: autopilot %s %g -> %g (restored on close)", self.name, name, old, value)

    def _restore_autopilot_params(self) -> None:
        """Best effort on the way out: a link already lost cannot be helped."""
        if self._stop.is_set():
            return
        for name, old in list(self._params_to_restore.items()):
            try:
                self.set_param(name, old)
                del self._params_to_restore[name]
            except AircatchError as e:
                log.error("%s: could not restore %s to %g: %s", self.name, name, old, e)

    def _wall(self, dt: float) -> float:
        return dt / self._scale

    def _last_text_hint(self) -> str:
        with self._lock:
            if self.status_texts:
                return f"; autopilot says: {self.status_texts[-1][2]!r}"
        return ""

    def _refusal_hint(self, ack_t: float) -> str:
        """The autopilot's words on a refusal acknowledged at ``ack_t`` (mission time): ArduPilot
        sends the STATUSTEXT that explains it just after the COMMAND_ACK (a pre-arm failure, a
        mode it will not enter), so the first text at or after the ack, waited for a moment;
        failing that, one from just before it.  An older text explains some other event."""
        deadline = time.monotonic() + self._wall(_REFUSAL_TEXT_WAIT_S)
        while True:
            with self._lock:
                after = [x for x in self.status_texts if x[0] >= ack_t]
                before = [x for x in self.status_texts if ack_t - _REFUSAL_TEXT_BEFORE_S <= x[0] < ack_t]
            if after:
                return f"; autopilot says: {after[0][2]!r}"
            if time.monotonic() >= deadline or self._stop.is_set():
                return f"; autopilot says: {before[-1][2]!r}" if before else ""
            time.sleep(0.01)

    def _request_streams(self) -> None:
        ts, tc = self.target_system, self.target_component
        refused = []
        rates = dict(self.cfg.message_rates_hz)
        if self.grab_cfg is not None and self.grab_cfg.source == GrabSource.RC_CHANNEL:
            rates.setdefault("RC_CHANNELS", 10.0)
        for name, hz in rates.items():
            try:
                mid = mm.message_id(name)
            except KeyError as e:
                raise VehicleLinkError(f"{self.name}: mavlink.message_rates_hz: {e}") from None
            try:
                self._command(lambda c, mid=mid, hz=hz: mm.message_interval_command(mid, hz, ts, tc, c),
                              mav.MAV_CMD_SET_MESSAGE_INTERVAL, f"SET_MESSAGE_INTERVAL {name}")
                self.intervals_ok[name] = True
            except VehicleCommandError as e:
                self.intervals_ok[name] = False
                refused.append(name)
                log.warning("%s", e)
        if any(name not in _OPTIONAL_MESSAGES for name in refused):
            # Older firmware: the classic stream groups (POSITION holds LOCAL_POSITION_NED,
            # EXTRA1 ATTITUDE, EXTRA3 DISTANCE_SENSOR and WIND).
            hz = int(min(10, max(self.cfg.message_rates_hz.values())))
            self._send(mav.MAVLink_request_data_stream_message(ts, tc, mav.MAV_DATA_STREAM_ALL, hz, 1))

    # =============================================================================== threads
    def _reader(self) -> None:
        while not self._stop.is_set():
            try:
                m = self._conn.recv_match(blocking=True, timeout=0.05)
            except (OSError, ValueError) as e:  # a serial port unplugged, a socket closed
                log.warning("%s: link read failed: %s", self.name, e)
                time.sleep(0.1)
                continue
            if m is not None:
                try:
                    self._on_message(m)
                # A malformed message must cost that message only, never the reader (a dead
                # reader is a lost link).
                except Exception as e:  # noqa: BLE001
                    log.warning("%s: cannot use %s: %s", self.name, m.get_type(), e)

    def _ticker(self) -> None:
        period = self._wall(1.0 / self.cfg.stream_rate_hz)
        while not self._stop.wait(period):
            self._send_heartbeat()
            self.tick()

    def _worker(self) -> None:
        while not self._stop.is_set():
            try:
                job, done, critical = self._jobs.get(timeout=0.1)
            except queue.Empty:
                continue
            try:
                job()
            except AircatchError as e:
                if critical:
                    log.error("%s", e)
                    with self._lock:
                        self.error = e
                else:
                    # The flight goes on without it: a refused arm servo leaves the arm where
                    # it was and costs a capture attempt, where ending the run would leave the
                    # vehicle in the air with nothing commanding it.
                    log.warning("%s (not critical: flying on)", e)
                    with self._lock:
                        self.refusals.append(str(e))
                done.append(e)
            else:
                done.append(None)

    def _enqueue(self, job: Callable[[], None], wait: bool, critical: bool = True) -> None:
        """Run ``job`` on the command worker.  A ``critical`` job's failure is the vehicle's
        :attr:`error` (the runner lands); another's is logged in :attr:`refusals`."""
        done: list = []
        self._jobs.put((job, done, critical))
        if wait:
            deadline = time.monotonic() + self._wall(self.cfg.command_timeout_s) * (self.cfg.command_retries + 1) * 4 + 5
            while not done and time.monotonic() < deadline:
                time.sleep(0.01)
            if not done:
                raise VehicleCommandError(f"{self.name}: command queue did not finish in time")
            if done[0] is not None:
                raise done[0]

    def tick(self) -> None:
        """Velocity stream, watchdog, servo refresh and take-off completion; the ticker thread
        calls it at ``stream_rate_hz`` (public for tests that drive it by hand)."""
        now = self.clock()
        with self._lock:
            self._check_climb()
            if self._kind != _Kind.VELOCITY or self._vel_cmd is None:
                resend = None
            elif not self._stopped and now - self._vel_t > self.cfg.watchdog_timeout_s:
                self._stopped = True
                self.watchdog_trips += 1
                self._vel_sent_t = now
                resend = BodyVelocityCommand(now, np.zeros(3), 0.0)
                log.warning("%s: no velocity command for %.2f s: stopping", self.name, now - self._vel_t)
            elif self._stopped:
                resend = BodyVelocityCommand(now, np.zeros(3), 0.0) if now - self._vel_sent_t >= 1.0 else None
                if resend is not None:
                    self._vel_sent_t = now
            elif now - self._vel_sent_t >= 0.95 / self.cfg.stream_rate_hz:
                resend = self._vel_cmd
                self._vel_sent_t = now
            else:
                resend = None
            servo = None
            if (self.arm_cfg is not None and self._servo_pwm is not None
                    and now - self._servo_t > self.arm_cfg.refresh_s):
                servo = self._servo_pwm
                self._servo_t = now
        if resend is not None and self.target_system is not None:
            self._send(mm.body_velocity_message(resend, self.target_system, self.target_component, self._boot_ms()))
        if servo is not None:
            self._send(mm.set_servo_command(self.arm_cfg.channel, servo, self.target_system, self.target_component))

    # ============================================================================ receiving
    def _on_message(self, m) -> None:
        typ = m.get_type()
        if typ == "BAD_DATA":
            return
        src = m.get_srcSystem()
        if self.target_system is not None and src != self.target_system:
            return
        now = self.clock()
        with self._lock:
            if typ == "HEARTBEAT":
                if m.get_srcComponent() != self.target_component and self.target_component != 0:
                    return
                if not self._is_autopilot(m):
                    return
                self._hb_t = now
                self._custom_mode = int(m.custom_mode)
                self._system_status = int(m.system_status)
                armed = bool(m.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED)
                if armed != self._armed:
                    log.info("%s: %s", self.name, "armed" if armed else "disarmed")
                self._armed = armed
            elif typ == "LOCAL_POSITION_NED":
                self._p_ned = np.array([m.x, m.y, m.z], float)
                self._v_ned = np.array([m.vx, m.vy, m.vz], float)
                self._pos_t = now
                self._history(self._pos_hist, m.time_boot_ms, now, (self._p_ned, self._v_ned))
                self._check_climb()
            elif typ == "ATTITUDE":
                if now - self._quat_t > 0.5:  # ATTITUDE_QUATERNION, when streamed, is used instead
                    self._q_WB = euler_ned_to_quat_enu(m.roll, m.pitch, m.yaw)
                    self._omega_B = body_rates_frd_to_flu(m.rollspeed, m.pitchspeed, m.yawspeed)
                    self._history(self._att_hist, m.time_boot_ms, now, (self._q_WB, self._omega_B))
                self._att_t = now
            elif typ == "ATTITUDE_QUATERNION":
                self._quat_t = now
                self._q_WB = quat_ned_to_enu((m.q1, m.q2, m.q3, m.q4))
                self._omega_B = body_rates_frd_to_flu(m.rollspeed, m.pitchspeed, m.yawspeed)
                self._history(self._att_hist, m.time_boot_ms, now, (self._q_WB, self._omega_B))
                self._att_t = now
            elif typ == "DISTANCE_SENSOR":
                if m.orientation == mm.ROTATION_DOWN:
                    d = m.current_distance
                    self._lidar_m = d / 100.0 if m.min_distance <= d <= m.max_distance else math.inf
                    self._lidar_t = now
            elif typ == "COMMAND_ACK":
                self._acks[int(m.command)] = (int(m.result), now)
                self._ack_cv.notify_all()
            elif typ == "PARAM_VALUE":
                self._param_values[_text(m.param_id)] = float(m.param_value)
                self._ack_cv.notify_all()
            elif typ == "STATUSTEXT":
                text = _text(m.text)
                self.status_texts.append((now, int(m.severity), text))
                log.log(logging.WARNING if m.severity <= mav.MAV_SEVERITY_WARNING else logging.INFO,
                        "%s autopilot: %s", self.name, text)
            elif typ == "SYS_STATUS":
                self.battery_remaining_pct = int(m.battery_remaining)
            elif typ == "WIND":
                self._on_wind(m, now)
            elif self.grab_cfg is not None:
                self._on_grab_message(typ, m, now)

    def _history(self, hist: deque, time_boot_ms: int, now: float, values: tuple) -> None:
        tb = time_boot_ms / 1000.0
        if hist and tb < hist[-1][0] - 1.0:  # the autopilot rebooted: its clock restarted
            self._pos_hist.clear()
            self._att_hist.clear()
            self._offsets.clear()
        if hist and tb <= hist[-1][0]:
            return
        hist.append((tb, *values))
        self._offsets.append((now, tb - now))

    def _on_wind(self, m, now: float) -> None:
        try:
            wind_W = mm.wind_from_message(m)
        except ValueError as e:
            # Once per run of bad messages: at the stream rate one warning each would bury the log.
            if not self._warned_bad_wind:
                log.warning("%s: %s: ignored", self.name, e)
            self._warned_bad_wind = True
            return
        self._wind_W, self._wind_t = wind_W, now
        self._warned_bad_wind = False

    def _on_grab_message(self, typ: str, m, now: float) -> None:
        g = self.grab_cfg
        value = None
        if g.source == GrabSource.BUTTON and typ == "BUTTON_CHANGE":
            value = bool(int(m.state) & (1 << (g.button - 1)))
        elif g.source == GrabSource.NAMED_VALUE and typ in ("NAMED_VALUE_INT", "NAMED_VALUE_FLOAT"):
            if _text(m.name) == g.name:
                value = float(m.value) > 0.5
        elif g.source == GrabSource.RC_CHANNEL and typ == "RC_CHANNELS":
            pwm = getattr(m, f"chan{g.rc_channel}_raw", 0)
            if pwm not in (0, 65535):
                value = pwm > g.rc_threshold_pwm
        if value is not None:
            self._grab = value != g.invert
            self._grab_t = now

    def _check_climb(self) -> None:
        if self._phase == _Phase.CLIMBING and self._p_ned is not None and math.isfinite(self._takeoff_z):
            tol = self.cfg.takeoff_tolerance_m
            # With a downward rangefinder in use (WPNAV_RFND_USE, on by default), ArduCopter's
            # take-off altitude is the distance it measures to the ground, not the EKF's height
            # above the origin: the two differ by the gear's height and the ground's slope.
            # An out-of-range reading (inf: on the ground below its minimum, or above its
            # maximum) says nothing about the take-off's altitude.
            lidar = self._lidar_m if self.clock() - self._lidar_t < self.cfg.telemetry_timeout_s else math.inf
            if -self._p_ned[2] + self.origin_W[2] >= self._takeoff_z - tol or \
                    (math.isfinite(lidar) and lidar >= self._takeoff_alt - tol):
                self._phase = _Phase.FLYING
                if self._kind == _Kind.NONE:
                    self._kind = _Kind.HOLD
                log.info("%s: take-off complete at %.1f m", self.name, self._takeoff_z)

    # ================================================================================ health
    def link_age(self) -> float:
        """Mission seconds since the autopilot's last heartbeat."""
        with self._lock:
            return self.clock() - self._hb_t

    @property
    def armed(self) -> bool:
        with self._lock:
            return self._armed

    @property
    def autopilot_mode(self) -> str:
        """The autopilot's own mode name (GUIDED, LAND, LOITER, ...)."""
        with self._lock:
            cm = self._custom_mode
        return "?" if cm is None else mm.COPTER_MODE_NAMES.get(cm, str(cm))

    @property
    def pilot_override(self) -> bool:
        """Armed, in the air and in a mode the mission did not ask for (a pilot or a ground
        station took over): the runner stops commanding."""
        with self._lock:
            return (self._armed and self._airborne and self._phase != _Phase.STARTING
                    and self._custom_mode not in (mm.COPTER_MODE_GUIDED, mm.COPTER_MODE_LAND, mm.COPTER_MODE_RTL))

    def has_state(self) -> bool:
        with self._lock:
            return self._p_ned is not None and self._q_WB is not None

    # ======================================================================= timed states
    def boot_offset(self) -> float | None:
        """Autopilot time minus mission time (s), from the telemetry's time_boot_ms: the largest
        recent (t_boot - t_received), i.e. the offset less the shortest transit."""
        with self._lock:
            if not self._offsets:
                return None
            t_last = self._offsets[-1][0]
            return max(o for t, o in self._offsets if t_last - t < 2.0)

    def state_at(self, t: float) -> VehicleState:
        """The state at mission time ``t`` (interpolated in the telemetry; see :meth:`state_at_boot`)."""
        off = self.boot_offset()
        if off is None:
            return self.state()
        return self.state_at_boot(t + off, t)

    def state_at_boot(self, t_boot: float, t: float | None = None) -> VehicleState:
        """The state at autopilot time ``t_boot`` (s since its boot): positions interpolated
        linearly, attitude by normalised quaternion interpolation, extrapolated with the
        velocity and the body rates by at most 0.25 s past the newest sample.  ``t`` is the time
        stamp to give it (mission time; by default converted with :meth:`boot_offset`)."""
        with self._lock:
            if not self._pos_hist or not self._att_hist:
                return self.state()
            p, v = _interp_pos(self._pos_hist, t_boot)
            q, w = _interp_att(self._att_hist, t_boot)
            armed = self._armed
        if t is None:
            off = self.boot_offset()
            t = t_boot - off if off is not None else self.clock()
        return VehicleState(t=t, p_W=self.origin_W + ned_to_enu(p), v_W=ned_to_enu(v), q_WB=q, omega_B=w,
                            armed=armed)

    # ===================================================================== Vehicle interface
    def state(self) -> VehicleState:
        with self._lock:
            if self._p_ned is None or self._q_WB is None:
                raise VehicleLinkError(f"{self.name}: no LOCAL_POSITION_NED and ATTITUDE received yet")
            return VehicleState(t=max(self._pos_t, self._att_t), p_W=self.origin_W + ned_to_enu(self._p_ned),
                                v_W=ned_to_enu(self._v_ned), q_WB=self._q_WB.copy(),
                                omega_B=self._omega_B.copy(), armed=self._armed)

    def mode(self) -> FlightMode:
        with self._lock:
            if self._phase == _Phase.STARTING:
                return FlightMode.TAKEOFF
            if not self._armed:
                return FlightMode.LANDED if self._airborne else FlightMode.DISARMED
            cm = self._custom_mode
            if cm in (mm.COPTER_MODE_LAND, mm.COPTER_MODE_RTL):
                return FlightMode.LAND
            self._check_climb()
            if self._phase == _Phase.CLIMBING:
                return FlightMode.TAKEOFF
            if cm != mm.COPTER_MODE_GUIDED:
                return FlightMode.HOLD
            if self._kind == _Kind.VELOCITY:
                return FlightMode.HOLD if self._stopped else FlightMode.GUIDED_VELOCITY
            if self._kind == _Kind.POSITION:
                return FlightMode.GUIDED_POSITION
            return FlightMode.HOLD

    def arm_and_takeoff(self, altitude_m: float, wait: bool = False) -> None:
        """GUIDED, arm, take off to ``altitude_m`` above the arming point, then hold.  Runs on the
        command worker: the mode is TAKEOFF until the altitude is reached; a refusal sets
        :attr:`error` (or raises with ``wait``)."""
        if not math.isfinite(altitude_m) or altitude_m <= 0:
            raise InvalidStateError(f"take-off altitude must be a positive number, got {altitude_m}")
        with self._lock:
            if self._phase in (_Phase.STARTING, _Phase.CLIMBING) or (self._armed and self._airborne):
                log.warning("%s: take-off requested while already taking off or flying; ignored", self.name)
                return
            self._phase = _Phase.STARTING
            self.error = None
        self._enqueue(lambda: self._takeoff_sequence(altitude_m), wait)

    def _takeoff_sequence(self, altitude_m: float) -> None:
        ts, tc = self.target_system, self.target_component
        try:
            deadline = time.monotonic() + self._wall(self.cfg.heartbeat_timeout_s)
            while not self.has_state():
                if time.monotonic() > deadline:
                    raise VehicleLinkError(f"{self.name}: no position from the autopilot: cannot take off")
                time.sleep(0.02)
            self._set_mode(mm.COPTER_MODE_GUIDED)
            self._command(lambda c: mm.arm_command(True, ts, tc, confirmation=c),
                          mav.MAV_CMD_COMPONENT_ARM_DISARM, "arming")
            deadline = time.monotonic() + self._wall(self.cfg.command_timeout_s * (self.cfg.command_retries + 1))
            while not self.armed:
                if time.monotonic() > deadline:
                    raise VehicleCommandError(f"{self.name}: arming acknowledged but the heartbeat "
                                              f"never showed armed{self._last_text_hint()}")
                time.sleep(0.02)
            with self._lock:
                z0 = -self._p_ned[2] + self.origin_W[2]
            self._command(lambda c: mm.takeoff_command(altitude_m, ts, tc, confirmation=c),
                          mav.MAV_CMD_NAV_TAKEOFF, f"take-off to {altitude_m:g} m")
            with self._lock:
                self._takeoff_z = z0 + altitude_m
                self._takeoff_alt = altitude_m
                self._airborne = True
                self._kind = _Kind.NONE
                self._phase = _Phase.CLIMBING
            log.info("%s: taking off to %.1f m", self.name, altitude_m)
        except AircatchError:
            with self._lock:
                self._phase = _Phase.FAILED
            raise

    def _set_mode(self, custom_mode: int) -> None:
        ts, tc = self.target_system, self.target_component
        name = mm.COPTER_MODE_NAMES.get(custom_mode, str(custom_mode))
        self._command(lambda c: mm.set_mode_command(custom_mode, ts, tc, confirmation=c),
                      mav.MAV_CMD_DO_SET_MODE, f"mode {name}")
        with self._lock:
            self._custom_mode = custom_mode

    def send_body_velocity(self, cmd: BodyVelocityCommand) -> None:
        now = self.clock()
        self._send(mm.body_velocity_message(cmd, self.target_system, self.target_component, self._boot_ms()))
        with self._lock:
            self._kind = _Kind.VELOCITY
            self._vel_cmd = cmd
            self._vel_t = now
            self._vel_sent_t = now
            self._stopped = False

    def send_position(self, cmd: PositionCommand) -> None:
        yaw = cmd.yaw
        if yaw is None and self.has_state():
            yaw = self.state().yaw  # keep the heading, as the simulated autopilot does
        self._send(mm.position_message(cmd.p_W, yaw, self.origin_W, self.target_system,
                                       self.target_component, self._boot_ms()))
        with self._lock:
            self._kind = _Kind.POSITION
            self._vel_cmd = None

    def hold(self) -> None:
        st = self.state()
        self._send(mm.position_message(st.p_W, st.yaw, self.origin_W, self.target_system,
                                       self.target_component, self._boot_ms()))
        with self._lock:
            self._kind = _Kind.HOLD
            self._vel_cmd = None
            if self._phase == _Phase.CLIMBING:  # the climb is given up: holding where it is
                self._phase = _Phase.FLYING

    def land(self, wait: bool = False) -> None:
        """LAND mode (9): descend and disarm on the ground."""
        with self._lock:
            self._vel_cmd = None
            self._kind = _Kind.HOLD
        self._enqueue(lambda: self._set_mode(mm.COPTER_MODE_LAND), wait)

    def rtl(self, wait: bool = False) -> None:
        """RTL mode (6): climb to RTL_ALT, fly home, land."""
        with self._lock:
            self._vel_cmd = None
            self._kind = _Kind.HOLD
        self._enqueue(lambda: self._set_mode(mm.COPTER_MODE_RTL), wait)

    def hand_over(self, action: str = "land") -> bool:
        """Give the vehicle to the autopilot's own LAND (or RTL) before the companion stops
        commanding it, and confirm it: True once a heartbeat sent after the mode change shows the
        new mode.  Never raises: it runs on the way out, whatever ended the run."""
        mode = mm.COPTER_MODE_RTL if action == "rtl" else mm.COPTER_MODE_LAND
        name = mm.COPTER_MODE_NAMES[mode]
        try:
            (self.rtl if action == "rtl" else self.land)(wait=True)
        except AircatchError as e:
            log.error("%s: handing over to %s failed: %s", self.name, name, e)
            return False
        since = self.clock()
        deadline = time.monotonic() + self._wall(self.cfg.heartbeat_timeout_s)
        while time.monotonic() < deadline:
            with self._lock:
                if self._hb_t > since and self._custom_mode == mode:
                    log.info("%s: handed over to the autopilot's %s", self.name, name)
                    return True
            time.sleep(0.02)
        log.error("%s: %s accepted but no heartbeat has shown it within %.0f s", self.name, name,
                  self.cfg.heartbeat_timeout_s)
        return False

    def disarm(self, force: bool = False, wait: bool = True) -> None:
        ts, tc = self.target_system, self.target_component
        self._enqueue(lambda: self._command(lambda c: mm.arm_command(False, ts, tc, force, c),
                                            mav.MAV_CMD_COMPONENT_ARM_DISARM, "disarming"), wait)

    def wind_estimate(self) -> np.ndarray | None:
        """ArduPilot's wind estimate from its WIND messages (m/s, world ENU, the way the air moves,
        z = 0; the convention in :mod:`aircatch.vehicle.mavlink_messages`).

        None before the first WIND, once the last is older than a few stream periods, and while
        the vehicle is on the ground: disarmed, or armed with its heartbeat's ``system_status``
        STANDBY, which ArduCopter sends while ``land_complete``.  On the ground EKF3 holds its wind
        states (NavEKF3_core::setWindMagStateLearningMode inhibits them there), so what it sends
        is no measurement.

        On a multirotor EKF3 estimates the wind from the drag only with a drag model
        (ArduPilot's "Windspeed Estimation and Baro Compensation",
        https://ardupilot.org/copter/docs/airspeed-estimation.html): ``EK3_DRAG_BCOEF_X`` and
        ``EK3_DRAG_BCOEF_Y`` (kg/m^2, about the mass over the frontal and the side area) and
        ``EK3_DRAG_MCOEF`` (1/s, the rotors' momentum drag from a test flight).  All three are 0 by
        default, and a vehicle without them may still send WIND, a calm that was never measured;
        nothing in the message tells the two apart, so set them (docs/flying.md).
        """
        with self._lock:
            if self._wind_W is None or self.clock() - self._wind_t > self._wind_stale_s:
                return None
            if not self._armed or self._system_status == mav.MAV_STATE_STANDBY:
                return None
            return self._wind_W.copy()

    def lidar_altitude(self) -> float:
        """The downward rangefinder's range (m; inf beyond its reach).  Without one (or with its
        stream stale) the EKF's height above the origin stands in, with a warning once: a
        guidance floor that read inf would never apply."""
        with self._lock:
            if self.clock() - self._lidar_t <= self.cfg.telemetry_timeout_s:
                return self._lidar_m
            p = self._p_ned
        if not self._warned_no_lidar:
            self._warned_no_lidar = True
            log.warning("%s: no DISTANCE_SENSOR (downward) from the autopilot: the guidance floor "
                        "uses the EKF's height above the origin", self.name)
        return math.inf if p is None else float(-p[2] + self.origin_W[2])

    def arm_pwm(self, extension_m: float) -> int:
        """PWM (us) of an arm extension (m), linear between the retracted and extended PWMs."""
        a = self.arm_cfg
        f = min(max(extension_m / self.stroke_m, 0.0), 1.0)
        return int(round(a.pwm_retracted + f * (a.pwm_extended - a.pwm_retracted)))

    def set_arm_extension(self, extension_m: float) -> None:
        if self.arm_cfg is None:
            super().set_arm_extension(extension_m)
        if not math.isfinite(extension_m):
            raise InvalidStateError(f"{self.name}: arm extension is not finite")
        pwm = self.arm_pwm(extension_m)
        with self._lock:
            if pwm == self._servo_pwm:
                return
            self._servo_pwm = pwm
            self._servo_t = self.clock()
        ts, tc, ch = self.target_system, self.target_component, self.arm_cfg.channel
        self._enqueue(lambda: self._command(lambda c: mm.set_servo_command(ch, pwm, ts, tc, c),
                                            mav.MAV_CMD_DO_SET_SERVO, f"servo {ch} to {pwm} us"), False,
                      critical=False)

    @property
    def arm_extension_commanded(self) -> float:
        """The last commanded extension (m), from the PWM sent."""
        with self._lock:
            pwm = self._servo_pwm
        if self.arm_cfg is None or pwm is None:
            return 0.0
        a = self.arm_cfg
        return (pwm - a.pwm_retracted) / (a.pwm_extended - a.pwm_retracted) * self.stroke_m

    def grab_switch(self) -> bool:
        if self.grab_cfg is None:
            return super().grab_switch()
        with self._lock:
            if self.grab_cfg.source != GrabSource.BUTTON and self.clock() - self._grab_t > self.grab_cfg.stale_s:
                return False
            return self._grab
