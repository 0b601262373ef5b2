"""Train the drone detector (:class:`aircatch.training.drone_net.DroneNet`) and export it to ONNX.

Usage (one CPU thread, the command that produced the shipped model is in its JSON sidecar)::

    OMP_NUM_THREADS=1 python -m aircatch.training.train_drone \
        --data /work/shared/data/drones-real/train --val /work/shared/data/drones-real/val \
        --epochs 100 --imgsz 320 --seed 0 --out src/aircatch/perception/models/drone_detector.onnx

``--data`` may be repeated to mix several YOLO folders (real photos, simulator renders...);
only class-0 (drone) boxes are used, so the ball lines of ``aircatch dataset render`` sets are
ignored.  ``--init CHECKPOINT`` fine-tunes from the weights of an earlier ``--checkpoint``;
``--init-onnx MODEL`` from an exported model (:mod:`aircatch.training.onnx_init`: batch norms
rebuilt from the folded convolutions; layers the file lacks, such as a head added since, start
fresh).

Method
------
* Data: every training image is decoded once and cached in memory, shrunk so that its longer
  side is at most ``1.5 * imgsz``.
* Augmentation (numpy/OpenCV, seeded ``numpy.random.Generator``): with probability
  ``--mosaic`` a 4-image mosaic (each image shrunk into one quadrant: small drones), otherwise
  one image at a random scale (0.45-1.6 of the letterbox fit, mild aspect jitter) and random
  position (padding or cropping); horizontal flip; HSV jitter; occasional blur, noise and
  grey-scale.  Boxes cut to less than 30 % of their area by a crop are dropped.
* Targets (FCOS-style, anchor-free, Tian et al. 2019): a box is assigned to the levels whose
  :data:`LEVEL_RANGES` hold its size ``sqrt(w h)`` (input px; the size FPN assigns levels by,
  Lin et al. 2017, Eq. 1, so that a thin box -- a drone seen edge-on, 30 x 4 px -- goes to the
  fine stride-8 level its height needs rather than by its width); on a level, the
  positive cells are those whose centre lies inside the box and within 2.5 strides of the box
  centre, plus always the cell containing the centre.  A cell claimed by several boxes takes the
  smallest one.
* Loss: ``(5 * sum_pos (1 - GIoU) + sum_all BCE(obj, IoU-target)) / n_pos``; the objectness
  target of a positive is the (detached) IoU of its predicted box with its box (YOLOv5/
  VarifocalNet-style quality target), 0 elsewhere.
* AdamW, linear warm-up then cosine decay, weight EMA; bf16 autocast on CPUs that have it.
* Export: the EMA model in fp32 to ONNX (opset 17, fixed input 1x3xSxS); the whole
  ONNX Runtime pipeline (:class:`aircatch.perception.drone_detector.DroneDetector`) is then
  evaluated on ``--val`` and benchmarked, and the results are written into the JSON sidecar.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
import json
import math
import os
from pathlib import Path
import platform
import shlex
import sys
import time

import cv2
import numpy as np
import torch
import torch.nn.functional as F

from aircatch.perception.detection_metrics import DetectionMetrics, evaluate_detections
from aircatch.perception.drone_detector import (PAD_VALUE, ModelError, decode_outputs, letterbox, nms,
                                                sidecar_architecture)
from aircatch.perception.yolo_dataset import DecodeCount, iter_decoded, read_yolo_folder
from aircatch.training.drone_net import STRIDES, DroneNet
from aircatch.training.onnx_init import init_from_onnx

#: Ranges of box size sqrt(w h) (input px) each level learns (FCOS's per-level size ranges,
#: overlapping so that boxes near a boundary train both levels).  The stride-16/32 boundary
#: keeps the earlier longer-side one (128/96 px) for drones of aspect about 1.7.
LEVEL_RANGES = {8: (0.0, 48.0), 16: (24.0, 96.0), 32: (72.0, math.inf)}
CENTRE_RADIUS = 2.5  # strides, FCOS "center sampling"
BOX_WEIGHT = 5.0
MIN_VISIBLE = 0.3    # fraction of a box's area that must stay inside a crop


# ---------------------------------------------------------------------------------------------
# Data
# ---------------------------------------------------------------------------------------------

@dataclass
class CachedImage:
    image: np.ndarray   # (h, w, 3) uint8 RGB, longer side <= cache size
    boxes: np.ndarray   # (N, 4) x0 y0 x1 y1 in this image's pixels


def load_training_set(folders: list[str], cache_side: int, class_id: int = 0,
                      log=print) -> list[CachedImage]:
    """Decode and shrink every image of the given YOLO folders."""
    out: list[CachedImage] = []
    for f in folders:
        folder = read_yolo_folder(f)
        count = DecodeCount()
        for sample, img in iter_decoded(folder.samples, count):
            h, w = img.shape[:2]
            boxes = sample.boxes_xyxy(w, h, class_id)
            s = min(1.0, cache_side / max(h, w))
            if s < 1.0:
                img = cv2.resize(img, (round(w * s), round(h * s)), interpolation=cv2.INTER_AREA)
                boxes = boxes * s
            out.append(CachedImage(np.ascontiguousarray(img), boxes.astype(np.float32)))
        log(f"{folder.summary()}; {count.n_corrupt} corrupt images skipped")
    if not out:
        raise SystemExit("no training image could be read")
    return out


def _paste(canvas: np.ndarray, src: np.ndarray, boxes: np.ndarray, sx: float, sy: float,
           ox: int, oy: int, region: tuple[int, int, int, int]) -> np.ndarray:
    """Resize ``src`` by (sx, sy), paste its top-left at (ox, oy) into ``canvas`` within
    ``region`` (x0, y0, x1, y1); returns the boxes that stay visible enough, in canvas px."""
    h, w = src.shape[:2]
    nw, nh = max(1, round(w * sx)), max(1, round(h * sy))
    interp = cv2.INTER_AREA if sx * sy < 1.0 else cv2.INTER_LINEAR
    rs = cv2.resize(src, (nw, nh), interpolation=interp)
    rx0, ry0, rx1, ry1 = region
    x0, y0 = max(ox, rx0), max(oy, ry0)
    x1, y1 = min(ox + nw, rx1), min(oy + nh, ry1)
    if x1 > x0 and y1 > y0:
        canvas[y0:y1, x0:x1] = rs[y0 - oy:y1 - oy, x0 - ox:x1 - ox]
    if len(boxes) == 0:
        return np.zeros((0, 4), np.float32)
    b = boxes * np.array([sx, sy, sx, sy], np.float32) + np.array([ox, oy, ox, oy], np.float32)
    area = (b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1])
    c = b.copy()
    c[:, [0, 2]] = np.clip(c[:, [0, 2]], max(rx0, x0), min(rx1, x1))
    c[:, [1, 3]] = np.clip(c[:, [1, 3]], max(ry0, y0), min(ry1, y1))
    cw, ch = c[:, 2] - c[:, 0], c[:, 3] - c[:, 1]
    keep = (cw >= 2) & (ch >= 2) & (cw * ch >= MIN_VISIBLE * np.maximum(area, 1e-6))
    return c[keep]


class Augmenter:
    """Random training samples of size ``imgsz`` from the cached images (seeded)."""

    def __init__(self, data: list[CachedImage], imgsz: int, rng: np.random.Generator,
                 mosaic: float = 0.5, scale: tuple[float, float] = (0.45, 1.6)) -> None:
        self.data, self.S, self.rng = data, imgsz, rng
        self.mosaic, self.scale = mosaic, scale

    def _single(self, k: int, canvas: np.ndarray, region: tuple[int, int, int, int],
                scale: tuple[float, float]) -> np.ndarray:
        rng = self.rng
        item = self.data[k]
        h, w = item.image.shape[:2]
        rw, rh = region[2] - region[0], region[3] - region[1]
        fit = min(rw / w, rh / h)
        s = fit * math.exp(rng.uniform(math.log(scale[0]), math.log(scale[1])))
        a = math.exp(rng.uniform(-0.15, 0.15))
        sx, sy = s * a, s / a
        nw, nh = w * sx, h * sy
        jx, jy = 0.1 * nw, 0.1 * nh
        ox = region[0] + rng.uniform(min(0.0, rw - nw) - jx, max(0.0, rw - nw) + jx)
        oy = region[1] + rng.uniform(min(0.0, rh - nh) - jy, max(0.0, rh - nh) + jy)
        return _paste(canvas, item.image, item.boxes, sx, sy, round(ox), round(oy), region)

    def sample(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """One augmented (S, S, 3) uint8 RGB image and its (N, 4) boxes, built around image k."""
        rng, S = self.rng, self.S
        canvas = np.full((S, S, 3), PAD_VALUE, np.uint8)
        if rng.random() < self.mosaic:
            xc, yc = int(rng.uniform(0.3, 0.7) * S), int(rng.uniform(0.3, 0.7) * S)
            regions = [(0, 0, xc, yc), (xc, 0, S, yc), (0, yc, xc, S), (xc, yc, S, S)]
            ks = [k] + list(rng.integers(0, len(self.data), 3))
            parts = [self._single(int(kk), canvas, r, (0.5, 1.2)) for kk, r in zip(ks, regions)]
            boxes = np.concatenate(parts)
        else:
            boxes = self._single(k, canvas, (0, 0, S, S), self.scale)
        if rng.random() < 0.5:
            canvas = np.ascontiguousarray(canvas[:, ::-1])
            boxes = boxes.copy()
            boxes[:, [0, 2]] = S - boxes[:, [2, 0]]
        canvas = self._photometric(canvas)
        return canvas, boxes.astype(np.float32)

    def _photometric(self, img: np.ndarray) -> np.ndarray:
        rng = self.rng
        # HSV jitter (YOLOv5's hsv_h/s/v = 0.015/0.7/0.4), applied through look-up tables.
        hg, sg, vg = rng.uniform(-1, 1, 3) * np.array([0.015, 0.6, 0.4]) + np.array([0, 1, 1])
        hsv = cv2.cvtColor(img, cv2.COLOR_RGB2HSV)
        x = np.arange(256, dtype=np.float32)
        lut_h = ((x + hg * 180) % 180).astype(np.uint8)
        lut_s = np.clip(x * sg, 0, 255).astype(np.uint8)
        lut_v = np.clip(x * vg, 0, 255).astype(np.uint8)
        hsv = cv2.merge((cv2.LUT(hsv[..., 0], lut_h), cv2.LUT(hsv[..., 1], lut_s),
                         cv2.LUT(hsv[..., 2], lut_v)))
        img = cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)
        if rng.random() < 0.05:
            g = cv2.cvtColor(img, cv2.COLOR_RGB2GRAY)
            img = cv2.merge((g, g, g))
        if rng.random() < 0.2:
            img = cv2.GaussianBlur(img, (0, 0), rng.uniform(0.5, 1.5))
        if rng.random() < 0.2:
            noise = rng.normal(0.0, rng.uniform(2.0, 8.0), img.shape)
            img = np.clip(img + noise, 0, 255).astype(np.uint8)
        return img


def to_batch(images: list[np.ndarray]) -> torch.Tensor:
    x = np.stack(images).transpose(0, 3, 1, 2)
    return torch.from_numpy(np.ascontiguousarray(x)).float().div_(255.0)


# ---------------------------------------------------------------------------------------------
# Targets and loss
# ---------------------------------------------------------------------------------------------

@dataclass
class Grid:
    centres: torch.Tensor  # (C, 2) cell centres, input px
    stride: torch.Tensor   # (C,)
    lo: torch.Tensor       # (C,) level size range
    hi: torch.Tensor


def make_grid(imgsz: int, strides=STRIDES) -> Grid:
    cs, st, lo, hi = [], [], [], []
    for s in strides:
        n = imgsz // s
        ys, xs = torch.meshgrid(torch.arange(n), torch.arange(n), indexing="ij")
        cs.append(torch.stack([(xs.flatten() + 0.5) * s, (ys.flatten() + 0.5) * s], 1).float())
        st.append(torch.full((n * n,), float(s)))
        lo.append(torch.full((n * n,), LEVEL_RANGES[s][0]))
        hi.append(torch.full((n * n,), LEVEL_RANGES[s][1]))
    return Grid(torch.cat(cs), torch.cat(st), torch.cat(lo), torch.cat(hi))


def assign(grid: Grid, gt: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """FCOS-style assignment: (positive cell indices, index of the box each one learns)."""
    cx, cy = grid.centres[:, 0:1], grid.centres[:, 1:2]          # (C, 1)
    s = grid.stride[:, None]
    gcx, gcy = (gt[:, 0] + gt[:, 2]) / 2, (gt[:, 1] + gt[:, 3]) / 2  # (M,)
    side = torch.sqrt((gt[:, 2] - gt[:, 0]) * (gt[:, 3] - gt[:, 1]))
    in_range = (side[None] >= grid.lo[:, None]) & (side[None] <= grid.hi[:, None])
    inside = (cx > gt[:, 0]) & (cx < gt[:, 2]) & (cy > gt[:, 1]) & (cy < gt[:, 3])
    near = ((cx - gcx).abs() < CENTRE_RADIUS * s) & ((cy - gcy).abs() < CENTRE_RADIUS * s)
    centre_cell = ((cx - gcx).abs() <= s / 2) & ((cy - gcy).abs() <= s / 2)
    cand = in_range & ((inside & near) | centre_cell)
    area = ((gt[:, 2] - gt[:, 0]) * (gt[:, 3] - gt[:, 1]))[None].expand_as(cand)
    area = torch.where(cand, area, torch.full_like(area, math.inf))
    best_area, best = area.min(dim=1)
    pos = torch.nonzero(torch.isfinite(best_area)).squeeze(1)
    return pos, best[pos]


def giou_iou(a: torch.Tensor, b: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Generalised IoU and IoU of paired boxes (N, 4) xyxy (Rezatofighi et al. 2019)."""
    ix0, iy0 = torch.maximum(a[:, 0], b[:, 0]), torch.maximum(a[:, 1], b[:, 1])
    ix1, iy1 = torch.minimum(a[:, 2], b[:, 2]), torch.minimum(a[:, 3], b[:, 3])
    inter = (ix1 - ix0).clamp(min=0) * (iy1 - iy0).clamp(min=0)
    area_a = (a[:, 2] - a[:, 0]) * (a[:, 3] - a[:, 1])
    area_b = (b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1])
    union = area_a + area_b - inter + 1e-7
    iou = inter / union
    ex0, ey0 = torch.minimum(a[:, 0], b[:, 0]), torch.minimum(a[:, 1], b[:, 1])
    ex1, ey1 = torch.maximum(a[:, 2], b[:, 2]), torch.maximum(a[:, 3], b[:, 3])
    hull = (ex1 - ex0) * (ey1 - ey0) + 1e-7
    return iou - (hull - union) / hull, iou


