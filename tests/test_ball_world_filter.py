"""World-frame ball filter: converges on a moving ball, carries late reports forward."""

import numpy as np
import pytest

from aircatch.errors import InvalidStateError
from aircatch.perception.ball_world_filter import BallWorldFilter


def test_filter_learns_velocity_of_a_moving_ball():
    rng = np.random.default_rng(1)
    f = BallWorldFilter(accel_sigma=0.5)
    v = np.array([1.0, -0.5, 0.0])
    for k in range(100):
        t = k * 0.05
        f.update(t, np.array([2.0, 3.0, 6.0]) + v * t + rng.normal(0, 0.05, 3), np.eye(3) * 0.05 ** 2)
    p, vel, cov = f.estimate(5.0)
    assert np.allclose(vel, v, atol=0.15)
    assert np.allclose(p, np.array([2.0, 3.0, 6.0]) + v * 5.0, atol=0.1)
    assert np.all(np.diag(cov) < 0.05)
    # Prediction grows the uncertainty.
    assert np.all(np.diag(f.estimate(8.0)[2]) > np.diag(cov))


def test_a_late_report_is_carried_forward_not_taken_as_now():
    f = BallWorldFilter()
    f.update(0.0, np.zeros(3), np.eye(3) * 1e-4, np.array([1.0, 0.0, 0.0]), np.eye(3) * 1e-4)
    f.update(1.0, np.array([1.0, 0.0, 0.0]), np.eye(3) * 1e-4)
    f.update(0.5, np.array([0.5, 0.0, 0.0]), np.eye(3) * 1e-4, np.array([1.0, 0.0, 0.0]), np.eye(3) * 1e-4)
    p, v, _ = f.estimate(1.0)
    assert p[0] == pytest.approx(1.0, abs=0.02) and v[0] == pytest.approx(1.0, abs=0.05)


def test_non_finite_measurement_is_refused():
    f = BallWorldFilter()
    with pytest.raises(InvalidStateError):
        f.update(0.0, np.array([np.nan, 0, 0]), np.eye(3))
    with pytest.raises(InvalidStateError):
        f.estimate(0.0)
