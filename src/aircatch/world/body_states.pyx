# cython: language_level=3, boundscheck=False, wraparound=False
"""The kinematic state of a free body read straight from MuJoCo's qpos and qvel.

Why Cython: every control tick reads the state of each UAV and of the target drone, and in
Python the list conversions and the rotation matrix cost a few microseconds per body, about a
tenth of a period's budget.  R_WB is computed as :func:`aircatch.geometry.rotations.quat_to_rows`
does, in the same order of operations, so it is the same to the bit.
"""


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
        a, b = self.addresses[name]
        cdef double w = self.qpos[a + 3], x = self.qpos[a + 4], y = self.qpos[a + 5], z = self.qpos[a + 6]
        R = (1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
             2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
             2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y))
        return tuple.__new__(self.state_cls, (
            (self.qpos[a], self.qpos[a + 1], self.qpos[a + 2]),
            (self.qvel[b], self.qvel[b + 1], self.qvel[b + 2]),
            (w, x, y, z), R,
            (self.qvel[b + 3], self.qvel[b + 4], self.qvel[b + 5])))
