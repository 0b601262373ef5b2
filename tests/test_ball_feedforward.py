"""The ball's velocity fed forward in the velocity loop's frame: a ball seen from an EKF's
position estimate appears to move with the part of our own velocity error the fixes have not
pulled out of the position; corrected, it moves with the whole velocity error, which is what a
velocity loop flying on that estimate must be asked for to keep pace with the ball."""

import numpy as np
import pytest

from aircatch.config.models import ESTIMATOR_PRESETS, EstimatorPreset
from aircatch.errors import InvalidStateError
from aircatch.guidance.ball_feedforward import BallFeedForward
from aircatch.messages import VehicleState
from aircatch.sensors.estimator_errors import EstimatorErrors

CONTROL_DT, GUIDANCE_DT = 0.01, 0.05
Q_LEVEL = np.array([1.0, 0.0, 0.0, 0.0])


def _state(t, p, v) -> VehicleState:
    return VehicleState(t=t, p_W=np.asarray(p, float), v_W=np.asarray(v, float), q_WB=Q_LEVEL,
                        omega_B=np.zeros(3))


def _hover_under_gnss_errors(steps: int, seed: int = 3):
    """A vehicle truly still at the origin, a still ball 4 m ahead, the gnss preset's errors:
    per guidance step the estimate, and the ball's apparent velocity as a perfect world filter
    would difference it from camera frames posed on the position estimate."""
    errors = EstimatorErrors(ESTIMATOR_PRESETS[EstimatorPreset.GNSS], CONTROL_DT, np.random.default_rng(seed))
    per = round(GUIDANCE_DT / CONTROL_DT)
    ball = np.array([4.0, 0.0, 0.0])
    out, prev_seen = [], None
    for k in range(steps * per):
        e = errors.step()
        if (k + 1) % per:
            continue
        t = (k + 1) * CONTROL_DT
        seen = ball + np.array(e.p_W)  # the camera's offset to the ball, placed from the estimate
        if prev_seen is not None:
            out.append((_state(t, e.p_W, e.v_W), (seen - prev_seen) / GUIDANCE_DT, np.array(e.v_W)))
        prev_seen = seen
    return out


def test_corrected_ball_velocity_carries_the_whole_own_velocity_error():
    ff = BallFeedForward()
    raw_err, corrected_err = [], []
    for st, v_seen, e_v in _hover_under_gnss_errors(6000):
        ff.own_state(st)
        # A time constant of one step: no low-pass, the correction alone.
        v = ff.velocity(v_seen, GUIDANCE_DT, GUIDANCE_DT)
        corrected_err.append(v - e_v)
        raw_err.append(v_seen - e_v)
    raw, corrected = np.sqrt(np.mean(np.square(raw_err[100:]))), np.sqrt(np.mean(np.square(corrected_err[100:])))
    # Uncorrected, the ball's apparent velocity misses q/T of the velocity error and carries
    # the rate at which the fixes move the position: over 0.1 m/s per axis with the gnss preset.
    assert raw > 0.1
    assert corrected < 0.1 * raw


def test_a_peers_report_is_not_corrected_with_our_own_estimate():
    ff = BallFeedForward()
    ff.own_state(_state(0.0, [0, 0, 0], [0, 0, 0]))
    ff.own_state(_state(0.1, [0.01, 0, 0], [0, 0, 0]))  # the position moved 0.1 m/s faster than the velocity says
    assert ff.correction_rate == pytest.approx([0.1, 0.0, 0.0])
    v_ball = np.array([1.0, 0.0, 0.0])
    assert ff.velocity(v_ball, 0.1, 0.1, own_view=False) == pytest.approx([1.0, 0.0, 0.0])
    assert ff.velocity(v_ball, 0.1, 0.1) == pytest.approx([0.9, 0.0, 0.0])


def test_a_non_finite_own_state_is_refused_by_name():
    ff = BallFeedForward()
    with pytest.raises(InvalidStateError, match="non-finite"):
        ff.own_state(_state(0.0, [0, np.nan, 0], [0, 0, 0]))
