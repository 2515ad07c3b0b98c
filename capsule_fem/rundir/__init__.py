"""The run directory's one owner: its file names, the atomic-write scheme, the lock,
and the formats of the diagnostics (HDF5), the VTK series and the checkpoint.
"""
from capsule_fem._lazy import exports

__getattr__, __dir__, __all__ = exports(__name__, {
    'diagnostics': ['DiagnosticsFile', 'read_diagnostics', 'DIAGNOSTICS_ATTRS'],
    'vtk': ['VTKSeries', 'read_series'],
    'checkpoint': ['save_checkpoint', 'load_checkpoint', 'CheckpointError'],
    'atomic': ['write_json_atomic'],
})