def flatten_outputs(outs: tuple[torch.Tensor, ...]) -> torch.Tensor:
    """[(B, 5, h, w), ...] -> (B, C, 5) in the order of :func:`make_grid`."""
    return torch.cat([o.float().permute(0, 2, 3, 1).reshape(o.shape[0], -1, 5) for o in outs], 1)


def decode_torch(raw: torch.Tensor, grid: Grid) -> torch.Tensor:
    """(B, C, 5) raw -> (B, C, 4) boxes xyxy in input px (same rule as decode_outputs)."""
    d = F.softplus(raw[..., 1:5]) * grid.stride[None, :, None]
    c = grid.centres[None]
    return torch.cat([c - d[..., 0:2], c + d[..., 2:4]], dim=-1)


def detection_loss(outs, targets: list[torch.Tensor], grid: Grid) -> tuple[torch.Tensor, dict]:
    raw = flatten_outputs(outs)
    boxes = decode_torch(raw, grid)
    obj_t = torch.zeros_like(raw[..., 0])
    box_loss = raw.new_zeros(())
    n_pos = 0
    for b, gt in enumerate(targets):
        if len(gt) == 0:
            continue
        pos, gi = assign(grid, gt)
        if len(pos) == 0:
            continue
        giou, iou = giou_iou(boxes[b, pos], gt[gi])
        box_loss = box_loss + (1.0 - giou).sum()
        obj_t[b, pos] = iou.detach().clamp(min=0.0)
        n_pos += len(pos)
    n = max(n_pos, 1)
    obj_loss = F.binary_cross_entropy_with_logits(raw[..., 0], obj_t, reduction="sum") / n
    box_loss = box_loss / n
    loss = BOX_WEIGHT * box_loss + obj_loss
    return loss, {"box": float(box_loss.detach()), "obj": float(obj_loss.detach()),
                  "pos": n_pos / len(targets)}


