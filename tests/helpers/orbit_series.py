"""Synthetic orientation and marker series for the orbit-analysis tests.

Jeffery orbits of a rigid spheroid (Jeffery 1922, Proc. R. Soc. Lond. A 102, 161-179) in
``u = (y, 0, 0)`` with our angles (docs/theory.md "Units and conventions": theta from the vorticity axis z,
phi from y towards x).  Jeffery's equation ``p' = W p + B (E p - (p.E.p) p)``,
``B = (r^2 - 1)/(r^2 + 1)``, gives

    phi' = (r^2 cos^2 phi + sin^2 phi) / (r^2 + 1),
    theta' = (B / 4) sin(2 theta) sin(2 phi).

With ``tan phi = r tan psi`` the first becomes ``psi' = r / (r^2 + 1)``, so
``psi = 2 pi t / T + psi0`` with ``T = 2 pi (r + 1/r)``, and the second integrates to the
orbit ``tan theta = C r / sqrt(r^2 cos^2 phi + sin^2 phi) = C sqrt(cos^2 psi + r^2 sin^2 psi)``
(C the orbit constant: C = 0 log-rolling along z, C = inf tumbling in the shear plane).
``test_orbits.test_jeffery_closed_form_solves_jeffery_equation`` checks this against a
numerical integration of Jeffery's equation.
"""
import numpy as np

from capsule_fem.post.shape import axis_angles
from capsule_fem.mesh.shapes import spheroid_semi_axes


def jeffery_period(r):
    return 2.0 * np.pi * (r + 1.0 / r)


def jeffery_axis(t, r, C, psi0=0.3):
    """Unit long axis (n, 3) of the Jeffery orbit (r, C) at times t (continuous sign)."""
    psi = 2.0 * np.pi * np.asarray(t, float) / jeffery_period(r) + psi0
    phi = np.arctan2(r * np.sin(psi), np.cos(psi))
    if np.isinf(C):
        th = np.full_like(psi, np.pi / 2)
    else:
        th = np.arctan(C * np.sqrt(np.cos(psi) ** 2 + r ** 2 * np.sin(psi) ** 2))
    return np.stack([np.sin(th) * np.sin(phi), np.sin(th) * np.cos(phi), np.cos(th)], axis=1)


def angles_of(p):
    """(theta_deg, phi_deg) in the runner's convention (analysis.axis_angles)."""
    a = np.array([axis_angles(q) for q in p])
    return a[:, 0], a[:, 1]


def _perp_frame(p):
    """Unit q, s with (p, q, s) orthonormal; q = z x p normalised (x if p || z)."""
    q = np.cross(np.array([0.0, 0.0, 1.0]), p)
    n = np.linalg.norm(q, axis=1)
    q[n < 1e-12] = [1.0, 0.0, 0.0]
    q /= np.linalg.norm(q, axis=1)[:, None]
    s = np.cross(p, q)
    return q, s


def rigid_markers(p, ar):
    """Markers that move with the body: tips at +-a1 p, equator points at a2 (+-q, +-s).
    (For a rigid body the equator points also spin about p; the classifier only uses the
    tips, so that spin is not modelled.)"""
    a2, _, a1 = spheroid_semi_axes(ar)
    q, s = _perp_frame(p)
    return np.stack([a1 * p, -a1 * p, a2 * q, a2 * s, -a2 * q, -a2 * s], axis=1)


def tank_treading_markers(p, ar, chi):
    """Markers on a membrane that rotates around the shape by the angle chi(t) in the
    plane of p and q (= z x p): tip k at a1 cos(chi_k) p + a2 sin(chi_k) q, chi_1 =
    chi_0 + pi; equator markers likewise at chi + pi/2, chi - pi/2 and on the s axis."""
    a2, _, a1 = spheroid_semi_axes(ar)
    q, s = _perp_frame(p)
    c = np.asarray(chi, float)[:, None]

    def on_ellipse(x):
        return a1 * np.cos(x) * p + a2 * np.sin(x) * q

    return np.stack([on_ellipse(c), on_ellipse(c + np.pi), on_ellipse(c + np.pi / 2),
                     a2 * s, on_ellipse(c - np.pi / 2), -a2 * s], axis=1)


def rolling_markers(t, ar):
    """A spheroid along z spinning rigidly at 1/2 about -z (docs/theory.md "Reference values")."""
    a2, _, a1 = spheroid_semi_axes(ar)
    n = len(t)
    tips = [np.tile([0.0, 0.0, a1], (n, 1)), np.tile([0.0, 0.0, -a1], (n, 1))]
    eq = [a2 * np.stack([np.cos(-t / 2 + k * np.pi / 2), np.sin(-t / 2 + k * np.pi / 2), 0 * t], 1)
          for k in range(4)]
    return np.stack(tips + eq, axis=1)


def in_plane_axis(phi_deg):
    ph = np.radians(phi_deg)
    return np.stack([np.sin(ph), np.cos(ph), 0.0 * ph], axis=1)


def tilted_axis(phi_deg, elevation_deg):
    ph, el = np.radians(phi_deg), np.radians(elevation_deg)
    return np.stack([np.cos(el) * np.sin(ph), np.cos(el) * np.cos(ph), np.sin(el)], axis=1)
