"""ArduPilot in the loop: one ``arducopter --model JSON`` process per UAV of ours, flying our
MuJoCo world in lock-step (:mod:`aircatch.experiments.ardupilot_json` for the packets).

Each frame, every instance sends its servo outputs and waits; when all have, their motor outputs
become our rotors' thrust commands and the arm's output its extension, the world advances one
physics step, and each instance gets its vehicle's state back.  The world therefore runs at
ArduPilot's pace, and ArduPilot at ours: nothing is simulated twice.  Our world's grab switch
reaches the autopilot as an RC input channel (SITL's RC-over-UDP port), where the onboard
runner reads it from RC_CHANNELS as it would a switch wired to a receiver channel.

The onboard runner (``aircatch fly``) connects to each instance's SERIAL0 over TCP exactly as to
a real vehicle; until a client connects there, ArduPilot does not start, and the world waits.
"""

from __future__ import annotations

import logging
import math
import os
import select
import shutil
import signal
import socket
import struct
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path


from aircatch.config.airframe_geometry import boot_position, gear_height
from aircatch.config.loader import with_changes
from aircatch.config.models import Scenario, UavConfig
from aircatch.control.mass_properties import vehicle_inertia
from aircatch.experiments.ardupilot_json import (FRAME_CLASS_QUAD, FRAME_TYPE_H, FRAME_RATE_HZ, PWM_MAX,
                                                 PWM_MIN, THRUST_EXPO, ArdupilotLinkError, PhysicsState,
                                                 ServoFrame, parse_servo_packet, rotor_thrusts, servo_pwm,
                                                 state_line)
from aircatch.vehicle.mavlink_config import ArmServoConfig
from aircatch.world.world import World

log = logging.getLogger("aircatch.ardupilot")

ENV_SITL = "AIRCATCH_ARDUPILOT_SITL"
# SITL's ports for instance N (ArduPilot's SITL_cmdline.cpp): SERIAL0 on TCP 5760 + 10 N, RC input
# on UDP 5501 + 10 N; its JSON servo output goes to the port we give it.
_SERIAL0_BASE = 5760
_RC_IN_BASE = 5501
_PORT_STRIDE = 10
# SITL keeps the instance number in a byte.
MAX_INSTANCE = 255
# A frame not answered for this long (wall s) is a lost instance; ArduPilot itself re-sends its
# servo packet once a second while it waits for our reply.
FRAME_TIMEOUT_S = 10.0
# SITL acts on SIGTERM only between frames: without our physics it waits forever (then SIGKILL).
_TERM_WAIT_S = 2.0
# RC inputs sent this often (s of simulation): SITL keeps the last values between packets, and
# the runner reads the switch's channel from 10 Hz RC_CHANNELS.
RC_PERIOD_S = 0.05
RC_CHANNELS = 16
# The downward lidar's ray is cast this often (s of simulation) and held between: ArduCopter reads
# its rangefinders at 20 Hz (its scheduler's read_rangefinder), and a ray costs a tenth of a frame.
RANGE_PERIOD_S = 0.02
# Sticks centred, throttle low: what a transmitter at rest sends (GUIDED ignores them).
_RC_NEUTRAL = (1500, 1500, PWM_MIN, 1500)
_RC_LOW = 1000
_RC_HIGH = 1900
# A fixed home for every instance (ArduPilot's own SITL default, Canberra model airfield); each
# vehicle's local frame starts where it stands in our world.
HOME = "-35.363261,149.165230,584,0"


def serial0_url(instance: int) -> str:
    """The pymavlink URL of SITL instance ``instance``'s SERIAL0, where a companion connects."""
    return f"tcp:127.0.0.1:{_SERIAL0_BASE + _PORT_STRIDE * instance}"


