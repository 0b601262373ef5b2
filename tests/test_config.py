"""Scenario files: the packaged ones load, and bad ones fail at load naming the field."""

import pytest
import yaml

from aircatch.config import available_scenarios, load_scenario
from aircatch.config.loader import parse_scenario
from aircatch.errors import ScenarioError

GOOD = {"name": "x", "uavs": [{"name": "a"}]}


def test_packaged_scenarios_load_with_paper_defaults():
    names = available_scenarios()
    assert {"static", "moving", "collaborative"} <= set(names)
    for n in names:
        sc = load_scenario(n)
        assert sc.target.rod.rod_length_m == 1.5
        assert sc.target.rod.ball_diameter_m == 0.18
        assert sc.sim.guidance_rate_hz == 20.0
    collab = load_scenario("collaborative")
    assert {u.role.value for u in collab.uavs} == {"grabber", "tracker"}
    assert collab.wind.mean_speed_mps == 3.0


def _error(data) -> str:
    with pytest.raises(ScenarioError) as e:
        parse_scenario(data)
    return str(e.value)


@pytest.mark.parametrize("patch, field", [
    ({"uavs": [{"name": "a", "wingspan": 3}]}, "uavs.0.wingspan"),
    ({"uavs": [{"name": "a", "airframe": {"mass_kg": "heavy"}}]}, "uavs.0.airframe.mass_kg"),
    ({"uavs": [{"name": "a", "airframe": {"mass_kg": -2.0}}]}, "uavs.0.airframe.mass_kg"),
    ({"arena": {"height": 1.2}, "target": {"pattern": {"type": "hover", "center_m": [0, 0, 1.0]}}},
     "rod_length_m"),
    ({"target": {"pattern": {"type": "line", "speed_mps": 25.0}}}, "speed_mps"),
    ({"uavs": [{"name": "a", "autopilot": {"max_speed_xy_mps": 30.0}}]}, "max_speed_xy_mps"),
    ({"target": {"pattern": {"type": "spiral"}}}, "target.pattern"),
    ({"sim": {"physics_rate_hz": 500, "control_rate_hz": 300}}, "control_rate_hz"),
    ({"target": {"rod": {"detach_force_n": 0}}}, "target.rod.detach_force_n"),
    ({"uavs": []}, "uavs"),
    ({"referee": {"min_separation_m": -1.0}}, "referee.min_separation_m"),
    ({"referee": {"min_separation_m": 6.0}}, "separation.guard_distance_m"),
    ({"uavs": [{"name": "a", "role": "tracker", "cameras": [{"name": "c"}],
                "separation": {"broadcast_rate_hz": 18.0}}]}, "comms.max_rate_hz"),
])
def test_bad_scenario_is_rejected_naming_the_field(patch, field):
    data = {**GOOD, **patch}
    assert field in _error(data)


def test_broken_yaml_and_missing_file_give_clear_errors(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("uavs: [ {name: a\n")
    with pytest.raises(ScenarioError, match="not valid YAML"):
        load_scenario(bad)
    with pytest.raises(ScenarioError, match="not found"):
        load_scenario(tmp_path / "missing.yaml")
    with pytest.raises(ScenarioError, match="unknown scenario"):
        load_scenario("no_such_scenario")
    lst = tmp_path / "list.yaml"
    lst.write_text(yaml.safe_dump([1, 2]))
    with pytest.raises(ScenarioError, match="mapping"):
        load_scenario(lst)


def test_file_round_trip_and_seed_override(tmp_path):
    f = tmp_path / "mine.yaml"
    f.write_text(yaml.safe_dump(GOOD))
    sc = load_scenario(f, seed=7)
    assert sc.name == "x" and sc.seed == 7
    with pytest.raises(ScenarioError):
        load_scenario(f, seed=-1)
