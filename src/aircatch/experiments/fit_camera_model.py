"""`aircatch fit camera-model`: fit the fast camera model to the real pipeline on rendered frames,
one parameter set per camera kind.

For each kind (:class:`~aircatch.sensors.camera_kind.CameraKind`) its camera in the fit world
renders random views of the ball over the distances that kind sees (body 1-40 m, end effector
0.3-3 m, tracker 5-60 m, log-uniform), at random bearings and image positions (some cut by the
border), under varied light and colours, degraded as ``aircatch dataset render`` degrades its
frames (blur, motion blur, noise) and with exposure errors.  The fit world is a mission scenario
(``collaborative``: it has all three kinds of camera) with the static objects of the ``decoys``
scene added (a red box, a ball on a pole, a red roof), so some views hold decoy balls and red
objects: their detections and false positives are fitted too.  The real ball detector runs on
each frame and :func:`~aircatch.sensors.camera_model_fit.fit_camera_model` turns the matches
into the tables.

Sequences of consecutive frames (the camera moving slowly past or towards the ball at a UAV's
speed for its kind, the frame's degradation held over the sequence as a camera's focus, exposure
and light are, the noise drawn per frame) give the burst length of misses.  Views aimed at the
target drone, with the drone detector run on each, give the width from which it finds the
drone (the cascade's drone stage).

Spheres are taken in the model camera's own geometry (:class:`SceneTruth` without the render's
mask of the camera's own UAV), so the tables hold what the model needs where the model looks.
The same rendering with other seeds gives the held-back sets of
:mod:`aircatch.experiments.camera_model_agreement`.
"""

from __future__ import annotations

import datetime
import math
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import cv2
import numpy as np

from aircatch.config import load_scenario
from aircatch.config.loader import with_changes
from aircatch.config.models import Scenario
from aircatch.experiments.synthetic import SyntheticViews, ViewSettings
from aircatch.perception.ball_detector import BallDetector
from aircatch.sensors.camera_kind import CameraKind, camera_kind
from aircatch.sensors.camera_model import (DEFAULT_PARAMS_PATH, CameraModelError, CameraModelParams,
                                           read_camera_model_file, save_camera_model_params)
from aircatch.sensors.camera_model_fit import (DroneStageFit, FrameRecord, RunEstimate, bootstrap_run_ci,
                                               fit_camera_model, fit_drone_stage)
from aircatch.sensors.image_degradation import AugmentSettings, draw_degradation

#: The frames' degradations: those of ``aircatch dataset render`` with exposure errors on half
#: of the frames.
FIT_AUGMENT = AugmentSettings(exposure_prob=0.5)
# Frames per second of the sequences: the C920's 30 Hz, the cameras' rate in the scenarios.
_SEQUENCE_RATE_HZ = 30.0
# Yaw rate of the camera along a sequence (deg/s, uniform in +-): a UAV keeping the ball in
# view turns slowly; the image then sweeps past the ball a little.
_SEQUENCE_YAW_RATE_DEG_S = 10.0
# Climb angle of the camera's path (deg, uniform in +-): UAVs move mostly level.
_SEQUENCE_CLIMB_DEG = 20.0
# Every kind takes the burst length pooled over the kinds' sequences.  The runs come from the
# frames' conditions (light, exposure, blur), which are the same whatever the camera looks at:
# fitted on their own, body and tracker cameras gave 8.7 (11 ends of runs) and 5.8 frames (46),
# within the spread of such estimates between sets of sequences (2.5-15 frames on held-back
# sets of 20), and the end effector, whose balls are large, too few misses to tell.  Fewer ends
# of runs than this in the pool mark the estimate as poorly determined (the mean of a geometric
# run from k ends has a relative error of about 1 / sqrt(k), 30 % at 10).
MIN_RUN_ENDS = 10
# A drone found by the detector: a box overlapping the true one by at least this IoU (the
# PASCAL VOC/COCO AP50 rule, as ``aircatch eval drone``).
_DRONE_IOU = 0.5


