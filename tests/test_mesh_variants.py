"""The node distributions of the spheroidal rest mesh: capsule.mesh_mapping and
capsule.mesh_axis_through (capsule_fem.mesh.shapes), their geometry and their scene keys."""
import numpy as np
import pytest

from capsule_fem.mesh.shapes import (
    AXIS_FEATURES,
    MESH_MAPPINGS,
    icosphere,
    spheroid,
    spheroid_semi_axes,
)
from capsule_fem.mesh.surface import enclosed_volume, triangle_areas
from capsule_fem.mesh.topology import edge_lengths, edges
from capsule_fem.mesh.validation import validate_mesh
from capsule_fem.model.scene import (
    SceneError,
    parse_scene,
    scene_differences,
    scene_from_toml,
    scene_to_toml,
)
from tests.helpers.convergence import assert_order

KINDS = (("prolate", 2.0), ("oblate", 2.0), ("prolate", 5.0))
# a node "on the axis": |(x, y)| below this.  The nodes put there are exact ((0, 0, +-1) times
# the semi-axis for the edge midpoint) or carry the round-off of one 3x3 rotation (measured
# 2e-17 to 3e-17 for the vertex); 1e-12 is far from both that and the next node (~0.1 away).
ON_AXIS = 1e-12


def _ratio(mesh):
    a = triangle_areas(mesh.points, mesh.triangles)
    return a.max() / a.min()


def _valence(mesh):
    return np.bincount(edges(mesh.triangles).ravel(), minlength=mesh.n_points)


@pytest.mark.parametrize("kind,ar", KINDS)
@pytest.mark.parametrize("mapping", MESH_MAPPINGS)
@pytest.mark.parametrize("axis", AXIS_FEATURES)
def test_every_node_lies_on_the_spheroid(kind, ar, mapping, axis):
    axes = spheroid_semi_axes(ar, kind)
    for level in (1, 2):
        m = spheroid(ar, level, kind, mapping=mapping, axis_through=axis)
        validate_mesh(m.points, m.triangles, m.name)  # closed, outward oriented, manifold
        assert enclosed_volume(m.points, m.triangles) > 0
        # F(x) = sum (x_i / a_i)^2 evaluated at a node built by a scaling or a ray projection:
        # a handful of roundings of numbers <= 1, so |sqrt(F) - 1| stays within ~10 ulp
        # (2.2e-15); measured <= 3.3e-16 (all variants, levels 2 and 3)
        res = np.abs(np.sqrt(((m.points / axes) ** 2).sum(axis=1)) - 1.0)
        assert res.max() < 2.2e-15, (m.name, res.max())


@pytest.mark.parametrize("kind,ar", KINDS[:2])
@pytest.mark.parametrize("mapping", MESH_MAPPINGS)
def test_volume_converges_at_second_order(kind, ar, mapping):
    # an inscribed polyhedron with nodes on a smooth surface and quasi-uniform triangles of
    # size h misses the volume by O(h^2) (each flat triangle lies O(h^2) inside the surface);
    # each subdivision halves h.  Levels 2-4 and a tolerance of 0.25 on the fitted slope are
    # the suite's rule (docs/theory.md, "How we test"); measured 1.95-2.01 (levels 1-4)
    levels = (2, 3, 4)
    err = [abs(enclosed_volume(m.points, m.triangles) - 4.0 * np.pi / 3.0)
           for m in (spheroid(ar, L, kind, mapping=mapping) for L in levels)]
    assert_order([2.0 ** -L for L in levels], err, 2.0, 0.25,
                 "volume of an inscribed surface mesh: O(h^2); docs/theory.md, How we test")


@pytest.mark.parametrize("kind,ar", KINDS)
@pytest.mark.parametrize("level", (2, 3))
def test_area_equalised_has_more_equal_triangles(kind, ar, level):
    scaled = spheroid(ar, level, kind)
    eq = spheroid(ar, level, kind, mapping="area-equalised")
    # measured max/min (AR 2 prolate): scaled 2.41 / 2.52, area-equalised 1.12 / 1.06 at
    # levels 2 / 3; the claim is only that the relaxation lowers it, by a clear margin
    assert _ratio(eq) < 0.8 * _ratio(scaled), (_ratio(eq), _ratio(scaled))
    assert np.array_equal(eq.triangles, scaled.triangles)  # same connectivity


