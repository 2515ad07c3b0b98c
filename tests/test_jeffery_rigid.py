"""The double layer on a non-spherical surface: a very viscous unloaded spheroid turns at
Jeffery's rate.

With no membrane load and lambda -> infinity the second-kind equation forces a rigid
motion, and a rigid prolate spheroid (aspect ratio r) with its axis in the shear plane at
angle psi from the flow direction turns at (Jeffery 1922)

    dpsi/dt = -(r^2 sin^2 psi + cos^2 psi) / (r^2 + 1)          (gammadot = 1),

-1/(r^2+1) along the flow and -r^2/(r^2+1) across it.  The sphere tests of test_stokes.py
cannot see an error in the double layer that vanishes by symmetry on a sphere; this one can.
"""
import numpy as np
import pytest

from capsule_fem.mesh.shapes import spheroid
from capsule_fem.stokes.solver import StokesSolver

from helpers.convergence import assert_order_above
from helpers.rigid import rigid_fit

R = 2.0
LAMBDA = 1.0e3


def _axis_rotation(axis):
    """Rotation taking the mesh symmetry axis z onto the unit vector ``axis``."""
    z = np.array([0.0, 0.0, 1.0])
    v = np.cross(z, axis)
    s, c = np.linalg.norm(v), float(z @ axis)
    vx = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + vx + vx @ vx * ((1 - c) / s**2)


def _omega_error(level, psi_deg):
    mesh = spheroid(R, level)
    a = np.radians(psi_deg)
    x = mesh.points @ _axis_rotation(np.array([np.cos(a), np.sin(a), 0.0])).T
    solver = StokesSolver(mesh.copy(points=x), LAMBDA)
    u = solver.velocity(x, np.zeros_like(x))
    U, omega, _ = rigid_fit(x, u)
    jeffery = -(R**2 * np.sin(a) ** 2 + np.cos(a) ** 2) / (R**2 + 1)
    return omega, U, jeffery


@pytest.mark.parametrize("psi_deg", [0.0, 90.0])
def test_viscous_spheroid_turns_at_jefferys_rate(psi_deg):
    omega, U, jeffery = _omega_error(2, psi_deg)
    # Seen 4.6e-5 (psi 0) and 4.4e-5 (psi 90) at 162 nodes when this test was written; the
    # bound 5e-4 leaves a factor 10 and is still 40x below the 2 % a wrong double-layer
    # weight on a non-spherical mode would give (the spectrum errors at level 2 are a few %).
    assert abs(omega[2] / jeffery - 1.0) < 5e-4
    # no spin about the other axes and no drift: symmetry of the shear flow about the centroid
    assert np.max(np.abs(omega[:2])) < 1e-6 and np.max(np.abs(U)) < 1e-6


def test_jeffery_rate_error_converges():
    # observed 4.6e-5 -> 4.5e-6 from 162 to 642 nodes (order ~3.3 in h); assert at least
    # second order (the double layer's observed order on the sphere, test_stokes.py): ratio > 4,
    # i.e. observed order > 2 with h halving from level 2 to 3.
    errors = []
    for level in (2, 3):
        omega, _, jeffery = _omega_error(level, 0.0)
        errors.append(abs(omega[2] / jeffery - 1.0))
    assert_order_above([2.0 ** -2, 2.0 ** -3], errors, 2.0,
                       "the double layer's observed order on the sphere (test_stokes.py)")