@dataclass(frozen=True)
class KindFit:
    """How one kind of camera is fitted: its views, its bins of apparent diameter (px) and the
    camera speed of its sequences (m/s, uniform in the range)."""

    views: ViewSettings
    bins_px: tuple[float, ...]
    speed_mps: tuple[float, float]


#: Per kind.  Bins cover the sizes the kind sees (a 0.18 m ball at f = 622 px: 112 px at 1 m,
#: 2.8 px at 40 m, 1.9 px at 60 m, 373 px at 0.3 m, up to 20 % more off the axis), finer where
#: the miss probability turns over (3-6 px).  Speeds: the body camera's UAV approaching or
#: holding at the track range (0.5-3 m/s), the end effector closing in (0.2-1 m/s, the terminal
#: phase), the tracker keeping its distance (1-5 m/s).
FIT_KINDS: dict[CameraKind, KindFit] = {
    CameraKind.BODY: KindFit(
        ViewSettings(distance_m=(1.0, 40.0), aim_drone_share=0.0, image_margin=0.06),
        (2.5, 3.0, 3.5, 4.0, 4.5, 5.0, 6.0, 8.0, 11.0, 15.0, 21.0, 30.0, 45.0, 70.0, 110.0, 160.0),
        (0.5, 3.0)),
    CameraKind.END_EFFECTOR: KindFit(
        ViewSettings(distance_m=(0.3, 3.0), aim_drone_share=0.0, image_margin=0.06, centre_share=0.4),
        (30.0, 45.0, 70.0, 110.0, 160.0, 230.0, 330.0, 480.0),
        (0.2, 1.0)),
    CameraKind.TRACKER: KindFit(
        ViewSettings(distance_m=(5.0, 60.0), aim_drone_share=0.0, image_margin=0.06),
        (1.5, 2.0, 2.5, 3.0, 3.5, 4.0, 4.5, 5.0, 6.0, 8.0, 11.0, 15.0, 21.0, 30.0),
        (1.0, 5.0)),
}
#: Views for the drone stage: aimed at the target drone from 2-60 m, its whole box in view.
DRONE_VIEWS = ViewSettings(distance_m=(2.0, 60.0), aim_drone_share=1.0, image_margin=0.0)
#: Stream ids of the random draws (with the seed): one per kind and purpose.
_STREAM = {CameraKind.BODY: 0, CameraKind.END_EFFECTOR: 1, CameraKind.TRACKER: 2}
_PURPOSE = {"views": 0, "sequences": 1, "drone": 9}


def fit_world(scenario: str | Scenario = "collaborative", decoys: str | Scenario | None = "decoys") -> Scenario:
    """The scenario to render: ``scenario`` with the static objects of ``decoys`` added."""
    sc = load_scenario(scenario) if isinstance(scenario, str) else scenario
    if decoys is None:
        return sc
    dec = load_scenario(decoys) if isinstance(decoys, str) else decoys
    return with_changes(sc, objects=tuple(sc.objects) + tuple(dec.objects), randomize=None)


def kind_camera(sc: Scenario, kind: CameraKind) -> str:
    """The scenario's first camera of ``kind``."""
    for u in sc.uavs:
        for c in u.cameras:
            if camera_kind(sc, c.name) == kind:
                return c.name
    raise CameraModelError(f"scenario {sc.name!r} has no {kind.value} camera to fit that kind on")


def stream(seed: int, kind: CameraKind | None, purpose: str) -> list[int]:
    """Seed of one kind's "views" or "sequences", or (kind None) of the "drone" views."""
    return [seed, _PURPOSE[purpose]] if kind is None else [seed, _STREAM[kind], _PURPOSE[purpose]]


