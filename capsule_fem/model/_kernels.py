"""Compiled node-motion kernels (private to :mod:`capsule_fem.model`): the shortest edge
and the removal of the volume flux from a velocity field.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from capsule_fem.mesh.primitives import triangle_cross


@njit(cache=True)
def remove_volume_flux(x, tri, v, a, out):
    """out = v - delta a/|a| with a (N, 3) (scratch, filled) the nodal area vectors and
    delta = sum_i a_i . v_i / sum_i |a_i|, so that sum_i a_i . out_i = 0."""
    n = x.shape[0]
    for i in range(n):
        a[i, 0] = 0.0
        a[i, 1] = 0.0
        a[i, 2] = 0.0
    for t in range(tri.shape[0]):
        i0 = tri[t, 0]
        i1 = tri[t, 1]
        i2 = tri[t, 2]
        cx, cy, cz = triangle_cross(x, i0, i1, i2)
        cx /= 6.0
        cy /= 6.0
        cz /= 6.0
        for k in range(3):
            j = tri[t, k]
            a[j, 0] += cx
            a[j, 1] += cy
            a[j, 2] += cz
    flux = 0.0
    total = 0.0
    for i in range(n):
        flux += a[i, 0] * v[i, 0] + a[i, 1] * v[i, 1] + a[i, 2] * v[i, 2]
        total += math.sqrt(a[i, 0] * a[i, 0] + a[i, 1] * a[i, 1] + a[i, 2] * a[i, 2])
    delta = flux / total
    for i in range(n):
        s = delta / math.sqrt(a[i, 0] * a[i, 0] + a[i, 1] * a[i, 1] + a[i, 2] * a[i, 2])
        out[i, 0] = v[i, 0] - s * a[i, 0]
        out[i, 1] = v[i, 1] - s * a[i, 1]
        out[i, 2] = v[i, 2] - s * a[i, 2]


@njit(cache=True)
def shortest_edge(x, edges):
    """min over the edge list (E, 2) of |x_b - x_a|."""
    best = np.inf
    for e in range(edges.shape[0]):
        a = edges[e, 0]
        b = edges[e, 1]
        dx = x[b, 0] - x[a, 0]
        dy = x[b, 1] - x[a, 1]
        dz = x[b, 2] - x[a, 2]
        d = dx * dx + dy * dy + dz * dz
        if d < best:
            best = d
    return math.sqrt(best)
