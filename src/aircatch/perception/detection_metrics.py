"""Detection metrics over axis-aligned boxes: precision, recall, AP at an IoU threshold, centre error.

Generic over what is detected (drones, balls...): every function takes boxes as (N, 4) arrays of
``x0, y0, x1, y1`` in pixels (any consistent unit works) and scores as (N,) arrays.  Pure numpy.

Matching (per image): predictions are taken in decreasing score; each takes the not yet matched
ground-truth box with which it has the highest IoU, if that IoU is at least the threshold (a true
positive); otherwise it is a false positive.  A ground-truth box matched by nobody is a false
negative.

Size ranges (COCO's "area ranges" and ignore regions, Lin et al., "Microsoft COCO", ECCV 2014,
and the cocoapi's ``evaluateImg``): with ``size_range=(lo, hi)``, a ground-truth box whose size
(its longer side) is outside ``[lo, hi)`` is *ignored*: it is not required (no false negative)
and a prediction that matches it is neither a true nor a false positive.  Predictions match the
boxes that count first and an ignored box only when no counted box is left for them.  A
prediction that matches nothing and whose own size is outside the range is ignored too, so that
AP over one range is not charged for the detections of objects of another.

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


def box_size(boxes: np.ndarray) -> np.ndarray:
    """Longer side of each (N, 4) ``x0, y0, x1, y1`` box -> (N,)."""
    b = _as_boxes(boxes, "boxes")
    return np.maximum(b[:, 2] - b[:, 0], b[:, 3] - b[:, 1])


def outside(sizes: np.ndarray, size_range: tuple[float, float] | None) -> np.ndarray:
    """Which of ``sizes`` lie outside ``[lo, hi)`` (none when ``size_range`` is None)."""
    sizes = np.asarray(sizes, dtype=np.float64)
    if size_range is None:
        return np.zeros(sizes.shape, dtype=bool)
    lo, hi = size_range
    return (sizes < lo) | (sizes >= hi)


def match_image(pred_boxes: np.ndarray, pred_scores: np.ndarray, gt_boxes: np.ndarray,
                iou_threshold: float = 0.5, gt_ignore: np.ndarray | None = None) -> np.ndarray:
    """Match one image's predictions to its ground truth.

    ``gt_ignore`` (M,) bool marks ground-truth boxes that are ignored (see the module): a
    prediction takes an ignored box only when no box that counts is left for it at the threshold.

    Returns
    -------
    (N,) int ndarray
        For each prediction (in the order given), the index of the ground-truth box it matched,
        or -1 for a prediction that matched none.
    """
    pred_boxes = _as_boxes(pred_boxes, "pred_boxes")
    gt_boxes = _as_boxes(gt_boxes, "gt_boxes")
    scores = np.asarray(pred_scores, dtype=np.float64).reshape(-1)
    if len(scores) != len(pred_boxes):
        raise ValueError(f"{len(pred_boxes)} boxes but {len(scores)} scores")
    ignore = np.zeros(len(gt_boxes), dtype=bool) if gt_ignore is None else np.asarray(gt_ignore, dtype=bool)
    if ignore.shape != (len(gt_boxes),):
        raise ValueError(f"{len(gt_boxes)} ground-truth boxes but {ignore.size} ignore flags")
    match = np.full(len(pred_boxes), -1, dtype=np.int64)
    if len(pred_boxes) == 0 or len(gt_boxes) == 0:
        return match
    iou = iou_matrix(pred_boxes, gt_boxes)
    taken = np.zeros(len(gt_boxes), dtype=bool)
    for i in np.argsort(-scores, kind="stable"):
        for pool in (~ignore, ignore):
            cand = np.where(taken | ~pool, -1.0, iou[i])
            j = int(np.argmax(cand))
            if cand[j] >= iou_threshold:
                match[i] = j
                taken[j] = True
                break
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
                        score_threshold: float = 0.5,
                        size_range: tuple[float, float] | None = None) -> DetectionMetrics:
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
    size_range : (lo, hi) or None
        Box sizes (longer side, px) that count; the others are ignored (see the module).
        ``n_gt`` and ``n_pred`` leave the ignored ones out.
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
        g_ign = outside(box_size(gb), size_range)
        p_out = outside(box_size(pb), size_range)
        n_gt += int(np.count_nonzero(~g_ign))
        m = match_image(pb, sc, gb, iou_threshold, g_ign)
        counted = _counted(m, g_ign, p_out)
        all_tp.append(m[counted] >= 0)
        all_scores.append(sc[counted])
        # Operating point: match again with only the kept predictions.
        keep = sc >= score_threshold
        mk = match_image(pb[keep], sc[keep], gb, iou_threshold, g_ign)
        ck = _counted(mk, g_ign, p_out[keep])
        n_pred += int(ck.sum())
        hit = (mk >= 0) & ck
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


def _counted(match: np.ndarray, gt_ignore: np.ndarray, pred_outside: np.ndarray) -> np.ndarray:
    """Predictions that count: those matching a counted box, and unmatched ones in the range."""
    on_ignored = (match >= 0) & gt_ignore[np.maximum(match, 0)] if len(gt_ignore) else np.zeros(len(match), bool)
    return ~on_ignored & ~((match < 0) & pred_outside)
