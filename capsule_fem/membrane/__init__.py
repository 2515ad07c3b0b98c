"""Membrane mechanics: constitutive laws, the P1 finite-element assembly (scikit-fem),
Helfrich bending by the discrete Laplace-Beltrami operator, and the membrane load.
"""
from capsule_fem._lazy import exports
from capsule_fem._legacy import forwarder

__getattr__, __dir__, __all__ = exports(__name__, {
    'laws': ['MembraneLaw', 'Skalak', 'NeoHookean', 'Tension', 'invariants'],
    'membrane': ['Membrane'],
    'bending': ['Helfrich', 'Curvatures', 'discrete_curvatures', 'reference_bending', 'reference_curvatures'],
    'fem': ['ReferenceSurface', 'elastic_residual', 'elastic_energy', 'stiffness_matrix', 'surface_mesh', 'surface_basis'],
    'tangent': ['elastic_tangent', 'force_density_jacobian', 'SparsePlusLowRank'],
}, fallback=forwarder('membrane'))
