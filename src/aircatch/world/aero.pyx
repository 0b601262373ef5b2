# cython: language_level=3, boundscheck=False, wraparound=False, cdivision=True
"""Aerodynamic drag of the bodies of the world, from their velocity relative to the air.

MuJoCo's own fluid model takes one uniform wind for the whole scene; each body here sees its own
turbulence stream, so drag is computed here and applied as an external force:

- airframes: quadratic drag with per-axis coefficients ``c`` = 1/2 rho Cd A in the body frame,
  F_B = -c |v_B| v_B, turned back to the world;
- the ball: a sphere, F = -1/2 rho Cd (pi D^2 / 4) |v| v;
- the rod: a cylinder in cross-flow, only the velocity normal to its axis counts,
  F = -1/2 rho Cd D L |v_n| v_n.

Why Cython: the loads are read from MuJoCo's state and written back for five bodies 25 times a
simulated second, and the Python glue cost more than the physics of a control period.  Squares
go through libm's ``pow`` (the module is built with ``-fno-builtin``, so the compiler keeps the
call) because that is what Python's ``x ** 2`` does, and it differs from ``x * x`` in the last bit
for about one input in a thousand: a run keeps the trajectory of the Python original to the bit.
"""

from libc.math cimport fabs, pow, sqrt

from aircatch.world.rotation_rows cimport quat_rows

import math

_py_hypot = math.hypot

RHO_AIR = 1.225  # kg/m^3, ISA sea level


def sphere_drag_constant(double cd, double diameter) -> float:
    """1/2 rho Cd A of a sphere (N s^2/m^2)."""
    return 0.5 * RHO_AIR * cd * math.pi * diameter * diameter / 4


def rod_drag_constant(double cd, double diameter, double length) -> float:
    """1/2 rho Cd D L of a cylinder in cross-flow (N s^2/m^2)."""
    return 0.5 * RHO_AIR * cd * diameter * length


cdef class AirLoads:
    """Drag of the airframes, the ball and the rod, read from and written to MuJoCo's arrays
    (which never move for the life of an MjData).

    Parameters
    ----------
    qpos, qvel : MjData.qpos and MjData.qvel.
    xmat : MjData.xmat (nbody, 9); drag : (nbody, 6) forces written here (the first three
        columns of the bodies below).
    frame_qadr, frame_vadr, frame_body : per airframe, its free joint's qpos and qvel addresses
        and its body id; frame_coeff : (n, 3) per-axis drag coefficients (N s^2/m^2).
    ball_vadr, ball_body, ball_k : the ball's free joint's qvel address, its body and
        :func:`sphere_drag_constant`.
    rod_body, rod_k : the rod's body and :func:`rod_drag_constant`.
    """

    cdef double[::1] qpos, qvel
    cdef double[:, ::1] xmat, drag, frame_coeff
    cdef int[::1] frame_qadr, frame_vadr, frame_body
    cdef int ball_vadr, ball_body, rod_body
    cdef double ball_k, rod_k

    def __init__(self, double[::1] qpos, double[::1] qvel, double[:, ::1] xmat, double[:, ::1] drag,
                 int[::1] frame_qadr, int[::1] frame_vadr, int[::1] frame_body,
                 double[:, ::1] frame_coeff, int ball_vadr, int ball_body, double ball_k,
                 int rod_body, double rod_k):
        self.qpos, self.qvel, self.xmat, self.drag = qpos, qvel, xmat, drag
        self.frame_qadr, self.frame_vadr, self.frame_body = frame_qadr, frame_vadr, frame_body
        self.frame_coeff = frame_coeff
        self.ball_vadr, self.ball_body, self.ball_k = ball_vadr, ball_body, ball_k
        self.rod_body, self.rod_k = rod_body, rod_k

    def turbulence_inputs(self, double[::1] mean_W, double[::1] altitude, double[::1] airspeed):
        """Each airframe's height for the turbulence scales (at least 0.5 m) and its speed
        relative to the mean wind, written into ``altitude`` and ``airspeed``."""
        cdef Py_ssize_t i
        cdef int a
        cdef double z
        for i in range(self.frame_qadr.shape[0]):
            z = self.qpos[self.frame_qadr[i] + 2]
            altitude[i] = 0.5 if 0.5 > z else z
            a = self.frame_vadr[i]
            # Python's hypot (as math.dist), which rounds differently from libm's.
            airspeed[i] = _py_hypot(self.qvel[a] - mean_W[0], self.qvel[a + 1] - mean_W[1],
                                    self.qvel[a + 2] - mean_W[2])

    def apply(self, double[:, :] air_W, double[::1] rod_vel):
        """Write the drag forces for the air velocities ``air_W`` (one row per airframe; the
        rod and the ball share the last airframe's, the target's) and the rod's velocity ``rod_vel`` (6,) as
        mj_objectVelocity gives it (angular, then linear, world frame)."""
        cdef Py_ssize_t i, n = self.frame_qadr.shape[0], t = n - 1
        cdef int a, b
        cdef double x, y, z, vx, vy, vz, bx, by, bz, fx, fy, fz, s, along
        cdef double R[9]
        for i in range(n):
            a = self.frame_qadr[i]
            quat_rows(self.qpos[a + 3], self.qpos[a + 4], self.qpos[a + 5], self.qpos[a + 6], R)
            a = self.frame_vadr[i]
            vx, vy, vz = self.qvel[a] - air_W[i, 0], self.qvel[a + 1] - air_W[i, 1], self.qvel[a + 2] - air_W[i, 2]
            # v_B = R^T v_W, F_B = -c |v_B| v_B, F_W = R F_B.
            bx = R[0] * vx + R[3] * vy + R[6] * vz
            by = R[1] * vx + R[4] * vy + R[7] * vz
            bz = R[2] * vx + R[5] * vy + R[8] * vz
            fx = -self.frame_coeff[i, 0] * fabs(bx) * bx
            fy = -self.frame_coeff[i, 1] * fabs(by) * by
            fz = -self.frame_coeff[i, 2] * fabs(bz) * bz
            b = self.frame_body[i]
            self.drag[b, 0] = R[0] * fx + R[1] * fy + R[2] * fz
            self.drag[b, 1] = R[3] * fx + R[4] * fy + R[5] * fz
            self.drag[b, 2] = R[6] * fx + R[7] * fy + R[8] * fz
        a = self.ball_vadr
        vx, vy, vz = self.qvel[a] - air_W[t, 0], self.qvel[a + 1] - air_W[t, 1], self.qvel[a + 2] - air_W[t, 2]
        s = sqrt(pow(vx, 2.0) + pow(vy, 2.0) + pow(vz, 2.0))
        b = self.ball_body
        self.drag[b, 0], self.drag[b, 1], self.drag[b, 2] = -self.ball_k * s * vx, -self.ball_k * s * vy, -self.ball_k * s * vz
        b = self.rod_body
        vx, vy, vz = rod_vel[3] - air_W[t, 0], rod_vel[4] - air_W[t, 1], rod_vel[5] - air_W[t, 2]
        # The rod's axis: the third column of its R_WB.
        x, y, z = self.xmat[b, 2], self.xmat[b, 5], self.xmat[b, 8]
        along = vx * x + vy * y + vz * z
        vx, vy, vz = vx - along * x, vy - along * y, vz - along * z
        s = sqrt(pow(vx, 2.0) + pow(vy, 2.0) + pow(vz, 2.0))
        self.drag[b, 0], self.drag[b, 1], self.drag[b, 2] = -self.rod_k * s * vx, -self.rod_k * s * vy, -self.rod_k * s * vz