def find_arducopter(explicit: str | os.PathLike | None = None) -> Path:
    """The ``arducopter`` SITL binary: ``explicit``, else $AIRCATCH_ARDUPILOT_SITL (the binary
    or its folder), else ``arducopter`` on PATH."""
    candidates = [explicit, os.environ.get(ENV_SITL), shutil.which("arducopter")]
    for c in candidates:
        if not c:
            continue
        p = Path(c)
        if p.is_dir():
            p = p / "arducopter"
        if p.is_file() and os.access(p, os.X_OK):
            return p
        if c is explicit:
            raise ArdupilotLinkError(f"no executable arducopter at {c}")
    raise ArdupilotLinkError(f"no ArduCopter SITL binary: give --arducopter PATH, set ${ENV_SITL}, "
                             "or put arducopter on PATH")


# ArduCopter's rate-loop gains for roll and pitch (AC_AttitudeControl_Multi.h defaults) and for
# yaw (ArduPilot's SITL copter.parm), tuned for a frame like the bare IRIS our airframe is.
_RATE_GAINS_RP = {"P": 0.135, "I": 0.135, "D": 0.0036}
_RATE_GAINS_YAW = {"P": 0.3, "I": 0.02}


def rate_gains(uav: UavConfig) -> dict[str, float]:
    """The rate loops' gains for this vehicle: ArduCopter's defaults scaled per axis by its
    inertia over the bare airframe's.  A rate loop's gain is its torque per unit error over the
    inertia, so this keeps the defaults' bandwidth; it is what AutoTune finds to first order.
    A grabber needs it: its arm forward and its battery aft (control/mass_properties.py) make its
    pitch inertia about six times the bare frame's, and on the defaults its pitch loop is slow
    enough for the velocity loop to oscillate about it (+-0.8 m/s at 0.7 Hz, measured)."""
    bare = uav.airframe.inertia_kgm2
    full = vehicle_inertia(uav)
    out: dict[str, float] = {}
    for axis, k in (("RLL", 0), ("PIT", 1)):
        out.update({f"ATC_RAT_{axis}_{g}": round(v * full[k] / bare[k], 4) for g, v in _RATE_GAINS_RP.items()})
    out.update({f"ATC_RAT_YAW_{g}": round(v * full[2] / bare[2], 4) for g, v in _RATE_GAINS_YAW.items()})
    return out


def kinematic_limits(uav: UavConfig) -> dict[str, float]:
    """ArduCopter's limits on GUIDED's velocity shaping set to the scenario's autopilot's, so that
    ArduPilot and the simulated autopilot fly the mission with the same accelerations, speeds and
    tilt.  ArduCopter's defaults are gentler (1 m/s^2 vertically, 2.5 horizontally, 30 deg of
    tilt): with them the terminal phase's corrections come late, and the first run-ins of four
    collaborative runs knocked the ball off (docs/reproduction.md)."""
    ap = uav.autopilot
    return {"WPNAV_ACCEL": round(ap.accel_xy_max_mps2 * 100.0), "WPNAV_ACCEL_Z": round(ap.accel_z_max_mps2 * 100.0),
            "PSC_JERK_XY": ap.jerk_xy_max_mps3, "ANGLE_MAX": round(ap.max_tilt_deg * 100.0),
            "WPNAV_SPEED_UP": round(ap.max_speed_z_mps * 100.0), "WPNAV_SPEED_DN": round(ap.max_speed_z_mps * 100.0),
            "ATC_ACCEL_Y_MAX": round(ap.yaw_accel_max_deg_s2 * 100.0)}


