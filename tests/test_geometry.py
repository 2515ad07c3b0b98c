"""Surface meshes: construction, validation, meshio I/O and integral geometry."""
import numpy as np
import pytest

from capsule_fem import mesh as g
from capsule_fem.mesh.validation import MeshError

from helpers.convergence import local_orders, order_table


@pytest.mark.parametrize("level, nodes", [(0, 12), (1, 42), (2, 162), (3, 642), (4, 2562), (5, 10242)])
def test_icosphere_node_counts(level, nodes):
    # 10 * 4**L + 2 nodes, 20 * 4**L triangles (Euler: V - E + F = 2 on a sphere)
    m = g.icosphere(level)
    assert m.n_points == nodes
    assert m.n_triangles == 20 * 4 ** level
    assert np.allclose(np.linalg.norm(m.points, axis=1), 1.0, atol=1e-14)
    e = g.edges(m.triangles)
    assert m.n_points - len(e) + m.n_triangles == 2


def test_volume_and_area_converge_second_order():
    # Inscribed flat triangles: the volume/area deficits scale as h^2 (h halves per level).
    levels = (2, 3, 4)
    h = [2.0 ** -lev for lev in levels]
    errs_v, errs_a = [], []
    for lev in levels:
        m = g.icosphere(lev)
        errs_v.append(abs(m.volume() - 4 * np.pi / 3))
        errs_a.append(abs(m.area() - 4 * np.pi))
    for errs in (errs_v, errs_a):
        # every two-point order, not only the fit: the deficits are already asymptotic
        assert np.all(local_orders(h, errs) > 1.9), order_table(h, errs)


@pytest.mark.parametrize("kind", ["prolate", "oblate"])
@pytest.mark.parametrize("ar", [1.0, 2.0, 3.0, 6.0])
def test_spheroid_equal_volume_and_axes(kind, ar):
    axes = g.spheroid_semi_axes(ar, kind)
    assert np.prod(axes) == pytest.approx(1.0, rel=1e-14)  # a1 a2^2 = a^3 = 1
    assert axes.max() / axes.min() == pytest.approx(ar, rel=1e-14)
    m = g.spheroid(ar, 4, kind)
    # discrete volume of a level-4 inscribed mesh: within the sphere's own deficit (0.22%) times ~AR
    assert m.volume() == pytest.approx(4 * np.pi / 3, rel=3e-3 * ar)
    # gyration tensor of a solid ellipsoid is diag(a^2,b^2,c^2)/5 (docs/theory.md "Reference values" / standard moments)
    gy = g.gyration_tensor(m.points, m.triangles)
    assert np.allclose(np.sqrt(5 * np.diag(gy)), axes, rtol=4e-3)
    assert np.allclose(gy - np.diag(np.diag(gy)), 0, atol=1e-12)


def test_second_moment_exact_for_polyhedron_cube():
    # Unit cube [0,1]^3 triangulated: Int x x^T dV = [[1/3, 1/4, 1/4], ...] exactly.
    p = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]], float)
    t = np.array([[0, 2, 1], [0, 3, 2], [4, 5, 6], [4, 6, 7], [0, 1, 5], [0, 5, 4],
                  [1, 2, 6], [1, 6, 5], [2, 3, 7], [2, 7, 6], [3, 0, 4], [3, 4, 7]])
    g.validate_mesh(p, t)
    assert g.enclosed_volume(p, t) == pytest.approx(1.0, abs=1e-15)
    assert np.allclose(g.volume_centroid(p, t), 0.5, atol=1e-15)
    expect = np.full((3, 3), 0.25) + np.eye(3) * (1 / 3 - 0.25)
    assert np.allclose(g.second_moment(p, t), expect, atol=1e-15)
    assert g.shortest_edge(p, t) == pytest.approx(1.0)


def test_solid_moments_exact_for_a_shifted_box_and_gyration_of_a_parallelepiped():
    # A box [1, 3] x [-2, 0] x [0.5, 1] (cube above, scaled and moved away from the
    # origin): V = 2 * 2 * 0.5, centroid (2, -1, 0.75), Int x x^T dV about the origin and the
    # gyration tensor diag(w^2)/12 (w the edge lengths) are exact for a polyhedron; the
    # compiled sums must give them to float64 round-off (1e-13 on O(1)-O(10) values).
    p = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]], float)
    t = np.array([[0, 2, 1], [0, 3, 2], [4, 5, 6], [4, 6, 7], [0, 1, 5], [0, 5, 4],
                  [1, 2, 6], [1, 6, 5], [2, 3, 7], [2, 7, 6], [3, 0, 4], [3, 4, 7]])
    w, lo = np.array([2.0, 2.0, 0.5]), np.array([1.0, -2.0, 0.5])
    q = lo + p * w
    c = lo + 0.5 * w
    vol = np.prod(w)
    assert abs(g.enclosed_volume(q, t) - vol) < 1e-13
    assert np.abs(g.volume_centroid(q, t) - c).max() < 1e-13
    about_origin = vol * (np.outer(c, c) + np.diag(w ** 2) / 12.0)
    assert np.abs(g.second_moment(q, t) - about_origin).max() < 1e-13
    assert np.abs(g.second_moment(q, t, origin=c) - vol * np.diag(w ** 2) / 12.0).max() < 1e-13
    assert np.abs(g.gyration_tensor(q, t) - np.diag(w ** 2) / 12.0).max() < 1e-13


