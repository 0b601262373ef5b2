"""One UAV's ball perception: a Kalman track per camera, the range-and-bearing estimate of each
track, and the world-frame filter that also takes the other UAVs' reports.

A track is refuted as a decoy by any of three checks: its drone is missing where it would be
seen (perception/hanging.py), another UAV's fresh report puts the ball elsewhere, outside a
gate for the two UAVs' own position errors, for as long, or it is lower above the ground than
the task's rules let the ball hang, for as long.  The second catches what the first
cannot: a red ball on a pole a few metres off, its "drone" above the top of the frame of a
grabber close to it, which our grabber tracked, lined up on and ran its ring into
(collaborative_decoys trials 3, 16, 19 and 58: lost from view after touching the pole).  The
peer's report is the one to trust there: a tracker holds the ball at a stand-off from which its
drone is in view, so its own hanging check works.  Until then the disputed sightings are kept
out of the world filter, which would otherwise restart on them (three refused in a row, a tenth
of a second at 30 Hz) and refuse the peer.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from aircatch.messages import (BallDetection, BallEstimate, BallReport, BallTrack, CameraObservation,
                               TrackState)
from aircatch.errors import InvalidStateError
from aircatch.geometry.rotations import level_rotation
from aircatch.perception.ball_world_filter import OWN_FRAME, BallWorldFilter, same_ball
from aircatch.perception.kalman import chi2_ppf_3
from aircatch.perception.hanging import HangingCheck, HangingParams, Sighting, rough_position, same_fixed_object
from aircatch.perception.range import estimate_from_track, rotated_image_circle
from aircatch.perception.tracker import BallTracker, BallTrackerParams, CameraTurn


# Camera pose and timing errors that the range-and-bearing covariance leaves out (m^2).
_POSE_NOISE = np.eye(3) * 0.02 ** 2
# A peer's report this old (s) or older refutes nothing: a tracker reports at 2-5 Hz while it
# sees the ball, and carried forward on its velocity for longer the report's place is a guess.
_PEER_REPORT_FRESH_S = 1.0
# Two UAVs place the same ball apart by the difference of their own position errors, which the
# world filter's covariances leave out: two EKFs on standalone GNSS (the gnss preset's 0.5 m per
# axis each, correlated over a minute) differ by 0.7 m per axis, 1-sigma.  Outside the 0.999 gate
# of that (some 2.9 m) one trial in a thousand would dispute the ball itself for good; the
# scenes' decoys stand 3-8 m from the target's path and 2 m or more below its ball.
_PEER_FRAME_SIGMA_M = 0.7
_PEER_GATE = chi2_ppf_3(0.999)
# While this UAV has seen the ball itself within this time (s), the others' reports, placed in
# their own position frames, are not fused (ball_world_filter.py): each would move the estimate
# into their frame and the next sighting back.  Past it (the ball lost for longer than the
# camera model's bursts of misses), they carry the estimate.
_OWN_SIGHTING_FRESH_S = 0.5
# A ball estimated this far (m) below the lowest the rules let it hang is not the target's: the
# ground under the UAV from its rangefinder (rough ground, tilt) and the target's own height
# hold, each a few decimetres; the scenes' pole ball stands 1.8 m below the lowest.
BELOW_LOWEST_MARGIN_M = 1.0


@dataclass(frozen=True)
class CameraView:
    """The latest of one camera: its observation, the track after it and that track's
    estimate (None while there is no track)."""

    obs: CameraObservation
    track: BallTrack | None
    estimate: BallEstimate | None
    drone: BallTrack | None = None
    # Axes of the level virtual camera the tracks live in (see BallPerception).
    R_WV: np.ndarray | None = None
    # This frame's sighting went into the world filter (not refuted, not disputed by a peer).
    fused: bool = False

    @property
    def seen(self) -> bool:
        """A confirmed track, updated by a detection in this frame, with a range estimate."""
        return self.track is not None and self.track.state == TrackState.CONFIRMED and self.estimate is not None

    @property
    def drone_seen(self) -> bool:
        return self.drone is not None and self.drone.state == TrackState.CONFIRMED


class BallPerception:
    """Per-UAV perception state.  Feed it observations as they come (:meth:`ingest`) and the
    other UAVs' reports (:meth:`ingest_report`); read :meth:`view` and :attr:`world`.

    Detections are moved into a level virtual camera (same centre and heading, no pitch or roll)
    before tracking, so the tracks, their rates and the image errors of eqs. 1-2 do not swing
    with the vehicle's tilt: a multirotor pitches several degrees to accelerate, which moves the
    image by tens of pixels and would otherwise feed straight back into the guidance.
    """

    def __init__(self, ball_diameter_m: float, tracker_params: BallTrackerParams | None = None,
                 hanging: HangingParams | None = None, lowest_ball_m: float | None = None) -> None:
        self.diameter = ball_diameter_m
        # The lowest the ball hangs above the ground by the task's rules (m; None: unknown).
        self.lowest_ball_m = lowest_ball_m
        # Below this apparent size (px) a track gives no range: a few pixels are too few for one.
        self.min_track_px = 3.0
        self.tracker_params = tracker_params
        self._trackers: dict[str, BallTracker] = {}
        # The drone's boxes are tracked with the same filter on (centre, width).
        self._drone_trackers: dict[str, BallTracker] = {}
        self._views: dict[str, CameraView] = {}
        self.world = BallWorldFilter()
        self.bad_estimates = 0
        self.reports_used = 0
        self.reports_rejected = 0
        self._last_seq: dict[str, int] = {}
        # Each camera's level virtual axes at its previous frame, for the turn between frames.
        self._R_WV: dict[str, np.ndarray] = {}
        # The check that a tracked ball hangs from the drone, per camera, and the red things
        # it refuted (perception/hanging.py): their detections are dropped before tracking.
        self.hanging_params = hanging or HangingParams()
        self._hanging: dict[str, HangingCheck] = {}
        self.decoys: list[Sighting] = []
        self.refuted = 0
        # The latest report accepted from another UAV, and per camera the track a fresh one
        # disputes with the time the dispute began.
        self._peer_report: BallReport | None = None
        self._disputed: dict[str, tuple[int, float]] = {}
        # Per camera the track seen below the rules' lowest and since when.
        self._too_low: dict[str, tuple[int, float]] = {}

    def ingest(self, obs: CameraObservation, ground_z_W: float = 0.0) -> CameraView:
        """Take one camera frame; ``ground_z_W`` is where the ground is under the UAV (m, world
        z as estimated), for the ball's height above it."""
        tracker = self._trackers.get(obs.camera)
        if tracker is None:
            tracker = self._trackers[obs.camera] = BallTracker(self.tracker_params)
        R_WV = level_rotation(obs.R_WC)
        R_VC = R_WV.T @ obs.R_WC
        K = obs.intrinsics
        prev = self._R_WV.get(obs.camera)
        turn = None if prev is None else CameraTurn(K, R_WV.T @ prev)
        self._R_WV[obs.camera] = R_WV
        drone = None
        if obs.drone_boxes or obs.camera in self._drone_trackers:
            dt = self._drone_trackers.setdefault(obs.camera, BallTracker(self.tracker_params))
            boxes = (_derotate(K, R_VC, _box_as_detection(obs.t, b)) for b in obs.drone_boxes)
            drone = dt.step(obs.t, [b for b in boxes if b is not None], turn)
        dets = [d for d in (_derotate(K, R_VC, d) for d in obs.detections if not self._a_decoy(obs, d))
                if d is not None]
        track = tracker.step(obs.t, dets, turn)
        est = None
        fused = False
        if track is not None and track.state in (TrackState.CONFIRMED, TrackState.COASTING) \
                and track.d >= self.min_track_px:
            try:
                est = estimate_from_track(K, track, self.diameter, R_WV, obs.p_W)
            except InvalidStateError:
                # A track whose circle no ball could make (a diverged coast): no estimate.
                self.bad_estimates += 1
                est = None
            if est is not None and track.state == TrackState.CONFIRMED:
                if self._refuted(obs, track, est, drone, R_VC):
                    track = est = None
                elif self._below_the_lowest(est, ground_z_W):
                    if self._refuted_after_patience(self._too_low, obs, track, est):
                        track = est = None
                elif not self._hanging_check(obs.camera).verified(track.track_id) and self._disputed_by_peer(obs.t, est):
                    if self._refuted_after_patience(self._disputed, obs, track, est):
                        track = est = None
                else:
                    self._disputed.pop(obs.camera, None)
                    self._too_low.pop(obs.camera, None)
                    self.world.update(obs.t, est.p_W, est.cov_W + _POSE_NOISE)
                    fused = True
        view = CameraView(obs, track, est, drone, R_WV, fused)
        self._views[obs.camera] = view
        return view

    def _a_decoy(self, obs: CameraObservation, det: BallDetection) -> bool:
        """Whether ``det`` is a red thing refuted before (seen again from here)."""
        if not self.decoys:
            return False
        seen = Sighting(obs.p_W, rough_position(obs.intrinsics, obs.R_WC, obs.p_W, det, self.diameter))
        return any(same_fixed_object(seen, d, self.hanging_params) for d in self.decoys)

    def _refuted(self, obs: CameraObservation, track: BallTrack, est: BallEstimate, drone: BallTrack | None,
                 R_VC: np.ndarray) -> bool:
        """Hold the camera's ball track against its drone detections; a refuted one is
        remembered as a decoy, the camera's tracker starts afresh, and the world filter too,
        for what it holds came from that track or agreed with it."""
        check = self._hanging_check(obs.camera)
        found = drone is not None and drone.state == TrackState.CONFIRMED
        if not check.update(obs.t, track.track_id, obs.intrinsics, est.p_C, R_VC, found, obs.drone_checked):
            return False
        self._remember_decoy(obs, est)
        self.world = BallWorldFilter()
        return True

    def _hanging_check(self, camera: str) -> HangingCheck:
        """The camera's hanging check, started on its first confirmed track."""
        check = self._hanging.get(camera)
        if check is None:
            check = self._hanging[camera] = HangingCheck(self.hanging_params)
        return check

    def _remember_decoy(self, obs: CameraObservation, est: BallEstimate) -> None:
        """Remember a refuted track's object as a decoy and start the camera's tracker and its
        hanging check afresh."""
        self.decoys = (self.decoys + [Sighting(np.array(obs.p_W, float), np.array(est.p_W, float))]
                       )[-self.hanging_params.max_decoys:]
        self.refuted += 1
        self._trackers[obs.camera] = BallTracker(self.tracker_params)
        check = self._hanging.get(obs.camera)
        if check is not None:
            check.reset()

    def _disputed_by_peer(self, t: float, est: BallEstimate) -> bool:
        """Whether a fresh report of another UAV's, carried forward to t on its velocity, puts
        the ball outside the world filter's gate around this estimate."""
        r = self._peer_report
        if r is None or abs(t - r.t) >= _PEER_REPORT_FRESH_S:
            return False
        return not same_ball(r.p_W + r.v_W * (t - r.t), r.cov_p, est.p_W, est.cov_W + _POSE_NOISE,
                             _PEER_FRAME_SIGMA_M, _PEER_GATE)

    def _below_the_lowest(self, est: BallEstimate, ground_z_W: float) -> bool:
        """Whether the estimate puts the ball, even two sigmas higher, more than
        ``BELOW_LOWEST_MARGIN_M`` below the lowest the rules let it hang: a red ball on a pole
        (collaborative_decoys: 3.6 m, the ball at 5.4 m or higher), which the grabber, close
        under its top, cannot hold against a drone above it, and lined up on until its
        manipulator struck the pole or the roof beside it."""
        if self.lowest_ball_m is None:
            return False
        height = est.p_W[2] - ground_z_W + 2.0 * math.sqrt(max(est.cov_W[2, 2], 0.0))
        return height < self.lowest_ball_m - BELOW_LOWEST_MARGIN_M

    def _refuted_after_patience(self, since_by_camera: dict[str, tuple[int, float]], obs: CameraObservation,
                                track: BallTrack, est: BallEstimate) -> bool:
        """A track held against a check (the peers' reports, the rules' lowest) for the hanging
        check's patience is a decoy; until then its sightings are kept out of the world filter.
        The world filter, kept from them, stays where it holds the peers' ball, and starts
        afresh where it holds only our own (the decoy's before the check began to fail)."""
        tid, since = since_by_camera.get(obs.camera, (None, obs.t))
        if tid != track.track_id:
            since = obs.t
        since_by_camera[obs.camera] = (track.track_id, since)
        if obs.t - since < self.hanging_params.refute_after_s:
            return False
        del since_by_camera[obs.camera]
        self._remember_decoy(obs, est)
        if self.world.frame == OWN_FRAME:
            self.world = BallWorldFilter()
        return True

    def ingest_report(self, report: BallReport, now: float, stale_s: float, fuse: bool = True) -> bool:
        """Take another UAV's report unless it is stale or out of sequence (replayed): it is the
        peers' word for the dispute of a decoy, always, and fused into the world filter if
        ``fuse`` (the agent's policy) and this UAV has not seen the ball itself within
        ``_OWN_SIGHTING_FRESH_S``."""
        if now - report.t > stale_s or report.seq <= self._last_seq.get(report.sender, -1):
            self.reports_rejected += 1
            return False
        self._last_seq[report.sender] = report.seq
        if self._peer_report is None or report.t >= self._peer_report.t:
            self._peer_report = report
        w = self.world
        if fuse and not (w.frame == OWN_FRAME and w.age(now) < _OWN_SIGHTING_FRESH_S):
            w.update(report.t, report.p_W, report.cov_p, report.v_W, None, frame=report.sender)
        self.reports_used += 1
        return True

    def view(self, camera: str) -> CameraView | None:
        return self._views.get(camera)


def _box_as_detection(t: float, box) -> BallDetection:
    x0, y0, x1, y1, score = box
    w = max(x1 - x0, y1 - y0)
    return BallDetection(t, 0.5 * (x0 + x1), 0.5 * (y0 + y1), float(w), float(score), False,
                         np.eye(2) * (0.1 * w) ** 2, 0.1 * w)


def _derotate(K, R_VC: np.ndarray, det: BallDetection) -> BallDetection | None:
    """The detection as the level virtual camera would see it: the sphere imaged again at its
    new angle off the axis (:func:`aircatch.perception.range.rotated_image_circle`), its size's
    uncertainty scaled with it and that of its place kept.  None for a sphere the virtual camera
    cannot image (near or past 90 deg off its axis: a ball straight below a pitched camera)."""
    try:
        u, v, d = rotated_image_circle(K, det.u, det.v, det.diameter_px, R_VC)
    except InvalidStateError:
        return None
    return replace(det, u=u, v=v, diameter_px=d, diameter_sigma_px=det.diameter_sigma_px * d / det.diameter_px)
