"""Reading YOLO-format folders: layouts, negatives, bad labels, corrupt images."""

from pathlib import Path

import cv2
import numpy as np
import pytest

from aircatch.perception.yolo_dataset import (DatasetError, DecodeCount, iter_decoded, load_rgb,
                                              parse_label_file, read_yolo_folder)

REAL = Path("/work/shared/data/drones-real")


def _image(path: Path, w: int = 64, h: int = 48) -> None:
    img = np.zeros((h, w, 3), np.uint8)
    img[:, :, 2] = 255  # red in BGR
    path.parent.mkdir(parents=True, exist_ok=True)
    assert cv2.imwrite(str(path), img)


def test_labels_beside_images(tmp_path):
    _image(tmp_path / "a.jpg")
    (tmp_path / "a.txt").write_text("0 0.5 0.5 0.25 0.5\n1 0.1 0.1 0.1 0.1 0.97\n")
    _image(tmp_path / "b.png")
    (tmp_path / "b.txt").write_text("\n")           # empty: a negative
    _image(tmp_path / "c.jpg")                      # no label file: a negative
    f = read_yolo_folder(tmp_path)
    assert [s.image_path.name for s in f.samples] == ["a.jpg", "b.png", "c.jpg"]
    assert f.n_boxes == 2 and f.n_empty_labels == 1 and f.n_missing_labels == 1
    a = f.samples[0]
    assert a.classes.tolist() == [0, 1]             # the extra column was ignored
    np.testing.assert_allclose(a.boxes_xyxy(64, 48), [[24, 12, 40, 36]])
    assert len(a.boxes_xyxy(64, 48, class_id=None)) == 2
    assert len(f.samples[1].boxes) == 0


def test_images_and_labels_subfolders(tmp_path):
    _image(tmp_path / "images" / "train" / "x.jpg")
    (tmp_path / "labels" / "train").mkdir(parents=True)
    (tmp_path / "labels" / "train" / "x.txt").write_text("0 0.5 0.5 0.5 0.5\n")
    f = read_yolo_folder(tmp_path)
    assert len(f.samples) == 1 and f.n_boxes == 1 and f.n_missing_labels == 0


def test_boxes_slightly_outside_are_clipped(tmp_path):
    p = tmp_path / "l.txt"
    p.write_text("0 0.99 0.5 0.04 0.2\n")   # right edge at 1.01
    boxes, _ = parse_label_file(p)
    x1 = boxes[0, 0] + boxes[0, 2] / 2
    assert x1 == pytest.approx(1.0)


@pytest.mark.parametrize("line, why", [
    ("0 0.5 0.5 0.2", "expected"),
    ("0 0.5 abc 0.2 0.2", "not a number"),
    ("1.5 0.5 0.5 0.2 0.2", "class"),
    ("-1 0.5 0.5 0.2 0.2", "class"),
    ("0 0.5 0.5 0 0.2", "width and height"),
    ("0 1.5 0.5 0.2 0.2", "[0, 1]"),
    ("0 nan 0.5 0.2 0.2", "non-finite"),
])
def test_bad_label_line_names_file_and_line(tmp_path, line, why):
    _image(tmp_path / "a.jpg")
    (tmp_path / "a.txt").write_text("0 0.5 0.5 0.2 0.2\n" + line + "\n")
    with pytest.raises(DatasetError) as e:
        read_yolo_folder(tmp_path)
    msg = str(e.value)
    assert "a.txt:2" in msg and why in msg


def test_missing_or_empty_folder(tmp_path):
    with pytest.raises(DatasetError, match="does not exist"):
        read_yolo_folder(tmp_path / "nope")
    with pytest.raises(DatasetError, match="no image"):
        read_yolo_folder(tmp_path)


