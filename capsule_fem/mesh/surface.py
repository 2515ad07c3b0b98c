"""Closed triangulated surfaces: the mesh object and its integral geometry (areas, normals,
volume, moments).

Conventions
-----------
* Lengths are in units of ``a``, the radius of the equal-volume sphere.
* A :class:`SurfaceMesh` holds ``points`` (N, 3) float64 and ``triangles`` (M, 3) int64.
  Triangles are ordered counter-clockwise seen from outside, so
  ``(x1 - x0) x (x2 - x0)`` points out of the enclosed volume.
* Spheroids have their symmetry axis along z.  ``aspect_ratio >= 1`` is always
  major / minor semi-axis: a prolate spheroid has semi-axes (a2, a2, a1) with
  a1 / a2 = AR, an oblate one (a1, a1, a2) with a1 / a2 = AR; both enclose the
  volume 4 pi / 3 (a = 1).

Every mesh built or loaded here goes through :func:`validate_mesh`, which raises
:class:`MeshError` naming what is wrong and where.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import primitives as _gk
from .topology import shortest_edge

__all__ = [ "SurfaceMesh", "triangle_areas", "triangle_normals", "vertex_normals",
    "surface_area", "enclosed_volume", "volume_centroid", "second_moment",
    "gyration_tensor",
]


@dataclass
class SurfaceMesh:
    """A closed triangulated surface (see module docstring for conventions)."""

    points: np.ndarray
    triangles: np.ndarray
    name: str = field(default="mesh")

    def __post_init__(self):
        self.points = np.ascontiguousarray(self.points, dtype=np.float64)
        self.triangles = np.ascontiguousarray(self.triangles, dtype=np.int64)

    @property
    def n_points(self) -> int:
        return self.points.shape[0]

    @property
    def n_triangles(self) -> int:
        return self.triangles.shape[0]

    def copy(self, points: np.ndarray | None = None) -> "SurfaceMesh":
        """Same connectivity, new (or copied) positions."""
        pts = self.points.copy() if points is None else points
        return SurfaceMesh(pts, self.triangles.copy(), self.name)

    # geometry shortcuts on the current positions
    def areas(self):
        return triangle_areas(self.points, self.triangles)

    def area(self):
        return surface_area(self.points, self.triangles)

    def volume(self):
        return enclosed_volume(self.points, self.triangles)

    def centroid(self):
        return volume_centroid(self.points, self.triangles)

    def shortest_edge(self):
        return shortest_edge(self.points, self.triangles)


# ----------------------------------------------------------------------------
# integral geometry (pure functions of points and triangles)
# ----------------------------------------------------------------------------
def _cross(points, triangles):
    x0 = points[triangles[:, 0]]
    return np.cross(points[triangles[:, 1]] - x0, points[triangles[:, 2]] - x0)


def triangle_areas(points, triangles):
    """Area of each flat triangle, (M,)."""
    return 0.5 * np.linalg.norm(_cross(points, triangles), axis=1)


def triangle_normals(points, triangles):
    """Unit outward normal of each flat triangle, (M, 3)."""
    c = _cross(points, triangles)
    return c / np.linalg.norm(c, axis=1)[:, None]


def vertex_normals(points, triangles):
    """Area-weighted average of the adjacent triangle normals, normalised, (N, 3)."""
    c = _cross(points, triangles)  # |c| = 2 area, direction = normal
    n = np.zeros_like(points)
    for k in range(3):
        np.add.at(n, triangles[:, k], c)
    return n / np.linalg.norm(n, axis=1)[:, None]


def surface_area(points, triangles):
    """Area of the polyhedral surface (compiled sum over the triangles)."""
    x, t = _xt(points, triangles)
    return float(_gk.total_area(x, t))


def _xt(points, triangles):
    return (np.ascontiguousarray(points, dtype=np.float64),
            np.ascontiguousarray(triangles, dtype=np.int64))


def enclosed_volume(points, triangles):
    """Signed volume by the divergence theorem (positive for outward orientation):
    sum over the triangles of x0 . (x1 x x2) / 6 (compiled, _geometry_kernels)."""
    x, t = _xt(points, triangles)
    return float(_gk.solid_volume_and_first_moment(x, t, np.empty(3)))


def volume_centroid(points, triangles):
    """Centroid of the enclosed solid (not of the surface), (3,)."""
    x, t = _xt(points, triangles)
    m1 = np.empty(3)
    vol = _gk.solid_volume_and_first_moment(x, t, m1)
    return m1 / vol


def second_moment(points, triangles, origin=None):
    """Int_V (x - o)(x - o)^T dV over the enclosed solid, (3, 3).

    Sum over the tetrahedra (o, x0, x1, x2); for a tetrahedron with vertices v_k,
    Int x x^T dV = V/20 [sum_k v_k v_k^T + (sum_k v_k)(sum_k v_k)^T].
    """
    x, t = _xt(points, triangles)
    o = np.zeros(3) if origin is None else np.ascontiguousarray(origin, dtype=np.float64)
    m = np.empty((3, 3))
    _gk.solid_second_moment(x, t, o, m)
    return m


def gyration_tensor(points, triangles):
    """Volume-normalised second moment about the centroid, (3, 3).

    For a solid ellipsoid with semi-axes (a, b, c) along the coordinate axes it is
    diag(a^2, b^2, c^2) / 5, so the equivalent ellipsoid has semi-axes sqrt(5 eig).
    """
    x, t = _xt(points, triangles)
    m1 = np.empty(3)
    vol = _gk.solid_volume_and_first_moment(x, t, m1)
    m = np.empty((3, 3))
    _gk.solid_second_moment(x, t, m1 / vol, m)
    return m / vol
