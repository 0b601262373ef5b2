"""`aircatch fit camera-model`: fit the fast camera model to the real pipeline on rendered frames.

Frames of the ball at random distances (1.5-40 m, log-uniform), bearings and image positions
(some cut by the border), under varied light and colours, from a UAV camera of the world; the
real ball detector runs on each, and :func:`aircatch.sensors.camera_model.fit_camera_model`
turns the matches into the error tables.  The same rendering gives the held-back sets that check
the fit (:func:`render_records` with another seed).
"""

from __future__ import annotations

import datetime
from pathlib import Path

import cv2
import numpy as np

from aircatch.config.models import Scenario
from aircatch.experiments.synthetic import SyntheticViews, ViewSettings
from aircatch.perception.ball_detector import BallDetector
from aircatch.sensors.camera_model import (DEFAULT_BINS_PX, CameraModelError, CameraModelParams, FrameRecord,
                                           fit_camera_model)

#: Views of the fit: always aimed at the ball, 1.5-40 m.
FIT_VIEWS = ViewSettings(distance_m=(1.5, 40.0), aim_drone_share=0.0, image_margin=0.06)


def render_records(scenario: Scenario, n_frames: int, seed: int, camera: str | None = None,
                   settings: ViewSettings = FIT_VIEWS, detector: BallDetector | None = None,
                   progress: bool = False, keep_views: bool = False
                   ) -> tuple[list[FrameRecord], list]:
    """Render ``n_frames`` random views and run the ball detector on each.

    Returns the fit records and, with ``keep_views``, the views themselves (images and truth).
    """
    if n_frames < 1:
        raise CameraModelError(f"--frames must be >= 1, got {n_frames}")
    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    sv = SyntheticViews(scenario, camera)
    det = detector or BallDetector()
    rng = np.random.default_rng(seed)
    records, views = [], []
    it = range(n_frames)
    if progress:
        from tqdm import tqdm

        it = tqdm(it, desc="render + detect", unit="frame")
    try:
        for _ in it:
            v = sv.sample(rng, settings)
            spheres = tuple(s for s in ((v.ball,) if v.ball is not None else ()) + tuple(d for _, d in v.decoys))
            records.append(FrameRecord(spheres, tuple(det.detect(v.image)), v.intrinsics.width,
                                       v.intrinsics.height))
            if keep_views:
                views.append(v)
    finally:
        sv.close()
        cv2.setNumThreads(threads)
    return records, views


def fit_from_renders(scenario: Scenario, n_frames: int = 1500, seed: int = 0,
                     camera: str | None = None, out: str | Path | None = None,
                     progress: bool = False) -> CameraModelParams:
    """Render, detect, fit; write the parameters to ``out`` if given."""
    records, _ = render_records(scenario, n_frames, seed, camera, progress=progress)
    sv_cam = camera or next(c.name for u in scenario.uavs for c in u.cameras)
    info = {
        "command": f"aircatch fit camera-model --scenario {scenario.name} --frames {n_frames} --seed {seed}"
                   + (f" --camera {camera}" if camera else ""),
        "scenario": scenario.name, "camera": sv_cam, "n_frames": n_frames, "seed": seed,
        "distance_m": list(FIT_VIEWS.distance_m),
        "detector": "aircatch.perception.ball_detector.BallDetector (default parameters)",
        "date": datetime.date.today().isoformat(),
    }
    params = fit_camera_model(records, DEFAULT_BINS_PX, fit_info=info)
    if out is not None:
        params.save(out)
    return params

