"""The house rules, read from the package's own imports (the architecture issue, CHANGELOG 0.2).

* the subpackages stand in layers and import only from lower ones (LAYERS below);
* nothing in the library imports ``cli/``;
* a private kernel module (``_kernels``, ``_fmm``) is imported only inside its own subpackage;
* no module reaches into another object's private attributes;
* every published name is in the front door, and the 0.1 module paths still import.

These read the source with ``ast``: no module is imported to check the import rules.
"""
from __future__ import annotations

import ast
import importlib
import warnings
from pathlib import Path

import pytest

import capsule_fem

PACKAGE = Path(capsule_fem.__file__).resolve().parent

# a subpackage may import only from subpackages of a lower layer (or its own)
LAYERS = {
    "mesh": 0,
    "membrane": 1, "stokes": 1, "stepping": 1, "rundir": 1,
    "post": 2,
    "model": 3, "pictures": 3,
    "run": 4,
    "sweep": 5,
    "drift": 6,
    "cli": 7,
}
PRIVATE_KERNELS = ("_kernels", "_fmm")


def _modules():
    for path in sorted(PACKAGE.rglob("*.py")):
        rel = path.relative_to(PACKAGE.parent).with_suffix("")
        parts = list(rel.parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
            package = ".".join(parts)
        else:
            package = ".".join(parts[:-1])
        yield path, ".".join(parts), package


def _imports(path: Path, package: str):
    """(line, imported module) for every import in the file, relative ones resolved."""
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield node.lineno, a.name
        elif isinstance(node, ast.ImportFrom):
            mod = node.module or ""
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                mod = ".".join(base + ([mod] if mod else []))
            yield node.lineno, mod
            for a in node.names:          # from capsule_fem.stokes import _kernels
                yield node.lineno, f"{mod}.{a.name}"


def _subpackage(module: str):
    parts = module.split(".")
    return parts[1] if len(parts) > 1 and parts[0] == "capsule_fem" and parts[1] in LAYERS else None


ALL = list(_modules())


def test_every_subpackage_has_a_layer():
    found = {p.name for p in PACKAGE.iterdir() if (p / "__init__.py").exists()}
    assert found == set(LAYERS), found ^ set(LAYERS)


@pytest.mark.parametrize("path,module,package", ALL, ids=[m for _, m, _ in ALL])
def test_imports_go_down_the_layers(path, module, package):
    here = _subpackage(module)
    if here is None:                      # capsule_fem/__init__, _legacy, _lazy, __main__
        return
    for line, target in _imports(path, package):
        there = _subpackage(target)
        if there is None or there == here:
            continue
        assert LAYERS[there] < LAYERS[here], (
            f"{module}:{line} imports {target}: {here} (layer {LAYERS[here]}) may import only "
            f"lower layers, {there} is layer {LAYERS[there]}")


@pytest.mark.parametrize("path,module,package", ALL, ids=[m for _, m, _ in ALL])
def test_library_never_imports_the_cli(path, module, package):
    if module.startswith("capsule_fem.cli") or module == "capsule_fem.__main__":
        return
    for line, target in _imports(path, package):
        assert not (target == "capsule_fem.cli" or target.startswith("capsule_fem.cli.")), \
            f"{module}:{line} imports the command line ({target})"


@pytest.mark.parametrize("path,module,package", ALL, ids=[m for _, m, _ in ALL])
def test_private_kernels_stay_in_their_subpackage(path, module, package):
    here = _subpackage(module)
    for line, target in _imports(path, package):
        parts = target.split(".")
        if len(parts) >= 3 and parts[2] in PRIVATE_KERNELS:
            assert parts[1] == here, f"{module}:{line} imports {target}, private to capsule_fem.{parts[1]}"


def _own_attributes(tree) -> set[str]:
    """Names this file defines as attributes: self.X = ..., class-level X, dataclass fields."""
    own = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute) and isinstance(node.ctx, ast.Store):
            own.add(node.attr)
        elif isinstance(node, ast.ClassDef):
            for stmt in node.body:
                if isinstance(stmt, ast.AnnAssign) and isinstance(stmt.target, ast.Name):
                    own.add(stmt.target.id)
                elif isinstance(stmt, ast.Assign):
                    own.update(t.id for t in stmt.targets if isinstance(t, ast.Name))
                elif isinstance(stmt, (ast.FunctionDef, ast.AsyncFunctionDef)):
                    own.add(stmt.name)
    return own


