"""`aircatch sitl`: the simulated world in real time (or scaled), each of our UAVs a MAVLink
endpoint that answers like ArduCopter, so the onboard software (``aircatch fly``), MAVProxy or a
ground station can fly it.

With the simulated autopilot (the default), each UAV i of the scenario is a
:class:`aircatch.vehicle.copter_endpoint.CopterEndpoint` on UDP ``host:base_port + i`` with
system id ``i + 1``.  With ArduPilot in the loop, each grabber and tracker is flown by its own
``arducopter`` SITL process through ArduPilot's JSON physics interface
(:mod:`aircatch.experiments.ardupilot_sitl`), on its SERIAL0 TCP port; the world steps in
lock-step with them, and idle UAVs stay on the ground.

Cameras: UDP ``host:camera_base_port + i`` streams the UAV's cameras (see
:mod:`aircatch.onboard.camera_feed`): detections of the fast camera model (``model``), or rendered
JPEG frames (``render``) for the onboard image pipeline.
"""

from __future__ import annotations

import json
import logging
import math
import sys
import time
from dataclasses import dataclass

import numpy as np

from aircatch.config.models import Role, Scenario
from aircatch.errors import AircatchError
from aircatch.experiments.ardupilot_sitl import ArdupilotOptions, ArdupilotWorld, for_ardupilot
from aircatch.experiments.referee import Referee
from aircatch.experiments.simulation import Simulation
from aircatch.vehicle.copter_endpoint import CLIENT_TIMEOUT_S, CopterEndpoint, SitlError, SitlOptions, open_udp

log = logging.getLogger("aircatch.sitl")

# UAV i's camera feed is on udp BASE + 100 + i unless given its own base port.
CAMERA_PORT_OFFSET = 100


class CameraFeed:
    """One UAV's cameras streamed to whoever subscribes to ``port``."""

    def __init__(self, sim: Simulation, uav, port: int, opts: SitlOptions, rig, rng: np.random.Generator) -> None:
        self.name = uav.name
        self.port = port
        self.mode = opts.camera_mode
        self.sock = open_udp(opts.host, port)
        self.clients: dict[tuple[str, int], float] = {}
        rate = sim.scenario.sim.camera_rate_hz
        self.cams = []
        # The feed carries detections only: the receiving runner poses them from its own
        # estimate, as these poses would.
        poses = sim.vehicles[uav.name].camera_poses()
        for c in uav.cameras:
            if self.mode == "render":
                self.cams.append(_RenderOnly(rig, c.name, rate))
            else:
                from aircatch.sensors.camera_kind import camera_kind
                from aircatch.sensors.camera_model import ModelBallCamera

                self.cams.append(ModelBallCamera(sim.world, rig, c.name, rate, None, rng, poses[c.name],
                                                 kind=camera_kind(sim.scenario, c.name)))
        self.sent = 0
        self.too_big = 0

    def update(self, t: float) -> None:
        from aircatch.onboard.camera_feed import encode_frame

        while True:
            try:
                _, addr = self.sock.recvfrom(256)
            except (BlockingIOError, InterruptedError, OSError):
                break
            self.clients[addr] = time.monotonic()
        now = time.monotonic()
        for a in [a for a, s in self.clients.items() if now - s > CLIENT_TIMEOUT_S]:
            del self.clients[a]
        if not self.clients:
            return
        for cam in self.cams:
            obs = cam.observe(t)
            if obs is None:
                continue
            data = encode_frame(obs, with_image=self.mode == "render")
            if data is None:
                self.too_big += 1
                continue
            for a in self.clients:
                try:
                    self.sock.sendto(data, a)
                    self.sent += 1
                except OSError:
                    pass

    def close(self) -> None:
        self.sock.close()


class _RenderOnly:
    """Rendered frames at the camera rate, without the onboard pipeline (the receiver runs it)."""

    def __init__(self, rig, name: str, rate_hz: float) -> None:
        self.rig, self.name, self.rate_hz = rig, name, rate_hz
        self._k_next = 0

    def observe(self, t: float):
        from aircatch.messages import CameraObservation

        if t + 1e-9 < self._k_next / self.rate_hz:
            return None
        self._k_next = int(math.floor(t * self.rate_hz + 1e-6)) + 1
        f = self.rig.render(self.name)
        return CameraObservation(t=t, camera=self.name, detections=(), intrinsics=f.intrinsics,
                                 R_WC=f.R_WC, p_W=f.p_W, image=f.image)


@dataclass
class SitlResult:
    scenario: str
    duration_s: float
    wall_s: float
    real_time_factor: float
    ball_attached: bool
    ball_in_basket: dict[str, bool]
    events: list
    final_positions_m: dict[str, list[float]]
    received: dict[str, dict[str, int]]

    def to_dict(self) -> dict:
        return {"scenario": self.scenario, "duration_s": round(self.duration_s, 3), "wall_s": round(self.wall_s, 3),
                "real_time_factor": round(self.real_time_factor, 3), "ball_attached": self.ball_attached,
                "ball_in_basket": self.ball_in_basket, "events": [e.to_dict() for e in self.events],
                "final_positions_m": self.final_positions_m, "received": self.received}