def _record(sv: SyntheticViews, image: np.ndarray, R_WC: np.ndarray, p_WC: np.ndarray,
            det: BallDetector) -> FrameRecord:
    """A frame's record in the model camera's geometry."""
    cam = sv.camera
    occ = sv.truth.occluders(cam)
    ball = sv.truth.ball_view(cam, occ, (R_WC, p_WC))
    named = ([("ball", ball)] if ball is not None else []) + list(sv.truth.decoy_views(cam, occ, (R_WC, p_WC)))
    return FrameRecord(tuple(s for _, s in named), tuple(det.detect(image)), sv.K.width, sv.K.height,
                       tuple(n for n, _ in named), tuple(sv.truth.object_views(cam, (R_WC, p_WC))))


def render_records(sv: SyntheticViews, n_frames: int, rng: np.random.Generator, settings: ViewSettings,
                   augment: AugmentSettings | None = FIT_AUGMENT, detector: BallDetector | None = None,
                   progress: str | None = None) -> list[FrameRecord]:
    """Render ``n_frames`` random views and run the ball detector on each."""
    det = detector or BallDetector()
    out = []
    for _ in _progress(range(n_frames), progress):
        v = sv.sample(rng, settings, augment)
        out.append(_record(sv, v.image, v.R_WC, v.p_WC, det))
    return out


def render_sequences(sv: SyntheticViews, n_sequences: int, n_frames: int, rng: np.random.Generator,
                     settings: ViewSettings, speed_mps: tuple[float, float],
                     augment: AugmentSettings | None = FIT_AUGMENT, detector: BallDetector | None = None,
                     progress: str | None = None) -> list[list[FrameRecord]]:
    """Sequences of consecutive frames at 30 Hz: from a random view, the camera moves in a
    straight line on a random heading, climbing or sinking a little, at a speed drawn from
    ``speed_mps`` (never below the views' lowest altitude) and turns slowly about the vertical;
    the target holds still.  Each sequence keeps one drawn degradation."""
    det = detector or BallDetector()
    out = []
    for _ in _progress(range(n_sequences), progress):
        sv.randomize(rng, settings)
        R0, p0 = sv.rig.pose(sv.camera)
        deg = draw_degradation(rng, augment) if augment is not None else None
        heading = rng.uniform(-math.pi, math.pi)
        climb = math.radians(rng.uniform(-_SEQUENCE_CLIMB_DEG, _SEQUENCE_CLIMB_DEG))
        v = rng.uniform(*speed_mps) * np.array([math.cos(climb) * math.cos(heading),
                                                math.cos(climb) * math.sin(heading), math.sin(climb)])
        w = math.radians(rng.uniform(-_SEQUENCE_YAW_RATE_DEG_S, _SEQUENCE_YAW_RATE_DEG_S))
        seq = []
        for k in range(n_frames):
            t = k / _SEQUENCE_RATE_HZ
            c, s = math.cos(w * t), math.sin(w * t)
            Rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
            p = p0 + v * t
            p[2] = max(p[2], settings.min_camera_altitude_m)
            sv.pose_camera(Rz @ R0, p)
            view = sv.render(rng, deg)
            seq.append(_record(sv, view.image, view.R_WC, view.p_WC, det))
        out.append(seq)
    return out


def render_drone_views(sv: SyntheticViews, n_frames: int, rng: np.random.Generator,
                       augment: AugmentSettings | None = FIT_AUGMENT, detector=None,
                       progress: str | None = None) -> tuple[list[float], list[bool]]:
    """True widths (px) of the target drone's box, whole in the image, and whether the drone
    detector found it (a box with IoU >= 0.5), over ``n_frames`` views aimed at the drone."""
    from aircatch.perception.drone_detector import DroneDetector

    det = detector or DroneDetector()
    widths, found = [], []
    for _ in _progress(range(n_frames), progress):
        v = sv.sample(rng, DRONE_VIEWS, augment)
        if v.drone is None or v.drone.in_image < 0.999:
            continue
        b = v.drone.box
        widths.append(float(b[2] - b[0]))
        found.append(any(_iou(b, np.array([d.x0, d.y0, d.x1, d.y1])) >= _DRONE_IOU for d in det.detect(v.image)))
    return widths, found


def _iou(a: np.ndarray, b: np.ndarray) -> float:
    w = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    h = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = w * h
    union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter
    return inter / union if union > 0 else 0.0


