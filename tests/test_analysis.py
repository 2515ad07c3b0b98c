"""Tests of capsule_fem.post.shape against closed-form geometry and Stokes-flow results.

Why most shape tolerances are round-off: the icosphere of any level has icosahedral
symmetry, and a symmetric rank-2 tensor invariant under the icosahedral group is a
multiple of the identity, so the icosphere's gyration tensor is g_L I exactly (checked
in `test_icosphere_gyration_is_isotropic`).  An icosphere mapped by x -> R S x (S the
diagonal of semi-axes, R a rotation) then has gyration g_L R S^2 R^T: the same principal
directions and semi-axis *ratios* as the smooth ellipsoid.  Angles and D are therefore
exact up to float64 round-off (eigenvector error ~ eps * lambda_max / gap); only the
absolute semi-axes carry discretisation error, a common factor sqrt(5 g_L) -> 1 at O(h^2),
which `test_equivalent_semi_axes_converge_at_second_order` asserts.
"""
import numpy as np
import pytest

from capsule_fem.post import shape as an
from capsule_fem.mesh.surface import (enclosed_volume,
    gyration_tensor,
    triangle_areas,
    vertex_normals)
from capsule_fem.mesh.shapes import icosphere
from capsule_fem.model.markers import marker_nodes

from helpers.convergence import assert_order
from helpers.finite_differences import central_difference

LEVELS = (2, 3, 4)
_MESHES = {}


def sphere(level):
    if level not in _MESHES:
        _MESHES[level] = icosphere(level)
    return _MESHES[level]


def jeffery_axis(theta_deg, phi_deg):
    th, ph = np.radians(theta_deg), np.radians(phi_deg)
    return np.array([np.sin(th) * np.sin(ph), np.sin(th) * np.cos(ph), np.cos(th)])


