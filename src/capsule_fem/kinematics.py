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
from scipy.sparse import csr_matrix

from .geometry import edges, vertex_normals

__all__ = ["umbrella_operator", "incidence_operator", "fast_vertex_normals", "regularised_velocity",
           "nodal_area_vectors", "remove_volume_flux", "locate_on_surface", "interpolate_on_surface"]


def umbrella_operator(triangles: np.ndarray, n_points: int) -> csr_matrix:
    """Sparse matrix M with (M x)_i = mean of x over the neighbours of node i."""
    e = edges(triangles)
    rows = np.concatenate([e[:, 0], e[:, 1]])
    cols = np.concatenate([e[:, 1], e[:, 0]])
    a = csr_matrix((np.ones(rows.size), (rows, cols)), shape=(n_points, n_points))
    deg = np.asarray(a.sum(axis=1)).ravel()
    return csr_matrix(a.multiply(1.0 / deg[:, None]))


def incidence_operator(triangles: np.ndarray, n_points: int) -> csr_matrix:
    """Sparse node-triangle incidence B (N, M): (B c)_i = sum of c_t over triangles of node i."""
    m = triangles.shape[0]
    return csr_matrix((np.ones(3 * m), (triangles.T.reshape(-1), np.tile(np.arange(m), 3))),
                      shape=(n_points, m))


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


def locate_on_surface(points, triangles, queries):
    """For each query point, the triangle whose plane projection of it lies inside
    (or nearest to inside) the triangle, closest first.

    Returns ``(tri_index (k,), barycentric (k, 3))`` with barycentric weights clamped
    to >= 0 and renormalised.  Meant for points that lie on or very near the surface
    (markers displaced from it by integration error only).
    """
    q = np.atleast_2d(np.asarray(queries, float))
    x0 = points[triangles[:, 0]]
    e1 = points[triangles[:, 1]] - x0
    e2 = points[triangles[:, 2]] - x0
    nrm = np.cross(e1, e2)
    n2 = np.einsum("ij,ij->i", nrm, nrm)
    # barycentric coordinates of each query's projection on each triangle plane, (k, M):
    # b1 = ((d x e2) . N) / |N|^2 = (d . (e2 x N)) / |N|^2, b2 = (d . (N x e1)) / |N|^2
    d = q[:, None, :] - x0[None, :, :]
    b1 = np.einsum("kmi,mi->km", d, np.cross(e2, nrm)) / n2
    b2 = np.einsum("kmi,mi->km", d, np.cross(nrm, e1)) / n2
    bary = np.stack([1.0 - b1 - b2, b1, b2], axis=2)
    outside = np.clip(-bary, 0.0, None).sum(axis=2)
    bc = np.clip(bary, 0.0, None)
    bc /= bc.sum(axis=2)[:, :, None]
    p = (bc[:, :, :1] * x0 + bc[:, :, 1:2] * (x0 + e1) + bc[:, :, 2:] * (x0 + e2))
    dist = np.linalg.norm(p - q[:, None, :], axis=2)
    # prefer a triangle containing the projection; among those, the nearest plane
    score = dist + 1e3 * outside * np.sqrt(n2)[None, :]
    j = np.argmin(score, axis=1)
    k = np.arange(len(q))
    return j.astype(np.int64), bc[k, j]


def interpolate_on_surface(points, triangles, values, queries):
    """P1 interpolation of nodal ``values`` (N, d) at points on the surface, (k, d)."""
    tri, bary = locate_on_surface(points, triangles, queries)
    return np.einsum("kj,kjd->kd", bary, values[triangles[tri]])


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
