"""Numba geometry of flat triangles: the one-triangle helpers shared by the membrane,
boundary-integral and step kernels (inlined, ``inline="always"``, so it costs what the
hand-written lines it replaces cost), and the compiled surface sums behind
``geometry.enclosed_volume`` / ``volume_centroid`` / ``second_moment`` / ``surface_area``
and ``analysis.particle_stress`` (plain arrays in; no meshes objects).
"""
import numpy as np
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


@njit(cache=True, inline="always")
def triangle_edges(x, ia, ib, ic):
    """The edge vectors x[ib] - x[ia], x[ic] - x[ia], x[ic] - x[ib] of the triangle
    (ia, ib, ic), as a tuple of 9 floats."""
    return (x[ib, 0] - x[ia, 0], x[ib, 1] - x[ia, 1], x[ib, 2] - x[ia, 2],
            x[ic, 0] - x[ia, 0], x[ic, 1] - x[ia, 1], x[ic, 2] - x[ia, 2],
            x[ic, 0] - x[ib, 0], x[ic, 1] - x[ib, 1], x[ic, 2] - x[ib, 2])


# ---------------------------------------------------------------------------------------
# moments of the enclosed solid: sums over the tetrahedra (o, x0, x1, x2) of an outward
# surface, one compiled pass each (the numpy forms are dominated by small-array overhead
# in the per-record diagnostics; docs/reports/performance.md)
# ---------------------------------------------------------------------------------------
@njit(cache=True)
def solid_volume_and_first_moment(x, tri, m1):
    """Returns V = sum_t x0 . (x1 x x2) / 6 and fills m1 (3,) = Int_V x dV
    (sum_t v_t (x0 + x1 + x2) / 4)."""
    vol = 0.0
    m1[0] = 0.0; m1[1] = 0.0; m1[2] = 0.0
    for t in range(tri.shape[0]):
        a, b, c = tri[t, 0], tri[t, 1], tri[t, 2]
        v = (x[a, 0] * (x[b, 1] * x[c, 2] - x[b, 2] * x[c, 1])
             + x[a, 1] * (x[b, 2] * x[c, 0] - x[b, 0] * x[c, 2])
             + x[a, 2] * (x[b, 0] * x[c, 1] - x[b, 1] * x[c, 0])) / 6.0
        vol += v
        for k in range(3):
            m1[k] += v * (x[a, k] + x[b, k] + x[c, k]) / 4.0
    return vol


@njit(cache=True)
def solid_second_moment(x, tri, o, m):
    """Fills m (3, 3) = Int_V (x - o)(x - o)^T dV: per tetrahedron (o, x0, x1, x2) with
    relative vertices v_k, V_t/20 [sum_k v_k v_k^T + (sum_k v_k)(sum_k v_k)^T]."""
    for p in range(3):
        for q in range(3):
            m[p, q] = 0.0
    for t in range(tri.shape[0]):
        a, b, c = tri[t, 0], tri[t, 1], tri[t, 2]
        a0 = x[a, 0] - o[0]; a1 = x[a, 1] - o[1]; a2 = x[a, 2] - o[2]
        b0 = x[b, 0] - o[0]; b1 = x[b, 1] - o[1]; b2 = x[b, 2] - o[2]
        c0 = x[c, 0] - o[0]; c1 = x[c, 1] - o[1]; c2 = x[c, 2] - o[2]
        v = (a0 * (b1 * c2 - b2 * c1) + a1 * (b2 * c0 - b0 * c2) + a2 * (b0 * c1 - b1 * c0)) / 6.0
        ra = (a0, a1, a2); rb = (b0, b1, b2); rc = (c0, c1, c2)
        for p in range(3):
            sp = ra[p] + rb[p] + rc[p]
            for q in range(p, 3):
                sq = ra[q] + rb[q] + rc[q]
                m[p, q] += v * (ra[p] * ra[q] + rb[p] * rb[q] + rc[p] * rc[q] + sp * sq) / 20.0
    for p in range(3):
        for q in range(p):
            m[p, q] = m[q, p]


@njit(cache=True)
def total_area(x, tri):
    """sum_t |(x1 - x0) x (x2 - x0)| / 2: the area of the polyhedral surface."""
    s = 0.0
    for t in range(tri.shape[0]):
        c0, c1, c2 = triangle_cross(x, tri[t, 0], tri[t, 1], tri[t, 2])
        s += np.sqrt(c0 * c0 + c1 * c1 + c2 * c2)
    return 0.5 * s