def rotation_taking_z_to(p, spin_deg=0.0):
    """A rotation R with R e_z = p; spin turns the other two axes about p."""
    p = p / np.linalg.norm(p)
    helper = np.array([1.0, 0.0, 0.0]) if abs(p[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(helper, p)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(p, e1)
    s = np.radians(spin_deg)
    e1, e2 = np.cos(s) * e1 + np.sin(s) * e2, -np.sin(s) * e1 + np.cos(s) * e2
    return np.column_stack([e1, e2, p])


def ellipsoid(level, semi_axes, rotation=np.eye(3), shift=np.zeros(3)):
    m = sphere(level)
    return (m.points * semi_axes) @ rotation.T + shift, m.triangles


def mesh_size(level):
    return 2.0 ** -level  # edge length halves with each subdivision


# ---------------------------------------------------------------------------
# shape and orientation
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("level", LEVELS)
def test_icosphere_gyration_is_isotropic(level):
    # premise of the round-off tolerances below (module docstring); 1e-14: float64 sums
    g = gyration_tensor(sphere(level).points, sphere(level).triangles)
    assert np.abs(g - g[0, 0] * np.eye(3)).max() < 1e-14


@pytest.mark.parametrize("theta,phi", [(5.0, 90.0), (30.0, 10.0), (60.0, -120.0),
                                       (89.0, 170.0), (45.0, -45.0), (0.5, 33.0)])
def test_orientation_of_rotated_prolate_ellipsoid(theta, phi):
    p = jeffery_axis(theta, phi)
    pts, tri = ellipsoid(2, np.array([0.7, 0.8, 1.6]), rotation_taking_z_to(p, spin_deg=25.0))
    th, ph = an.orientation_angles(pts, tri)
    # round-off (module docstring): eigenvector error ~ 1e-16 / gap(~0.5), in degrees < 1e-9
    assert th == pytest.approx(theta, abs=1e-9)
    assert ph == pytest.approx(phi, abs=1e-9)


def test_orientation_treats_p_and_minus_p_as_one_axis():
    # an axis at theta = 120 deg is the axis -p at theta = 60, phi + 180
    p = jeffery_axis(120.0, 40.0)
    pts, tri = ellipsoid(2, np.array([0.7, 0.8, 1.6]), rotation_taking_z_to(p))
    th, ph = an.orientation_angles(pts, tri)
    assert th == pytest.approx(60.0, abs=1e-9)     # round-off, as above
    assert ph == pytest.approx(40.0 - 180.0, abs=1e-9)


def test_in_plane_axis_has_phi_in_half_range():
    # axis in the shear plane (p_z = 0): the documented choice p_y > 0 puts phi in (-90, 90]
    p = jeffery_axis(90.0, 150.0)   # p_y < 0, so reported as the opposite direction
    pts, tri = ellipsoid(2, np.array([0.7, 0.8, 1.6]), rotation_taking_z_to(p))
    th, ph = an.orientation_angles(pts, tri)
    assert th == pytest.approx(90.0, abs=1e-9)
    assert ph == pytest.approx(-30.0, abs=1e-9)


def test_degenerate_shapes_report_nan():
    m = sphere(2)
    assert all(np.isnan(an.orientation_angles(m.points, m.triangles)))
    # oblate spheroid: the long axis is undefined, the short (symmetry) axis is not
    p = jeffery_axis(40.0, 70.0)
    pts, tri = ellipsoid(2, np.array([1.3, 1.3, 0.6]), rotation_taking_z_to(p))
    assert all(np.isnan(an.orientation_angles(pts, tri)))
    th, ph = an.orientation_angles(pts, tri, axis="short")
    assert (th, ph) == (pytest.approx(40.0, abs=1e-9), pytest.approx(70.0, abs=1e-9))


@pytest.mark.parametrize("semi_axes", [(0.6, 0.9, 1.7), (1.0, 1.0, 1.0), (1.3, 1.3, 0.6)])
def test_shape_measures_are_the_single_functions_bit_for_bit(semi_axes):
    # the diagnostics record takes its four shape columns from shape_measures (one gyration
    # tensor); each must be exactly what the function of that column returns, NaN included
    # (a sphere: no axis, no in-plane ellipse; an oblate spheroid: no long axis)
    rot = rotation_taking_z_to(jeffery_axis(35.0, 70.0), spin_deg=10.0)
    pts, tri = ellipsoid(2, np.array(semi_axes), rot, shift=np.array([0.3, -1.0, 2.0]))
    got = an.shape_measures(pts, tri)
    want = dict(zip(("theta_deg", "phi_deg"), an.orientation_angles(pts, tri)),
                taylor_deformation=an.taylor_deformation(pts, tri),
                inclination_deg=an.inclination_angle(pts, tri))
    assert got.keys() == want.keys()
    for k in want:
        assert got[k] == want[k] or (np.isnan(got[k]) and np.isnan(want[k])), k


@pytest.mark.parametrize("level", (2, 3))
def test_taylor_deformation_of_rotated_ellipsoid(level):
    s = np.array([0.6, 0.9, 1.7])
    rot = rotation_taking_z_to(jeffery_axis(35.0, 70.0), spin_deg=10.0)
    pts, tri = ellipsoid(level, s, rot, shift=np.array([0.3, -1.0, 2.0]))
    # ratios exact up to round-off (module docstring)
    assert an.taylor_deformation(pts, tri) == pytest.approx((1.7 - 0.6) / (1.7 + 0.6), abs=1e-12)


@pytest.mark.parametrize("beta", [45.0, 20.0, -70.0, 90.0])
def test_shear_plane_measures_for_axis_normal_to_plane(beta):
    # semi-axes (1.4, 0.7) in the x-y plane at angle beta from x, third axis (1.0) along z:
    # projection and cut coincide and give D_xy = (1.4-0.7)/(2.1), inclination beta
    b = np.radians(beta)
    rot = np.array([[np.cos(b), -np.sin(b), 0], [np.sin(b), np.cos(b), 0], [0, 0, 1.0]])
    pts, tri = ellipsoid(2, np.array([1.4, 0.7, 1.0]), rot)
    for section in ("projection", "cut"):
        assert an.taylor_deformation(pts, tri, plane="xy", section=section) == pytest.approx(1 / 3, abs=1e-12)
        assert an.inclination_angle(pts, tri, section=section) == pytest.approx(beta, abs=1e-9)
    # the 3-D measure uses the largest and smallest of all three axes
    assert an.taylor_deformation(pts, tri) == pytest.approx(1 / 3, abs=1e-12)


def test_projection_and_cut_for_tilted_ellipsoid():
    # ellipsoid (a, b, c) turned about x by alpha: x stays a principal axis of both
    # ellipses; along y the shadow's half-width is the support function
    # sqrt(b^2 cos^2 + c^2 sin^2), the section's the radius 1/sqrt(cos^2/b^2 + sin^2/c^2).
    a, b, c, alpha = 1.0, 0.6, 1.5, np.radians(35.0)
    rot = np.array([[1, 0, 0], [0, np.cos(alpha), -np.sin(alpha)], [0, np.sin(alpha), np.cos(alpha)]])
    pts, tri = ellipsoid(2, np.array([a, b, c]), rot)
    k = np.sqrt(5 * gyration_tensor(*ellipsoid(2, np.ones(3)))[0, 0])  # common discretisation factor
    shadow = np.hypot(b * np.cos(alpha), c * np.sin(alpha))
    cut = 1.0 / np.sqrt(np.cos(alpha) ** 2 / b ** 2 + np.sin(alpha) ** 2 / c ** 2)
    for section, ry in (("projection", shadow), ("cut", cut)):
        major, minor, ang = an.plane_ellipse(pts, tri, "xy", section)
        big, small = max(a, ry), min(a, ry)
        assert (major / k, minor / k) == (pytest.approx(big, rel=1e-12), pytest.approx(small, rel=1e-12))
        assert ang == pytest.approx(0.0 if a > ry else 90.0, abs=1e-9)


def test_equivalent_semi_axes_converge_at_second_order():
    s = np.array([0.6, 0.9, 1.7])
    err = []
    for lev in LEVELS:
        got, _ = an.equivalent_ellipsoid(*ellipsoid(lev, s))
        err.append(np.abs(got - s[::-1]).max())
    assert_order([mesh_size(lv) for lv in LEVELS], err, 2.0, 0.2,
                 "inscribed polyhedron of a smooth surface: volume/moment defects are O(h^2)")
    assert err[-1] < 2e-3


# ---------------------------------------------------------------------------
# particle stress (Eq. 9)
# ---------------------------------------------------------------------------
E_SHEAR = np.array([[0.0, 0.5, 0.0], [0.5, 0.0, 0.0], [0.0, 0.0, 0.0]])  # rate of strain of (y, 0, 0)
OMEGA_SHEAR = np.array([0.0, 0.0, -0.5])                                  # its rotation rate


def reference_rigid_sphere_velocity(x, e, radius=1.0):
    """Stokes flow past a force- and torque-free rigid sphere in u_inf = E x (Batchelor 1967)."""
    r = np.linalg.norm(x, axis=-1)[..., None]
    xex = np.einsum("...i,ij,...j->...", x, e, x)[..., None]
    return (x @ e.T) * (1 - radius ** 5 / r ** 5) - 2.5 * x * xex / r ** 2 * (radius ** 3 / r ** 3 - radius ** 5 / r ** 5)


def reference_rigid_sphere_pressure(x, e, radius=1.0):
    r = np.linalg.norm(x, axis=-1)
    return -5.0 * radius ** 3 * np.einsum("...i,ij,...j->...", x, e, x) / r ** 5


def test_rigid_sphere_traction_is_five_e_dot_n():
    # Independent check of the load used below: finite-difference stress of the exact
    # Stokes solution gives sigma . n = 5 mu E . n on the surface (Kim & Karrila 1991, ch. 4).
    rng = np.random.default_rng(1)
    e = rng.normal(size=(3, 3))
    e = 0.5 * (e + e.T)
    e -= np.trace(e) / 3 * np.eye(3)
    h = 1e-5
    for n in rng.normal(size=(4, 3)):
        n /= np.linalg.norm(n)
        jac = np.column_stack([central_difference(lambda y: reference_rigid_sphere_velocity(y, e), n, d, h)
                               for d in np.eye(3)])
        traction = (-reference_rigid_sphere_pressure(n, e) * np.eye(3) + jac + jac.T) @ n
        # central differences, h = 1e-5: truncation ~h^2 = 1e-10, round-off ~eps/h ~ 1e-11
        np.testing.assert_allclose(traction, 5 * e @ n, atol=1e-8)


def test_rigid_sphere_intrinsic_viscosity_converges_to_five_halves():
    # Delta f = 5 E.n - p_inf n on a rigid sphere (test above), i.e. f_m = -Delta f; lambda = 1,
    # u = the rigid rotation. Exact: Sigma = 5 E - p_inf I, so [eta] = 5/2, N1 = N2 = 0.
    p_inf = 3.0
    err = []
    for lev in LEVELS:
        m = sphere(lev)
        n = vertex_normals(m.points, m.triangles)     # P1 load: the exact traction at the nodes
        load = -(5.0 * n @ E_SHEAR.T - p_inf * n)
        u = np.cross(OMEGA_SHEAR, m.points)
        sig = an.particle_stress(m.points, m.triangles, load, u, 1.0)
        eta, n1, n2 = an.intrinsic_viscosity_and_normal_stresses(sig)
        err.append(abs(eta - 2.5))
        # Int n_v x^T dS is an invariant rank-2 tensor of the icosahedral group, hence c I, so
        # the discrete Sigma is (c/V)(5E - p_inf I) and N1 = N2 = 0 up to round-off (1e-12)
        assert abs(n1) < 1e-12 and abs(n2) < 1e-12
    h = [mesh_size(lv) for lv in LEVELS]
    assert_order(h, err, 2.0, 0.2, "P1 interpolation of a smooth density on an inscribed polyhedron: O(h^2)")
    # level 4 error bounded by the observed convergence: err4 <= err3 / 3 (order >~ 1.6)
    assert err[2] < err[1] / 3 and err[2] < 2e-3


def test_uniform_pressure_gives_isotropic_stress():
    # f_m = p n (membrane pushing outward on the fluid): Delta f = -p n and
    # Int n x^T dS = V I (divergence theorem), so Sigma = -p I exactly for the smooth sphere.
    p = 2.0
    err = []
    for lev in LEVELS:
        m = sphere(lev)
        n = vertex_normals(m.points, m.triangles)
        sig = an.particle_stress(m.points, m.triangles, p * n, None, 1.0)
        err.append(np.abs(sig + p * np.eye(3)).max())
    assert_order([mesh_size(lv) for lv in LEVELS], err, 2.0, 0.2,
                 "O(h^2), as above (P1 load on an inscribed polyhedron)")


def test_p1_integration_matches_midpoint_quadrature():
    # Oracle: the three-edge-midpoint rule is exact for quadratics on a triangle, and
    # f x^T (both linear) is quadratic. Tolerance: float64 round-off on O(1) sums.
    rng = np.random.default_rng(2)
    pts, tri = ellipsoid(2, np.array([0.8, 1.0, 1.3]), rotation_taking_z_to(rng.normal(size=3)))
    load = rng.normal(size=pts.shape)
    area = triangle_areas(pts, tri)
    ref = np.zeros((3, 3))
    for a, b in ((0, 1), (1, 2), (2, 0)):
        fm = -(load[tri[:, a]] + load[tri[:, b]]) / 2
        xm = (pts[tri[:, a]] + pts[tri[:, b]]) / 2
        ref += np.einsum("t,ti,tj->ij", area / 3, fm, xm)
    vol = enclosed_volume(pts, tri)
    got = an.particle_stress(pts, tri, load, None, 1.0, origin=np.zeros(3))
    np.testing.assert_allclose(got, ref / vol, atol=1e-12)


def test_force_free_load_is_translation_invariant():
    rng = np.random.default_rng(3)
    m = sphere(2)
    pts = m.points * np.array([0.7, 1.0, 1.4])
    load = rng.normal(size=pts.shape)
    # remove the net force: sum_i f_i A_i = 0 with the lumped P1 nodal areas
    nodal_area = np.zeros(len(pts))
    for k in range(3):
        np.add.at(nodal_area, m.triangles[:, k], triangle_areas(pts, m.triangles) / 3)
    load -= (load * nodal_area[:, None]).sum(0) / nodal_area.sum()
    base = an.particle_stress(pts, m.triangles, load, None, 1.0)
    shifted = an.particle_stress(pts + np.array([5.0, -3.0, 2.0]), m.triangles, load, None, 1.0)
    any_origin = an.particle_stress(pts, m.triangles, load, None, 1.0, origin=np.array([4.0, 1.0, -2.0]))
    # round-off: O(1) entries times a shift of O(5)
    np.testing.assert_allclose(shifted, base, atol=1e-12)
    np.testing.assert_allclose(any_origin, base, atol=1e-12)


def test_rigid_body_velocity_adds_nothing_for_any_viscosity_ratio():
    # u = U + omega x x: Int (u n + n u) dS = 0 exactly on a closed polyhedron
    # (Int n dS = 0, Int x n^T dS = V I, and omega x x is antisymmetric in it).
    rng = np.random.default_rng(4)
    m = sphere(2)
    pts = m.points * np.array([0.7, 1.0, 1.4])
    load = rng.normal(size=pts.shape)
    u = np.array([0.3, -0.2, 0.1]) + np.cross(np.array([0.4, -1.0, 0.7]), pts)
    ref = an.particle_stress(pts, m.triangles, load, None, 1.0)
    for lam in (0.2, 5.0):
        np.testing.assert_allclose(an.particle_stress(pts, m.triangles, load, u, lam), ref, atol=1e-12)


def test_straining_velocity_term_is_exact():
    # u = E x (linear, so exact in P1): (lambda-1)/V Int (u n + n u) dS = 2 (lambda-1) E exactly
    m = sphere(2)
    pts = m.points * np.array([0.7, 1.0, 1.4])
    e = np.array([[0.2, 0.5, 0.1], [0.5, -0.4, 0.0], [0.1, 0.0, 0.2]])
    lam = 5.0
    got = an.particle_stress(pts, m.triangles, np.zeros_like(pts), pts @ e.T, lam)
    np.testing.assert_allclose(got, 2 * (lam - 1) * e, atol=1e-12)   # round-off


def test_stress_series_decomposition():
    sig = np.array([[[1.0, 2.0, 0.0], [2.0, -0.5, 0.0], [0.0, 0.0, 0.25]]] * 2)
    eta, n1, n2 = an.intrinsic_viscosity_and_normal_stresses(sig)
    np.testing.assert_array_equal(eta, [2.0, 2.0])
    np.testing.assert_array_equal(n1, [1.5, 1.5])
    np.testing.assert_array_equal(n2, [-0.75, -0.75])


# ---------------------------------------------------------------------------
# markers and running average
# ---------------------------------------------------------------------------
def test_marker_nodes_on_rotated_prolate_spheroid():
    s = np.array([0.8, 0.8, 1.6])
    p = jeffery_axis(5.0, 90.0)
    pts, _ = ellipsoid(3, s, rotation_taking_z_to(p))
    idx = marker_nodes(pts)
    assert len(idx) == 6 and len(set(idx.tolist())) == 6
    proj = pts @ p
    # extreme projections on the axis (ties between symmetric nodes allowed; round-off 1e-12)
    assert proj[idx[0]] == pytest.approx(proj.max(), abs=1e-12)
    assert proj[idx[1]] == pytest.approx(proj.min(), abs=1e-12)
    # the tips lie on the axis within the mesh size (level 3 edge ~ 0.16 * semi-axis 0.8)
    for k, sign in ((0, 1), (1, -1)):
        assert np.linalg.norm(pts[idx[k]] - sign * 1.6 * p) < 0.15
    # equator markers: within one edge (~0.13 a) of the equatorial plane, ~90 deg apart
    eq = pts[idx[2:]]
    assert np.abs(eq @ p).max() < 0.15
    flat = eq - np.outer(eq @ p, p)
    flat /= np.linalg.norm(flat, axis=1)[:, None]
    for k in range(4):
        ang = np.degrees(np.arccos(np.clip(flat[k] @ flat[(k + 1) % 4], -1, 1)))
        assert ang == pytest.approx(90.0, abs=15.0)   # one level-3 edge subtends ~12 deg at radius 0.8


def test_marker_nodes_on_sphere_use_vorticity_axis():
    m = sphere(2)
    idx = marker_nodes(m.points)
    # documented fallback for an isotropic cloud: tips near +-z, equator in the shear plane
    assert m.points[idx[0], 2] > 0.95 and m.points[idx[1], 2] < -0.95
    assert np.abs(m.points[idx[2:], 2]).max() < 0.2   # level-2 edge ~0.3


def test_running_average_exact_for_linear_signal():
    rng = np.random.default_rng(5)
    t = np.cumsum(rng.uniform(0.01, 0.5, 500))
    y = 3.0 * t - 1.0
    start = np.maximum(t[0], t - 50.0)
    expected = 3.0 * (t + start) / 2 - 1.0
    expected[0] = y[0]
    # trapezoid + linear interpolation are exact for linear data: round-off on O(300) values
    np.testing.assert_allclose(an.running_average(t, y, 50.0), expected, rtol=1e-12, atol=1e-10)


def test_running_average_of_sine_within_trapezoid_error():
    rng = np.random.default_rng(6)
    t = np.cumsum(rng.uniform(0.01, 0.2, 3000))
    w = 0.7
    y = np.sin(w * t)
    win = 50.0
    got = an.running_average(t, np.column_stack([y, 2 * y]), win)
    start = np.maximum(t[0], t - win)
    span = np.where(t > start, t - start, 1.0)
    exact = np.where(t > start, (np.cos(w * start) - np.cos(w * t)) / (w * span), y)
    # the average integrates the piecewise-linear interpolant exactly, so its error is at most
    # max|y - I y| <= h_max^2 max|y''| / 8 (linear interpolation error bound), h_max <= 0.2
    bound = 0.2 ** 2 * w ** 2 / 8
    assert np.all(np.abs(got[:, 0] - exact) <= bound)
    np.testing.assert_allclose(got[:, 1], 2 * got[:, 0], rtol=1e-12)