@pytest.mark.parametrize("path,module,package", ALL, ids=[m for _, m, _ in ALL])
def test_no_module_touches_private_attributes_of_others(path, module, package):
    tree = ast.parse(path.read_text())
    own = _own_attributes(tree)
    for node in ast.walk(tree):
        if not (isinstance(node, ast.Attribute) and node.attr.startswith("_")
                and not node.attr.startswith("__")):
            continue
        if isinstance(node.value, ast.Name) and node.value.id in ("self", "cls"):
            continue
        assert node.attr in own, (f"{module}:{node.lineno} reads {ast.unparse(node)}, a private "
                                  "attribute this module does not define")


# the Python names earlier issues published, each from the front door
PUBLISHED = ["load_scene", "build_model", "run", "icosphere", "spheroid", "load_mesh", "Skalak",
             "NeoHookean", "Tension", "Membrane", "StokesSolver", "SimpleShear",
             "PlanarExtension", "read_diagnostics", "orientation_angles", "taylor_deformation",
             "inclination_angle", "particle_stress", "analyze_orbit", "rheology_averages",
             "analyze_run", "render_mesh", "snapshot", "plot_run", "load_sweep"]


@pytest.mark.parametrize("name", PUBLISHED)
def test_front_door_has_every_published_name(name):
    with warnings.catch_warnings():
        warnings.simplefilter("error")    # the front door never warns
        assert getattr(capsule_fem, name) is not None
    assert name in capsule_fem.__all__


# the 0.1 paths of the README's Python interface: (old module, name, the object's new home)
OLD_PATHS = [("geometry", "spheroid", "capsule_fem.mesh.shapes"),
             ("geometry", "SurfaceMesh", "capsule_fem.mesh.surface"),
             ("laws", "Skalak", "capsule_fem.membrane.laws"),
             ("runner", "run", "capsule_fem.run.runner"),
             ("scene", "load_scene", "capsule_fem.model.scene"),
             ("io", "read_diagnostics", "capsule_fem.rundir.diagnostics"),
             ("flows", "SimpleShear", "capsule_fem.stokes.flows"),
             ("analysis", "marker_nodes", "capsule_fem.model.markers"),
             ("dynamics", "InstabilityError", "capsule_fem.stepping.guards"),
             ("stokes", "near_nodes", "capsule_fem.mesh.topology")]


@pytest.mark.parametrize("old,name,home", OLD_PATHS)
def test_old_module_paths_still_import_with_a_warning(old, name, home):
    module = importlib.import_module(f"capsule_fem.{old}")
    with pytest.warns(DeprecationWarning, match=home.replace(".", r"\.")):
        value = getattr(module, name)
    assert value is getattr(importlib.import_module(home), name)


def test_readme_style_imports_of_old_modules():
    with pytest.warns(DeprecationWarning):
        from capsule_fem import geometry, membrane, stokes
        assert geometry.icosphere(1).points.shape == (42, 3)
    assert membrane.Membrane is capsule_fem.Membrane          # packages hand their names on
    assert stokes.StokesSolver is capsule_fem.StokesSolver


def test_shipped_meshes_are_package_data():
    from importlib import resources
    names = {p.name for p in (resources.files("capsule_fem") / "meshes").iterdir()}
    assert {f"icosphere_L{k}.vtu" for k in range(6)} <= names