def test_defaults_are_the_historic_mesh_bitwise():
    for kind, ar in KINDS:
        axes = spheroid_semi_axes(ar, kind)
        for level in (0, 2):
            m = spheroid(ar, level, kind, mapping="scaled", axis_through="edge-midpoint")
            assert np.array_equal(m.points, icosphere(level).points * axes)
            assert np.array_equal(m.points, spheroid(ar, level, kind).points)
    assert np.array_equal(icosphere(2, axis_through="edge-midpoint").points, icosphere(2).points)


def test_historic_icosahedron_has_an_edge_midpoint_on_the_axis():
    ico = icosphere(0)
    assert not (np.hypot(ico.points[:, 0], ico.points[:, 1]) < ON_AXIS).any()  # no vertex
    e = edges(ico.triangles)
    mid = 0.5 * (ico.points[e[:, 0]] + ico.points[e[:, 1]])
    assert (np.hypot(mid[:, 0], mid[:, 1]) < ON_AXIS).sum() == 2  # one edge at each pole


@pytest.mark.parametrize("level", (0, 2))
@pytest.mark.parametrize("shape", ("sphere", "prolate", "oblate"))
@pytest.mark.parametrize("axis", AXIS_FEATURES)
def test_axis_feature(level, shape, axis):
    if shape == "sphere":
        m = icosphere(level, axis_through=axis)
    else:
        m = spheroid(2.0, level, shape, mapping="area-equalised" if level else "scaled",
                     axis_through=axis)
    r = np.hypot(m.points[:, 0], m.points[:, 1])
    on = np.flatnonzero(r < ON_AXIS)
    e = edges(m.triangles)
    mid = 0.5 * (m.points[e[:, 0]] + m.points[e[:, 1]])
    n_mid = (np.hypot(mid[:, 0], mid[:, 1]) < ON_AXIS).sum()
    c = m.points[m.triangles].mean(axis=1)
    n_face = (np.hypot(c[:, 0], c[:, 1]) < ON_AXIS).sum()
    if axis == "vertex":  # a 5-valent node at each pole
        assert len(on) == 2 and (_valence(m)[on] == 5).all()
    elif axis == "edge-midpoint" and level == 0:
        assert len(on) == 0 and n_mid == 2
    elif axis == "edge-midpoint":  # the midpoint became a 6-valent node
        assert len(on) == 2 and (_valence(m)[on] == 6).all()
    else:  # face-centre: the centres of two antipodal triangles
        assert len(on) == 0 and n_mid == 0 and n_face == 2
    assert sorted(np.sign(m.points[on, 2])) == ([-1.0, 1.0] if len(on) else [])


def test_on_a_sphere_the_axis_key_only_turns_the_mesh():
    ref = np.sort(edge_lengths(icosphere(2).points, icosphere(2).triangles))
    for axis in AXIS_FEATURES[1:]:
        m = icosphere(2, axis_through=axis)
        # same edge lengths to the round-off of one rotation (measured < 3e-16)
        assert np.allclose(np.sort(edge_lengths(m.points, m.triangles)), ref, rtol=0, atol=1e-14)
        assert np.abs(np.linalg.norm(m.points, axis=1) - 1).max() < 1e-15


def test_bad_arguments():
    with pytest.raises(ValueError, match="mapping"):
        spheroid(2.0, 1, mapping="stretched")
    with pytest.raises(ValueError, match="axis_through"):
        icosphere(1, axis_through="pole")


