"""Numba kernels of the per-step bookkeeping of the time loop (no meshes objects, no scenes).

Each is the fused, allocation-light counterpart of a numpy expression used once per step:

* :func:`guard_scan` -- the checks of ``dynamics.Guards.check`` (non-finite positions,
  zero-area, flipped and folded triangles, volume, area) in two passes over the triangles;
* :func:`remove_volume_flux` -- ``kinematics.remove_volume_flux`` (nodal area vectors
  a_i = (1/6) sum_t (x1 - x0) x (x2 - x0), delta = sum a.v / sum |a|, v - delta a/|a|);
* :func:`shortest_edge` -- ``Model.shortest_edge`` over a precomputed edge list;
* :func:`ab2_advance` -- the AB2 combination x + dt (b0 v + b1 v_prev) with the oscillation
  guard's velocity change v - v_prev and its two maxima (the same arithmetic as the numpy
  expressions, so the result is bitwise the same).

The numpy versions are dominated by the call overhead of a dozen small array
operations at the paper's mesh size; what each costs is measured by benchmarks/step.py
(docs/reports/performance.md).
Conventions: triangles outward CCW; c_t = (x1 - x0) x (x2 - x0) = 2 A_t n_t.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from capsule_fem.mesh.primitives import triangle_cross

# guard_scan result codes
OK, NON_FINITE, DEGENERATE, FLIPPED, FOLDED = 0, 1, 2, 3, 4


@njit(cache=True)
def guard_scan(x, tri, n_old, have_old, n_new, vn, out):
    """Checks of one step, all arrays preallocated.

    x (N, 3) new node positions; tri (M, 3); n_old (M, 3) unit normals of the previous
    positions (used when ``have_old``); n_new (M, 3) filled with the new unit normals;
    vn (N, 3) scratch (area-weighted vertex normals).  ``out`` (4,) receives
    [code, first offending triangle (or -1), number of offenders, 0]; returns (volume, area).
    The checks run in the order non-finite, degenerate, flipped, folded and stop at the first
    failing kind (as Guards.check raises at the first)."""
    n = x.shape[0]
    m = tri.shape[0]
    out[0] = OK
    out[1] = -1
    out[2] = 0
    out[3] = 0
    for i in range(n):
        if not (math.isfinite(x[i, 0]) and math.isfinite(x[i, 1]) and math.isfinite(x[i, 2])):
            out[0] = NON_FINITE
            return 0.0, 0.0
        vn[i, 0] = 0.0
        vn[i, 1] = 0.0
        vn[i, 2] = 0.0
    vol = 0.0
    area = 0.0
    amin = np.inf
    imin = -1
    nflip = 0
    iflip = -1
    for t in range(m):
        i0 = tri[t, 0]
        i1 = tri[t, 1]
        i2 = tri[t, 2]
        cx, cy, cz = triangle_cross(x, i0, i1, i2)
        two_a = math.sqrt(cx * cx + cy * cy + cz * cz)
        if not (two_a > amin):
            amin = two_a
            imin = t
        vol += x[i0, 0] * cx + x[i0, 1] * cy + x[i0, 2] * cz
        area += two_a
        for k in range(3):
            j = tri[t, k]
            vn[j, 0] += cx
            vn[j, 1] += cy
            vn[j, 2] += cz
        if two_a > 0.0:
            inv = 1.0 / two_a
            n_new[t, 0] = cx * inv
            n_new[t, 1] = cy * inv
            n_new[t, 2] = cz * inv
            if have_old:
                if n_new[t, 0] * n_old[t, 0] + n_new[t, 1] * n_old[t, 1] + n_new[t, 2] * n_old[t, 2] <= 0.0:
                    if nflip == 0:
                        iflip = t
                    nflip += 1
    if not (amin > 0.0):
        out[0] = DEGENERATE
        out[1] = imin
        return vol / 6.0, 0.5 * area
    if nflip > 0:
        out[0] = FLIPPED
        out[1] = iflip
        out[2] = nflip
        return vol / 6.0, 0.5 * area
    for i in range(n):
        s = 1.0 / math.sqrt(vn[i, 0] * vn[i, 0] + vn[i, 1] * vn[i, 1] + vn[i, 2] * vn[i, 2])
        vn[i, 0] *= s
        vn[i, 1] *= s
        vn[i, 2] *= s
    nfold = 0
    ifold = -1
    for t in range(m):
        ax = 0.0
        ay = 0.0
        az = 0.0
        for k in range(3):
            j = tri[t, k]
            ax += vn[j, 0]
            ay += vn[j, 1]
            az += vn[j, 2]
        if n_new[t, 0] * ax + n_new[t, 1] * ay + n_new[t, 2] * az <= 0.0:
            if nfold == 0:
                ifold = t
            nfold += 1
    if nfold > 0:
        out[0] = FOLDED
        out[1] = ifold
        out[2] = nfold
    return vol / 6.0, 0.5 * area


@njit(cache=True)
def ab2_advance(x, v, v_prev, dt, b0, b1, x_new, dv):
    """x_new = x + dt (b0 v + b1 v_prev) and dv = v - v_prev (flat arrays of one length);
    returns (max |dv|, max |v|)."""
    dmax = 0.0
    vmax = 0.0
    for i in range(x.shape[0]):
        x_new[i] = x[i] + dt * (b0 * v[i] + b1 * v_prev[i])
        d = v[i] - v_prev[i]
        dv[i] = d
        dmax = max(dmax, abs(d))
        vmax = max(vmax, abs(v[i]))
    return dmax, vmax
