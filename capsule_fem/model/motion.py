"""How nodes and marker points move, given the fluid velocity at the nodes.

* Elastic membranes are material surfaces: nodes move with the full velocity u.
* A drop (constant tension) has no shear resistance, so material nodes drift
  tangentially and the mesh tangles within a few strain units.  Only the normal
  velocity is physical for the shape; nodes move with

      w_i = (u_i . n_i) n_i + k P_i (xbar_i - x_i),      P_i = I - n_i n_i,

  where xbar_i is the mean of the neighbours of node i and k (``rate``, units of
  gammadot) the strength of this tangential, mesh-regularising velocity.  It is
  the gradient flow of the spring energy sum |x_i - x_j|^2 projected onto the
  tangent plane (a passive mesh stabilisation in the spirit of Loewenberg &
  Hinch 1996): it equalises edge lengths without changing the shape to first order.
  The explicit stability limit is dt < 1 / k (umbrella eigenvalues lie in [0, 2]),
  far above the elastic dt.
* Marker points of a drop are tracked separately with the full velocity,
  interpolated linearly (P1) from the nodes of the triangle that holds them, and
  put back onto the discrete surface after every step (``Model.project_markers``).
* Optional volume correction (:func:`remove_volume_flux`): the rate of change of the
  polyhedron's volume under node velocities v_i is exactly ``dV/dt = sum_i a_i . v_i``
  with ``a_i = dV/dx_i = (1/3) sum_{t ni i} A_t n_t`` (the nodal area vectors).  The
  boundary-integral discretisation leaves a spurious flux (P1-interpolated loads on
  flat triangles do not reproduce Int G . n dS = 0 exactly), so the volume drifts.  The correction subtracts the uniform normal
  velocity ``delta n_i`` (n_i = a_i / |a_i|) with ``delta = sum a.v / sum |a|``, which
  makes dV/dt = 0 exactly for the semi-discrete system; only the time integrator's
  O(dt^2) error remains.  It removes only the (spurious) dilatation mode.

Normals are area-weighted vertex normals (``geometry.vertex_normals``).
"""
from __future__ import annotations

import numpy as np

from capsule_fem.mesh.surface import vertex_normals

__all__ = [ "fast_vertex_normals", "regularised_velocity",
           "nodal_area_vectors", "remove_volume_flux",]


def fast_vertex_normals(points, triangles, incidence):
    """Same as ``geometry.vertex_normals`` (area-weighted), through a precomputed incidence."""
    x0 = points[triangles[:, 0]]
    c = np.cross(points[triangles[:, 1]] - x0, points[triangles[:, 2]] - x0)
    n = incidence @ c
    return n / np.sqrt(np.einsum("ij,ij->i", n, n))[:, None]


def regularised_velocity(points, triangles, u, umbrella, rate, incidence=None):
    """Node velocity of a drop: normal part of ``u`` plus the tangential smoothing term."""
    if incidence is None:
        n = vertex_normals(points, triangles)
    else:
        n = fast_vertex_normals(points, triangles, incidence)
    un = np.einsum("ij,ij->i", u, n)[:, None] * n
    if rate == 0.0:
        return un
    s = umbrella @ points - points
    s -= np.einsum("ij,ij->i", s, n)[:, None] * n
    return un + rate * s


def nodal_area_vectors(points, triangles, incidence):
    """a_i = dV/dx_i = (1/3) sum of A_t n_t over the triangles of node i, (N, 3)."""
    x0 = points[triangles[:, 0]]
    c = np.cross(points[triangles[:, 1]] - x0, points[triangles[:, 2]] - x0)  # 2 A_t n_t
    return (incidence @ c) / 6.0


def remove_volume_flux(points, triangles, v, incidence):
    """``v - delta n`` with delta chosen so that sum_i a_i . v_i = 0 (module docstring)."""
    a = nodal_area_vectors(points, triangles, incidence)
    mag = np.sqrt(np.einsum("ij,ij->i", a, a))
    delta = float(np.einsum("ij,ij->", a, v)) / float(mag.sum())
    return v - delta * (a / mag[:, None])