def test_corrupt_image_is_skipped_and_counted(tmp_path):
    _image(tmp_path / "good.jpg")
    (tmp_path / "bad.jpg").write_bytes(b"this is not a jpeg")
    (tmp_path / "empty.jpg").write_bytes(b"")
    f = read_yolo_folder(tmp_path)
    with pytest.raises(DatasetError, match="cannot decode"):
        load_rgb(tmp_path / "bad.jpg")
    count = DecodeCount()
    got = list(iter_decoded(f.samples, count))
    assert [s.image_path.name for s, _ in got] == ["good.jpg"]
    assert count.n_corrupt == 2
    img = got[0][1]
    assert img.shape == (48, 64, 3) and img.dtype == np.uint8
    r, g, b = img[0, 0].tolist()                     # decoded as RGB (JPEG: about 255, 0, 0)
    assert r > 240 and g < 15 and b < 15


@pytest.mark.skipif(not REAL.is_dir(), reason="shared drones-real data not present")
def test_real_val_folder_reads():
    f = read_yolo_folder(REAL / "val")
    assert len(f.samples) == 272 and f.n_boxes > 272
    assert all(np.all((s.boxes >= 0) & (s.boxes <= 1)) for s in f.samples)


def test_rendered_set_ball_lines_are_not_drones(tmp_path):
    """`aircatch dataset render` labels: class 0 drone, class 1/2 balls with three extra columns
    (distance, visible fraction, diameter); the drone training and evaluation keep class 0 only."""
    _image(tmp_path / "images" / "000000.jpg")
    _image(tmp_path / "images" / "000001.jpg")
    (tmp_path / "labels").mkdir()
    (tmp_path / "labels" / "000000.txt").write_text(
        "0 0.5 0.5 0.25 0.5\n1 0.2 0.2 0.1 0.1 17.5861 1.0000 6.3702\n"
        "2 0.8 0.8 0.1 0.1 9.1 0.5 4.2\n")
    (tmp_path / "labels" / "000001.txt").write_text("1 0.3 0.3 0.1 0.1 4.9 1.0 22.3\n")
    f = read_yolo_folder(tmp_path)
    assert f.n_boxes == 4
    a, b = f.samples
    assert a.classes.tolist() == [0, 1, 2]
    np.testing.assert_allclose(a.boxes_xyxy(64, 48), [[24, 12, 40, 36]])
    assert b.boxes_xyxy(64, 48).shape == (0, 4)          # a ball-only frame is a drone negative
    np.testing.assert_allclose(b.boxes_xyxy(64, 48, class_id=1), [[16, 12, 22.4, 16.8]])


def test_drone_training_keeps_drone_boxes_only(tmp_path):
    """The trainer (optional `train` extra) caches class-0 boxes only."""
    pytest.importorskip("torch")
    from aircatch.training.train_drone import load_training_set, load_val_set

    _image(tmp_path / "images" / "000000.jpg")
    _image(tmp_path / "images" / "000001.jpg")
    (tmp_path / "labels").mkdir()
    (tmp_path / "labels" / "000000.txt").write_text(
        "0 0.5 0.5 0.25 0.5\n1 0.2 0.2 0.1 0.1 17.5861 1.0000 6.3702\n")
    (tmp_path / "labels" / "000001.txt").write_text("1 0.3 0.3 0.1 0.1 4.9 1.0 22.3\n")
    cached = load_training_set([str(tmp_path)], cache_side=64, log=lambda m: None)
    assert [len(c.boxes) for c in cached] == [1, 0]
    val = load_val_set(str(tmp_path), 64)
    assert [len(g) for g in val.boxes] == [1, 0]


def test_drone_evaluation_ignores_ball_lines(tmp_path):
    pytest.importorskip("onnxruntime")
    from aircatch.perception.drone_detector import evaluate_drone

    _image(tmp_path / "a.jpg")
    (tmp_path / "a.txt").write_text("1 0.2 0.2 0.1 0.1 17.5 1.0 6.4\n0 0.5 0.5 0.25 0.5\n")
    _image(tmp_path / "b.jpg")
    (tmp_path / "b.txt").write_text("1 0.3 0.3 0.1 0.1 4.9 1.0 22.3\n")
    assert evaluate_drone(tmp_path)["n_gt"] == 1
    assert evaluate_drone(tmp_path, class_id=1)["n_gt"] == 2
