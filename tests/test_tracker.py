"""Kalman ball tracker on synthetic detections at 30 Hz."""

from __future__ import annotations

import numpy as np
import pytest

from aircatch.errors import InvalidStateError
from aircatch.messages import BallDetection, TrackState
from aircatch.perception.tracker import BallTracker, BallTrackerParams

DT = 1.0 / 30.0
SIGMA = 0.8  # px, detection noise


def detection(t: float, u: float, v: float, d: float, rng: np.random.Generator | None = None) -> BallDetection:
    n = rng.normal(0.0, SIGMA, 3) if rng is not None else np.zeros(3)
    return BallDetection(t=t, u=u + n[0], v=v + n[1], diameter_px=d + n[2], score=1.0, border_cut=False,
                         cov_uv=np.eye(2) * SIGMA ** 2, diameter_sigma_px=SIGMA)


def truth(t: float) -> tuple[float, float, float]:
    """A ball crossing the image at (200, -30) px/s while it grows at 3 px/s."""
    return 50.0 + 200.0 * t, 300.0 - 30.0 * t, 30.0 + 3.0 * t


def test_constant_velocity_ball_is_tracked_with_small_error():
    rng = np.random.default_rng(3)
    tracker = BallTracker()
    err_pos, err_det, err_rate = [], [], []
    for k in range(90):
        t = k * DT
        det = detection(t, *truth(t), rng)
        track = tracker.step(t, [det])
        if k >= 30:
            u, v, d = truth(t)
            err_pos.append(np.hypot(track.u - u, track.v - v))
            err_det.append(np.hypot(det.u - u, det.v - v))
            err_rate.append(np.hypot(track.du - 200.0, track.dv + 30.0))
            assert abs(track.d - d) < 1.5
    assert track.state is TrackState.CONFIRMED and track.track_id == 1
    # The filter is smoother than the detections it is fed.
    assert np.sqrt(np.mean(np.square(err_pos))) < 0.9 * np.sqrt(np.mean(np.square(err_det)))
    assert np.sqrt(np.mean(np.square(err_pos))) < 1.0
    assert np.median(err_rate) < 20.0  # 10 % of the speed
    assert abs(track.dd - 3.0) < 3.0
    assert track.covariance.shape == (6, 6) and np.all(np.linalg.eigvalsh(track.covariance) > 0)


def test_state_transitions():
    p = BallTrackerParams(confirm_hits=3, coast_time_s=2.5)
    tracker = BallTracker(p)
    states = [tracker.step(k * DT, [detection(k * DT, *truth(k * DT))]).state for k in range(4)]
    assert states == [TrackState.TENTATIVE, TrackState.TENTATIVE, TrackState.CONFIRMED, TrackState.CONFIRMED]
    k = 4
    track = tracker.step(k * DT, [])
    assert track.state is TrackState.COASTING and track.time_since_seen == pytest.approx(DT)
    while track.state is TrackState.COASTING:
        k += 1
        track = tracker.step(k * DT, [])
    assert track.state is TrackState.LOST
    assert track.time_since_seen > 2.5 and track.time_since_seen < 2.5 + 2 * DT
    assert tracker.step((k + 1) * DT, []) is None  # lost tracks are reported once
    again = tracker.step((k + 2) * DT, [detection((k + 2) * DT, 300.0, 200.0, 20.0)])
    assert again.state is TrackState.TENTATIVE and again.track_id == 2


def test_a_single_spurious_detection_does_not_become_a_track():
    tracker = BallTracker(BallTrackerParams(tentative_max_misses=1))
    assert tracker.step(0.0, [detection(0.0, 100.0, 100.0, 10.0)]).state is TrackState.TENTATIVE
    assert tracker.step(DT, []).state is TrackState.TENTATIVE
    assert tracker.step(2 * DT, []) is None


