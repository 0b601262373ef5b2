"""`aircatch run`: one mission in the simulated world, start to finish, with its outcome.

The agents of the scenario's UAVs (grabber, tracker) fly in lockstep with physics; cameras are
rendered (``render``, the reference) or modelled from ground truth (``model``, fast).  The run
ends when the grabber has landed, at the referee's first collision or separation failure, once the
ball has fallen where nothing can catch it, or at the scenario's duration.
"""

from __future__ import annotations

import enum
import math
import time
from dataclasses import asdict, dataclass, field

import numpy as np

from aircatch.config.models import Role, Scenario
from aircatch.errors import AircatchError
from aircatch.experiments.referee import Cause, Referee
from aircatch.experiments.simulation import Simulation
from aircatch.messages import Event, EventKind
from aircatch.mission.agent import Agent, TargetKnowledge
from aircatch.mission.comms import MessageBus
from aircatch.mission.grabber import GrabberAgent
from aircatch.mission.tracker import TrackerAgent
from aircatch.sensors.camera_latency import DelayedCamera
from aircatch.sensors.camera_pose import EstimatedCameraPose


class CameraMode(enum.Enum):
    RENDER = "render"
    MODEL = "model"


@dataclass
class MissionResult:
    """What one run reports (the summary JSON is this, less the samples).  ``events`` holds the
    world's and the referee's, in time order; ``collision_detail`` says what struck what when the
    run ended in a collision; ``min_separation_m`` is the closest two of our airborne UAVs came
    (None with fewer than two in the air)."""

    scenario: str
    seed: int
    camera: str
    captured: bool
    cause: str
    capture_time_s: float | None
    attempts: int
    min_clearance_m: float
    duration_s: float
    wall_s: float
    events: list[Event]
    mission_log: dict[str, list[tuple[float, str]]]
    comms: dict[str, int]
    error: str | None = None
    collision_detail: str | None = None
    min_separation_m: float | None = None
    # What the trial drew from the scenario's randomize ranges (None: a fixed scenario).
    conditions: dict | None = None
    samples: dict[str, np.ndarray] = field(default_factory=dict, repr=False)

    def to_dict(self) -> dict:
        d = asdict(self)
        d.pop("samples")
        d["events"] = [e.to_dict() for e in self.events]
        d["mission_log"] = {k: [(round(t, 3), s) for t, s in v] for k, v in self.mission_log.items()}
        return d


