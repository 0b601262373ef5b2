# cython: language_level=3
"""R_WB of a unit quaternion (w, x, y, z) as a row-major 9-array, for the compiled world modules:
the arithmetic of :func:`aircatch.geometry.rotations.quat_to_rows`, in the same order of
operations, so the matrix is the same to the bit."""


cdef inline void quat_rows(double w, double x, double y, double z, double* R) noexcept nogil:
    R[0] = 1 - 2 * (y * y + z * z)
    R[1] = 2 * (x * y - w * z)
    R[2] = 2 * (x * z + w * y)
    R[3] = 2 * (x * y + w * z)
    R[4] = 1 - 2 * (x * x + z * z)
    R[5] = 2 * (y * z - w * x)
    R[6] = 2 * (x * z - w * y)
    R[7] = 2 * (y * z + w * x)
    R[8] = 1 - 2 * (x * x + y * y)