class SitlServer:
    """The world plus one :class:`CopterEndpoint` (and :class:`CameraFeed`) per UAV."""

    def __init__(self, scenario: Scenario, opts: SitlOptions, seed: int | None = None,
                 ardupilot: ArdupilotOptions | None = None) -> None:
        if not opts.speedup > 0:
            raise SitlError(f"--speedup must be positive, got {opts.speedup}")
        if opts.camera_mode not in ("model", "render", "none"):
            raise SitlError(f"camera mode must be model, render or none, got {opts.camera_mode!r}")
        if ardupilot is not None:
            scenario = for_ardupilot(scenario)
        self.scenario = scenario
        self.opts = opts
        self.sim = Simulation(scenario, seed=seed)
        # Judges the world as in a mission run; here it only reports, the run goes on.
        self.referee = Referee(self.sim.world, scenario.referee)
        self.endpoints: list[CopterEndpoint] = []
        self.ardupilot: ArdupilotWorld | None = None
        self.feeds: list[CameraFeed] = []
        self.rig = None
        cam_base = opts.camera_base_port if opts.camera_base_port is not None else \
            opts.base_port + CAMERA_PORT_OFFSET
        streams = np.random.SeedSequence([self.sim.seed, 7]).spawn(len(scenario.uavs))
        try:
            if ardupilot is not None:
                flown = [u for u in self.sim.scenario.uavs if u.role != Role.IDLE]
                self.ardupilot = ArdupilotWorld(self.sim.world, flown, ardupilot, speedup=opts.speedup,
                                                arm=opts.arm_servo, host=opts.host)
            for i, u in enumerate(scenario.uavs):
                if ardupilot is None:
                    self.endpoints.append(CopterEndpoint(self.sim, self.sim.vehicles[u.name], i + 1, opts,
                                                         opts.base_port + i))
                if opts.camera_mode != "none" and u.cameras:
                    if self.rig is None:
                        from aircatch.world.cameras import CameraRig

                        self.rig = CameraRig(self.sim.world)
                    self.feeds.append(CameraFeed(self.sim, u, cam_base + i, opts, self.rig,
                                                 np.random.default_rng(streams[i])))
        except AircatchError:
            self.close()
            raise
        self._n_events = 0
        self._n_verdicts = 0
        self._modes = {n: None for n in self.sim.vehicles}
        self._upset = {n: False for n in self.sim.vehicles}
        self.stopped = False

    def describe(self) -> str:
        lines = [f"aircatch sitl: scenario {self.scenario.name}, speed-up {self.opts.speedup:g}x"
                 + (", ArduPilot in the loop" if self.ardupilot is not None else "")]
        feeds = {f.name: f for f in self.feeds}
        if self.ardupilot is not None:
            lines += self.ardupilot.describe()
            lines += [f"  {n:10s} cameras sitl:{self.opts.host}:{f.port}" for n, f in feeds.items()]
            return "\n".join(lines)
        for ep in self.endpoints:
            f = feeds.get(ep.name)
            lines.append(f"  {ep.name:10s} sysid {ep.sysid}  mavlink udp {self.opts.host}:{ep.port}"
                         + (f"  cameras sitl:{self.opts.host}:{f.port}" if f else ""))
        return "\n".join(lines)

    def _roles_connected(self) -> bool:
        return all(ep.clients for ep, u in zip(self.endpoints, self.scenario.uavs) if u.role != Role.IDLE)

    def run(self, duration_s: float, progress=None) -> SitlResult:
        """Run until ``duration_s`` of simulated time (or :attr:`stopped` is set)."""
        if self.ardupilot is not None:
            return self._run_lockstep(duration_s, progress)
        sim = self.sim
        speed = self.opts.speedup
        wall0 = time.monotonic()
        waiting = self.opts.wait_clients
        sim_wall0 = wall0
        t_sched0 = 0.0
        last_warn = -math.inf
        try:
            while sim.t < duration_s - 1e-9 and not self.stopped:
                for ep in self.endpoints:
                    ep.poll()
                now = time.monotonic()
                if waiting:
                    if self._roles_connected():
                        waiting = False
                        sim_wall0 = now
                        t_sched0 = (now - wall0) * speed
                        log.info("all UAVs have a client: simulation starts")
                    else:
                        for ep in self.endpoints:
                            ep.telemetry((now - wall0) * speed)
                        time.sleep(0.01)
                        continue
                sim.step()
                self.referee.observe()
                t = sim.t
                for ep in self.endpoints:
                    ep.update(t)
                    ep.telemetry(t_sched0 + t)
                for f in self.feeds:
                    f.update(t)
                self._report_events(progress)
                self._watch(t)
                lag = (time.monotonic() - sim_wall0) - t / speed
                if lag < 0:
                    time.sleep(-lag)
                elif lag > 1.0 and time.monotonic() - last_warn > 10.0:
                    last_warn = time.monotonic()
                    log.warning("simulation is %.1f s behind real time x%g", lag, speed)
        finally:
            wall = time.monotonic() - wall0
        return self.result(wall)

    def _run_lockstep(self, duration_s: float, progress) -> SitlResult:
        """The world at ArduPilot's frames: it waits for the first instance to start (a MAVLink
        client on its SERIAL0; with ``wait_clients``, for all of them), then steps whenever every
        started instance has sent its outputs, no faster than ``speedup``."""
        apw, w, speed = self.ardupilot, self.sim.world, self.opts.speedup
        wall0 = time.monotonic()
        sim_wall0, t0 = None, 0.0
        last_warn = -math.inf
        try:
            while w.t < duration_s - 1e-9 and not self.stopped:
                waiting = apw.waiting_for(0.05)
                idle = apw.not_started()
                if sim_wall0 is None:
                    if len(idle) == len(apw.flown) or (self.opts.wait_clients and idle):
                        continue
                    sim_wall0, t0 = time.monotonic(), w.t
                    log.info("ArduPilot has started: the simulation runs%s",
                             f" (waiting for {', '.join(idle)})" if idle else "")
                if waiting:
                    continue
                apw.step()
                t = w.t
                if apw.frames % w.substeps == 0:
                    self.referee.observe()
                    for f in self.feeds:
                        f.update(t)
                    self._report_events(progress)
                lag = (time.monotonic() - sim_wall0) - (t - t0) / speed
                if lag < 0:
                    time.sleep(-lag)
                elif lag > 1.0 and time.monotonic() - last_warn > 10.0:
                    last_warn = time.monotonic()
                    log.warning("simulation is %.1f s behind real time x%g: ArduPilot in the loop is slower "
                                "than that here", lag, speed)
        finally:
            wall = time.monotonic() - wall0
        return self.result(wall)

    def _watch(self, t: float) -> None:
        """Log autopilot mode changes and upsets (tilt beyond 60 degrees)."""
        for n, v in self.sim.vehicles.items():
            m = v.mode()
            if m != self._modes[n]:
                log.info("%s: autopilot %s at %.2f s", n, m.value, t)
                self._modes[n] = m
            R22 = 1.0 - 2.0 * (v.state().q_WB[1] ** 2 + v.state().q_WB[2] ** 2)
            upset = R22 < 0.5
            if upset and not self._upset[n]:
                st = self.sim.world.body_state(n)
                log.warning("%s: upset at %.2f s: tilt %.0f deg, %.1f m up, autopilot %s", n, t,
                            math.degrees(math.acos(max(-1.0, min(1.0, R22)))), st.p[2], m.value)
            self._upset[n] = upset

    def _report_events(self, progress) -> None:
        new = self.sim.world.events[self._n_events:] + self.referee.verdicts[self._n_verdicts:]
        self._n_events = len(self.sim.world.events)
        self._n_verdicts = len(self.referee.verdicts)
        if progress is not None:
            for e in sorted(new, key=lambda e: e.t):
                progress(f"{e.t:8.2f} s  {e.kind.value:18s} {e.subject} {e.detail}")

    def result(self, wall_s: float) -> SitlResult:
        w = self.sim.world
        in_basket = {}
        for u in self.scenario.uavs:
            if u.manipulator is not None:
                in_basket[u.name] = w.ball_in_basket(u.name)
        pos = {n: [round(float(x), 3) for x in w.body_state(n).p] for n in w.uav_names}
        return SitlResult(self.scenario.name, self.sim.t, wall_s, self.sim.t / wall_s if wall_s > 0 else 0.0,
                          bool(w.ball_attached), in_basket,
                          sorted(w.events + self.referee.verdicts, key=lambda e: e.t), pos,
                          {ep.name: dict(ep.received) for ep in self.endpoints})

    def close(self) -> None:
        if self.ardupilot is not None:
            self.ardupilot.close()
        for ep in self.endpoints:
            ep.close()
        for f in self.feeds:
            f.close()
        if self.rig is not None:
            self.rig.close()


def run_sitl(scenario: Scenario, opts: SitlOptions, duration_s: float, seed: int | None = None,
             out=None, ardupilot: ArdupilotOptions | None = None) -> SitlResult:
    """Run the simulator until ``duration_s`` or SIGINT/SIGTERM, then report; the endpoints and
    the events are printed to ``out`` (stderr by default)."""
    import signal
    import threading

    out = sys.stderr if out is None else out
    server = SitlServer(scenario, opts, seed, ardupilot)
    print(server.describe(), file=out, flush=True)
    old = {}

    def stop(signum, frame):
        server.stopped = True

    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            old[sig] = signal.signal(sig, stop)
    try:
        return server.run(duration_s, progress=lambda s: print(s, file=out, flush=True))
    finally:
        for sig, h in old.items():
            signal.signal(sig, h)
        server.close()


def captured(result: SitlResult) -> bool:
    return any(result.ball_in_basket.values())


def summary_json(result: SitlResult) -> str:
    return json.dumps(result.to_dict())


