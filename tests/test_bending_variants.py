"""Two variants of the Helfrich bending load (capsule_fem.membrane.bending, module docstring).

* ``membrane.spontaneous_curvature_laplacian = "dropped"``: the uniform-c0 shape equation,
  f = -kB [Delta_s(2H) + (2H + c0)(2H^2 - 2K - c0 H)] n = (the exact load) + kB Delta_s(c0) n.
* ``membrane.spontaneous_curvature = "rest-analytic"``: c0 = -2H of the exact sphere or
  spheroid at each rest node, instead of -2H of the discrete rest mesh ("rest").

Convergence fits use levels 2, 3, 4 (h halves per level, tests/helpers/convergence.py).
"""
import numpy as np
import pytest

from capsule_fem.membrane.bending import (
    discrete_curvatures,
    reference_bending,
    reference_curvatures,
    spheroid_spontaneous_curvature,
)
from capsule_fem.membrane.laws import Skalak
from capsule_fem.membrane.membrane import Membrane
from capsule_fem.mesh.shapes import icosphere, spheroid, spheroid_semi_axes
from capsule_fem.model.model import build_model, rotation_to_axis
from capsule_fem.model.scene import (
    SceneError,
    parse_scene,
    scene_differences,
    scene_from_toml,
    scene_to_dict,
    scene_to_toml,
)

from helpers.convergence import assert_order_above

LEVELS = (2, 3, 4)
H = 2.0 ** -np.asarray(LEVELS, float)
EPS = np.finfo(float).eps


def bending(mesh, x, kb, c0, kind="pointwise", laplacian="kept"):
    """Bending nodal forces (with-bending minus kB = 0 membrane) and the membrane."""
    mem = Membrane(mesh, Skalak(10.0), kb, c0, bending_force=kind,
                   spontaneous_curvature_laplacian=laplacian)
    return mem.nodal_forces(x) - Membrane(mesh, Skalak(10.0), 0.0).nodal_forces(x), mem


def deform(X):
    return X * [1.15, 0.9, 1.0] + 0.08 * np.stack([np.sin(2 * X[:, 1]), np.cos(X[:, 2] + X[:, 0]),
                                                   np.sin(X[:, 0] * X[:, 1] + 1)], 1)


def lumped_areas(x, t):
    out = np.zeros(x.shape[0])
    a3 = np.linalg.norm(np.cross(x[t[:, 1]] - x[t[:, 0]], x[t[:, 2]] - x[t[:, 0]]), axis=1) / 6.0
    for k in range(3):
        np.add.at(out, t[:, k], a3)
    return out


# ------------------------------------------------------------------ "dropped" (uniform-c0 equation)
@pytest.mark.parametrize("kind", ["pointwise", "balanced"])
@pytest.mark.parametrize("c0", [0.37, 2.0])   # 0.37: sums that round
def test_dropped_equals_kept_for_uniform_c0(kind, c0):
    # Delta_s c0 = 0 for a uniform c0, so the two forms differ by round-off only, on the rest
    # sphere and on a deformed configuration.  Round-off bound: the only different arithmetic
    # is (2H_m + c0) - (2H_j + c0) against 2H_m - 2H_j, each difference off by at most
    # 2 eps (|2H| + |c0|) per edge (two roundings of the sums, one of the difference); the
    # edge weights (cot a + cot b) / 2 of node i sum to the stiffness diagonal L_ii; times
    # kb lumped_i / A_i; a factor 4 covers the balanced load's rigid-body fit
    m = icosphere(3)
    for x in (m.points, deform(m.points)):
        Fk, _ = bending(m, x, 0.7, c0, kind, "kept")
        Fd, _ = bending(m, x, 0.7, c0, kind, "dropped")
        amix, _, twoH, _, _, L = reference_curvatures(x, m.triangles)
        wsum = np.abs(L.diagonal())
        bound = 4 * 3 * EPS * (np.abs(twoH).max() + abs(c0)) * 0.7 * np.max(
            lumped_areas(x, m.triangles) / amix * wsum)
        assert np.abs(Fd - Fk).max() <= bound, (np.abs(Fd - Fk).max(), bound)