# --------------------------------------------------------------------------- scene keys
def test_scene_keys_load_and_build_a_model():
    from capsule_fem.model.model import build_model, reference_mesh, rotation_to_axis
    s = parse_scene({"capsule": {"mesh_level": 1, "mesh_mapping": "area-equalised",
                                 "mesh_axis_through": "vertex"}})
    assert (s.capsule.mesh_mapping, s.capsule.mesh_axis_through) == ("area-equalised", "vertex")
    ref = reference_mesh(s.capsule)  # built along z, then turned to orientation_deg
    want = spheroid(2.0, 1, mapping="area-equalised", axis_through="vertex")
    rot = rotation_to_axis(*s.capsule.orientation_deg)
    assert np.array_equal(ref.points, want.points @ rot.T)
    model = build_model(s)
    assert model.n_nodes == 42
    # a sphere: area-equalised moves nodes, vertex turns them
    sph = parse_scene({"capsule": {"shape": "sphere", "mesh_level": 2, "mesh_mapping": "area-equalised"}})
    assert _ratio(reference_mesh(sph.capsule)) < 0.9 * _ratio(icosphere(2))


def test_defaults_leave_the_resolved_scene_text_unchanged():
    text = scene_to_toml(parse_scene({}))
    assert "mesh_mapping" not in text and "mesh_axis_through" not in text
    s = parse_scene({"capsule": {"mesh_mapping": "projected", "mesh_axis_through": "face-centre"}})
    back = scene_from_toml(scene_to_toml(s))
    assert (back.capsule.mesh_mapping, back.capsule.mesh_axis_through) == ("projected", "face-centre")


def test_the_keys_cannot_change_on_resume():
    base = parse_scene({})
    other = parse_scene({"capsule": {"mesh_mapping": "projected"}})
    turned = parse_scene({"capsule": {"mesh_axis_through": "vertex"}})
    # both directions: a default key is left out of one dump
    assert any("capsule.mesh_mapping" in d for d in scene_differences(other, base))
    assert any("capsule.mesh_mapping" in d for d in scene_differences(base, other))
    assert any("capsule.mesh_axis_through" in d for d in scene_differences(base, turned))
    assert scene_differences(base, parse_scene({"capsule": {"mesh_mapping": "scaled"}})) == []


def test_bad_combinations_raise_scene_errors(tmp_path):
    from capsule_fem.mesh.files import save_mesh
    path = tmp_path / "ball.vtu"
    save_mesh(icosphere(1), path)
    for key, value in (("mesh_mapping", "projected"), ("mesh_axis_through", "vertex")):
        with pytest.raises(SceneError, match=rf"capsule\.{key}: applies to .*mesh file") as exc:
            parse_scene({"capsule": {"shape": str(path), key: value}})
        assert "\n" not in str(exc.value)
    # the defaults, spelled out, are fine with a mesh file
    parse_scene({"capsule": {"shape": str(path), "mesh_mapping": "scaled",
                             "mesh_axis_through": "edge-midpoint"}})
    with pytest.raises(SceneError, match=r"capsule\.mesh_mapping.*allowed: \"scaled\""):
        parse_scene({"capsule": {"mesh_mapping": "stretched"}})
    with pytest.raises(SceneError, match=r"capsule\.mesh_axis_through.*\"face-centre\""):
        parse_scene({"capsule": {"mesh_axis_through": "edge"}})


def test_sweep_run_identity_kept_by_the_defaults_and_changed_by_the_keys():
    from capsule_fem.sweep.spec import identity_hash, run_identity
    base = run_identity(parse_scene({}))
    assert "mesh_mapping" not in base["scene"]["capsule"]  # the ids of existing runs stay
    spelled = parse_scene({"capsule": {"mesh_mapping": "scaled", "mesh_axis_through": "edge-midpoint"}})
    assert identity_hash(run_identity(spelled)) == identity_hash(base)
    ids = {identity_hash(run_identity(parse_scene({"capsule": {"mesh_mapping": m}}))) for m in MESH_MAPPINGS}
    ids |= {identity_hash(run_identity(parse_scene({"capsule": {"mesh_axis_through": a}})))
            for a in AXIS_FEATURES[1:]}
    assert len(ids) == len(MESH_MAPPINGS) + len(AXIS_FEATURES) - 1
