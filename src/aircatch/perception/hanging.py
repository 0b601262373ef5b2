"""Is the ball we track hanging from the target drone?  The context check that tells the ball
from a red ball of the same colour and size that is not below a drone (a ball on a pole, a
sign, a roof): the paper's cascade finds the drone first and the ball below it; here a track is
held against the drone detector over time.

Where a tracked ball's drone would be in the image (its centre ``hang_length_m`` straight
above the ball, whole in the frame and wide enough for the drone detector to find), and the
detector ran and keeps finding no drone for ``refute_after_s``, the track is refuted: a decoy.
Any drone found will do: with the drone in the frame the cascade itself keeps only the ball
that fits it, and the rod's swing and the ball's range error put the drone a box width or more
from the straight-up point (collaborative trial 1, a 3 m/s wind).  A refuted decoy is remembered as the camera centre it was seen from and the position
its range-from-size put it at.  Its size is not the ball's, so that position lies off along the
line of sight by an unknown factor; a later detection is the same fixed object when one factor
in ``size_ratio`` explains both sightings to within ``match_tol_m`` (:func:`same_fixed_object`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from aircatch.geometry.pinhole import pixel_ray
from aircatch.messages import BallDetection, CameraIntrinsics
from aircatch.perception.cascade import CascadeParams

# Longest gap between two frames of a camera (s) that counts towards a refutation: after a
# longer one (the track was coasting, the frames stalled) the drone's absence is not known.
_MAX_FRAME_GAP_S = 0.1


@dataclass(frozen=True)
class HangingParams:
    """Geometry of the target and the patience of the check."""

    # Drone centre to ball centre (m) and the drone's box width (m): the cascade's (a Mavic with
    # its propellers, the 1.5 m rod), so both read the same drone alike.
    hang_length_m: float = CascadeParams.hang_length_m
    drone_width_m: float = CascadeParams.drone_width_m
    # The drone detector's reach: the camera model's fitted drone stage finds the drone from
    # 11.8 px wide (sensors/camera_model_params.json); the check asks for more, so that a box
    # at the edge of that reach does not count as missing.
    min_drone_width_px: float = 16.0
    # The expected box must lie this far inside the image, in px and in box widths: a drone cut
    # by the border is not reported by the cascade, and the rod's swing, the ball's range error
    # and the attitude estimate's move the drone from where it is expected by a box width or
    # more (collaborative trial 43: expected 36 px from the top edge, cut by it).
    border_margin_px: float = 20.0
    border_margin_widths: float = 1.0
    # Seconds of "the drone should be there and is not" that refute a track: 30 frames, so that
    # a few missed drone detections or a drone track not yet confirmed do not.
    refute_after_s: float = 1.0
    # Same fixed object: sightings agree within this (m), for a decoy whose diameter is within
    # this factor of the ball's either way.
    match_tol_m: float = 0.7
    size_ratio: float = 2.0
    # Decoys remembered, at most (the oldest is forgotten first).
    max_decoys: int = 8
    # Seconds of "the drone is there" that verify a track as the ball: from then on another
    # UAV's report that puts the ball elsewhere does not refute it (the peer is on a decoy or
    # behind with its estimate; collaborative_decoys 2: the grabber, close in on the ball,
    # refuted it eleven times on the tracker's word).
    verify_after_s: float = 0.5


@dataclass(frozen=True)
class Sighting:
    """A ball seen from ``camera_W`` (m, world) at the range-from-size position ``p_W``."""

    camera_W: np.ndarray
    p_W: np.ndarray


def expected_drone(K: CameraIntrinsics, p_ball_C: np.ndarray, up_C: np.ndarray,
                   p: HangingParams) -> tuple[float, float, float] | None:
    """Image centre (u, v) and width (px) of the drone a ball at ``p_ball_C`` (camera axes, m)
    would hang from, ``up_C`` the world's up in camera axes; None when it would be behind the
    camera."""
    p_D = np.asarray(p_ball_C, float) + p.hang_length_m * np.asarray(up_C, float)
    if p_D[2] <= 0.0:
        return None
    return (K.fx * p_D[0] / p_D[2] + K.cx, K.fy * p_D[1] / p_D[2] + K.cy, K.fx * p.drone_width_m / p_D[2])


def drone_expected_in_view(K: CameraIntrinsics, drone: tuple[float, float, float] | None,
                           p: HangingParams) -> bool:
    """Whether the drone detector should find the drone at ``drone`` (u, v, width px)."""
    if drone is None:
        return False
    u, v, w = drone
    half = (0.5 + p.border_margin_widths) * w + p.border_margin_px
    return w >= p.min_drone_width_px and half <= u <= K.width - half and half <= v <= K.height - half


def rough_position(K: CameraIntrinsics, R_WC: np.ndarray, p_WC: np.ndarray, det: BallDetection,
                   diameter_m: float) -> np.ndarray:
    """World position (m) of a detection from its bearing and the small-angle range
    f D / d: enough to compare with a remembered decoy, and a few operations a detection."""
    r = K.fx * diameter_m / max(det.diameter_px, 1e-6)
    return np.asarray(p_WC, float) + np.asarray(R_WC, float) @ pixel_ray(K, det.u, det.v) * r


def same_fixed_object(a: Sighting, b: Sighting, p: HangingParams) -> bool:
    """Whether two sightings are of one fixed object whose size is unknown.  A ball of the
    wrong size puts both range-from-size positions off by the same factor 1/s along their lines
    of sight: X = c_a + s (p_a - c_a) = c_b + s (p_b - c_b).  The residual of the best s in
    [1/size_ratio, size_ratio] is the test, by the least squares in closed form."""
    d = a.camera_W - b.camera_W
    e = (a.p_W - a.camera_W) - (b.p_W - b.camera_W)
    ee = float(e @ e)
    s = -float(d @ e) / ee if ee > 0.0 else 1.0
    s = min(max(s, 1.0 / p.size_ratio), p.size_ratio)
    return float(np.linalg.norm(d + s * e)) <= p.match_tol_m


class HangingCheck:
    """One camera's check of its ball track against its drone detections (see the module)."""

    def __init__(self, params: HangingParams | None = None) -> None:
        self.params = params or HangingParams()
        self._track_id: int | None = None
        self._missing_s = 0.0
        self._found_s = 0.0
        self._t: float | None = None

    def update(self, t: float, track_id: int, K: CameraIntrinsics, p_ball_V: np.ndarray, R_VC: np.ndarray,
               drone_found: bool, drone_checked: bool) -> bool:
        """Account one frame of the ball track ``track_id`` at ``p_ball_V`` (m, in the level
        virtual camera whose axes the real camera's are turned from by ``R_VC``), whether a
        drone is being tracked in this camera and whether the drone detector ran on this frame.
        True when the track is refuted."""
        p = self.params
        dt = 0.0 if self._t is None else t - self._t
        dt = dt if 0.0 < dt <= _MAX_FRAME_GAP_S else 0.0
        self._t = t
        if track_id != self._track_id:
            self._track_id, self._missing_s, self._found_s = track_id, 0.0, 0.0
        if drone_found:
            self._missing_s = 0.0
            self._found_s += dt
            return False
        # Up is -y in the level virtual camera; the detector sees the real camera's image.
        up_V = np.array([0.0, -1.0, 0.0])
        where_C = expected_drone(K, R_VC.T @ np.asarray(p_ball_V, float), R_VC.T @ up_V, p)
        if drone_checked and drone_expected_in_view(K, where_C, p):
            self._missing_s += dt
        return self._missing_s >= p.refute_after_s

    def verified(self, track_id: int) -> bool:
        """Has a drone been tracked with the track ``track_id`` for ``verify_after_s``?  The
        cascade keeps only the ball under a drone it finds, so that track is the ball."""
        return track_id == self._track_id and self._found_s >= self.params.verify_after_s

    def reset(self) -> None:
        self._track_id, self._missing_s, self._found_s = None, 0.0, 0.0
