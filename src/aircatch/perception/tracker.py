"""Kalman tracker of the ball in the image (the paper's "Kalman filter on image coordinates").

State x = [u, v, d, du, dv, dd]: image position (px), apparent diameter (px) and their rates
(px/s), constant-velocity model stepped at the camera rate.  The rates are the derivative terms
x_i-dot and y_i-dot of eqs. 1-2, and dd gives r-dot of eq. 3 through the range model.

A linear Kalman filter fits (:mod:`aircatch.perception.kalman`, filterpy's algebra): the model is
linear, the state small, and its predict/update carry the textbook equations; F and Q are rebuilt
each step because dt follows the frame times.  The association gate is computed here from the
prior covariance, before the update, when the measurement can still be rejected.

The state is carried through the camera's own turns (:class:`CameraTurn`): the ball's image
moves by the infinite homography K R K^-1 of the rotation between frames, so the filter's rates
are the ball's own apparent motion and a coast predicts where the ball is, not where the
vehicle's last turn was sweeping it.  A track started while the UAV spins on the spot (a
search) otherwise keeps the spin's 600 px/s after the spin stops and coasts off the image while
the ball sits in it (collaborative decoys trial 7).  The rates reported in a :class:`BallTrack`
are the apparent ones in the current camera, own turn included, as eqs. 1-2 take them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from aircatch.errors import InvalidStateError
from aircatch.messages import BallDetection, BallTrack, CameraIntrinsics, TrackState
from aircatch.perception.kalman import KalmanFilter, chi2_ppf_3

_H = np.hstack([np.eye(3), np.zeros((3, 3))])
# Homogeneous scale at or below which a turned direction is behind the camera.
_BEHIND = 1e-6


@dataclass(frozen=True)
class BallTrackerParams:
    """Noise, gating and life-cycle settings of the ball tracker."""

    # Square root of the white-noise acceleration spectral density of u and v (px s^-1.5):
    # 150 follows a ball swinging at 1500 px/s^2 (a UAV yawing at 2.5 rad/s^2) with about
    # 0.5 px rms error and still averages detection noise.
    accel_noise_uv: float = 150.0
    # The same for d (px s^-1.5), as rel * d^2 (rel in px^-1 s^-1.5) but at least min: the
    # image of a ball closing at range
    # acceleration a_r accelerates at d^2 a_r / (f D), and at constant closing speed d grows
    # ever faster (d'' = 2 d r'^2 / r^2), so a fixed value lags near capture.
    accel_noise_d_rel: float = 0.01
    accel_noise_d_min: float = 5.0
    # Floor of the measurement 1-sigma (px): detector sigmas do not include rendering and
    # modelling errors.
    meas_sigma_floor_px: float = 0.5
    # 1-sigma of the rates of a new track (px/s): it starts at rest but may be moving fast.
    init_rate_sigma_uv: float = 300.0
    init_rate_sigma_d: float = 30.0
    # Chi-square probability (3 dof) of the association gate; wider when coasting, so that the
    # ball re-entering the view is taken back even off its predicted path.
    gate_prob: float = 0.999
    coast_gate_prob: float = 0.99999
    confirm_hits: int = 3
    # A tentative track is dropped after this many consecutive misses.
    tentative_max_misses: int = 1
    # A confirmed track coasts this long without detections before it is lost (s).
    coast_time_s: float = 2.5
    # Re-acquisition: a track coasting for at least this long (s) takes back a detection outside
    # its gate if its diameter is within this ratio of the predicted one, and restarts its
    # motion there (same id).  The prediction of a ball that left the view keeps the exit
    # velocity, while the ball comes back wherever the UAV's turn brings it.
    reacquire_after_s: float = 0.2
    reacquire_size_ratio: float = 1.5
    # The predicted diameter is kept above this (px): a shrinking ball out of view must not
    # reach a zero or negative size.
    min_diameter_px: float = 1.0


@dataclass(frozen=True)
class CameraTurn:
    """How the camera turned since the previous frame: its intrinsics and the rotation taking
    directions in the previous frame's camera axes into this frame's (R_now_prev)."""

    K: CameraIntrinsics
    R: np.ndarray


class BallTracker:
    """Single-ball tracker: one track at a time, keeping its id through coasting.

    Parameters
    ----------
    params : BallTrackerParams
    """

    def __init__(self, params: BallTrackerParams | None = None) -> None:
        self.params = params or BallTrackerParams()
        self._gate = chi2_ppf_3(self.params.gate_prob)
        self._coast_gate = chi2_ppf_3(self.params.coast_gate_prob)
        self._kf: KalmanFilter | None = None
        self._t: float | None = None
        self._next_id = 1
        self._id = 0
        self._state = TrackState.TENTATIVE
        self._hits = 0
        self._misses = 0
        self._t_seen = 0.0
        # Diameter (px) at the last associated detection, for re-acquisition after a coast.
        self._d_seen = 0.0
        # Image velocity (px/s) of the camera's own turn over the last frame interval.
        self._ego = np.zeros(2)

    def step(self, t: float, detections: list[BallDetection], turn: CameraTurn | None = None) -> BallTrack | None:
        """Advance to time ``t`` (s) with the detections of that frame and the camera's turn
        since the previous one (None: it did not turn).

        Returns
        -------
        The track after this frame, or None when there is none.  A track that has just become
        LOST is returned once, then dropped.
        """
        if self._t is not None and t <= self._t:
            raise InvalidStateError(f"tracker time must increase: got t={t} after t={self._t}")
        dt = None if self._t is None else t - self._t
        self._t = t
        if self._kf is None:
            return self._start(t, detections)
        self._predict(dt)
        self._ego = np.zeros(2)
        if turn is not None:
            self._turn(turn, dt)
        det = self._associate(detections)
        if det is None and self._state is TrackState.COASTING:
            det = self._reacquire(t, detections)
            if det is not None:
                self._restart(det)
        if det is not None:
            self._update(det)
            self._hits += 1
            self._misses = 0
            self._t_seen = t
            if self._state is not TrackState.TENTATIVE or self._hits >= self.params.confirm_hits:
                self._state = TrackState.CONFIRMED
            return self._track(t)
        self._misses += 1
        if self._state is TrackState.TENTATIVE:
            if self._misses > self.params.tentative_max_misses:
                self._kf = None
                return self._start(t, detections)
            return self._track(t)
        if t - self._t_seen > self.params.coast_time_s:
            self._state = TrackState.LOST
            track = self._track(t)
            self._kf = None
            return track
        self._state = TrackState.COASTING
        return self._track(t)

    def _start(self, t: float, detections: list[BallDetection]) -> BallTrack | None:
        if not detections:
            return None
        det = max(detections, key=lambda d: d.score)
        p = self.params
        P = np.zeros((6, 6))
        P[:3, :3] = self._R(det)
        P[3:, 3:] = np.diag([p.init_rate_sigma_uv, p.init_rate_sigma_uv, p.init_rate_sigma_d]) ** 2
        self._kf = KalmanFilter(np.array([det.u, det.v, det.diameter_px, 0.0, 0.0, 0.0]), P, _H)
        self._id = self._next_id
        self._next_id += 1
        self._state = TrackState.TENTATIVE
        self._hits, self._misses, self._t_seen = 1, 0, t
        self._d_seen = det.diameter_px
        self._ego = np.zeros(2)
        if p.confirm_hits <= 1:
            self._state = TrackState.CONFIRMED
        return self._track(t)

    def _predict(self, dt: float) -> None:
        kf, p = self._kf, self.params
        F = np.eye(6)
        F[:3, 3:] = np.eye(3) * dt
        # Continuous white-noise acceleration, integrated over dt: per axis
        # q [[dt^3/3, dt^2/2], [dt^2/2, dt]]
        q_d = max(p.accel_noise_d_min, p.accel_noise_d_rel * kf.x[2] ** 2)
        q = np.array([p.accel_noise_uv, p.accel_noise_uv, q_d]) ** 2
        Q = np.zeros((6, 6))
        Q[:3, :3] = np.diag(q * dt ** 3 / 3)
        Q[:3, 3:] = Q[3:, :3] = np.diag(q * dt ** 2 / 2)
        Q[3:, 3:] = np.diag(q * dt)
        # x = F x ;  P = F P F' + Q
        kf.predict(F=F, Q=Q)
        if kf.x[2] < p.min_diameter_px:
            kf.x[2] = p.min_diameter_px
            kf.x[5] = max(kf.x[5], 0.0)

    def _turn(self, turn: CameraTurn, dt: float) -> None:
        """Move the state as the image of a fixed direction moves when the camera turns: by the
        homography A = K R K^-1, its rates and covariance by the map's Jacobian J at the point,
        d_u' = (A_2x2 - u' a_3') / w for w the homogeneous scale (Hartley & Zisserman, 8.4)."""
        k = turn.K
        K = k.K
        K_inv = np.array([[1.0 / k.fx, 0.0, -k.cx / k.fx], [0.0, 1.0 / k.fy, -k.cy / k.fy], [0.0, 0.0, 1.0]])
        A = K @ np.asarray(turn.R, float) @ K_inv
        kf = self._kf
        h = A @ np.array([kf.x[0], kf.x[1], 1.0])
        if h[2] <= _BEHIND:
            # The track's direction turned behind the camera: nothing to map it to; it coasts on.
            return
        uv = h[:2] / h[2]
        J = (A[:2, :2] - np.outer(uv, A[2, :2])) / h[2]
        T = np.eye(6)
        T[0:2, 0:2] = J
        T[3:5, 3:5] = J
        self._ego = (uv - kf.x[:2]) / dt
        kf.x[:2] = uv
        kf.x[3:5] = J @ kf.x[3:5]
        kf.P = T @ kf.P @ T.T

    def _R(self, det: BallDetection) -> np.ndarray:
        floor2 = self.params.meas_sigma_floor_px ** 2
        R = np.zeros((3, 3))
        R[:2, :2] = det.cov_uv + np.eye(2) * floor2
        R[2, 2] = det.diameter_sigma_px ** 2 + floor2
        return R

    def _associate(self, detections: list[BallDetection]) -> BallDetection | None:
        """Nearest detection in Mahalanobis distance inside the chi-square gate; while coasting,
        only one of a size the ball could have (:meth:`_size_ratio`): the diameter's variance
        grows with the coast until a thing five times the ball's size fits the gate (moving
        trial 32: a 13.8 px false detection taken by a 2.6 px track, whose rates then ran
        thousands of pixels off and placed the ball under the ground)."""
        kf = self._kf
        coasting = self._state is TrackState.COASTING
        gate = self._coast_gate if coasting else self._gate
        best, best_m2 = None, gate
        HPH = _H @ kf.P @ _H.T
        for det in detections:
            if coasting and self._size_ratio(det) > np.log(self.params.reacquire_size_ratio):
                continue
            # y = z - H x ;  S = H P H' + R ;  m^2 = y' S^-1 y
            y = np.array([det.u, det.v, det.diameter_px]) - _H @ kf.x
            m2 = float(y @ np.linalg.solve(HPH + self._R(det), y))
            if m2 <= best_m2:
                best, best_m2 = det, m2
        return best

    def _reacquire(self, t: float, detections: list[BallDetection]) -> BallDetection | None:
        """The detection of consistent size, if the track has been out of sight long enough:
        the size predicted or the size last seen, for the rate of a short track's diameter is
        poorly known and a coast of seconds extrapolates it far (collaborative decoys trial 7:
        8.9 px grown to 14 px in 0.5 s while the ball stayed at 7.8 px)."""
        p = self.params
        if t - self._t_seen < p.reacquire_after_s or not detections:
            return None
        best = min(detections, key=lambda det: (self._size_ratio(det), -det.score))
        return best if self._size_ratio(best) <= np.log(p.reacquire_size_ratio) else None

    def _size_ratio(self, det: BallDetection) -> float:
        """|log| of the detection's diameter over the nearer of the track's predicted and last
        seen diameters."""
        refs = (float(self._kf.x[2]), self._d_seen)
        return min(abs(math.log(max(det.diameter_px, 1e-6) / d)) for d in refs)

    def _restart(self, det: BallDetection) -> None:
        """Put the state at a re-acquired detection with the uncertainty of a new track."""
        # x = [u, v, d, 0, 0, dd] ;  P = blockdiag(R, P_rates0)
        p, kf = self.params, self._kf
        dd = float(kf.x[5])
        kf.x = np.array([det.u, det.v, det.diameter_px, 0.0, 0.0, dd])
        kf.P = np.zeros((6, 6))
        kf.P[:3, :3] = self._R(det)
        kf.P[3:, 3:] = np.diag([p.init_rate_sigma_uv, p.init_rate_sigma_uv, p.init_rate_sigma_d]) ** 2

    def _update(self, det: BallDetection) -> None:
        # K = P H' S^-1 ;  x = x + K y ;  P = (I - K H) P (I - K H)' + K R K' (Joseph form)
        self._kf.update(np.array([det.u, det.v, det.diameter_px]), R=self._R(det))
        self._d_seen = float(self._kf.x[2])

    def _track(self, t: float) -> BallTrack:
        x = self._kf.x
        return BallTrack(t=t, track_id=self._id, state=self._state,
                         u=float(x[0]), v=float(x[1]), d=float(x[2]),
                         du=float(x[3] + self._ego[0]), dv=float(x[4] + self._ego[1]), dd=float(x[5]),
                         covariance=self._kf.P.copy(), time_since_seen=t - self._t_seen)
