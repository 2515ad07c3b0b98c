"""The scikit-fem surface mapping and reference basis.

Tolerances: identities exact in exact arithmetic are checked to float64 round-off,
1e-12 relative/absolute for O(1) quantities on these meshes (a few hundred ulps).
"""
import numpy as np
import pytest

from capsule_fem.membrane import _kernels as K
from capsule_fem.membrane.bending import discrete_curvatures
from capsule_fem.membrane.fem import (ReferenceSurface,
    stiffness_matrix,
    surface_basis,
    surface_mesh)
from capsule_fem.mesh.shapes import icosphere, spheroid
from capsule_fem.mesh.surface import triangle_areas, triangle_normals


def deformed(level, seed=0):
    m = icosphere(level)
    rng = np.random.default_rng(seed)
    return m, m.points * [1.3, 0.8, 1.1] + 0.03 * rng.standard_normal(m.points.shape)


def test_mesh_keeps_orientation():
    m = icosphere(2)
    mesh = surface_mesh(m.points, m.triangles)
    np.testing.assert_array_equal(mesh.t.T, m.triangles)  # sort_t=False: no reordering
    assert mesh.p.shape == (3, m.n_points)


def test_mapping_areas_and_pseudo_inverse():
    m, x = deformed(2)
    basis = surface_basis(x, m.triangles)
    mp = basis.mapping
    np.testing.assert_allclose(0.5 * mp.detA, triangle_areas(x, m.triangles), rtol=1e-12)
    assert basis.dx.sum() == pytest.approx(triangle_areas(x, m.triangles).sum(), rel=1e-12)
    # invA is a left inverse of A: invA A = 1 (2x2)
    prod = np.einsum("kit,ilt->klt", mp.invA, mp.A)
    np.testing.assert_allclose(prod, np.broadcast_to(np.eye(2)[:, :, None], prod.shape), atol=1e-12)


def test_tangential_gradients():
    # grad of the identity map sum_a x_a (x) grad phi_a is the tangential projector 1 - n n^T,
    # and every P1 gradient is orthogonal to the triangle normal
    m, x = deformed(2, seed=1)
    basis = surface_basis(x, m.triangles)
    n = triangle_normals(x, m.triangles)
    g = np.stack([basis.basis[a][0].grad[:, :, 0] for a in range(3)])  # (3 verts, 3 comps, M)
    np.testing.assert_allclose(np.einsum("aim,mi->am", g, n), 0, atol=1e-12)
    P = np.einsum("mak,aim->mki", x[m.triangles], g)
    proj = np.eye(3)[None] - n[:, :, None] * n[:, None, :]
    np.testing.assert_allclose(P, proj, atol=1e-12)


def test_stiffness_is_cotangent_laplacian():
    # P1 stiffness on the surface = cotangent Laplacian: -(K x)_i equals the Numba
    # (1/2) sum_j (cot a + cot b)(x_j - x_i); rows sum to zero
    for level in (2, 3):
        m, x = deformed(level, seed=level)
        L = stiffness_matrix(x, m.triangles)
        c = discrete_curvatures(x, m.triangles)
        scale = np.abs(c.lap).max()
        np.testing.assert_allclose(-(L @ x), c.lap, atol=1e-12 * scale)
        np.testing.assert_allclose(L @ np.ones(m.n_points), 0, atol=1e-12)
        assert abs(L - L.T).max() < 1e-12


def test_reference_gradients():
    # grad0 in the in-plane frame: sum to zero; at rest F = 1 (2x2) so C = 1
    m = spheroid(2.0, 2)
    ref = ReferenceSurface.build(m.points, m.triangles)
    assert ref.grad0.shape == (m.n_triangles, 3, 2)
    np.testing.assert_allclose(ref.grad0.sum(axis=1), 0, atol=1e-14)
    np.testing.assert_allclose(ref.area0, triangle_areas(m.points, m.triangles), rtol=1e-12)
    F = np.einsum("mak,mab->mkb", m.points[m.triangles], ref.grad0)
    C = np.einsum("mki,mkj->mij", F, F)
    np.testing.assert_allclose(C, np.broadcast_to(np.eye(2), C.shape), atol=1e-12)


def test_dof_roundtrip():
    m, x = deformed(1)
    ref = ReferenceSurface.build(m.points, m.triangles)
    np.testing.assert_array_equal(ref.nodal(ref.dof_vector(x)), x)


def test_lumped_areas_kernel():
    m, x = deformed(2, seed=3)
    out = np.empty(m.n_points)
    K.lumped_areas(x, m.triangles, out)
    a = triangle_areas(x, m.triangles)
    expect = np.zeros(m.n_points)
    for k in range(3):
        np.add.at(expect, m.triangles[:, k], a / 3)
    np.testing.assert_allclose(out, expect, rtol=1e-12)
