"""`aircatch eval ball`: the ball detector on a labelled YOLO folder.

Precision, recall, AP50 and the median centre error (px) as in
:mod:`aircatch.perception.detection_metrics` (the ball's box is its image circle's, clipped to
the image, for labels and detections alike); where the labels carry the ball's distance (the
sets of ``aircatch dataset render``: ``1 cx cy w h distance_m visible d_px``), also the range
from the apparent size (:mod:`aircatch.perception.range`) against it, and the recall over the
balls at least ``min_diameter_px`` across and at least half visible.  Detections of decoy balls
(class 2) are neither true nor false positives: the detector cannot tell them from the ball, and
the cascade (with the drone detector) is what sorts them out; they are counted apart.
"""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np
from pydantic import BaseModel, ConfigDict, ValidationError

from aircatch.config.loader import format_validation_error
from aircatch.config.models import IntrinsicsConfig, PartSize
from aircatch.data_files import read_json
from aircatch.geometry.pinhole import intrinsics_from_fovy
from aircatch.messages import CameraIntrinsics
from aircatch.perception.ball_detector import BallDetector
from aircatch.perception.detection_metrics import evaluate_detections, iou_matrix, match_image
from aircatch.perception.range import estimate_from_detection
from aircatch.perception.yolo_dataset import (DatasetError, DecodeCount, iter_decoded, label_path,
                                              read_yolo_folder)

BALL_CLASS, DECOY_CLASS = 1, 2
#: Defaults where the folder has no dataset.json: the C920 at its 43.3 deg vertical view.
DEFAULT_FOVY_DEG = 43.3
DEFAULT_BALL_DIAMETER_M = 0.18


def _ball_extras(label_file: Path) -> list[tuple[float, float, float]]:
    """(distance_m, visible, d_px) of each class-1 line in file order; NaN where absent."""
    out = []
    if not label_file.is_file():
        return out
    for line in label_file.read_text(encoding="utf-8").splitlines():
        parts = line.split()
        if len(parts) < 5 or parts[0] not in ("1", "1.0"):
            continue
        vals = []
        for k in (5, 6, 7):
            try:
                vals.append(float(parts[k]) if len(parts) > k else math.nan)
            except ValueError as e:
                raise DatasetError(f"{label_file}: {line.strip()!r}: extra column {k + 1} is not a number") from e
        out.append(tuple(vals))
    return out


class DatasetMeta(BaseModel):
    """What :func:`evaluate_ball` reads of a folder's ``dataset.json`` (``aircatch dataset render``
    writes it); its other keys say how the set was made and are not read here."""

    model_config = ConfigDict(extra="ignore", frozen=True, allow_inf_nan=False)

    intrinsics: IntrinsicsConfig | None = None
    ball_diameter_m: PartSize = DEFAULT_BALL_DIAMETER_M


def _meta(root: Path) -> DatasetMeta:
    path = root / "dataset.json"
    if not path.is_file():
        return DatasetMeta()
    data = read_json(path, "data set description", DatasetError)
    if not isinstance(data, dict):
        raise DatasetError(f"{path}: a data set description must be a JSON object, got {type(data).__name__}")
    try:
        return DatasetMeta.model_validate(data)
    except ValidationError as e:
        raise DatasetError(f"{path}: {format_validation_error(e, '(dataset.json)')}") from None


def detection_boxes(dets, width: int, height: int) -> np.ndarray:
    """(N, 4) boxes (x0, y0, x1, y1) in px (pixel edges) of ball detections, clipped."""
    b = np.array([[d.u - d.diameter_px / 2 + 0.5, d.v - d.diameter_px / 2 + 0.5,
                   d.u + d.diameter_px / 2 + 0.5, d.v + d.diameter_px / 2 + 0.5] for d in dets]).reshape(-1, 4)
    b[:, [0, 2]] = np.clip(b[:, [0, 2]], 0, width)
    b[:, [1, 3]] = np.clip(b[:, [1, 3]], 0, height)
    return b


