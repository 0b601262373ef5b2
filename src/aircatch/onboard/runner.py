"""`aircatch fly`: one agent (grabber or tracker) in real time on an onboard computer.

Cameras (V4L2, a video file, or the simulator's feed) through the image pipeline, the vehicle
over MAVLink behind the safety layer, the other UAVs over authenticated UDP, the agent of
:mod:`aircatch.mission` unchanged.  ``--dry-run`` swaps the vehicle for one that records and
prints what would be sent, and the network for a local bus.
"""

from __future__ import annotations

import logging
import math
import signal
import sys
import threading
import time
from dataclasses import asdict, dataclass, field
from typing import TextIO

import numpy as np

from aircatch.config import load_scenario
from aircatch.config.loader import with_changes
from aircatch.config.airframe_geometry import boot_position
from aircatch.config.randomize import draw_trial
from aircatch.config.models import CommsConfig, Role, Scenario, UavConfig
from aircatch.errors import AircatchError, ScenarioError
from aircatch.mission.agent import Agent, TargetKnowledge
from aircatch.mission.comms import MessageBus
from aircatch.mission.grabber import GrabberAgent, GrabberOutcome, GrabberState
from aircatch.mission.tracker import TrackerAgent, TrackerState
from aircatch.mission.udp_comms import PeerStatus, UdpBus, parse_address
from aircatch.onboard.cameras import OnboardBallCamera, Undistorter, ideal_intrinsics, open_source
from aircatch.onboard.dry_run import DryRunVehicle
from aircatch.sensors.camera_pose import ArmEstimate, CameraMountModel
from aircatch.vehicle.clock import ManualClock, ScaledClock
from aircatch.vehicle.interface import FlightMode
from aircatch.vehicle.mavlink_config import FlyConfig
from aircatch.vehicle.safety import SafetyState, SafeVehicle

log = logging.getLogger("aircatch.fly")

# A loop iteration this late (wall s) means the process was stalled, not merely busy: 25
# iterations of the 50 Hz loop, where a frame's decoding and a guidance step take a few.
_STALL_WALL_S = 0.5
# After a stall, the MAVLink reader's backlog (a few seconds of 50 Hz telemetry) drains in
# milliseconds; this much wall time covers a loaded computer.
_STALL_SETTLE_WALL_S = 0.2
# The mission's last status goes out this many times: one lost datagram would otherwise leave
# a peer still flying to take this UAV's end for a lost link, hold and land where it is.
_FINAL_STATUS_REPEATS = 3


@dataclass
class FlyResult:
    """What one onboard run reports."""

    uav: str
    role: str
    dry_run: bool
    ok: bool
    outcome: str
    mission_state: str
    duration_s: float
    wall_s: float
    mission_log: list[tuple[float, str]]
    safety_events: list[tuple[float, str]]
    comms: dict[str, int]
    commands: dict[str, int] = field(default_factory=dict)
    frames: dict[str, int] = field(default_factory=dict)
    error: str | None = None

    def to_dict(self) -> dict:
        d = asdict(self)
        d["mission_log"] = [(round(t, 3), s) for t, s in self.mission_log]
        d["safety_events"] = [(round(t, 3), s) for t, s in self.safety_events]
        return d


def pick_uav(sc: Scenario, role: Role, name: str | None) -> UavConfig:
    """The scenario UAV this computer flies."""
    if name is not None:
        for u in sc.uavs:
            if u.name == name:
                if u.role != role:
                    raise ScenarioError(f"UAV {name!r} of scenario {sc.name!r} is a {u.role.value}, not a {role.value}")
                return u
        raise ScenarioError(f"scenario {sc.name!r} has no UAV {name!r}; it has {[u.name for u in sc.uavs]}")
    for u in sc.uavs:
        if u.role == role:
            return u
    raise ScenarioError(f"scenario {sc.name!r} has no {role.value}")


