"""Drone detector: packaged ONNX model, frame checks, decode/NMS on hand-made outputs, evaluation."""

import json
import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from aircatch.errors import AircatchError, FrameError
from aircatch.perception.drone_detector import (DEFAULT_MODEL, DroneDetection, DroneDetector,
                                                ModelError, bench_drone,
                                                decode_outputs, evaluate_drone, letterbox, nms,
                                                sidecar_architecture)
from aircatch.perception.yolo_dataset import DatasetError

REAL_VAL = Path("/work/shared/data/drones-real/val")


def _inv_softplus(y: float) -> float:
    return math.log(math.expm1(y))


def _raw_map(n: int, cells: dict[tuple[int, int], tuple[float, tuple[float, ...]]]) -> np.ndarray:
    """(1, 5, n, n) raw map: background logit -12; cells {(i, j): (logit, (l, t, r, b) in strides)}."""
    out = np.zeros((1, 5, n, n), np.float32)
    out[0, 0] = -12.0
    for (i, j), (logit, d) in cells.items():
        out[0, 0, i, j] = logit
        out[0, 1:5, i, j] = [_inv_softplus(v) for v in d]
    return out


@pytest.fixture(scope="module")
def detector():
    return DroneDetector()


# --- decode and NMS on hand-made outputs -------------------------------------------------------

def test_decode_places_box_around_cell_centre():
    p16 = _raw_map(4, {(1, 2): (3.0, (2.0, 2.0, 2.0, 1.0))})
    p32 = _raw_map(2, {})
    boxes, scores = decode_outputs([p16, p32], [16, 32], score_threshold=0.5)
    # cell centre x = 2.5 * 16 = 40, y = 1.5 * 16 = 24; sides 32, 32, 32, 16 px
    np.testing.assert_allclose(boxes, [[8.0, -8.0, 72.0, 40.0]], atol=1e-4)
    np.testing.assert_allclose(scores, [1 / (1 + math.exp(-3.0))], rtol=1e-6)


def test_decode_threshold_and_strides():
    p16 = _raw_map(4, {(0, 0): (-1.0, (1, 1, 1, 1))})      # score 0.27
    p32 = _raw_map(2, {(1, 1): (2.0, (1, 1, 1, 1))})       # score 0.88
    boxes, scores = decode_outputs([p16, p32], [16, 32], score_threshold=0.5)
    np.testing.assert_allclose(boxes, [[16.0, 16.0, 80.0, 80.0]], atol=1e-4)
    boxes, _ = decode_outputs([p16, p32], [16, 32], score_threshold=0.2)
    assert len(boxes) == 2
    with pytest.raises(ModelError):
        decode_outputs([p16], [16, 32], 0.5)
    with pytest.raises(ModelError):
        decode_outputs([np.zeros((1, 4, 2, 2)), p32], [16, 32], 0.5)


