"""Drone detector: a small one-stage CNN run with ONNX Runtime (Tiny YOLO v3 in spirit).

The paper (Sec. 3.1) detects the target drone with Tiny YOLO v3 to get "an approximate area for
detecting the ball hanging from it" and to resolve several ball-like objects.  This module runs
the network trained by :mod:`aircatch.training.train_drone` (architecture in
:mod:`aircatch.training.drone_net`) and shipped as ``models/drone_detector.onnx`` with a JSON
sidecar ``models/drone_detector.json`` that holds the input size, strides, thresholds and how the
model was trained and measured.

Pipeline of :meth:`DroneDetector.detect`:

1. letterbox the (H, W, 3) uint8 RGB frame into the square network input (aspect kept, grey
   padding, centred), scale to [0, 1], NCHW;
2. ONNX Runtime returns one raw map (1, 5, S/s, S/s) per stride s listed in the sidecar (8, 16
   and 32 for the packaged model), in that order: objectness logit and the distances
   (l, t, r, b) from each cell centre to the box sides, ``d = s * softplus(raw)``;
3. :func:`decode_outputs` turns them into boxes and scores in frame pixels;
4. :func:`nms` keeps the best box of each overlapping group.

No torch here: only numpy, OpenCV and ONNX Runtime.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
import math
from pathlib import Path
import time

import cv2
import numpy as np

from aircatch.data_files import read_json
from aircatch.errors import AircatchError, FrameError

MODEL_DIR = Path(__file__).resolve().parent / "models"
DEFAULT_MODEL = MODEL_DIR / "drone_detector.onnx"
PAD_VALUE = 114  # letterbox grey, as in the YOLO family


class ModelError(AircatchError):
    """A detector model or its JSON sidecar is missing, unreadable or inconsistent."""


@dataclass(frozen=True)
class DroneDetection:
    """One detected drone: an axis-aligned box in the frame's pixel coordinates.

    Attributes
    ----------
    t : float or None
        Time of the frame (s), if the caller gave one.
    x0, y0, x1, y1 : float
        Box corners (px, image frame: x right, y down; x1 > x0, y1 > y0).
    score : float
        Detection confidence in [0, 1].
    """

    t: float | None
    x0: float
    y0: float
    x1: float
    y1: float
    score: float

    @property
    def cx(self) -> float:
        return 0.5 * (self.x0 + self.x1)

    @property
    def cy(self) -> float:
        return 0.5 * (self.y0 + self.y1)

    @property
    def width(self) -> float:
        return self.x1 - self.x0

    @property
    def height(self) -> float:
        return self.y1 - self.y0

    def as_xyxy(self) -> np.ndarray:
        return np.array([self.x0, self.y0, self.x1, self.y1])


# ---------------------------------------------------------------------------------------------
# Pre- and post-processing (shared with training)
# ---------------------------------------------------------------------------------------------

def check_frame(image: object) -> np.ndarray:
    """Return ``image`` if it is an (H, W, 3) uint8 array with H, W >= 8, else raise FrameError."""
    if not isinstance(image, np.ndarray):
        raise FrameError(f"frame must be a numpy array, got {type(image).__name__}")
    if image.dtype != np.uint8:
        raise FrameError(f"frame must be uint8, got {image.dtype}")
    if image.ndim != 3 or image.shape[2] != 3:
        raise FrameError(f"frame must be (H, W, 3) RGB, got shape {image.shape}")
    if image.shape[0] < 8 or image.shape[1] < 8:
        raise FrameError(f"frame is too small: {image.shape}")
    return image


@dataclass(frozen=True)
class Letterbox:
    """How a frame was mapped into the network input: ``x_in = x_frame * scale + pad_x``."""

    scale: float
    pad_x: float
    pad_y: float

    def to_frame(self, boxes: np.ndarray) -> np.ndarray:
        """(N, 4) boxes from input pixels back to frame pixels."""
        out = np.array(boxes, dtype=np.float64, copy=True).reshape(-1, 4)
        out[:, [0, 2]] = (out[:, [0, 2]] - self.pad_x) / self.scale
        out[:, [1, 3]] = (out[:, [1, 3]] - self.pad_y) / self.scale
        return out

    def to_input(self, boxes: np.ndarray) -> np.ndarray:
        """(N, 4) boxes from frame pixels to input pixels."""
        out = np.array(boxes, dtype=np.float64, copy=True).reshape(-1, 4)
        out[:, [0, 2]] = out[:, [0, 2]] * self.scale + self.pad_x
        out[:, [1, 3]] = out[:, [1, 3]] * self.scale + self.pad_y
        return out


def letterbox(image: np.ndarray, size: int) -> tuple[np.ndarray, Letterbox]:
    """Resize (H, W, 3) keeping the aspect ratio into a centred ``size`` x ``size`` canvas."""
    h, w = image.shape[:2]
    scale = min(size / w, size / h)
    nw, nh = max(1, round(w * scale)), max(1, round(h * scale))
    interp = cv2.INTER_AREA if scale < 1 else cv2.INTER_LINEAR
    resized = cv2.resize(image, (nw, nh), interpolation=interp)
    px, py = (size - nw) // 2, (size - nh) // 2
    canvas = np.full((size, size, 3), PAD_VALUE, dtype=np.uint8)
    canvas[py:py + nh, px:px + nw] = resized
    return canvas, Letterbox(scale=scale, pad_x=float(px), pad_y=float(py))


def to_tensor(canvas: np.ndarray) -> np.ndarray:
    """(S, S, 3) uint8 RGB -> (1, 3, S, S) float32 in [0, 1]."""
    return np.ascontiguousarray(canvas.transpose(2, 0, 1)[None], dtype=np.float32) / 255.0


def _softplus(x: np.ndarray) -> np.ndarray:
    return np.logaddexp(0.0, x)


def _sigmoid(x: np.ndarray) -> np.ndarray:
    return 0.5 * (1.0 + np.tanh(0.5 * x))


def decode_outputs(outputs: Sequence[np.ndarray], strides: Sequence[int],
                   score_threshold: float) -> tuple[np.ndarray, np.ndarray]:
    """Raw head maps -> boxes and scores in network-input pixels.

    Parameters
    ----------
    outputs : sequence of (1, 5, H_s, W_s) or (5, H_s, W_s) arrays
        One per stride: channel 0 objectness logit, channels 1-4 raw (l, t, r, b).
    strides : sequence of int
        The stride of each map (px of input per cell).
    score_threshold : float
        Cells with ``sigmoid(logit)`` below it are dropped.

    Returns
    -------
    boxes : (N, 4) float64, ``x0, y0, x1, y1`` in input pixels;  scores : (N,) float64.
    """
    if len(outputs) != len(strides):
        raise ModelError(f"{len(outputs)} output maps but {len(strides)} strides")
    all_boxes, all_scores = [], []
    for out, s in zip(outputs, strides):
        o = np.asarray(out, dtype=np.float64)
        if o.ndim == 4:
            o = o[0]
        if o.ndim != 3 or o.shape[0] != 5:
            raise ModelError(f"output map of stride {s} has shape {np.shape(out)}, "
                             "expected (1, 5, H, W)")
        score = _sigmoid(o[0])
        iy, ix = np.nonzero(score >= score_threshold)
        if len(iy) == 0:
            continue
        cx = (ix + 0.5) * s
        cy = (iy + 0.5) * s
        d = s * _softplus(o[1:5, iy, ix])  # (4, K): l, t, r, b
        all_boxes.append(np.stack([cx - d[0], cy - d[1], cx + d[2], cy + d[3]], axis=1))
        all_scores.append(score[iy, ix])
    if not all_boxes:
        return np.zeros((0, 4)), np.zeros(0)
    return np.concatenate(all_boxes), np.concatenate(all_scores)


def nms(boxes: np.ndarray, scores: np.ndarray, iou_threshold: float,
        max_detections: int | None = None) -> np.ndarray:
    """Greedy non-maximum suppression; returns kept indices in decreasing score.

    A box is dropped when its IoU with an already kept, higher-scoring box exceeds
    ``iou_threshold``.
    """
    boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
    scores = np.asarray(scores, dtype=np.float64).reshape(-1)
    order = np.argsort(-scores, kind="stable")
    area = np.clip(boxes[:, 2] - boxes[:, 0], 0, None) * np.clip(boxes[:, 3] - boxes[:, 1], 0, None)
    keep: list[int] = []
    while order.size:
        i = int(order[0])
        keep.append(i)
        if max_detections is not None and len(keep) >= max_detections:
            break
        rest = order[1:]
        ix0 = np.maximum(boxes[i, 0], boxes[rest, 0])
        iy0 = np.maximum(boxes[i, 1], boxes[rest, 1])
        ix1 = np.minimum(boxes[i, 2], boxes[rest, 2])
        iy1 = np.minimum(boxes[i, 3], boxes[rest, 3])
        inter = np.clip(ix1 - ix0, 0, None) * np.clip(iy1 - iy0, 0, None)
        union = area[i] + area[rest] - inter
        iou = np.where(union > 0, inter / np.maximum(union, 1e-12), 0.0)
        order = rest[iou <= iou_threshold]
    return np.array(keep, dtype=np.int64)


# ---------------------------------------------------------------------------------------------
# The detector
# ---------------------------------------------------------------------------------------------

def load_sidecar(model_path: Path) -> dict:
    """Read and check the JSON sidecar next to an ONNX model."""
    path = model_path.with_suffix(".json")
    meta = read_json(path, "the model sidecar", ModelError)
    if not isinstance(meta, dict):
        raise ModelError(f"model sidecar {path} is not a JSON object")
    for key in ("input_size", "strides", "score_threshold", "nms_iou_threshold"):
        if key not in meta:
            raise ModelError(f"model sidecar {path} lacks '{key}'")
    return meta


def sidecar_architecture(model_path: Path) -> dict:
    """The network's shape as the sidecar of an exported model records it: DroneNet's keyword
    arguments (``widths``, ``blocks``, ``neck``, ``neck8``), each checked, for training to start
    from that model.  A two-level model's sidecar has no ``neck8``: it is left out."""
    path = model_path.with_suffix(".json")
    arch = load_sidecar(model_path).get("architecture")
    if not isinstance(arch, dict):
        raise ModelError(f"model sidecar {path} has no 'architecture' object")

    def int_list(key: str, lo: int) -> tuple[int, ...]:
        v = arch.get(key)
        if not isinstance(v, list) or not v or not all(type(x) is int and x >= lo for x in v):
            raise ModelError(f"model sidecar {path}: architecture.{key} must be a list of integers >= {lo}, "
                             f"not {v!r}")
        return tuple(v)

    def positive_int(key: str) -> int:
        v = arch.get(key)
        if type(v) is not int or v < 1:
            raise ModelError(f"model sidecar {path}: architecture.{key} must be an integer >= 1, not {v!r}")
        return v

    out = {"widths": int_list("widths", 1), "blocks": int_list("blocks", 0),
           "neck": positive_int("neck")}
    if len(out["blocks"]) != len(out["widths"]):
        raise ModelError(f"model sidecar {path}: architecture.blocks has {len(out['blocks'])} entries "
                         f"for {len(out['widths'])} widths")
    if "neck8" in arch:
        out["neck8"] = positive_int("neck8")
    return out


