"""The autopilot's wind estimate (EKF3 drag fusion, emulated): it converges on the wind at its
response time, carries the attitude estimate's heading error and the drag model's scale error, is
absent on the ground, and in a simulated flight finds a steady wind."""

import math

import numpy as np
import pytest

from aircatch.config.models import WindEstimateConfig
from aircatch.experiments.simulation import Simulation
from aircatch.sensors.wind_estimate import WindEstimator

DT = 0.01
LEVEL = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)


def _yawed(deg: float) -> tuple:
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return (c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0)


def _hover(est: WindEstimator, wind, seconds: float, R_est=LEVEL) -> None:
    for _ in range(round(seconds / DT)):
        est.update(True, (0.0, 0.0, 0.0), wind, LEVEL, R_est, (0.0, 0.0, 0.0))


def _exact(**kw) -> WindEstimator:
    return WindEstimator(WindEstimateConfig(drag_scale_sigma=0.0, **kw), DT, np.random.default_rng(0))


def test_a_hover_in_steady_wind_converges_at_the_response_time():
    est = _exact(response_s=5.0)
    wind = (4.0, -3.0, 0.0)
    _hover(est, wind, 5.0)
    # A first-order response: 1 - 1/e of the way after one time constant ...
    assert np.linalg.norm(est.estimate()[:2]) == pytest.approx(5.0 * (1 - math.exp(-1)), rel=0.01)
    _hover(est, wind, 25.0)
    # ... and there after five.
    np.testing.assert_allclose(est.estimate(), [4.0, -3.0, 0.0], atol=0.05)


def test_a_flying_vehicle_in_calm_air_reads_no_wind():
    est = _exact()
    for _ in range(2000):
        est.update(True, (3.0, 1.0, -0.5), (0.0, 0.0, 0.0), LEVEL, LEVEL, (3.0, 1.0, -0.5))
    np.testing.assert_allclose(est.estimate(), 0.0, atol=1e-9)


def test_a_heading_error_turns_the_wind_by_as_much():
    est = _exact()
    # The drag is measured in the body frame and turned into the world by the estimated attitude.
    _hover(est, (5.0, 0.0, 0.0), 40.0, R_est=_yawed(8.0))
    w = est.estimate()
    assert math.degrees(math.atan2(w[1], w[0])) == pytest.approx(8.0, abs=0.1)
    assert np.linalg.norm(w) == pytest.approx(5.0, rel=0.01)


def test_a_velocity_error_enters_the_wind_one_for_one():
    est = _exact()
    for _ in range(4000):
        est.update(True, (0.0, 0.0, 0.0), (2.0, 0.0, 0.0), LEVEL, LEVEL, (0.0, 0.3, 0.0))
    np.testing.assert_allclose(est.estimate(), [2.0, 0.3, 0.0], atol=0.01)


def test_the_drag_scale_error_is_drawn_per_seed_with_its_sigma():
    def scale(seed):
        est = WindEstimator(WindEstimateConfig(drag_scale_sigma=0.1), DT, np.random.default_rng(seed))
        _hover(est, (6.0, 0.0, 0.0), 40.0)
        return est.estimate()[0] / 6.0

    assert scale(3) == scale(3)
    scales = np.array([scale(s) for s in range(300)])
    assert scales.mean() == pytest.approx(1.0, abs=0.02)
    assert scales.std() == pytest.approx(0.1, rel=0.15)


def test_no_estimate_on_the_ground_nor_without_a_drag_model_and_a_new_flight_starts_calm():
    est = _exact()
    assert est.estimate() is None
    _hover(est, (5.0, 0.0, 0.0), 30.0)
    est.update(False, (0.0, 0.0, 0.0), (5.0, 0.0, 0.0), LEVEL, LEVEL, (0.0, 0.0, 0.0))
    assert est.estimate() is None
    _hover(est, (5.0, 0.0, 0.0), DT)
    assert np.linalg.norm(est.estimate()) < 0.05
    off = WindEstimator(WindEstimateConfig(enabled=False), DT, np.random.default_rng(0))
    _hover(off, (5.0, 0.0, 0.0), 10.0)
    assert off.estimate() is None


def test_a_simulated_vehicle_hovering_in_wind_estimates_it(make_scenario):
    wind = {"mean_speed_mps": 5.0, "direction_deg": 120.0, "turbulence": {"enabled": False},
            "gusts": {"enabled": False}}
    sim = Simulation(make_scenario(wind=wind))
    g = sim.vehicles["grabber"]
    assert g.wind_estimate() is None
    g.arm_and_takeoff(5.0)
    sim.run_for(40.0)
    w = g.wind_estimate()
    mean = sim.world.wind_mean_W
    # The scale error is the default's (10 %); the direction is the wind's, as the vehicle holds
    # its place against it.
    assert np.linalg.norm(w) == pytest.approx(5.0, rel=0.35)
    assert abs(math.remainder(math.atan2(w[1], w[0]) - math.atan2(mean[1], mean[0]), 2 * math.pi)) < math.radians(3)
