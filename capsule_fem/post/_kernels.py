"""Compiled kernels of the analysis (private to :mod:`capsule_fem.post`): the one-pass sums
of the particle stress.
"""
from __future__ import annotations

import numpy as np
from numba import njit

from capsule_fem.mesh.primitives import triangle_cross


@njit(cache=True)
def particle_stress_sums(x, tri, df, o, u, lam_minus_1, s):
    """s (3, 3) = Int [df_i (x - o)_j + (lambda - 1)(u_i n_j + u_j n_i)] dS over the flat P1
    surface: the P1 mass matrix A/12 (1 + delta_ab) for df (x - o)^T (exact for two linear
    fields) and A mean(u_a) n^T for the velocity term (see analysis.particle_stress)."""
    for i in range(3):
        for j in range(3):
            s[i, j] = 0.0
    for t in range(tri.shape[0]):
        a, b, c = tri[t, 0], tri[t, 1], tri[t, 2]
        c0, c1, c2 = triangle_cross(x, a, b, c)
        area = 0.5 * np.sqrt(c0 * c0 + c1 * c1 + c2 * c2)
        w = area / 12.0
        for i in range(3):
            fa = df[a, i]; fb = df[b, i]; fc = df[c, i]
            fs = fa + fb + fc
            for j in range(3):
                xa = x[a, j] - o[j]; xb = x[b, j] - o[j]; xc = x[c, j] - o[j]
                s[i, j] += w * (fa * xa + fb * xb + fc * xc + fs * (xa + xb + xc))
        if lam_minus_1 != 0.0:
            # A n = c / 2; mean velocity of the corners
            an = (0.5 * c0, 0.5 * c1, 0.5 * c2)
            for i in range(3):
                um = (u[a, i] + u[b, i] + u[c, i]) / 3.0
                for j in range(3):
                    s[i, j] += lam_minus_1 * um * an[j]
                    s[j, i] += lam_minus_1 * um * an[j]
