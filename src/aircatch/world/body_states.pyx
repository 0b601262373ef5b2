# cython: language_level=3, boundscheck=False, wraparound=False
"""The kinematic state of a free body read straight from MuJoCo's qpos and qvel.

Why Cython: every control tick reads the state of each UAV and of the target drone, and in
Python the list conversions and the rotation matrix cost a few microseconds per body, about a
tenth of a period's budget.  R_WB comes from :mod:`aircatch.world.rotation_rows`, the same to
the bit as :func:`aircatch.geometry.rotations.quat_to_rows`.
"""

from aircatch.world.rotation_rows cimport quat_rows


cdef class FreeBodyStates:
    """Reads :class:`aircatch.world.world.BodyState` (given as ``state_cls``) of named free
    bodies; ``addresses`` maps each name to its free joint's (qpos, qvel) addresses."""

    cdef double[::1] qpos, qvel
    cdef dict addresses
    cdef object state_cls

    def __init__(self, double[::1] qpos, double[::1] qvel, dict addresses, state_cls):
        self.qpos, self.qvel, self.addresses, self.state_cls = qpos, qvel, addresses, state_cls

    def __contains__(self, name) -> bool:
        return name in self.addresses

    def read(self, name):
        """The named body's state; KeyError if there is no such free body."""
        cdef int a, b
        cdef double R[9]
        a, b = self.addresses[name]
        quat_rows(self.qpos[a + 3], self.qpos[a + 4], self.qpos[a + 5], self.qpos[a + 6], R)
        return tuple.__new__(self.state_cls, (
            (self.qpos[a], self.qpos[a + 1], self.qpos[a + 2]),
            (self.qvel[b], self.qvel[b + 1], self.qvel[b + 2]),
            (self.qpos[a + 3], self.qpos[a + 4], self.qpos[a + 5], self.qpos[a + 6]),
            (R[0], R[1], R[2], R[3], R[4], R[5], R[6], R[7], R[8]),
            (self.qvel[b + 3], self.qvel[b + 4], self.qvel[b + 5])))
