"""The names of the files in a run directory, in one place.

::

    DIR/scene.toml          the resolved scene (written when a run, or a resumed segment, starts)
    DIR/diagnostics.h5      a row every output.diagnostics_every (HDF5, SWMR)
    DIR/vtk/capsule.pvd     + capsule_NNNNNN.vtp frames every output.vtk_every (if > 0)
    DIR/vtk/markers.pvd     + markers_NNNNNN.vtp: the marker points
    DIR/checkpoint.npz      every output.checkpoint_every and at the end
    DIR/last_good.npz       only after an InstabilityError: the last good state
    DIR/summary.json        at the end of a completed run
    DIR/.lock               the advisory lock of the run using DIR (holds its pid)
    DIR/analysis.json       written by ``capsule-fem analyze`` (and by a sweep for each run)
    DIR/sweep_run.json      a sweep's record of its attempts at this run
"""
from __future__ import annotations

SCENE = "scene.toml"
DIAGNOSTICS = "diagnostics.h5"
CHECKPOINT = "checkpoint.npz"
LAST_GOOD = "last_good.npz"
SUMMARY = "summary.json"
VTK_DIR = "vtk"
LOCK = ".lock"
ANALYSIS = "analysis.json"    # written by capsule-fem analyze (and by sweeps)
SWEEP_STATUS = "sweep_run.json"  # a sweep's record of its attempts at the run
CAPSULE_SERIES = "capsule"      # vtk/capsule.pvd
MARKER_SERIES = "markers"       # vtk/markers.pvd

# what a run writes; a directory holding any of these holds a run
RUN_FILES = (SCENE, DIAGNOSTICS, CHECKPOINT, LAST_GOOD, SUMMARY, VTK_DIR)

__all__ = ["SCENE", "DIAGNOSTICS", "CHECKPOINT", "LAST_GOOD", "SUMMARY", "VTK_DIR", "LOCK",
           "ANALYSIS", "SWEEP_STATUS", "CAPSULE_SERIES", "MARKER_SERIES", "RUN_FILES"]