@pytest.mark.parametrize("configuration", ["rest", "deformed"])
def test_dropped_rest_c0_is_kept_load_plus_kb_laplacian_of_c0(configuration):
    # Independent path: numpy with scikit-fem's P1 stiffness L as the Laplace-Beltrami,
    # Delta_s c0 = -(L c0) / A_mixed: F_dropped = F_kept + kb lumped (Delta_s c0) n.
    # Kernel vs oracle: same formulas, different summation order: 1e-10 relative, as
    # tests/test_bending.py::test_numba_equals_skfem_oracle
    kb = 0.3
    m = spheroid(2.0, 3)
    x = m.points if configuration == "rest" else deform(m.points)
    Fd, mem = bending(m, x, kb, "rest", "pointwise", "dropped")
    Fk, _ = bending(m, x, kb, "rest", "pointwise", "kept")
    c0 = -reference_curvatures(m.points, m.triangles)[2]      # -2H of the discrete rest mesh
    np.testing.assert_allclose(mem.spontaneous_curvature, c0, rtol=1e-12, atol=1e-12)
    amix, nrm, _, _, _, L = reference_curvatures(x, m.triangles)
    lap_c0 = -(L @ c0) / amix
    expect = Fk + kb * (lumped_areas(x, m.triangles) * lap_c0)[:, None] * nrm
    assert np.abs(Fd - expect).max() <= 1e-10 * np.abs(expect).max()
    # the oracle's own "dropped" path and the skfem assembly of record agree as well
    Fr, _ = reference_bending(x, m.triangles, kb, c0, "dropped")
    assert np.abs(Fd - Fr).max() <= 1e-10 * np.abs(Fr).max()
    if configuration == "rest":
        # today's load is exactly zero on the rest mesh (2H + c0 = 0 to the bit); the dropped
        # one is the prestress kb Delta_s c0 n, O(kb) (observed rms density 8.5 kb at level 3)
        assert np.abs(Fk).max() == 0.0
        lumped = lumped_areas(x, m.triangles)
        rms = np.sqrt(np.sum(np.sum((Fd / lumped[:, None]) ** 2, 1) * lumped) / lumped.sum())
        assert rms > 1.0 * kb, rms


def test_dropped_is_refused_with_the_variational_force():
    with pytest.raises(ValueError, match="variational"):
        Membrane(icosphere(1), Skalak(), 1.0, "rest", bending_force="variational",
                 spontaneous_curvature_laplacian="dropped")
    with pytest.raises(ValueError, match="'kept' or 'dropped'"):
        Membrane(icosphere(1), Skalak(), 1.0, "rest", spontaneous_curvature_laplacian="2H")


# ------------------------------------------------------------------ "rest-analytic"
def revolution_c0(x, axis, a_eq, a_pol):
    """c0 = k_meridian + k_parallel of the spheroid of revolution about ``axis`` (equatorial
    semi-axis a_eq, polar a_pol), from its parametrisation r = a_eq sin t, z = a_pol cos t:
    with D = a_eq^2 cos^2 t + a_pol^2 sin^2 t, k_m = a_eq a_pol / D^(3/2),
    k_p = a_pol / (a_eq D^(1/2)) (an independent formula)."""
    z = x @ axis
    r = np.linalg.norm(x - z[:, None] * axis, axis=1)
    s, c = r / a_eq, z / a_pol
    D = a_eq**2 * c**2 + a_pol**2 * s**2
    return a_eq * a_pol / D**1.5 + a_pol / (a_eq * np.sqrt(D))


def scene(**membrane):
    capsule = membrane.pop("capsule", {})
    return parse_scene({"capsule": {"mesh_level": 2, **capsule},
                        "membrane": {"bending_modulus": 0.2, **membrane}})


@pytest.mark.parametrize("capsule", [{"shape": "sphere"}, {"shape": "prolate", "aspect_ratio": 1.0}])
def test_rest_analytic_is_two_on_the_unit_sphere(capsule):
    # 2/R with R = 1, exactly (no round-off: the sphere branch sets it)
    model = build_model(scene(spontaneous_curvature="rest-analytic", capsule=capsule))
    assert np.all(model.membrane.spontaneous_curvature == 2.0)


@pytest.mark.parametrize("kind,ar,orientation", [("prolate", 2.0, [90.0, 5.0]),
                                                 ("oblate", 3.0, [30.0, 60.0])])
