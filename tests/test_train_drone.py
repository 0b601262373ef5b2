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
    assert a["input_size"] == 64 and a["strides"] == [8, 16, 32]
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


def test_thin_box_trains_the_stride_8_level_with_its_centre_cell():
    # A drone seen edge-on: 30 x 3 px.  By its longer side it would be a stride-16 box, whose
    # cell centres can lie 8 px from it; by sqrt(w h) = 9.5 px it trains the stride-8 level.
    from aircatch.training.train_drone import assign, make_grid
    grid = make_grid(64)
    gt = torch.tensor([[10.0, 21.0, 40.0, 24.0]])
    pos, gi = assign(grid, gt)
    assert len(pos) > 0 and (gi == 0).all()
    assert (grid.stride[pos] == 8).all()
    # no cell centre (y = 4, 12, 20, 28...) lies inside y 21-24: the centre cell is kept alone
    centre = grid.centres[pos]
    assert torch.all(centre[:, 1] == 20.0)


def test_module_name_of_exported_nodes():
    from aircatch.training.onnx_init import module_name
    assert module_name("/stages.1/stages.1.1/a/a.0/Conv") == "stages.1.1.a.0"
    assert module_name("/lat32/lat32.0/Conv") == "lat32.0"
    assert module_name("/out16/Conv") == "out16"
    with pytest.raises(ValueError):
        module_name("Conv")


@pytest.mark.slow
def test_init_from_onnx_reproduces_the_exported_network(tmp_path):
    # Batch norms are folded by the export; the rebuilt network must compute the same maps.
    import onnxruntime as ort
    from aircatch.training.drone_net import DroneNet
    from aircatch.training.onnx_init import init_from_onnx
    from aircatch.training.train_drone import export_onnx
    torch.manual_seed(0)
    cfg = {"widths": (8, 8, 16, 16, 16), "blocks": (0, 1, 1, 1, 1), "neck": 16, "neck8": 16}
    src = DroneNet(**cfg)
    for m in src.modules():  # non-trivial statistics, as after training
        if isinstance(m, torch.nn.BatchNorm2d):
            m.running_mean.uniform_(-0.5, 0.5)
            m.running_var.uniform_(0.5, 2.0)
            m.weight.data.uniform_(0.5, 1.5)
            m.bias.data.uniform_(-0.2, 0.2)
    path = tmp_path / "m.onnx"
    export_onnx(src, path, 64)
    x = torch.rand(4, 3, 64, 64)
    dst = DroneNet(**cfg)
    names = init_from_onnx(dst, path, x)
    assert "out8" in names and "stages.0.0.0" in names
    dst.eval()
    with torch.no_grad():
        mine = dst(x[:1])
    ref = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"]).run(
        None, {"images": x[:1].numpy()})
    for a, b in zip(mine, ref):
        np.testing.assert_allclose(a.numpy(), b, atol=1e-4)
    with pytest.raises(ValueError, match="no match"):
        init_from_onnx(DroneNet(**{**cfg, "neck": 24}), path, x)