def parse_camera_args(args: list[str], uav: UavConfig, cfg: FlyConfig) -> dict[str, str]:
    """Camera name -> source, from ``--camera [NAME=]SOURCE`` and the config.  A bare source goes
    to the UAV's first camera, a ``sitl:`` feed to all of them."""
    names = [c.name for c in uav.cameras]
    out = {n: c.source for n, c in cfg.cameras.items() if c.source is not None}
    for n in out:
        if n not in names:
            raise ScenarioError(f"cameras.{n}: UAV {uav.name} has cameras {names}")
    for a in args:
        name, sep, src = a.partition("=")
        if sep and not name.startswith(("sitl", "/")):
            if name not in names:
                raise ScenarioError(f"--camera {a}: UAV {uav.name} has cameras {names}")
            out[name] = src
        elif a.startswith("sitl:"):
            for n in names:
                out.setdefault(n, a)
        else:
            if not names:
                raise ScenarioError(f"UAV {uav.name} has no camera")
            out[names[0]] = a
    return out


class _LazyDroneDetector:
    """The drone detector, loaded at the first frame that needs it (a simulator feed of
    detections never does)."""

    def __init__(self) -> None:
        self._det = None

    def detect(self, image, t=None):
        if self._det is None:
            from aircatch.perception.drone_detector import DroneDetector

            try:
                self._det = DroneDetector()
            except AircatchError as e:
                raise AircatchError(f"drone detector: {e} (set drone_detector: false to fly without it)") from None
        return self._det.detect(image, t)


