# cython: language_level=3, boundscheck=False, wraparound=False, cdivision=True
"""The multirotor cascade compiled: one vehicle's controller from a target to four rotor thrusts.

position -> velocity (P, ``PSC_POSXY_P``/``PSC_POSZ_P``) -> acceleration (shaped velocity target
with acceleration feed-forward plus PID, ``PSC_VELXY_*``/``PSC_VELZ_*``, as AC_PosControl) ->
thrust vector and attitude (tilt limited to ``max_tilt``) -> body rates (geometric attitude error,
Lee et al. 2010) -> torques (rate P-D) -> rotor thrusts (X-quad mixer).

Why Cython: four of these run every 10 ms of simulated time, and in Python they cost about as
much as MuJoCo's physics; no library offers an ArduCopter-like cascade to call instead.  The
arithmetic is written in the same order as Python would evaluate it and compiled without FMA
contraction (see setup.py), and ``hypot`` is Python's own (glibc's differs in the last bit for
about one input in 600), so a run gives the same trajectory to the bit as the Python original.
"""

from libc.math cimport cos, fabs, sin, sqrt
import math

_py_hypot = math.hypot

cdef double G = 9.81
# ArduCopter's update_throttle_mix thresholds: a lean request over 15 deg or an attitude error
# over 30 deg is flight that needs its attitude authority.
cdef double _LEAN_REQUEST_COS = cos(15.0 * 3.141592653589793 / 180.0)
cdef double _ANGLE_ERROR_COS = cos(30.0 * 3.141592653589793 / 180.0)


cdef inline double _clamp(double x, double lo, double hi) noexcept:
    """``min(hi, max(lo, x))`` with the builtins' results, NaN included (it gives lo)."""
    x = x if x > lo else lo
    return x if x < hi else hi


cdef inline double _clip(double x, double lim) noexcept:
    return lim if x > lim else (-lim if x < -lim else x)


cdef inline double _min(double a, double b) noexcept:
    """Python's ``min(a, b)``: the first argument unless the second is smaller."""
    return b if b < a else a


cdef inline double _max(double a, double b) noexcept:
    return b if b > a else a


cdef inline double _hypot(double x, double y):
    return _py_hypot(x, y)


cdef double _sqrt_controller(double error, double p, double accel_max) noexcept:
    """ArduPilot's sqrt_controller: P near zero, and beyond the point where P would ask for
    more than ``accel_max`` to stop in time, the rate that decelerates at exactly accel_max."""
    cdef double linear = accel_max / (p * p)
    cdef double rate
    if fabs(error) <= linear:
        return p * error
    rate = sqrt(2.0 * accel_max * (fabs(error) - 0.5 * linear))
    return rate if error > 0 else -rate


