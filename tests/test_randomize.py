"""Randomised scenarios: each trial draws its own conditions from its seed, inside the ranges;
a trial replays bit for bit; ranges no trial could fly are rejected at load, naming the field."""

from __future__ import annotations

import math

import numpy as np
import pytest

from aircatch.config import load_scenario
from aircatch.config.loader import parse_scenario
from aircatch.config.randomize import draw_trial
from aircatch.errors import ScenarioError
from aircatch.experiments.mission_run import run_mission

BASE = {"name": "r",
        "target": {"pattern": {"type": "line", "center_m": [0.0, 0.0, 8.0], "length_m": 16.0}},
        "uavs": [{"name": "grabber", "role": "grabber", "manipulator": {},
                  "grabber": {"initial_guess_m": [0.0, 0.0, 6.4]},
                  "cameras": [{"name": "body", "position_m": [0.1, 0.0, 0.2]},
                              {"name": "ee", "mount": "end_effector"}]},
                 {"name": "tracker", "role": "tracker", "cameras": [{"name": "tcam", "pitch_up_deg": -20.0}]}]}
RANGES = {"target": {"center_x_m": [-15.0, 15.0], "center_y_m": [-10.0, 10.0], "altitude_m": [7.0, 9.5],
                     "heading_deg": [-180.0, 180.0], "speed_mps": [1.0, 2.0], "phase": [0.0, 0.999],
                     "swing_deg": [0.0, 10.0]},
          "uav_start": {"distance_m": [12.0, 30.0], "yaw_deg": [-180.0, 180.0]},
          "wind": {"speed_mps": [0.0, 5.0], "direction_deg": [-180.0, 180.0]},
          "prior_error_m": [0.0, 3.0], "mount_error_deg": 0.5}


def _sc(**ranges):
    return parse_scenario({**BASE, "randomize": {**RANGES, **ranges}})


def test_drawn_conditions_stay_inside_their_ranges():
    sc = _sc()
    starts_apart = []
    for seed in range(60):
        d, cond = draw_trial(sc, seed)
        assert d.randomize is None and cond
        p = d.target.pattern
        assert -15 <= p.center_m[0] <= 15 and -10 <= p.center_m[1] <= 10 and 7 <= p.center_m[2] <= 9.5
        assert -180 <= p.heading_deg <= 180 and 1.0 <= p.speed_mps <= 2.0 and 0 <= p.phase < 1
        assert math.hypot(*d.target.rod.initial_swing_deg) <= 10.0 + 1e-9
        assert 0 <= d.wind.mean_speed_mps <= 5 and d.wind.turbulence.w20_mps == d.wind.mean_speed_mps
        g, t = d.uavs
        for u in d.uavs:
            dist = math.hypot(u.start_m[0] - p.center_m[0], u.start_m[1] - p.center_m[1])
            assert 12 - 1e-9 <= dist <= 30 + 1e-9 and -180 <= u.start_yaw_deg <= 180
            # Inside the arena's fence with the margin (100 x 60 m arena, 5 m margin).
            assert abs(u.start_m[0]) <= 45 and abs(u.start_m[1]) <= 25
            for c in u.cameras:
                assert all(abs(a) <= 0.5 for a in c.calibration_error_deg)
        starts_apart.append(math.hypot(g.start_m[0] - t.start_m[0], g.start_m[1] - t.start_m[1]))
        ball = np.array(p.center_m) - [0, 0, 1.5 + 0.09]
        prior_err = math.hypot(*(np.array(g.grabber.initial_guess_m) - ball)[:2])
        assert prior_err <= 3.0 + 1e-9 and g.grabber.initial_guess_m[2] == pytest.approx(ball[2])
    assert min(starts_apart) >= 4.0
    # Draws spread over their ranges rather than sitting at one value.
    centres = np.array([draw_trial(sc, s)[0].target.pattern.center_m for s in range(60)])
    assert np.ptp(centres[:, 0]) > 20 and np.ptp(centres[:, 1]) > 12


def test_same_seed_same_draw_other_seed_other_draw():
    sc = _sc()
    a, b, c = draw_trial(sc, 4), draw_trial(sc, 4), draw_trial(sc, 5)
    assert a == b and a[0] != c[0]
    # The scenario's own seed does not enter the draw: the trial number does.
    assert draw_trial(sc.model_copy(update={"seed": 9}), 4)[0].target == a[0].target


