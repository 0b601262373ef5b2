"""A scenario that validates is one that runs: each packaged scenario, changed at random (from a
fixed seed: numbers scaled, a UAV, camera or object taken out) and validated again, flies its first
simulated second without an error, its trial drawn from its own ranges where it has them."""

from __future__ import annotations

import copy
import random

import pytest

from aircatch.config import available_scenarios, load_scenario
from aircatch.config.loader import parse_scenario
from aircatch.config.models import Role, Scenario
from aircatch.errors import ScenarioError
from aircatch.experiments.mission_run import run_mission
from aircatch.experiments.referee import Cause
from aircatch.experiments.world_run import run_world

SEED = 14
CASES_PER_SCENARIO = 2
# Changes per case: a number scaled by a factor drawn log-uniformly in 1/SPREAD..SPREAD or, one
# time in REMOVE_ONE_IN, a UAV, camera or object taken out.
CHANGES, SPREAD, REMOVE_ONE_IN = 3, 10.0, 4
# Draws of changes per case, the first that validates is flown.
TRIES = 50
# The slowest rates the models allow.
SLOWEST_SIM = {"physics_rate_hz": 200.0, "control_rate_hz": 50.0, "air_rate_hz": 10.0, "camera_rate_hz": 5.0,
               "guidance_rate_hz": 5.0}


def _leaves(d, path=()):
    """(path, value) of every number, and of every mapping in a list (a UAV, camera, object)."""
    if isinstance(d, dict):
        if path and isinstance(path[-1], int):
            yield path, d
        for k, v in d.items():
            yield from _leaves(v, (*path, k))
    elif isinstance(d, list):
        for i, v in enumerate(d):
            yield from _leaves(v, (*path, i))
    elif isinstance(d, int | float) and not isinstance(d, bool):
        yield path, d


def _parent(d, path):
    for k in path[:-1]:
        d = d[k]
    return d


def _variant(sc: Scenario, rng: random.Random) -> tuple[Scenario, list]:
    """The first of up to TRIES random sets of CHANGES changes that validates, and its changes
    (none where no set did)."""
    base = sc.model_dump(mode="json")
    leaves = list(_leaves(base))
    items = [(p, v) for p, v in leaves if isinstance(v, dict)]
    numbers = [(p, v) for p, v in leaves if not isinstance(v, dict)]
    for _ in range(TRIES):
        d, changes = copy.deepcopy(base), []
        picks = dict(rng.choice(items) if rng.randrange(REMOVE_ONE_IN) == 0 else rng.choice(numbers)
                     for _ in range(CHANGES))
        # Last path first: an item's own numbers come before it, and taking it out moves only
        # the paths after it.
        for path in sorted(picks, reverse=True):
            v, where = picks[path], ".".join(map(str, path))
            if isinstance(v, dict):
                del _parent(d, path)[path[-1]]
                changes.append((where, "removed"))
            else:
                new = v * SPREAD ** rng.uniform(-1.0, 1.0) if v else rng.uniform(-1.0, 1.0)
                new = round(new) if isinstance(v, int) else new
                _parent(d, path)[path[-1]] = new
                changes.append((where, new))
        try:
            return parse_scenario(d), changes
        except ScenarioError:
            continue
    return sc, []


def _first_second(sc: Scenario, seed: int) -> None:
    sc = sc.model_copy(update={"sim": sc.sim.model_copy(update={"duration_s": 1.0})})
    if any(u.role == Role.GRABBER for u in sc.uavs):
        # It may end early on a verdict (the referee's collision, a ball knocked off): not an error.
        r = run_mission(sc, seed=seed)
        assert r.error is None and r.cause != Cause.ERROR.value, r.error
    else:
        # A scenario without a grabber is a world to look at (aircatch world, dataset render).
        assert run_world(sc, 1.0, progress=False).duration_s == pytest.approx(1.0)


def _cases():
    rng = random.Random(SEED)
    for name in available_scenarios():
        for k in range(CASES_PER_SCENARIO):
            yield pytest.param(name, rng.randrange(2**32), id=f"{name}-{k}")


@pytest.mark.parametrize("name, case_seed", list(_cases()))
def test_a_validated_variant_of_each_scenario_runs_its_first_second(name, case_seed):
    rng = random.Random(case_seed)
    sc, changes = _variant(load_scenario(name), rng)
    assert changes, f"no valid variant of {name} in {TRIES} tries"
    try:
        _first_second(sc, rng.randrange(1000))
    except AssertionError as e:
        raise AssertionError(f"{name} with {changes}: {e}") from None


def test_the_slowest_rates_the_models_allow_still_fly():
    d = load_scenario("collaborative").model_dump(mode="json")
    d["sim"] = {**d["sim"], **SLOWEST_SIM}
    _first_second(parse_scenario(d), 0)