def airframe_params(uav: UavConfig, arm: ArmServoConfig, grab_rc_channel: int) -> dict[str, float]:
    """ArduCopter parameters that make it our airframe and wire our arm, switch and lidar."""
    tw = uav.airframe.thrust_to_weight
    return {
        **rate_gains(uav),
        **kinematic_limits(uav),
        "FRAME_CLASS": FRAME_CLASS_QUAD, "FRAME_TYPE": FRAME_TYPE_H,
        "MOT_PWM_MIN": PWM_MIN, "MOT_PWM_MAX": PWM_MAX, "MOT_THST_EXPO": THRUST_EXPO,
        # Hover needs 1/(thrust-to-weight) of full thrust; ArduCopter learns it from there.
        "MOT_THST_HOVER": round(1.0 / tw, 3),
        # The arm's output passes DO_SET_SERVO through (function 0: disabled, commanded directly).
        f"SERVO{arm.channel}_FUNCTION": 0,
        # No flight-mode switch: our RC input carries the grab switch, and a mode channel at rest
        # would pull the vehicle out of GUIDED.
        "FLTMODE_CH": 0, f"RC{grab_rc_channel}_OPTION": 0,
        # The downward lidar: SITL's rangefinder driver, fed from our ray cast (rng_1) from the
        # body origin, which stands its gear's height above the ground when landed (with the
        # rangefinder in use, ArduCopter's take-off altitude is above the ground it measures).
        "RNGFND1_TYPE": 100, "RNGFND1_ORIENT": 25, "RNGFND1_GNDCLR": round(gear_height(uav), 3),
    }


def for_ardupilot(scenario: Scenario) -> Scenario:
    """The scenario with its physics at ArduPilot's frame rate (the control rate must divide it)."""
    return with_changes(scenario, sim=with_changes(scenario.sim, physics_rate_hz=FRAME_RATE_HZ))


def write_params(path: Path, params: dict[str, float]) -> Path:
    path.write_text("".join(f"{k} {v:g}\n" for k, v in params.items()))
    return path


def _die_with_parent() -> None:
    """In the child before exec: on Linux, killed when the process that started it dies, so that
    a simulator killed outright leaves no autopilot holding its ports.  SIGKILL: SITL catches
    SIGTERM, and while it waits for a physics frame that will never come it never acts on it."""
    if sys.platform.startswith("linux"):
        import ctypes

        pr_set_pdeathsig = 1
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(pr_set_pdeathsig, signal.SIGKILL)


class ArducopterInstance:
    """One ``arducopter --model JSON`` process, its working folder and its ports."""

    def __init__(self, binary: Path, instance: int, sysid: int, sim_port: int, params: dict[str, float],
                 workdir: Path, speedup: float, defaults: Path | None = None) -> None:
        if not 0 <= instance <= MAX_INSTANCE:
            raise ArdupilotLinkError(f"ArduPilot instance {instance} outside 0-{MAX_INSTANCE}")
        self.instance, self.sysid, self.sim_port = instance, sysid, sim_port
        self.workdir = workdir
        workdir.mkdir(parents=True, exist_ok=True)
        ours = write_params(workdir / "aircatch.parm", params)
        if defaults is None and (binary.parent / "copter.parm").is_file():
            defaults = binary.parent / "copter.parm"
        files = ",".join(str(p) for p in (defaults, ours) if p is not None)
        cmd = [str(binary), "--model", "JSON:127.0.0.1", "--defaults", files, "-I", str(instance),
               "--sim-port-out", str(sim_port), "--sysid", str(sysid), "--home", HOME,
               "--speedup", f"{speedup:g}", "--wipe"]
        self.log_path = workdir / "arducopter.log"
        self._log = open(self.log_path, "w")
        try:
            self.proc = subprocess.Popen(cmd, cwd=workdir, stdout=self._log, stderr=subprocess.STDOUT,
                                         stdin=subprocess.DEVNULL, preexec_fn=_die_with_parent)
        except OSError as e:
            self._log.close()
            raise ArdupilotLinkError(f"cannot start {binary}: {e}") from None

    @property
    def mavlink_url(self) -> str:
        return serial0_url(self.instance)

    @property
    def rc_port(self) -> int:
        return _RC_IN_BASE + _PORT_STRIDE * self.instance

    def alive(self) -> bool:
        return self.proc.poll() is None

    def log_tail(self, n: int = 5) -> str:
        try:
            return " | ".join(self.log_path.read_text(errors="replace").strip().splitlines()[-n:])
        except OSError:
            return ""

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=_TERM_WAIT_S)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self._log.close()


