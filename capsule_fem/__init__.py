"""capsule-fem: deformable capsules in Stokes flow.

Membrane mechanics by P1 finite elements (scikit-fem) on triangulated surfaces, Helfrich
bending by a discrete Laplace-Beltrami operator, a Numba boundary-integral Stokes solver,
adaptive Adams-Bashforth stepping, and orbit and rheology analysis.

Units: lengths in a (the equal-volume radius), time in 1/gammadot, tractions in
mu*gammadot, membrane moduli in units of G (docs/theory.md).

This module is the front door: every name a script needs, loaded on first use so that
``import capsule_fem`` stays cheap::

    import capsule_fem as cf
    scene = cf.load_scene("examples/prolate_shear.toml", ["time.t_end=20"])
    summary = cf.run(scene, "runs/x")

The subpackages, one concern each: ``mesh`` (surfaces, topology, files), ``membrane``
(laws, finite elements, bending), ``stokes`` (Green's functions, flows, the boundary-integral
solver), ``stepping`` (integrators, guards, time step), ``model`` (scene, model, node motion,
markers), ``rundir`` (the run directory's files), ``run`` (the time loop), ``post`` (shape,
orbits, rheology), ``pictures``, ``sweep``, ``drift`` (orbit-drift maps) and ``cli``.
"""
from __future__ import annotations

import importlib

from . import _legacy

__version__ = "0.2.0"

# front-door name -> module that defines it
_FRONT = {
    # scenes, models, runs
    "load_scene": "model.scene", "parse_scene": "model.scene", "Scene": "model.scene",
    "SceneError": "model.scene", "scene_to_toml": "model.scene",
    "build_model": "model.model", "Model": "model.model",
    "run": "run.runner", "Run": "run.runner", "RunError": "run.runner",
    "InstabilityError": "stepping.guards",
    # meshes
    "SurfaceMesh": "mesh.surface", "icosphere": "mesh.shapes", "spheroid": "mesh.shapes",
    "load_mesh": "mesh.files", "save_mesh": "mesh.files", "MeshError": "mesh.validation",
    "validate_mesh": "mesh.validation",
    "enclosed_volume": "mesh.surface", "surface_area": "mesh.surface",
    # membrane mechanics
    "Skalak": "membrane.laws", "NeoHookean": "membrane.laws", "Tension": "membrane.laws",
    "MembraneLaw": "membrane.laws", "Membrane": "membrane.membrane", "Helfrich": "membrane.bending",
    "discrete_curvatures": "membrane.bending",
    # Stokes flow
    "StokesSolver": "stokes.solver", "SimpleShear": "stokes.flows",
    "PlanarExtension": "stokes.flows", "LinearFlow": "stokes.flows",
    # the run directory
    "read_diagnostics": "rundir.diagnostics", "read_series": "rundir.vtk",
    "load_checkpoint": "rundir.checkpoint", "CheckpointError": "rundir.checkpoint",
    # analysis
    "orientation_angles": "post.shape", "taylor_deformation": "post.shape",
    "inclination_angle": "post.shape", "particle_stress": "post.shape",
    "intrinsic_viscosity_and_normal_stresses": "post.shape", "running_average": "post.shape",
    "theta_bar": "post.orbits", "plateau": "post.orbits", "classify_orbit": "post.orbits",
    "analyze_orbit": "post.orbits", "orbit_period": "post.orbits",
    "period_average": "post.rheology", "rheology_averages": "post.rheology",
    "analyze_run": "post.analyze", "AnalyzeError": "post.analyze",
    # pictures
    "render_mesh": "pictures.render", "snapshot": "pictures.render",
    "check_renderer": "pictures.render", "RendererUnavailable": "pictures.render",
    "sequence_image": "pictures.sequence", "load_frames": "pictures.sequence",
    "write_movie": "pictures.sequence", "plot_run": "pictures.plots",
    "plot_theta_bar": "pictures.plots", "plot_bifurcation": "pictures.plots",
    # sweeps, and orbit-drift maps (sweeps of short probes)
    "load_sweep": "sweep.spec", "SweepError": "sweep.spec", "run_sweep": "sweep.execute",
    "drift_map": "drift.probes", "DriftError": "drift.probes",
}

__all__ = sorted(_FRONT) + ["__version__"]

_legacy.install()


def __getattr__(name: str):
    if name in _FRONT:
        value = getattr(importlib.import_module(f"capsule_fem.{_FRONT[name]}"), name)
        globals()[name] = value
        return value
    if name in _legacy.MOVED and name not in _legacy.PACKAGES:
        return _legacy.old_module(name)      # from capsule_fem import geometry (0.1 paths)
    raise AttributeError(f"module 'capsule_fem' has no attribute {name!r}")


def __dir__():
    return __all__
