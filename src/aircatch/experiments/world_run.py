"""`aircatch world`: fly a scenario's world with the UAVs holding their take-off positions and
the target flying its pattern; record events, a trajectory plot and a video."""

from __future__ import annotations

import json
import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from aircatch.config.models import Scenario
from aircatch.experiments.simulation import Simulation
from aircatch.messages import Event


@dataclass
class WorldRunResult:
    """What a world run reports."""

    scenario: str
    seed: int
    duration_s: float
    wall_s: float
    real_time_factor: float
    events: list[Event]
    ball_attached: bool
    min_clearance_to_target_m: dict[str, float]
    final_positions_m: dict[str, list[float]]
    video: str | None = None
    plot: str | None = None
    video_frames: int = 0
    trajectory: dict[str, np.ndarray] = field(default_factory=dict, repr=False)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["events"] = [e.to_dict() for e in self.events]
        d.pop("trajectory")
        return d

    def summary_text(self) -> str:
        lines = [f"scenario {self.scenario} (seed {self.seed}): {self.duration_s:.1f} s simulated "
                 f"in {self.wall_s:.1f} s ({self.real_time_factor:.1f}x real time)",
                 f"ball attached at the end: {self.ball_attached}"]
        for n, c in self.min_clearance_to_target_m.items():
            lines.append(f"  {n}: closest to the target {c:.2f} m, ends at "
                         f"({', '.join(f'{x:.1f}' for x in self.final_positions_m[n])}) m")
        lines.append(f"events ({len(self.events)}):")
        lines += [f"  {e.t:7.2f} s  {e.kind.value:18s} {e.subject:10s} {e.detail}" for e in self.events]
        if self.video:
            lines.append(f"video: {self.video} ({self.video_frames} frames)")
        if self.plot:
            lines.append(f"plot: {self.plot}")
        return "\n".join(lines)


def run_world(scenario: Scenario, duration_s: float, seed: int | None = None,
              video: str | Path | None = None, plot: str | Path | None = None,
              progress: bool = False) -> WorldRunResult:
    """Fly the world for ``duration_s``; write the video and plot if paths are given."""
    sim = Simulation(scenario, seed=seed)
    for v in sim.vehicles.values():
        v.arm_and_takeoff(v.cfg.hold_altitude_m)
    names = (*sim.world.uav_names, sim.world.target_name, "ball")
    traj: dict[str, list] = {n: [] for n in names}
    clearance = {n: math.inf for n in sim.world.uav_names}
    recorder = _VideoRecorder(sim, video) if video else None
    n_ticks = int(round(duration_s / sim.dt))
    bar = _progress(n_ticks, progress)
    t0 = time.perf_counter()
    for k in range(n_ticks):
        sim.step()
        tp = np.array(sim.world.body_state(sim.world.target_name).p)
        for n in sim.world.uav_names:
            p = np.array(sim.world.body_state(n).p)
            clearance[n] = min(clearance[n], float(np.linalg.norm(p - tp)))
        if k % 5 == 0:
            for n in names:
                traj[n].append((sim.t, *sim.world.body_state(n).p))
        if recorder:
            recorder.maybe_write()
        if bar:
            bar.update(1)
    wall = time.perf_counter() - t0
    if bar:
        bar.close()
    if recorder:
        recorder.close()
    trajectory = {n: np.array(v) for n, v in traj.items()}
    result = WorldRunResult(
        scenario=scenario.name, seed=sim.seed, duration_s=sim.t, wall_s=wall,
        real_time_factor=sim.t / wall if wall > 0 else math.inf, events=list(sim.world.events),
        ball_attached=sim.world.ball_attached, min_clearance_to_target_m=clearance,
        final_positions_m={n: list(sim.world.body_state(n).p) for n in sim.world.uav_names},
        video=str(video) if video else None, video_frames=recorder.frames if recorder else 0,
        trajectory=trajectory)
    if plot:
        from aircatch.experiments.plots import plot_trajectories

        plot_trajectories(trajectory, Path(plot), title=f"{scenario.name} (seed {sim.seed})")
        result.plot = str(plot)
    return result


def _progress(total: int, enabled: bool):
    if not enabled:
        return None
    import sys

    from tqdm import tqdm

    return tqdm(total=total, unit="tick", desc="simulating", leave=False, mininterval=0.5,
                disable=not sys.stderr.isatty())


class _VideoRecorder:
    """Renders the chase view and every UAV camera at the camera rate into a tiled MP4."""

    def __init__(self, sim: Simulation, path: str | Path) -> None:
        from aircatch.experiments.video import TiledVideo
        from aircatch.world.cameras import CameraRig
        from aircatch.world.mjcf import CHASE_CAMERA

        self.sim = sim
        self.rig = CameraRig(sim.world)
        self.chase = CHASE_CAMERA
        self.period = 1.0 / sim.scenario.sim.camera_rate_hz
        self.next_t = 0.0
        self.video = TiledVideo(path, len(self.rig.names), sim.scenario.sim.camera_rate_hz)

    @property
    def frames(self) -> int:
        return self.video.frames

    def maybe_write(self) -> None:
        if self.sim.t + 1e-9 < self.next_t:
            return
        self.next_t += self.period
        main = self.rig.render(self.chase).image
        tiles = [(n, self.rig.render(n).image) for n in self.rig.names]
        events = self.sim.world.events
        last = f" | {events[-1].kind.value} {events[-1].subject}" if events else ""
        self.video.write(main, tiles, caption=f"{self.sim.scenario.name}  t = {self.sim.t:5.1f} s{last}")

    def close(self) -> None:
        self.video.close()
        self.rig.close()


def write_summary(result: WorldRunResult, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(result.to_dict(), indent=2))
