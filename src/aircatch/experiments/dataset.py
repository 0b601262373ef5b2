"""`aircatch dataset render`: a labelled synthetic detection set in the YOLO format.

Frames of a scenario's world from one of its UAV cameras, posed at random (camera 2-40 m from the
ball or the drone, any bearing, the objects anywhere in the view or partly out of it; the target
drone anywhere on its pattern, tilted and turned, its rod swung), under varied light and
colours, blurred and noised after rendering.  Labels come from the exact geometry: the ball's
image circle (the projected sphere) and the box around the target drone's body and propellers.
See :data:`README` for the file format (also written into every set).
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path

import cv2
import numpy as np

from aircatch.config.models import Scenario
from aircatch.experiments.synthetic import SyntheticViews, SyntheticView, ViewSettings
from aircatch.sensors.image_degradation import AugmentSettings
from aircatch.geometry.occlusion import SphereView
from aircatch.perception.yolo_dataset import DatasetError

DRONE_CLASS, BALL_CLASS, DECOY_CLASS = 0, 1, 2
DATASET_VIEWS = ViewSettings(distance_m=(2.0, 40.0))
#: The scene from the camera UAV's post (see ViewSettings.mode).
POST_VIEWS = ViewSettings(mode="post")

README = """\
aircatch synthetic detection set
================================

Made by: {command}
Scenario: {scenario} (seed {seed}), camera {camera}, {n_frames} frames of {width}x{height} px.
Camera intrinsics (px, pinhole, no distortion): fx {fx:.3f}, fy {fy:.3f}, cx {cx:.3f}, cy {cy:.3f}
(also in dataset.json).  Ball diameter {ball_diameter_m} m.

Layout
  images/NNNNNN.{ext}    RGB frames
  labels/NNNNNN.txt      one line per object; an empty file is a frame without objects
  dataset.json           how the set was made, intrinsics, counts

Label lines (YOLO: centre and size normalised by the image width and height, boxes clipped to
the image; pixel edges, i.e. x = 0 is the left edge of the image and x = W its right edge):

  0 cx cy w h                               target drone (box around body and propellers)
  1 cx cy w h distance_m visible d_px       the ball
  2 cx cy w h distance_m visible d_px       a decoy ball (a red ball on a pole; not the target)

  distance_m  camera centre to the ball's centre (m)
  visible     fraction of the ball's image circle inside the image and not hidden (by the target
              drone, other UAVs or buildings, approximated by boxes), 0-1
  d_px        diameter of the ball's whole image circle (px), also where the box is cut by the
              image border

Objects behind the camera or wholly outside the image (or, for balls, wholly hidden) have no
line.  Tools that read YOLO labels ignore the extra columns.

{augment}; lighting and colours vary from frame to frame.
"""


@dataclass(frozen=True)
class DatasetSummary:
    out: str
    n_frames: int
    n_drone_boxes: int
    n_ball_boxes: int
    n_decoy_boxes: int
    n_empty: int


def _yolo_line(cls: int, box: np.ndarray, W: int, H: int, extra: tuple = ()) -> str:
    x0, y0, x1, y1 = box
    vals = [(x0 + x1) / 2 / W, (y0 + y1) / 2 / H, (x1 - x0) / W, (y1 - y0) / H]
    return " ".join([str(cls)] + [f"{v:.6f}" for v in vals] + [f"{e:.4f}" for e in extra])


def ball_box(view: SphereView, W: int, H: int) -> np.ndarray | None:
    """Box (x0, y0, x1, y1) in px (pixel edges) of a ball's image circle, clipped to the image."""
    r = view.d / 2
    x0, y0 = max(view.u - r + 0.5, 0.0), max(view.v - r + 0.5, 0.0)
    x1, y1 = min(view.u + r + 0.5, float(W)), min(view.v + r + 0.5, float(H))
    if x1 - x0 < 0.5 or y1 - y0 < 0.5:
        return None
    return np.array([x0, y0, x1, y1])


