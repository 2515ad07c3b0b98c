"""Stokes flow: free-space Green's functions, imposed linear flows, and the
boundary-integral solver for a closed membrane at any viscosity ratio.
"""
from capsule_fem._lazy import exports
from capsule_fem._legacy import forwarder

__getattr__, __dir__, __all__ = exports(__name__, {
    'solver': ['StokesSolver'],
    'single_layer_density': ['SingleLayerDensitySolver'],
    'flows': ['LinearFlow', 'SimpleShear', 'PlanarExtension'],
    'quadrature': ['gauss_legendre_01'],
    'greens': ['stokeslet', 'stresslet', 'stokeslet_apply', 'stresslet_apply'],
}, fallback=forwarder('stokes'))
