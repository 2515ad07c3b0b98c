"""Numba helpers on one triangle, shared by the membrane, boundary-integral and step kernels.

Plain arrays in, scalars out; inlined into the callers (``inline="always"``), so they cost
what the hand-written lines they replace cost.
"""
from numba import njit


@njit(cache=True, inline="always")
def triangle_cross(x, i0, i1, i2):
    """(x[i1] - x[i0]) x (x[i2] - x[i0]) as a tuple: twice the area times the unit normal
    (outward for a CCW triangle of an outward-oriented surface)."""
    ux = x[i1, 0] - x[i0, 0]
    uy = x[i1, 1] - x[i0, 1]
    uz = x[i1, 2] - x[i0, 2]
    vx = x[i2, 0] - x[i0, 0]
    vy = x[i2, 1] - x[i0, 1]
    vz = x[i2, 2] - x[i0, 2]
    return uy * vz - uz * vy, uz * vx - ux * vz, ux * vy - uy * vx
