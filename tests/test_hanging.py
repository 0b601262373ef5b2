"""The check that a tracked ball hangs from the target drone, and the memory of refuted decoys."""

from __future__ import annotations

import numpy as np
import pytest

from aircatch.geometry.pinhole import intrinsics_from_fovy, sphere_image_circle
from aircatch.messages import BallDetection, BallReport, CameraObservation
from aircatch.perception.ball_perception import BallPerception
from aircatch.perception.hanging import HangingCheck, HangingParams, Sighting, same_fixed_object

K = intrinsics_from_fovy(640, 480, 43.3)
DT = 1.0 / 30.0
P = HangingParams()
BALL_D = 0.18


def _sighting(camera_W, X, true_diameter):
    """Where range-from-size (with the ball's diameter) puts an object of ``true_diameter``."""
    c = np.asarray(camera_W, float)
    return Sighting(c, c + (BALL_D / true_diameter) * (np.asarray(X, float) - c))


def test_a_fixed_object_of_another_size_is_recognised_from_anywhere_and_a_moved_ball_is_not():
    pole = np.array([20.0, 5.0, 3.6])  # a 0.24 m ball on a pole: range-from-size puts it 25 % short
    views = [(0.0, 0.0, 6.0), (8.0, -6.0, 6.0), (15.0, 12.0, 8.0), (26.0, 4.0, 4.0)]
    first = _sighting(views[0], pole, 0.24)
    for c in views:
        assert same_fixed_object(first, _sighting(c, pole, 0.24), P)
    # The ball 2.5 m along and 2 m above, seen at its own size from the second place, is no decoy.
    assert not same_fixed_object(first, _sighting(views[1], pole + np.array([2.5, 0.0, 2.0]), BALL_D), P)
    # Nor is a ball straight behind the decoy but far beyond what a decoy's size could explain.
    assert not same_fixed_object(first, _sighting(views[0], pole * 3.0, BALL_D), P)


def _feed(check, p_ball_V, drone_found, checked, frames=45):
    refuted_at = None
    for k in range(frames):
        if check.update(k * DT, 1, K, np.asarray(p_ball_V, float), np.eye(3), drone_found, checked) \
                and refuted_at is None:
            refuted_at = k * DT
    return refuted_at


def test_a_ball_with_no_drone_where_its_drone_would_be_is_refuted_after_a_second():
    ball = (0.0, 0.5, 8.0)  # 8 m ahead: its drone would be 38 px wide, 1.6 m above, in the image
    t = _feed(HangingCheck(P), ball, False, True)
    assert t == pytest.approx(P.refute_after_s, abs=1.5 * DT)
    # A drone found: never (the cascade keeps only the ball that fits it).
    assert _feed(HangingCheck(P), ball, True, True) is None
    # No drone detector on these frames: nothing is known, nothing refuted.
    assert _feed(HangingCheck(P), ball, False, False) is None
    # The drone lost for most of a second at a time does not add up to a refutation.
    check, refuted = HangingCheck(P), False
    for k in range(120):
        refuted |= check.update(k * DT, 1, K, np.array(ball), np.eye(3), k % 25 == 0, True)
    assert not refuted


def test_a_ball_whose_drone_would_be_out_of_view_or_too_small_is_not_refuted():
    # 1.5 m ahead (the end-effector camera closing in): the drone is above the image.
    assert _feed(HangingCheck(P), (0.0, 0.0, 1.5), False, True) is None
    # 40 m away: the drone would be under 8 px wide, past the detector's reach.
    assert _feed(HangingCheck(P), (0.0, 2.0, 40.0), False, True) is None


_R_WC = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
_P_WC = np.array([0.0, 0.0, 6.0])


def _obs(t, dets, boxes=(), checked=True):
    # A level camera at 6 m looking along world x (OpenCV axes: x right, y down, z forward).
    return CameraObservation(t=t, camera="cam", detections=tuple(dets), intrinsics=K, R_WC=_R_WC,
                             p_W=_P_WC, drone_boxes=tuple(boxes), drone_checked=checked)


