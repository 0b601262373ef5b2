"""Read object-detection data in the YOLO text format.

A YOLO folder holds images and, for each image ``name.jpg``, a label file ``name.txt`` with one
line per box::

    class cx cy w h [extra columns are ignored]

where ``cx cy w h`` are the box centre and size normalised by the image width and height.  Two
layouts are accepted: the labels next to the images (``DIR/name.jpg`` + ``DIR/name.txt``), or the
usual ``DIR/images/...`` + ``DIR/labels/...`` split (sub-folders mirrored).

A missing or empty label file means an image with no object (a negative, as YOLO tools treat it);
both are counted.  A malformed label line raises :class:`DatasetError` naming the file and the
line.  Corrupt images are found when they are decoded (:func:`load_rgb` raises,
:func:`iter_decoded` skips them and counts them).

Used by the drone detector's training (:mod:`aircatch.training.train_drone`) and evaluation
(:func:`aircatch.perception.drone_detector.evaluate_drone`), and by any other detector that reads
YOLO data.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from aircatch.errors import AircatchError

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".bmp", ".webp", ".tif", ".tiff")
#: Normalised coordinates may overshoot [0, 1] by this much (rounding in exporters) before a
#: label is called invalid; boxes are clipped to the image after that.
COORD_TOLERANCE = 0.02


class DatasetError(AircatchError):
    """A data folder, label file or image is missing, malformed or unreadable."""


@dataclass(frozen=True)
class YoloSample:
    """One image and its boxes.

    Attributes
    ----------
    image_path : Path
        The image file.
    boxes : (N, 4) float64 ndarray
        Normalised ``cx, cy, w, h`` in [0, 1], clipped to the image.
    classes : (N,) int64 ndarray
        Class id of each box.
    """

    image_path: Path
    boxes: np.ndarray
    classes: np.ndarray

    def boxes_xyxy(self, width: int, height: int, class_id: int | None = 0) -> np.ndarray:
        """Boxes of one class (all if ``class_id`` is None) as (N, 4) ``x0, y0, x1, y1`` in px."""
        b = self.boxes if class_id is None else self.boxes[self.classes == class_id]
        return cxcywh_to_xyxy(b) * np.array([width, height, width, height], dtype=np.float64)


@dataclass
class YoloFolder:
    """The samples of one YOLO folder and what was found while reading it."""

    root: Path
    samples: list[YoloSample] = field(default_factory=list)
    n_missing_labels: int = 0   # images without a label file (taken as negatives)
    n_empty_labels: int = 0     # label files with no box (negatives)
    n_boxes: int = 0

    def summary(self) -> str:
        return (f"{self.root}: {len(self.samples)} images, {self.n_boxes} boxes, "
                f"{self.n_empty_labels} empty and {self.n_missing_labels} missing label files")


def cxcywh_to_xyxy(b: np.ndarray) -> np.ndarray:
    """(N, 4) ``cx, cy, w, h`` -> (N, 4) ``x0, y0, x1, y1`` (same units)."""
    b = np.asarray(b, dtype=np.float64).reshape(-1, 4)
    half = b[:, 2:4] / 2.0
    return np.concatenate([b[:, 0:2] - half, b[:, 0:2] + half], axis=1)


def parse_label_file(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Parse one YOLO label file into (boxes (N, 4) cx cy w h, classes (N,)).

    Raises
    ------
    DatasetError
        On a line that is not ``class cx cy w h [...]`` with finite numbers, a non-integer or
        negative class, a non-positive size or coordinates outside [0, 1] (beyond a small
        tolerance).
    """
    try:
        text = path.read_text(encoding="utf-8", errors="strict")
    except (OSError, UnicodeDecodeError) as e:
        raise DatasetError(f"cannot read label file {path}: {e}") from e
    boxes: list[list[float]] = []
    classes: list[int] = []
    for lineno, line in enumerate(text.splitlines(), start=1):
        parts = line.split()
        if not parts:
            continue
        where = f"{path}:{lineno}: {line.strip()!r}"
        if len(parts) < 5:
            raise DatasetError(f"{where}: expected 'class cx cy w h', got {len(parts)} fields")
        try:
            cls_f = float(parts[0])
            vals = [float(p) for p in parts[1:5]]
        except ValueError as e:
            raise DatasetError(f"{where}: not a number ({e})") from e
        if not np.isfinite(cls_f) or cls_f != int(cls_f) or cls_f < 0:
            raise DatasetError(f"{where}: class must be a non-negative integer")
        if not all(np.isfinite(vals)):
            raise DatasetError(f"{where}: non-finite coordinate")
        cx, cy, w, h = vals
        if w <= 0 or h <= 0:
            raise DatasetError(f"{where}: box width and height must be > 0")
        lo, hi = -COORD_TOLERANCE, 1.0 + COORD_TOLERANCE
        if not (lo <= cx <= hi and lo <= cy <= hi and w <= hi and h <= hi):
            raise DatasetError(f"{where}: normalised coordinates must lie in [0, 1]")
        # Clip the box to the image.
        x0, y0 = max(cx - w / 2, 0.0), max(cy - h / 2, 0.0)
        x1, y1 = min(cx + w / 2, 1.0), min(cy + h / 2, 1.0)
        if x1 <= x0 or y1 <= y0:
            raise DatasetError(f"{where}: box lies outside the image")
        boxes.append([(x0 + x1) / 2, (y0 + y1) / 2, x1 - x0, y1 - y0])
        classes.append(int(cls_f))
    return (np.array(boxes, dtype=np.float64).reshape(-1, 4),
            np.array(classes, dtype=np.int64))


