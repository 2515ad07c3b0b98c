"""Test helper: least-squares rigid-body motion of nodal vectors."""
import numpy as np


def rigid_matrix(x):
    """(3N, 6) matrix A with A @ [U, Omega] = U + Omega x (x_i - centroid), stacked per node."""
    d = x - x.mean(axis=0)
    A = np.zeros((3 * len(x), 6))
    for i, di in enumerate(d):
        A[3 * i:3 * i + 3, :3] = np.eye(3)
        A[3 * i:3 * i + 3, 3:] = -np.array([[0, -di[2], di[1]], [di[2], 0, -di[0]], [-di[1], di[0], 0]])
    return A


def rigid_fit(x, v):
    """(U, Omega, residual (3N,)) of the least-squares rigid motion fitted to v (N, 3)."""
    A = rigid_matrix(x)
    p, *_ = np.linalg.lstsq(A, v.ravel(), rcond=None)
    return p[:3], p[3:], A @ p - v.ravel()