def _det(t, p_W):
    """The detection of a ball-sized sphere at world ``p_W`` in that camera."""
    u, v, d = sphere_image_circle(K, _R_WC, _P_WC, np.asarray(p_W, float), BALL_D)
    return BallDetection(t=t, u=float(u), v=float(v), diameter_px=float(d), score=0.9, border_cut=False,
                         cov_uv=np.eye(2) * 0.25, diameter_sigma_px=0.5)


def test_perception_drops_a_red_ball_with_no_drone_and_keeps_the_ball_under_the_drone():
    per = BallPerception(BALL_D)
    decoy = np.array([8.0, 0.0, 5.5])
    t = 0.0
    for k in range(60):
        t = k * DT
        view = per.ingest(_obs(t, [_det(t, decoy)]))
    assert per.refuted == 1 and view.track is None
    # Refuted, it stays dropped: no track starts on it again.
    for k in range(60, 90):
        t = k * DT
        view = per.ingest(_obs(t, [_det(t, decoy)]))
    assert per.refuted == 1 and view.track is None and not per.world.initialised
    # The target comes into view beside it: its ball hangs 1.62 m under a drone the detector finds.
    ball = np.array([9.0, 3.0, 5.8])
    drone = ball + np.array([0.0, 0.0, P.hang_length_m])
    c = _det(0.0, drone)
    half = 0.5 * K.fx * P.drone_width_m / drone[0]
    box = (c.u - half, c.v - half / 3, c.u + half, c.v + half / 3, 0.9)
    for k in range(90, 150):
        t = k * DT
        view = per.ingest(_obs(t, [_det(t, decoy), _det(t, ball)], [box]))
    assert per.refuted == 1 and view.seen
    assert np.linalg.norm(view.estimate.p_W - ball) < 0.1
    assert np.linalg.norm(per.world.estimate(t)[0] - ball) < 0.1


def _report(t, p_W, seq):
    return BallReport(t, "tracker", np.asarray(p_W, float), np.zeros(3), np.eye(3) * 0.05 ** 2, seq)


def _fly_with_reports(per, seen_p, report_p, frames, t0=0.0, seq0=0):
    """Frames at 30 Hz of a red ball at ``seen_p`` (no drone check possible: its drone out of the
    frame) and a peer's report of the ball at ``report_p`` every sixth frame (5 Hz)."""
    view, seq = None, seq0
    for k in range(frames):
        t = t0 + k * DT
        if k % 6 == 0:
            seq += 1
            per.ingest_report(_report(t, report_p, seq), t, 3.0)
        view = per.ingest(_obs(t, [_det(t, seen_p)], checked=False))
    return view, t, seq


def test_a_red_ball_the_peers_place_elsewhere_is_refuted_and_the_world_filter_keeps_theirs():
    """Close in, a decoy's drone would be above the frame and the hanging check is blind; the
    tracker's reports put the ball 3.4 m away.  The grabber's own track of the decoy is kept out
    of the world filter and refuted after the hanging check's patience; the filter holds the
    reported ball all along."""
    per = BallPerception(BALL_D)
    decoy, ball = np.array([8.0, 0.0, 3.5]), np.array([9.0, 3.0, 5.5])
    view, t, seq = _fly_with_reports(per, decoy, ball, int(0.8 / DT))
    assert view.seen and per.refuted == 0
    assert np.linalg.norm(per.world.estimate(t)[0] - ball) < 0.1
    view, t, _ = _fly_with_reports(per, decoy, ball, int(0.6 / DT), t + DT, seq)
    assert per.refuted == 1 and not view.seen
    assert np.linalg.norm(per.world.estimate(t)[0] - ball) < 0.1


