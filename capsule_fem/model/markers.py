"""Marker points: material points on the membrane, chosen on the reference shape and carried
with the flow (located by triangle and barycentric coordinates).
"""
from __future__ import annotations

import numpy as np

from capsule_fem.post.shape import canonical_axis

__all__ = ['locate_on_surface', 'interpolate_on_surface', 'marker_nodes']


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


# ----------------------------------------------------------------------------
# material marker points
# ----------------------------------------------------------------------------
def marker_nodes(reference_points, n_equator=4, axis=None):
    """Indices of nodes that mark the major-axis tips and the equator.

    Returns an int array ``[tip+, tip-, eq_0, ..., eq_{n_equator-1}]``.

    The axis is the long axis of the point cloud's covariance (about its mean); if
    that eigenvalue is degenerate (an oblate shape) the axis is the non-degenerate
    short one (the symmetry axis), and for an isotropic cloud (a sphere) it is z, the
    vorticity axis (so the equator markers lie in the shear plane and show the
    tank-treading).  ``axis`` (3,) overrides all this.  The tips are the nodes of
    largest and smallest projection on the axis (``tip+`` on the side of positive
    projection; the axis sign follows the p_z >= 0 convention of the module docstring
    unless ``axis`` is given); equator marker k is the node whose direction from the centre is
    closest to ``cos(2 pi k/n) e1 + sin(2 pi k/n) e2``, with e1 the intermediate
    principal direction (for degenerate clouds: the x axis, or y, projected on the
    equatorial plane) and ``e2 = axis x e1``.
    """
    x = np.asarray(reference_points, float)
    c = x.mean(axis=0)
    r = x - c
    w, v = np.linalg.eigh(r.T @ r / len(x))
    w, v = w[::-1], v[:, ::-1]
    tol = 1e-6 * w[0]
    e1 = None
    if axis is not None:
        p = np.asarray(axis, float)
    elif w[0] - w[1] > tol:
        p = v[:, 0]
        if w[1] - w[2] > tol:
            e1 = v[:, 1]
    elif w[1] - w[2] > tol:
        p = v[:, 2]
    else:
        p = np.array([0.0, 0.0, 1.0])
    p = canonical_axis(p) if axis is None else p / np.linalg.norm(p)
    if e1 is None:
        for guess in (np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])):
            e1 = guess - (guess @ p) * p
            if np.linalg.norm(e1) > 0.1:
                break
    e1 = e1 - (e1 @ p) * p
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(p, e1)
    proj = r @ p
    chosen = [int(np.argmax(proj)), int(np.argmin(proj))]
    unit = r / np.linalg.norm(r, axis=1)[:, None]
    for k in range(int(n_equator)):
        ang = 2.0 * np.pi * k / n_equator
        d = np.cos(ang) * e1 + np.sin(ang) * e2
        score = unit @ d
        score[chosen] = -np.inf                     # distinct nodes
        chosen.append(int(np.argmax(score)))
    return np.array(chosen, dtype=np.int64)