cdef class Cascade:
    """The cascade's gains, limits and memory; :meth:`update` runs one tick.

    Built by :class:`aircatch.control.multirotor.MultirotorController`, which turns the configs
    into the numbers passed here.
    """

    cdef double dt, mass, t_max, tan_tilt, yaw_rate_max
    cdef double Jx, Jy, Jz, tmx, tmy, tmz, amx, amy, amz
    cdef double M[4][4]
    # gains and limits (AutopilotConfig)
    cdef double pos_xy_p, pos_z_p, max_xy, max_z, accel_xy, jerk_xy, accel_z
    cdef double vxy_p, vxy_i, vxy_d, vxy_imax, vz_p, vz_i
    cdef double angle_p, yaw_p, rate_p, rate_i, rate_d, rate_imax, rate_yaw_p, yaw_headroom, mix_min, mix_max
    # memory
    cdef double ix, iy, iz, pex, pey, vsx, vsy, asx, asy, vzs, prx, pry, irx, iry
    cdef bint shaped

    def __init__(self, double dt, double mass, double t_max, double tan_tilt, double yaw_rate_max,
                 tuple J, tuple tau_max, tuple alpha_max, tuple M, dict gains):
        cdef int i, j
        self.dt, self.mass, self.t_max = dt, mass, t_max
        self.tan_tilt, self.yaw_rate_max = tan_tilt, yaw_rate_max
        self.Jx, self.Jy, self.Jz = J
        self.tmx, self.tmy, self.tmz = tau_max
        self.amx, self.amy, self.amz = alpha_max
        for i in range(4):
            for j in range(4):
                self.M[i][j] = M[i][j]
        self.pos_xy_p, self.pos_z_p = gains["pos_xy_p"], gains["pos_z_p"]
        self.max_xy, self.max_z = gains["max_speed_xy_mps"], gains["max_speed_z_mps"]
        self.accel_xy, self.jerk_xy = gains["accel_xy_max_mps2"], gains["jerk_xy_max_mps3"]
        self.accel_z = gains["accel_z_max_mps2"]
        self.vxy_p, self.vxy_i, self.vxy_d = gains["vel_xy_p"], gains["vel_xy_i"], gains["vel_xy_d"]
        self.vxy_imax = gains["vel_xy_imax_mps2"]
        self.vz_p, self.vz_i = gains["vel_z_p"], gains["vel_z_i"]
        self.angle_p, self.yaw_p = gains["angle_p"], gains["yaw_p"]
        self.rate_p, self.rate_i, self.rate_d = gains["rate_rp_p"], gains["rate_rp_i"], gains["rate_rp_d"]
        self.rate_imax, self.rate_yaw_p = gains["rate_rp_imax"], gains["rate_yaw_p"]
        self.yaw_headroom = gains["yaw_headroom"]
        self.mix_min, self.mix_max = gains["throttle_mix_min"], gains["throttle_mix_max"]
        self.reset()

    def reset(self):
        self.ix = self.iy = self.iz = 0.0
        self.pex = self.pey = 0.0
        self.vsx = self.vsy = self.asx = self.asy = self.vzs = 0.0
        self.prx = self.pry = self.irx = self.iry = 0.0
        self.shaped = False

    @property
    def i_rate(self) -> tuple[float, float]:
        """The roll and pitch rate integrators (rad/s^2)."""
        return (self.irx, self.iry)

    @property
    def i_xy(self) -> tuple[float, float]:
        """The horizontal velocity integrators (m/s^2, world)."""
        return (self.ix, self.iy)

    def update(self, target, p, v, R, omega):
        """Rotor thrusts (N) for this tick.

        ``target`` is a ControlTarget; ``p``, ``v`` world position (m) and velocity (m/s) as
        3-sequences, ``R`` R_WB as a row-major 9-sequence, ``omega`` body rates (rad/s).
        """
        cdef double px = p[0], py = p[1], pz = p[2]
        cdef double v0 = v[0], v1 = v[1], v2 = v[2]
        cdef double R0 = R[0], R1 = R[1], R2 = R[2], R3 = R[3], R4 = R[4], R5 = R[5]
        cdef double R6 = R[6], R7 = R[7], R8 = R[8]
        cdef double w0 = omega[0], w1 = omega[1], w2 = omega[2]
        cdef double dt = self.dt
        cdef double vx_t, vy_t, vz_t, ex, ey, e, sp, yaw, yaw_rate_ff
        v_W = target.v_W
        p_W = target.p_W
        yaw = target.yaw
        yaw_rate_ff = target.yaw_rate_ff

        # Velocity target: the set-point plus the position loop.
        vx_t, vy_t, vz_t = v_W[0], v_W[1], v_W[2]
        if p_W is not None:
            # AC_PosControl's sqrt controller: P near the target, and far from it the speed from
            # which the vehicle can still stop there.  A plain P term asks for top speed until a
            # few metres out, and the acceleration-limited velocity shaping then overshoots the
            # point by many metres.  Braking at 0.4 of the acceleration limit leaves room for the
            # jerk ramp (PSC_JERK_XY) to build up the deceleration.
            ex, ey = <double>p_W[0] - px, <double>p_W[1] - py
            e = _hypot(ex, ey)
            if e > 1e-9:
                sp = _sqrt_controller(e, self.pos_xy_p, 0.4 * self.accel_xy)
                vx_t += sp * ex / e
                vy_t += sp * ey / e
            vz_t += self.pos_z_p * (<double>p_W[2] - pz)
        sp = _hypot(vx_t, vy_t)
        if sp > self.max_xy:
            vx_t, vy_t = vx_t * self.max_xy / sp, vy_t * self.max_xy / sp
        vz_t = _clamp(vz_t, -self.max_z, self.max_z)

        # Shape the horizontal velocity target with acceleration and jerk limits (as
        # AC_PosControl's shape_vel_accel): a step command becomes an S-curve whose acceleration
        # is fed forward, so the vehicle neither kicks nor overshoots when the ramp ends.
        if not self.shaped:
            self.shaped = True
            self.vsx, self.vsy, self.vzs = v0, v1, v2
        cdef double ex_s = vx_t - self.vsx, ey_s = vy_t - self.vsy
        cdef double e_s = sqrt(ex_s * ex_s + ey_s * ey_s)
        cdef double a_max = self.accel_xy, j_max = self.jerk_xy
        cdef double a_mag, adx, ady, jx, jy, jn, jstep, asx, asy, dvx, dvy
        if e_s > 1e-9:
            # sqrt controller: the largest acceleration that can still be ramped down in time.
            a_mag = _min(_min(a_max, sqrt(2.0 * j_max * e_s)), e_s / dt)
            adx, ady = ex_s / e_s * a_mag, ey_s / e_s * a_mag
        else:
            adx = ady = 0.0
        asx, asy = self.asx, self.asy
        jx, jy = adx - asx, ady - asy
        jn = sqrt(jx * jx + jy * jy)
        jstep = j_max * dt
        if jn > jstep:
            jx, jy = jx * jstep / jn, jy * jstep / jn
        asx, asy = asx + jx, asy + jy
        self.asx, self.asy = asx, asy
        self.vsx += asx * dt
        self.vsy += asy * dt
        dvx, dvy = asx * dt, asy * dt

        # Vertical: the target ramps at the vertical acceleration limit.
        cdef double az_ff = _clamp((vz_t - self.vzs) / dt, -self.accel_z, self.accel_z)
        self.vzs += az_ff * dt

        # Velocity PID -> acceleration (m/s^2), world frame, with the shaped targets'
        # derivatives as feed-forward.
        cdef double ez, imax, ix, iy, pex, pey, kd, ax, ay, az
        ex, ey, ez = self.vsx - v0, self.vsy - v1, self.vzs - v2
        imax = self.vxy_imax
        ix = _clamp(self.ix + self.vxy_i * ex * dt, -imax, imax)
        iy = _clamp(self.iy + self.vxy_i * ey * dt, -imax, imax)
        self.iz = _clamp(self.iz + self.vz_i * ez * dt, -4.0, 4.0)
        pex, pey = self.pex, self.pey
        self.pex, self.pey = ex, ey
        kd = self.vxy_d / dt
        ax = dvx / dt + self.vxy_p * ex + ix + kd * (ex - pex)
        ay = dvy / dt + self.vxy_p * ey + iy + kd * (ey - pey)
        az = az_ff + self.vz_p * ez + self.iz

        # Thrust direction b3 along a + g e_z, horizontal part limited by the tilt limit.
        cdef double fz = _max(0.2 * G, az + G)
        cdef double ah = sqrt(ax * ax + ay * ay)
        cdef double ah_max = _min(self.accel_xy * 1.5, fz * self.tan_tilt)
        if ah > ah_max:
            ax, ay = ax * ah_max / ah, ay * ah_max / ah
        else:
            # Anti-windup: the integrator only moves while the demand is not tilt-limited.
            self.ix, self.iy = ix, iy
        cdef double fn = sqrt(ax * ax + ay * ay + fz * fz)
        cdef double b3x = ax / fn, b3y = ay / fn, b3z = fz / fn
        # b2 = b3 x (cos yaw, sin yaw, 0) normalised, b1 = b2 x b3 (Lee et al. 2010).
        cdef double cy = cos(yaw), sy = sin(yaw)
        cdef double b2x = -b3z * sy, b2y = b3z * cy, b2z = b3x * sy - b3y * cy
        cdef double n2 = sqrt(b2x * b2x + b2y * b2y + b2z * b2z)
        b2x, b2y, b2z = b2x / n2, b2y / n2, b2z / n2
        cdef double b1x = b2y * b3z - b2z * b3y, b1y = b2z * b3x - b2x * b3z
        cdef double b1z = b2x * b3y - b2y * b3x
        # Collective thrust: the demanded force along the current body z.
        cdef double thrust = self.mass * fn * _max(0.0, b3x * R2 + b3y * R5 + b3z * R8)

        # Attitude error e_R = 1/2 vee(Rd^T R - R^T Rd), Rd = [b1 b2 b3] as columns.
        # (Rd^T R)_ij = b_i . R[:, j]
        cdef double e01 = b1x * R1 + b1y * R4 + b1z * R7
        cdef double e02 = b1x * R2 + b1y * R5 + b1z * R8
        cdef double e10 = b2x * R0 + b2y * R3 + b2z * R6
        cdef double e12 = b2x * R2 + b2y * R5 + b2z * R8
        cdef double e20 = b3x * R0 + b3y * R3 + b3z * R6
        cdef double e21 = b3x * R1 + b3y * R4 + b3z * R7
        cdef double wx_d = _sqrt_controller(-0.5 * (e21 - e12), self.angle_p, self.amx)
        cdef double wy_d = _sqrt_controller(-0.5 * (e02 - e20), self.angle_p, self.amy)
        cdef double wmax = self.yaw_rate_max
        cdef double wz_d = _clamp(_sqrt_controller(-0.5 * (e10 - e01), self.yaw_p, self.amz) + yaw_rate_ff,
                                  -wmax, wmax)

        # Rate loop: angular acceleration demand alpha = kp e + kd de/dt, torque = J alpha, so
        # the gains are independent of the airframe's inertia.
        cdef double erx = wx_d - w0, ery = wy_d - w1
        cdef double prx = self.prx, pry = self.pry
        self.prx, self.pry = erx, ery
        cdef double kdr = self.rate_d / dt
        # The integrator holds the torque of a centre of mass off the rotor plane's centre (the
        # grabber's arm), as ArduCopter's ATC_RAT_*_I does.
        cdef double lim = self.rate_imax
        cdef double irx = _clamp(self.irx + self.rate_i * erx * dt, -lim, lim)
        cdef double iry = _clamp(self.iry + self.rate_i * ery * dt, -lim, lim)
        cdef double tx_raw = self.Jx * (self.rate_p * erx + irx + kdr * (erx - prx))
        cdef double ty_raw = self.Jy * (self.rate_p * ery + iry + kdr * (ery - pry))
        cdef double tx = _clip(tx_raw, 0.8 * self.tmx), ty = _clip(ty_raw, 0.8 * self.tmy)
        # Anti-windup: an axis whose torque is clipped keeps its integrator (ArduCopter's
        # AC_PID stops integrating while the motors report a limit).  Integrating through the
        # clip winds the integrator far past any torque the rotors can give, and unwinding it
        # drives a growing pitch oscillation on the heavy, arm-out grabber.
        if tx == tx_raw:
            self.irx = irx
        if ty == ty_raw:
            self.iry = iry
        cdef double tz = _clip(self.Jz * self.rate_yaw_p * (wz_d - w2), 0.8 * self.tmz)
        # ArduCopter's update_throttle_mix: attitude before the collective, except in a calm
        # descent, where the collective must be free to fall (a landed vehicle fighting the
        # ground with its torques would never see its throttle at the lower limit).  Landing,
        # a lean request does not count: tipped on the ball in its basket, the grabber's
        # position loop asks for a lean it cannot have, and with the collective held up the
        # land detector never fired (moving 199 rolled over after 3 s on the ground).
        cdef bint calm_descent = (vz_t < 0.0 and (target.landing or b3z > _LEAN_REQUEST_COS)
                                  and b3x * R2 + b3y * R5 + b3z * R8 > _ANGLE_ERROR_COS)
        return self.mix(thrust, tx, ty, tz, self.mix_min if calm_descent else self.mix_max)

    cpdef tuple mix(self, double T, double tx, double ty, double tz, double throttle_mix):
        """Rotor thrusts (N) for a collective and body torques, with ArduCopter's priorities at
        saturation (AP_MotorsMatrix::output_armed_stabilizing): roll and pitch first, yaw only
        in the room they leave a motor at half throttle (at least ``yaw_headroom`` of it), the
        collective last, raised for them at most the share ``throttle_mix`` of the way to
        hover (ATC_THR_MIX_*).  A plain inverse clipped per rotor instead lets a hard yaw reversal
        drive two rotors to zero and lose the tilt (decoys trial 14: 73 deg, onto the pole)."""
        cdef double tmax = self.t_max
        cdef double r[4]
        cdef double y[4]
        cdef double f[4]
        cdef int i
        # The X layout splits the collective equally (mixer_matrix's first column).
        cdef double c = self.M[0][0] * T
        cdef double yaw_scale = 1.0, room, lo, hi, scale = 1.0
        cdef double c_max = _max(c, c * (1.0 - throttle_mix) + throttle_mix * self.M[0][0] * self.mass * G)
        cdef double best = _min(0.5 * tmax, c_max)
        for i in range(4):
            r[i] = self.M[i][1] * tx + self.M[i][2] * ty
            y[i] = self.M[i][3] * tz
        # The X layout gives every rotor the same share of the yaw torque, so one share of the
        # demand that fits each rotor's room decides it.
        if y[0] != 0.0:
            for i in range(4):
                room = tmax - (best + r[i]) if y[i] > 0.0 else best + r[i]
                yaw_scale = _min(yaw_scale, _max(room, 0.0) / fabs(y[i]))
            yaw_scale = _min(1.0, _max(yaw_scale, self.yaw_headroom * tmax / fabs(y[0])))
        lo = r[0] + yaw_scale * y[0]
        hi = lo
        for i in range(4):
            f[i] = r[i] + yaw_scale * y[i]
            lo = _min(lo, f[i])
            hi = _max(hi, f[i])
        if hi - lo > tmax:
            scale = tmax / (hi - lo)
        if c_max + scale * lo < 0.0:
            scale = -c_max / lo
        c = _clamp(c, -scale * lo, tmax - scale * hi)
        return (_clamp(c + scale * f[0], 0.0, tmax), _clamp(c + scale * f[1], 0.0, tmax),
                _clamp(c + scale * f[2], 0.0, tmax), _clamp(c + scale * f[3], 0.0, tmax))
