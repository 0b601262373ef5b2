"""Drawing one trial's conditions from a scenario's ``randomize`` ranges.

A scenario with a ``randomize`` section describes a distribution of situations; trial N of a
campaign is the concrete scenario drawn from seed N (its own random stream, so the draw does not
shift the world's or the sensors' noise), and ``aircatch run SCENARIO --seed N`` replays it.
The drawn scenario is validated again, so a draw that breaks a rule of the scenario model fails
with the field named, never deep inside a run.
"""

from __future__ import annotations

import math

import numpy as np

from aircatch.config.loader import with_changes
from aircatch.config.models import ObjectKind, RandomizeConfig, Role, Scenario
from aircatch.errors import ScenarioError

# Tag of the draw's stream in the trial's SeedSequence: the world and the agents use others.
_DRAW_STREAM = 7
# Take-off spots are redrawn until they fit; a range that fails this often cannot be met.
_MAX_TRIES = 200


def _uniform(rng: np.random.Generator, r: tuple[float, float] | None, default: float) -> float:
    return default if r is None else float(rng.uniform(r[0], r[1]))


def _path_points(sc: Scenario, n: int = 400) -> np.ndarray:
    """Points (n, 3) of the target's pattern over one period, for placing decoys near it."""
    from aircatch.world.target_pattern import Figure8, Line, make_pattern

    pat = make_pattern(sc.target.pattern)
    period = pat.period if isinstance(pat, Line) else (
        pat.perimeter / pat.speed if isinstance(pat, Figure8) else 1.0)
    return np.array([pat.reference(t)[0] for t in np.linspace(0.0, period, n, endpoint=False)])


def draw_trial(scenario: Scenario, seed: int) -> tuple[Scenario, dict | None]:
    """The concrete scenario of trial ``seed`` and the conditions drawn for it (None, and the
    scenario unchanged, when it has no ``randomize`` section)."""
    r = scenario.randomize
    if r is None:
        return scenario, None
    rng = np.random.default_rng(np.random.SeedSequence([seed, _DRAW_STREAM]))
    data = scenario.model_dump(mode="python")
    data["randomize"] = None
    cond: dict = {}
    _draw_target(r, data, rng, cond)
    _draw_wind(r, data, rng, cond)
    _draw_starts(r, scenario, data, rng, cond)
    _draw_prior(r, data, rng, cond)
    _draw_mounts(r, data, rng, cond)
    try:
        drawn = Scenario.model_validate(data)
    except ValueError as e:
        raise ScenarioError(f"{scenario.name}: trial {seed} drew an invalid scenario ({e})") from None
    if r.decoys_from_path_m is not None:
        drawn = _place_decoys(r, drawn, rng, cond)
    return drawn, cond


def _draw_target(r: RandomizeConfig, data: dict, rng: np.random.Generator, cond: dict) -> None:
    t, pat = r.target, data["target"]["pattern"]
    cx, cy, cz = pat["center_m"]
    pat["center_m"] = (_uniform(rng, t.center_x_m, cx), _uniform(rng, t.center_y_m, cy),
                       _uniform(rng, t.altitude_m, cz))
    if "heading_deg" in pat:
        pat["heading_deg"] = _uniform(rng, t.heading_deg, pat["heading_deg"])
        cond["target_heading_deg"] = round(pat["heading_deg"], 1)
    if "speed_mps" in pat:
        pat["speed_mps"] = _uniform(rng, t.speed_mps, pat["speed_mps"])
        pat["phase"] = _uniform(rng, t.phase, pat["phase"])
        cond["target_speed_mps"] = round(pat["speed_mps"], 2)
        cond["target_phase"] = round(pat["phase"], 3)
    cond["target_center_m"] = [round(x, 2) for x in pat["center_m"]]
    if t.swing_deg is not None:
        a, d = float(rng.uniform(*t.swing_deg)), float(rng.uniform(0.0, 2 * math.pi))
        data["target"]["rod"]["initial_swing_deg"] = (a * math.cos(d), a * math.sin(d))
        cond["rod_swing_deg"] = [round(x, 1) for x in data["target"]["rod"]["initial_swing_deg"]]


