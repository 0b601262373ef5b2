"""Every command's happy path runs, and bad input ends in one line and exit status 2."""

import json

import imageio_ffmpeg
import pytest

from aircatch.cli import main
from aircatch.experiments.bench_world import bench_world


def test_scenarios_lists_the_paper_experiments(capsys):
    assert main(["scenarios", "--json"]) == 0
    names = json.loads(capsys.readouterr().out)
    assert {"static", "moving", "collaborative"} <= set(names)


def test_validate_good_and_bad_files(tmp_path, capsys):
    good = tmp_path / "good.yaml"
    good.write_text("name: g\nuavs: [{name: a}]\n")
    assert main(["validate", str(good)]) == 0
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: b\nuavs: [{name: a, airframe: {mass_kg: -1}}]\n")
    assert main(["validate", str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "uavs.0.airframe.mass_kg" in err[0]


@pytest.mark.parametrize("content, says", [
    (b"name: b\nsim: {duration_s: .inf}\nuavs: [{name: a}]\n", "sim.duration_s"),
    (b"name: b\nsim: {duration_s: true}\nuavs: [{name: a}]\n", "sim.duration_s"),
    (b"name: b\nwind: {mean_speed_mps: .nan}\nuavs: [{name: a}]\n", "wind.mean_speed_mps"),
    (b"name: b\nsim: {physics_rate_hz: 1.0e+9}\nuavs: [{name: a}]\n", "sim.physics_rate_hz"),
    (b"name: ../../../x\nuavs: [{name: a}]\n", "field name"),
    (b"name: \xff\xfe\nuavs: [{name: a}]\n", "not UTF-8"),
    (b"name: " + b"[" * 3000 + b"]" * 3000 + b"\n", "nested deeper than"),
])
def test_validate_refuses_hostile_files_in_one_line(tmp_path, capsys, content, says):
    f = tmp_path / "bad.yaml"
    f.write_bytes(content)
    assert main(["validate", str(f)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and says in err[0]


def test_default_run_folders_stay_in_runs():
    from aircatch.errors import AircatchError
    from aircatch.experiments.run_outputs import RUNS_DIR, run_folder

    assert run_folder("static-seed2-model") == RUNS_DIR / "static-seed2-model"
    for label in ("../../../x-seed0-model", "a/b", "..", "/etc/x"):
        with pytest.raises(AircatchError, match="one folder inside"):
            run_folder(label)


@pytest.mark.slow
def test_world_command_writes_video_plot_and_summary(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["world", "collaborative", "--duration", "1.0", "--seed", "2", "--out", str(out), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["seed"] == 2 and summary["ball_attached"] is True
    assert json.loads((out / "summary.json").read_text())["duration_s"] == pytest.approx(1.0)
    assert (out / "trajectory.png").stat().st_size > 10_000
    reader = imageio_ffmpeg.read_frames(str(out / "world.mp4"))
    meta = next(reader)
    assert meta["size"] == (960, 720)
    assert sum(1 for _ in reader) == summary["video_frames"] >= 29


def test_unknown_scenario_is_one_line_error(capsys):
    assert main(["world", "nowhere", "--duration", "1"]) == 2
    assert "unknown scenario" in capsys.readouterr().err


@pytest.mark.slow
def test_bench_world_reports_figures():
    r = bench_world(seconds=1.0, render_seconds=0.3, block_seconds=0.5)
    assert r["blocks"] == 2
    assert r["uavs"] == 3 and r["cameras"] == 3
    assert r["physics_control_rtf"] > 0 and r["with_cameras_rtf"] > 0
    assert r["physics_control_rtf_cpu"] > 0 and r["with_cameras_rtf_cpu"] > 0


@pytest.mark.slow
def test_bench_mission_reports_figures(capsys):
    assert main(["bench", "mission", "--trials", "1", "--first-seed", "2", "--json"]) == 0
    r = json.loads(capsys.readouterr().out)
    assert r["scenario"] == "static" and r["camera"] == "model" and r["import_s"] >= 0
    (m,) = r["missions"]
    # Seed 2 is a capture (as in the run command's test below): the whole mission was flown.
    assert m["seed"] == 2 and m["cause"] == "captured" and m["sim_s"] > 10
    assert m["rtf"] > 0 and m["rtf_cpu"] > 0 and r["rtf_median"] == m["rtf"]


@pytest.mark.slow
def test_run_command_writes_the_outputs_folder(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["run", "static", "--seed", "2", "--no-video", "--out", str(out), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["captured"] is True and summary["cause"] == "captured"
    for name in ("summary.json", "trajectory.png", "range.png", "run.mcap"):
        assert (out / name).stat().st_size > 1000
    from mcap_ros2.reader import read_ros2_messages

    topics = {m.channel.topic for m in read_ros2_messages(str(out / "run.mcap"))}
    assert {"/tf", "/grabber/pose", "/events", "/grabber/mission_state"} <= topics