# ---------------------------------------------------------------------------------------------
# Training helpers
# ---------------------------------------------------------------------------------------------

class ModelEMA:
    """Exponential moving average of all float parameters and buffers (as YOLOv5's ModelEMA)."""

    def __init__(self, model: torch.nn.Module, decay: float = 0.998, tau: float = 500.0) -> None:
        import copy
        self.ema = copy.deepcopy(model).eval()
        for p in self.ema.parameters():
            p.requires_grad_(False)
        self.decay, self.tau, self.updates = decay, tau, 0

    @torch.no_grad()
    def update(self, model: torch.nn.Module) -> None:
        self.updates += 1
        d = self.decay * (1.0 - math.exp(-self.updates / self.tau))
        msd = model.state_dict()
        for k, v in self.ema.state_dict().items():
            if v.dtype.is_floating_point:
                v.mul_(d).add_(msd[k].detach(), alpha=1.0 - d)
            else:
                v.copy_(msd[k])


def lr_factor(step: int, total: int, warmup: int, final: float = 0.02) -> float:
    if step < warmup:
        return (step + 1) / warmup
    p = (step - warmup) / max(1, total - warmup)
    return final + (1.0 - final) * 0.5 * (1.0 + math.cos(math.pi * p))


def param_groups(model: torch.nn.Module, weight_decay: float) -> list[dict]:
    decay, no_decay = [], []
    for name, p in model.named_parameters():
        (decay if p.ndim == 4 else no_decay).append(p)
    return [{"params": decay, "weight_decay": weight_decay},
            {"params": no_decay, "weight_decay": 0.0}]


