"""Settings of the MAVLink bridge, the arm servo, the grab switch, the safety layer, the network
comms and the onboard runner (``aircatch fly --config FILE``).

Kept out of the scenario models (:mod:`aircatch.config.models`): they describe one real vehicle's
wiring and link, not the simulated world.  Strict like the scenario models: an unknown key or an
impossible value fails at load with the field named.
"""

from __future__ import annotations

import enum
from pathlib import Path
from typing import Annotated, Literal

import numpy as np
from pydantic import Field, ValidationError, field_validator, model_validator

from aircatch.config.loader import format_validation_error
from aircatch.config.models import (MAX_ARENA_HEIGHT_M, MAX_DURATION_S, MIN_GUIDANCE_RATE_HZ, Angle, ArenaConfig,
                                    Float, ImageSide, Int, IntrinsicsConfig, NonNeg, Pos, Scenario, StrictModel, Vec3)
from aircatch.data_files import read_yaml
from aircatch.errors import CommsError, ScenarioError
from aircatch.mission.comms_keys import Identity, Keyring, Sender, load_private_key, load_public_key
from aircatch.mission.comms_schema import MAX_NAME_LEN, NAME_PATTERN
from aircatch.mission.comms_sockets import resolve

Pwm = Annotated[Int, Field(ge=500, le=2500)]
# ArduCopter's fastest main loop (SCHED_LOOP_RATE 400 Hz): it sends no stream and reads no
# set-point faster.
MAX_MAVLINK_RATE_HZ = 400.0
MavlinkRate = Annotated[Float, Field(gt=0, le=MAX_MAVLINK_RATE_HZ)]
# The fastest serial links an autopilot is wired to (an FTDI FT232H bridge: 12 Mbaud).
MAX_BAUD = 12_000_000
# The onboard loop (Hz): at most a millisecond a tick, faster is a busy wait that starves the
# camera and MAVLink threads; at least the scenario's guidance rate (checked against it).
MAX_LOOP_RATE_HZ = 1000.0
# Mission clock over wall clock: below a tenth a bench test of a two-minute mission takes twenty
# minutes, above a hundred the 50 Hz loop has 0.2 ms of wall time a tick.
MIN_TIME_SCALE, MAX_TIME_SCALE = 0.1, 100.0


class MavlinkConfig(StrictModel):
    """The link to the autopilot.

    ``url`` is a pymavlink connection string: ``udpout:127.0.0.1:14550`` (we send first, the
    autopilot or ``aircatch sitl`` answers), ``udpin:0.0.0.0:14550`` (we listen, e.g. for
    MAVProxy's ``--out``), ``tcp:127.0.0.1:5760`` (ArduPilot SITL's first serial port), or a serial
    device ``/dev/ttyAMA0`` with ``baud``.
    """

    url: str = "udpout:127.0.0.1:14550"
    baud: Annotated[Int, Field(gt=0, le=MAX_BAUD)] = 921600
    # Our own ids on the link: a companion computer (MAV_COMP_ID_ONBOARD_COMPUTER = 191).  The
    # system id must differ from the autopilot's; set the autopilot's MAV_GCS_SYSID to it if its
    # GCS failsafe should watch this computer's heartbeat.
    source_system: Annotated[Int, Field(ge=1, le=255)] = 245
    source_component: Annotated[Int, Field(ge=0, le=255)] = 191
    # The autopilot to talk to; None takes the first autopilot heartbeat heard.
    target_system: Annotated[Int, Field(ge=1, le=255)] | None = None
    target_component: Annotated[Int, Field(ge=0, le=255)] = 1
    heartbeat_timeout_s: Pos = 10.0
    # After the heartbeat, how long to wait for the first position (s): an autopilot just
    # switched on streams LOCAL_POSITION_NED only once its EKF has aligned and has a GNSS fix and
    # an origin (ArduCopter SITL: about 40 s after boot; a real receiver's cold start takes longer).
    position_timeout_s: Pos = 120.0
    # A COMMAND_LONG is re-sent this often (with confirmation + 1) until acknowledged.
    command_timeout_s: Pos = 1.5
    command_retries: Annotated[Int, Field(ge=0, le=10)] = 3
    # Telemetry requested with MAV_CMD_SET_MESSAGE_INTERVAL (Hz).  ArduPilot's SRx_* defaults
    # are far slower (1-4 Hz) than the guidance needs; the camera poses are interpolated in the
    # position and attitude streams at each frame's time, so those run at 50 Hz.  WIND (the
    # EKF's wind estimate) at 2 Hz: its states move over seconds, faster would say nothing new.
    message_rates_hz: dict[str, MavlinkRate] = Field(default_factory=lambda: {
        "LOCAL_POSITION_NED": 50.0, "ATTITUDE": 50.0, "DISTANCE_SENSOR": 20.0,
        "HEARTBEAT": 1.0, "SYS_STATUS": 1.0, "GLOBAL_POSITION_INT": 5.0, "WIND": 2.0})
    # Velocity set-points are re-sent at this rate while fresh (the guidance rate), at least as
    # often as the guidance must command.
    stream_rate_hz: Annotated[Float, Field(ge=MIN_GUIDANCE_RATE_HZ, le=MAX_MAVLINK_RATE_HZ)] = 20.0
    # No new velocity command from the onboard stack for this long: send a zero-velocity stop
    # (ArduPilot itself only stops after 3 s, its GUIDED set-point time-out).
    watchdog_timeout_s: Pos = 0.5
    # Autopilot parameters set at connect, read back to check that they took, and put back to
    # their old values on close.  The protection against a stalled or dead companion computer
    # must live in the autopilot, not in a thread of the process that stalls: GUID_TIMEOUT (s) is
    # how long ArduCopter's GUIDED keeps the last velocity set-point with none arriving (3 s by
    # default, some 4 m at 1.3 m/s); at 1 s the vehicle stops within 1.5 s of the last command,
    # and twenty commands at the 20 Hz guidance rate may be lost first.  Add e.g. FS_GCS_ENABLE
    # here for the GCS failsafe on the companion's heartbeat (docs/flying.md).
    autopilot_params: dict[str, Float] = Field(default_factory=lambda: {"GUID_TIMEOUT": 1.0})
    # The take-off is over when the altitude is within this of the target (m).
    takeoff_tolerance_m: Pos = 0.2
    # Telemetry older than this counts as lost (lidar, position) (s).
    telemetry_timeout_s: Pos = 1.0
    # Where the EKF origin (LOCAL_POSITION_NED's zero) is in the mission's world frame (m, ENU).
    # None: where the body origin stands at the UAV's start in the scenario, its start position
    # raised by its landing gear's height (ArduPilot sets its EKF origin where its IMU was when
    # it first got a position, i.e. where it was switched on).
    local_origin_W_m: Vec3 | None = None


