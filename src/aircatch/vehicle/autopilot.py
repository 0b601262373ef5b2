"""The simulated autopilot: ArduCopter GUIDED-mode behaviour over the cascaded controller.

Mode logic as ArduCopter documents it for GUIDED: velocity set-points are body-frame (forward,
right, down in MAVLink; forward, left, up here) in the heading frame, position set-points are
held, a velocity stream that stops for ``setpoint_timeout_s`` (3 s) brings the vehicle to a stop,
take-off climbs to an altitude, LAND descends and disarms when the land detector fires.
"""

from __future__ import annotations

import math

from aircatch.config.models import AirframeConfig, AutopilotConfig
from aircatch.control.multirotor import G, ControlTarget, MultirotorController
from aircatch.errors import InvalidStateError
from aircatch.geometry.rotations import wrap_angle
from aircatch.messages import BodyVelocityCommand, PositionCommand
from aircatch.vehicle.interface import FlightMode

# ArduCopter's land detector (ArduCopter/land_detector.cpp, config.h): landed once, for
# LAND_DETECTOR_TRIGGER_SEC, the motors sit at their lower limit while the estimated vertical speed
# stays under LAND_DETECTOR_VEL_Z_MAX.  Keying on the throttle rather than on the climb rate alone
# matters with a GNSS-grade estimate: on the ground its vertical velocity wanders by +-0.2 m/s, so
# a "no climb" test keeps restarting while the vehicle stands on its legs fighting the ground.
_LAND_DETECT_S = 1.0
_LAND_VEL_Z_MAX_MPS = 1.0
# "Lower limit" as a share of the vehicle's weight: in a steady descent the collective carries the
# weight, and a second below 80 % of it in the air would have the vehicle sinking faster than
# LAND_DETECTOR_VEL_Z_MAX (2 m/s^2 for 1 s); standing on the ground it falls to 55-75 %, the
# descent-rate loop winding the throttle down against the legs.
_LAND_THROTTLE_SHARE = 0.8