def label_path(image_path: Path, root: Path) -> Path:
    """The label file of an image of the folder ``root`` (which may not exist: a negative)."""
    beside = image_path.with_suffix(".txt")
    rel = image_path.relative_to(root)
    if rel.parts and rel.parts[0] == "images":
        split = (root / "labels" / Path(*rel.parts[1:])).with_suffix(".txt")
        if split.is_file() or not beside.is_file():
            return split
    return beside


def read_yolo_folder(root: str | Path) -> YoloFolder:
    """List the images of a YOLO folder with their parsed labels (images are not decoded).

    Raises
    ------
    DatasetError
        If the folder does not exist, holds no image, or a label file is malformed.
    """
    root = Path(root)
    if not root.is_dir():
        raise DatasetError(f"data folder {root} does not exist or is not a folder")
    images = sorted(p for p in root.rglob("*")
                    if p.suffix.lower() in IMAGE_SUFFIXES and p.is_file())
    if not images:
        raise DatasetError(f"data folder {root} holds no image ({', '.join(IMAGE_SUFFIXES)})")
    folder = YoloFolder(root=root)
    for img in images:
        lab = label_path(img, root)
        if lab.is_file():
            boxes, classes = parse_label_file(lab)
            if len(boxes) == 0:
                folder.n_empty_labels += 1
        else:
            boxes, classes = np.zeros((0, 4)), np.zeros((0,), dtype=np.int64)
            folder.n_missing_labels += 1
        folder.n_boxes += len(boxes)
        folder.samples.append(YoloSample(img, boxes, classes))
    return folder


def load_rgb(path: str | Path) -> np.ndarray:
    """Decode an image file to (H, W, 3) uint8 RGB.

    Raises
    ------
    DatasetError
        If the file cannot be read or decoded.
    """
    path = Path(path)
    try:
        data = np.fromfile(path, dtype=np.uint8)
    except OSError as e:
        raise DatasetError(f"cannot read image {path}: {e}") from e
    img = cv2.imdecode(data, cv2.IMREAD_COLOR) if data.size else None
    if img is None or img.ndim != 3 or img.shape[0] < 2 or img.shape[1] < 2:
        raise DatasetError(f"cannot decode image {path} (corrupt or not an image)")
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


@dataclass
class DecodeCount:
    """How many images :func:`iter_decoded` skipped as corrupt, and which."""

    n_corrupt: int = 0
    corrupt: list[Path] = field(default_factory=list)


def iter_decoded(samples: Iterable[YoloSample],
                 count: DecodeCount | None = None) -> Iterator[tuple[YoloSample, np.ndarray]]:
    """Yield ``(sample, rgb_image)``, skipping images that do not decode (counted in ``count``)."""
    for s in samples:
        try:
            img = load_rgb(s.image_path)
        except DatasetError:
            if count is not None:
                count.n_corrupt += 1
                count.corrupt.append(s.image_path)
            continue
        yield s, img