def test_ball_leaving_the_view_for_two_seconds_keeps_its_identity():
    rng = np.random.default_rng(4)
    tracker = BallTracker()
    hidden = (1.0, 3.0)  # s: no detections in between
    back_frames = []
    for k in range(150):
        t = k * DT
        seen = not (hidden[0] <= t < hidden[1])
        track = tracker.step(t, [detection(t, *truth(t), rng)] if seen else [])
        assert track.track_id == 1
        if hidden[0] + DT < t < hidden[1]:
            assert track.state is TrackState.COASTING
        if t >= hidden[1] and track.state is TrackState.CONFIRMED:
            back_frames.append(k)
    first_back = int(np.ceil(hidden[1] / DT - 1e-9))
    assert back_frames and back_frames[0] - first_back < 3
    u, v, _ = truth(149 * DT)
    assert np.hypot(track.u - u, track.v - v) < 1.0


def test_far_clutter_is_gated_out_and_the_nearest_detection_wins():
    rng = np.random.default_rng(5)
    tracker = BallTracker()
    for k in range(30):
        tracker.step(k * DT, [detection(k * DT, *truth(k * DT), rng)])
    t = 30 * DT
    u, v, d = truth(t)
    # Clutter alone, 150 px away: the track coasts instead of jumping.
    track = tracker.step(t, [detection(t, u + 150.0, v, d)])
    assert track.state is TrackState.COASTING and np.hypot(track.u - u, track.v - v) < 2.0
    # Ball and clutter of the same size 8 px away: the ball is taken.
    t += DT
    u, v, d = truth(t)
    track = tracker.step(t, [detection(t, u + 8.0, v, d), detection(t, u, v, d)])
    assert track.state is TrackState.CONFIRMED and abs(track.u - u) < 1.0
    # A detection at the right place but four times the size is no match either.
    t += DT
    u, v, d = truth(t)
    assert tracker.step(t, [detection(t, u, v, 4 * d)]).state is TrackState.COASTING


def test_time_must_increase():
    tracker = BallTracker()
    tracker.step(1.0, [detection(1.0, 10.0, 10.0, 10.0)])
    with pytest.raises(InvalidStateError, match="increase"):
        tracker.step(1.0, [])


def test_size_of_an_approaching_ball_is_followed_to_capture_range():
    f_D = 622.0 * 0.18  # px m: C920 focal length times the 18 cm ball
    rng = np.random.default_rng(6)
    tracker = BallTracker()
    for k in range(64):
        t = k * DT
        r = 5.0 - 2.0 * t  # closing at 2 m/s down to 0.8 m
        track = tracker.step(t, [detection(t, 320.0, 240.0, f_D / r, rng)])
        if k > 15:
            assert abs(track.d - f_D / r) < 0.02 * f_D / r + 1.0, (r, track.d)
    assert track.state is TrackState.CONFIRMED
    assert track.dd == pytest.approx(2.0 * f_D / r ** 2, rel=0.2)


def test_the_gate_widens_while_coasting():
    def confirmed_tracker() -> BallTracker:
        tracker = BallTracker()
        for k in range(30):
            tracker.step(k * DT, [detection(k * DT, *truth(k * DT))])
        return tracker

    # 40 px off the prediction one frame later is no match for a confirmed track...
    tracker = confirmed_tracker()
    u, v, d = truth(30 * DT)
    assert tracker.step(30 * DT, [detection(30 * DT, u + 40.0, v, d)]).state is TrackState.COASTING
    # ...but it is after a second out of view, when the prediction is that much less certain.
    tracker = confirmed_tracker()
    for k in range(30, 60):
        tracker.step(k * DT, [])
    u, v, d = truth(60 * DT)
    track = tracker.step(60 * DT, [detection(60 * DT, u + 40.0, v, d)])
    assert track.state is TrackState.CONFIRMED and track.track_id == 1


def _yaw(rad: float) -> np.ndarray:
    """Rotation taking directions in a level camera's axes (x right, y down, z forward) into
    those of the same camera turned right by ``rad`` about its vertical axis."""
    c, s = np.cos(rad), np.sin(rad)
    return np.array([[c, 0.0, -s], [0.0, 1.0, 0.0], [s, 0.0, c]])


def _image_of(K, yaw: float, direction: np.ndarray) -> tuple[float, float]:
    """Pixel of a fixed world direction (in the camera's axes at yaw 0) after turning by ``yaw``."""
    r = _yaw(yaw) @ direction
    return K.fx * r[0] / r[2] + K.cx, K.fy * r[1] / r[2] + K.cy


