"""Closed triangulated surfaces: construction, validation, I/O and integral geometry.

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

import contextlib
import io
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import _geometry_kernels as _gk

__all__ = [
    "MeshError", "SurfaceMesh", "icosphere", "spheroid", "load_mesh", "save_mesh",
    "validate_mesh", "triangle_areas", "triangle_normals", "vertex_normals",
    "surface_area", "enclosed_volume", "volume_centroid", "second_moment",
    "gyration_tensor", "edges", "edge_lengths", "shortest_edge", "shipped_mesh_path",
]

MESH_DIR = Path(__file__).resolve().parents[2] / "meshes"


class MeshError(ValueError):
    """A surface mesh is not a closed, oriented, non-degenerate 2-manifold."""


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


def edges(triangles):
    """Unique undirected edges (E, 2), each with the smaller index first."""
    e = np.concatenate([triangles[:, [0, 1]], triangles[:, [1, 2]], triangles[:, [2, 0]]])
    return np.unique(np.sort(e, axis=1), axis=0)


def edge_lengths(points, triangles):
    e = edges(triangles)
    return np.linalg.norm(points[e[:, 1]] - points[e[:, 0]], axis=1)


def shortest_edge(points, triangles):
    """l_min, the shortest node-to-node edge length (sets the time step)."""
    return float(edge_lengths(points, triangles).min())


# ----------------------------------------------------------------------------
# validation
# ----------------------------------------------------------------------------
def validate_mesh(points, triangles, name="mesh", area_tol=1e-12):
    """Raise :class:`MeshError` unless the mesh is a closed, consistently outward
    oriented, edge- and vertex-manifold, connected surface with finite coordinates
    and no degenerate triangles. Returns None."""
    points = np.asarray(points)
    triangles = np.asarray(triangles)
    if points.ndim != 2 or points.shape[1] != 3 or points.shape[0] < 4:
        raise MeshError(f"{name}: points must be an (N>=4, 3) array, got shape {points.shape}")
    if triangles.ndim != 2 or triangles.shape[1] != 3 or triangles.shape[0] < 4:
        raise MeshError(f"{name}: triangles must be an (M>=4, 3) array, got shape {triangles.shape}")
    if not np.issubdtype(triangles.dtype, np.integer):
        raise MeshError(f"{name}: triangle indices must be integers, got {triangles.dtype}")
    bad = np.flatnonzero(~np.isfinite(points).all(axis=1))
    if bad.size:
        raise MeshError(f"{name}: non-finite coordinates at point {bad[0]} ({bad.size} points in all)")
    n = points.shape[0]
    out = np.flatnonzero((triangles < 0).any(axis=1) | (triangles >= n).any(axis=1))
    if out.size:
        raise MeshError(f"{name}: triangle {out[0]} has a vertex index outside 0..{n - 1}: {triangles[out[0]].tolist()}")
    rep = np.flatnonzero((triangles[:, 0] == triangles[:, 1]) | (triangles[:, 1] == triangles[:, 2])
                         | (triangles[:, 2] == triangles[:, 0]))
    if rep.size:
        raise MeshError(f"{name}: triangle {rep[0]} repeats a vertex: {triangles[rep[0]].tolist()}")
    unused = np.setdiff1d(np.arange(n), np.unique(triangles))
    if unused.size:
        raise MeshError(f"{name}: point {unused[0]} belongs to no triangle ({unused.size} unused points)")
    areas = triangle_areas(points, triangles)
    scale = np.ptp(points, axis=0).max() ** 2
    deg = np.flatnonzero(~(areas > area_tol * scale))
    if deg.size:
        raise MeshError(f"{name}: triangle {deg[0]} is degenerate (area {areas[deg[0]]:.3g}; {deg.size} such triangles)")

    # edges: every undirected edge exactly twice, every directed edge exactly once
    m = triangles.shape[0]
    directed = np.concatenate([triangles[:, [0, 1]], triangles[:, [1, 2]], triangles[:, [2, 0]]])
    owner = np.tile(np.arange(m), 3)
    und = np.sort(directed, axis=1)
    key = und[:, 0] * n + und[:, 1]
    uniq, inv, count = np.unique(key, return_inverse=True, return_counts=True)
    if (count == 1).any():
        k = np.flatnonzero(count[inv] == 1)[0]
        raise MeshError(f"{name}: mesh is not closed: edge {und[k].tolist()} of triangle {owner[k]} "
                        f"has no neighbour ({(count == 1).sum()} boundary edges)")
    if (count > 2).any():
        k = np.flatnonzero(count[inv] > 2)[0]
        raise MeshError(f"{name}: non-manifold edge {und[k].tolist()} shared by {count[inv][k]} triangles "
                        f"(first: triangle {owner[k]})")
    dkey = directed[:, 0] * n + directed[:, 1]
    du, dinv, dcount = np.unique(dkey, return_inverse=True, return_counts=True)
    if (dcount > 1).any():
        k = np.flatnonzero(dcount[dinv] > 1)
        raise MeshError(f"{name}: inconsistent orientation: triangles {owner[k[0]]} and {owner[k[1]]} "
                        f"traverse edge {directed[k[0]].tolist()} in the same direction")

    # connectivity (one closed surface) via triangle adjacency through shared edges
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    order = np.argsort(inv, kind="stable")
    pairs = owner[order].reshape(-1, 2)
    adj = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(m, m))
    ncomp, _ = connected_components(adj, directed=False)
    if ncomp != 1:
        raise MeshError(f"{name}: mesh has {ncomp} disconnected pieces; one closed surface is expected")

    # vertex manifoldness: the triangles around a vertex form a single fan, i.e.
    # following 'next edge' around the vertex visits all of them in one cycle.
    _check_vertex_fans(triangles, n, name)

    vol = enclosed_volume(points, triangles)
    if not vol > 0:
        raise MeshError(f"{name}: triangles are oriented inward (signed volume {vol:.6g} <= 0); "
                        "reverse the vertex order of every triangle")


def _check_vertex_fans(triangles, n, name):
    # for corner k of triangle t at vertex v, the 'outgoing' edge is v->next, 'incoming' prev->v.
    # Around v, triangle with outgoing edge v->w is followed by the triangle with incoming w->v.
    m = triangles.shape[0]
    v = triangles.reshape(-1)
    nxt = triangles[:, [1, 2, 0]].reshape(-1)
    prv = triangles[:, [2, 0, 1]].reshape(-1)
    # map (v, prev) -> corner index so that corner c (v, nxt) -> corner with prev == nxt
    lookup = {}
    for c in range(3 * m):
        lookup[(v[c], prv[c])] = c
    succ = np.array([lookup[(v[c], nxt[c])] for c in range(3 * m)])
    seen = np.zeros(3 * m, bool)
    fans = np.zeros(n, int)
    for c0 in range(3 * m):
        if seen[c0]:
            continue
        fans[v[c0]] += 1
        c = c0
        while not seen[c]:
            seen[c] = True
            c = succ[c]
    bad = np.flatnonzero(fans > 1)
    if bad.size:
        raise MeshError(f"{name}: non-manifold vertex {bad[0]}: its triangles form {fans[bad[0]]} separate fans")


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


# ----------------------------------------------------------------------------
# I/O through meshio
# ----------------------------------------------------------------------------
def load_mesh(path) -> SurfaceMesh:
    """Read any closed triangle surface that meshio reads, and validate it.

    Raises :class:`MeshError` for a missing/unreadable file, a file without
    triangles, or a surface that fails :func:`validate_mesh`.
    """
    import meshio

    path = Path(path)
    if not path.is_file():
        raise MeshError(f"{path}: mesh file not found")
    try:
        # meshio raises many exception types for garbage input, and for some
        # formats prints an error and calls sys.exit: catch that too.
        with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
            m = meshio.read(path)
    except (Exception, SystemExit) as exc:
        detail = f"{type(exc).__name__}: {exc}" if not isinstance(exc, SystemExit) else "unrecognised content"
        raise MeshError(f"{path}: cannot be read as a mesh ({detail})") from None
    tris = [c.data for c in m.cells if c.type == "triangle"]
    if not tris:
        kinds = sorted({c.type for c in m.cells}) or ["none"]
        raise MeshError(f"{path}: no triangle cells (found: {', '.join(kinds)})")
    triangles = np.concatenate(tris).astype(np.int64)
    points = np.asarray(m.points, dtype=np.float64)
    if points.ndim == 2 and points.shape[1] == 2:
        raise MeshError(f"{path}: points are 2-D; a closed surface in 3-D is required")
    validate_mesh(points, triangles, str(path))
    return SurfaceMesh(points, triangles, name=path.stem)


def save_mesh(mesh: SurfaceMesh, path) -> None:
    import meshio

    meshio.write(path, meshio.Mesh(mesh.points, [("triangle", mesh.triangles)]))


def shipped_mesh_path(level: int) -> Path:
    """Path of the shipped unit icosphere of ``level`` in ``meshes/``."""
    return MESH_DIR / f"icosphere_L{level}.vtu"


def write_shipped_meshes(levels=range(6)) -> list[Path]:
    """(Re)write meshes/icosphere_L*.vtu; used by scripts/make_meshes.py."""
    MESH_DIR.mkdir(exist_ok=True)
    out = []
    for lev in levels:
        p = shipped_mesh_path(lev)
        save_mesh(icosphere(lev), p)
        out.append(p)
    return out