def test_decode_three_levels_each_at_its_own_stride():
    # The same raw cell (i=1, j=1, sides 1 stride) on each level: centre and size scale with s.
    maps = [_raw_map(64 // s, {(1, 1): (2.0, (1, 1, 1, 1))}) for s in (8, 16, 32)]
    boxes, _ = decode_outputs(maps, [8, 16, 32], score_threshold=0.5)
    np.testing.assert_allclose(boxes, [[4, 4, 20, 20], [8, 8, 40, 40], [16, 16, 80, 80]],
                               atol=1e-4)


def test_nms_keeps_best_of_each_group():
    boxes = np.array([[0, 0, 10, 10], [1, 0, 11, 10], [50, 50, 60, 60], [0, 0, 10, 10.5]])
    scores = np.array([0.6, 0.9, 0.5, 0.3])
    assert nms(boxes, scores, 0.5).tolist() == [1, 2]
    assert nms(boxes, scores, 0.5, max_detections=1).tolist() == [1]
    # a low IoU threshold also suppresses lightly overlapping boxes, a high one keeps them
    assert nms(np.array([[0, 0, 10, 10], [5, 0, 15, 10]]), np.array([0.9, 0.8]), 0.2).tolist() == [0]
    assert nms(np.array([[0, 0, 10, 10], [5, 0, 15, 10]]), np.array([0.9, 0.8]), 0.5).tolist() == [0, 1]
    assert nms(np.zeros((0, 4)), np.zeros(0), 0.5).tolist() == []


def test_letterbox_geometry_round_trip():
    img = np.zeros((480, 640, 3), np.uint8)
    canvas, lb = letterbox(img, 320)
    assert canvas.shape == (320, 320, 3)
    assert lb.scale == pytest.approx(0.5) and lb.pad_x == 0 and lb.pad_y == 40
    assert canvas[0, 0].tolist() == [114, 114, 114] and canvas[40, 0].tolist() == [0, 0, 0]
    b = np.array([[10.0, 20.0, 300.0, 400.0]])
    np.testing.assert_allclose(lb.to_frame(lb.to_input(b)), b)


class _FakeSession:
    """Stands in for the ONNX session: returns fixed raw maps."""

    def __init__(self, outs):
        self.outs = outs
        self.inputs = []

    def run(self, names, feed):
        self.inputs.append(next(iter(feed.values())))
        return self.outs


def _fake_maps(detector, size: int, cells_by_stride: dict) -> list[np.ndarray]:
    """One raw map per stride the detector's sidecar lists; ``cells_by_stride`` fills some."""
    return [_raw_map(size // s, cells_by_stride.get(s, {})) for s in detector.strides]


def test_detect_maps_boxes_back_to_frame_pixels(detector, monkeypatch):
    # One confident cell of the stride-32 map at (i=4, j=5) with a 2 x 2 stride box:
    # input box centre (176, 144), 128 x 128 px -> frame (scale 0.5, pad_y 40): centre (352, 208),
    # 256 x 256 px.
    # The hand-made numbers assume a 320 input, whatever the packaged model's; the fake session
    # stands in for the network, so only the letterbox and the decoding are under test.
    monkeypatch.setattr(detector, "input_size", 320)
    fake = _FakeSession(_fake_maps(detector, 320, {32: {(4, 5): (4.0, (2, 2, 2, 2))}}))
    monkeypatch.setattr(detector, "_session", fake)
    dets = detector.detect(np.zeros((480, 640, 3), np.uint8), t=1.5)
    assert len(dets) == 1
    d = dets[0]
    assert isinstance(d, DroneDetection) and d.t == 1.5
    assert (d.cx, d.cy, d.width, d.height) == pytest.approx((352, 208, 256, 256), abs=1e-3)
    assert d.score == pytest.approx(1 / (1 + math.exp(-4.0)), rel=1e-6)
    x = fake.inputs[0]
    assert x.shape == (1, 3, 320, 320) and x.dtype == np.float32 and x.max() <= 1.0


def test_detect_clips_to_frame_and_drops_duplicates(detector, monkeypatch):
    cells = {(0, 0): (3.0, (4, 4, 2, 2)), (0, 1): (2.0, (5, 4, 1, 2))}  # same box, two cells
    fake = _FakeSession(_fake_maps(detector, detector.input_size, {32: cells}))
    monkeypatch.setattr(detector, "_session", fake)
    dets = detector.detect(np.zeros((320, 320, 3), np.uint8))
    assert len(dets) == 1
    assert dets[0].x0 == 0.0 and dets[0].y0 == 0.0


# --- the packaged model ------------------------------------------------------------------------

def test_packaged_model_and_sidecar():
    assert DEFAULT_MODEL.is_file()
    assert DEFAULT_MODEL.stat().st_size <= 10 * 1024 * 1024
    meta = json.loads(DEFAULT_MODEL.with_suffix(".json").read_text())
    for key in ("input_size", "strides", "score_threshold", "nms_iou_threshold", "training",
                "metrics"):
        assert key in meta
    assert "command" in meta["training"] and meta["training"]["data"]
    assert meta["metrics"]["val"]["ap50"] is not None


def test_packaged_model_runs_on_blank_and_synthetic_frames(detector):
    blank = np.zeros((480, 640, 3), np.uint8)
    dets = detector.detect(blank)
    assert isinstance(dets, list)
    assert all(d.score < 0.5 for d in dets), "a black frame holds no drone"
    rng = np.random.default_rng(0)
    img = cv2.GaussianBlur(rng.integers(0, 256, (480, 640, 3), dtype=np.uint8), (0, 0), 2.0)
    cv2.rectangle(img, (300, 200), (380, 230), (40, 40, 40), -1)     # a dark "body"
    for x in (290, 390):
        cv2.line(img, (x - 30, 195), (x + 30, 195), (20, 20, 20), 3)  # "propellers"
    for d in detector.detect(img, t=0.1):
        assert 0 <= d.x0 < d.x1 <= 640 and 0 <= d.y0 < d.y1 <= 480
        assert 0.0 <= d.score <= 1.0 and d.t == 0.1


@pytest.mark.parametrize("frame", [
    None,
    [[0, 0, 0]],
    np.zeros((48, 64, 3), np.float32),
    np.zeros((48, 64), np.uint8),
    np.zeros((48, 64, 4), np.uint8),
    np.zeros((0, 0, 3), np.uint8),
    np.zeros((4, 4, 3), np.uint8),
])
def test_bad_frames_raise_frame_error(detector, frame):
    with pytest.raises(FrameError):
        detector.detect(frame)


def test_missing_model_is_a_clear_error(tmp_path):
    with pytest.raises(ModelError, match="not found"):
        DroneDetector(tmp_path / "none.onnx")
    assert issubclass(ModelError, AircatchError)


def test_sidecar_strides_must_match_the_output_maps(tmp_path):
    # Strides listed in the wrong order would decode each map at another level's stride.
    model = tmp_path / "m.onnx"
    model.write_bytes(DEFAULT_MODEL.read_bytes())
    meta = json.loads(DEFAULT_MODEL.with_suffix(".json").read_text())
    meta["strides"] = meta["strides"][::-1]
    model.with_suffix(".json").write_text(json.dumps(meta))
    with pytest.raises(ModelError, match="strides"):
        DroneDetector(model)


def test_bench_returns_fps(detector):
    r = bench_drone(n=2, detector=detector)
    assert r["fps"] > 0 and r["frame"] == [640, 480] and r["threads"] == 1


# --- evaluation --------------------------------------------------------------------------------

def _write_folder(root: Path, label_lines: list[str]) -> None:
    root.mkdir(parents=True, exist_ok=True)
    for k, line in enumerate(label_lines):
        cv2.imwrite(str(root / f"{k}.jpg"), np.zeros((320, 320, 3), np.uint8))
        (root / f"{k}.txt").write_text(line + "\n")


def test_evaluate_drone_with_a_perfect_fake_detector(tmp_path, detector, monkeypatch):
    # Predicted box (stride-32 cell (4, 5), 2 strides each side): x 112..240, y 80..208 in a
    # 320 x 320 frame -> the YOLO label of exactly that box.
    _write_folder(tmp_path, ["0 0.55 0.45 0.4 0.4", "0 0.1 0.1 0.1 0.1"])
    monkeypatch.setattr(detector, "input_size", 320)  # the box numbers assume a 320 input
    monkeypatch.setattr(detector, "_session", _FakeSession(
        _fake_maps(detector, 320, {32: {(4, 5): (4.0, (2, 2, 2, 2))}})))
    r = evaluate_drone(tmp_path, detector)
    # image 0: a hit; image 1: the same prediction is a false positive, its drone missed
    assert r["n_images"] == 2 and r["n_gt"] == 2 and r["n_tp"] == 1
    assert r["precision"] == pytest.approx(0.5) and r["recall"] == pytest.approx(0.5)
    assert r["ap50"] == pytest.approx(0.5)
    assert r["median_centre_error_px"] == pytest.approx(0.0, abs=1e-3)
    json.dumps(r)


def test_evaluate_drone_min_size_ignores_small_drones_not_false_positives(tmp_path, detector, monkeypatch):
    # The 128 px prediction of the test above on both images; image 1's drone is 32 px.
    _write_folder(tmp_path, ["0 0.55 0.45 0.4 0.4", "0 0.1 0.1 0.1 0.1"])
    monkeypatch.setattr(detector, "input_size", 320)  # the box numbers assume a 320 input
    monkeypatch.setattr(detector, "_session", _FakeSession(
        _fake_maps(detector, 320, {32: {(4, 5): (4.0, (2, 2, 2, 2))}})))
    r = evaluate_drone(tmp_path, detector, min_size_px=40.0)
    # The 32 px drone is no longer required; the 128 px false positive on its image still counts.
    assert r["n_gt"] == 1 and r["n_tp"] == 1 and r["n_pred"] == 2
    assert r["recall"] == pytest.approx(1.0) and r["precision"] == pytest.approx(0.5)
    by = {b["min_px"]: b for b in r["ap_by_size"]}
    assert by[32.0]["n_gt"] == 1 and by[32.0]["ap"] == 0.0  # the 32 px drone, missed
    assert by[64.0]["n_gt"] == 1 and by[0.0]["n_gt"] == 0 and by[0.0]["ap"] is None
    json.dumps(r)


def test_evaluate_drone_bad_label_line_is_a_clear_error(tmp_path, detector):
    _write_folder(tmp_path, ["0 0.5 0.5 0.2 0.2", "0 0.5 0.5 zero 0.2"])
    with pytest.raises(DatasetError, match=r"1\.txt:1"):
        evaluate_drone(tmp_path, detector)


@pytest.mark.skipif(not REAL_VAL.is_dir(), reason="shared drones-real data not present")
def test_packaged_model_finds_real_drones(detector):
    from aircatch.perception.detection_metrics import evaluate_detections
    from aircatch.perception.yolo_dataset import iter_decoded, read_yolo_folder
    folder = read_yolo_folder(REAL_VAL)
    per_image = []
    for s, img in iter_decoded(folder.samples[:40]):
        boxes, scores = detector.detect_arrays(img)
        per_image.append((boxes, scores, s.boxes_xyxy(img.shape[1], img.shape[0])))
    m = evaluate_detections(per_image, 0.5, detector.score_threshold)
    assert m.recall >= 0.6 and m.precision >= 0.6


def test_the_architecture_training_starts_from_is_read_from_the_sidecar_and_checked(tmp_path):
    arch = sidecar_architecture(DEFAULT_MODEL)
    assert arch == {"widths": (16, 32, 64, 128, 192), "blocks": (0, 1, 1, 2, 2), "neck": 96, "neck8": 64}
    meta = json.loads(DEFAULT_MODEL.with_suffix(".json").read_text())
    broken = [({k: v for k, v in meta.items() if k != "architecture"}, "no 'architecture'"),
              ({**meta, "architecture": {**meta["architecture"], "widths": "16,32"}}, "architecture.widths"),
              ({**meta, "architecture": {**meta["architecture"], "neck": -4}}, "architecture.neck"),
              ({**meta, "architecture": {**meta["architecture"], "blocks": [0, 1]}}, "architecture.blocks")]
    for k, (bad, match) in enumerate(broken):
        model = tmp_path / f"m{k}.onnx"
        model.with_suffix(".json").write_text(json.dumps(bad))
        with pytest.raises(ModelError, match=match):
            sidecar_architecture(model)
