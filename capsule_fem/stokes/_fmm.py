"""Optional fast multipole point sums (Flatiron FMM3D through ``fmm3dpy``), in this package's
kernel normalisation (docs/theory.md "Units and conventions", capsule_fem.stokes.greens).  Plain arrays in, arrays out:
no meshes, no quadrature.

fmm3dpy's ``stfmm3d`` (checked numerically against capsule_fem.stokes.greens, tests/test_fmm.py) sums,
with r = x - y (target minus source) and the self-interaction omitted,

    stokeslet  (1/(8 pi)) (delta_ij / r + r_i r_j / r^3) sigma_j            = G(r) . sigma / (8 pi)
    stresslet  (3/(4 pi)) r_i (r . mu)(r . nu) / r^5

Ours use r = source - target, G the same even function and T_ijk = -6 r_i r_j r_k / r^5
(odd), so the sums here are 8 pi times fmm3dpy's potentials, with the same sign for both.

``eps`` is the FMM's requested relative precision (FMM3D's tolerance, relative to the size of
the summed potential); the dense Numba sums it replaces are exact to round-off.  FMM3D's cost
is O(N) with a large constant: it pays only for big meshes (benchmarks/scaling.py).
"""
from __future__ import annotations

import numpy as np

__all__ = ["available", "require", "stokeslet_sums", "stresslet_sum", "stresslet_flux"]

EIGHT_PI = 8.0 * np.pi
_HINT = ("the 'fmm' backend needs fmm3dpy (Flatiron FMM3D): pip install 'capsule-fem[fmm]' "
         "(or pip install 'fmm3dpy>=1.0')")


def available() -> bool:
    """True when fmm3dpy can be imported."""
    try:
        require()
    except ImportError:
        return False
    return True


def require():
    """The fmm3dpy module, or ImportError naming the extra that installs it."""
    try:
        import fmm3dpy
    except ImportError as e:  # pragma: no cover - depends on the environment
        raise ImportError(_HINT) from e
    return fmm3dpy


def _sources(x):
    x = np.asarray(x, dtype=np.float64)
    if x.ndim != 2 or x.shape[1] != 3:
        raise ValueError(f"points must have shape (N, 3), got {x.shape}")
    return np.ascontiguousarray(x.T)


def _densities(v, n):
    """(nd, N, 3) -> fmm3dpy's (nd, 3, N) (or (3, N) for nd = 1)."""
    v = np.asarray(v, dtype=np.float64)
    if v.ndim == 2:
        v = v[None]
    if v.shape[1:] != (n, 3):
        raise ValueError(f"densities must have shape (N, 3) or (nd, N, 3) with N = {n}, got {v.shape}")
    nd = v.shape[0]
    d = np.ascontiguousarray(v.transpose(0, 2, 1))
    return (d[0] if nd == 1 else d), nd


def _potential(out, nd, n):
    # pot comes back (nd, 3, N) (or (3, N)); ours is (nd, N, 3)
    return EIGHT_PI * np.asarray(out.pot).reshape(nd, 3, n).transpose(0, 2, 1)


def stokeslet_sums(x, g, eps=1e-9):
    """out[k, i] = sum_{j != i} G(x_j - x_i) . g[k, j] for each density k (one tree for all):
    g (N, 3) or (nd, N, 3); returns (nd, N, 3) (nd = 1 for a (N, 3) input)."""
    fmm = require()
    src = _sources(x)
    n = src.shape[1]
    d, nd = _densities(g, n)
    out = fmm.stfmm3d(eps=float(eps), sources=src, stoklet=d, ifppreg=1, nd=nd)
    return _potential(out, nd, n)


def stresslet_sum(x, q, a, eps=1e-9):
    """out[k, i] = sum_{j != i} q[k, j] . T(x_j - x_i) . a_j (the stresslet point sum with
    weights a, no singularity subtraction): q (N, 3) or (nd, N, 3), a (N, 3); returns (nd, N, 3)."""
    fmm = require()
    src = _sources(x)
    n = src.shape[1]
    d, nd = _densities(q, n)
    av, _ = _densities(np.broadcast_to(np.asarray(a, dtype=np.float64), (nd, n, 3)), n)
    out = fmm.stfmm3d(eps=float(eps), sources=src, strslet=d, strsvec=av, ifppreg=1, nd=nd)
    return _potential(out, nd, n)


def stresslet_flux(x, a, eps=1e-9):
    """M_i = sum_{j != i} T(x_j - x_i) . a_j, (N, 3, 3) symmetric per node (the vertex rule of
    PV Int T_ijk n_k dS, -4 pi I on a closed surface): three stresslet sums with unit densities."""
    n = np.asarray(x).shape[0]
    e = np.zeros((3, n, 3))
    for m in range(3):
        e[m, :, m] = 1.0
    s = stresslet_sum(x, e, a, eps)       # s[m, i, p] = e_m . T . a summed = M_i[m, p]
    return np.ascontiguousarray(s.transpose(1, 0, 2))
