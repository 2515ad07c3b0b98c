"""Compiled kernels of the analysis (private to :mod:`capsule_fem.post`): the one-pass sums
of the particle stress, and the four shape columns of a diagnostics record.
"""
from __future__ import annotations

import numpy as np
from numba import njit

from capsule_fem.mesh.primitives import solid_second_moment, solid_volume_and_first_moment, triangle_cross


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


@njit(cache=True)
def shape_columns(x, tri, degenerate_tol, in_plane_tol, out):
    """out (4,) = theta_deg, phi_deg, taylor_deformation, inclination_deg of the equivalent
    ellipsoid: the arithmetic of shape.shape_measures' numpy path (gyration tensor, its
    eigen-decomposition by LAPACK's eigh, the axis and angle conventions of shape.py) in one
    compiled call, so that a diagnostics record does not pay ~20 numpy calls for four numbers.
    NaN where shape.py reports NaN (a degenerate long axis or in-plane ellipse)."""
    m1 = np.empty(3)
    vol = solid_volume_and_first_moment(x, tri, m1)
    o = m1 / vol
    m = np.empty((3, 3))
    solid_second_moment(x, tri, o, m)
    g = m / vol
    # numpy's eigh reads the lower triangle; the tensor's sums leave it symmetric only to
    # round-off, so both triangles get the lower one's values
    for i in range(3):
        for j in range(i + 1, 3):
            g[i, j] = g[j, i]
    w, v = np.linalg.eigh(g)                   # ascending, as numpy's
    w0, w1, w2 = w[2], w[1], w[0]              # largest first (shape._principal)
    if not (w0 - w1) / w0 > degenerate_tol:
        out[0] = np.nan
        out[1] = np.nan
    else:
        p = np.empty(3)
        for k in range(3):
            p[k] = v[k, 2]
        # shape.canonical_axis, twice: shape._axis_of applies it, then shape.axis_angles
        for _ in range(2):
            p = p / np.sqrt(p[0] * p[0] + p[1] * p[1] + p[2] * p[2])
            if abs(p[2]) > in_plane_tol:
                if not p[2] > 0:
                    p = -p
            elif p[1] != 0.0:
                if not p[1] > 0:
                    p = -p
            elif not p[0] >= 0:
                p = -p
        out[0] = np.degrees(np.arctan2(np.hypot(p[0], p[1]), p[2]))
        phi = np.degrees(np.arctan2(p[0], p[1]))
        if phi <= -180.0:
            phi += 360.0
        out[1] = phi
    s0 = np.sqrt(5.0 * max(w0, 0.0))
    s2 = np.sqrt(5.0 * max(w2, 0.0))
    out[2] = (s0 - s2) / (s0 + s2)
    a = np.empty((2, 2))                       # the x-y block of 5 g (the projected profile)
    for i in range(2):
        for j in range(2):
            a[i, j] = 5.0 * g[i, j]
    wa, va = np.linalg.eigh(a)
    major = np.sqrt(wa[1])
    minor = np.sqrt(wa[0])
    if not (major - minor) > degenerate_tol * major:
        out[3] = np.nan
    else:
        ang = np.degrees(np.arctan2(va[1, 1], va[0, 1]))
        if ang > 90.0:
            ang -= 180.0
        elif ang <= -90.0:
            ang += 180.0
        out[3] = ang
