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


def test_a_sighting_far_from_the_estimate_is_refused_and_three_in_a_row_restart_the_filter():
    f = BallWorldFilter()
    for k in range(60):
        f.update(k / 30, np.array([5.0, 0.0, 6.0]), np.eye(3) * 0.05 ** 2)
    # A false detection 20 m off (moving trial 32) leaves the estimate where it was ...
    f.update(2.0, np.array([-12.0, 9.0, 2.0]), np.eye(3) * 0.1 ** 2)
    assert f.refused == 1
    assert f.estimate(2.0)[0] == pytest.approx([5.0, 0.0, 6.0], abs=0.05)
    # ... one a metre off, within what two cameras' biases make, is fused ...
    f.update(2.05, np.array([5.0, 1.0, 6.0]), np.eye(3) * 0.05 ** 2)
    assert f.refused == 1 and f.estimate(2.05)[0][1] > 0.1
    # ... and when the sightings keep saying the ball is elsewhere, it is the filter that is wrong.
    for k in range(3):
        f.update(2.1 + k / 30, np.array([-12.0, 9.0, 2.0]), np.eye(3) * 0.1 ** 2)
    assert f.refused == 4
    assert f.estimate(2.2)[0] == pytest.approx([-12.0, 9.0, 2.0], abs=0.05)


def test_a_step_between_two_uavs_frames_moves_the_estimate_not_its_velocity():
    """The tracker's reports and our own sightings of one ball lie 1.1 m apart, our two EKFs'
    position errors (collaborative_windy trial 110).  Fused as a measurement, the step became
    metres per second of velocity; as a change of frame it moves the position only."""
    v = np.array([0.0, 1.5, 0.0])
    f = BallWorldFilter()
    for k in range(30):
        t = k * 0.1
        f.update(t, np.array([4.0, 0.0, 8.0]) + v * t, np.eye(3) * 0.15 ** 2, v, None, frame="tracker")
    assert np.allclose(f.estimate(2.9)[1], v, atol=0.1)
    offset = np.array([0.2, 0.6, 0.9])
    for k in range(1, 4):
        t = 2.9 + k / 30
        f.update(t, np.array([4.0, 0.0, 8.0]) + v * t + offset, np.eye(3) * 0.04 ** 2)
        p, vel, _ = f.estimate(t)
        assert np.allclose(p, np.array([4.0, 0.0, 8.0]) + v * t + offset, atol=0.05)
        assert np.allclose(vel, v, atol=0.15)
    assert f.frame == "own"
