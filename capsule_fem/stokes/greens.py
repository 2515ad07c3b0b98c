"""Free-space Stokes kernels (no meshes here).

Normalisation (docs/theory.md "Units and conventions"): with r = x - x0 (source minus target), r = |r|,

    G_ij(r)  = delta_ij / r + r_i r_j / r^3          (Stokeslet; velocity = G . F / (8 pi mu))
    T_ijk(r) = -6 r_i r_j r_k / r^5                  (stresslet)

so that, on a closed surface with outward normal n, PV Int T_ijk n_k dS = -4 pi delta_ij.

The numpy functions broadcast over leading dimensions of ``r``; the ``*_dot`` Numba
functions evaluate one contraction for one pair and are inlined by the quadrature kernels.
"""
from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["stokeslet", "stresslet", "stokeslet_apply", "stresslet_apply",
           "stokeslet_dot", "stresslet_dot"]


def stokeslet(r) -> np.ndarray:
    """G_ij(r), shape r.shape[:-1] + (3, 3)."""
    r = np.asarray(r, dtype=np.float64)
    d = np.linalg.norm(r, axis=-1)[..., None, None]
    return np.eye(3) / d + r[..., :, None] * r[..., None, :] / d ** 3


def stresslet(r) -> np.ndarray:
    """T_ijk(r), shape r.shape[:-1] + (3, 3, 3)."""
    r = np.asarray(r, dtype=np.float64)
    d = np.linalg.norm(r, axis=-1)[..., None, None, None]
    return -6.0 * r[..., :, None, None] * r[..., None, :, None] * r[..., None, None, :] / d ** 5


def stokeslet_apply(r, f) -> np.ndarray:
    """G(r) . f, broadcasting, shape (..., 3)."""
    r = np.asarray(r, dtype=np.float64)
    f = np.asarray(f, dtype=np.float64)
    d = np.linalg.norm(r, axis=-1, keepdims=True)
    return f / d + r * np.sum(r * f, axis=-1, keepdims=True) / d ** 3


def stresslet_apply(r, q, n) -> np.ndarray:
    """q_i T_ijk(r) n_k, broadcasting, shape (..., 3)."""
    r = np.asarray(r, dtype=np.float64)
    d = np.linalg.norm(r, axis=-1, keepdims=True)
    return -6.0 * r * np.sum(r * q, axis=-1, keepdims=True) * np.sum(r * n, axis=-1, keepdims=True) / d ** 5


@njit(cache=True, inline="always")
def stokeslet_dot(r0, r1, r2, f0, f1, f2):
    """(G(r) . f) for one pair, returned as three floats."""
    inv = 1.0 / np.sqrt(r0 * r0 + r1 * r1 + r2 * r2)
    c = (r0 * f0 + r1 * f1 + r2 * f2) * inv * inv * inv
    return f0 * inv + r0 * c, f1 * inv + r1 * c, f2 * inv + r2 * c


@njit(cache=True, inline="always")
def stresslet_dot(r0, r1, r2, q0, q1, q2, n0, n1, n2):
    """q_i T_ijk(r) n_k for one pair, returned as three floats."""
    d2 = r0 * r0 + r1 * r1 + r2 * r2
    inv = 1.0 / np.sqrt(d2)
    c = -6.0 * (r0 * q0 + r1 * q1 + r2 * q2) * (r0 * n0 + r1 * n1 + r2 * n2) * inv / (d2 * d2)
    return r0 * c, r1 * c, r2 * c
