"""Undisturbed (ambient) linear flows u_inf(x) = L . x.

Units: velocity in a * gammadot, gradient in gammadot, traction in mu * gammadot with
mu = 1 (the outer viscosity).  ``L_ij = d u_i / d x_j``.  The flows are steady; ``t`` is
accepted for a uniform interface with possible time-dependent flows.

For a linear flow the undisturbed pressure is uniform (taken zero), so the undisturbed
traction on a surface of outward normal n is ``f_inf = sigma . n = (L + L^T) . n``.
"""
from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["LinearFlow", "SimpleShear", "PlanarExtension"]


@njit(cache=True)
def _apply_gradient(L, x, out):
    """out_k = L . x_k for points x (N, 3): a compiled loop in place of einsum, called once
    per time step (no BLAS threads; its cost: docs/reports/performance.md, section 1)."""
    for k in range(x.shape[0]):
        for i in range(3):
            out[k, i] = L[i, 0] * x[k, 0] + L[i, 1] * x[k, 1] + L[i, 2] * x[k, 2]


class LinearFlow:
    """u_i = L_ij x_j for a constant, traceless velocity-gradient tensor ``gradient``."""

    def __init__(self, gradient):
        g = np.array(gradient, dtype=np.float64)
        if g.shape != (3, 3) or not np.isfinite(g).all():
            raise ValueError(f"gradient must be a finite (3, 3) array, got {np.shape(gradient)}")
        if abs(np.trace(g)) > 1e-12 * max(1.0, np.abs(g).max()):
            raise ValueError(f"gradient must be traceless (incompressible), trace = {np.trace(g):.3g}")
        self._L = g

    def gradient(self, t: float = 0.0) -> np.ndarray:
        """L_ij = du_i/dx_j, (3, 3) (a copy)."""
        return self._L.copy()

    def velocity(self, x, t: float = 0.0) -> np.ndarray:
        """u_inf at points x (..., 3) -> (..., 3)."""
        x = np.asarray(x, dtype=np.float64)
        if x.shape[-1:] != (3,):
            raise ValueError(f"points must have shape (..., 3), got {x.shape}")
        pts = x.reshape(-1, 3)
        out = np.empty(pts.shape)
        _apply_gradient(self._L, pts, out)
        return out.reshape(x.shape)

    def traction(self, x, n, t: float = 0.0) -> np.ndarray:
        """Undisturbed traction (L + L^T) . n at points x with unit normals n (mu = 1), (N, 3)."""
        n = np.asarray(n, dtype=np.float64)
        return np.einsum("ij,kj->ik", n, self._L + self._L.T)

    def __repr__(self):
        return f"{type(self).__name__}(gradient={self._L.tolist()})"


class SimpleShear(LinearFlow):
    """u_inf = shear_rate * (y, 0, 0): x flow, y gradient, z vorticity (docs/theory.md "Units and conventions")."""

    def __init__(self, shear_rate: float = 1.0):
        self.shear_rate = float(shear_rate)
        L = np.zeros((3, 3))
        L[0, 1] = self.shear_rate
        super().__init__(L)

    def __repr__(self):
        return f"SimpleShear(shear_rate={self.shear_rate})"


class PlanarExtension(LinearFlow):
    """u_inf = rate * (x, -y, 0): stretching along x, compression along y."""

    def __init__(self, rate: float = 1.0):
        self.rate = float(rate)
        super().__init__(np.diag([self.rate, -self.rate, 0.0]))

    def __repr__(self):
        return f"PlanarExtension(rate={self.rate})"
