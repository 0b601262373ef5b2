"""Drone at long range, ball when close, with hysteresis."""

import pytest

from aircatch.guidance.target_switch import TargetSwitch, VisualTarget


def test_switches_to_ball_when_close_and_back_only_when_far():
    s = TargetSwitch(near_m=12.0, far_m=16.0)
    assert s.update(20.0, 20.0) == VisualTarget.DRONE
    assert s.update(13.0, 13.0) == VisualTarget.DRONE
    assert s.update(11.9, 11.9) == VisualTarget.BALL
    # Noise around the threshold does not chatter.
    for r in (12.5, 11.5, 13.0, 15.0, 12.1):
        assert s.update(r, r) == VisualTarget.BALL
    assert s.update(16.5, 16.5) == VisualTarget.DRONE


def test_falls_back_to_whatever_is_tracked():
    s = TargetSwitch()
    assert s.update(None, 30.0) == VisualTarget.DRONE
    assert s.update(5.0, None) == VisualTarget.BALL
    assert s.update(None, None) == VisualTarget.NONE
    with pytest.raises(ValueError):
        TargetSwitch(near_m=10.0, far_m=5.0)
