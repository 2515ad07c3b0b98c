"""Restarted GMRES with a Python-callable operator (for operators that cannot be compiled
into ``_kernels.gmres_deflated``, e.g. the FMM-backed double layer).

Same algorithm and stopping rules as ``_kernels.gmres_deflated`` so that iteration counts
agree between the two: modified Gram-Schmidt Arnoldi, Givens rotations; stop when the Givens
residual estimate of the cycle is <= tol ||b|| (no confirming matvec), or when the true
residual at the start of a cycle is <= tol ||b||, or after ``max_iterations`` matvecs.
"""
from __future__ import annotations

import numpy as np

from ._kernels import givens_column

__all__ = ["gmres"]


def _dot(p, q):
    # einsum, not BLAS: keeps OpenBLAS threads from contending with Numba's (see stokes._dot)
    return float(np.einsum("i,i->", p, q))


def gmres(apply, b, x0, tol=1e-8, restart=40, max_iterations=200):
    """Solve A x = b for ``apply(u) -> A u`` (1-D arrays).  Returns (x, Arnoldi matvecs)."""
    b = np.asarray(b, dtype=np.float64)
    bnorm = np.sqrt(_dot(b, b))
    if bnorm == 0.0:
        return np.zeros_like(b), 0
    x = np.array(x0, dtype=np.float64, copy=True)
    total = 0
    while True:
        r = b - apply(x)
        beta = np.sqrt(_dot(r, r))
        if beta <= tol * bnorm or total >= max_iterations:
            return x, total
        m = min(restart, max_iterations - total)
        Q = np.empty((m + 1, b.shape[0]))
        H = np.zeros((m + 1, m))
        cs = np.zeros(m)
        sn = np.zeros(m)
        g = np.zeros(m + 1)
        g[0] = beta
        Q[0] = r / beta
        k_done = 0
        converged = False
        for k in range(m):
            wk = apply(Q[k])
            total += 1
            for j in range(k + 1):  # modified Gram-Schmidt
                H[j, k] = _dot(Q[j], wk)
                wk -= H[j, k] * Q[j]
            h_sub = np.sqrt(_dot(wk, wk))
            H[k + 1, k] = h_sub
            Q[k + 1] = wk / h_sub if h_sub > 0.0 else wk
            givens_column(H, cs, sn, g, k)   # the compiled GMRES's own update
            k_done = k + 1
            if abs(g[k + 1]) <= tol * bnorm or h_sub == 0.0:  # converged or happy breakdown
                converged = True
                break
        y = np.zeros(k_done)
        for p in range(k_done - 1, -1, -1):  # back substitution, as the compiled version
            y[p] = (g[p] - H[p, p + 1:k_done] @ y[p + 1:]) / H[p, p]
        x += np.einsum("ki,k->i", Q[:k_done], y)
        if converged:
            return x, total