class ArmServoConfig(StrictModel):
    """The manipulator's rack driven by a servo output with MAV_CMD_DO_SET_SERVO.  The output's
    SERVOn_FUNCTION must be 0 (Disabled) or 1 (RCPassThru) for ArduPilot to accept the command."""

    channel: Annotated[Int, Field(ge=1, le=32)] = 9
    pwm_retracted: Pwm = 1100
    pwm_extended: Pwm = 1900
    # Arm stroke (m) that pwm_extended gives; None: the scenario's manipulator.stroke_m.
    stroke_m: Pos | None = None
    # The PWM is re-sent at least this often while unchanged (s): a lost command is repaired.
    refresh_s: Pos = 2.0

    @model_validator(mode="after")
    def _distinct(self) -> "ArmServoConfig":
        if self.pwm_retracted == self.pwm_extended:
            raise ValueError("pwm_retracted and pwm_extended must differ")
        return self

    def extension_m(self, pwm: int, stroke_m: float) -> float:
        """The arm's extension (m) that an output of ``pwm`` drives it to: linear between the
        retracted and the extended PWM, clamped to the stroke (``stroke_m`` unless configured)."""
        f = (pwm - self.pwm_retracted) / (self.pwm_extended - self.pwm_retracted)
        return min(max(f, 0.0), 1.0) * (self.stroke_m or stroke_m)


class GrabSource(str, enum.Enum):
    """Where the basket's proximity switch is read from.

    * ``button``: wired to an autopilot GPIO configured as an ArduPilot button (BTN_ENABLE = 1,
      BTN_PIN1 = the pin); ArduPilot sends BUTTON_CHANGE (MAVLink 2) with the pins' state bitmap
      when it changes and once a second for BTN_REPORT_SEND s after.  No scripting needed.
    * ``named_value``: a NAMED_VALUE_INT or NAMED_VALUE_FLOAT with the configured name, e.g. sent
      by a Lua script reading the pin (``gcs:send_named_float('GRAB', gpio:read(pin) and 1 or 0)``).
    * ``rc_channel``: an RC input channel (RC_CHANNELS) above a PWM threshold (a switch on an RC
      input, or a bench stand-in).
    """

    BUTTON = "button"
    NAMED_VALUE = "named_value"
    RC_CHANNEL = "rc_channel"


