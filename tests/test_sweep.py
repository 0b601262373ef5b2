"""`aircatch sweep`: fields set by dotted path reach the missions, bad parameters stop the sweep
before any trial, every trial is one Parquet row, a crashed trial is a row, and an interrupted
sweep resumes without flying its finished trials again."""

import json

import pyarrow.parquet as pq
import pytest

from aircatch.config import load_scenario
from aircatch.errors import ScenarioError
from aircatch.experiments import sweep as sweep_mod
from aircatch.experiments.sweep import JOURNAL, SPEC, parse_param, points, run_sweep, with_fields


@pytest.fixture(scope="module")
def static():
    return load_scenario("static")


def test_a_dotted_path_sets_the_field_of_the_named_uav(static):
    sc = with_fields(static, {"uavs.grabber.grabber.closing_speed_mps": 1.1, "sim.duration_s": 7})
    assert sc.uavs[0].grabber.closing_speed_mps == 1.1 and sc.sim.duration_s == 7
    assert static.uavs[0].grabber.closing_speed_mps != 1.1


@pytest.mark.parametrize("spec, message", [
    ("sim.durationx=2", r"sim.durationx names no field \(there: .*duration_s"),
    ("uavs.grabberx.grabber.closing_speed_mps=1", r"uavs.grabberx names no element \(there: grabber\)"),
    ("uavs.grabber.grabber.closing_speed_mps=-1", r"closing_speed_mps: Input should be greater than 0"),
    ("wind.mean_speed_mps=2", r"wind.mean_speed_mps is drawn afresh in every trial"),
])
def test_bad_parameters_stop_the_sweep_before_any_trial_naming_the_field(static, tmp_path, spec, message):
    with pytest.raises(ScenarioError, match=message):
        run_sweep(static, [parse_param(spec)], 1, tmp_path / "out")
    assert not (tmp_path / "out" / JOURNAL).exists()


@pytest.mark.parametrize("spec", ["sim.duration_s", "sim.duration_s=", "sim.duration_s=5:2", "sim.duration_s=[1"])
def test_unreadable_parameters_are_refused(spec):
    with pytest.raises(ScenarioError, match="--param"):
        parse_param(spec)


def test_grids_cross_their_values_and_draws_stay_in_their_ranges():
    grid = points([parse_param("a.b=1,2,3"), parse_param("c=x,y")], None, 0)
    assert len(grid) == 6 and {(p["a.b"], p["c"]) for p in grid} == {(a, c) for a in (1, 2, 3) for c in "xy"}
    drawn = points([parse_param("a.b=2.0:3.0"), parse_param("c=x,y")], 50, 4)
    assert len(drawn) == 50 and all(2.0 <= p["a.b"] <= 3.0 and p["c"] in "xy" for p in drawn)
    assert drawn == points([parse_param("a.b=2.0:3.0"), parse_param("c=x,y")], 50, 4)
    with pytest.raises(ScenarioError, match="needs --draws"):
        points([parse_param("a.b=2.0:3.0")], None, 0)


def test_each_trial_is_a_row_with_its_parameters_and_the_value_reaches_the_mission(static, tmp_path):
    res = run_sweep(static, [parse_param("sim.duration_s=1.5,2.5")], 2, tmp_path)
    rows = pq.read_table(tmp_path / "sweep.parquet").to_pylist()
    assert [(r["sim.duration_s"], r["seed"]) for r in rows] == [(1.5, 0), (1.5, 1), (2.5, 0), (2.5, 1)]
    # Too short to capture: each mission ran out of its own time.
    for r in rows:
        assert r["cause"] == "time_out" and r["duration_s"] == pytest.approx(r["sim.duration_s"], abs=0.05)
    assert "| 1.5 | 2 | 0/2 (0.0%)" in res.table()
    # Worker processes fly the same trials to the same results.
    run_sweep(static, [parse_param("sim.duration_s=1.5,2.5")], 2, tmp_path / "pool", workers=2)
    pooled = pq.read_table(tmp_path / "pool" / "sweep.parquet").to_pylist()
    assert [{k: v for k, v in r.items() if k != "wall_s"} for r in pooled] == \
        [{k: v for k, v in r.items() if k != "wall_s"} for r in rows]


def test_a_crashed_trial_is_an_error_row_and_the_sweep_goes_on(static, tmp_path, monkeypatch):
    real = sweep_mod.run_mission

    def flaky(scenario, seed, camera):
        if seed == 1:
            raise RuntimeError("the physics blew up")
        return real(scenario, seed=seed, camera=camera)

    monkeypatch.setattr(sweep_mod, "run_mission", flaky)
    run_sweep(static, [parse_param("sim.duration_s=1.5")], 3, tmp_path)
    rows = pq.read_table(tmp_path / "sweep.parquet").to_pylist()
    assert [r["cause"] for r in rows] == ["time_out", "error", "time_out"]
    assert rows[1]["error"] == "RuntimeError: the physics blew up" and rows[1]["captured"] is False


def test_an_interrupted_sweep_resumes_without_flying_finished_trials(static, tmp_path, monkeypatch):
    real = sweep_mod.run_mission
    flown = []

    def interrupted_at_the_third(scenario, seed, camera):
        if len(flown) == 2:
            raise KeyboardInterrupt
        flown.append((scenario.sim.duration_s, seed))
        return real(scenario, seed=seed, camera=camera)

    monkeypatch.setattr(sweep_mod, "run_mission", interrupted_at_the_third)
    params = [parse_param("sim.duration_s=1.5,2.0")]
    first = run_sweep(static, params, 2, tmp_path)
    assert first.interrupted and len(first.rows) == 2
    # A line half written when the process died is flown again, not misread.
    with (tmp_path / JOURNAL).open("a") as f:
        f.write('{"point": 1, "se')
    flown.clear()
    monkeypatch.setattr(sweep_mod, "run_mission", lambda scenario, seed, camera: (
        flown.append((scenario.sim.duration_s, seed)), real(scenario, seed=seed, camera=camera))[1])
    second = run_sweep(static, params, 2, tmp_path)
    assert not second.interrupted and flown == [(2.0, 0), (2.0, 1)]
    rows = pq.read_table(tmp_path / "sweep.parquet").to_pylist()
    assert [(r["sim.duration_s"], r["seed"]) for r in rows] == [(1.5, 0), (1.5, 1), (2.0, 0), (2.0, 1)]
    flown.clear()
    run_sweep(static, params, 2, tmp_path)
    assert flown == []
    # Another sweep in the same folder is refused rather than mixed in.
    assert json.loads((tmp_path / SPEC).read_text())["trials"] == 2
    with pytest.raises(ScenarioError, match="holds another sweep"):
        run_sweep(static, params, 3, tmp_path)
