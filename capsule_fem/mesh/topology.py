"""Mesh topology, in one place: edges, node-triangle incidence, the umbrella operator,
vertex rings and one-rings, and the near lists of the boundary-integral quadrature.

All of it depends on the connectivity alone (``near_triangles`` also on the reference
points), so it is built once per mesh.
"""
from __future__ import annotations

import numpy as np
from scipy.sparse import csr_matrix

__all__ = ['edges', 'edge_lengths', 'shortest_edge', 'vertex_rings', 'near_triangles', 'near_vertices', 'near_nodes', 'one_rings', 'umbrella_operator', 'incidence_operator']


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


def vertex_rings(triangles, n_points):
    """CSR (ptr, tri, corner): the triangles around each node and the node's corner in each."""
    tris = np.asarray(triangles, np.int64)
    node = tris.reshape(-1)
    tri = np.repeat(np.arange(tris.shape[0]), 3)
    corner = np.tile(np.arange(3), tris.shape[0])
    order = np.argsort(node, kind="stable")
    ptr = np.zeros(n_points + 1, np.int64)
    np.add.at(ptr, node + 1, 1)
    return np.cumsum(ptr), tri[order].copy(), corner[order].copy()


def near_triangles(triangles, points, rings=1):
    """CSR (ptr, tc): for each node, the triangles within ``rings`` vertex rings beyond the
    triangles that contain it (rings = 1: the triangles touching a neighbour but not the node),
    each as tc = 3 t + c, c the corner (0, 1, 2) of triangle t nearest the node in ``points``
    (the reference configuration); the near rule's Duffy map starts there."""
    tris = np.asarray(triangles, np.int64)
    points = np.asarray(points, float)
    n_points = points.shape[0]
    ptr, tri, _ = vertex_rings(tris, n_points)
    lists = []
    for i in range(n_points):
        own = set(tri[ptr[i]:ptr[i + 1]].tolist())
        nodes = {i}
        for _ in range(rings):
            ts = set()
            for v in nodes:
                ts.update(tri[ptr[v]:ptr[v + 1]].tolist())
            nodes = set(tris[list(ts)].reshape(-1).tolist())
        ts = set()
        for v in nodes:
            ts.update(tri[ptr[v]:ptr[v + 1]].tolist())
        rows = []
        for t in sorted(ts - own):
            c = int(np.argmin(np.linalg.norm(points[tris[t]] - points[i], axis=1)))
            rows.append(3 * t + c)
        lists.append(rows)
    nptr = np.zeros(n_points + 1, np.int64)
    nptr[1:] = np.cumsum([len(l) for l in lists])
    tc = np.array([r for l in lists for r in l], np.int64)
    return nptr, tc


def near_vertices(triangles, tc):
    """(K, 3) vertices of the near triangles tc = 3 t + c in CCW order starting at corner c."""
    tris = np.asarray(triangles, np.int64)
    tc = np.asarray(tc, np.int64)
    t, c = tc // 3, tc % 3
    return np.stack([tris[t, (c + k) % 3] for k in range(3)], axis=1).reshape(-1, 3)


def near_nodes(nptr, near_vtx, one_ring=None):
    """The distinct vertices of each node's near triangles, for the merged vertex-rule
    subtraction of _bim_kernels._near_target: (slot (K, 3), node_ptr (N+1,), node (L,),
    ring1 (L,), scratch (N, max count)), slot[k] = positions of near triangle k's vertices in
    its target's node list node[node_ptr[i]:node_ptr[i+1]], ring1 = whether that node is a
    1-ring neighbour of the target (in ``one_ring`` = (ptr, node) of :func:`one_rings`; all
    False without it)."""
    n = len(nptr) - 1
    slot = np.zeros(near_vtx.shape, np.int64)
    lists = []
    for i in range(n):
        pos = {}
        for k in range(nptr[i], nptr[i + 1]):
            for c in range(3):
                slot[k, c] = pos.setdefault(int(near_vtx[k, c]), len(pos))
        lists.append(list(pos))
    node_ptr = np.zeros(n + 1, np.int64)
    node_ptr[1:] = np.cumsum([len(l) for l in lists])
    node = np.array([j for l in lists for j in l], np.int64)
    ring1 = np.zeros(len(node), np.bool_)
    if one_ring is not None:
        rptr, rnode = one_ring
        for i in range(n):
            own = set(rnode[rptr[i]:rptr[i + 1]].tolist())
            for m in range(node_ptr[i], node_ptr[i + 1]):
                ring1[m] = int(node[m]) in own
    scratch = np.zeros((n, max(1, max((len(l) for l in lists), default=1))))
    return slot, node_ptr, node, ring1, scratch


def one_rings(triangles, n_points):
    """CSR (ptr, node): each node and its 1-ring neighbours, sorted ascending."""
    tris = np.asarray(triangles, np.int64)
    rptr, rtri, _ = vertex_rings(tris, n_points)
    lists = [np.unique(tris[rtri[rptr[i]:rptr[i + 1]]]) for i in range(n_points)]
    ptr = np.zeros(n_points + 1, np.int64)
    ptr[1:] = np.cumsum([len(l) for l in lists])
    return ptr, np.concatenate(lists).astype(np.int64)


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