def evaluate_ball(data_dir: str | Path, detector: BallDetector | None = None, *,
                  iou_threshold: float = 0.5, intrinsics: CameraIntrinsics | None = None,
                  ball_diameter_m: float | None = None, near_m: float = 15.0,
                  min_diameter_px: float = 6.0, min_visible: float = 0.5) -> dict:
    """Detection and range figures of the ball detector on a YOLO folder (see the module).

    Returns a JSON-ready dict: the DetectionMetrics fields (at every detection the detector
    reports), ``ap50``, ``recall_min_size`` (balls >= ``min_diameter_px`` and >= ``min_visible``),
    ``range_error_median`` and ``range_error_median_near`` (relative, |r - r_true| / r_true, the
    latter within ``near_m``), with their counts, the share of frames with a false detection
    (a detection matching neither a ball nor a decoy ball) and the decoy detections.

    Raises
    ------
    DatasetError
        If the folder is missing, empty or has a malformed label file.
    """
    root = Path(data_dir)
    folder = read_yolo_folder(root)
    meta = _meta(root)
    D = ball_diameter_m or meta.ball_diameter_m
    if intrinsics is None and meta.intrinsics is not None:
        intrinsics = CameraIntrinsics(**meta.intrinsics.model_dump())
    det = detector or BallDetector()
    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    count = DecodeCount()
    per_image = []
    range_err, range_err_near = [], []
    n_sub = n_sub_hit = n_decoy = n_fp_frames = 0
    try:
        for sample, img in iter_decoded(folder.samples, count):
            H, W = img.shape[:2]
            K = intrinsics if intrinsics is not None else intrinsics_from_fovy(W, H, DEFAULT_FOVY_DEG)
            dets = det.detect(img)
            pb = detection_boxes(dets, W, H)
            sc = np.array([d.score for d in dets])
            gt = sample.boxes_xyxy(W, H, BALL_CLASS)
            decoys = sample.boxes_xyxy(W, H, DECOY_CLASS)
            if len(dets) and len(decoys):
                on_decoy = iou_matrix(pb, decoys).max(axis=1) >= iou_threshold
                on_ball = (iou_matrix(pb, gt).max(axis=1) >= iou_threshold) if len(gt) else np.zeros(len(dets), bool)
                drop = on_decoy & ~on_ball
                n_decoy += int(drop.sum())
                keep = ~drop
                dets = [d for d, k in zip(dets, keep) if k]
                pb, sc = pb[keep], sc[keep]
            per_image.append((pb, sc, gt))
            extras = _ball_extras(label_path(sample.image_path, root))
            if len(extras) != len(gt):
                extras = [(math.nan, math.nan, math.nan)] * len(gt)
            match = match_image(pb, sc, gt, iou_threshold)
            matched = {int(j): i for i, j in enumerate(match) if j >= 0}
            n_fp_frames += bool(np.any(match < 0))
            for j, (dist, vis, d_px) in enumerate(extras):
                size = d_px if math.isfinite(d_px) else (gt[j, 2] - gt[j, 0])
                if size >= min_diameter_px and (not math.isfinite(vis) or vis >= min_visible):
                    n_sub += 1
                    n_sub_hit += j in matched
                if j in matched and math.isfinite(dist) and dist > 0:
                    r = estimate_from_detection(K, dets[matched[j]], D).range_m
                    e = abs(r - dist) / dist
                    range_err.append(e)
                    if dist <= near_m:
                        range_err_near.append(e)
    finally:
        cv2.setNumThreads(threads)
    m = evaluate_detections(per_image, iou_threshold=iou_threshold, score_threshold=0.0)
    out = m.as_dict()
    out["ap50" if math.isclose(iou_threshold, 0.5) else f"ap{round(iou_threshold * 100)}"] = out["ap"]
    nan_none = lambda x: None if x is None or (isinstance(x, float) and math.isnan(x)) else x  # noqa: E731
    out.update({
        "recall_min_size": nan_none(n_sub_hit / n_sub if n_sub else math.nan),
        "n_gt_min_size": n_sub, "min_diameter_px": min_diameter_px, "min_visible": min_visible,
        "range_error_median": nan_none(float(np.median(range_err)) if range_err else math.nan),
        "n_range": len(range_err),
        "range_error_median_near": nan_none(float(np.median(range_err_near)) if range_err_near else math.nan),
        "n_range_near": len(range_err_near), "near_m": near_m,
        "n_decoy_detections": n_decoy,
        "false_positive_frame_rate": nan_none(n_fp_frames / m.n_images if m.n_images else math.nan),
        "n_frames_with_false_positive": n_fp_frames, "data": str(root), "n_corrupt_images": count.n_corrupt,
        "n_missing_labels": folder.n_missing_labels, "ball_diameter_m": D,
    })
    return out