class GrabSwitchConfig(StrictModel):
    source: GrabSource = GrabSource.BUTTON
    # BTN_PINn index (1-4) for ``button``.
    button: Annotated[Int, Field(ge=1, le=8)] = 1
    # The switch pulls the pin low when closed (ArduPilot enables the pull-up): invert.
    invert: bool = False
    name: Annotated[str, Field(min_length=1, max_length=10)] = "GRAB"
    rc_channel: Annotated[Int, Field(ge=1, le=18)] = 8
    rc_threshold_pwm: Pwm = 1700
    # Streaming sources (named_value, rc_channel) older than this read as open (s).  BUTTON_CHANGE
    # is only sent after a change, so the button keeps its last state.
    stale_s: Pos = 2.0


class SafetyConfig(StrictModel):
    """Limits clamped on every command and the failsafes (see :mod:`aircatch.vehicle.safety`)."""

    # Geofence box in the world frame (m, ENU), None: the scenario's arena less the margin.
    fence_min_m: Vec3 | None = None
    fence_max_m: Vec3 | None = None
    fence_margin_m: NonNeg = 2.0
    # Time ahead (s) at which the predicted position must stay in the fence.
    fence_lookahead_s: Pos = 1.0
    min_altitude_m: NonNeg = 1.5
    max_altitude_m: Annotated[Float, Field(gt=0, le=MAX_ARENA_HEIGHT_M)] = 18.0
    max_speed_xy_mps: Pos = 5.0
    max_speed_z_mps: Pos = 2.0
    max_yaw_rate_deg_s: Pos = 60.0
    # Closest the UAV may come to the target drone, surface to surface (m), and the radii that
    # turn centre distances into surface distances (m).
    min_target_clearance_m: NonNeg = 0.4
    own_radius_m: NonNeg = 0.36
    target_radius_m: NonNeg = 0.28
    # Failsafes: no camera frame, no message from the other UAVs, no autopilot heartbeat for this
    # long (s; None disables one) -> stop and hold; still lost after land_after_s -> land.
    camera_timeout_s: Pos | None = 1.0
    comms_timeout_s: Pos | None = 5.0
    link_timeout_s: Pos | None = 3.0
    land_after_s: Pos = 10.0

    @model_validator(mode="after")
    def _ordered(self) -> "SafetyConfig":
        if self.min_altitude_m >= self.max_altitude_m:
            raise ValueError(f"min_altitude_m ({self.min_altitude_m}) must be below max_altitude_m "
                             f"({self.max_altitude_m})")
        if (self.fence_min_m is None) != (self.fence_max_m is None):
            raise ValueError("fence_min_m and fence_max_m must be given together")
        if self.fence_min_m is not None and any(a >= b for a, b in zip(self.fence_min_m, self.fence_max_m)):
            raise ValueError(f"fence_min_m {self.fence_min_m} must be below fence_max_m {self.fence_max_m}")
        return self

    def fence(self, arena: ArenaConfig) -> tuple[np.ndarray, np.ndarray]:
        """The geofence box (m, world ENU): ``fence_min_m``/``fence_max_m``, or the arena less
        ``fence_margin_m``.

        Raises
        ------
        ScenarioError
            If no room is left in it within the altitude band (min_altitude_m to max_altitude_m).
        """
        if self.fence_min_m is not None:
            lo, hi = np.array(self.fence_min_m, float), np.array(self.fence_max_m, float)
            what = f"safety.fence_min_m {self.fence_min_m} and fence_max_m {self.fence_max_m}"
        else:
            m = self.fence_margin_m
            lo = np.array([-arena.size_x / 2 + m, -arena.size_y / 2 + m, 0.0])
            hi = np.array([arena.size_x / 2 - m, arena.size_y / 2 - m, arena.height - m])
            what = (f"safety.fence_margin_m ({m}) in the {arena.size_x} x {arena.size_y} x {arena.height} m "
                    "arena")
        if np.any(lo[:2] >= hi[:2]) or max(lo[2], self.min_altitude_m) >= min(hi[2], self.max_altitude_m):
            raise ScenarioError(f"the geofence of {what} leaves no room to fly between safety.min_altitude_m "
                                f"({self.min_altitude_m}) and max_altitude_m ({self.max_altitude_m})")
        return lo, hi


def _loadable_key(load, text: str | None) -> str | None:
    """``text`` if ``load`` reads a key from it (None passes): a bad key fails at validation,
    naming its field, not when the comms open."""
    if text is not None:
        try:
            load(text)
        except CommsError as e:
            raise ValueError(str(e)) from None
    return text


