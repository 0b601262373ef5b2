"""The safety layer between the mission and a vehicle: limits clamped on every command and the
failsafes, as a :class:`Vehicle` wrapper so the mission code is unchanged.

Limits (each command, before it reaches the autopilot):

* speed: horizontal speed, climb rate and yaw rate clipped;
* geofence: a world box (the arena less a margin) and an altitude band; a velocity that would
  leave it within ``fence_lookahead_s`` is cut to what stops at the boundary, a position
  set-point is moved inside;
* clearance to the target drone (from the mission's estimate): the velocity component towards
  it is cut so the predicted surface-to-surface clearance stays above the minimum, and a
  position set-point too close is moved out.

Failsafes (:meth:`SafeVehicle.supervise`, called by the runner every loop with the ages of the
last camera frame, the last message from the other UAVs and the last autopilot heartbeat):
any of them lost while flying -> mission commands are dropped and the vehicle holds; still lost
``land_after_s`` later -> it lands (latched).  Recovering before that gives the mission back.
A vehicle already landing goes on landing.  Before take-off a lost input refuses the take-off.  An operator abort (latched) lands or
returns to launch at once; a pilot taking over (another flight mode) makes the layer drop every
mission command without fighting the pilot.

The autopilot keeps its own failsafes (FENCE_*, FS_GCS_*, FS_EKF_*, battery): this layer is the
companion computer's, in front of them.
"""

from __future__ import annotations

import enum
import logging
import math
from typing import Callable

import numpy as np

from aircatch.messages import BodyVelocityCommand, PositionCommand, VehicleState
from aircatch.vehicle.frames import heading_to_world, world_to_heading
from aircatch.vehicle.interface import FlightMode, Vehicle
from aircatch.vehicle.mavlink_config import SafetyConfig

log = logging.getLogger("aircatch.safety")


class SafetyState(enum.Enum):
    NORMAL = "normal"
    HOLD = "failsafe_hold"          # an input lost: holding, mission commands dropped
    LANDING = "failsafe_land"       # lost for land_after_s: landing (latched)
    ABORTED = "aborted"             # operator abort (latched)
    PILOT = "pilot_override"        # a pilot took over (latched)


class Failsafe(enum.Enum):
    CAMERA = "camera_lost"
    COMMS = "comms_lost"
    LINK = "autopilot_link_lost"


_ON_GROUND = (FlightMode.DISARMED, FlightMode.LANDED)