def test_rest_analytic_matches_the_closed_form(kind, ar, orientation):
    # the rotated rest mesh of build_model against the surface-of-revolution formula about
    # the rotated axis p = R e_z; nodes on the spheroid to round-off: 1e-12 relative
    sc = scene(spontaneous_curvature="rest-analytic",
               capsule={"shape": kind, "aspect_ratio": ar, "orientation_deg": orientation})
    model = build_model(sc)
    ax = spheroid_semi_axes(ar, kind)          # (a_eq, a_eq, a_pol), symmetry axis z
    p = rotation_to_axis(*orientation)[:, 2]
    expect = revolution_c0(model.reference.points, p, ax[0], ax[2])
    np.testing.assert_allclose(model.membrane.spontaneous_curvature, expect, rtol=1e-12)
    # pole and equator of the prolate x^2/a1^2 + (y^2+z^2)/a2^2 = 1: 2 a1/a2^2 and 1/a2 + a2/a1^2
    if kind == "prolate":
        a2, a1 = ax[0], ax[2]
        c = spheroid_spontaneous_curvature(np.array([[0, 0, a1], [a2, 0, 0]]), ax)
        np.testing.assert_allclose(c, [2 * a1 / a2**2, 1 / a2 + a2 / a1**2], rtol=1e-14)


def test_discrete_rest_c0_converges_to_rest_analytic():
    # Meyer's 2H on the axis-scaled icosphere converges in the area-weighted L2 norm (observed
    # order 1.35: 5.1e-2, 1.8e-2, 7.8e-3) but not pointwise (max 0.32, 0.084, 0.076: the
    # cotangent operator is not pointwise convergent on irregular meshes, docs/theory.md
    # "Reference values"); on the icosphere it is second order pointwise (observed 2.0)
    ax = spheroid_semi_axes(2.0)
    l2, mx, sph = [], [], []
    for level in LEVELS:
        m = spheroid(2.0, level)
        c = discrete_curvatures(m.points, m.triangles)
        d = -c.twoH - spheroid_spontaneous_curvature(m.points, ax)
        l2.append(np.sqrt(np.sum(c.mixed_area * d * d) / c.mixed_area.sum()))
        mx.append(np.abs(d).max())
        s = icosphere(level)
        sph.append(np.abs(-discrete_curvatures(s.points, s.triangles).twoH - 2.0).max())
    assert_order_above(H, l2, 1.1, "observed 1.35 (L2 norm, prolate AR 2)")
    assert_order_above(H, sph, 1.9, "observed 2.0 (max norm, icosphere)")
    assert mx[2] > 0.5 * mx[1], mx   # documented: the max error stalls (observed 0.084, 0.076)


def test_rest_load_under_rest_analytic():
    # On the rest mesh 2H_h + c0 is the discretisation error e of the Meyer 2H, so the bending
    # ENERGY kb/2 sum A e^2 of the rest shape converges to zero (observed orders 2.9, 2.5 on
    # the prolate: 1.7e-2, 2.3e-3, 4.1e-4 kb; sphere 1.3e-7, 6.2e-9, 2.3e-10 kb), but the
    # pointwise load contains Delta_s e, and e does not converge pointwise (previous test):
    # the rest load does NOT converge to zero -- on the prolate it grows (rms density 1.86,
    # 3.26, 6.11 kb; max 8.2, 13.7, 53 kb), on the sphere it stays at ~7e-3 kb (max).  This
    # is a property of the variant, documented here, not a target.
    kb = 1.0
    ax = spheroid_semi_axes(2.0)
    energy, rms, e_sph, max_sph = [], [], [], []
    for level in LEVELS:
        m = spheroid(2.0, level)
        c0 = spheroid_spontaneous_curvature(m.points, ax)
        F, mem = bending(m, m.points, kb, c0, "balanced")
        lumped = mem.lumped_areas(m.points)
        f2 = np.sum((F / lumped[:, None]) ** 2, 1)
        rms.append(np.sqrt(np.sum(f2 * lumped) / lumped.sum()))
        energy.append(mem.energy(m.points)["bending"])
        s = icosphere(level)
        Fs, ms = bending(s, s.points, kb, 2.0, "balanced")
        e_sph.append(ms.energy(s.points)["bending"])
        max_sph.append(np.abs(Fs / ms.lumped_areas(s.points)[:, None]).max())
    assert_order_above(H, energy, 2.2, "observed 2.7 (rest bending energy, prolate AR 2)")
    assert_order_above(H, e_sph, 4.0, "observed 4.6 (rest bending energy, icosphere)")
    assert rms[2] > rms[0], rms                 # documented non-convergence (see above)
    assert max(max_sph) < 2e-2 * kb, max_sph    # observed <= 6.9e-3 kb


