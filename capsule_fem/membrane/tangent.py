"""Linearised membrane load: the tangent stiffness of the elastic residual and the sparse
Jacobian of the full force density.

Ordering: every matrix here acts on the (N, 3) nodal arrays flattened row-major,
``x.ravel()``, so row and column ``3 i + c`` belong to node i, component c, and
``K @ v.ravel()`` is the first-order change, flattened the same way, along the nodal
displacement v (N, 3).  (skfem numbers the vector-P1 dofs its own way,
``ref.basis.nodal_dofs[c, i]``; :func:`elastic_tangent` permutes to the order above.)

Tangent stiffness.  With ``G = grad0 du`` the trial and ``H = grad0 v`` the test gradient,
``C = F^T F``, ``A = tr C 1 - C`` and ``Q = F A`` (so that ``P = 2 W1 F + 2 W2 Q``), the
invariants vary as ``dI1 = tr dC = 2 F : G`` and ``dI2 = tr C tr dC - tr(C dC) = 2 Q : G``,
with ``dC = G^T F + F^T G``, and the second variation of ``E = Int W dA0`` is

    dP = 2 W1 G + 2 W2 [G A + F (tr dC 1 - dC)]
         + 2 (W11 dI1 + W12 dI2) F + 2 (W12 dI1 + W22 dI2) Q,
    K(du, v) = Int dP : H dA0,

symmetric in (du, v), which the bilinear form below writes out term by term.

Force-density Jacobian.  The load at a node reads the positions of its second ring and no
further: the shear force and the lumped area of node i come from the triangles around i
(ring 1); the pointwise bending load applies the cotangent Laplacian (ring 1) to
2H + c0, whose Meyer value at a neighbour j uses j's own ring (ring 2 of i); the
variational load is a sum over the nodes k next to i of derivatives of k's energy term,
which reads k's ring (ring 2 of i again).  The pattern is therefore the node adjacency
squared, and two columns may share a finite-difference probe when their nodes are more than
four edges apart.  Greedy colouring of that distance-4 graph gives 21, 34, 35 and 36 node
colours on the level 1 to 4 icospheres (42, 162, 642 and 2562 nodes; without bending the
pattern is ring 1 and 12, 14, 14, 14 colours do), so the Jacobian costs
3 x colours x 2 load evaluations whatever the mesh size.  The ``"balanced"`` bending load
subtracts the rigid-body part of the total nodal force, which couples every node with every
other through six numbers (the net force and torque): its Jacobian is the sparse part above
plus a rank-6 term, formed from the sparse part in closed form and returned as a
:class:`SparsePlusLowRank` operator instead of a (dense) CSR matrix.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import LinearOperator
from skfem import BilinearForm, asm
from skfem.helpers import ddot, grad

from capsule_fem.mesh.topology import edges

from . import _kernels as _k
from .bending import BENDING_FORCES
from .fem import ReferenceSurface, strain

__all__ = ["FD_STEP", "SparsePlusLowRank", "elastic_tangent", "force_density_jacobian",
           "greedy_colours", "load_pattern"]

# central-difference step relative to the mean edge length: truncation ~ step^2 and
# round-off ~ 1e-16 / step of the load's derivative; at 1e-5 the Jacobian's error is
# ~2e-10 relative on the level 1 and 2 meshes of tests/test_tangent_stiffness.py
FD_STEP = 1e-5


def _mat(a, b):
    return np.einsum("ik...,kj...->ij...", a, b)


def _second_variation(F, Q, adj, a1, a2, W11, W12, W22):
    """The bilinear form K(du, v) at the quadrature points of the field F (3, 3, M, nq)."""
    b = np.einsum("ik...,jk...->ij...", F, F)   # F F^T

    @BilinearForm
    def form(u, v, _):
        G, H = grad(u), grad(v)
        FG, FH, QG, QH = ddot(F, G), ddot(F, H), ddot(Q, G), ddot(Q, H)
        # (F (tr dC 1 - dC)) : H = tr dC (F : H) - tr(H^T F G^T F) - tr(H^T F F^T G)
        HtF = np.einsum("ki...,kj...->ij...", H, F)
        GtF = np.einsum("ki...,kj...->ij...", G, F)
        geometric = 2.0 * FG * FH - np.einsum("ij...,ji...->...", HtF, GtF) - ddot(H, _mat(b, G))
        return (a1 * ddot(G, H) + a2 * (ddot(_mat(G, adj), H) + geometric)
                + 4.0 * (W11 * FG * FH + W12 * (FG * QH + QG * FH) + W22 * QG * QH))

    return form


def _dof_order(ref: ReferenceSurface):
    """skfem dof of row-major index 3 i + c."""
    return np.ascontiguousarray(ref.basis.nodal_dofs.T).ravel()


def elastic_tangent(ref: ReferenceSurface, x, law) -> sp.csr_matrix:
    """K = dR/dx (3N x 3N CSR, row-major node ordering, module docstring) of the residual
    R = :func:`~capsule_fem.membrane.fem.elastic_residual` at the positions x (N, 3), G units
    (force per length); the elastic nodal force changes by ``-K @ dx.ravel()``."""
    F = ref.basis.interpolate(ref.dof_vector(x)).grad          # (3, 3, M, nq)
    _, I1, I2, adj = strain(F)
    W1, W2 = law.dW_dI(I1, I2)
    W11, W12, W22 = law.d2W_dI2(I1, I2)
    K = asm(_second_variation(F, _mat(F, adj), adj, 2.0 * W1, 2.0 * W2, W11, W12, W22),
            ref.basis)
    p = _dof_order(ref)
    return K.tocsr()[p][:, p].tocsr()


# --------------------------------------------------------------------------- Jacobian
def load_pattern(triangles, n_points, rings: int = 2) -> sp.csr_matrix:
    """Node-level pattern (N x N, boolean CSR) of the nodes within ``rings`` edges."""
    e = edges(np.asarray(triangles))
    a = sp.coo_matrix((np.ones(2 * len(e), bool), (np.r_[e[:, 0], e[:, 1]], np.r_[e[:, 1], e[:, 0]])),
                      shape=(n_points, n_points)).tocsr() + sp.identity(n_points, bool, "csr")
    out = a
    for _ in range(rings - 1):
        out = (out @ a).astype(bool)
    return out.tocsr()


def greedy_colours(pattern: sp.csr_matrix) -> np.ndarray:
    """Colour of each column such that no row holds two columns of one colour (greedy,
    in node order): columns conflict when their row sets meet, the graph pattern^T pattern."""
    conflict = (pattern.T @ pattern).tocsr()
    colour = np.full(pattern.shape[1], -1)
    for j in range(pattern.shape[1]):
        used = colour[conflict.indices[conflict.indptr[j]:conflict.indptr[j + 1]]]
        free = np.ones(used.max() + 2, bool)
        free[used[used >= 0]] = False
        colour[j] = np.argmax(free)
    return colour


class SparsePlusLowRank(LinearOperator):
    """J = S + U V^T: S (n x n CSR) and U, V (n x k) dense; ``J @ v``, ``toarray()``."""

    def __init__(self, sparse, U, V):
        self.sparse, self.U, self.V = sparse.tocsr(), U, V
        super().__init__(float, sparse.shape)

    def _matvec(self, v):
        v = np.ravel(v)
        return self.sparse @ v + self.U @ (self.V.T @ v)

    def _matmat(self, X):
        return self.sparse @ X + self.U @ (self.V.T @ X)

    def _adjoint(self):
        return SparsePlusLowRank(self.sparse.T, self.V, self.U)

    def toarray(self):
        return self.sparse.toarray() + self.U @ self.V.T


def _cross_blocks(r):
    """[r_i]_x (N, 3, 3): the matrices with [r]_x y = r x y."""
    z = np.zeros(len(r))
    return np.stack([np.stack([z, -r[:, 2], r[:, 1]], -1),
                     np.stack([r[:, 2], z, -r[:, 0]], -1),
                     np.stack([-r[:, 1], r[:, 0], z], -1)], 1)


def _rigid_removal(x, f, Jf):
    """Balanced force g = f - F0 - Omega x r (the kernels' remove_rigid_load) and its
    Jacobian given f's: (g, sparse part, U, V) with dg/dx = sparse + U V^T."""
    n = len(x)
    r = x - x.mean(0)
    F0 = f.mean(0)
    g0 = f - F0
    M = np.sum(r * r) * np.eye(3) - r.T @ r
    om = np.linalg.solve(M, np.cross(r, g0).sum(0))
    g = g0 - np.cross(om, r)
    Rx = _cross_blocks(r)                                     # [r_j]_x
    E = np.tile(np.eye(3), (n, 1))                            # (3N, 3): sum over nodes
    # T = sum r_j x g0_j and M Omega = T: dT = sum r_j x df_j - g0_j x dx_j,
    # dM Omega = sum Qj dx_j, dOmega = M^-1 (dT - dM Omega)
    RxT = np.transpose(Rx, (1, 0, 2)).reshape(3, 3 * n)       # [[r_1]_x ... [r_N]_x]
    Qj = (2.0 * om[None, :, None] * r[:, None, :] - (r @ om)[:, None, None] * np.eye(3)
          - r[:, :, None] * om[None, None, :])
    rhs = (Jf.T @ RxT.T).T - np.transpose(_cross_blocks(g0) + Qj, (1, 0, 2)).reshape(3, 3 * n)
    W = np.linalg.solve(M, rhs)                               # dOmega = W dx
    Om = _cross_blocks(om[None])[0]
    V1 = (Om @ E.T - (Jf.T @ E).T) / n                        # dF0 and the dxbar of dr_i
    sparse = Jf - sp.block_diag([Om] * n, "csr")
    U = np.hstack([E, Rx.reshape(3 * n, 3)])                  # -dOmega x r_i = [r_i]_x dOmega
    V = np.vstack([V1, W]).T
    return g, sparse, U, V


def force_density_jacobian(membrane, points, step: float = FD_STEP):
    """d f_m / dx of ``membrane.force_density`` (row-major node ordering) at ``points``.

    Central differences with a displacement ``step`` x the mean edge length, one probe per
    (node colour, component) of :func:`greedy_colours` on the ring-2 pattern (module
    docstring).  Returns CSR (3N x 3N) for a local load (no bending, ``"pointwise"``,
    ``"variational"``) and a :class:`SparsePlusLowRank` for ``"balanced"``."""
    x = np.ascontiguousarray(points, dtype=np.float64)
    n = membrane.n_points
    if x.shape != (n, 3):
        raise ValueError(f"points must have shape ({n}, 3), got {x.shape}")
    ref, law, bend, _ = membrane.kernel_arguments()
    balanced = bend is not None and bend[1] == BENDING_FORCES["balanced"]
    if balanced:            # differentiate the pointwise load; the removal is done in closed form
        bend = (bend[0], BENDING_FORCES["pointwise"]) + tuple(bend[2:])
    force, lumped, density = np.empty((n, 3)), np.empty(n), np.empty((n, 3))

    def local(y):
        _k.membrane_force_density_serial(y, ref, law, bend, (force, lumped, density))
        return force.copy(), lumped.copy()

    # without bending the shear force and the lumped area reach ring 1 only
    pattern = load_pattern(membrane.triangles, n, rings=1 if bend is None else 2)
    colour = greedy_colours(pattern)
    e = edges(membrane.triangles)
    h = step * float(np.linalg.norm(x[e[:, 1]] - x[e[:, 0]], axis=1).mean())
    dF = np.empty((colour.max() + 1, 3, n, 3))
    dA = np.empty((colour.max() + 1, 3, n))
    for c in range(colour.max() + 1):
        on = colour == c
        for d in range(3):
            y = x.copy()
            y[on, d] += h
            fp, ap = local(y)
            y[on, d] -= 2.0 * h
            fm, am = local(y)
            dF[c, d] = (fp - fm) / (2.0 * h)
            dA[c, d] = (ap - am) / (2.0 * h)
    f, a = local(x)
    rows = np.repeat(np.arange(n), np.diff(pattern.indptr))
    cols = pattern.indices
    # block (i, j) of dF/dx: entry [component of f_i, component of x_j]
    Jf = sp.bsr_matrix((np.transpose(dF[colour[cols], :, rows, :], (0, 2, 1)),
                        cols, pattern.indptr), shape=(3 * n, 3 * n)).tocsr()
    Ja = sp.bsr_matrix((dA[colour[cols], :, rows][:, None, :], cols, pattern.indptr),
                       shape=(n, 3 * n)).tocsr()
    U = V = None
    if balanced:
        f, Jf, U, V = _rigid_removal(x, f, Jf)
    # f_m = g / a:  d f_m = dg / a - (g / a^2) da
    inv = np.repeat(1.0 / a, 3)
    J = (sp.diags(inv) @ Jf
         - sp.diags((f / a[:, None] ** 2).ravel()) @ Ja[np.repeat(np.arange(n), 3)]).tocsr()
    if balanced:
        return SparsePlusLowRank(J, inv[:, None] * U, V)
    return J
