"""Validation of a closed, oriented, manifold triangulation; :class:`MeshError` names what is
wrong and where.
"""
from __future__ import annotations

import numpy as np

from .surface import enclosed_volume, triangle_areas

__all__ = ['MeshError', 'validate_mesh']


# largest |coordinate| accepted: volumes (products of three coordinates) stay finite
MAX_COORDINATE = 1e100
# farthest the centre may lie from the origin, in mesh sizes: beyond, the node positions keep
# too few significant digits of the shape (the model's volumes are taken about the origin)
MAX_OFFSET = 1e4


class MeshError(ValueError):
    """A surface mesh is not a closed, oriented, non-degenerate 2-manifold."""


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
    big = np.abs(points).max()
    if big > MAX_COORDINATE:  # areas and the enclosed volume would overflow
        raise MeshError(f"{name}: coordinates up to {big:.3g}; allowed: |x| <= {MAX_COORDINATE:.0e} "
                        f"(areas and volume overflow beyond)")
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
    centre = points.mean(axis=0)
    offset, size = float(np.linalg.norm(centre)), float(np.ptp(points, axis=0).max())
    if offset > MAX_OFFSET * size:
        raise MeshError(f"{name}: the mesh's centre is {offset:.3g} from the origin, {offset / size:.3g} times "
                        f"its size; allowed: at most {MAX_OFFSET:,.0f} times (coordinates lose the shape's "
                        "precision beyond): translate the mesh to the origin")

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

    vol = enclosed_volume(points - centre, triangles)  # about the centre: no cancellation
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