def _draw_wind(r: RandomizeConfig, data: dict, rng: np.random.Generator, cond: dict) -> None:
    w = data["wind"]
    if r.wind.speed_mps is not None:
        w["mean_speed_mps"] = float(rng.uniform(*r.wind.speed_mps))
        # MIL-F-8785C's turbulence scales with the wind at 20 ft, which the mean wind here is.
        w["turbulence"]["w20_mps"] = w["mean_speed_mps"]
    w["direction_deg"] = _uniform(rng, r.wind.direction_deg, w["direction_deg"])
    cond["wind_mps"] = round(w["mean_speed_mps"], 2)
    cond["wind_direction_deg"] = round(w["direction_deg"], 1)


def _draw_starts(r: RandomizeConfig, sc: Scenario, data: dict, rng: np.random.Generator, cond: dict) -> None:
    s = r.uav_start
    if s.distance_m is None and s.yaw_deg is None:
        return
    cx, cy, _ = data["target"]["pattern"]["center_m"]
    hx = sc.arena.size_x / 2 - s.fence_margin_m
    hy = sc.arena.size_y / 2 - s.fence_margin_m
    placed: list[tuple[float, float]] = []
    for u in data["uavs"]:
        x, y, z = u["start_m"]
        if s.distance_m is not None:
            for _ in range(_MAX_TRIES):
                d = float(rng.uniform(*s.distance_m))
                b = math.radians(float(rng.uniform(*s.bearing_deg)))
                x, y = cx + d * math.cos(b), cy + d * math.sin(b)
                if abs(x) <= hx and abs(y) <= hy and all(
                        math.hypot(x - px, y - py) >= s.min_spacing_m for px, py in placed):
                    break
            else:
                raise ScenarioError(
                    f"{sc.name}: randomize.uav_start.distance_m {s.distance_m} found no take-off spot for "
                    f"{u['name']} inside the arena's fence and {s.min_spacing_m} m from the others in "
                    f"{_MAX_TRIES} draws")
        placed.append((x, y))
        u["start_m"] = (x, y, z)
        u["start_yaw_deg"] = _uniform(rng, s.yaw_deg, u["start_yaw_deg"])
        cond[f"{u['name']}_start"] = [round(x, 2), round(y, 2), round(u["start_yaw_deg"], 1)]


def _draw_prior(r: RandomizeConfig, data: dict, rng: np.random.Generator, cond: dict) -> None:
    if r.prior_error_m is None:
        return
    tg = data["target"]
    cx, cy, cz = tg["pattern"]["center_m"]
    ball_z = cz - tg["rod"]["rod_length_m"] - tg["rod"]["ball_diameter_m"] / 2
    for u in data["uavs"]:
        if u["role"] != Role.GRABBER or u["grabber"]["initial_guess_m"] is None:
            continue
        e, b = float(rng.uniform(*r.prior_error_m)), float(rng.uniform(0.0, 2 * math.pi))
        u["grabber"]["initial_guess_m"] = (cx + e * math.cos(b), cy + e * math.sin(b), ball_z)
        cond[f"{u['name']}_prior_error_m"] = round(e, 2)


def _draw_mounts(r: RandomizeConfig, data: dict, rng: np.random.Generator, cond: dict) -> None:
    if r.mount_error_deg <= 0:
        return
    for u in data["uavs"]:
        for c in u["cameras"]:
            c["calibration_error_deg"] = tuple(float(x) for x in rng.uniform(-r.mount_error_deg,
                                                                              r.mount_error_deg, 3))
            cond[f"{c['name']}_mount_error_deg"] = [round(x, 2) for x in c["calibration_error_deg"]]


def _place_decoys(r: RandomizeConfig, sc: Scenario, rng: np.random.Generator, cond: dict) -> Scenario:
    """Each decoy at a horizontal distance from a point of the (drawn) target path."""
    path = _path_points(sc)
    objects = []
    for o in sc.objects:
        if o.kind == ObjectKind.OBSTACLE:
            objects.append(o)
            continue
        p = path[int(rng.integers(len(path)))]
        d, b = float(rng.uniform(*r.decoys_from_path_m)), float(rng.uniform(0.0, 2 * math.pi))
        pos = (float(p[0] + d * math.cos(b)), float(p[1] + d * math.sin(b)), o.position_m[2])
        objects.append(with_changes(o, position_m=pos, yaw_deg=float(rng.uniform(0.0, 360.0))))
        cond[f"{o.name}_m"] = [round(pos[0], 2), round(pos[1], 2)]
    return with_changes(sc, objects=tuple(objects))