# ------------------------------------------------------------------ scene keys
@pytest.mark.parametrize("membrane", [
    {"spontaneous_curvature": "rest-analytic"},
    {"spontaneous_curvature": "rest-analytic", "capsule": {"shape": "oblate", "aspect_ratio": 3.0}},
    {"spontaneous_curvature": "rest-analytic", "capsule": {"shape": "sphere"}},
    {"spontaneous_curvature_laplacian": "dropped"},
    {"spontaneous_curvature_laplacian": "dropped", "bending_force": "pointwise"},
    {"spontaneous_curvature_laplacian": "kept", "bending_force": "variational"},
])
def test_new_values_load_build_and_round_trip(membrane):
    sc = scene(**dict(membrane))
    model = build_model(sc)
    want = membrane.get("spontaneous_curvature_laplacian", "kept")
    assert model.membrane.bending.c0_laplacian == (1 if want == "kept" else 0)
    back = scene_from_toml(scene_to_toml(sc))
    assert scene_differences(back, sc) == []
    assert back.membrane.spontaneous_curvature_laplacian == want


def test_defaults_leave_the_resolved_scene_unchanged_and_new_keys_block_resume():
    # the default "kept" is left out of the dump (the resolved TOML of today's runs is the
    # text it was); a changed value, either way, is a difference on resume
    default = parse_scene({})
    assert "spontaneous_curvature_laplacian" not in scene_to_dict(default)["membrane"]
    dropped = parse_scene({"membrane": {"spontaneous_curvature_laplacian": "dropped"}})
    assert scene_to_dict(dropped)["membrane"]["spontaneous_curvature_laplacian"] == "dropped"
    for a, b in ((dropped, default), (default, dropped)):
        diff = scene_differences(a, b)
        assert len(diff) == 1 and diff[0].startswith("membrane.spontaneous_curvature_laplacian"), diff
    analytic = parse_scene({"membrane": {"spontaneous_curvature": "rest-analytic"}})
    assert [d.split(" ")[0] for d in scene_differences(analytic, default)] == \
        ["membrane.spontaneous_curvature"]


def test_bad_combinations_are_scene_errors(tmp_path):
    with pytest.raises(SceneError) as e:
        parse_scene({"membrane": {"bending_force": "variational",
                                  "spontaneous_curvature_laplacian": "dropped"}})
    msg = str(e.value)
    assert "\n" not in msg and "membrane.spontaneous_curvature_laplacian" in msg
    assert '"balanced" or "pointwise"' in msg and "variational" in msg
    with pytest.raises(SceneError) as e:
        parse_scene({"membrane": {"spontaneous_curvature_laplacian": "2H"}})
    assert "membrane.spontaneous_curvature_laplacian" in str(e.value) and '"kept" | "dropped"' in str(e.value)
    from capsule_fem.mesh.files import save_mesh
    path = tmp_path / "capsule.vtu"
    save_mesh(icosphere(1), path)
    with pytest.raises(SceneError) as e:
        parse_scene({"capsule": {"shape": str(path)},
                     "membrane": {"spontaneous_curvature": "rest-analytic"}})
    msg = str(e.value)
    assert "\n" not in msg and "membrane.spontaneous_curvature" in msg and "mesh file" in msg
    assert '"sphere", "prolate" or "oblate"' in msg
    # a mesh file with "rest" is fine
    parse_scene({"capsule": {"shape": str(path)}, "membrane": {"spontaneous_curvature": "rest"}})


def test_rest_analytic_needs_the_nodes_on_the_spheroid():
    ax = spheroid_semi_axes(2.0)
    m = spheroid(2.0, 1)
    with pytest.raises(ValueError, match="not on the ellipsoid"):
        spheroid_spontaneous_curvature(1.01 * m.points, ax)
    with pytest.raises(ValueError, match="not on the ellipsoid"):   # the frame matters
        spheroid_spontaneous_curvature(m.points, ax, rotation_to_axis(90.0, 30.0))
    R = rotation_to_axis(90.0, 30.0)
    np.testing.assert_allclose(spheroid_spontaneous_curvature(m.points @ R.T, ax, R),
                               spheroid_spontaneous_curvature(m.points, ax), rtol=1e-13)