class SenderConfig(StrictModel):
    """One sender a UAV (or the operator's ``aircatch abort``) hears: its role, its Ed25519
    public key (base64 of the 32 bytes as ``aircatch keygen`` writes it, or PEM; inline or in a
    file), and optionally the address its datagrams must come from (``HOST`` or ``HOST:PORT``)."""

    role: Literal["grabber", "tracker", "operator"]
    public_key: str | None = None
    public_key_file: str | None = None
    address: str | None = None

    @field_validator("public_key")
    @classmethod
    def _public_key(cls, v: str | None) -> str | None:
        return _loadable_key(load_public_key, v)

    @field_validator("address")
    @classmethod
    def _address(cls, v: str | None) -> str | None:
        if v is not None:
            _host_port(v)
        return v

    @model_validator(mode="after")
    def _one_key(self) -> "SenderConfig":
        if (self.public_key is None) == (self.public_key_file is None):
            raise ValueError("give public_key or public_key_file (one of them)")
        return self

    def sender(self, name: str, where: str) -> Sender:
        if self.public_key_file is not None:
            key = load_public_key(_read_key_file(self.public_key_file, f"{where}.public_key_file"),
                                  f"{where}.public_key_file {self.public_key_file}")
        else:
            key = load_public_key(self.public_key, f"{where}.public_key")
        host = port = None
        if self.address is not None:
            host, port = _host_port(self.address)
            host = resolve((host, 0))[0]
        return Sender(name, self.role, key, host, port)


def _host_port(address: str) -> tuple[str, int | None]:
    """``HOST`` or ``HOST:PORT`` -> (HOST, PORT or None)."""
    host, sep, port = address.rpartition(":")
    if not sep:
        host, port = address, None
    elif port.isdigit() and int(port) <= 65535:
        port = int(port)
    else:
        raise ValueError(f"an address is HOST or HOST:PORT, got {address!r}")
    if not host:
        raise ValueError(f"an address is HOST or HOST:PORT, got {address!r}")
    return host, port


class NetCommsConfig(StrictModel):
    """UDP comms between our UAVs (:mod:`aircatch.mission.udp_comms`): where this computer
    listens and sends, its own signing key, and whom it hears."""

    bind: str = "127.0.0.1:15700"
    peers: tuple[str, ...] = ()
    # This computer's Ed25519 private key (base64 of its 32 bytes, or PEM), or a file holding it:
    # `aircatch keygen NAME --out DIR` makes one.  Its public half goes in the others' senders.
    key: str | None = None
    key_file: str | None = None
    # Whom this computer hears, by name (the scenario's UAV names; the operator's, `operator` by
    # default): each with its role, which fixes the messages it may send (only an operator aborts).
    senders: dict[Annotated[str, Field(pattern=f"^{NAME_PATTERN.pattern}$", max_length=MAX_NAME_LEN)],
                  SenderConfig] = Field(default_factory=dict)
    # Reports whose send time stamp is further than this from our clock are rejected (s); the
    # UAVs' clocks must agree to better than this (GPS time, chrony).  A minute at most: beyond
    # it a replay window, not a clock tolerance.
    max_age_s: Annotated[Float, Field(gt=0, le=60)] = 2.0
    # Most messages one sender puts on the link per second (the same on every UAV: receivers
    # rate-limit each sender from it).
    max_rate_hz: Annotated[Float, Field(gt=0, le=1000)] = 20.0

    @field_validator("key")
    @classmethod
    def _private_key(cls, v: str | None) -> str | None:
        return _loadable_key(load_private_key, v)

    @model_validator(mode="after")
    def _one_key(self) -> "NetCommsConfig":
        if self.key is not None and self.key_file is not None:
            raise ValueError("give key or key_file, not both")
        return self

    def identity(self, name: str) -> Identity:
        """This computer's identity on the comms, as ``name``."""
        if self.key_file is not None:
            key = load_private_key(_read_key_file(self.key_file, "comms.key_file"),
                                   f"comms.key_file {self.key_file}")
        elif self.key is not None:
            key = load_private_key(self.key, "comms.key")
        else:
            raise ScenarioError("comms.key (or comms.key_file) is required to fly with other UAVs")
        return Identity(name, key)

    def keyring(self) -> Keyring:
        """The senders this computer hears; :class:`ScenarioError` when it lists none."""
        if not self.senders:
            raise ScenarioError("comms.senders lists nobody: this computer would hear no UAV and no operator")
        return Keyring([c.sender(n, f"comms.senders.{n}") for n, c in self.senders.items()])


