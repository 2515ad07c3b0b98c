"""Numba kernels of the adjoint double layer (the traction operator of the single layer) on a
flat-triangle P1 surface, as the weighted transpose of the vertex-rule double layer of
``_kernels`` (no knowledge of scenes, flows or solvers).

Notation as in ``_kernels``: nodes x_j, lumped areas w_j, area vectors a_j, and

    K[q](x_i) = sum_{j != i} (q_j - q_i) . T(x_j - x_i) . a_j      (stresslet_matrix)

the singularity-subtracted vertex rule of PV Int (q(x) - q(x_i)) . T(x - x_i) . n(x) dS.
The adjoint here is K' = W^{-1} K^T W (W the nodal weights w_j on each component): with
<p, q>_W = sum_j w_j p_j . q_j it satisfies <p, K' q>_W = <K p, q>_W exactly, so
D' = K' / (4 pi) - I is the W-adjoint of D = K / (4 pi) - I, with the same spectrum.  Row i:

    K'[q](x_i) = sum_{j != i} 6 r [ (r . a_i / w_i)(r . w_j q_j) + (r . a_j)(r . q_i) ] / |r|^5,
    r = x_j - x_i;

the first term is the vertex rule of -Int q(x) . T(x - x_i) . n(x_i) dS with the lumped normal
n(x_i) ~ a_i / w_i (the target's normal: the adjoint kernel), the second the diagonal that the
singularity subtraction of K puts there (-> 4 pi q_i, cancelled by the -I of D').
"""
from __future__ import annotations

import numpy as np
from numba import njit, prange


@njit(cache=True, parallel=True, fastmath=True)
def adjoint_matrix(x, a, w, mat):
    """Dense (3N, 3N) matrix of q -> K'[q] = W^{-1} K^T W q (module docstring)."""
    n = x.shape[0]
    for i in prange(n):
        xi0 = x[i, 0]; xi1 = x[i, 1]; xi2 = x[i, 2]
        ni0 = a[i, 0] / w[i]; ni1 = a[i, 1] / w[i]; ni2 = a[i, 2] / w[i]
        d00 = 0.0; d01 = 0.0; d02 = 0.0; d11 = 0.0; d12 = 0.0; d22 = 0.0
        for j in range(n):
            if j == i:
                continue
            r0 = x[j, 0] - xi0; r1 = x[j, 1] - xi1; r2 = x[j, 2] - xi2
            d2 = r0 * r0 + r1 * r1 + r2 * r2
            s = 6.0 / (np.sqrt(d2) * d2 * d2)
            ci = s * (r0 * ni0 + r1 * ni1 + r2 * ni2) * w[j]    # block (i, j): ci r r^T
            cj = s * (r0 * a[j, 0] + r1 * a[j, 1] + r2 * a[j, 2])   # diagonal: cj r r^T
            p00 = r0 * r0; p01 = r0 * r1; p02 = r0 * r2
            p11 = r1 * r1; p12 = r1 * r2; p22 = r2 * r2
            mat[3 * i, 3 * j] = ci * p00; mat[3 * i, 3 * j + 1] = ci * p01; mat[3 * i, 3 * j + 2] = ci * p02
            mat[3 * i + 1, 3 * j] = ci * p01; mat[3 * i + 1, 3 * j + 1] = ci * p11
            mat[3 * i + 1, 3 * j + 2] = ci * p12
            mat[3 * i + 2, 3 * j] = ci * p02; mat[3 * i + 2, 3 * j + 1] = ci * p12
            mat[3 * i + 2, 3 * j + 2] = ci * p22
            d00 += cj * p00; d01 += cj * p01; d02 += cj * p02
            d11 += cj * p11; d12 += cj * p12; d22 += cj * p22
        mat[3 * i, 3 * i] = d00; mat[3 * i, 3 * i + 1] = d01; mat[3 * i, 3 * i + 2] = d02
        mat[3 * i + 1, 3 * i] = d01; mat[3 * i + 1, 3 * i + 1] = d11; mat[3 * i + 1, 3 * i + 2] = d12
        mat[3 * i + 2, 3 * i] = d02; mat[3 * i + 2, 3 * i + 1] = d12; mat[3 * i + 2, 3 * i + 2] = d22


@njit(cache=True, inline="always", fastmath=True)
def _adjoint_target(i, x, a, nl, wq, q):
    """Row i of K'[q] (module docstring); nl = a / w the lumped normals, wq = w q."""
    xi0 = x[i, 0]; xi1 = x[i, 1]; xi2 = x[i, 2]
    ni0 = nl[i, 0]; ni1 = nl[i, 1]; ni2 = nl[i, 2]
    qi0 = q[i, 0]; qi1 = q[i, 1]; qi2 = q[i, 2]
    s0 = 0.0; s1 = 0.0; s2 = 0.0
    for j in range(x.shape[0]):
        r0 = x[j, 0] - xi0; r1 = x[j, 1] - xi1; r2 = x[j, 2] - xi2
        d2 = r0 * r0 + r1 * r1 + r2 * r2
        inv = 1.0 / np.sqrt(d2 + (d2 == 0.0))   # the j == i term masked, branch-free
        inv = inv * (d2 != 0.0)
        inv2 = inv * inv
        c = (6.0 * inv * inv2 * inv2
             * ((r0 * ni0 + r1 * ni1 + r2 * ni2) * (r0 * wq[j, 0] + r1 * wq[j, 1] + r2 * wq[j, 2])
                + (r0 * a[j, 0] + r1 * a[j, 1] + r2 * a[j, 2]) * (r0 * qi0 + r1 * qi1 + r2 * qi2)))
        s0 += r0 * c; s1 += r1 * c; s2 += r2 * c
    return s0, s1, s2


@njit(cache=True, parallel=True, fastmath=True)
def adjoint_sum(x, a, w, q, out):
    """out = K'[q] (N, 3), matrix-free (the same sums as :func:`adjoint_matrix`)."""
    n = x.shape[0]
    nl = np.empty((n, 3))
    wq = np.empty((n, 3))
    for j in range(n):
        for k in range(3):
            nl[j, k] = a[j, k] / w[j]
            wq[j, k] = w[j] * q[j, k]
    for i in prange(n):
        out[i, 0], out[i, 1], out[i, 2] = _adjoint_target(i, x, a, nl, wq, q)
