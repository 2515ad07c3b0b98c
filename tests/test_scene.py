"""Scene files: the documented keys and defaults, validation messages, overrides, round trip."""
import sys
from pathlib import Path

import numpy as np
import pytest

from capsule_fem.model.scene import (Scene,
    SceneError,
    apply_overrides,
    load_scene,
    parse_scene,
    scene_to_toml)

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"

# the scene contract (keys and defaults) of docs/guide/scene-keys.md, written out so that a
# changed default fails here
CONTRACT = {
    "capsule": {"shape": "prolate", "aspect_ratio": 2.0, "mesh_level": 2, "orientation_deg": [90.0, 5.0]},
    "membrane": {"law": "skalak", "skalak_C": 10.0, "bending_modulus": 0.02, "spontaneous_curvature": "rest"},
    "flow": {"kind": "simple-shear", "capillary_number": 0.2, "viscosity_ratio": 1.0},
    "time": {"t_end": 200.0, "dt_factor": 0.02, "scheme": "ab2"},
    "output": {"dir": "runs/example", "diagnostics_every": 0.05, "vtk_every": 1.0, "checkpoint_every": 10.0},
}


def _write(tmp_path, text, name="scene.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_contract_keys_and_defaults():
    s = parse_scene({}).model_dump(mode="json")
    for sec, keys in CONTRACT.items():
        for k, v in keys.items():
            assert s[sec][k] == v, f"{sec}.{k}"


def test_contract_file_from_issue_parses(tmp_path):
    text = "\n".join(f"[{sec}]\n" + "\n".join(f"{k} = {_toml(v)}" for k, v in keys.items())
                     for sec, keys in CONTRACT.items())
    assert load_scene(_write(tmp_path, text)) == parse_scene({})


def _toml(v):
    if isinstance(v, str):
        return f'"{v}"'
    if isinstance(v, list):
        return "[" + ", ".join(map(str, v)) + "]"
    return str(v)


@pytest.mark.parametrize("data, key, allowed", [
    ({"capsule": {"colour": "red"}}, "capsule.colour", "shape, aspect_ratio"),
    ({"solver": {}}, "[solver]", "[capsule], [membrane]"),
    ({"flow": {"capillary_number": 0.0}}, "flow.capillary_number", "> 0"),
    ({"flow": {"capillary_number": -0.1}}, "flow.capillary_number", "> 0"),
    ({"flow": {"capillary_number": "0.2"}}, "flow.capillary_number", "number"),
    ({"flow": {"viscosity_ratio": 0.0}}, "flow.viscosity_ratio", "> 0"),
    ({"flow": {"kind": "poiseuille"}}, "flow.kind", "'simple-shear' or 'planar-extension'"),
    ({"capsule": {"aspect_ratio": 0.9}}, "capsule.aspect_ratio", ">= 1"),
    ({"capsule": {"aspect_ratio": float("nan")}}, "capsule.aspect_ratio", "finite"),
    ({"capsule": {"mesh_level": 9}}, "capsule.mesh_level", "0..5"),
    ({"capsule": {"mesh_level": 2.5}}, "capsule.mesh_level", "integer"),
    ({"capsule": {"orientation_deg": [90.0]}}, "capsule.orientation_deg", "[phi0, theta0]"),
    ({"capsule": {"shape": "cube"}}, "capsule.shape", '"sphere", "prolate", "oblate"'),
    ({"membrane": {"law": "hooke"}}, "membrane.law", "'skalak', 'neo-hookean' or 'tension'"),
    ({"membrane": {"bending_modulus": -1.0}}, "membrane.bending_modulus", ">= 0"),
    ({"membrane": {"spontaneous_curvature": "flat"}}, "membrane.spontaneous_curvature", '"rest" or a number'),
    ({"time": {"scheme": "rk4"}}, "time.scheme", "'ab2', 'ab3', 'abm4', 'ros2', 'ros34pw2' or 'rk2'"),
    ({"time": {"t_end": 0}}, "time.t_end", "> 0"),
    ({"time": {"volume_correction": "yes"}}, "time.volume_correction", "true | false"),
    ({"output": {"vtk_every": -1.0}}, "output.vtk_every", ">= 0"),
    ({"capsule": 3}, "[capsule]", "table"),
])
def test_bad_input_names_key_and_allowed_values(data, key, allowed):
    with pytest.raises(SceneError) as ei:
        parse_scene(data)
    msg = str(ei.value)
    assert key in msg and allowed in msg, msg
    assert "\n" not in msg  # one line for the CLI


def test_mesh_file_relative_to_scene_and_validated(tmp_path):
    from capsule_fem.mesh.surface import SurfaceMesh
    from capsule_fem.mesh.shapes import icosphere
    from capsule_fem.mesh.files import save_mesh
    sub = tmp_path / "meshes"
    sub.mkdir()
    save_mesh(icosphere(1), sub / "ball.vtu")
    s = load_scene(_write(tmp_path, '[capsule]\nshape = "meshes/ball.vtu"\n'))
    assert Path(s.capsule.shape) == (sub / "ball.vtu").resolve()
    # an open mesh (one triangle removed) fails validation with the key named
    m = icosphere(1)
    save_mesh(SurfaceMesh(m.points, m.triangles[1:]), sub / "open.vtu")
    with pytest.raises(SceneError, match=r"capsule\.shape: mesh file fails validation.*not closed"):
        load_scene(_write(tmp_path, '[capsule]\nshape = "meshes/open.vtu"\n'))
    with pytest.raises(SceneError, match=r"capsule\.shape.*no file"):
        load_scene(_write(tmp_path, '[capsule]\nshape = "meshes/missing.vtu"\n'))


def test_overrides_parse_toml_values_and_bare_strings(tmp_path):
    p = _write(tmp_path, "[time]\nt_end = 5.0\n")
    s = load_scene(p, ["time.t_end=20", "capsule.shape=sphere", "capsule.orientation_deg=[0, 45]",
                       "time.volume_correction=true", 'membrane.law="neo-hookean"',
                       "membrane.spontaneous_curvature=0.5"])
    assert s.time.t_end == 20.0 and s.capsule.shape == "sphere"
    assert s.capsule.orientation_deg == [0.0, 45.0] and s.time.volume_correction is True
    assert s.membrane.law == "neo-hookean" and s.membrane.spontaneous_curvature == 0.5


@pytest.mark.parametrize("item, match", [
    ("time.t_end", "section.key=value"),
    ("t_end=3", "exactly one dot"),
    ("timing.t_end=3", "unknown section 'timing'"),
    ("time.t_stop=3", r"unknown key time\.t_stop"),
    ("flow.capillary_number=-1", r"flow\.capillary_number: must be > 0"),
])
def test_bad_overrides(tmp_path, item, match):
    with pytest.raises(SceneError, match=match):
        load_scene(_write(tmp_path, ""), [item])


def test_bad_files(tmp_path):
    with pytest.raises(SceneError, match="not found"):
        load_scene(tmp_path / "nope.toml")
    with pytest.raises(SceneError, match="not valid TOML"):
        load_scene(_write(tmp_path, "[capsule\nshape = 1"))


def test_round_trip_through_toml():
    s = parse_scene({"capsule": {"shape": "oblate", "aspect_ratio": 3.0, "orientation_deg": [10.0, 20.0]},
                     "membrane": {"law": "neo-hookean", "spontaneous_curvature": -0.25},
                     "time": {"scheme": "rk2", "volume_correction": True}})
    back = parse_scene(tomllib.loads(scene_to_toml(s)))
    assert back == s
    assert scene_to_toml(back) == scene_to_toml(s)


def test_apply_overrides_does_not_mutate_input():
    raw = {"time": {"t_end": 1.0}}
    out = apply_overrides(raw, ["time.t_end=2"])
    assert raw["time"]["t_end"] == 1.0 and out["time"]["t_end"] == 2


@pytest.mark.parametrize("name", ["prolate_shear.toml", "spherical_capsule.toml", "drop.toml"])
def test_examples_are_valid(name):
    s = load_scene(EXAMPLES / name)
    assert isinstance(s, Scene)


def test_prolate_example_is_the_papers_case():
    # paper Sec. III.A: AR = 2, kB = 0.02, lambda = 1, Ca = 0.2, Skalak C = 10, 162 nodes
    s = load_scene(EXAMPLES / "prolate_shear.toml")
    assert (s.capsule.shape, s.capsule.aspect_ratio, s.capsule.mesh_level) == ("prolate", 2.0, 2)
    assert (s.membrane.law, s.membrane.skalak_C, s.membrane.bending_modulus) == ("skalak", 10.0, 0.02)
    assert (s.flow.capillary_number, s.flow.viscosity_ratio) == (0.2, 1.0)
    assert np.allclose(s.capsule.orientation_deg, [90.0, 5.0])
    assert load_scene(EXAMPLES / "drop.toml").is_drop