def _read_key_file(path: str, where: str) -> bytes:
    try:
        return Path(path).expanduser().read_bytes()
    except OSError as e:
        raise ScenarioError(f"{where}: cannot read {path}: {e}") from None


class CalibrationConfig(IntrinsicsConfig):
    """A real camera's intrinsics (px) and OpenCV distortion (k1, k2, p1, p2, k3).  Default: the
    Logitech C920 at 640x480 (DESIGN.md, a published calibration)."""

    width: ImageSide = 640
    height: ImageSide = 480
    fx: Pos = 622.0
    fy: Pos = 622.0
    cx: Float = 319.8
    cy: Float = 241.3
    distortion: tuple[Float, Float, Float, Float, Float] = (0.121, -0.262, 0.0, 0.0, 0.103)


class CameraSourceConfig(StrictModel):
    """One onboard camera: its source (a V4L2 device, a video file, or ``sitl:HOST:PORT``) and,
    for a real lens, its calibration (None: the scenario camera's ideal pinhole)."""

    source: str | None = None
    calibration: CalibrationConfig | None = None
    # Exposure to delivery (s): the frame's pose is the vehicle's state this long before it
    # arrived (a C920 over USB: about 60 ms).  The simulator's feed carries its own time stamps.
    latency_s: Annotated[Float, Field(ge=0, le=1.0)] = 0.06


class DryRunConfig(StrictModel):
    """Pose of the stationary dry-run vehicle (world frame, m and deg)."""

    position_m: Vec3 | None = None
    yaw_deg: Angle = 0.0


class FlyConfig(StrictModel):
    """``aircatch fly --config FILE``: which UAV of which scenario this computer flies, and how it
    is wired."""

    scenario: str = "collaborative"
    # The scenario UAV this computer is; None: the first UAV with the role given on the command line.
    uav: str | None = None
    mavlink: MavlinkConfig = MavlinkConfig()
    arm_servo: ArmServoConfig = ArmServoConfig()
    grab_switch: GrabSwitchConfig = GrabSwitchConfig()
    safety: SafetyConfig = SafetyConfig()
    comms: NetCommsConfig = NetCommsConfig()
    cameras: dict[str, CameraSourceConfig] = Field(default_factory=dict)
    # The loop that polls the cameras and runs the agent (Hz); guidance runs at the scenario's
    # guidance_rate_hz inside it.
    loop_rate_hz: Annotated[Float, Field(ge=MIN_GUIDANCE_RATE_HZ, le=MAX_LOOP_RATE_HZ)] = 50.0
    # Give up after this long (s); None: the scenario's duration plus a minute.
    max_duration_s: Annotated[Float, Field(gt=0, le=MAX_DURATION_S)] | None = None
    # Mission clock = wall clock x time_scale; set it to the sitl's --speedup.
    time_scale: Annotated[Float, Field(ge=MIN_TIME_SCALE, le=MAX_TIME_SCALE)] = 1.0
    # Before the agent starts, every camera must deliver a frame within this (s, wall clock).
    preflight_timeout_s: Pos = 20.0
    # Use the drone detector as the ball detector's second stage.
    drone_detector: bool = True
    # Where the grabber looks first (m, world) before any report; None: the target pattern's
    # centre less the rod.
    initial_guess_m: Vec3 | None = None
    # Abort (SIGINT, SIGTERM, an operator abort message): land, or return to launch.
    abort_action: Annotated[str, Field(pattern="^(land|rtl)$")] = "land"
    dry_run: DryRunConfig = DryRunConfig()

    def check_scenario(self, sc: Scenario) -> None:
        """What this config asks of the scenario it flies: the loop must run its guidance and the
        geofence must leave room in its arena.

        Raises
        ------
        ScenarioError
            Naming the field that does not fit.
        """
        if self.loop_rate_hz < sc.sim.guidance_rate_hz:
            raise ScenarioError(f"loop_rate_hz ({self.loop_rate_hz}) is below the scenario's sim.guidance_rate_hz "
                                f"({sc.sim.guidance_rate_hz}), which runs inside the loop")
        self.safety.fence(sc.arena)


def load_fly_config(path: str | Path | None) -> FlyConfig:
    """Load and validate a fly config file (YAML); None gives the defaults."""
    if path is None:
        return FlyConfig()
    p = Path(path)
    data = read_yaml(p, "fly config", ScenarioError) or {}
    if not isinstance(data, dict):
        raise ScenarioError(f"{p}: a fly config must be a mapping of keys")
    try:
        return FlyConfig.model_validate(data)
    except ValidationError as e:
        raise ScenarioError(f"{p}: {format_validation_error(e, '(config)')}") from None