class SafeVehicle(Vehicle):
    """A vehicle behind limits and failsafes.

    Parameters
    ----------
    inner : the vehicle (simulated, MAVLink or dry run).
    cfg : limits and time-outs.
    fence_min, fence_max : (3,) the geofence box (m, world ENU); the altitude band of ``cfg``
        narrows its z range.
    target_position : callable giving the target drone's estimated position (3,) (m, world) or
        None when unknown.
    abort_action : "land" or "rtl" (the inner vehicle must have ``rtl()`` for the latter).
    """

    def __init__(self, inner: Vehicle, cfg: SafetyConfig, fence_min, fence_max, *,
                 target_position: Callable[[], np.ndarray | None] | None = None,
                 abort_action: str = "land") -> None:
        self.inner = inner
        self.name = inner.name
        self.cfg = cfg
        lo, hi = np.array(fence_min, float), np.array(fence_max, float)
        lo[2] = max(lo[2], cfg.min_altitude_m)
        hi[2] = min(hi[2], cfg.max_altitude_m)
        if np.any(lo >= hi):
            raise ValueError(f"geofence is empty: min {lo} max {hi}")
        self.fence_min, self.fence_max = lo, hi
        self.target_position = target_position or (lambda: None)
        if abort_action not in ("land", "rtl"):
            raise ValueError(f"abort_action must be land or rtl, got {abort_action!r}")
        self.abort_action = abort_action
        self.safety_state = SafetyState.NORMAL
        self.active: set[Failsafe] = set()
        self._hold_since: float | None = None
        self.events: list[tuple[float, str]] = []
        self.dropped = 0
        self.clamped = 0
        self._t = 0.0
        self._pending_takeoff: float | None = None

    # ------------------------------------------------------------------------------ status
    @property
    def blocked(self) -> bool:
        """Mission commands are being dropped."""
        return self.safety_state != SafetyState.NORMAL

    def _event(self, t: float, text: str) -> None:
        self.events.append((t, text))
        log.warning("%s: %s", self.name, text)

    def _flying(self) -> bool:
        return self.inner.mode() not in _ON_GROUND

    # ---------------------------------------------------------------------------- failsafes
    def supervise(self, t: float, *, camera_age: float | None = None, comms_age: float | None = None,
                  link_age: float | None = None, pilot_override: bool = False) -> SafetyState:
        """Update the failsafes with the inputs' ages (s since the last camera frame, the last
        message from the other UAVs, the last autopilot heartbeat; None where not watched)."""
        self._t = t
        if self.safety_state in (SafetyState.ABORTED, SafetyState.PILOT):
            return self.safety_state
        if pilot_override:
            self.safety_state = SafetyState.PILOT
            self._event(t, "pilot took over: the mission no longer commands this vehicle")
            return self.safety_state
        c = self.cfg
        lost = set()
        if c.camera_timeout_s is not None and camera_age is not None and camera_age > c.camera_timeout_s:
            lost.add(Failsafe.CAMERA)
        if c.comms_timeout_s is not None and comms_age is not None and comms_age > c.comms_timeout_s:
            lost.add(Failsafe.COMMS)
        if c.link_timeout_s is not None and link_age is not None and link_age > c.link_timeout_s:
            lost.add(Failsafe.LINK)
        for f in lost - self.active:
            self._event(t, f"{f.value}")
        for f in self.active - lost:
            self._event(t, f"{f.value.replace('_lost', '')} back")
        self.active = lost
        if self.safety_state == SafetyState.LANDING:
            return self.safety_state
        # A landing goes on, as ArduCopter's failsafes let LAND continue: holding would keep in
        # the air a vehicle that is coming down anyway.
        flying = self._flying() and self.inner.mode() != FlightMode.LAND
        if lost and flying:
            if self.safety_state == SafetyState.NORMAL:
                self.safety_state = SafetyState.HOLD
                self._hold_since = t
                self._event(t, f"failsafe: holding ({', '.join(sorted(f.value for f in lost))})")
                self._safe_call(self.inner.hold)
            elif t - self._hold_since >= c.land_after_s:
                self.safety_state = SafetyState.LANDING
                self._event(t, f"failsafe: still lost after {c.land_after_s:g} s, landing")
                self.retract_arm()
                self._safe_call(self.inner.land)
        elif self.safety_state == SafetyState.HOLD and not lost:
            self.safety_state = SafetyState.NORMAL
            self._hold_since = None
            self._event(t, "failsafe cleared: mission resumes")
        if self._pending_takeoff is not None and not lost and self.safety_state == SafetyState.NORMAL:
            alt, self._pending_takeoff = self._pending_takeoff, None
            self._event(t, "inputs back: taking off as asked")
            self._takeoff(alt)
        return self.safety_state

    def abort(self, t: float, reason: str = "operator abort") -> None:
        """Operator abort: land (or RTL) now; every later mission command is dropped."""
        if self.safety_state == SafetyState.ABORTED:
            return
        self.safety_state = SafetyState.ABORTED
        self._event(t, f"abort ({reason}): {self.abort_action}")
        if self._flying():
            self.retract_arm()
            if self.abort_action == "rtl" and hasattr(self.inner, "rtl"):
                self._safe_call(self.inner.rtl)
            else:
                self._safe_call(self.inner.land)

    def retract_arm(self) -> None:
        """Pull the arm in before touching down: extended, it reaches past the landing gear."""
        try:
            self.inner.set_arm_extension(0.0)
        except NotImplementedError:
            pass  # a UAV without an arm
        except Exception as e:  # noqa: BLE001 - landing matters more than the arm
            log.error("%s: retracting the arm before landing failed: %s", self.name, e)

    def _safe_call(self, fn) -> None:
        try:
            fn()
        except Exception as e:  # noqa: BLE001 - a failsafe action must not kill the runner
            log.error("%s: failsafe action %s failed: %s", self.name, getattr(fn, "__name__", fn), e)

    # ------------------------------------------------------------------------------ limits
    def _bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return self.fence_min, self.fence_max

    def limit_velocity(self, cmd: BodyVelocityCommand, st: VehicleState) -> BodyVelocityCommand:
        """The command clipped to the speed limits, the geofence and the target clearance."""
        c = self.cfg
        yaw = st.yaw
        v = heading_to_world(cmd.v_B, yaw)
        h = math.hypot(v[0], v[1])
        if h > c.max_speed_xy_mps:
            v[:2] *= c.max_speed_xy_mps / h
        v[2] = min(max(v[2], -c.max_speed_z_mps), c.max_speed_z_mps)
        T = c.fence_lookahead_s
        lo, hi = self._bounds()
        p = st.p_W
        for i in range(3):
            if v[i] > 0 and p[i] + v[i] * T > hi[i]:
                v[i] = max(0.0, (hi[i] - p[i]) / T)
            elif v[i] < 0 and p[i] + v[i] * T < lo[i]:
                v[i] = min(0.0, (lo[i] - p[i]) / T)
        p_t = self.target_position()
        if p_t is not None:
            d = np.asarray(p_t, float) - p
            dist = float(np.linalg.norm(d))
            if dist > 1e-6:
                n = d / dist
                clearance = dist - c.own_radius_m - c.target_radius_m
                vn = float(v @ n)
                allowed = max(0.0, (clearance - c.min_target_clearance_m) / T)
                if vn > allowed:
                    v -= n * (vn - allowed)
        wmax = math.radians(c.max_yaw_rate_deg_s)
        rate = min(max(float(cmd.yaw_rate), -wmax), wmax)
        out = BodyVelocityCommand(cmd.t, world_to_heading(v, yaw), rate)
        if not np.allclose(out.v_B, cmd.v_B, atol=1e-9) or rate != cmd.yaw_rate:
            self.clamped += 1
        return out

    def limit_position(self, cmd: PositionCommand) -> PositionCommand:
        """The set-point moved inside the geofence and out of the target's clearance sphere."""
        c = self.cfg
        lo, hi = self._bounds()
        p = np.minimum(np.maximum(np.asarray(cmd.p_W, float), lo), hi)
        p_t = self.target_position()
        if p_t is not None:
            d = p - np.asarray(p_t, float)
            r_min = c.min_target_clearance_m + c.own_radius_m + c.target_radius_m
            dist = float(np.linalg.norm(d))
            if dist < r_min:
                n = d / dist if dist > 1e-6 else np.array([0.0, 0.0, -1.0])
                p = np.minimum(np.maximum(np.asarray(p_t, float) + n * r_min, lo), hi)
        if not np.allclose(p, cmd.p_W):
            self.clamped += 1
        return PositionCommand(cmd.t, p, cmd.yaw)

    # ===================================================================== Vehicle interface
    def state(self) -> VehicleState:
        return self.inner.state()

    def mode(self) -> FlightMode:
        return self.inner.mode()

    def arm_and_takeoff(self, altitude_m: float) -> None:
        """Take off, unless an input is lost: then the take-off waits on the ground until it is
        back (an abort or a pilot cancels it)."""
        if self.blocked:
            self.dropped += 1
            self._event(self._t, f"take-off refused: {self.safety_state.value}")
            return
        if self.active:
            self._pending_takeoff = altitude_m
            self._event(self._t, f"take-off held on the ground ({', '.join(sorted(f.value for f in self.active))})")
            return
        self._takeoff(altitude_m)

    def _takeoff(self, altitude_m: float) -> None:
        alt = min(altitude_m, self.fence_max[2] - self.state().p_W[2])
        self.inner.arm_and_takeoff(alt)

    def send_body_velocity(self, cmd: BodyVelocityCommand) -> None:
        if self.blocked:
            self.dropped += 1
            return
        self.inner.send_body_velocity(self.limit_velocity(cmd, self.inner.state()))

    def send_position(self, cmd: PositionCommand) -> None:
        if self.blocked:
            self.dropped += 1
            return
        self.inner.send_position(self.limit_position(cmd))

    def hold(self) -> None:
        if self.safety_state == SafetyState.PILOT:
            self.dropped += 1
            return
        self.inner.hold()

    def land(self) -> None:
        if self.safety_state == SafetyState.PILOT:
            self.dropped += 1
            return
        if self.safety_state in (SafetyState.LANDING, SafetyState.ABORTED) and self.mode() == FlightMode.LAND:
            return
        self.inner.land()

    def lidar_altitude(self) -> float:
        return self.inner.lidar_altitude()

    def wind_estimate(self) -> np.ndarray | None:
        return self.inner.wind_estimate()

    def set_arm_extension(self, extension_m: float) -> None:
        self.inner.set_arm_extension(extension_m)

    def grab_switch(self) -> bool:
        return self.inner.grab_switch()
