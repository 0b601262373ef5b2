# cython: language_level=3, boundscheck=False, wraparound=False, cdivision=True
"""The contact gate's per-period test compiled: can any two bounding spheres (or a sphere and a
static plane or sphere) come within reach in the next horizon?

Why Cython: the test runs every control period on every pair of movers, and in Python it cost
about a tenth of a period's budget; the geometry it tests is set up once, in
:mod:`aircatch.world.contact_gate`.
"""

from libc.math cimport sqrt

import numpy as np


cdef class Clearance:
    """Reads each mover's root position and velocity straight from MuJoCo's qpos/qvel (arrays
    that never move for the life of an MjData).

    Parameters
    ----------
    qpos, qvel : MjData.qpos and MjData.qvel.
    qadr, vadr : per mover, the address of its free joint in qpos and qvel.
    reach : per mover, the radius about its root that holds all its collidable geoms (m).
    pairs : (k, 2) movers that may touch each other.
    planes : (k, 4) static planes as normal and offset; plane_movers (k, 2) rows of (plane, mover).
    spheres : (k, 4) static geoms as centre and radius; sphere_movers (k, 2) rows of (sphere, mover).
    horizon : seconds ahead; slack : metres added to every clearance.
    """

    cdef double[::1] qpos, qvel, reach
    cdef int[::1] qadr, vadr
    cdef int[:, ::1] pairs, plane_movers, sphere_movers
    cdef double[:, ::1] planes, spheres
    cdef double horizon, slack
    cdef double[:, ::1] p
    cdef double[::1] r

    def __init__(self, double[::1] qpos, double[::1] qvel, int[::1] qadr, int[::1] vadr,
                 double[::1] reach, int[:, ::1] pairs, double[:, ::1] planes,
                 int[:, ::1] plane_movers, double[:, ::1] spheres, int[:, ::1] sphere_movers,
                 double horizon, double slack):
        self.qpos, self.qvel, self.qadr, self.vadr, self.reach = qpos, qvel, qadr, vadr, reach
        self.pairs, self.planes, self.plane_movers = pairs, planes, plane_movers
        self.spheres, self.sphere_movers = spheres, sphere_movers
        self.horizon, self.slack = horizon, slack
        self.p = np.empty((qadr.shape[0], 3))
        self.r = np.empty(qadr.shape[0])

    def possible(self) -> bool:
        """Could collision detection find a contact at any time in the next horizon?"""
        cdef Py_ssize_t i, j, k, a
        cdef double vx, vy, vz, dx, dy, dz, clear, T = self.horizon, slack = self.slack
        # Each mover's reach plus the distance it can travel in the horizon.
        for i in range(self.qadr.shape[0]):
            a = self.qadr[i]
            self.p[i, 0], self.p[i, 1], self.p[i, 2] = self.qpos[a], self.qpos[a + 1], self.qpos[a + 2]
            a = self.vadr[i]
            vx, vy, vz = self.qvel[a], self.qvel[a + 1], self.qvel[a + 2]
            self.r[i] = self.reach[i] + sqrt(vx * vx + vy * vy + vz * vz) * T
        for k in range(self.pairs.shape[0]):
            i, j = self.pairs[k, 0], self.pairs[k, 1]
            dx, dy, dz = self.p[i, 0] - self.p[j, 0], self.p[i, 1] - self.p[j, 1], self.p[i, 2] - self.p[j, 2]
            clear = self.r[i] + self.r[j] + slack
            if dx * dx + dy * dy + dz * dz <= clear * clear:
                return True
        for k in range(self.plane_movers.shape[0]):
            j, i = self.plane_movers[k, 0], self.plane_movers[k, 1]
            if (self.planes[j, 0] * self.p[i, 0] + self.planes[j, 1] * self.p[i, 1]
                    + self.planes[j, 2] * self.p[i, 2] - self.planes[j, 3] <= self.r[i] + slack):
                return True
        for k in range(self.sphere_movers.shape[0]):
            j, i = self.sphere_movers[k, 0], self.sphere_movers[k, 1]
            dx = self.p[i, 0] - self.spheres[j, 0]
            dy = self.p[i, 1] - self.spheres[j, 1]
            dz = self.p[i, 2] - self.spheres[j, 2]
            clear = self.r[i] + self.spheres[j, 3] + slack
            if dx * dx + dy * dy + dz * dz <= clear * clear:
                return True
        return False