@dataclass
class ValSet:
    inputs: np.ndarray          # (N, S, S, 3) uint8 letterboxed
    boxes: list[np.ndarray]     # gt (M, 4) in original px
    letterboxes: list


def load_val_set(folder: str, imgsz: int, class_id: int = 0) -> ValSet:
    f = read_yolo_folder(folder)
    ins, gts, lbs = [], [], []
    for sample, img in iter_decoded(f.samples):
        canvas, lb = letterbox(img, imgsz)
        ins.append(canvas)
        lbs.append(lb)
        gts.append(sample.boxes_xyxy(img.shape[1], img.shape[0], class_id))
    return ValSet(np.stack(ins), gts, lbs)


@torch.no_grad()
def evaluate_torch(model: torch.nn.Module, val: ValSet, score_floor: float = 0.01,
                   score_threshold: float = 0.3, nms_iou: float = 0.5,
                   batch: int = 16) -> DetectionMetrics:
    """AP50 etc. of a torch model with the same decode/NMS as the ONNX detector."""
    model.eval()
    per_image = []
    for i in range(0, len(val.inputs), batch):
        outs = model(to_batch(list(val.inputs[i:i + batch])))
        outs = [o.float().numpy() for o in outs]
        for j in range(outs[0].shape[0]):
            boxes, scores = decode_outputs([o[j] for o in outs], STRIDES, score_floor)
            keep = nms(boxes, scores, nms_iou, 20)
            lb = val.letterboxes[i + j]
            per_image.append((lb.to_frame(boxes[keep]), scores[keep], val.boxes[i + j]))
    return evaluate_detections(per_image, 0.5, score_threshold)


