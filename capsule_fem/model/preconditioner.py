"""A sparse preconditioner for the stage matrices I - a W of the linearly implicit step.

W = (2 / (1 + lambda)) S K / Ca (:meth:`capsule_fem.model.model.Model.stiff_jacobian`) is dense
through the single layer S.  Its stiff modes live at the mesh scale, where S acts locally: a
force density varying over a node's neighbourhood moves that node by about ``l_i / (8 pi)``
times the density, l_i the node's mean edge length (docs/theory.md, "The preconditioner").  So

    P = I - a (2 / (1 + lambda)) / Ca  diag(l_i / (8 pi)) K,

with K the sparse part of the load's Jacobian (:func:`capsule_fem.membrane.tangent.
force_density_jacobian`; the balanced load's rank-6 rigid-motion term left out), is sparse,
and an incomplete LU of it approximates (I - a W)^-1 on the stiff modes.  It changes how fast
GMRES converges, never what it converges to (the solve's residual is that of I - a W).
"""
from __future__ import annotations

import math

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import spilu

from capsule_fem.membrane.tangent import SparsePlusLowRank, force_density_jacobian
from capsule_fem.mesh.topology import edges

__all__ = ["local_mobility_preconditioner", "mean_edge_length", "LOCAL_MOBILITY", "ILU_DROP_TOL", "ILU_FILL_FACTOR"]

#: the local single-layer mobility per unit edge length, 1 / (8 pi): a least-squares fit of
#: S K v against l K v over random v gave 1.00 to 1.15 times it at 642 and 2562 nodes, and
#: 0.5 to 2 times it gave the same GMRES iterations within one (performance report, section 21)
LOCAL_MOBILITY = 1.0 / (8.0 * math.pi)
#: incomplete LU: at 2562 nodes (drop 1e-3, fill 3) it gave the iterations of the complete LU
#: (5 for a stage right-hand side, 28 without preconditioner) at 1/7 of its solve time
ILU_DROP_TOL = 1e-3
ILU_FILL_FACTOR = 3.0


def mean_edge_length(points, triangles) -> np.ndarray:
    """The mean length of the edges at each node, (N,)."""
    e = edges(triangles)
    length = np.linalg.norm(points[e[:, 1]] - points[e[:, 0]], axis=1)
    n = len(points)
    total = np.bincount(e[:, 0], length, n) + np.bincount(e[:, 1], length, n)
    count = np.bincount(e[:, 0], None, n) + np.bincount(e[:, 1], None, n)
    return total / count


def local_mobility_preconditioner(membrane, points, triangles, scale: float, a: float):
    """v -> P^-1 v (flattened (N, 3) arrays) for P = I - a scale diag(l / (8 pi)) K at
    ``points``, or None when the incomplete factorisation fails (then GMRES runs without)."""
    x = np.ascontiguousarray(points, dtype=np.float64)
    K = force_density_jacobian(membrane, x)
    if isinstance(K, SparsePlusLowRank):
        K = K.sparse
    mobility = np.repeat(LOCAL_MOBILITY * mean_edge_length(x, triangles), 3)
    P = (sp.identity(K.shape[0], format="csr") - sp.diags((a * scale) * mobility) @ K).tocsc()
    try:
        ilu = spilu(P, drop_tol=ILU_DROP_TOL, fill_factor=ILU_FILL_FACTOR)
    except RuntimeError:      # an exactly singular factor
        return None
    return ilu.solve