def test_a_track_started_during_a_spin_coasts_where_the_ball_is_once_the_spin_stops():
    """A still ball seen while the UAV spins on the spot (a search at 45 deg/s) crosses the image
    at hundreds of px/s.  When the spin stops and the ball is hidden, a tracker told of the
    camera's turns predicts it where it is; one that is not keeps sweeping it off the image."""
    from aircatch.geometry.pinhole import intrinsics_from_fovy
    from aircatch.perception.tracker import CameraTurn

    K = intrinsics_from_fovy(640, 480, 43.3)
    ball = np.array([-0.35, 0.2, 1.0])  # left of the axis at the start: the spin brings it in
    rate = np.radians(45.0)
    informed, blind = BallTracker(), BallTracker()
    yaw = 0.0
    for k in range(60):
        t = k * DT
        turn = rate * DT if k < 15 else 0.0  # spinning for half a second, then still
        yaw += turn if k > 0 else 0.0
        seen = k < 15  # hidden (behind the target drone, say) once the spin stops
        dets = [detection(t, *_image_of(K, yaw, ball), 8.0)] if seen else []
        a = informed.step(t, dets, CameraTurn(K, _yaw(turn)) if k > 0 else None)
        b = blind.step(t, dets)
        if k == 10:
            # While it spins, the apparent rate (eqs. 1-2 take it) is the sweep in both.
            u0, _ = _image_of(K, yaw, ball)
            u1, _ = _image_of(K, yaw + rate * DT, ball)
            sweep = (u1 - u0) / DT
            assert abs(a.du - sweep) < 0.1 * abs(sweep) and abs(b.du - sweep) < 0.1 * abs(sweep)
    u, v = _image_of(K, yaw, ball)
    assert a.state is TrackState.COASTING and b.state is TrackState.COASTING
    assert np.hypot(a.u - u, a.v - v) < 15.0
    assert np.hypot(b.u - u, b.v - v) > 200.0


def test_a_coasting_track_takes_the_ball_back_at_the_size_it_was_last_seen():
    """A short track's diameter rate is poorly known; extrapolated through a coast it runs far
    from the ball's size, which has not changed.  The ball's return is taken back by the size
    it was last seen at."""
    tracker = BallTracker()
    # Three frames of a ball seemingly growing fast (noise on a short track), then 0.6 s hidden.
    for k, d in enumerate((8.0, 9.5, 11.0)):
        tracker.step(k * DT, [detection(k * DT, 320.0, 240.0, d)])
    for k in range(3, 21):
        track = tracker.step(k * DT, [])
    assert track.state is TrackState.COASTING and track.d > 1.5 * 8.5
    back = tracker.step(21 * DT, [detection(21 * DT, 420.0, 260.0, 8.5)])
    assert back.state is TrackState.CONFIRMED and back.track_id == 1
    assert abs(back.u - 420.0) < 2.0 and abs(back.d - 8.5) < 1.0


def test_a_coasting_track_refuses_a_detection_of_a_size_the_ball_cannot_have():
    # A far ball (3 px) lost from view: its size's uncertainty grows with the coast until a
    # 14 px thing near its predicted place fits the Mahalanobis gate.  Taken, it would start the
    # track's rates from a jump of five times the size (moving trial 32: placed under the ground).
    tracker = BallTracker()
    for k in range(10):
        tracker.step(k * DT, [detection(k * DT, 340.0, 280.0, 3.0)])
    for k in range(10, 50):
        track = tracker.step(k * DT, [])
    assert track.state is TrackState.COASTING
    other = tracker.step(50 * DT, [detection(50 * DT, 345.0, 284.0, 14.0)])
    assert other.state is TrackState.COASTING and abs(other.d - 3.0) < 1.0
    # The ball itself, at its size, is still taken back.
    back = tracker.step(51 * DT, [detection(51 * DT, 345.0, 284.0, 3.2)])
    assert back.state is TrackState.CONFIRMED and back.track_id == 1
