"""scikit-fem on closed triangulated surfaces: the surface mapping, the reference
basis and the assembly of record for the membrane's elastic residual.

scikit-fem has no 2-manifold-in-3D mapping.  :class:`SurfaceMapping` subclasses
``MappingAffine`` with the 3x2 Jacobian ``A = [x1 - x0, x2 - x0]`` of each flat
triangle, ``detA = |a1 x a2|`` (twice the triangle area, so ``dx`` integrates
over the true surface) and the Moore-Penrose pseudo-inverse
``invA = (A^T A)^{-1} A^T`` (2x3).  skfem's own P1 basis then returns TANGENTIAL
gradients (3-vectors in the plane of each triangle), and its P1 stiffness matrix
is exactly the cotangent Laplacian.  The ``MeshTri`` is built with
``sort_t=False`` so that skfem keeps the outward (counter-clockwise) vertex order.

Total Lagrangian: the basis lives on the REFERENCE surface and is built once; the
deformed positions ``x`` enter as a P1 vector field, so the surface deformation
gradient is ``F = grad0 x = sum_a x_a (x) grad0 phi_a`` (3x3, rank 2, F N = 0).
With ``C = F^T F`` (its nonzero eigenvalues are l1^2, l2^2)

    I1 = tr C - 2,    I2 = [(tr C)^2 - tr(C^2)] / 2 - 1  ( = l1^2 l2^2 - 1 ),

and the first Piola-Kirchhoff tension ``P = dW/dF = 2 W1 F + 2 W2 F (tr C 1 - C)``.
The residual ``R_a = Int P : grad0 phi_a dA0`` is dE/dx_a; the nodal elastic force
(the load the membrane puts on the fluid, G units) is ``-R``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from skfem import (
    Basis,
    BilinearForm,
    ElementTriP1,
    ElementVector,
    LinearForm,
    MeshTri,
    asm,
)
from skfem.helpers import ddot, dot, grad
from skfem.mapping import MappingAffine

__all__ = ["SurfaceMapping", "surface_mesh", "surface_basis", "ReferenceSurface",
           "elastic_residual", "elastic_energy", "stiffness_matrix"]


class SurfaceMapping(MappingAffine):
    """Affine map of the reference triangle onto each flat triangle in R^3.

    ``A`` (3, 2, M), ``detA = |a1 x a2|`` (M,), ``invA`` = pseudo-inverse (2, 3, M).
    """

    def _init_Ab(self):
        p, t = self.mesh.p, self.mesh.t
        if self.tind is not None:
            t = t[:, self.tind]
        self._b = p[:, t[0]]
        self._A = np.stack([p[:, t[1]] - p[:, t[0]], p[:, t[2]] - p[:, t[0]]], axis=1)

    def _init_invA(self):
        A = self.A
        self._detA = np.linalg.norm(np.cross(A[:, 0].T, A[:, 1].T), axis=1)
        g = np.einsum("ikt,ilt->klt", A, A)  # metric A^T A (2, 2, M)
        det = g[0, 0] * g[1, 1] - g[0, 1] * g[1, 0]
        ginv = np.array([[g[1, 1], -g[0, 1]], [-g[1, 0], g[0, 0]]]) / det
        self._invA = np.einsum("klt,ilt->kit", ginv, A)


def surface_mesh(points, triangles) -> MeshTri:
    """skfem ``MeshTri`` with 3-D node coordinates and the given (outward) vertex order."""
    return MeshTri(np.ascontiguousarray(np.asarray(points, float).T),
                   np.ascontiguousarray(np.asarray(triangles).T), sort_t=False)


def surface_basis(points, triangles, vector=False, intorder=1) -> Basis:
    """P1 basis (scalar, or 3-vector when ``vector``) on the flat-triangle surface.

    One quadrature point is exact here: every integrand of the P1 membrane problem
    is constant on a flat triangle.
    """
    mesh = surface_mesh(points, triangles)
    elem = ElementVector(ElementTriP1(), 3) if vector else ElementTriP1()
    return Basis(mesh, elem, mapping=SurfaceMapping(mesh), intorder=intorder)


@dataclass
class ReferenceSurface:
    """Reference configuration of a membrane, from skfem, for both assemblies.

    Attributes
    ----------
    basis : skfem vector P1 basis on the reference surface (assembly of record)
    area0 : (M,) reference triangle areas
    grad0 : (M, 3, 2) reference shape-function gradients ``grad0 phi_a`` of the
        three vertices of each triangle, in the orthonormal in-plane frame
        ``e1 = (X1 - X0)/|X1 - X0|, e2 = N x e1`` of that triangle; this is the
        precomputed data of the fused Numba kernel.
    """

    points: np.ndarray
    triangles: np.ndarray
    basis: Basis
    area0: np.ndarray
    grad0: np.ndarray

    @classmethod
    def build(cls, points, triangles):
        points = np.ascontiguousarray(points, float)
        triangles = np.ascontiguousarray(triangles, np.int64)
        basis = surface_basis(points, triangles, vector=True)
        sbasis = surface_basis(points, triangles, vector=False)
        # tangential gradients of the scalar P1 functions, (3 comps, M) for each vertex
        g = np.stack([sbasis.basis[a][0].grad[:, :, 0] for a in range(3)], axis=0)  # (3, 3, M)
        A = sbasis.mapping.A
        e1 = A[:, 0] / np.linalg.norm(A[:, 0], axis=0)
        nrm = np.cross(A[:, 0].T, A[:, 1].T).T
        nrm /= np.linalg.norm(nrm, axis=0)
        e2 = np.cross(nrm.T, e1.T).T
        grad0 = np.empty((triangles.shape[0], 3, 2))
        grad0[:, :, 0] = np.einsum("aim,im->ma", g, e1)
        grad0[:, :, 1] = np.einsum("aim,im->ma", g, e2)
        # P1 gradients sum to zero; enforce it to round-off so that the Numba kernel's
        # net force vanishes exactly (translation invariance)
        grad0[:, 2, :] = -(grad0[:, 0, :] + grad0[:, 1, :])
        area0 = 0.5 * sbasis.mapping.detA
        return cls(points, triangles, basis, np.ascontiguousarray(area0), np.ascontiguousarray(grad0))

    def dof_vector(self, x):
        """Nodal positions (N, 3) -> skfem vector-P1 dof vector."""
        u = np.empty(self.basis.N)
        u[self.basis.nodal_dofs] = np.asarray(x, float).T
        return u

    def nodal(self, u):
        """skfem dof vector -> (N, 3) nodal array."""
        return u[self.basis.nodal_dofs].T.copy()


def strain(F):
    """C = F^T F, the invariants I1 and I2 and the 2-D adjugate tr C 1 - C of C in the
    tangent plane (Cayley-Hamilton), from the field F (3, 3, ...)."""
    C = np.einsum("ki...,kj...->ij...", F, F)
    trC = C[0, 0] + C[1, 1] + C[2, 2]
    trC2 = np.einsum("ij...,ji...->...", C, C)
    I1 = trC - 2.0
    I2 = 0.5 * (trC * trC - trC2) - 1.0
    eye = np.eye(3).reshape(3, 3, *([1] * (F.ndim - 2)))
    return C, I1, I2, trC * eye - C


def _piola(F, law):
    """First Piola-Kirchhoff tension and the invariants from the field F (3, 3, ...)."""
    _, I1, I2, adjC = strain(F)
    W1, W2 = law.dW_dI(I1, I2)
    P = 2.0 * W1 * F + 2.0 * W2 * np.einsum("ik...,kj...->ij...", F, adjC)
    return P, I1, I2


def elastic_residual(ref: ReferenceSurface, x, law):
    """Assembly of record: R_a = dE/dx_a = Int P : grad0 phi_a dA0, returned as (N, 3).

    The elastic nodal force on the fluid is ``-elastic_residual(...)`` (G units).
    """

    @LinearForm
    def residual(v, w):
        P, _, _ = _piola(w["x"].grad, law)
        return ddot(P, grad(v))

    u = ref.dof_vector(x)
    R = asm(residual, ref.basis, x=ref.basis.interpolate(u))
    return ref.nodal(R)


def elastic_energy(ref: ReferenceSurface, x, law):
    """E = Int W dA0 with the same field F as :func:`elastic_residual` (G units)."""
    w = ref.basis.interpolate(ref.dof_vector(x))
    _, I1, I2 = _piola(w.grad, law)
    return float(np.sum(law.energy_invariants(I1, I2) * ref.basis.dx))


@BilinearForm
def _laplace(u, v, w):
    return dot(grad(u), grad(v))


def stiffness_matrix(points, triangles):
    """P1 stiffness matrix of the CURRENT surface (scipy CSR, N x N).

    ``K_ij = -(cot alpha_ij + cot beta_ij)/2`` for neighbours i != j, rows sum to zero:
    the cotangent Laplacian, ``-(K x)_i = (1/2) sum_j (cot a + cot b)(x_j - x_i)``.
    """
    return asm(_laplace, surface_basis(points, triangles)).tocsr()
