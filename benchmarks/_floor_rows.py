"""The N^2 point-Stokeslet sum reading the nodes as (N, 3) rows: the floor that
docs/reports/performance.md used up to section 9, kept here so that step / floor ratios stay
comparable with those sections.  capsule_fem.stokes._kernels.stokeslet_sum (the floor of today)
computes the same sum from (3, N) columns, which lets the inner loop vectorise."""
import numpy as np
from numba import njit, prange


@njit(cache=True, parallel=True, fastmath=True)
def stokeslet_sum_rows(x, g, out):
    """out_i = sum_{j != i} G(x_j - x_i) . g_j, x and g read as (N, 3) rows."""
    n = x.shape[0]
    for i in prange(n):
        xi0 = x[i, 0]; xi1 = x[i, 1]; xi2 = x[i, 2]
        s0 = 0.0; s1 = 0.0; s2 = 0.0
        for j in range(n):
            r0 = x[j, 0] - xi0; r1 = x[j, 1] - xi1; r2 = x[j, 2] - xi2
            d2 = r0 * r0 + r1 * r1 + r2 * r2
            inv = 1.0 / np.sqrt(d2 + (d2 == 0.0))
            inv = inv * (d2 != 0.0)
            c = (r0 * g[j, 0] + r1 * g[j, 1] + r2 * g[j, 2]) * inv * inv * inv
            s0 += g[j, 0] * inv + r0 * c
            s1 += g[j, 1] * inv + r1 * c
            s2 += g[j, 2] * inv + r2 * c
        out[i, 0] = s0; out[i, 1] = s1; out[i, 2] = s2