def export_onnx(model: torch.nn.Module, path: Path, imgsz: int) -> None:
    model.eval()
    dummy = torch.zeros(1, 3, imgsz, imgsz)
    path.parent.mkdir(parents=True, exist_ok=True)
    import warnings
    with warnings.catch_warnings():  # the TorchScript exporter warns that it is deprecated
        warnings.simplefilter("ignore", category=DeprecationWarning)
        warnings.simplefilter("ignore", category=UserWarning)
        torch.onnx.export(model, dummy, str(path), opset_version=17, input_names=["images"],
                          output_names=[f"p{s}" for s in STRIDES], dynamo=False)
    import onnx
    m = onnx.load(str(path))
    onnx.checker.check_model(m)


# ---------------------------------------------------------------------------------------------
# Main
# ---------------------------------------------------------------------------------------------

def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m aircatch.training.train_drone",
                                description="Train the drone detector and export it to ONNX.")
    p.add_argument("--data", action="append", required=True, metavar="DIR",
                   help="YOLO training folder (repeatable, folders are mixed)")
    p.add_argument("--val", metavar="DIR", help="YOLO validation folder (AP50 in the sidecar)")
    p.add_argument("--epochs", type=int, default=100)
    p.add_argument("--imgsz", type=int, default=320, help="network input side (multiple of 32)")
    p.add_argument("--batch", type=int, default=16)
    p.add_argument("--lr", type=float, default=2e-3)
    p.add_argument("--weight-decay", type=float, default=0.05)
    p.add_argument("--mosaic", type=float, default=0.5, help="probability of a 4-image mosaic")
    p.add_argument("--width", type=float, default=1.0, help="channel multiplier of the network")
    p.add_argument("--eval-every", type=int, default=10, help="epochs between val evaluations")
    p.add_argument("--score-threshold", type=float, default=0.3,
                   help="operating score threshold written into the sidecar")
    p.add_argument("--nms-iou", type=float, default=0.5)
    p.add_argument("--no-bf16", action="store_true", help="train in fp32 even if bf16 is fast")
    p.add_argument("--out", default="drone_detector.onnx", metavar="FILE",
                   help="ONNX file to write (the JSON sidecar goes next to it)")
    p.add_argument("--checkpoint", metavar="FILE", help="also save the torch weights here")
    init = p.add_mutually_exclusive_group()
    init.add_argument("--init", metavar="FILE",
                      help="start from the weights of a torch checkpoint saved by --checkpoint "
                           "(fine-tuning; its architecture replaces --width)")
    init.add_argument("--init-onnx", metavar="FILE",
                      help="start from an exported model (its sidecar's architecture replaces "
                           "--width; layers it lacks start fresh)")
    p.add_argument("--seed", type=int, default=0)
    return p