def test_a_ball_seen_under_its_drone_is_not_refuted_on_a_peers_word():
    """The ball under the drone the detector finds is the ball: once the drone has been seen
    with it for the check's half second, a peer's reports 6 m off (the tracker on a decoy, or
    its estimate behind) no longer dispute it, even close in where the drone has left the frame
    (collaborative_decoys 2: the grabber refuted the ball it was lining up on eleven times)."""
    per = BallPerception(BALL_D)
    ball = np.array([9.0, 3.0, 5.8])
    drone = ball + np.array([0.0, 0.0, P.hang_length_m])
    c = _det(0.0, drone)
    half = 0.5 * K.fx * P.drone_width_m / drone[0]
    box = (c.u - half, c.v - half / 3, c.u + half, c.v + half / 3, 0.9)
    t = 0.0
    for k in range(int(1.0 / DT)):
        t = k * DT
        per.ingest(_obs(t, [_det(t, ball)], [box]))
    view, t, _ = _fly_with_reports(per, ball, ball + np.array([0.0, 6.0, 0.0]), int(2.0 / DT), t + DT)
    assert per.refuted == 0 and view.seen and view.fused
    assert np.linalg.norm(per.world.estimate(t)[0] - ball) < 0.1


def test_the_ball_a_peer_places_a_metre_off_is_ours_and_is_fused():
    """Two UAVs' own position errors put the same ball up to a couple of metres apart: that is
    no dispute, and our own sightings pull the filter (ours at 30 Hz, the peer's at 5 Hz)."""
    per = BallPerception(BALL_D)
    ball = np.array([9.0, 3.0, 5.5])
    reported = ball + np.array([1.2, -0.8, 0.6])
    view, t, _ = _fly_with_reports(per, ball, reported, int(3.0 / DT))
    assert view.seen and per.refuted == 0
    p = per.world.estimate(t)[0]
    assert np.linalg.norm(p - ball) < np.linalg.norm(p - reported)


def test_a_peers_report_waits_while_we_see_the_ball_and_carries_the_estimate_once_we_do_not():
    """Reports are of the peer's position frame: fused beside our own sightings, each one would
    move the estimate a metre into that frame and the next sighting back."""
    per = BallPerception(BALL_D)
    ball = np.array([9.0, 3.0, 5.5])
    reported = ball + np.array([0.6, -0.5, 0.7])
    view, t, seq = _fly_with_reports(per, ball, reported, int(2.0 / DT))
    assert view.seen and per.reports_used > 0
    assert np.linalg.norm(per.world.estimate(t)[0] - ball) < 0.05
    # The ball lost from our view: past the half second, the next report places it.
    for k in range(1, int(1.0 / DT)):
        t_k = t + k * DT
        if k % 6 == 0:
            seq += 1
            per.ingest_report(_report(t_k, reported, seq), t_k, 3.0)
        per.ingest(_obs(t_k, [], checked=False))
    assert per.world.frame == "tracker"
    assert np.linalg.norm(per.world.estimate(t_k)[0] - reported) < 0.05


def test_a_ball_well_below_the_lowest_the_rules_let_it_hang_is_refuted_and_one_just_above_is_kept():
    """The rules put the ball no lower than 5.4 m above the ground (the target's lowest
    altitude less the rod): a red ball on a 3.5 m pole, its drone above a close camera's frame,
    is kept out of the world filter and refuted after the hanging check's patience.  The
    ground under the UAV is given in the estimate's frame: 0.5 m of EKF height error moves the
    ground and the ball together."""
    for offset in (0.0, 0.5):
        per = BallPerception(BALL_D, lowest_ball_m=5.4)
        pole_ball = np.array([6.0, 0.0, 3.62 + offset])
        for k in range(int(0.8 / DT)):
            view = per.ingest(_obs(k * DT, [_det(k * DT, pole_ball)], checked=False), ground_z_W=offset)
        assert view.seen and not view.fused and per.refuted == 0 and not per.world.initialised
        for k in range(int(0.8 / DT), int(1.6 / DT)):
            view = per.ingest(_obs(k * DT, [_det(k * DT, pole_ball)], checked=False), ground_z_W=offset)
        assert per.refuted == 1 and not view.seen
    # The ball itself, hanging at the lowest the rules allow and seen 0.5 m low through the
    # height error, is fused.
    per = BallPerception(BALL_D, lowest_ball_m=5.4)
    for k in range(int(2.0 / DT)):
        view = per.ingest(_obs(k * DT, [_det(k * DT, np.array([6.0, 0.0, 4.9]))], checked=False))
    assert view.seen and view.fused and per.refuted == 0
