"""The folder a single run writes (DESIGN.md, "Outputs"): summary.json, trajectory.png (as the
paper's Fig. 9a), range.png (Fig. 9c), mission.mp4 (a view following the grabber and the ball, the
fixed wide view and the UAVs' cameras with detections and mission state drawn) and run.mcap (ROS 2
message types, opens in Foxglove)."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np

from aircatch.config.models import Scenario
from aircatch.errors import AircatchError
from aircatch.experiments.follow_camera import FollowCamera, scene_from_world
from aircatch.experiments.mcap_log import McapLog
from aircatch.experiments.mission_run import CameraMode, MissionResult, MissionRun, run_mission
from aircatch.experiments.plots import plot_range, plot_trajectories
from aircatch.experiments.video import TiledVideo, label


#: Where the commands put their outputs unless given ``--out``.
RUNS_DIR = Path("runs")
#: The label of the video's tile that shows the fixed wide view (the follow view is the main one).
WIDE_TILE = "wide (fixed)"


def run_folder(label: str) -> Path:
    """The default output folder ``RUNS_DIR/label`` of a run, a campaign or a study.

    The label is built from the scenario's name, which validation restricts to one folder name;
    scenarios made in code are not validated, so the label is checked here too.

    Raises
    ------
    AircatchError
        If the label is not a single folder name inside RUNS_DIR (a separator, "..").
    """
    if label in ("", ".", "..") or Path(label).name != label:
        raise AircatchError(f"output folder {label!r} would not be one folder inside {RUNS_DIR}/: "
                            "give the scenario a plain name or --out")
    return RUNS_DIR / label


def record_run(scenario: Scenario, out: Path, camera: CameraMode, video: bool = True,
               progress: bool = False) -> MissionResult:
    """Fly one mission and write its folder, as `aircatch run` does (the report's replays too)."""
    rec = RunRecorder(out, video=video)
    result = run_mission(scenario, camera=camera, hooks=[rec], progress=progress)
    rec.finish(result)
    return result


class RunRecorder:
    """A hook of :func:`run_mission` that logs poses, states and events to MCAP, samples the
    trajectories and renders the video; :meth:`finish` writes the rest."""

    def __init__(self, out: Path, video: bool = True, mcap: bool = True, video_fps: float = 15.0,
                 pose_rate_hz: float = 10.0) -> None:
        self.out = Path(out)
        self.out.mkdir(parents=True, exist_ok=True)
        self.video_on, self.mcap_on = video, mcap
        self.video_period = 1.0 / video_fps
        self.video_fps = video_fps
        self.pose_period = 1.0 / pose_rate_hz
        self._next_pose = 0.0
        self._next_frame = 0.0
        self._log: McapLog | None = McapLog(self.out / "run.mcap") if mcap else None
        self._video: TiledVideo | None = None
        self._follow: FollowCamera | None = None
        self._n_events = 0
        self._n_states: dict[str, int] = {}
        self.traj: dict[str, list] = {}

    def __call__(self, run: MissionRun) -> None:
        t = run.t
        w = run.sim.world
        if t + 1e-9 >= self._next_pose:
            self._next_pose += self.pose_period
            names = (*w.uav_names, w.target_name, "ball")
            poses = {}
            for n in names:
                s = w.body_state(n)
                poses[n] = (np.array(s.p), np.array(s.q))
                self.traj.setdefault(n, []).append((t, *s.p))
            if self._log:
                self._log.poses(t, poses)
                for name, a in run.agents.items():
                    if a.perception.world.initialised:
                        self._log.point(t, f"/{name}/ball_estimate", a.perception.world.estimate(t)[0])
        if self._log:
            for e in w.events[self._n_events:]:
                self._log.text(e.t, "/events", f"{e.kind.value} {e.subject} {e.detail}")
            for name, a in run.agents.items():
                for ts, s in a.log[self._n_states.get(name, 0):]:
                    self._log.text(ts, f"/{name}/mission_state", s)
                self._n_states[name] = len(a.log)
        self._n_events = len(w.events)
        if self.video_on and t + 1e-9 >= self._next_frame:
            self._next_frame += self.video_period
            self._frame(run)

    def _frame(self, run: MissionRun) -> None:
        from aircatch.world.mjcf import CHASE_CAMERA

        rig = run.rig
        tiles = [(WIDE_TILE, rig.render(CHASE_CAMERA).image)]
        for name, agent in run.agents.items():
            for cam in agent.cameras:
                view = agent.perception.view(cam)
                img = view.obs.image if view is not None and view.obs.image is not None else rig.render(cam).image
                img = np.ascontiguousarray(img)
                if view is not None:
                    for det in view.obs.detections:
                        cv2.circle(img, (int(round(det.u)), int(round(det.v))), max(3, int(det.diameter_px / 2)),
                                   (255, 255, 0), 2)
                    if view.track is not None and view.R_WV is not None:
                        # The track lives in the level virtual camera: back into this image.
                        u, v = _virtual_to_image(view)
                        cv2.drawMarker(img, (int(u), int(v)), (0, 255, 0), cv2.MARKER_CROSS, 18, 2)
                        tr = view.track
                        if view.estimate is not None:
                            label(img, f"r {view.estimate.range_m:.1f} m  {tr.state.value}", org=(8, 470), scale=0.6)
                tiles.append((f"{cam} [{agent.state.value if agent.state else '-'}]", img))
        if self._video is None:
            self._video = TiledVideo(self.out / "mission.mp4", len(tiles), self.video_fps)
            self._follow = FollowCamera(rig.intrinsics(CHASE_CAMERA))
        g = run.grabber
        view = self._follow.update(scene_from_world(run.sim.world, g.name), self.video_period)
        caption = f"{run.scenario.name} {run.camera_mode.value}  t={run.t:5.1f}s  grabber: {g.state.value if g.state else '-'}  attempts {g.attempts}"
        self._video.write(rig.render_orbit(view).image, tiles, caption=caption)

    def finish(self, result: MissionResult) -> None:
        if self._video is not None:
            self._video.close()
        if self._log is not None:
            self._log.close()
        (self.out / "summary.json").write_text(json.dumps(result.to_dict(), indent=2))
        title = f"{result.scenario} seed {result.seed} ({result.camera}): {result.cause}"
        plot_trajectories({n: np.array(v) for n, v in self.traj.items()}, self.out / "trajectory.png", title)
        s = result.samples
        plot_range(s["t"], {"end-effector camera": s["range_ee"], "body camera": s["range_body"]},
                   self.out / "range.png", title, capture_t=result.capture_time_s)


def _virtual_to_image(view) -> tuple[float, float]:
    K, tr = view.obs.intrinsics, view.track
    ray = view.obs.R_WC.T @ view.R_WV @ np.array([(tr.u - K.cx) / K.fx, (tr.v - K.cy) / K.fy, 1.0])
    if ray[2] <= 1e-6:
        return -1.0, -1.0
    return K.fx * ray[0] / ray[2] + K.cx, K.fy * ray[1] / ray[2] + K.cy