class DroneDetector:
    """Detect drones in RGB frames with the packaged (or a given) ONNX model.

    Parameters
    ----------
    model_path : path, optional
        ONNX file; its sidecar is the same path with ``.json``.  Default: the packaged model.
    score_threshold, nms_iou_threshold : float, optional
        Override the sidecar's values.
    max_detections : int
        At most this many boxes per frame.
    num_threads : int
        ONNX Runtime intra-op threads (1 by default: the onboard computer runs other work).
    """

    def __init__(self, model_path: str | Path | None = None, *,
                 score_threshold: float | None = None,
                 nms_iou_threshold: float | None = None,
                 max_detections: int = 20, num_threads: int = 1) -> None:
        import onnxruntime as ort

        self.model_path = Path(model_path) if model_path is not None else DEFAULT_MODEL
        if not self.model_path.is_file():
            raise ModelError(f"drone detector model {self.model_path} not found")
        self.meta = load_sidecar(self.model_path)
        self.input_size = int(self.meta["input_size"])
        self.strides = [int(s) for s in self.meta["strides"]]
        self.score_threshold = float(self.meta["score_threshold"] if score_threshold is None
                                     else score_threshold)
        self.nms_iou_threshold = float(self.meta["nms_iou_threshold"] if nms_iou_threshold is None
                                       else nms_iou_threshold)
        if not 0.0 <= self.score_threshold <= 1.0:
            raise ModelError(f"score_threshold must be in [0, 1], got {self.score_threshold}")
        if not 0.0 < self.nms_iou_threshold <= 1.0:
            raise ModelError(f"nms_iou_threshold must be in (0, 1], got {self.nms_iou_threshold}")
        self.max_detections = int(max_detections)
        so = ort.SessionOptions()
        so.intra_op_num_threads = int(num_threads)
        so.inter_op_num_threads = 1
        so.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
        so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        try:
            self._session = ort.InferenceSession(str(self.model_path), so,
                                                 providers=["CPUExecutionProvider"])
        except Exception as e:  # onnxruntime raises its own exception types
            raise ModelError(f"cannot load ONNX model {self.model_path}: {e}") from e
        inp = self._session.get_inputs()
        if len(inp) != 1 or list(inp[0].shape)[1:] != [3, self.input_size, self.input_size]:
            raise ModelError(f"model input {[i.shape for i in inp]} does not match the sidecar's "
                             f"input_size {self.input_size}")
        self._input_name = inp[0].name
        # The maps are decoded in the sidecar's stride order: a map of the wrong size for its
        # stride would put every box at the wrong place without any other error.
        shapes = [list(o.shape) for o in self._session.get_outputs()]
        expected = [[1, 5, self.input_size // s, self.input_size // s] for s in self.strides]
        if shapes != expected:
            raise ModelError(f"model outputs {shapes} do not match the sidecar's strides "
                             f"{self.strides} (expected {expected})")

    def raw_outputs(self, image: np.ndarray) -> tuple[list[np.ndarray], Letterbox]:
        """Letterbox and run the network; returns the raw maps and the letterbox transform."""
        check_frame(image)
        canvas, lb = letterbox(image, self.input_size)
        outs = self._session.run(None, {self._input_name: to_tensor(canvas)})
        return outs, lb

    def detect_arrays(self, image: np.ndarray,
                      score_threshold: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Boxes (N, 4) ``x0, y0, x1, y1`` in frame pixels and scores (N,), best first."""
        thr = self.score_threshold if score_threshold is None else float(score_threshold)
        outs, lb = self.raw_outputs(image)
        boxes, scores = decode_outputs(outs, self.strides, thr)
        keep = nms(boxes, scores, self.nms_iou_threshold, self.max_detections)
        boxes = lb.to_frame(boxes[keep])
        h, w = image.shape[:2]
        boxes[:, [0, 2]] = np.clip(boxes[:, [0, 2]], 0, w)
        boxes[:, [1, 3]] = np.clip(boxes[:, [1, 3]], 0, h)
        scores = scores[keep]
        ok = (boxes[:, 2] > boxes[:, 0]) & (boxes[:, 3] > boxes[:, 1])
        return boxes[ok], scores[ok]

    def detect(self, image: np.ndarray, t: float | None = None) -> list[DroneDetection]:
        """Detect drones in an (H, W, 3) uint8 RGB frame.

        Raises
        ------
        FrameError
            If the frame is not an (H, W, 3) uint8 array of at least 8 x 8 px.
        """
        boxes, scores = self.detect_arrays(image)
        return [DroneDetection(t, float(b[0]), float(b[1]), float(b[2]), float(b[3]), float(s))
                for b, s in zip(boxes, scores)]


# ---------------------------------------------------------------------------------------------
# Benchmark and evaluation
# ---------------------------------------------------------------------------------------------

def bench_drone(n: int = 50, detector: DroneDetector | None = None,
                width: int = 640, height: int = 480, seed: int = 0) -> dict:
    """Frames per second of the whole detector (letterbox, ONNX, decode, NMS) on one frame size.

    Uses one ONNX Runtime thread unless ``detector`` is given.  Wall-clock timing: a measurement
    for a benchmark command, never for a test assertion.
    """
    if n < 1:
        raise ValueError("n must be >= 1")
    det = detector if detector is not None else DroneDetector(num_threads=1)
    rng = np.random.default_rng(seed)
    frame = rng.integers(0, 256, size=(height, width, 3), dtype=np.uint8)
    frame = cv2.GaussianBlur(frame, (0, 0), 3.0)
    for _ in range(3):  # warm-up
        det.detect(frame)
    times = []
    for _ in range(n):
        t0 = time.perf_counter()
        det.detect(frame)
        times.append(time.perf_counter() - t0)
    ms = np.array(times) * 1e3
    return {
        "fps": float(1e3 / ms.mean()),
        "ms_mean": float(ms.mean()),
        "ms_median": float(np.median(ms)),
        "ms_p95": float(np.percentile(ms, 95)),
        "n": n,
        "frame": [width, height],
        "input_size": det.input_size,
        "threads": det._session.get_session_options().intra_op_num_threads,
        "model": str(det.model_path),
    }


#: Box-size bins (longer side, px of the evaluated frame) of the AP-by-size breakdown.
SIZE_BINS_PX = (0.0, 16.0, 32.0, 64.0, math.inf)


def evaluate_drone(data_dir: str | Path, detector: DroneDetector | None = None, *,
                   class_id: int = 0, iou_threshold: float = 0.5,
                   score_threshold: float | None = None,
                   ap_score_floor: float = 0.01, min_size_px: float = 0.0) -> dict:
    """Precision, recall, AP50 and median centre error of the detector on a YOLO folder.

    The detector runs once per image with a score floor of ``ap_score_floor`` (so that AP sees
    the ranking); precision, recall and the centre error are taken at ``score_threshold`` (the
    model's operating threshold by default).  Ground-truth boxes whose longer side is under
    ``min_size_px`` are ignored, and so are unmatched detections that small (COCO's size-range
    rule, :mod:`aircatch.perception.detection_metrics`).

    Returns a JSON-ready dict: the :class:`DetectionMetrics` fields plus ``ap50`` (= ``ap``),
    ``ap_by_size`` (AP and box count over each :data:`SIZE_BINS_PX` bin, whatever
    ``min_size_px``), the data folder, the number of corrupt images skipped and the model path.

    Raises
    ------
    DatasetError
        If the folder is missing, empty or has a malformed label file.
    """
    from aircatch.perception.detection_metrics import evaluate_detections
    from aircatch.perception.yolo_dataset import DecodeCount, iter_decoded, read_yolo_folder

    folder = read_yolo_folder(data_dir)
    det = detector if detector is not None else DroneDetector()
    thr = det.score_threshold if score_threshold is None else float(score_threshold)
    count = DecodeCount()
    per_image = []
    for sample, img in iter_decoded(folder.samples, count):
        boxes, scores = det.detect_arrays(img, score_threshold=min(ap_score_floor, thr))
        gt = sample.boxes_xyxy(img.shape[1], img.shape[0], class_id)
        per_image.append((boxes, scores, gt))
    rng = (float(min_size_px), math.inf) if min_size_px > 0 else None
    m = evaluate_detections(per_image, iou_threshold=iou_threshold, score_threshold=thr, size_range=rng)
    out = m.as_dict()
    out["ap50" if math.isclose(iou_threshold, 0.5) else f"ap{round(iou_threshold * 100)}"] = out["ap"]
    by_size = []
    for lo, hi in zip(SIZE_BINS_PX[:-1], SIZE_BINS_PX[1:]):
        b = evaluate_detections(per_image, iou_threshold=iou_threshold, score_threshold=thr, size_range=(lo, hi))
        by_size.append({"min_px": lo, "max_px": None if math.isinf(hi) else hi,
                        "ap": b.as_dict()["ap"], "n_gt": b.n_gt})
    out.update({"min_size_px": float(min_size_px), "ap_by_size": by_size,
                "data": str(folder.root), "n_corrupt_images": count.n_corrupt,
                "n_missing_labels": folder.n_missing_labels, "model": str(det.model_path)})
    return out