def _progress(it, desc: str | None):
    if desc is None:
        return it
    from tqdm import tqdm

    return tqdm(it, desc=desc, unit="frame" if "sequences" not in desc else "seq", leave=False)


@dataclass(frozen=True)
class FitOptions:
    """The fit's sizes and seed (the defaults are those of the packaged fit)."""

    frames: int = 3000
    sequences: int = 40
    sequence_frames: int = 45
    drone_frames: int = 800
    seed: int = 0
    scenario: str = "collaborative"
    decoys: str | None = "decoys"

    def check(self) -> None:
        for k in ("frames", "sequences", "sequence_frames", "drone_frames"):
            if getattr(self, k) < 1:
                raise CameraModelError(f"--{k.replace('_', '-')} must be >= 1, got {getattr(self, k)}")
        if self.sequence_frames < 2:
            raise CameraModelError(f"--sequence-frames must be >= 2 (runs need consecutive frames), "
                                   f"got {self.sequence_frames}")

    def command(self, kinds: list[CameraKind]) -> str:
        k = "all" if len(kinds) == len(CameraKind) else kinds[0].value
        return (f"aircatch fit camera-model --kind {k} --frames {self.frames} --sequences {self.sequences} "
                f"--sequence-frames {self.sequence_frames} --drone-frames {self.drone_frames} --seed {self.seed}"
                + (f" --scenario {self.scenario}" if self.scenario != "collaborative" else "")
                + (f" --decoys {self.decoys or 'none'}" if self.decoys != "decoys" else ""))


@dataclass(frozen=True)
class FitReport:
    params: dict[str, CameraModelParams]
    drone_stage: DroneStageFit
    wall_s: dict[str, float]


def render_drone_set(sc: Scenario, opts: FitOptions, progress: bool = False) -> tuple[list[float], list[bool]]:
    """The drone views of :func:`render_drone_views` with ``opts``' size and seed, seen by the
    tracker's camera (or a body camera: every UAV camera is the same C920)."""
    cam = next((c.name for u in sc.uavs for c in u.cameras
                if camera_kind(sc, c.name) in (CameraKind.TRACKER, CameraKind.BODY)), None)
    if cam is None:
        raise CameraModelError(f"scenario {sc.name!r} has no body or tracker camera for the drone views")
    sv = SyntheticViews(sc, cam)
    try:
        return render_drone_views(sv, opts.drone_frames, np.random.default_rng(stream(opts.seed, None, "drone")),
                                  progress="drone views" if progress else None)
    finally:
        sv.close()


def render_kind(sc: Scenario, kind: CameraKind, opts: FitOptions, progress: bool = False
                ) -> tuple[list[FrameRecord], list[list[FrameRecord]]]:
    """A kind's views and sequences with ``opts``' sizes and seed."""
    kf = FIT_KINDS[kind]
    sv = SyntheticViews(sc, kind_camera(sc, kind))
    try:
        recs = render_records(sv, opts.frames, np.random.default_rng(stream(opts.seed, kind, "views")), kf.views,
                              progress=f"{kind.value} views" if progress else None)
        seqs = render_sequences(sv, opts.sequences, opts.sequence_frames,
                                np.random.default_rng(stream(opts.seed, kind, "sequences")), kf.views,
                                kf.speed_mps, progress=f"{kind.value} sequences" if progress else None)
    finally:
        sv.close()
    return recs, seqs