def label_lines(view: SyntheticView) -> tuple[list[str], dict]:
    """YOLO label lines of a view and how many of each class."""
    W, H = view.intrinsics.width, view.intrinsics.height
    lines, n = [], {"drone": 0, "ball": 0, "decoy": 0}
    if view.drone is not None:
        lines.append(_yolo_line(DRONE_CLASS, view.drone.box, W, H))
        n["drone"] += 1
    balls = [(BALL_CLASS, "ball", view.ball)] + [(DECOY_CLASS, "decoy", d) for _, d in view.decoys]
    for cls, key, s in balls:
        if s is None or s.visible <= 0.0:
            continue
        box = ball_box(s, W, H)
        if box is not None:
            lines.append(_yolo_line(cls, box, W, H, (s.distance_m, s.visible, s.d)))
            n[key] += 1
    return lines, n


def render_dataset(scenario: Scenario, n_frames: int, out: str | Path, seed: int = 0,
                   camera: str | None = None, image_format: str = "png",
                   settings: ViewSettings = DATASET_VIEWS,
                   augment: AugmentSettings | None = AugmentSettings(),
                   progress: bool = False, command: str | None = None) -> DatasetSummary:
    """Render ``n_frames`` labelled frames into ``out`` (created; must not hold a set already).

    Raises
    ------
    DatasetError
        If ``out`` already holds images or labels, or the format is unknown.
    """
    if n_frames < 1:
        raise DatasetError(f"--frames must be >= 1, got {n_frames}")
    if image_format not in ("png", "jpg"):
        raise DatasetError(f"image format must be png or jpg, got {image_format!r}")
    out = Path(out)
    if (out / "images").exists() or (out / "labels").exists():
        raise DatasetError(f"{out} already holds a data set (images/ or labels/); choose an empty folder")
    sv = SyntheticViews(scenario, camera)  # an unknown camera fails here, before any file
    (out / "images").mkdir(parents=True)
    (out / "labels").mkdir()
    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    rng = np.random.default_rng(seed)
    counts = {"drone": 0, "ball": 0, "decoy": 0}
    n_empty = 0
    it = range(n_frames)
    if progress:
        from tqdm import tqdm

        it = tqdm(it, desc="render", unit="frame")
    try:
        for i in it:
            v = sv.sample(rng, settings, augment)
            lines, n = label_lines(v)
            for k in counts:
                counts[k] += n[k]
            n_empty += not lines
            name = f"{i:06d}"
            bgr = cv2.cvtColor(v.image, cv2.COLOR_RGB2BGR)
            params = [cv2.IMWRITE_JPEG_QUALITY, int(rng.integers(80, 96))] if image_format == "jpg" else []
            if not cv2.imwrite(str(out / "images" / f"{name}.{image_format}"), bgr, params):
                raise DatasetError(f"cannot write {out / 'images' / name}.{image_format}")
            (out / "labels" / f"{name}.txt").write_text("\n".join(lines) + ("\n" if lines else ""))
    finally:
        sv.close()
        cv2.setNumThreads(threads)
    K = sv.K
    meta = {
        "command": command or f"aircatch dataset render {scenario.name} --frames {n_frames} --out {out} --seed {seed}",
        "scenario": scenario.name, "seed": seed, "camera": sv.camera, "n_frames": n_frames,
        "image_format": image_format,
        "intrinsics": {"width": K.width, "height": K.height, "fx": K.fx, "fy": K.fy, "cx": K.cx, "cy": K.cy},
        "ball_diameter_m": scenario.target.rod.ball_diameter_m,
        "classes": {str(DRONE_CLASS): "drone", str(BALL_CLASS): "ball", str(DECOY_CLASS): "decoy_ball"},
        "views": asdict(settings), "augment": asdict(augment) if augment is not None else None,
        "counts": {**counts, "empty_frames": n_empty},
    }
    (out / "dataset.json").write_text(json.dumps(meta, indent=1) + "\n")
    (out / "README.txt").write_text(README.format(
        command=meta["command"], scenario=scenario.name, seed=seed, camera=sv.camera,
        n_frames=n_frames, width=K.width, height=K.height, fx=K.fx, fy=K.fy, cx=K.cx, cy=K.cy,
        ball_diameter_m=meta["ball_diameter_m"], ext=image_format,
        augment="Images were blurred (Gaussian or motion) and noised after rendering"
        if augment is not None else "Images are as rendered (no blur or noise added)"))
    return DatasetSummary(str(out), n_frames, counts["drone"], counts["ball"], counts["decoy"], n_empty)
