"""The module paths of capsule-fem 0.1 (one flat package), kept working.

0.2 moved every module into a subpackage by concern (CHANGELOG.md lists the moves).  An
import of an old path, ``import capsule_fem.geometry`` or ``from capsule_fem.runner import
run``, still works: it yields a small module that hands each name on from its new home and
emits a :class:`DeprecationWarning` naming that home.  The front door
(``from capsule_fem import icosphere``) is the stable way and warns about nothing.
"""
from __future__ import annotations

import importlib
import importlib.abc
import importlib.machinery
import sys
import types
import warnings

# old module -> its new home (where the names not listed in SPLIT went)
MOVED = {
    "geometry": "mesh.surface", "_geometry_kernels": "mesh.primitives",
    "laws": "membrane.laws", "fem": "membrane.fem", "bending": "membrane.bending",
    "membrane": "membrane.membrane", "_membrane_kernels": "membrane._kernels",
    "kernels": "stokes.greens", "flows": "stokes.flows", "stokes": "stokes.solver",
    "_gmres": "stokes.gmres", "_fmm": "stokes._fmm", "_bim_kernels": "stokes._kernels",
    "dynamics": "stepping.integrators", "_step_kernels": "stepping._kernels",
    "scene": "model.scene", "model": "model.model", "kinematics": "model.motion",
    "checkpoint": "rundir.checkpoint", "io": "rundir.diagnostics", "runner": "run.runner",
    "analysis": "post.shape", "orbits": "post.orbits", "rheology": "post.rheology",
    "render": "pictures.render", "sequence": "pictures.sequence", "plots": "pictures.plots",
    "sweep": "sweep.spec", "sweep_task": "sweep.task", "sweep_results": "sweep.results",
    "sweep_run": "sweep.execute", "cli": "cli.main", "cli_analysis": "cli.analyze",
    "cli_pictures": "cli.pictures", "cli_sweep": "cli.sweep",
}
# names that left their module's new home: old module -> {name: new module}
SPLIT = {
    "stokes": dict.fromkeys(["vertex_rings", "near_triangles", "near_vertices", "near_nodes",
                             "one_rings"], "mesh.topology") | {"gauss_legendre_01": "stokes.quadrature"},
    "geometry": dict.fromkeys(["edges", "edge_lengths", "shortest_edge"], "mesh.topology")
    | dict.fromkeys(["MeshError", "validate_mesh"], "mesh.validation")
    | dict.fromkeys(["icosphere", "spheroid_semi_axes", "spheroid"], "mesh.shapes")
    | dict.fromkeys(["load_mesh", "save_mesh", "shipped_mesh_path", "write_shipped_meshes",
                     "MESH_DIR"], "mesh.files"),
    "kinematics": dict.fromkeys(["umbrella_operator", "incidence_operator"], "mesh.topology")
    | dict.fromkeys(["locate_on_surface", "interpolate_on_surface"], "model.markers"),
    "analysis": {"marker_nodes": "model.markers"},
    "_geometry_kernels": {"particle_stress_sums": "post._kernels"},
    "_step_kernels": dict.fromkeys(["shortest_edge", "remove_volume_flux"], "model._kernels"),
    "dynamics": dict.fromkeys(["InstabilityError", "OSCILLATION_RATIO", "OSCILLATION_STEPS",
                               "Guards"], "stepping.guards")
    | dict.fromkeys(["BENDING_DT_FACTOR", "adaptive_dt", "land_on_event"], "stepping.timestep"),
    "io": {"write_json_atomic": "rundir.atomic", "VTKSeries": "rundir.vtk", "read_series": "rundir.vtk"},
    "cli_analysis": dict.fromkeys(["REQUIRED", "AnalyzeError", "analyze_run"], "post.analyze"),
}
# old modules whose name is now a subpackage: the package forwards the old module's names
PACKAGES = {"membrane", "stokes", "model", "sweep", "cli"}


def new_home(old: str, name: str) -> str:
    """Full name of the module that now defines ``capsule_fem.<old>.<name>``."""
    return "capsule_fem." + SPLIT.get(old, {}).get(name, MOVED[old])


def forwarder(old: str):
    """A module ``__getattr__`` handing the names of old module ``old`` on, with a warning."""
    def __getattr__(name: str):
        if name.startswith("__"):
            raise AttributeError(name)
        home = new_home(old, name)
        try:
            value = getattr(importlib.import_module(home), name)
        except AttributeError:
            raise AttributeError(f"module 'capsule_fem.{old}' has no attribute {name!r}") from None
        warnings.warn(f"capsule_fem.{old}.{name} moved to {home}.{name} (capsule-fem 0.2; "
                      "see CHANGELOG.md)", DeprecationWarning, stacklevel=2)
        return value
    return __getattr__


class _Loader(importlib.abc.Loader):
    def create_module(self, spec):
        return None

    def exec_module(self, module):
        old = module.__name__.rpartition(".")[2]
        module.__getattr__ = forwarder(old)
        module.__doc__ = f"Moved in capsule-fem 0.2: see {new_home(old, '')} (CHANGELOG.md)."


class _Finder(importlib.abc.MetaPathFinder):
    def find_spec(self, fullname, path, target=None):
        pkg, _, old = fullname.rpartition(".")
        if pkg != "capsule_fem" or old not in MOVED or old in PACKAGES:
            return None
        return importlib.machinery.ModuleSpec(fullname, _Loader())


def install() -> None:
    if not any(isinstance(f, _Finder) for f in sys.meta_path):
        sys.meta_path.append(_Finder())


def old_module(name: str) -> types.ModuleType:
    """``capsule_fem.<name>`` for an old flat module name (``from capsule_fem import geometry``)."""
    return importlib.import_module(f"capsule_fem.{name}")