def fit_kinds(kinds: list[CameraKind], opts: FitOptions = FitOptions(), out: str | Path | None = None,
              progress: bool = False) -> FitReport:
    """Fit each kind; write them into ``out`` (the packaged file by default; sets of other kinds
    already there are kept)."""
    opts.check()
    sc = fit_world(opts.scenario, opts.decoys)
    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    walls = {}
    try:
        t0 = time.perf_counter()
        drone = fit_drone_stage(*render_drone_set(sc, opts, progress))
        walls["drone_stage"] = time.perf_counter() - t0
        sets = {}
        for kind in kinds:
            t0 = time.perf_counter()
            sets[kind.value] = _fit_kind(sc, kind, opts, drone, opts.command(kinds), progress)
            walls[kind.value] = time.perf_counter() - t0
    finally:
        cv2.setNumThreads(threads)
    path = Path(out) if out is not None else DEFAULT_PARAMS_PATH
    existing = read_camera_model_file(path) if path.exists() else {}
    merged = pool_bursts({**{k: v for k, v in existing.items() if k}, **sets}, opts.seed)
    save_camera_model_params(path, {k.value: merged[k.value] for k in CameraKind if k.value in merged})
    return FitReport({k: merged[k] for k in sets}, drone, walls)


def pool_bursts(sets: dict[str, CameraModelParams], seed: int = 0) -> dict[str, CameraModelParams]:
    """``sets`` with the burst length pooled over their sequences (from the counts in each set's
    ``fit.burst``), with a 95 % interval by resampling the sequences; the fit section records
    the pool and, where it has fewer than MIN_RUN_ENDS ends of runs, that the value is poorly
    determined."""
    counts = {k: p.fit.get("burst", {}) for k, p in sets.items()}
    per = [tuple(c) for b in counts.values() for c in b.get("by_sequence", [])]
    pooled = RunEstimate(sum(a for a, _ in per), sum(b for _, b in per))
    ci = bootstrap_run_ci(per, np.random.default_rng([seed, 11]))
    out = {}
    for k, p in sets.items():
        b = {kk: v for kk, v in p.fit.get("burst", {}).items() if not kk.startswith("pooled") and kk != "why"}
        b.update(pooled_over=sorted(counts), pooled_frames_followed=pooled.n_from, pooled_exits=pooled.n_exits,
                 pooled_ci95_by_sequence=None if ci is None else list(ci))
        if pooled.n_exits < MIN_RUN_ENDS:
            b["why"] = (f"poorly determined: {pooled.n_exits} ends of runs of misses over all kinds' sequences "
                        f"(fewer than {MIN_RUN_ENDS}); render more sequences")
        out[k] = replace(p, burst_frames=pooled.mean_frames, fit={**p.fit, "burst": b})
    return out


def _fit_kind(sc: Scenario, kind: CameraKind, opts: FitOptions, drone: DroneStageFit, command: str,
              progress: bool) -> CameraModelParams:
    kf = FIT_KINDS[kind]
    recs, seqs = render_kind(sc, kind, opts, progress)
    info = {
        "command": command,
        "kind": kind.value, "scenario": opts.scenario, "decoys_from": opts.decoys, "camera": kind_camera(sc, kind),
        "n_frames": opts.frames, "seed": opts.seed,
        "seeds": {"views": stream(opts.seed, kind, "views"), "sequences": stream(opts.seed, kind, "sequences"),
                  "drone_views": stream(opts.seed, None, "drone")},
        "n_sequences": opts.sequences, "sequence_frames": opts.sequence_frames,
        "sequence_speed_mps": list(kf.speed_mps), "distance_m": list(kf.views.distance_m),
        "frames_with_decoy_ball": sum(any(n != "ball" and s.visible >= 0.5 for n, s in zip(r.sphere_names, r.spheres))
                                      for r in recs),
        "augment": asdict(FIT_AUGMENT),
        "detector": "aircatch.perception.ball_detector.BallDetector (default parameters)",
        "drone_stage": {"detector": "aircatch.perception.drone_detector.DroneDetector (packaged model)",
                        "n_frames": opts.drone_frames, "n_views_whole": drone.n_views,
                        "n_disagree": drone.n_disagree, "recall_below": drone.recall_below,
                        "recall_above": drone.recall_above,
                        "recall_by_width": [list(r) for r in drone.recall]},
        "date": datetime.date.today().isoformat(),
    }
    return fit_camera_model(recs, kf.bins_px, sequences=seqs, drone_stage_min_width_px=drone.min_width_px,
                            kind=kind.value, fit_info=info)