def _cpu_has_bf16() -> bool:
    try:
        return "avx512_bf16" in Path("/proc/cpuinfo").read_text() or "amx_bf16" in Path(
            "/proc/cpuinfo").read_text()
    except OSError:
        return False


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.imgsz % 32 or args.imgsz < 64:
        raise SystemExit("--imgsz must be a multiple of 32 and >= 64")
    t_start = time.time()
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    torch.set_num_threads(1)
    cv2.setNumThreads(1)
    torch.manual_seed(args.seed)
    torch.use_deterministic_algorithms(True, warn_only=True)
    rng = np.random.default_rng(args.seed)

    def log(msg: str) -> None:
        print(f"[{time.time() - t_start:7.1f}s] {msg}", flush=True)

    data = load_training_set(args.data, int(1.5 * args.imgsz), log=log)
    val = load_val_set(args.val, args.imgsz) if args.val else None
    log(f"{len(data)} training images cached" + (f", {len(val.inputs)} val images" if val else ""))

    aug = Augmenter(data, args.imgsz, rng, mosaic=args.mosaic)
    if args.init:
        ckpt = torch.load(args.init, map_location="cpu", weights_only=True)
        model = DroneNet(**ckpt["config"])
        model.load_state_dict(ckpt["model"])
        log(f"weights initialised from {args.init}")
    elif args.init_onnx:
        try:
            arch = sidecar_architecture(Path(args.init_onnx))
        except ModelError as e:
            raise SystemExit(str(e)) from None
        # A two-level model's sidecar has no neck8: its missing stride-8 head gets the default.
        model = DroneNet(**{"neck8": 64, **arch})
        calib = to_batch([aug.sample(int(k))[0] for k in rng.integers(0, len(data), 32)])
        names = init_from_onnx(model, args.init_onnx, calib)
        log(f"{len(names)} convolutions initialised from {args.init_onnx}")
    else:
        w = args.width
        widths = tuple(max(8, int(round(c * w / 8)) * 8) for c in (16, 32, 64, 128, 192))
        model = DroneNet(widths=widths, neck=max(16, int(round(96 * w / 8)) * 8),
                         neck8=max(16, int(round(64 * w / 8)) * 8))
    n_params = sum(p.numel() for p in model.parameters())
    log(f"DroneNet {model.config}, {n_params} parameters")
    ema = ModelEMA(model)
    opt = torch.optim.AdamW(param_groups(model, args.weight_decay), lr=args.lr,
                            betas=(0.9, 0.999))
    grid = make_grid(args.imgsz)
    use_bf16 = (not args.no_bf16) and _cpu_has_bf16()
    args.batch = min(args.batch, len(data))
    steps_per_epoch = len(data) // args.batch
    total = steps_per_epoch * args.epochs
    warmup = min(3 * steps_per_epoch, total // 5)
    step = 0
    history = []
    for epoch in range(args.epochs):
        model.train()
        # Mosaic off for the last 10 % of epochs: finish on undistorted statistics (YOLOX).
        aug.mosaic = args.mosaic if epoch < int(0.9 * args.epochs) else 0.0
        order = rng.permutation(len(data))
        sums = {"loss": 0.0, "box": 0.0, "obj": 0.0, "pos": 0.0}
        t_ep = time.time()
        for it in range(steps_per_epoch):
            idx = order[it * args.batch:(it + 1) * args.batch]
            imgs, tgts = zip(*(aug.sample(int(k)) for k in idx))
            x = to_batch(list(imgs))
            targets = [torch.from_numpy(t) for t in tgts]
            for g in opt.param_groups:
                g["lr"] = args.lr * lr_factor(step, total, warmup)
            with torch.autocast("cpu", dtype=torch.bfloat16, enabled=use_bf16):
                outs = model(x)
            loss, parts = detection_loss(outs, targets, grid)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), 10.0)
            opt.step()
            ema.update(model)
            step += 1
            sums["loss"] += loss.item()
            for k in ("box", "obj", "pos"):
                sums[k] += parts[k]
        means = {k: v / steps_per_epoch for k, v in sums.items()}
        msg = (f"epoch {epoch + 1}/{args.epochs} loss {means['loss']:.3f} box {means['box']:.3f} "
               f"obj {means['obj']:.3f} pos/img {means['pos']:.1f} "
               f"lr {opt.param_groups[0]['lr']:.2e} {time.time() - t_ep:.0f}s")
        rec = {"epoch": epoch + 1, **means}
        if val is not None and ((epoch + 1) % args.eval_every == 0 or epoch + 1 == args.epochs):
            m = evaluate_torch(ema.ema, val, score_threshold=args.score_threshold,
                               nms_iou=args.nms_iou)
            msg += (f" | val AP50 {m.ap:.3f} P {m.precision:.3f} R {m.recall:.3f} "
                    f"centre err {m.median_centre_error_px:.1f}px")
            rec["val_ap50"] = m.as_dict()["ap"]
        history.append(rec)
        log(msg)
    train_s = time.time() - t_start

    out = Path(args.out)
    export_onnx(ema.ema, out, args.imgsz)
    if args.checkpoint:
        torch.save({"model": ema.ema.state_dict(), "config": ema.ema.config}, args.checkpoint)
    cmd = "OMP_NUM_THREADS=1 python -m aircatch.training.train_drone " + " ".join(
        shlex.quote(a) for a in (sys.argv[1:] if argv is None else argv))
    meta = {
        "name": "drone_detector",
        "description": "One-stage anchor-free drone detector (Tiny YOLO v3 in spirit), class 0 = drone",
        "format": "onnx", "opset": 17,
        "input_name": "images", "input_size": args.imgsz,
        "input": "(1, 3, S, S) float32 RGB in [0, 1]; frame letterboxed (aspect kept, centred, "
                 f"padding {PAD_VALUE})",
        "outputs": [f"p{s}" for s in STRIDES], "strides": list(STRIDES),
        "output_channels": ["objectness_logit", "l", "t", "r", "b"],
        "box_decoding": "cell centre ((j + 0.5) s, (i + 0.5) s); side distances "
                        "d = s * softplus(raw); score = sigmoid(objectness_logit)",
        "anchors": None, "anchor_free": True,
        "level_assignment": "a box trains the levels whose range holds sqrt(w h), input px",
        "level_size_ranges_px": {str(k): [v[0], None if math.isinf(v[1]) else v[1]]
                                 for k, v in LEVEL_RANGES.items()},
        "score_threshold": args.score_threshold, "nms_iou_threshold": args.nms_iou,
        "architecture": {"class": "aircatch.training.drone_net.DroneNet", **model.config,
                         "parameters": n_params},
        "training": {
            "command": cmd, "data": [str(Path(d)) for d in args.data],
            "n_train_images": len(data), "val": args.val, "epochs": args.epochs,
            "init": args.init, "init_onnx": args.init_onnx,
            "imgsz": args.imgsz, "batch": args.batch, "lr": args.lr,
            "weight_decay": args.weight_decay, "mosaic": args.mosaic, "seed": args.seed,
            "bf16_autocast": use_bf16, "threads": 1, "train_time_s": round(train_s, 1),
            "torch": torch.__version__, "machine": platform.processor() or platform.machine(),
            "history": history,
        },
    }
    out.with_suffix(".json").write_text(json.dumps(meta, indent=2) + "\n", encoding="utf-8")
    # Measure the shipped pipeline itself (ONNX Runtime, numpy decode + NMS).
    from aircatch.perception.drone_detector import DroneDetector, bench_drone, evaluate_drone
    det = DroneDetector(out)
    if args.val:
        meta["metrics"] = {"val": evaluate_drone(args.val, det)}
        log(f"ONNX val: {meta['metrics']['val']}")
    meta.setdefault("metrics", {})["bench_640x480_1thread"] = bench_drone(50, det)
    meta["metrics"]["bench_640x480_1thread"].pop("model", None)
    if args.val:
        meta["metrics"]["val"].pop("model", None)
    meta["onnx_bytes"] = out.stat().st_size
    out.with_suffix(".json").write_text(json.dumps(meta, indent=2) + "\n", encoding="utf-8")
    log(f"wrote {out} ({out.stat().st_size / 1e6:.2f} MB) and {out.with_suffix('.json')}; "
        f"fps {meta['metrics']['bench_640x480_1thread']['fps']:.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
