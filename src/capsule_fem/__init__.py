"""capsule-fem: deformable capsules in Stokes flow.

Membrane mechanics by P1 finite elements (scikit-fem) on triangulated surfaces,
Helfrich bending by discrete Laplace-Beltrami operators, a Numba boundary-integral
Stokes solver, adaptive Adams-Bashforth stepping and orbit/rheology analysis.

Units: length a (equal-volume radius), time 1/gammadot, traction mu*gammadot;
membrane moduli in units of G (see DESIGN notes in the README).
"""
__version__ = "0.1.0"
