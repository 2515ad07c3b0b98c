"""A run whose steps the shear cap sets: the stability trial of checks/stability_map.py (AR 2,
level 2, Ca 0.2, kB 0, lambda 1, 600 rest-shape steps) under a tolerance so loose that the
error controller never sets a step, for the tests of the schemes' error-control caps."""
from capsule_fem.mesh.shapes import spheroid
from capsule_fem.mesh.topology import shortest_edge
from capsule_fem.model.scene import parse_scene
from capsule_fem.run.runner import run


def cap_bound_run(out, scheme, capsule, flow, **time):
    """Run the trial into ``out`` with ``time.scheme = scheme`` and the ``time`` keys given
    (a dt_factor there replaces the scheme's default cap); returns the run's summary."""
    mesh = spheroid(2.0, 2)
    l_min = shortest_edge(mesh.points, mesh.triangles)
    base = {"capsule": {**capsule, "mesh_level": 2},
            "membrane": {"law": "skalak", "bending_modulus": 0.0},
            "flow": flow, "output": {"vtk_every": 0.0, "checkpoint_every": 0.0},
            "time": {"scheme": scheme, "tolerance": 1.0, **time}}
    dt = parse_scene(base).time.dt_factor * 0.2 * l_min
    base["time"]["t_end"] = 600 * dt
    base["output"]["diagnostics_every"] = 60 * dt
    return run(parse_scene(base), out, quiet=True)
