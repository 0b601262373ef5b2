"""Cascaded multirotor controller in the manner of ArduCopter's GUIDED mode.

position -> velocity (P, ``PSC_POSXY_P``/``PSC_POSZ_P``) -> acceleration (shaped velocity target
with acceleration feed-forward plus PID, ``PSC_VELXY_*``/``PSC_VELZ_*``, as AC_PosControl) ->
thrust vector and attitude (tilt limited to ``max_tilt``) -> body rates (geometric attitude error,
Lee et al. 2010) -> torques (rate P-D) -> rotor thrusts (X-quad mixer).

Written with plain floats and tuples instead of numpy: at 100 Hz for four vehicles the per-call
overhead of numpy on 3-vectors would cost more than the physics.  For the same reason limits use
:func:`_clamp` (a conditional expression) rather than ``min(hi, max(lo, x))``: the two builtin
calls cost about ten times as much, and the controller clamps some thirty values per tick.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from aircatch.config.models import AirframeConfig, AutopilotConfig

G = 9.81


@dataclass
class ControlTarget:
    """What the outer loop tracks this tick: a velocity (m/s, world ENU), optionally a position to
    close on (its P term adds to the velocity), a heading (rad) and a yaw-rate feed-forward
    (rad/s).  Horizontal acceleration feed-forward comes from shaping the velocity target."""

    v_W: tuple[float, float, float]
    yaw: float
    p_W: tuple[float, float, float] | None = None
    yaw_rate_ff: float = 0.0


def rotor_layout(af: AirframeConfig) -> tuple[np.ndarray, np.ndarray]:
    """Rotor positions (4, 3) in the body frame and spin signs (+1 counter-clockwise seen from
    above), X configuration: front-left, rear-left, rear-right, front-right."""
    a = af.arm_length_m / math.sqrt(2.0)
    pos = np.array([[a, a, 0.0], [-a, a, 0.0], [-a, -a, 0.0], [a, -a, 0.0]])
    spin = np.array([1.0, -1.0, 1.0, -1.0])
    return pos, spin


def max_rotor_thrust(af: AirframeConfig) -> float:
    """Thrust of one rotor at full throttle (N), from the thrust-to-weight ratio."""
    return af.thrust_to_weight * af.mass_kg * G / 4.0


def mixer_matrix(af: AirframeConfig) -> np.ndarray:
    """Inverse of the allocation [T, tau_x, tau_y, tau_z] = A f, so f = M [T, tau]."""
    pos, spin = rotor_layout(af)
    A = np.vstack([np.ones(4), pos[:, 1], -pos[:, 0], -spin * af.moment_constant_m])
    return np.linalg.inv(A)


class MultirotorController:
    """One vehicle's cascade from a :class:`ControlTarget` to four rotor thrusts.

    ``update`` takes the state as plain floats: position and velocity in the world frame, the
    rotation matrix R_WB (row-major 9-tuple) and the body rates.
    """

    def __init__(self, airframe: AirframeConfig, autopilot: AutopilotConfig, dt: float,
                 inertia: tuple[float, float, float] | None = None) -> None:
        self.af = airframe
        self.ap = autopilot
        self.dt = dt
        self.mass = airframe.mass_kg
        # The inertia the rate loop is tuned for; the airframe's own unless a payload adds to it.
        self.J = airframe.inertia_kgm2 if inertia is None else inertia
        self.t_max = max_rotor_thrust(airframe)
        self.M = [tuple(float(x) for x in row) for row in mixer_matrix(airframe)]
        self.tan_tilt = math.tan(math.radians(autopilot.max_tilt_deg))
        # Largest roll/pitch/yaw torques the rotors can give about the hover point (N m).
        pos, _ = rotor_layout(airframe)
        arm_y, arm_x = float(np.abs(pos[:, 1]).max()), float(np.abs(pos[:, 0]).max())
        self.tau_max = (2 * self.t_max * arm_y, 2 * self.t_max * arm_x,
                        2 * self.t_max * airframe.moment_constant_m)
        # Angular acceleration the attitude loop may ask for: a share of what the torque gives,
        # the rest kept for holding the collective (ArduCopter's ATC_ACCEL_*_MAX).
        share = autopilot.attitude_accel_share
        self.alpha_max = tuple(share * t / j for t, j in zip(self.tau_max, self.J))
        self.yaw_rate_max = math.radians(autopilot.max_yaw_rate_deg_s)
        # Integrated acceleration correction (m/s^2) of the velocity PID, world frame.
        self.i_xy = [0.0, 0.0]
        self.i_z = 0.0
        self.prev_err_xy = (0.0, 0.0)
        self.v_shaped: list[float] | None = None
        self.a_shaped = (0.0, 0.0)
        self.vz_shaped = 0.0
        self.prev_rate_err = (0.0, 0.0)
        self.i_rate = (0.0, 0.0)

    def reset(self) -> None:
        self.i_xy = [0.0, 0.0]
        self.i_z = 0.0
        self.prev_err_xy = (0.0, 0.0)
        self.v_shaped = None
        self.a_shaped = (0.0, 0.0)
        self.vz_shaped = 0.0
        self.prev_rate_err = (0.0, 0.0)
        self.i_rate = (0.0, 0.0)

    def _velocity_target(self, target: ControlTarget, p, v) -> tuple[float, float, float]:
        ap = self.ap
        vx, vy, vz = target.v_W
        if target.p_W is not None:
            # AC_PosControl's sqrt controller: P near the target, and far from it the speed from
            # which the vehicle can still stop there.  A plain P term asks for top speed until a
            # few metres out, and the acceleration-limited velocity shaping then overshoots the
            # point by many metres.  Braking at 0.4 of the acceleration limit leaves room for the
            # jerk ramp (PSC_JERK_XY) to build up the deceleration.
            ex, ey = target.p_W[0] - p[0], target.p_W[1] - p[1]
            e = math.hypot(ex, ey)
            if e > 1e-9:
                sp = _sqrt_controller(e, ap.pos_xy_p, 0.4 * ap.accel_xy_max_mps2)
                vx += sp * ex / e
                vy += sp * ey / e
            vz += ap.pos_z_p * (target.p_W[2] - p[2])
        sp = math.hypot(vx, vy)
        if sp > ap.max_speed_xy_mps:
            vx, vy = vx * ap.max_speed_xy_mps / sp, vy * ap.max_speed_xy_mps / sp
        vz = _clamp(vz, -ap.max_speed_z_mps, ap.max_speed_z_mps)
        return vx, vy, vz

    def update(self, target: ControlTarget, p, v, R, omega) -> tuple[float, float, float, float]:
        """Rotor thrusts (N) for this tick.

        Parameters
        ----------
        target : what to track.
        p, v : world position (m) and velocity (m/s), 3-sequences of floats.
        R : R_WB as a row-major 9-sequence.
        omega : body rates (rad/s), 3-sequence.
        """
        ap, dt = self.ap, self.dt
        vx_t, vy_t, vz_t = self._velocity_target(target, p, v)
        # Shape the horizontal velocity target with acceleration and jerk limits (as
        # AC_PosControl's shape_vel_accel): a step command becomes an S-curve whose acceleration
        # is fed forward, so the vehicle neither kicks nor overshoots when the ramp ends.
        vs = self.v_shaped
        if vs is None:
            vs = self.v_shaped = [v[0], v[1]]
            self.vz_shaped = v[2]
        ex_s, ey_s = vx_t - vs[0], vy_t - vs[1]
        e_s = math.sqrt(ex_s * ex_s + ey_s * ey_s)
        a_max, j_max = ap.accel_xy_max_mps2, ap.jerk_xy_max_mps3
        if e_s > 1e-9:
            # sqrt controller: the largest acceleration that can still be ramped down in time.
            a_mag = min(a_max, math.sqrt(2.0 * j_max * e_s), e_s / dt)
            adx, ady = ex_s / e_s * a_mag, ey_s / e_s * a_mag
        else:
            adx = ady = 0.0
        asx, asy = self.a_shaped
        jx, jy = adx - asx, ady - asy
        jn = math.sqrt(jx * jx + jy * jy)
        jstep = j_max * dt
        if jn > jstep:
            jx, jy = jx * jstep / jn, jy * jstep / jn
        asx, asy = asx + jx, asy + jy
        self.a_shaped = (asx, asy)
        vs[0] += asx * dt
        vs[1] += asy * dt
        dvx, dvy = asx * dt, asy * dt

        # Vertical: the target ramps at the vertical acceleration limit.
        az_ff = _clamp((vz_t - self.vz_shaped) / dt, -ap.accel_z_max_mps2, ap.accel_z_max_mps2)
        self.vz_shaped += az_ff * dt

        # Velocity PID -> acceleration (m/s^2), world frame, with the shaped targets'
        # derivatives as feed-forward.
        ex, ey, ez = vs[0] - v[0], vs[1] - v[1], self.vz_shaped - v[2]
        imax = ap.vel_xy_imax_mps2
        ix = _clamp(self.i_xy[0] + ap.vel_xy_i * ex * dt, -imax, imax)
        iy = _clamp(self.i_xy[1] + ap.vel_xy_i * ey * dt, -imax, imax)
        self.i_z = _clamp(self.i_z + ap.vel_z_i * ez * dt, -4.0, 4.0)
        pex, pey = self.prev_err_xy
        self.prev_err_xy = (ex, ey)
        kd = ap.vel_xy_d / dt
        ax = dvx / dt + ap.vel_xy_p * ex + ix + kd * (ex - pex)
        ay = dvy / dt + ap.vel_xy_p * ey + iy + kd * (ey - pey)
        az = az_ff + ap.vel_z_p * ez + self.i_z

        # Thrust direction b3 along a + g e_z, horizontal part limited by the tilt limit.
        fz = max(0.2 * G, az + G)
        ah = math.sqrt(ax * ax + ay * ay)
        ah_max = min(ap.accel_xy_max_mps2 * 1.5, fz * self.tan_tilt)
        if ah > ah_max:
            ax, ay = ax * ah_max / ah, ay * ah_max / ah
        else:
            # Anti-windup: the integrator only moves while the demand is not tilt-limited.
            self.i_xy = [ix, iy]
        fn = math.sqrt(ax * ax + ay * ay + fz * fz)
        b3x, b3y, b3z = ax / fn, ay / fn, fz / fn
        # b2 = b3 x (cos yaw, sin yaw, 0) normalised, b1 = b2 x b3 (Lee et al. 2010).
        cy, sy = math.cos(target.yaw), math.sin(target.yaw)
        b2x, b2y, b2z = -b3z * sy, b3z * cy, b3x * sy - b3y * cy
        n2 = math.sqrt(b2x * b2x + b2y * b2y + b2z * b2z)
        b2x, b2y, b2z = b2x / n2, b2y / n2, b2z / n2
        b1x, b1y, b1z = b2y * b3z - b2z * b3y, b2z * b3x - b2x * b3z, b2x * b3y - b2y * b3x
        # Collective thrust: the demanded force along the current body z.
        thrust = self.mass * fn * max(0.0, b3x * R[2] + b3y * R[5] + b3z * R[8])

        # Attitude error e_R = 1/2 vee(Rd^T R - R^T Rd), Rd = [b1 b2 b3] as columns.
        # (Rd^T R)_ij = b_i . R[:, j]
        e01 = b1x * R[1] + b1y * R[4] + b1z * R[7]
        e02 = b1x * R[2] + b1y * R[5] + b1z * R[8]
        e10 = b2x * R[0] + b2y * R[3] + b2z * R[6]
        e12 = b2x * R[2] + b2y * R[5] + b2z * R[8]
        e20 = b3x * R[0] + b3y * R[3] + b3z * R[6]
        e21 = b3x * R[1] + b3y * R[4] + b3z * R[7]
        am = self.alpha_max
        wx_d = _sqrt_controller(-0.5 * (e21 - e12), ap.angle_p, am[0])
        wy_d = _sqrt_controller(-0.5 * (e02 - e20), ap.angle_p, am[1])
        wmax = self.yaw_rate_max
        wz_d = _clamp(_sqrt_controller(-0.5 * (e10 - e01), ap.yaw_p, am[2]) + target.yaw_rate_ff,
                      -wmax, wmax)

        # Rate loop: angular acceleration demand alpha = kp e + kd de/dt, torque = J alpha, so
        # the gains are independent of the airframe's inertia.
        erx, ery = wx_d - omega[0], wy_d - omega[1]
        prx, pry = self.prev_rate_err
        self.prev_rate_err = (erx, ery)
        kdr = ap.rate_rp_d / dt
        # The integrator holds the torque of a centre of mass off the rotor plane's centre (the
        # grabber's arm), as ArduCopter's ATC_RAT_*_I does.
        lim = ap.rate_rp_imax
        irx = _clamp(self.i_rate[0] + ap.rate_rp_i * erx * dt, -lim, lim)
        iry = _clamp(self.i_rate[1] + ap.rate_rp_i * ery * dt, -lim, lim)
        J, tm = self.J, self.tau_max
        tx_raw = J[0] * (ap.rate_rp_p * erx + irx + kdr * (erx - prx))
        ty_raw = J[1] * (ap.rate_rp_p * ery + iry + kdr * (ery - pry))
        tx, ty = _clip(tx_raw, 0.8 * tm[0]), _clip(ty_raw, 0.8 * tm[1])
        # Anti-windup: an axis whose torque is clipped keeps its integrator (ArduCopter's
        # AC_PID stops integrating while the motors report a limit).  Integrating through the
        # clip winds the integrator far past any torque the rotors can give, and unwinding it
        # drives a growing pitch oscillation on the heavy, arm-out grabber.
        self.i_rate = (irx if tx == tx_raw else self.i_rate[0], iry if ty == ty_raw else self.i_rate[1])
        tz = _clip(J[2] * ap.rate_yaw_p * (wz_d - omega[2]), 0.8 * tm[2])
        return self._mix(thrust, tx, ty, tz)

    def _mix(self, T: float, tx: float, ty: float, tz: float) -> tuple[float, float, float, float]:
        (a0, b0, c0, d0), (a1, b1, c1, d1), (a2, b2, c2, d2), (a3, b3, c3, d3) = self.M
        tmax = self.t_max
        f0 = a0 * T + b0 * tx + c0 * ty + d0 * tz
        f1 = a1 * T + b1 * tx + c1 * ty + d1 * tz
        f2 = a2 * T + b2 * tx + c2 * ty + d2 * tz
        f3 = a3 * T + b3 * tx + c3 * ty + d3 * tz
        # Keep attitude authority at saturation: shift the collective before clipping, and give
        # up yaw first (as ArduCopter's motor mixer does).
        hi = max(f0, f1, f2, f3)
        if hi > tmax:
            shift = min(hi - tmax, max(0.0, min(f0, f1, f2, f3)))
            f0, f1, f2, f3 = f0 - shift, f1 - shift, f2 - shift, f3 - shift
        return (_clamp(f0, 0.0, tmax), _clamp(f1, 0.0, tmax), _clamp(f2, 0.0, tmax),
                _clamp(f3, 0.0, tmax))


def _clamp(x: float, lo: float, hi: float) -> float:
    """``min(hi, max(lo, x))`` with the builtins' exact results, NaN included (it gives lo)."""
    x = x if x > lo else lo  # noqa: FURB136 -- the point: no builtin call
    return x if x < hi else hi  # noqa: FURB136


def _clip(x: float, lim: float) -> float:
    return lim if x > lim else -lim if x < -lim else x


def _sqrt_controller(error: float, p: float, accel_max: float) -> float:
    """ArduPilot's sqrt_controller: P near zero, and beyond the point where P would ask for
    more than ``accel_max`` to stop in time, the rate that decelerates at exactly accel_max."""
    linear = accel_max / (p * p)
    if abs(error) <= linear:
        return p * error
    rate = math.sqrt(2.0 * accel_max * (abs(error) - 0.5 * linear))
    return rate if error > 0 else -rate