class JsonLink:
    """Our end of one instance's JSON link: its servo packets in, state lines back to their sender."""

    def __init__(self, host: str, port: int) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.bind((host, port))
        except OSError as e:
            self.sock.close()
            raise ArdupilotLinkError(f"cannot listen for ArduPilot on udp {host}:{port}: {e}") from None
        self.sock.setblocking(False)
        self.peer: tuple[str, int] | None = None
        self.frame: ServoFrame | None = None
        self.pending = False          # a frame arrived that we have not stepped yet
        self.last_frame_wall = -math.inf
        self.bad_packets = 0
        self._last_line: bytes | None = None

    @property
    def started(self) -> bool:
        """ArduPilot has sent its first frame (it starts once a MAVLink client is on SERIAL0)."""
        return self.frame is not None

    def poll(self) -> None:
        """Take the newest servo packet.  A frame count that repeats is ArduPilot re-sending while
        it waits for our reply (lost on the way): answered again, not stepped."""
        while True:
            try:
                data, addr = self.sock.recvfrom(512)
            except (BlockingIOError, InterruptedError):
                return
            try:
                f = parse_servo_packet(data)
            except ArdupilotLinkError:
                self.bad_packets += 1
                continue
            if self.frame is not None and f.frame_count < self.frame.frame_count:
                raise ArdupilotLinkError("ArduPilot restarted (its frame count went back): the world "
                                         "cannot follow it")
            fresh = self.frame is None or f.frame_count > self.frame.frame_count
            self.peer, self.frame = addr, f
            self.last_frame_wall = time.monotonic()
            if fresh:
                self.pending = True
            elif not self.pending and self._last_line is not None:
                self.sock.sendto(self._last_line, addr)

    def reply(self, line: bytes) -> None:
        self._last_line = line
        self.pending = False
        if self.peer is not None:
            self.sock.sendto(line, self.peer)

    def close(self) -> None:
        self.sock.close()


@dataclass(frozen=True)
class ArdupilotOptions:
    """``aircatch sitl --autopilot ardupilot``: where the binary is, the instances' numbers (their
    ports: SERIAL0 on TCP 5760 + 10 N) and our JSON ports, the folder for their files."""

    binary: Path
    workdir: Path
    instance_base: int = 0
    sim_port_base: int = 9002
    # The RC input channel that carries our world's grab switch (the runner's grab_switch
    # rc_channel); 8 is free in ArduCopter's default RC map.
    grab_rc_channel: int = 8


@dataclass
class _Flown:
    """One of our UAVs as ArduPilot flies it."""

    uav: UavConfig
    instance: ArducopterInstance
    link: JsonLink
    origin_W: tuple[float, float, float]
    rc_next_t: float = 0.0
    range_next_t: float = 0.0
    range_m: float = math.inf