def test_decoys_are_placed_near_the_drawn_path():
    data = {**BASE, "objects": [{"name": "box", "kind": "decoy_box", "position_m": [30.0, 20.0, 0.5]},
                                {"name": "wall", "kind": "obstacle", "position_m": [-30.0, -20.0, 1.0]}],
            "randomize": {**RANGES, "decoys_from_path_m": [2.0, 6.0]}}
    sc = parse_scenario(data)
    for seed in range(10):
        d, cond = draw_trial(sc, seed)
        box, wall = d.objects
        p = d.target.pattern
        h = math.radians(p.heading_deg)
        rel = np.array(box.position_m[:2]) - np.array(p.center_m[:2])
        along, across = rel @ [math.cos(h), math.sin(h)], rel @ [-math.sin(h), math.cos(h)]
        # Within 2-6 m of a point of the line's 16 m (+- 8 m) of travel.
        assert abs(along) <= 8.0 + 6.0 and abs(across) <= 6.0 and np.linalg.norm(rel) >= 0.0
        assert wall.position_m == (-30.0, -20.0, 1.0) and "box_m" in cond


@pytest.mark.slow
def test_a_trial_replays_bit_for_bit():
    sc = load_scenario("moving")
    sc = sc.model_copy(update={"sim": sc.sim.model_copy(update={"duration_s": 15.0})})
    a, b = run_mission(sc, seed=11), run_mission(sc, seed=11)
    assert a.conditions == b.conditions and a.conditions is not None
    assert a.mission_log == b.mission_log and a.min_clearance_m == b.min_clearance_m
    c = run_mission(sc, seed=12)
    assert c.conditions != a.conditions


@pytest.mark.parametrize("patch, field", [
    ({"wind": {"speed_mps": [5.0, 1.0]}}, "randomize.wind.speed_mps"),
    ({"target": {**RANGES["target"], "center_x_m": [-45.0, 45.0]}}, "randomize.target.center_x_m"),
    ({"target": {**RANGES["target"], "speed_mps": [1.0, 25.0]}}, "randomize.target.speed_mps"),
    ({"target": {**RANGES["target"], "altitude_m": [1.0, 9.0]}}, "randomize.target.altitude_m"),
    ({"target": {**RANGES["target"], "altitude_m": [7.0, 30.0]}}, "randomize.target.altitude_m"),
    ({"target": {**RANGES["target"], "phase": [0.0, 1.5]}}, "randomize.target.phase"),
    ({"uav_start": {"distance_m": [-3.0, 10.0]}}, "randomize.uav_start.distance_m"),
    ({"mount_error_deg": 20.0}, "randomize.mount_error_deg"),
    ({"decoys_from_path_m": [1.0, 2.0]}, "randomize.decoys_from_path_m"),
    ({"wind": {"gusts": 3}}, "randomize.wind.gusts"),
])
def test_bad_ranges_are_rejected_naming_the_field(patch, field):
    with pytest.raises(ScenarioError) as e:
        _sc(**patch)
    assert field in str(e.value)


def test_speed_on_a_hovering_target_is_rejected():
    data = {**BASE, "target": {"pattern": {"type": "hover"}}, "randomize": {"target": {"speed_mps": [1.0, 2.0]}}}
    with pytest.raises(ScenarioError, match="hover pattern has no speed"):
        parse_scenario(data)


def test_a_tracker_searching_in_the_target_s_band_is_rejected():
    # Targets drawn up to 10.5 m: the default 12 m search would pass 1.5 m over the highest.
    with pytest.raises(ScenarioError, match=r"uavs.tracker.tracker.takeoff_altitude_m \(12.0 m\) must clear "
                                            r"the target's highest altitude \(10.5 m\)"):
        _sc(target={**RANGES["target"], "altitude_m": [7.0, 10.5]})
    raised = {**BASE, "uavs": [BASE["uavs"][0], {**BASE["uavs"][1], "tracker": {"takeoff_altitude_m": 13.0}}],
              "randomize": {**RANGES, "target": {**RANGES["target"], "altitude_m": [7.0, 10.5]}}}
    assert parse_scenario(raised).uavs[1].tracker.takeoff_altitude_m == 13.0


def test_starts_that_cannot_fit_fail_with_a_clear_error():
    # Beyond the arena for any bearing: rejected at load.
    with pytest.raises(ScenarioError, match="uav_start.distance_m"):
        _sc(uav_start={"distance_m": [200.0, 300.0]})
    # A ring of 12-13 m cannot hold two take-off spots 50 m apart: the draw says so.
    sc = _sc(uav_start={"distance_m": [12.0, 13.0], "min_spacing_m": 50.0})
    with pytest.raises(ScenarioError, match="found no take-off spot for tracker"):
        draw_trial(sc, 0)


def test_packaged_paper_scenarios_draw_the_field_ranges():
    for name in ("static", "moving", "collaborative"):
        sc = load_scenario(name)
        r = sc.randomize
        assert r is not None and r.uav_start.distance_m == (12.0, 30.0) and r.wind.speed_mps == (0.0, 5.0)
        assert r.target.center_x_m == (-15.0, 15.0) and r.target.center_y_m == (-10.0, 10.0)
        if name != "static":
            assert r.target.heading_deg == (-180.0, 180.0) and r.target.speed_mps == (1.0, 2.0)
