"""Scenario files: the packaged ones load, and bad ones fail at load naming the field."""

import pytest
import yaml

from aircatch.config import available_scenarios, load_scenario
from aircatch.config.loader import parse_scenario, with_changes
from aircatch.errors import ScenarioError
from aircatch.experiments.sensitivity import ROWS_BY_NAME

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
    ({"uavs": [{"name": "a", "role": "tracker", "cameras": [{"name": "c", "pitch_up_deg": -20.0}],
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


INF, NAN = float("inf"), float("nan")
GRABBER = {"name": "g", "role": "grabber", "manipulator": {},
           "cameras": [{"name": "body"}, {"name": "ee", "mount": "end_effector"}]}
TRACKER = {"name": "t", "role": "tracker", "cameras": [{"name": "tcam", "pitch_up_deg": -20.0}]}


@pytest.mark.parametrize("patch, field", [
    # Infinity, NaN and booleans where a number belongs.
    ({"sim": {"duration_s": INF}}, "sim.duration_s"),
    ({"sim": {"duration_s": True}}, "sim.duration_s"),
    ({"wind": {"mean_speed_mps": INF}}, "wind.mean_speed_mps"),
    ({"wind": {"direction_deg": NAN}}, "wind.direction_deg"),
    ({"uavs": [{"name": "a", "start_m": [NAN, 0.0, 0.0]}]}, "uavs.0.start_m.0"),
    ({"target": {"pattern": {"type": "hover", "center_m": [0.0, 0.0, NAN]}}}, "target.pattern.hover.center_m.2"),
    ({"comms": {"latency_s": INF}}, "comms.latency_s"),
    ({"uavs": [{"name": "a", "sensors": {"estimator": {"preset": "gnss", "yaw_sigma_deg": NAN}}}]},
     "uavs.0.sensors.estimator.yaw_sigma_deg"),
    ({"render": {"multisamples": True}}, "render.multisamples"),
    ({"seed": 2.0}, "seed"),
    # Rates, sizes and lengths no run could have.
    ({"sim": {"physics_rate_hz": 1e9}}, "sim.physics_rate_hz"),
    ({"sim": {"guidance_rate_hz": 1e-3}}, "sim.guidance_rate_hz"),
    ({"sim": {"camera_rate_hz": 1e-3}}, "sim.camera_rate_hz"),
    ({"sim": {"control_rate_hz": 50.0, "air_rate_hz": 10.0, "camera_rate_hz": 60.0}}, "camera_rate_hz"),
    ({"sim": {"duration_s": 1e7}}, "sim.duration_s"),
    ({"arena": {"size_x": 1e6}}, "arena.size_x"),
    ({"arena": {"size_y": 2.0}}, "arena.size_y"),
    ({"uavs": [{"name": "a", "airframe": {"body_size_m": [0.47, 4.7e11, 0.11]}}]}, "uavs.0.airframe.body_size_m.1"),
    ({"uavs": [{"name": "a", "airframe": {"inertia_kgm2": [0.01, 0.01, 0.081]}}]}, "inertia_kgm2"),
    ({"uavs": [{"name": "a", "cameras": [{"name": "c", "position_m": [2e11, 0.0, 0.0]}]}]},
     "uavs.0.cameras.0.position_m.0"),
    ({"uavs": [{"name": "a", "tracker": {"search_lane_m": 1e-9}}]}, "uavs.0.tracker.search_lane_m"),
    ({"uavs": [{"name": "a", "airframe": {"drag_coefficient": [0.035, 0.035, 7e10]}}]},
     "uavs.0.airframe.drag_coefficient.2"),
    ({"uavs": [{"name": "a", "start_m": [0.0, 0.0, 1e12]}]}, "uavs.0.start_m.2"),
    ({"uavs": [{"name": "a", "start_m": [0.0, 0.0, 150.0]}]}, "uavs.a.start_m"),
    ({"seed": 10**400}, "seed"),
    # Names that would not be one folder's.
    ({"name": "../../../x"}, "name"),
    ({"name": "a/b"}, "name"),
    ({"name": "x" * 300}, "name"),
    ({"uavs": [{"name": "a", "cameras": [{"name": "../c"}]}]}, "uavs.0.cameras.0.name"),
    # Cross-field: a validated scenario must be one that runs.
    ({"uavs": [{**GRABBER, "cameras": [{"name": "ee", "mount": "end_effector"}]}]}, "mount body"),
    ({"uavs": [{**GRABBER, "cameras": [{"name": "body"}]}]}, "mount end_effector"),
    ({"uavs": [{**TRACKER, "cameras": []}]}, "a tracker needs a camera"),
    # A level camera would hold the ball 1 deg from the bottom of its image.
    ({"uavs": [{**TRACKER, "cameras": [{"name": "tcam"}]}]}, "uavs.t.cameras.tcam.pitch_up_deg"),
    ({"target": {"airframe": {"motor_time_constant_s": 1e-4}}}, "target.airframe.motor_time_constant_s"),
    # A gain the control rate cannot resolve: the loop diverges within a step or two.
    ({"uavs": [{"name": "a", "autopilot": {"rate_rp_p": 1e6}}]}, "uavs.a.autopilot.rate_rp_p"),
    ({"sim": {"control_rate_hz": 50.0, "air_rate_hz": 10.0, "camera_rate_hz": 25.0},
      "target": {"autopilot": {"vel_z_p": 60.0}}}, "target.autopilot.vel_z_p"),
    ({"uavs": [GRABBER, {**TRACKER, "tracker": {"report_rate_hz": 0.2}}]}, "uavs.t.tracker.report_rate_hz"),
    ({"uavs": [GRABBER, {**TRACKER, "tracker": {"report_rate_hz": 50.0}}], "comms": {"max_rate_hz": 100.0}},
     "uavs.t.tracker.report_rate_hz"),
    ({"uavs": [{"name": "a", "separation": {"broadcast_rate_hz": 0.1}}, {"name": "b", "start_m": [5.0, 0.0, 0.0]}]},
     "uavs.a.separation.broadcast_rate_hz"),
    ({"target": {"pattern": {"type": "hover", "center_m": [100.0, 0.0, 8.0]}}}, "target.pattern.center_m x"),
    ({"target": {"pattern": {"type": "line", "center_m": [45.0, 0.0, 8.0], "length_m": 20.0}}},
     "target.pattern.center_m x"),
    ({"objects": [{"name": "box", "kind": "decoy_box", "position_m": [0.0, 1e300, 0.5]}]}, "objects.0.position_m.1"),
])
def test_implausible_scenario_is_rejected_naming_the_field(patch, field):
    message = _error({**GOOD, **patch})
    assert field in message and "\n" not in message


def test_every_config_number_is_strict_and_finite():
    # The models refuse non-finite numbers everywhere (no field means "no limit" by infinity),
    # and every number is strict: walk each config model's schema for a lax or non-finite one.
    from aircatch.config.models import StrictModel
    from aircatch.perception.ball_eval import DatasetMeta
    import aircatch.vehicle.mavlink_config  # noqa: F401 - registers the fly config models

    def models(cls):
        yield cls
        for sub in cls.__subclasses__():
            yield from models(sub)

    def numbers(schema):
        if isinstance(schema, dict):
            if schema.get("type") in ("float", "int"):
                yield schema
            for v in schema.values():
                yield from numbers(v)
        elif isinstance(schema, list | tuple):
            for v in schema:
                yield from numbers(v)

    checked = 0
    for cls in [*models(StrictModel), DatasetMeta]:
        if cls is StrictModel:
            continue
        assert cls.model_config.get("allow_inf_nan") is False, cls.__name__
        own = cls.__pydantic_core_schema__
        for s in numbers(own):
            checked += 1
            assert s.get("strict") is True, f"{cls.__name__}: a lax {s['type']} in {s}"
    assert checked > 200


def test_unreadable_and_hostile_files_give_one_line(tmp_path):
    def err(name: str, content: bytes) -> str:
        p = tmp_path / name
        p.write_bytes(content)
        with pytest.raises(ScenarioError) as e:
            load_scenario(p)
        assert "\n" not in str(e.value)
        return str(e.value)

    assert "not UTF-8" in err("latin1.yaml", "name: caf\u00e9\nuavs: [{name: a}]\n".encode("latin-1"))
    assert "nested deeper than" in err("deep.yaml", ("name: [" + "[" * 3000 + "]" * 3000 + "]\n").encode())
    assert "nested deeper than" in err("deep_ok_for_yaml.yaml", ("name: " + "[" * 40 + "]" * 40 + "\n").encode())
    assert "nested deeper than" in err("cycle.yaml", b"name: &a [*a]\nuavs: [{name: a}]\n")
    bomb = "a: &a [" + ",".join(["x"] * 10) + "]\n" + "".join(
        f"{c}: &{c} [" + ",".join([f"*{p}"] * 10) + "]\n" for p, c in zip("abcdefg", "bcdefgh"))
    assert "more than" in err("bomb.yaml", bomb.encode())
    assert "larger than" in err("big.yaml", b"#" * (2 << 20))
    one = err("broken.yaml", b"uavs: [ {name: a\n")
    assert "not valid YAML (line 2" in one


def test_seed_override_is_validated_as_the_files_own(tmp_path):
    f = tmp_path / "mine.yaml"
    f.write_text(yaml.safe_dump(GOOD))
    with pytest.raises(ScenarioError, match="field seed"):
        load_scenario(f, seed=10**30)


def test_a_changed_config_is_validated_again_as_a_whole():
    """Sweeps, overrides and drawn trials change configs in code; what no file could hold is
    refused by field there too, not flown."""
    sc = load_scenario("decoys")
    with pytest.raises(ScenarioError, match="field mean_speed_mps"):
        with_changes(sc.wind, mean_speed_mps=float("nan"))
    cam = sc.uavs[0].cameras[0]
    with pytest.raises(ScenarioError, match="field latency_s"):
        with_changes(cam, latency_s=-0.1)
    twice = (*sc.objects, sc.objects[0])
    with pytest.raises(ScenarioError, match="(whole)"):
        with_changes(sc, objects=twice)
    moved = with_changes(sc, seed=7)
    assert moved.seed == 7 and moved.objects == sc.objects and moved.uavs == sc.uavs


def test_a_sensitivity_value_no_world_could_have_is_refused_by_field():
    sc = load_scenario("collaborative")
    with pytest.raises(ScenarioError, match="field latency_s"):
        ROWS_BY_NAME["camera latency"].apply(sc, float("inf"))
    with pytest.raises(ScenarioError, match="field w20_mps"):
        ROWS_BY_NAME["mean wind"].apply(sc, -3.0)
