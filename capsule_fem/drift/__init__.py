"""Orbit-drift maps: short probes from several orientations, the slow drift of theta_bar
against theta_bar, and its zeros (the fixed orbits, stable or unstable).

Above :mod:`capsule_fem.sweep` (the probes are a sweep on Dask), below :mod:`capsule_fem.cli`.
"""
from capsule_fem._lazy import exports

__getattr__, __dir__, __all__ = exports(__name__, {
    'probes': ['drift_map', 'DriftError', 'probe_sweep', 'measure_probe'],
    'rate': ['drift_rate', 'fixed_points', 'orbit_constant_deg', 'RateEstimate'],
    'plot': ['plot_drift'],
})