class MissionRun:
    """A mission being flown.  :meth:`step` advances one control period; hooks (video, log)
    read the public attributes between steps."""

    def __init__(self, scenario: Scenario, seed: int | None = None,
                 camera: CameraMode = CameraMode.MODEL) -> None:
        if not any(u.role == Role.GRABBER for u in scenario.uavs):
            raise AircatchError(f"scenario {scenario.name!r} has no grabber: nothing would capture the ball")
        self.camera_mode = camera
        self.sim = Simulation(scenario, seed=seed)
        # The trial's own scenario: the drawn one where the file gives ranges.
        self.scenario = scenario = self.sim.scenario
        w = self.sim.world
        streams = np.random.SeedSequence([self.sim.seed, 1]).spawn(1 + 2 * len(scenario.uavs))
        self.bus = MessageBus(scenario.comms, np.random.default_rng(streams[0]))
        know = TargetKnowledge.from_scenario(scenario)
        from aircatch.world.cameras import CameraRig

        self.rig = CameraRig(w)
        self._drones = None
        has_tracker = any(u.role == Role.TRACKER for u in scenario.uavs)
        self.agents: dict[str, Agent] = {}
        for i, u in enumerate(scenario.uavs):
            if u.role == Role.IDLE:
                continue
            poses = self.sim.vehicles[u.name].camera_poses()
            cams = {}
            for c, cam_stream in zip(u.cameras, streams[1 + i].spawn(len(u.cameras))):
                cam = self._camera(c.name, np.random.default_rng(cam_stream), poses[c.name])
                cams[c.name] = DelayedCamera(cam, c.latency_s)
            common = (u, self.sim.vehicles[u.name], cams, self.bus, know, scenario.sim.guidance_rate_hz)
            if u.role == Role.GRABBER:
                guess = u.grabber.initial_guess_m
                self.agents[u.name] = GrabberAgent(
                    *common, initial_guess_W=None if guess is None else np.array(guess),
                    wait_for_report=has_tracker)
            else:
                self.agents[u.name] = TrackerAgent(*common, arena_size=(scenario.arena.size_x, scenario.arena.size_y))
        self.grabber: GrabberAgent = next(a for a in self.agents.values() if isinstance(a, GrabberAgent))
        self.referee = Referee(w, scenario.referee)
        self.samples: dict[str, list] = {"t": [], "range_ee": [], "range_body": []}
        self.finished = False

    def _camera(self, name: str, rng: np.random.Generator, pose: EstimatedCameraPose):
        rate = self.scenario.sim.camera_rate_hz
        if self.camera_mode == CameraMode.RENDER:
            from aircatch.experiments.fit_camera_model import FIT_AUGMENT
            from aircatch.perception.cascade import BallCascade, CascadeParams
            from aircatch.perception.drone_detector import DroneDetector
            from aircatch.sensors.image_degradation import draw_degradation
            from aircatch.sensors.rendered_camera import RenderedBallCamera

            # The cascade flown onboard, drone stage included, on frames degraded as those the
            # fast camera model was fitted on (one draw per camera and run): render mode is what
            # the model is measured against.  One network serves every camera.
            if self._drones is None:
                self._drones = DroneDetector()
            cascade = BallCascade(drone_detector=self._drones, params=CascadeParams(verify_single=True))
            return RenderedBallCamera(self.rig, name, rate, pose, cascade,
                                      degradation=draw_degradation(rng, FIT_AUGMENT), rng=rng)
        from aircatch.sensors.camera_kind import camera_kind
        from aircatch.sensors.camera_model import ModelBallCamera

        # The packaged error model of the camera's kind (body, end effector, tracker).
        return ModelBallCamera(self.sim.world, self.rig, name, rate, None, rng, pose,
                               kind=camera_kind(self.scenario, name))

    @property
    def t(self) -> float:
        return self.sim.t

    def step(self) -> None:
        self.sim.step()
        self.referee.observe()
        t = self.sim.t
        for a in self.agents.values():
            a.tick(t)
        ee = self.grabber.perception.view(self.grabber.ee_cam)
        body = self.grabber.perception.view(self.grabber.body_cam)
        self.samples["t"].append(t)
        self.samples["range_ee"].append(ee.estimate.range_m if ee and ee.seen else math.nan)
        self.samples["range_body"].append(body.estimate.range_m if body and body.seen else math.nan)
        ref = self.referee
        if self.grabber.done or ref.foul is not None or t >= self.scenario.sim.duration_s or ref.ball_fell():
            self.finished = True

    def result(self, wall_s: float, error: str | None = None) -> MissionResult:
        w, g, ref = self.sim.world, self.grabber, self.referee
        cause = ref.verdict(g.outcome, g.attempts, error)
        captured = cause == Cause.CAPTURED
        foul = ref.foul
        return MissionResult(
            scenario=self.scenario.name, seed=self.sim.seed, camera=self.camera_mode.value,
            captured=captured, cause=cause.value, capture_time_s=g.capture_t if captured else None,
            attempts=g.attempts, min_clearance_m=ref.min_clearance_m, duration_s=self.sim.t,
            wall_s=wall_s, events=sorted(w.events + ref.verdicts, key=lambda e: e.t),
            mission_log={n: a.log for n, a in self.agents.items()},
            comms=asdict(self.bus.stats), error=error,
            collision_detail=foul.detail if foul is not None and foul.kind == EventKind.COLLISION else None,
            min_separation_m=ref.min_separation_m, conditions=self.sim.conditions,
            samples={k: np.array(v) for k, v in self.samples.items()})

    def close(self) -> None:
        self.rig.close()


def run_mission(scenario: Scenario, seed: int | None = None, camera: CameraMode = CameraMode.MODEL,
                hooks: list | None = None, progress: bool = False) -> MissionResult:
    """Fly one mission to its end; each hook is called as ``hook(run)`` after every step."""
    run = MissionRun(scenario, seed, camera)
    bar = None
    if progress:
        import sys

        from tqdm import tqdm

        bar = tqdm(total=int(scenario.sim.duration_s), unit="sim s", desc=f"{scenario.name} seed {run.sim.seed}",
                   leave=False, mininterval=0.5, disable=not sys.stderr.isatty())
    t0 = time.perf_counter()
    last = 0
    error = None
    try:
        while not run.finished:
            run.step()
            for h in hooks or ():
                h(run)
            if bar is not None and int(run.t) > last:
                bar.update(int(run.t) - last)
                last = int(run.t)
    except AircatchError as e:
        # Whatever broke inside the run ends it with its reason recorded.
        error = f"{type(e).__name__}: {e}"
    finally:
        if bar is not None:
            bar.close()
        run.close()
    return run.result(time.perf_counter() - t0, error)
