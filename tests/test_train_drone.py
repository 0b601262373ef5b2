"""Training smoke test: a tiny network trains on a tiny synthetic YOLO folder and exports an ONNX
model that the detector loads; the same seed gives the same model."""

import json

import cv2
import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("onnx")

from aircatch.perception.drone_detector import DroneDetector  # noqa: E402


def _synthetic_folder(root, n=8, size=96, seed=0):
    rng = np.random.default_rng(seed)
    root.mkdir()
    for k in range(n):
        img = np.full((size, size, 3), 200, np.uint8)
        w, h = rng.integers(20, 50, 2)
        x0, y0 = rng.integers(0, size - w), rng.integers(0, size - h)
        cv2.rectangle(img, (int(x0), int(y0)), (int(x0 + w), int(y0 + h)), (30, 30, 30), -1)
        cv2.imwrite(str(root / f"{k}.png"), img)
        cx, cy = (x0 + w / 2) / size, (y0 + h / 2) / size
        (root / f"{k}.txt").write_text(f"0 {cx:.4f} {cy:.4f} {w / size:.4f} {h / size:.4f}\n")


def _train(folder, out, seed):
    from aircatch.training.train_drone import main
    argv = ["--data", str(folder), "--val", str(folder), "--epochs", "2", "--imgsz", "64",
            "--batch", "4", "--width", "0.5", "--eval-every", "1", "--seed", str(seed),
            "--out", str(out)]
    assert main(argv) == 0
    return json.loads(out.with_suffix(".json").read_text())


@pytest.mark.slow
def test_train_exports_a_loadable_deterministic_model(tmp_path):
    torch.set_num_threads(1)
    data = tmp_path / "data"
    _synthetic_folder(data)
    a = _train(data, tmp_path / "a" / "m.onnx", seed=3)
    b = _train(data, tmp_path / "b" / "m.onnx", seed=3)
    assert a["input_size"] == 64 and a["strides"] == [16, 32]
    assert "--data" in a["training"]["command"] and a["training"]["data"] == [str(data)]
    assert a["metrics"]["val"]["n_images"] == 8
    losses_a = [h["loss"] for h in a["training"]["history"]]
    losses_b = [h["loss"] for h in b["training"]["history"]]
    assert all(np.isfinite(losses_a))
    assert losses_a == losses_b, "same seed, same training"
    det = DroneDetector(tmp_path / "a" / "m.onnx")
    img = np.full((96, 96, 3), 200, np.uint8)
    assert isinstance(det.detect(img), list)
    x = np.zeros((96, 96, 3), np.uint8)
    outs_a, _ = det.raw_outputs(x)
    outs_b, _ = DroneDetector(tmp_path / "b" / "m.onnx").raw_outputs(x)
    for oa, ob in zip(outs_a, outs_b):
        np.testing.assert_array_equal(oa, ob)
