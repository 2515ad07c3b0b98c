"""After the run: shape measures, orbit analysis (theta_bar, plateau, periods, orbit
modes), rheology (period-averaged [eta], N1, N2) and the analysis of a run directory.
"""
from capsule_fem._lazy import exports

__getattr__, __dir__, __all__ = exports(__name__, {
    'shape': ['orientation_angles', 'taylor_deformation', 'inclination_angle', 'shape_measures', 'particle_stress', 'intrinsic_viscosity_and_normal_stresses', 'running_average', 'principal_axes', 'long_axis'],
    'orbits': ['theta_bar', 'plateau', 'classify_orbit', 'analyze_orbit', 'orbit_period', 'OrbitThresholds'],
    'rheology': ['period_average', 'rheology_averages'],
    'analyze': ['analyze_run', 'AnalyzeError'],
})
