"""The time loop: a scene in, a run directory out (diagnostics, VTK series, checkpoints,
summary), resumable.
"""
from capsule_fem._lazy import exports

__getattr__, __dir__, __all__ = exports(__name__, {
    'runner': ['run', 'Run', 'RunError', 'summarise'],
})