def test_normals_point_outward():
    m = g.icosphere(3)
    n = g.triangle_normals(m.points, m.triangles)
    c = m.points[m.triangles].mean(axis=1)
    assert np.all(np.einsum("ij,ij->i", n, c) > 0)
    vn = g.vertex_normals(m.points, m.triangles)
    assert np.all(np.einsum("ij,ij->i", vn, m.points) > 0.99)


# ---------------------------------------------------------------- validation
def _base():
    m = g.icosphere(1)
    return m.points.copy(), m.triangles.copy()


def test_valid_mesh_passes():
    p, t = _base()
    g.validate_mesh(p, t)


def test_open_mesh_names_edge():
    p, t = _base()
    with pytest.raises(MeshError, match="not closed.*edge"):
        g.validate_mesh(p, t[1:])


def test_inverted_orientation():
    p, t = _base()
    with pytest.raises(MeshError, match="oriented inward"):
        g.validate_mesh(p, t[:, ::-1])


def test_single_flipped_triangle():
    p, t = _base()
    t[7] = t[7, ::-1]
    with pytest.raises(MeshError, match="inconsistent orientation.*7"):
        g.validate_mesh(p, t)


def test_degenerate_triangle():
    p, t = _base()
    a, b, c = t[3]
    p[c] = 0.5 * (p[a] + p[b])  # collapse the triangle onto an edge
    with pytest.raises(MeshError, match="degenerate"):
        g.validate_mesh(p, t)


def test_nonfinite_point():
    p, t = _base()
    p[5, 1] = np.nan
    with pytest.raises(MeshError, match="non-finite coordinates at point 5"):
        g.validate_mesh(p, t)


def test_index_out_of_range():
    p, t = _base()
    t[2, 1] = len(p)
    with pytest.raises(MeshError, match="triangle 2 has a vertex index outside"):
        g.validate_mesh(p, t)


def test_nonmanifold_edge():
    p, t = _base()
    # add a fin: a third triangle on edge t[0][0:2]
    p2 = np.vstack([p, [[2.0, 2.0, 2.0]]])
    t2 = np.vstack([t, [[t[0, 0], t[0, 1], len(p)]]])
    with pytest.raises(MeshError, match="edge"):
        g.validate_mesh(p2, t2)


def test_two_components():
    p, t = _base()
    p2 = np.vstack([p, p + 5.0])
    t2 = np.vstack([t, t + len(p)])
    with pytest.raises(MeshError, match="2 disconnected pieces"):
        g.validate_mesh(p2, t2)


def test_bowtie_vertex():
    # two tetrahedra sharing a single vertex: every edge is manifold, the vertex is not
    p = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1],
                  [-1, 0, 0], [0, -1, 0], [0, 0, -1]], float)
    tet = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    tet2 = np.array([[0, 5, 4], [0, 4, 6], [0, 6, 5], [4, 5, 6]])
    t = np.vstack([tet, tet2])
    with pytest.raises(MeshError, match="non-manifold vertex 0|disconnected"):
        g.validate_mesh(p, t)


def test_unused_point():
    p, t = _base()
    with pytest.raises(MeshError, match="belongs to no triangle"):
        g.validate_mesh(np.vstack([p, [[3.0, 0, 0]]]), t)


# ---------------------------------------------------------------- meshio I/O
@pytest.mark.parametrize("ext", ["vtu", "obj", "ply", "off"])
def test_roundtrip_formats(tmp_path, ext):
    m = g.spheroid(2.0, 2)
    path = tmp_path / f"caps.{ext}"
    g.save_mesh(m, path)
    back = g.load_mesh(path)
    assert np.allclose(back.points, m.points, atol=1e-6)  # some formats store float32
    assert np.array_equal(back.triangles, m.triangles)


def test_shipped_meshes_match_generator():
    for lev in range(6):
        m = g.load_mesh(g.shipped_mesh_path(lev))
        ref = g.icosphere(lev)
        assert np.array_equal(m.triangles, ref.triangles)
        assert np.allclose(m.points, ref.points, atol=1e-15)


def test_missing_and_garbage_files(tmp_path):
    with pytest.raises(MeshError, match="not found"):
        g.load_mesh(tmp_path / "nope.vtu")
    bad = tmp_path / "garbage.vtu"
    bad.write_bytes(b"\x00\x01 not a mesh \xff" * 10)
    with pytest.raises(MeshError, match="cannot be read"):
        g.load_mesh(bad)
    empty = tmp_path / "empty.obj"
    empty.write_text("")
    with pytest.raises(MeshError):
        g.load_mesh(empty)


def test_open_mesh_file_rejected(tmp_path):
    p, t = _base()
    path = tmp_path / "open.vtu"
    g.save_mesh(g.SurfaceMesh(p, t[1:]), path)
    with pytest.raises(MeshError, match="not closed"):
        g.load_mesh(path)


def test_bad_arguments():
    with pytest.raises(ValueError):
        g.icosphere(-1)
    with pytest.raises(ValueError, match="aspect_ratio"):
        g.spheroid(0.5, 2)
    with pytest.raises(ValueError, match="kind"):
        g.spheroid(2.0, 2, kind="banana")
