"""The perception commands' happy paths on small sets made here, and their errors."""

from __future__ import annotations

import json

import numpy as np
import pytest

from aircatch.cli import main
from aircatch.perception.ball_eval import evaluate_ball
from aircatch.perception.yolo_dataset import read_yolo_folder
from aircatch.sensors.camera_model import load_camera_model_params


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    out = tmp_path_factory.mktemp("sets") / "decoys"
    assert main(["dataset", "render", "decoys", "--frames", "12", "--out", str(out), "--seed", "3",
                 "--json"]) == 0
    return out


def test_dataset_render_writes_a_labelled_yolo_set(dataset, capsys):
    folder = read_yolo_folder(dataset)
    assert len(folder.samples) == 12 and folder.n_missing_labels == 0
    assert (dataset / "README.txt").read_text().count("distance_m") >= 2
    meta = json.loads((dataset / "dataset.json").read_text())
    assert meta["intrinsics"]["width"] == 640 and meta["ball_diameter_m"] == 0.18
    lines = [ln.split() for f in sorted((dataset / "labels").glob("*.txt")) for ln in f.read_text().splitlines()]
    balls = [ln for ln in lines if ln[0] == "1"]
    drones = [ln for ln in lines if ln[0] == "0"]
    assert balls and drones and all(len(ln) == 5 for ln in drones)
    for ln in balls:
        assert len(ln) == 8
        cx, cy, w, h, dist, vis, d_px = (float(x) for x in ln[1:])
        assert 0 <= cx <= 1 and 0 < w <= 1 and 2.0 <= dist <= 45.0 and 0 < vis <= 1
        # The whole circle's diameter is at least the clipped box's size, and f D / r on the
        # optical axis, up to a quarter more towards the corners.
        assert d_px >= w * 640 - 1e-3 and 0.99 <= d_px / (605 * 0.18 / dist) <= 1.25
    # The same folder again is refused with one line.
    assert main(["dataset", "render", "decoys", "--frames", "2", "--out", str(dataset)]) == 2
    assert "already holds" in capsys.readouterr().err


def test_eval_ball_and_drone_report_their_figures(dataset, capsys):
    assert main(["eval", "ball", "--data", str(dataset), "--json"]) == 0
    r = json.loads(capsys.readouterr().out)
    for key in ("precision", "recall", "ap50", "median_centre_error_px", "range_error_median_near",
                "recall_min_size", "false_positive_frame_rate", "n_decoy_detections"):
        assert key in r
    assert r["n_images"] == 12 and r["recall"] > 0.5 and r["median_centre_error_px"] < 1.0
    assert main(["eval", "drone", "--data", str(dataset), "--json"]) == 0
    r = json.loads(capsys.readouterr().out)
    assert r["n_images"] == 12 and r["n_gt"] > 0 and "ap50" in r
    # --min-size 1e6 leaves no drone to count: AP is undefined, every size bin still reported.
    assert main(["eval", "drone", "--data", str(dataset), "--min-size", "1e6", "--json"]) == 0
    big = json.loads(capsys.readouterr().out)
    assert big["n_gt"] == 0 and big["ap50"] is None and sum(b["n_gt"] for b in big["ap_by_size"]) == r["n_gt"]
    assert main(["eval", "drone", "--data", str(dataset), "--min-size", "16"]) == 0
    assert "drones under 16 px" in capsys.readouterr().out
    assert main(["eval", "ball", "--data", str(dataset)]) == 0
    assert "median range error" in capsys.readouterr().out


def test_eval_skips_corrupt_images_and_refuses_a_missing_folder(dataset, tmp_path, capsys):
    bad = tmp_path / "bad"
    (bad / "images").mkdir(parents=True)
    (bad / "labels").mkdir()
    for f in sorted((dataset / "images").glob("*.png"))[:3]:
        (bad / "images" / f.name).write_bytes(f.read_bytes())
        (bad / "labels" / f.with_suffix(".txt").name).write_text(
            (dataset / "labels" / f.with_suffix(".txt").name).read_text())
    (bad / "images" / "broken.png").write_bytes(b"\x89PNG not really")
    r = evaluate_ball(bad)
    assert r["n_corrupt_images"] == 1 and r["n_images"] == 3
    assert main(["eval", "ball", "--data", str(tmp_path / "nowhere")]) == 2
    assert "does not exist" in capsys.readouterr().err


def test_fit_camera_model_writes_a_loadable_file(tmp_path, capsys):
    out = tmp_path / "cm.json"
    small = ["--frames", "25", "--sequences", "2", "--sequence-frames", "5", "--drone-frames", "20"]
    assert main(["fit", "camera-model", "--kind", "tracker", *small, "--out", str(out), "--seed", "7"]) == 0
    assert "written to" in capsys.readouterr().out
    p = load_camera_model_params(out, "tracker")
    assert p.fit["n_frames"] == 25 and p.fit["seed"] == 7 and p.fit["n_sequences"] == 2
    assert p.fit["command"].startswith("aircatch fit camera-model --kind tracker --frames 25")
    assert all(0.0 <= x <= 1.0 for x in p.full.miss_prob) and p.drone_stage_min_width_px > 0
    assert main(["fit", "camera-model", "--frames", "0", "--out", str(out)]) == 2
    # The held-back comparison prints its figures; the fit's own seed is refused.
    assert main(["eval", "camera-model", "--kind", "tracker", *small, "--params", str(out), "--seed", "8"]) == 0
    text = capsys.readouterr().out
    assert "tracker: model against pipeline on 25 held-back frames" in text and "drone stage" in text
    assert main(["eval", "camera-model", "--kind", "tracker", *small, "--params", str(out), "--seed", "7"]) == 2
    assert "hold back another" in capsys.readouterr().err
    assert main(["eval", "ball"]) == 2


def test_bench_perception_reports_both_detectors(capsys):
    assert main(["bench", "perception", "--frames", "30", "--json"]) == 0
    r = json.loads(capsys.readouterr().out)
    assert r["ball"]["n_frames"] == 30 and r["ball"]["fps"] > 0
    assert r["drone"]["fps"] > 0 and r["drone"]["threads"] == 1
    assert np.isfinite(r["ball"]["centre_error_px_median"])


@pytest.mark.parametrize("meta, says", [
    ([1, 2], "must be a JSON object"),
    ({"intrinsics": {"width": 640, "height": 480, "fx": 605.0, "fy": 605.0, "cx": 320.0, "cy": 240.0,
                     "skew": 0.0}}, "field intrinsics.skew"),
    ({"intrinsics": {"width": 640, "height": 480, "fx": 605.0, "fy": 605.0, "cx": 320.0}}, "field intrinsics.cy"),
    ({"ball_diameter_m": "0.18"}, "field ball_diameter_m"),
    ({"ball_diameter_m": 0}, "field ball_diameter_m"),
    ({"ball_diameter_m": float("nan")}, "field ball_diameter_m"),
    ("[" * 3000 + "]" * 3000, "nested deeper than"),
])
def test_eval_ball_refuses_a_broken_dataset_json_naming_the_field(tmp_path, capsys, meta, says):
    import cv2

    (tmp_path / "images").mkdir()
    (tmp_path / "labels").mkdir()
    cv2.imwrite(str(tmp_path / "images" / "000000.png"), np.zeros((48, 64, 3), np.uint8))
    (tmp_path / "labels" / "000000.txt").write_text("")
    (tmp_path / "dataset.json").write_text(meta if isinstance(meta, str) else json.dumps(meta))
    assert main(["eval", "ball", "--data", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and says in err[0], err
