"""The sensitivity sweep sets exactly its one condition on every UAV and leaves the rest of the
scenario, its randomised ranges included, as it was."""

import pytest

from aircatch.config import load_scenario
from aircatch.config.randomize import draw_trial
from aircatch.errors import ScenarioError
from aircatch.experiments.sensitivity import ROWS_BY_NAME


def test_each_row_sets_its_condition_on_every_uav_and_nothing_else():
    sc = load_scenario("collaborative")
    vel = ROWS_BY_NAME["velocity error"].apply(sc, 0.2)
    assert all(u.sensors.estimator.resolve().velocity_sigma_mps == 0.2 for u in vel.uavs)
    assert all(u.sensors.estimator.resolve().horizontal_sigma_m == 0.5 for u in vel.uavs)  # gnss's
    att = ROWS_BY_NAME["attitude error"].apply(sc, 2.0)
    p = att.uavs[0].sensors.estimator.resolve()
    assert p.roll_pitch_sigma_deg == 2.0 and p.yaw_sigma_deg == 2.0
    lat = ROWS_BY_NAME["camera latency"].apply(sc, 120.0)
    assert {c.latency_s for u in lat.uavs for c in u.cameras} == {0.12}
    windy = ROWS_BY_NAME["mean wind"].apply(sc, 9.0)
    drawn, cond = draw_trial(windy, 3)
    assert drawn.wind.mean_speed_mps == 9.0 and drawn.wind.turbulence.w20_mps == 9.0
    # The rest of the draw is the scenario's own: same target, same take-offs as without the row.
    base, base_cond = draw_trial(sc, 3)
    assert drawn.target == base.target and drawn.uavs[0].start_m == base.uavs[0].start_m
    assert cond["wind_direction_deg"] == base_cond["wind_direction_deg"]


def test_a_value_no_estimator_can_have_is_refused_before_any_trial():
    sc = load_scenario("collaborative")
    with pytest.raises(ScenarioError, match="field velocity_sigma_mps"):
        ROWS_BY_NAME["velocity error"].apply(sc, -0.1)
