"""Constant-velocity Kalman filter of the ball in the world frame, fed by a UAV's own range-and-
bearing estimates and by the other UAVs' reports.  :mod:`aircatch.perception.kalman` does the
algebra; the process noise is a white-acceleration model whose strength covers the target
drone's manoeuvres and the ball's swing.

Each UAV places the ball from its own position estimate, so two UAVs' measurements of it lie in
frames offset by their EKFs' position errors (decimetres to a metre with GNSS) that no number of
measurements averages out.  A measurement from another frame than the last one's re-anchors the
position instead of being filtered as motion: fused as a measurement, a metre's step between
frames within a tenth of a second becomes metres per second of velocity, which the prediction
carries on (``collaborative_windy`` trial 110: the grabber's first sighting of the ball, 1.1 m
from the tracker's reports in the grabber's frame, gave 6 m/s upwards, and the grabber, steering on
it, climbed into the ball).  The velocity, which the frame offset does not change, is kept."""

from __future__ import annotations

import math

import numpy as np

from aircatch.errors import InvalidStateError
from aircatch.perception.kalman import KalmanFilter, chi2_ppf_3


# The frame of a UAV's own measurements (the others' are named by the UAV).
OWN_FRAME = "own"
# Chi-square probability (3 dof) of the innovation gate on a position: one in ten thousand good
# measurements is refused, where a wrong one (a false detection taken by a coasting track, a
# report of another red thing) tens of metres off would otherwise drag the estimate there.
GATE_PROB = 0.9999
# 1-sigma (m) of the errors the gate allows for beyond the covariances, which take each sighting
# as independent: two cameras' (or two UAVs') estimates of the ball disagree by their range
# biases and pose errors, decimetres that never average out, and at 30 Hz the filter's own
# covariance soon shrinks below them.  Measurements some 2.3 m off are refused.
GATE_FLOOR_M = 0.5
# This many refused measurements in a row restart the filter at the last of them: it is the
# filter that is wrong then (started on a false sighting, or the ball has jumped: knocked off).
RESTART_AFTER = 3
_GATE = chi2_ppf_3(GATE_PROB)


def same_ball(p_a: np.ndarray, cov_a: np.ndarray, p_b: np.ndarray, cov_b: np.ndarray,
              floor_m: float = GATE_FLOOR_M, gate: float = _GATE) -> bool:
    """Whether two estimates of the ball's position (m, world, with their covariances) can be of
    the same ball: y' S^-1 y <= gate, y = p_a - p_b, S = cov_a + cov_b + floor_m^2 I."""
    y = np.asarray(p_a, float) - np.asarray(p_b, float)
    S = np.asarray(cov_a, float) + np.asarray(cov_b, float) + np.eye(3) * floor_m ** 2
    return float(y @ np.linalg.solve(S, y)) <= gate


