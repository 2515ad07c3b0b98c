"""The surfaces we make: subdivided icospheres and spheroids of unit equal-volume radius.

Spheroids have their symmetry axis along z; conventions in :mod:`capsule_fem.mesh.surface`.
"""
from __future__ import annotations

import numpy as np

from .surface import SurfaceMesh
from .topology import edges
from .validation import validate_mesh

__all__ = ['icosphere', 'spheroid_semi_axes', 'spheroid']


# ----------------------------------------------------------------------------
# construction
# ----------------------------------------------------------------------------
def _icosahedron():
    t = (1.0 + 5.0 ** 0.5) / 2.0
    p = np.array([[-1, t, 0], [1, t, 0], [-1, -t, 0], [1, -t, 0],
                  [0, -1, t], [0, 1, t], [0, -1, -t], [0, 1, -t],
                  [t, 0, -1], [t, 0, 1], [-t, 0, -1], [-t, 0, 1]], float)
    f = np.array([[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11],
                  [1, 5, 9], [5, 11, 4], [11, 10, 2], [10, 7, 6], [7, 1, 8],
                  [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8], [3, 8, 9],
                  [4, 9, 5], [2, 4, 11], [6, 2, 10], [8, 6, 7], [9, 8, 1]])
    return p / np.linalg.norm(p, axis=1)[:, None], f


def _subdivide(points, tris):
    """Split each triangle in four through its edge midpoints, projected to the unit sphere."""
    e = edges(tris)
    n = points.shape[0]
    mid = points[e[:, 0]] + points[e[:, 1]]
    mid /= np.linalg.norm(mid, axis=1)[:, None]
    key = {(int(a), int(b)): n + i for i, (a, b) in enumerate(e)}

    def m(a, b):
        return np.array([key[(min(x, y), max(x, y))] for x, y in zip(a, b)])

    a, b, c = tris[:, 0], tris[:, 1], tris[:, 2]
    ab, bc, ca = m(a, b), m(b, c), m(c, a)
    new = np.concatenate([np.stack([a, ab, ca], 1), np.stack([b, bc, ab], 1),
                          np.stack([c, ca, bc], 1), np.stack([ab, bc, ca], 1)])
    return np.concatenate([points, mid]), new


def icosphere(level: int, radius: float = 1.0) -> SurfaceMesh:
    """Icosahedron subdivided ``level`` times onto the sphere of ``radius``.

    Nodes: 10 * 4**level + 2 (12, 42, 162, 642, 2562, 10242 for levels 0-5).
    """
    if not isinstance(level, (int, np.integer)) or level < 0 or level > 7:
        raise ValueError(f"icosphere level must be an integer in 0..7, got {level!r}")
    p, f = _icosahedron()
    for _ in range(int(level)):
        p, f = _subdivide(p, f)
    mesh = SurfaceMesh(radius * p, f, name=f"icosphere_L{level}")
    validate_mesh(mesh.points, mesh.triangles, mesh.name)
    return mesh


def spheroid_semi_axes(aspect_ratio: float, kind: str = "prolate"):
    """Semi-axes (ax, ay, az) of the equal-volume (a = 1) spheroid, symmetry axis z."""
    ar = float(aspect_ratio)
    if not np.isfinite(ar) or ar < 1.0:
        raise ValueError(f"aspect_ratio must be a finite number >= 1, got {aspect_ratio!r}")
    if kind == "prolate":  # a1 a2^2 = 1, a1 = ar a2
        a2 = ar ** (-1.0 / 3.0)
        return np.array([a2, a2, ar * a2])
    if kind == "oblate":  # a1^2 a2 = 1, a1 = ar a2
        a2 = ar ** (-2.0 / 3.0)
        return np.array([ar * a2, ar * a2, a2])
    raise ValueError(f"spheroid kind must be 'prolate' or 'oblate', got {kind!r}")


def spheroid(aspect_ratio: float, level: int, kind: str = "prolate") -> SurfaceMesh:
    """Icosphere of ``level`` mapped (by axis scaling) onto the equal-volume spheroid."""
    axes = spheroid_semi_axes(aspect_ratio, kind)
    s = icosphere(level)
    mesh = SurfaceMesh(s.points * axes, s.triangles, name=f"{kind}_AR{aspect_ratio:g}_L{level}")
    validate_mesh(mesh.points, mesh.triangles, mesh.name)
    return mesh
