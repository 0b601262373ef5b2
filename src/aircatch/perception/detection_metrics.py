"""Detection metrics over axis-aligned boxes: precision, recall, AP at an IoU threshold, centre error.

Generic over what is detected (drones, balls...): every function takes boxes as (N, 4) arrays of
``x0, y0, x1, y1`` in pixels (any consistent unit works) and scores as (N,) arrays.  Pure numpy.

Matching (per image): predictions are taken in decreasing score; each takes the not yet matched
ground-truth box with which it has the highest IoU, if that IoU is at least the threshold (a true
positive); otherwise it is a false positive.  A ground-truth box matched by nobody is a false
negative.

AP is the PASCAL VOC 2010+ "all points" interpolated average precision: the area under the
precision-recall curve after making precision monotonically non-increasing in recall,

    AP = sum_k (r_k - r_{k-1}) * max_{r >= r_k} p(r)

(Everingham et al., "The PASCAL Visual Object Classes Challenge", IJCV 2010, Sec. 4.2, and the
VOC2010 development kit).  AP50 is this AP with IoU threshold 0.5.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import asdict, dataclass
import math

import numpy as np


def _as_boxes(b: np.ndarray | Iterable, name: str) -> np.ndarray:
    a = np.asarray(b, dtype=np.float64)
    if a.size == 0:
        return np.zeros((0, 4))
    if a.ndim != 2 or a.shape[1] != 4:
        raise ValueError(f"{name} must be an (N, 4) array of x0, y0, x1, y1; got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} holds a non-finite value")
    return a


def iou_matrix(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """IoU of every box of ``a`` (N, 4) with every box of ``b`` (M, 4) -> (N, M).

    Boxes are ``x0, y0, x1, y1``; a degenerate box (zero area) has IoU 0 with everything.
    """
    a = _as_boxes(a, "a")
    b = _as_boxes(b, "b")
    if len(a) == 0 or len(b) == 0:
        return np.zeros((len(a), len(b)))
    ix0 = np.maximum(a[:, None, 0], b[None, :, 0])
    iy0 = np.maximum(a[:, None, 1], b[None, :, 1])
    ix1 = np.minimum(a[:, None, 2], b[None, :, 2])
    iy1 = np.minimum(a[:, None, 3], b[None, :, 3])
    inter = np.clip(ix1 - ix0, 0, None) * np.clip(iy1 - iy0, 0, None)
    area_a = np.clip(a[:, 2] - a[:, 0], 0, None) * np.clip(a[:, 3] - a[:, 1], 0, None)
    area_b = np.clip(b[:, 2] - b[:, 0], 0, None) * np.clip(b[:, 3] - b[:, 1], 0, None)
    union = area_a[:, None] + area_b[None, :] - inter
    with np.errstate(invalid="ignore", divide="ignore"):
        iou = np.where(union > 0, inter / union, 0.0)
    return iou


def match_image(pred_boxes: np.ndarray, pred_scores: np.ndarray, gt_boxes: np.ndarray,
                iou_threshold: float = 0.5) -> np.ndarray:
    """Match one image's predictions to its ground truth.

    Returns
    -------
    (N,) int ndarray
        For each prediction (in the order given), the index of the ground-truth box it matched,
        or -1 for a false positive.
    """
    pred_boxes = _as_boxes(pred_boxes, "pred_boxes")
    gt_boxes = _as_boxes(gt_boxes, "gt_boxes")
    scores = np.asarray(pred_scores, dtype=np.float64).reshape(-1)
    if len(scores) != len(pred_boxes):
        raise ValueError(f"{len(pred_boxes)} boxes but {len(scores)} scores")
    match = np.full(len(pred_boxes), -1, dtype=np.int64)
    if len(pred_boxes) == 0 or len(gt_boxes) == 0:
        return match
    iou = iou_matrix(pred_boxes, gt_boxes)
    taken = np.zeros(len(gt_boxes), dtype=bool)
    for i in np.argsort(-scores, kind="stable"):
        cand = np.where(taken, -1.0, iou[i])
        j = int(np.argmax(cand))
        if cand[j] >= iou_threshold:
            match[i] = j
            taken[j] = True
    return match


def average_precision(tp: np.ndarray, scores: np.ndarray, n_gt: int) -> float:
    """All-points interpolated AP from per-prediction TP flags pooled over a data set.

    Parameters
    ----------
    tp : (N,) bool
        Whether each prediction is a true positive.
    scores : (N,) float
        The predictions' scores (ranking order).
    n_gt : int
        Number of ground-truth boxes in the data set.

    Returns NaN when there is no ground truth.
    """
    if n_gt <= 0:
        return math.nan
    tp = np.asarray(tp, dtype=bool).reshape(-1)
    scores = np.asarray(scores, dtype=np.float64).reshape(-1)
    if len(tp) == 0:
        return 0.0
    order = np.argsort(-scores, kind="stable")
    tp = tp[order]
    ctp = np.cumsum(tp)
    cfp = np.cumsum(~tp)
    recall = ctp / n_gt
    precision = ctp / np.maximum(ctp + cfp, 1e-12)
    # VOC: pad, make precision monotone (envelope from the right), sum over recall steps.
    mrec = np.concatenate([[0.0], recall, [1.0]])
    mpre = np.concatenate([[0.0], precision, [0.0]])
    mpre = np.maximum.accumulate(mpre[::-1])[::-1]
    idx = np.where(mrec[1:] != mrec[:-1])[0]
    return float(np.sum((mrec[idx + 1] - mrec[idx]) * mpre[idx + 1]))


@dataclass(frozen=True)
class DetectionMetrics:
    """Detection quality over a data set.

    ``precision``, ``recall`` and the centre error are at ``score_threshold``; ``ap`` uses every
    prediction.  Undefined values (no prediction, no ground truth) are NaN.
    """

    precision: float
    recall: float
    ap: float                       # AP at iou_threshold (AP50 for 0.5)
    median_centre_error_px: float   # over true positives at score_threshold
    iou_threshold: float
    score_threshold: float
    n_images: int
    n_gt: int
    n_pred: int                     # predictions at or above score_threshold
    n_tp: int

    def as_dict(self) -> dict:
        """Plain dict for JSON (NaN -> None)."""
        return {k: (None if isinstance(v, float) and math.isnan(v) else v)
                for k, v in asdict(self).items()}


def evaluate_detections(images: Iterable[tuple[np.ndarray, np.ndarray, np.ndarray]],
                        iou_threshold: float = 0.5,
                        score_threshold: float = 0.5) -> DetectionMetrics:
    """Pool per-image results into :class:`DetectionMetrics`.

    Parameters
    ----------
    images : iterable of (pred_boxes (N, 4), pred_scores (N,), gt_boxes (M, 4))
        One entry per image, boxes as ``x0, y0, x1, y1``.  Give every prediction the detector
        makes (run it with a low score threshold) so that AP sees the whole ranking.
    iou_threshold : float
        Minimum IoU for a match (0.5 gives AP50).
    score_threshold : float
        Operating point for precision, recall and centre error.
    """
    all_tp: list[np.ndarray] = []
    all_scores: list[np.ndarray] = []
    centre_err: list[float] = []
    n_gt = n_images = n_pred = n_tp = n_gt_hit = 0
    for pred_boxes, pred_scores, gt_boxes in images:
        pb = _as_boxes(pred_boxes, "pred_boxes")
        gb = _as_boxes(gt_boxes, "gt_boxes")
        sc = np.asarray(pred_scores, dtype=np.float64).reshape(-1)
        n_images += 1
        n_gt += len(gb)
        m = match_image(pb, sc, gb, iou_threshold)
        all_tp.append(m >= 0)
        all_scores.append(sc)
        # Operating point: match again with only the kept predictions.
        keep = sc >= score_threshold
        mk = match_image(pb[keep], sc[keep], gb, iou_threshold)
        n_pred += int(keep.sum())
        hit = mk >= 0
        n_tp += int(hit.sum())
        n_gt_hit += int(hit.sum())
        if hit.any():
            p = pb[keep][hit]
            g = gb[mk[hit]]
            dc = (p[:, 0:2] + p[:, 2:4]) / 2 - (g[:, 0:2] + g[:, 2:4]) / 2
            centre_err.extend(np.hypot(dc[:, 0], dc[:, 1]).tolist())
    tp = np.concatenate(all_tp) if all_tp else np.zeros(0, dtype=bool)
    scores = np.concatenate(all_scores) if all_scores else np.zeros(0)
    return DetectionMetrics(
        precision=n_tp / n_pred if n_pred else math.nan,
        recall=n_gt_hit / n_gt if n_gt else math.nan,
        ap=average_precision(tp, scores, n_gt),
        median_centre_error_px=float(np.median(centre_err)) if centre_err else math.nan,
        iou_threshold=iou_threshold,
        score_threshold=score_threshold,
        n_images=n_images,
        n_gt=n_gt,
        n_pred=n_pred,
        n_tp=n_tp,
    )
