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

So the ball is placed a second time, in the vehicle's odometry frame: the position that the
velocity estimate alone integrates to (on ArduPilot both come in LOCAL_POSITION_NED).  Each of
our own sightings is moved by the offset between the two positions at its exposure, and a
filter of its own differentiates those places.  Its velocity is v_ball + e_v, free of the
fixes' steps: the velocity loop, tracking v_ball + e_v on an estimate that is e_v off, then
flies the vehicle at the ball's true velocity.  (Taking the rate of the offset off the world
filter's velocity instead leaves the filter's lag between the two: with fixes that step the
position, 0.2-0.4 m/s of noise across the run-in.)
"""

from __future__ import annotations

from collections import deque

import numpy as np

from aircatch.errors import InvalidStateError
from aircatch.messages import VehicleState
from aircatch.perception.ball_world_filter import BallWorldFilter

# How far back the offsets between the position estimate and the odometry are kept (s): a
# camera's frame reaches the agent its latency after the exposure (60-200 ms).
_OFFSET_HISTORY_S = 1.0
# A track of our own unseen this long (s) is started afresh from the world filter's velocity:
# the odometry-frame filter's own would be coasted from before the gap.
_RESTART_AFTER_S = 1.0
# A low-pass last stepped within this many guidance periods is in use (one step, with room for
# the rounding of the step times).
_IN_USE_STEPS = 1.5


class BallFeedForward:
    """The low-passed ball velocity an agent feeds forward (m/s, world), in its velocity
    loop's frame.  :meth:`own_state` is called once per guidance step with the vehicle's
    estimate, :meth:`observe` with each of our own cameras' ball positions, :meth:`velocity`
    once per step for each time constant a command uses."""

    def __init__(self) -> None:
        self._prev: VehicleState | None = None
        # The position the velocity estimate integrates to (m, world; the first estimate's
        # place at the start).
        self._odom: np.ndarray | None = None
        # (t, position estimate less odometry) per guidance step.
        self._offsets: deque[tuple[float, np.ndarray]] = deque()
        # The ball in the odometry frame, from our own cameras only.
        self.odometry_filter = BallWorldFilter()
        # The low-pass's state per time constant: a phase may blend a slow and a fast one.
        self._lp: dict[float, np.ndarray] = {}
        # When each low-pass was last stepped (s): asked twice in one step, it steps once.
        self._lp_t: dict[float, float] = {}

    def own_state(self, st: VehicleState) -> None:
        if not (np.all(np.isfinite(st.p_W)) and np.all(np.isfinite(st.v_W))):
            raise InvalidStateError(f"own state at t={st.t:.3f} s holds a non-finite position or velocity")
        prev, self._prev = self._prev, st
        if self._odom is None:
            self._odom = np.array(st.p_W, float)
        elif st.t > prev.t:
            # Trapezoidal: the position integrates the velocity over the step, not its end value.
            self._odom = self._odom + 0.5 * (st.v_W + prev.v_W) * (st.t - prev.t)
        else:
            return
        self._offsets.append((st.t, np.asarray(st.p_W, float) - self._odom))
        while self._offsets[0][0] < st.t - _OFFSET_HISTORY_S:
            self._offsets.popleft()

    def _offset_at(self, t: float) -> np.ndarray:
        """The position estimate less the odometry at time t, interpolated between guidance
        steps (the nearest end outside them)."""
        newer: tuple[float, np.ndarray] | None = None
        for tk, ok in reversed(self._offsets):
            if tk <= t:
                if newer is None:
                    return ok
                t1, o1 = newer
                return ok + (o1 - ok) * (t - tk) / (t1 - tk)
            newer = (tk, ok)
        return self._offsets[0][1]

    def observe(self, t: float, p_W: np.ndarray, cov_p: np.ndarray, world: BallWorldFilter) -> None:
        """One of our own cameras placed the ball at ``p_W`` (world, from the position
        estimate) at exposure time t; after a gap the filter starts from ``world``'s velocity
        (the world filter, already updated with this sighting)."""
        if not self._offsets:
            return
        z = np.asarray(p_W, float) - self._offset_at(t)
        if self.odometry_filter.age(t) > _RESTART_AFTER_S:
            self.odometry_filter = BallWorldFilter()
            self.odometry_filter.update(t, z, cov_p, world.estimate(t)[1], np.eye(3))
            return
        self.odometry_filter.update(t, z, cov_p)

    def velocity(self, t: float, v_fallback_W: np.ndarray, tau_s: float, dt: float,
                 own_view: bool = True) -> np.ndarray:
        """The ball's velocity in the velocity loop's frame through a first-order low-pass of
        time constant ``tau_s`` stepped by ``dt``: the odometry-frame filter's while our own
        cameras see the ball, else ``v_fallback_W`` (the world filter's, from a peer's report,
        which is in the peer's frame and cannot be corrected).  The range-wise component of a
        camera's ball velocity carries the lag of the range estimate, which moves with our own
        motion; fed forward raw it closes a loop that makes the vehicle surge back and forth.
        A time constant not in use (not stepped in the previous step: new, or left while a
        phase used others) starts afresh from the ball's velocity through the slowest one in
        use: carried on from where it was left, a fast one came back to the run-in seconds
        stale, and its difference from the slow one held the ball "not steady" until it had
        caught up (collaborative trial 0).  Where none is in use it goes on from where it was
        (from rest the first time)."""
        if self._lp_t.get(tau_s) == t:
            return self._lp[tau_s]
        f = self.odometry_filter
        own = own_view and f.initialised and f.age(t) < _RESTART_AFTER_S
        v = f.estimate(t)[1] if own else np.asarray(v_fallback_W, float)
        a = min(1.0, dt / tau_s)
        if self._in_use(tau_s, t, dt):
            prev = self._lp[tau_s]
        else:
            live = [k for k in self._lp if k != tau_s and self._in_use(k, t, dt)]
            prev = self._lp[max(live)] if live else self._lp.get(tau_s, np.zeros(3))
        self._lp[tau_s] = (1 - a) * prev + a * v
        self._lp_t[tau_s] = t
        return self._lp[tau_s]

    def _in_use(self, tau_s: float, t: float, dt: float) -> bool:
        """Was the low-pass of ``tau_s`` stepped at ``t`` or in the step before it?"""
        last = self._lp_t.get(tau_s)
        return last is not None and t - last <= _IN_USE_STEPS * dt