class ArdupilotWorld:
    """The world stepped by ArduPilot's frames, one instance per UAV (see the module's text)."""

    def __init__(self, world: World, uavs: list[UavConfig], opts: ArdupilotOptions, *, speedup: float,
                 arm: ArmServoConfig, host: str = "127.0.0.1") -> None:
        if abs(world.dt_physics * FRAME_RATE_HZ - 1.0) > 1e-5:
            raise ArdupilotLinkError(
                f"ArduPilot in the loop steps the world one physics step per frame at {FRAME_RATE_HZ:g} Hz; "
                f"this world's physics runs at {1.0 / world.dt_physics:g} Hz (use for_ardupilot() on the scenario)")
        last = opts.instance_base + len(uavs) - 1
        if last > MAX_INSTANCE:
            raise ArdupilotLinkError(f"instances {opts.instance_base}-{last} exceed {MAX_INSTANCE}")
        self.world, self.arm, self.grab_rc_channel = world, arm, opts.grab_rc_channel
        self.flown: list[_Flown] = []
        self._rc = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            for i, u in enumerate(uavs):
                link = JsonLink(host, opts.sim_port_base + i)
                try:
                    inst = ArducopterInstance(opts.binary, opts.instance_base + i, i + 1, opts.sim_port_base + i,
                                              airframe_params(u, arm, opts.grab_rc_channel),
                                              opts.workdir / u.name, speedup)
                except ArdupilotLinkError:
                    link.close()
                    raise
                # ArduPilot's home is where the vehicle boots: its body origin standing at its start.
                self.flown.append(_Flown(u, inst, link, boot_position(u)))
        except ArdupilotLinkError:
            self.close()
            raise
        self.frames = 0

    def describe(self) -> list[str]:
        return [f"  {f.uav.name:10s} sysid {f.instance.sysid}  ArduCopter SITL instance {f.instance.instance}  "
                f"mavlink {f.instance.mavlink_url}  (log {f.instance.log_path})" for f in self.flown]

    def waiting_for(self, timeout_s: float = 0.0) -> list[str]:
        """The UAVs whose autopilot has started and not yet sent this frame's servo outputs,
        after waiting up to ``timeout_s`` (wall) for them.  One silent for FRAME_TIMEOUT_S, or
        whose process ended, is a lost instance."""
        waiting = [f.link.sock for f in self.flown if not f.link.pending]
        if waiting and timeout_s > 0:
            select.select(waiting, [], [], timeout_s)
        now = time.monotonic()
        for f in self.flown:
            f.link.poll()
            if not f.instance.alive():
                raise ArdupilotLinkError(f"{f.uav.name}: arducopter exited ({f.instance.proc.returncode}): "
                                         f"{f.instance.log_tail()}")
            if f.link.started and not f.link.pending and now - f.link.last_frame_wall > FRAME_TIMEOUT_S:
                raise ArdupilotLinkError(f"{f.uav.name}: no frame from ArduPilot for {FRAME_TIMEOUT_S:g} s")
        return [f.uav.name for f in self.flown if f.link.started and not f.link.pending]

    def not_started(self) -> list[str]:
        """The UAVs whose autopilot waits for its first MAVLink client."""
        return [f.uav.name for f in self.flown if not f.link.started]

    def step(self) -> None:
        """One physics step on the started instances' outputs; call when :meth:`waiting_for` is
        empty.  An instance that starts later begins at the world's time."""
        w = self.world
        for f in self.flown:
            frame = f.link.frame
            if frame is None:
                continue  # not started: on the ground, motors off
            w.set_rotor_thrusts(f.uav.name, rotor_thrusts(frame, f.uav.airframe))
            if f.uav.manipulator is not None:
                pwm = servo_pwm(frame, self.arm.channel)
                if pwm:
                    w.set_arm_extension(f.uav.name, self.arm.extension_m(pwm, f.uav.manipulator.stroke_m))
        w.step_physics()
        self.frames += 1
        t = w.t
        for f in self.flown:
            if not f.link.started:
                continue
            f.link.reply(state_line(self._state(f, t), f.origin_W))
            if t >= f.rc_next_t:
                f.rc_next_t = t + RC_PERIOD_S
                self._send_rc(f)

    def _state(self, f: _Flown, t: float) -> PhysicsState:
        w, name = self.world, f.uav.name
        if t >= f.range_next_t:
            f.range_next_t = t + RANGE_PERIOD_S
            f.range_m = w.lidar_range(name)
        s = w.body_state(name)
        return PhysicsState(t, s.p, s.v, s.R, s.omega, w.specific_force(name), f.range_m)

    def _send_rc(self, f: _Flown) -> None:
        ch = [*_RC_NEUTRAL] + [_RC_LOW] * (RC_CHANNELS - len(_RC_NEUTRAL))
        if f.uav.manipulator is not None and self.world.grab_switch(f.uav.name):
            ch[self.grab_rc_channel - 1] = _RC_HIGH
        try:
            self._rc.sendto(struct.pack(f"<{RC_CHANNELS}H", *ch), ("127.0.0.1", f.instance.rc_port))
        except OSError as e:
            log.debug("RC input to %s failed: %s", f.uav.name, e)

    def close(self) -> None:
        for f in self.flown:
            f.instance.close()
            f.link.close()
        self._rc.close()

