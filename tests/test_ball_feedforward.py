"""The ball's velocity fed forward in the velocity loop's frame: a ball seen from an EKF's
position estimate appears to move with the part of our own velocity error the fixes have not
pulled out of the position, and with the fixes' own steps; placed in the odometry frame (the
position the velocity estimate integrates to) it moves with the whole velocity error, which is
what a velocity loop flying on that estimate must be asked for to keep pace with the ball."""

import numpy as np
import pytest

from aircatch.config.models import ESTIMATOR_PRESETS, EstimatorPreset
from aircatch.errors import InvalidStateError
from aircatch.guidance.ball_feedforward import BallFeedForward
from aircatch.messages import VehicleState
from aircatch.perception.ball_world_filter import BallWorldFilter
from aircatch.sensors.estimator_errors import EstimatorErrors

CONTROL_DT, GUIDANCE_DT, CAMERA_DT = 0.01, 0.05, 0.03
# Exposure to delivery, as the simulated cameras' default.
LATENCY_S = 0.06
Q_LEVEL = np.array([1.0, 0.0, 0.0, 0.0])
CAMERA_COV = np.eye(3) * 0.02 ** 2


def _state(t, p, v) -> VehicleState:
    return VehicleState(t=t, p_W=np.asarray(p, float), v_W=np.asarray(v, float), q_WB=Q_LEVEL,
                        omega_B=np.zeros(3))


def _world_filter(t, p, v) -> BallWorldFilter:
    """A world filter holding the ball at p moving at v (m, m/s) at time t."""
    w = BallWorldFilter()
    w.update(t, np.asarray(p, float), CAMERA_COV, np.asarray(v, float), np.eye(3) * 0.01)
    return w


def _fly_still_under_gnss_errors(seconds: float, seed: int = 3):
    """A vehicle truly still at the origin and a still ball 4 m ahead, under the gnss preset's
    errors, run as an agent sees it: per guidance step the estimate, and each camera frame
    (every 30 ms, delivered 60 ms late) the ball placed from the position estimate at its
    exposure.  Yields ("state", VehicleState, e_v) and ("frame", t_exposure, p_W)."""
    errors = EstimatorErrors(ESTIMATOR_PRESETS[EstimatorPreset.GNSS], CONTROL_DT, np.random.default_rng(seed))
    ball = np.array([4.0, 0.0, 0.0])
    per_step, per_frame = round(GUIDANCE_DT / CONTROL_DT), round(CAMERA_DT / CONTROL_DT)
    pending: list[tuple[float, np.ndarray]] = []
    for k in range(1, round(seconds / CONTROL_DT) + 1):
        t = k * CONTROL_DT
        e = errors.step()
        if k % per_frame == 0:
            pending.append((t, ball + np.array(e.p_W)))
        while pending and pending[0][0] + LATENCY_S <= t + 1e-9:
            yield ("frame",) + pending.pop(0)
        if k % per_step == 0:
            yield "state", _state(t, e.p_W, e.v_W), np.array(e.v_W)


def test_own_camera_ball_velocity_carries_the_whole_own_velocity_error():
    ff, world = BallFeedForward(), BallWorldFilter()
    own_err, world_err = [], []
    for kind, a, b in _fly_still_under_gnss_errors(300.0):
        if kind == "frame":
            world.update(a, b, CAMERA_COV)
            ff.observe(a, b, CAMERA_COV, world)
            continue
        ff.own_state(a)
        if a.t > 5.0:
            # A time constant of one step: no low-pass, the filters alone.
            own_err.append(ff.velocity(a.t, np.zeros(3), GUIDANCE_DT, GUIDANCE_DT) - b)
            world_err.append(world.estimate(a.t)[1] - b)
    own, seen = np.sqrt(np.mean(np.square(own_err))), np.sqrt(np.mean(np.square(world_err)))
    # Placed from the position estimate, the still ball appears to move with the fixes' steps
    # and misses q/T of the velocity error: over 0.1 m/s per axis with the gnss preset.
    assert seen > 0.1
    assert own < 0.5 * seen


