"""What a run records, as observers behind one small interface.

An observer has a ``name``, a :class:`~capsule_fem.run.events.Schedule` and
``fire(segment, t)``; the loop fires the due ones in the order diagnostics, VTK,
checkpoint.  Observers take the velocity from ``Model.observe``, which leaves the Stokes
solver's warm start untouched and hands its result to the step that starts at the
recorded state, so a run's states do not depend on what it records.
"""
from __future__ import annotations

import math

import numpy as np

from capsule_fem.mesh.surface import enclosed_volume, surface_area
from capsule_fem.rundir.names import CHECKPOINT
from capsule_fem.stepping.guards import InstabilityError
from capsule_fem.stepping.timestep import adaptive_dt

from .events import Schedule

__all__ = ["Observer", "Diagnostics", "VTKFrames", "Checkpoints", "diagnostics_record",
           "check_record_finite"]

# orientation angles are NaN by design for a round shape (no long axis); everything else
# in a diagnostics record must be finite
_MAY_BE_NAN = ("theta_deg", "phi_deg", "inclination_deg")


class Observer:
    """Fires on its schedule; ``fire`` advances the schedule past ``t``."""

    name = "observer"

    def __init__(self, every: float):
        self.schedule = Schedule(every)

    def fire(self, segment, t: float) -> None:  # pragma: no cover - interface
        raise NotImplementedError


def diagnostics_record(model, scene, state, t: float, V0: float, interpolated: bool = False,
                       solve: bool = False) -> dict:
    """One row of diagnostics.h5 at ``state`` (see capsule_fem.rundir.diagnostics for the
    datasets); ``_energy_total`` is for the energy guard and is not stored.  ``interpolated``:
    ``state`` is a step's dense output, not a state of the trajectory, and the velocity comes
    from Model.interpolated_observe (no solve, unless ``solve``: ABM4's dense output)."""
    from capsule_fem.post.shape import particle_stress, shape_measures

    tri = model.triangles
    nodes = model.nodes(state)
    f, u = model.interpolated_observe(nodes, t, solve) if interpolated else model.observe(nodes, t)
    shape = shape_measures(nodes, tri)   # one gyration tensor for the four shape columns
    e = model.membrane.energy(nodes)
    e_shear = e.get("tension", e["shear"]) if model.is_drop else e["shear"]
    e_bend = e.get("bending", 0.0)
    vol = enclosed_volume(nodes, tri)
    return {
        "t": float(t),
        "theta_deg": shape["theta_deg"],
        "phi_deg": shape["phi_deg"],
        "taylor_deformation": shape["taylor_deformation"],
        "inclination_deg": shape["inclination_deg"],
        "volume": vol,
        "area": surface_area(nodes, tri),
        "energy_shear": float(e_shear),
        "energy_bending": float(e_bend),
        # the adaptive step at this state (dt_factor Ca l_min, capped), not the
        # shortened step that landed on this record's time
        "dt": float(adaptive_dt(model.shortest_edge(state), model.capillary_number,
                                scene.time.dt_factor, model.bending_modulus,
                                scene.time.bending_dt_factor, scene.time.max_dt)),
        # relative volume change per unit time since t = 0 (0 at t = 0)
        "volume_drift_rate": (vol / V0 - 1.0) / t if t > 0 else 0.0,
        "particle_stress": particle_stress(nodes, tri, f, u, model.viscosity_ratio),
        "markers": np.array(model.markers(state)),
        "_energy_total": float(e_shear + e_bend),
    }


def check_record_finite(rec: dict, t: float) -> None:
    """InstabilityError naming the first non-finite field of a diagnostics record."""
    for k, v in rec.items():
        if k in _MAY_BE_NAN:
            continue
        # most fields are Python floats: math.isfinite is ~20x cheaper than the array test
        if not (math.isfinite(v) if type(v) is float else np.all(np.isfinite(np.asarray(v, float)))):
            raise InstabilityError(f"non-finite {k} in the diagnostics record", t)


class Diagnostics(Observer):
    """A row of diagnostics.h5; the energy guard; the last good state; ``on_record``."""

    name = "diagnostics"

    def __init__(self, every: float, file, on_record=None):
        super().__init__(every)
        self.file = file
        self.on_record = on_record

    def fire(self, segment, t: float) -> None:
        self._record(segment, diagnostics_record(segment.model, segment.scene, segment.state, t,
                                                 segment.V0), t, t)

    def fire_interpolated(self, segment, t: float, state) -> None:
        """The record at time ``t`` inside the step that just ended at ``segment.t``, from that
        step's dense output ``state`` (output.interpolate_diagnostics); the last good state
        stays the trajectory's (the step's end)."""
        if segment.model.is_drop:      # markers back onto the interpolated surface
            state = segment.model.project_markers(np.array(state))
        rec = diagnostics_record(segment.model, segment.scene, state, t, segment.V0, interpolated=True,
                                 solve=segment.integ.interpolated_records_solve)
        self._record(segment, rec, t, segment.t)

    def _record(self, segment, rec: dict, t: float, t_good: float) -> None:
        segment.guards.check_energy(rec.pop("_energy_total"), t)
        check_record_finite(rec, t)   # no NaN ever reaches diagnostics.h5
        self.file.append(rec)
        self.schedule.advance_past(t)
        segment.remember_good(t_good)
        if self.on_record is not None:
            self.on_record(segment.run, rec)


class VTKFrames(Observer):
    """A frame of vtk/capsule.pvd (velocity, load, curvature, tensions) and vtk/markers.pvd."""

    name = "vtk"

    def __init__(self, every: float, capsule_series, marker_series):
        super().__init__(every)
        self.capsule, self.markers = capsule_series, marker_series

    def fire(self, segment, t: float) -> None:
        model = segment.model
        nodes = model.nodes(segment.state)
        f, u = model.observe(nodes, t)
        mem = model.membrane
        pt = mem.principal_tensions(nodes)
        self.capsule.write(t, nodes, model.triangles,
                           point_data={"velocity": u, "force_density": f,
                                       "mean_curvature": mem.mean_curvature(nodes)},
                           cell_data={"tension_1": pt[:, 0], "tension_2": pt[:, 1]})
        mk = np.array(model.markers(segment.state))
        self.markers.write(t, mk, None, point_data={"marker_id": np.arange(len(mk), dtype=float)})
        self.schedule.advance_past(t)

    def sync(self) -> None:
        self.capsule.sync()
        self.markers.sync()


class Checkpoints(Observer):
    """checkpoint.npz, replaced atomically."""

    name = "checkpoint"

    def fire(self, segment, t: float) -> None:
        self.schedule.advance_past(t)
        segment.checkpoint(CHECKPOINT, segment.snapshot(t))
