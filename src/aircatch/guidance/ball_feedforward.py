"""The ball's velocity to feed forward, in the frame the autopilot's velocity loop flies in.

A ball seen by our own camera is placed in the world from the camera's pose, that is from the
autopilot's *position* estimate, and the world filter differentiates those places into the
ball's velocity.  The autopilot's velocity loop flies on its *velocity* estimate.  In an EKF the
two disagree: between fixes the position integrates the velocity, and every fix pulls the
position back towards the receiver's (``sensors/estimator_errors.py``, ``VelocityDrift``:
dq/dt = e_v - q/T), and the fixes' own slow error moves the position with no velocity at all.
A ball velocity taken from positions so carries e_v - q/T of our own velocity error plus the
fixes' motion, where only the full e_v would cancel the velocity error: fed forward, the rest
(over 0.1 m/s per axis with the ``gnss`` preset) flies the ring off the ball's line.

The difference is observable on board: the rate at which the position estimate moves other than
by the velocity estimate, dp/dt - v (on ArduPilot both come in LOCAL_POSITION_NED).  Taken off
the ball's velocity, it leaves v_ball + e_v: the velocity loop, tracking v_ball + e_v on an
estimate that is e_v off, then flies the vehicle at the ball's true velocity.
"""

from __future__ import annotations

import numpy as np

from aircatch.errors import InvalidStateError
from aircatch.messages import VehicleState


class BallFeedForward:
    """The low-passed ball velocity an agent feeds forward (m/s, world), in its velocity
    loop's frame.  :meth:`own_state` is called once per guidance step with the vehicle's
    estimate; :meth:`velocity` once per step for each time constant a command uses."""

    def __init__(self) -> None:
        self._prev: VehicleState | None = None
        # dp/dt - v of the own-state estimate over the last guidance step (m/s, world).
        self.correction_rate = np.zeros(3)
        # The low-pass's state per time constant: a phase may blend a slow and a fast one.
        self._lp: dict[float, np.ndarray] = {}

    def own_state(self, st: VehicleState) -> None:
        if not (np.all(np.isfinite(st.p_W)) and np.all(np.isfinite(st.v_W))):
            raise InvalidStateError(f"own state at t={st.t:.3f} s holds a non-finite position or velocity")
        prev, self._prev = self._prev, st
        if prev is None or st.t <= prev.t:
            return
        dt = st.t - prev.t
        # Trapezoidal: the position integrates the velocity over the step, not its end value.
        self.correction_rate = (st.p_W - prev.p_W) / dt - 0.5 * (st.v_W + prev.v_W)

    def velocity(self, v_ball_W: np.ndarray, tau_s: float, dt: float, own_view: bool = True) -> np.ndarray:
        """``v_ball_W`` (the world filter's) in the velocity loop's frame when it comes from our
        own cameras (a peer's report is in the peer's frame, which we cannot correct), through
        a first-order low-pass of time constant ``tau_s`` stepped by ``dt``.  The range-wise
        component of a camera's ball velocity carries the lag of the range estimate, which
        moves with our own motion; fed forward raw it closes a loop that makes the vehicle
        surge back and forth.  A time constant not used before starts from the ball's
        velocity through the slowest one in use."""
        v = np.asarray(v_ball_W, float) - (self.correction_rate if own_view else 0.0)
        a = min(1.0, dt / tau_s)
        prev = self._lp.get(tau_s)
        if prev is None:
            prev = self._lp[max(self._lp)] if self._lp else np.zeros(3)
        self._lp[tau_s] = (1 - a) * prev + a * v
        return self._lp[tau_s]