class OnboardRunner:
    """Builds and runs one UAV's onboard stack (see the module's description)."""

    def __init__(self, cfg: FlyConfig, role: Role, *, connect: str | None = None, cameras: list[str] = (),
                 dry_run: bool = False, out: TextIO | None = None, scenario: Scenario | None = None) -> None:
        self.cfg = cfg
        self.role = role
        self.dry_run = dry_run
        self.out = out if out is not None else sys.stdout
        # A scenario with a `randomize:` section is the trial of its seed, as the simulator draws
        # it: the UAVs' starts (and so the EKF origins) are the drawn ones.
        if scenario is None:
            loaded = load_scenario(cfg.scenario)
            scenario = draw_trial(loaded, loaded.seed)[0]
        self.sc = scenario
        cfg.check_scenario(self.sc)
        self.uav = pick_uav(self.sc, role, cfg.uav)
        self.camera_specs = parse_camera_args(list(cameras), self.uav, cfg)
        if not self.camera_specs:
            raise ScenarioError(f"no camera source for {self.uav.name}: give --camera")
        self.connect_url = connect
        self._abort = threading.Event()
        self._abort_reason = ""
        self._closers: list = []
        self.agent: Agent | None = None
        self._tick_error: str | None = None

    # --------------------------------------------------------------------------- building
    def _clock(self):
        files = all(not (s.startswith("sitl:") or s.isdigit() or s.startswith("/dev/"))
                    for s in self.camera_specs.values())
        if self.dry_run and files:
            return ManualClock()  # a video file in a dry run: as fast as it decodes, frame-exact
        return ScaledClock(self.cfg.time_scale)

    def _vehicle(self, clock):
        u, cfg = self.uav, self.cfg
        if self.dry_run:
            dr = cfg.dry_run
            p = np.array(dr.position_m if dr.position_m is not None else
                         (u.start_m[0], u.start_m[1], u.start_m[2] + u.hold_altitude_m), float)
            return DryRunVehicle(u.name, p, math.radians(dr.yaw_deg if dr.position_m is not None else u.start_yaw_deg),
                                 clock, self.out, label=self._state_label, has_arm=u.manipulator is not None)
        from aircatch.vehicle.mavlink_vehicle import MavlinkVehicle

        mcfg = cfg.mavlink if self.connect_url is None else with_changes(cfg.mavlink, url=self.connect_url)
        origin = mcfg.local_origin_W_m if mcfg.local_origin_W_m is not None else boot_position(u)
        has_arm = u.manipulator is not None
        v = MavlinkVehicle(u.name, mcfg, origin, arm=cfg.arm_servo if has_arm else None,
                           stroke_m=u.manipulator.stroke_m if has_arm else None,
                           grab=cfg.grab_switch if has_arm else None, clock=clock)
        self._closers.append(v.close)
        v.connect()
        deadline = time.monotonic() + mcfg.position_timeout_s
        while not v.has_state():
            if self._abort.is_set():
                raise AircatchError(f"{u.name}: aborted before the autopilot had a position")
            if time.monotonic() > deadline:
                raise AircatchError(f"{u.name}: no position and attitude from the autopilot within "
                                    f"{mcfg.position_timeout_s:g} s; is LOCAL_POSITION_NED streamed (EKF origin set)?")
            time.sleep(0.05)
        return v

    def _bus(self):
        c = self.cfg.comms
        if self.dry_run or (not c.peers and c.key is None and c.key_file is None):
            if not self.dry_run:
                log.warning("%s: no peers and no comms key: flying alone; `aircatch abort` cannot "
                            "reach this UAV (SIGINT or the pilot's mode switch can)", self.uav.name)
            return MessageBus(CommsConfig(latency_s=0.0, latency_jitter_s=0.0, drop_rate=0.0),
                              np.random.default_rng(0))
        bus = UdpBus(parse_address(c.bind), [parse_address(p) for p in c.peers], c.identity(self.uav.name),
                     c.keyring(), max_age_s=c.max_age_s, max_rate_hz=c.max_rate_hz)
        self._closers.append(bus.close)
        return bus

    def _cameras(self, clock, vehicle) -> dict[str, OnboardBallCamera]:
        u = self.uav
        from aircatch.perception.cascade import BallCascade, CascadeParams

        drone = _LazyDroneDetector() if self.cfg.drone_detector else None
        receivers: dict = {}
        cams = {}
        self._arm_est = None
        if u.manipulator is not None:
            self._arm_est = ArmEstimate(u.manipulator.speed_mps, u.manipulator.stroke_m)
        ext = (lambda: self._arm_est.value) if self._arm_est is not None else (lambda: 0.0)
        for c in u.cameras:
            spec = self.camera_specs.get(c.name)
            if spec is None:
                log.warning("%s: camera %s has no source; the agent flies without it", u.name, c.name)
                continue
            ccfg = self.cfg.cameras.get(c.name)
            cal = ccfg.calibration if ccfg is not None else None
            src = open_source(spec, c, clock, receivers, cal)
            self._closers.append(src.close)
            und = Undistorter(cal) if cal is not None else None
            K = und.K if und is not None else ideal_intrinsics(c)
            latency = 0.0 if spec.startswith("sitl:") else (ccfg.latency_s if ccfg is not None else 0.06)
            # A lone ball is checked against the drone detector too (perception/hanging.py).
            cascade = BallCascade(drone_detector=drone, params=CascadeParams(verify_single=True))
            cams[c.name] = OnboardBallCamera(c.name, src, K, CameraMountModel(c, u.manipulator), vehicle,
                                             ext, cascade, und, latency_s=latency)
        for rx in receivers.values():
            self._closers.append(rx.close)
        return cams

    def _state_label(self) -> str:
        a = self.agent
        return "" if a is None or a.state is None else a.state.value

    def _target_position(self):
        a = self.agent
        if a is None:
            return None
        w = a.perception.world
        t = self._now
        if not w.initialised or w.age(t) > 3.0:
            return None
        p, _, _ = w.estimate(t)
        k = a.know
        return p + np.array([0.0, 0.0, k.rod_length_m + k.ball_diameter_m / 2])

    def request_abort(self, reason: str) -> None:
        """Abort (land or RTL, then exit); a second request exits at once."""
        if self._abort.is_set() and reason in ("SIGINT", "SIGTERM"):
            raise KeyboardInterrupt
        self._abort_reason = reason
        self._abort.set()

    # ------------------------------------------------------------------------------ running
    def run(self) -> FlyResult:
        wall0 = time.monotonic()
        clock = self._clock()
        self._now = clock()
        old = {}
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                old[sig] = signal.signal(sig, lambda s, f: self.request_abort(signal.Signals(s).name))
        error = None
        try:
            # The comms first: a missing key must stop the run before the autopilot link opens.
            bus = self._bus()
            vehicle = self._vehicle(clock)
            cams = self._cameras(clock, vehicle)
            fence = self.cfg.safety.fence(self.sc.arena)
            safe = SafeVehicle(vehicle, self.cfg.safety, *fence, target_position=self._target_position,
                               abort_action=self.cfg.abort_action)
            self.safe, self.vehicle, self.bus, self.cams = safe, vehicle, bus, cams
            self.agent = self._agent(safe, cams, bus)
            if not self.dry_run:
                self._preflight(clock)
            self._loop(clock)
            error = self._tick_error
        except AircatchError as e:
            error = str(e)
            log.error("%s", e)
        except Exception as e:  # noqa: BLE001 - a bug must still end in the hand-over and an error
            error = f"{type(e).__name__}: {e}"
            log.exception("%s: the runner failed", self.uav.name)
        finally:
            self._hand_over()
            for sig, h in old.items():
                signal.signal(sig, h)
            for c in reversed(self._closers):
                try:
                    c()
                except Exception as e:  # noqa: BLE001 - closing must go on
                    log.debug("close failed: %s", e)
        return self._result(clock, time.monotonic() - wall0, error)

    def _hand_over(self) -> None:
        """Whatever ends the run (the mission, an error, a time-out, a lost link), a vehicle still
        armed in the air is not left in GUIDED with nothing commanding it: it goes to the
        autopilot's LAND (or RTL), confirmed by its heartbeat.  Not after a pilot took over."""
        v, safe = getattr(self, "vehicle", None), getattr(self, "safe", None)
        if self.dry_run or v is None or not hasattr(v, "hand_over"):
            return
        if safe is not None and safe.safety_state == SafetyState.PILOT:
            return
        if v.mode() in (FlightMode.LANDED, FlightMode.DISARMED):
            return
        if safe is not None:
            safe.retract_arm()
        log.warning("%s: the run ends with the vehicle in the air: handing it to %s", self.uav.name,
                    self.cfg.abort_action.upper())
        v.hand_over(self.cfg.abort_action)

    def _agent(self, vehicle, cams, bus) -> Agent:
        sc, u = self.sc, self.uav
        know = TargetKnowledge.from_scenario(sc)
        common = (u, vehicle, cams, bus, know, sc.sim.guidance_rate_hz)
        if self.role == Role.GRABBER:
            # The fly config's prior, else the scenario's (as the simulation flies it), else the
            # centre of the target's pattern at the ball's height.
            guess = self.cfg.initial_guess_m
            if guess is None:
                guess = u.grabber.initial_guess_m
            if guess is None:
                guess = np.array(sc.target.pattern.center_m) - np.array([0.0, 0.0, know.rod_length_m])
            has_tracker = any(x.role == Role.TRACKER for x in sc.uavs)
            return GrabberAgent(*common, initial_guess_W=np.asarray(guess, float),
                                wait_for_report=has_tracker and not self.dry_run)
        return TrackerAgent(*common, arena_size=(sc.arena.size_x, sc.arena.size_y))

    def _preflight(self, clock) -> None:
        """Wait until every camera has delivered a frame (and the vehicle a state): an agent
        must not take off blind."""
        pending = set(self.cams)
        deadline = time.monotonic() + self.cfg.preflight_timeout_s
        while pending:
            if self._abort.is_set():
                raise AircatchError(f"{self.uav.name}: aborted before take-off")
            for n in sorted(pending):
                if self.cams[n].observe(clock()) is not None:
                    pending.discard(n)
            if time.monotonic() > deadline:
                raise AircatchError(f"{self.uav.name}: no frame from camera(s) {', '.join(sorted(pending))} "
                                    f"within {self.cfg.preflight_timeout_s:g} s")
            time.sleep(0.01)
        log.info("%s: pre-flight checks passed: autopilot link, %d camera(s)", self.uav.name, len(self.cams))

    def _loop(self, clock) -> None:
        cfg, agent, safe, vehicle, bus = self.cfg, self.agent, self.safe, self.vehicle, self.bus
        dt = 1.0 / cfg.loop_rate_hz
        limit = cfg.max_duration_s or self.sc.sim.duration_s + 60.0
        mav = getattr(vehicle, "link_age", None) is not None
        watch_comms = not self.dry_run and bool(cfg.comms.peers)
        next_status = 0.0
        t_start = clock()
        ended_at = None
        aborted_at = None
        cams_ended = False
        n_log = 0
        next_t = t_start
        wall_prev = None
        while True:
            t = clock()
            wall = time.monotonic()
            if not self.dry_run and wall_prev is not None and wall - wall_prev > _STALL_WALL_S:
                # The process was stopped (a debugger, an overloaded computer, kill -STOP): the
                # telemetry queued meanwhile describes the past, and commanding from it jolts the
                # vehicle and reads as a lost link.  Let the reader catch up, then look again.
                log.warning("%s: the runner stalled for %.1f s: re-reading the vehicle's state before "
                            "commanding", self.uav.name, wall - wall_prev)
                time.sleep(_STALL_SETTLE_WALL_S)
                wall_prev, next_t = time.monotonic(), clock()
                continue
            wall_prev = wall
            self._now = t
            if self._abort.is_set() and safe.safety_state != SafetyState.ABORTED:
                safe.abort(t, self._abort_reason or "abort")
            aborts = getattr(bus, "aborts", None)
            if aborts and safe.safety_state != SafetyState.ABORTED:
                safe.abort(t, f"operator abort from {aborts[-1].sender}: {aborts[-1].reason}")
            if aborts:
                # `aircatch abort` repeats the abort until every UAV has answered it.
                bus.acknowledge(t, safe.safety_state.value)
            cam_t = [c.last_frame_t for c in self.cams.values()]
            camera_age = (t - min(cam_t)) if cam_t and all(math.isfinite(x) for x in cam_t) else \
                (t - t_start if cam_t else None)
            # Lost comms counts once the other UAVs have been heard from, and no longer once
            # all of them have said they flew and are down (a landed peer's runner ends).
            comms_watched = watch_comms and math.isfinite(bus.last_rx_t) and not bus.uav_peers_landed()
            safe.supervise(t, camera_age=None if self.dry_run else camera_age,
                           comms_age=(t - bus.last_rx_t) if comms_watched else None,
                           link_age=vehicle.link_age() if mav else None,
                           pilot_override=bool(getattr(vehicle, "pilot_override", False)))
            err = getattr(vehicle, "error", None)
            if err is not None:
                raise err
            if self._tick_error is None:
                try:
                    self._mission_tick(t)
                except Exception as e:  # noqa: BLE001 - see _mission_failed
                    self._mission_failed(t, e)
            while n_log < len(agent.log):
                lt, text = agent.log[n_log]
                n_log += 1
                log.info("%s: mission %.2f s: %s", self.uav.name, lt, text)
            landed = vehicle.mode() in (FlightMode.LANDED, FlightMode.DISARMED)
            if not self.dry_run and (t >= next_status or agent.done):
                next_status = t + 1.0
                # The last one, sent as the mission ends, tells the peers this UAV is down, so
                # that its silence afterwards is not a lost link to them; sent more than once
                # as a datagram may be lost.
                for _ in range(_FINAL_STATUS_REPEATS if agent.done else 1):
                    bus.send(t, self.uav.name, PeerStatus(t, self.uav.name, self._state_label(), not landed))
            if agent.done:
                break
            if safe.safety_state in (SafetyState.LANDING, SafetyState.ABORTED, SafetyState.PILOT):
                if aborted_at is None:
                    aborted_at = t
                if landed or safe.safety_state == SafetyState.PILOT:
                    break
                link_lost = mav and cfg.safety.link_timeout_s is not None and \
                    vehicle.link_age() > 2 * cfg.safety.link_timeout_s
                if link_lost or t - aborted_at > 120.0:
                    log.error("%s: not landed %.0f s after the abort%s; exiting (the autopilot's own "
                              "failsafes take over)", self.uav.name, t - aborted_at,
                              " and the autopilot link is lost" if link_lost else "")
                    break
            if self.cams and all(c.ended for c in self.cams.values()):
                if self.dry_run:
                    log.info("%s: camera sources ended", self.uav.name)
                    break
                if not cams_ended:
                    cams_ended = True
                    # In the air, a feed that ends is a lost camera: the failsafe holds, then lands.
                    log.warning("%s: camera sources ended: a lost camera to the failsafe", self.uav.name)
            if t - t_start > limit:
                if ended_at is None:
                    ended_at = t
                    log.warning("%s: time limit %.0f s reached: landing", self.uav.name, limit)
                    safe.abort(t, "time limit")
                if landed or t - ended_at > 60.0:
                    break
            next_t += dt
            wait = next_t - clock()
            if wait > 0:
                clock.sleep(wait)
            else:
                next_t = clock()

    def _mission_tick(self, t: float) -> None:
        if self._arm_est is not None:
            self._arm_est.update(t, getattr(self.vehicle, "arm_extension_commanded", 0.0))
        try:
            self.agent.tick(t)
        except AircatchError as e:
            if "received yet" not in str(e):
                raise

    def _mission_failed(self, t: float, e: Exception) -> None:
        """Whatever the mission's tick raises (a bug, an input nothing foresaw) must not drop the
        vehicle or leave it commanding nothing: the traceback is logged, the mission is no longer
        ticked, and the safety layer lands (or returns) while the loop keeps supervising; the run
        then ends in error, so `aircatch fly` exits non-zero."""
        self._tick_error = f"the mission failed at {t:.2f} s: {type(e).__name__}: {e}"
        log.error("%s: %s; aborting", self.uav.name, self._tick_error, exc_info=e)
        self.safe.abort(t, f"internal error: {type(e).__name__}")

    def _result(self, clock, wall: float, error: str | None) -> FlyResult:
        a = self.agent
        state = "" if a is None or a.state is None else a.state.value
        if self.role == Role.GRABBER:
            outcome = a.outcome.value if a is not None and a.outcome is not None else "none"
            ok = a is not None and a.outcome == GrabberOutcome.CAPTURED and a.state == GrabberState.DONE
        else:
            outcome = "done" if a is not None and a.state == TrackerState.DONE else "not_done"
            ok = a is not None and a.state == TrackerState.DONE
        if self.dry_run:
            ok = error is None
            outcome = "dry_run"
        bus = getattr(self, "bus", None)
        comms = asdict(bus.stats) if bus is not None else {}
        cmds: dict[str, int] = {}
        v = getattr(self, "vehicle", None)
        if isinstance(v, DryRunVehicle):
            for c in v.commands:
                cmds[c.kind] = cmds.get(c.kind, 0) + 1
        elif v is not None and hasattr(v, "sent"):
            cmds = dict(v.sent)
        safe = getattr(self, "safe", None)
        return FlyResult(self.uav.name, self.role.value, self.dry_run, ok and error is None, outcome, state,
                         clock(), wall, list(a.log) if a is not None else [],
                         list(safe.events) if safe is not None else [], comms, cmds,
                         {n: c.n_frames for n, c in getattr(self, "cams", {}).items()}, error)