def test_a_peers_report_is_fed_forward_as_it_came():
    ff = BallFeedForward()
    ff.own_state(_state(0.0, [0, 0, 0], [0, 0, 0]))
    ff.own_state(_state(0.1, [0.01, 0, 0], [0, 0, 0]))  # the position moved 0.1 m/s faster than the velocity says
    v_report = np.array([1.0, 0.0, 0.0])
    # No sighting of our own: the world filter's velocity (from the report) is all there is.
    assert ff.velocity(0.1, v_report, 0.1, 0.1) == pytest.approx([1.0, 0.0, 0.0])


def test_a_sighting_after_a_gap_starts_from_the_world_velocity():
    ff = BallFeedForward()
    for k in range(41):
        ff.own_state(_state(0.05 * k, [0, 0, 0], [0, 0, 0]))
    still, moving = _world_filter(0.0, [4.0, 0, 0], [0, 0, 0]), _world_filter(2.0, [6.0, 0, 0], [1.0, 0, 0])
    ff.observe(0.0, np.array([4.0, 0.0, 0.0]), CAMERA_COV, still)
    ff.observe(0.05, np.array([4.0, 0.0, 0.0]), CAMERA_COV, still)
    # Two seconds unseen, then seen again where a ball at 1 m/s would be: the filter restarts
    # from the world filter's velocity rather than reading 40 m/s of jump off the gap.
    ff.observe(2.0, np.array([6.0, 0.0, 0.0]), CAMERA_COV, moving)
    assert ff.velocity(2.0, np.zeros(3), 0.05, 0.05) == pytest.approx([1.0, 0.0, 0.0], abs=1e-6)
    # Beyond the restart time without a sighting, the fallback is fed forward.
    assert ff.velocity(3.5, np.array([0.3, 0.0, 0.0]), 0.05, 0.05) == pytest.approx([0.3, 0.0, 0.0])


def test_asked_twice_in_one_step_the_low_pass_steps_once():
    # Two guidance decisions in one step read the same velocity: a second call must not take
    # the low-pass a second step towards the input (it would halve its time constant).
    ff = BallFeedForward()
    ff.own_state(_state(0.0, [0, 0, 0], [0, 0, 0]))
    v = np.array([1.0, 0.0, 0.0])
    first = ff.velocity(0.05, v, 0.5, 0.05)
    assert first == pytest.approx([0.1, 0.0, 0.0])
    assert ff.velocity(0.05, v, 0.5, 0.05) == pytest.approx(first)
    assert ff.velocity(0.10, v, 0.5, 0.05) == pytest.approx([0.19, 0.0, 0.0])


def test_a_fast_low_pass_left_for_a_while_restarts_from_the_slow_one():
    # The run-in's fast low-pass is not asked while tracking.  Asked again after seconds in
    # which the ball turned round, it starts from the slow one, not from the velocity it held
    # when it was left: carried on, the two differed by over 1 m/s and the ball counted as
    # "not steady" until the fast one had caught up (collaborative trial 0).
    ff = BallFeedForward()
    ff.own_state(_state(0.0, [0, 0, 0], [0, 0, 0]))
    dt, slow, fast = 0.05, 1.0, 0.3
    t = 0.0
    for _ in range(100):  # lining up on a ball at 1.5 m/s: both low-passes in use
        t = round(t + dt, 6)
        ff.velocity(t, np.array([1.5, 0.0, 0.0]), slow, dt)
        ff.velocity(t, np.array([1.5, 0.0, 0.0]), fast, dt)
    for _ in range(100):  # tracking, the slow one alone, as the ball turns round
        t = round(t + dt, 6)
        v_slow = ff.velocity(t, np.array([-1.5, 0.0, 0.0]), slow, dt)
    t = round(t + dt, 6)
    v_slow = ff.velocity(t, np.array([-1.5, 0.0, 0.0]), slow, dt)
    v_fast = ff.velocity(t, np.array([-1.5, 0.0, 0.0]), fast, dt)
    assert v_slow[0] < -1.4
    assert abs(v_fast[0] - v_slow[0]) < 0.1


def test_a_non_finite_own_state_is_refused_by_name():
    ff = BallFeedForward()
    with pytest.raises(InvalidStateError, match="non-finite"):
        ff.own_state(_state(0.0, [0, np.nan, 0], [0, 0, 0]))