class BallWorldFilter:
    """State [p_W (3), v_W (3)] (m, m/s).

    Parameters
    ----------
    accel_sigma : white-acceleration noise (m/s^2): the ball swings on its rod and the drone
        turns; 1 m/s^2 follows a 1.5 m pendulum swinging by 10 degrees and keeps the velocity
        smooth enough to feed forward.
    """

    def __init__(self, accel_sigma: float = 1.0) -> None:
        self.accel_sigma = accel_sigma
        self.kf: KalmanFilter | None = None
        self.t: float | None = None
        self.last_update_t: float | None = None
        # The frame of the measurements the estimate holds: OWN_FRAME or another UAV's name.
        self.frame: str | None = None
        self._refused_in_a_row = 0
        # Measurements refused by the innovation gate, all told.
        self.refused = 0

    @property
    def initialised(self) -> bool:
        return self.kf is not None

    def _predict_to(self, t: float) -> None:
        dt = t - self.t
        if dt <= 0:
            return
        kf = self.kf
        F = np.eye(6)
        F[0:3, 3:6] = np.eye(3) * dt
        q = self.accel_sigma ** 2
        G = np.array([0.5 * dt * dt, dt])
        Q1 = np.outer(G, G) * q
        Q = np.zeros((6, 6))
        for i in range(3):
            Q[np.ix_([i, i + 3], [i, i + 3])] = Q1
        # x = F x ; P = F P F' + Q
        kf.predict(F=F, Q=Q)
        self.t = t

    def update(self, t: float, p_W: np.ndarray, cov_p: np.ndarray, v_W: np.ndarray | None = None,
               cov_v: np.ndarray | None = None, frame: str = OWN_FRAME) -> None:
        """Fuse a position (and optionally velocity) measurement valid at time t, placed in the
        position frame of ``frame`` (this UAV's own, or the reporting UAV's name).  A
        measurement older than the filter's time is carried forward with its velocity, its
        covariance grown by the motion it may have had since."""
        if not (np.all(np.isfinite(p_W)) and np.all(np.isfinite(cov_p))):
            raise InvalidStateError("ball measurement holds a non-finite value")
        if self.kf is None:
            self._start(t, p_W, cov_p, v_W, cov_v, frame)
            return
        if t < self.t:
            age = self.t - t
            v = v_W if v_W is not None else self.kf.x[3:6]
            p_W = p_W + v * age
            cov_p = cov_p + np.eye(3) * (0.5 * self.accel_sigma * age * age) ** 2 + \
                (np.eye(3) * 1.0 if v_W is None else (cov_v if cov_v is not None else np.eye(3))) * age * age
            t = self.t
        self._predict_to(t)
        if not self._fits(t, p_W, cov_p):
            self._refused_in_a_row += 1
            self.refused += 1
            if self._refused_in_a_row >= RESTART_AFTER:
                self._start(t, p_W, cov_p, v_W, cov_v, frame)
            return
        self._refused_in_a_row = 0
        if frame != self.frame:
            self._reanchor(p_W, cov_p, frame)
        elif v_W is not None and cov_v is not None:
            H = np.eye(6)
            R = np.zeros((6, 6))
            R[:3, :3], R[3:, 3:] = cov_p, cov_v
            self.kf.update(np.concatenate([p_W, v_W]), R=R, H=H)
        else:
            # x = x + K (z - H x) ; P = (I - K H) P
            self.kf.update(p_W, R=cov_p, H=np.hstack([np.eye(3), np.zeros((3, 3))]))
        self.last_update_t = t

    def _reanchor(self, p_W: np.ndarray, cov_p: np.ndarray, frame: str) -> None:
        """Move the position into ``frame`` at the measurement, keeping the velocity and its
        covariance; the position's correlation with the velocity is of the old frame's
        measurements and goes with them."""
        kf = self.kf
        kf.x[:3] = p_W
        kf.P[:3, :3] = cov_p
        kf.P[:3, 3:] = 0.0
        kf.P[3:, :3] = 0.0
        self.frame = frame

    def _start(self, t: float, p_W: np.ndarray, cov_p: np.ndarray, v_W: np.ndarray | None,
               cov_v: np.ndarray | None, frame: str) -> None:
        self.kf = KalmanFilter(np.concatenate([p_W, v_W if v_W is not None else np.zeros(3)]),
                               np.diag([*np.diag(cov_p), *([4.0] * 3 if cov_v is None else np.diag(cov_v))]),
                               np.hstack([np.eye(3), np.zeros((3, 3))]))
        self.t, self.last_update_t = t, t
        self.frame = frame
        self._refused_in_a_row = 0

    def _fits(self, t: float, p_W: np.ndarray, cov_p: np.ndarray) -> bool:
        """Whether a position measured at t lies inside the innovation gate of the estimate
        predicted to then."""
        p, _, cov = self.estimate(t)
        return same_ball(p, cov, p_W, cov_p)

    def estimate(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(p_W, v_W, cov_p) predicted to time t, without changing the filter."""
        if self.kf is None:
            raise InvalidStateError("ball filter has no estimate yet")
        dt = max(0.0, t - self.t)
        x, P = self.kf.x, self.kf.P
        p = x[0:3] + x[3:6] * dt
        cov = P[0:3, 0:3] + (P[3:6, 3:6] * dt * dt) + np.eye(3) * (0.5 * self.accel_sigma * dt * dt) ** 2
        return p, x[3:6].copy(), cov

    def age(self, t: float) -> float:
        """Time since the last measurement (s); inf before the first."""
        return math.inf if self.last_update_t is None else t - self.last_update_t