class Autopilot:
    """Mode logic and set-point handling; :meth:`update` gives rotor thrusts each control tick.

    Parameters
    ----------
    airframe, config : the vehicle and its autopilot settings.
    dt : control period (s).
    inertia : the whole vehicle's inertia, payload included (kg m^2); the airframe's if None.
    """

    def __init__(self, airframe: AirframeConfig, config: AutopilotConfig, dt: float,
                 inertia: tuple[float, float, float] | None = None) -> None:
        self.cfg = config
        self.dt = dt
        self.ctrl = MultirotorController(airframe, config, dt, inertia)
        # Largest change of the shaped yaw rate in one tick (rad/s).
        self._yaw_step = math.radians(config.yaw_accel_max_deg_s2) * dt
        self.mode = FlightMode.DISARMED
        self._v_B = (0.0, 0.0, 0.0)
        self._yaw_rate = 0.0
        self._yaw_rate_shaped = 0.0
        self._yaw_target = 0.0
        self._p_target: tuple[float, float, float] | None = None
        self._last_setpoint_t = -math.inf
        self._takeoff_alt = 0.0
        self._land_timer = 0.0
        self._t = 0.0
        self._land_thrust_n = _LAND_THROTTLE_SHARE * airframe.mass_kg * G

    # ----------------------------------------------------------------------------- commands
    def arm_and_takeoff(self, t: float, p, yaw: float, altitude_m: float) -> None:
        if not math.isfinite(altitude_m) or altitude_m <= 0:
            raise InvalidStateError(f"take-off altitude must be a positive number, got {altitude_m}")
        self.ctrl.reset()
        self.mode = FlightMode.TAKEOFF
        self._p_target = (p[0], p[1], p[2] + altitude_m)
        self._takeoff_alt = p[2] + altitude_m
        self._yaw_target = yaw

    def body_velocity(self, cmd: BodyVelocityCommand, yaw: float) -> bool:
        """Accept a velocity set-point; refused (False) unless flying in GUIDED."""
        if not self._flying():
            return False
        v = cmd.v_B
        self._v_B = (float(v[0]), float(v[1]), float(v[2]))
        wmax = math.radians(self.cfg.max_yaw_rate_deg_s)
        self._yaw_rate = max(-wmax, min(wmax, float(cmd.yaw_rate)))
        if self.mode != FlightMode.GUIDED_VELOCITY:
            self._yaw_target = yaw
            self._yaw_rate_shaped = 0.0
        self.mode = FlightMode.GUIDED_VELOCITY
        self._last_setpoint_t = cmd.t
        return True

    def position(self, cmd: PositionCommand, yaw: float) -> bool:
        if not self._flying():
            return False
        self._p_target = tuple(float(x) for x in cmd.p_W)
        self._yaw_target = yaw if cmd.yaw is None else float(cmd.yaw)
        self.mode = FlightMode.GUIDED_POSITION
        return True

    def hold(self, p, yaw: float) -> None:
        if self._flying():
            self._p_target = (p[0], p[1], p[2])
            self._yaw_target = yaw
            self.mode = FlightMode.HOLD

    def land(self, p=None, v=None) -> None:
        """Descend at ``land_speed_mps`` and disarm on touchdown.  Horizontally LAND holds the
        place where it was engaged, as ArduCopter's (mode_land.cpp runs the position controller
        from its stopping point) and PX4's do, so that wind and the velocity estimate's error do
        not drift the descent: the stopping point of the estimated position ``p`` and velocity
        ``v`` at the horizontal acceleration limit.  Without them it holds zero horizontal
        velocity only."""
        if self._flying() or self.mode == FlightMode.TAKEOFF:
            self.mode = FlightMode.LAND
            self._land_timer = 0.0
            self._p_target = None
            if p is not None and v is not None:
                k = math.hypot(v[0], v[1]) / (2.0 * self.cfg.accel_xy_max_mps2)
                self._p_target = (float(p[0] + k * v[0]), float(p[1] + k * v[1]), float(p[2]))

    def _flying(self) -> bool:
        return self.mode in (FlightMode.TAKEOFF, FlightMode.GUIDED_VELOCITY,
                             FlightMode.GUIDED_POSITION, FlightMode.HOLD)

    # ------------------------------------------------------------------------------- update
    def update(self, t: float, p, v, R, omega, yaw: float) -> tuple[float, float, float, float]:
        """Rotor thrusts (N) for this tick from the estimated state."""
        # Modes compared by identity against module constants: an Enum attribute look-up costs
        # more than the rest of a mode check, and this runs every control tick.
        self._t = t
        mode = self.mode
        if mode is _DISARMED or mode is _LANDED:
            return _IDLE
        # A sum is finite only if every term is.  The cascade's limits would turn a NaN into one
        # of their bounds and fly on without a word, so a broken estimate stops here.
        if not math.isfinite(p[0] + p[1] + p[2] + v[0] + v[1] + v[2] + R[0] + R[4] + R[8]
                             + omega[0] + omega[1] + omega[2] + yaw):
            raise InvalidStateError(f"autopilot: the state estimate is not finite at t={t:.3f} s "
                                    f"(p={tuple(p)}, v={tuple(v)}, omega={tuple(omega)}, yaw={yaw})")
        if mode is _GUIDED_VELOCITY and t - self._last_setpoint_t > self.cfg.setpoint_timeout_s:
            self.hold(p, yaw)
            mode = self.mode
        if mode is _TAKEOFF and p[2] > self._takeoff_alt - 0.1:
            self.hold((p[0], p[1], self._takeoff_alt), self._yaw_target)
            mode = self.mode
        if mode is _GUIDED_VELOCITY:
            step = self._yaw_step
            d = self._yaw_rate - self._yaw_rate_shaped
            self._yaw_rate_shaped += -step if d < -step else (step if d > step else d)
            self._yaw_target = wrap_angle(self._yaw_target + self._yaw_rate_shaped * self.dt)
            # Heading frame: forward and left rotate with yaw only, up stays up.
            c, s = math.cos(yaw), math.sin(yaw)
            fx, fy, fz = self._v_B
            target = ControlTarget((c * fx - s * fy, s * fx + c * fy, fz), self._yaw_target, None,
                                   self._yaw_rate_shaped)
        elif mode is _TAKEOFF:
            pt = self._p_target
            climb = min(self.cfg.takeoff_speed_mps, self.cfg.pos_z_p * (pt[2] - p[2]))
            target = ControlTarget((0.0, 0.0, climb), self._yaw_target, (pt[0], pt[1], p[2]))
        elif mode is _LAND:
            pt = self._p_target
            target = ControlTarget((0.0, 0.0, -self.cfg.land_speed_mps), self._yaw_target,
                                   None if pt is None else (pt[0], pt[1], p[2]), landing=True)
            thrusts = self.ctrl.update(target, p, v, R, omega)
            if (abs(v[2]) < _LAND_VEL_Z_MAX_MPS
                    and thrusts[0] + thrusts[1] + thrusts[2] + thrusts[3] < self._land_thrust_n):
                self._land_timer += self.dt
            else:
                self._land_timer = 0.0
            if self._land_timer > _LAND_DETECT_S:
                self.mode = FlightMode.LANDED
                return _IDLE
            return thrusts
        else:
            target = ControlTarget((0.0, 0.0, 0.0), self._yaw_target, self._p_target)
        return self.ctrl.update(target, p, v, R, omega)


_DISARMED, _LANDED, _TAKEOFF = FlightMode.DISARMED, FlightMode.LANDED, FlightMode.TAKEOFF
_GUIDED_VELOCITY, _LAND = FlightMode.GUIDED_VELOCITY, FlightMode.LAND
_IDLE = (0.0, 0.0, 0.0, 0.0)
