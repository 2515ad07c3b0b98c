"""GCR with its directions kept between right-hand sides (capsule_fem.stepping.krylov): it must
solve to the residual asked, find nothing new for a right-hand side its directions already span,
need fewer products for a nearby right-hand side, and fail loudly.

GCR minimises the residual over the span of its directions (Eisenstat, Elman & Schultz, SIAM
J. Numer. Anal. 20, 1983), so after k new directions its residual is GMRES's after k
iterations from the same start; the bounds below follow from that and from the conditioning
of the test matrices."""
from __future__ import annotations

import numpy as np
import pytest

from capsule_fem.stepping.krylov import KrylovFailure, RecyclingSolver


def _stage_like(n=60, seed=0):
    # I - a W with W symmetric negative definite and stiff (eigenvalues down to -1e3), as a
    # Rosenbrock stage matrix: A = I + Q diag(d) Q^T, d in [0, 1e3]
    rng = np.random.default_rng(seed)
    q, _ = np.linalg.qr(rng.standard_normal((n, n)))
    d = np.concatenate([np.zeros(n // 2), np.geomspace(1.0, 1e3, n - n // 2)])
    A = np.eye(n) + (q * d) @ q.T
    return A, rng


def test_it_solves_to_the_residual_asked():
    A, rng = _stage_like()
    b = rng.standard_normal(A.shape[0])
    x, its = RecyclingSolver(lambda v: A @ v).solve(b, b, rtol=1e-10, max_iterations=200)
    assert np.linalg.norm(b - A @ x) <= 1e-10 * np.linalg.norm(b) * (1 + 1e-6)
    # the error is at most cond(A) = 1001 times the relative residual
    assert np.linalg.norm(x - np.linalg.solve(A, b)) <= 1001 * 1e-10 * np.linalg.norm(np.linalg.solve(A, b))
    assert 0 < its <= A.shape[0]


def test_a_spanned_right_hand_side_needs_no_new_direction():
    # after one solve, b2 = A (combination of the directions' solutions) lies in the span of
    # the kept images q_j, so the projection alone solves it to round-off
    A, rng = _stage_like()
    s = RecyclingSolver(lambda v: A @ v)
    b1 = rng.standard_normal(A.shape[0])
    x1, _ = s.solve(b1, np.zeros_like(b1), rtol=1e-6, max_iterations=200)
    b2 = A @ (2.0 * x1)
    x2, its = s.solve(b2, np.zeros_like(b2), rtol=1e-8, max_iterations=200)
    assert its == 0
    assert np.linalg.norm(b2 - A @ x2) <= 1e-8 * np.linalg.norm(b2)


def test_a_nearby_right_hand_side_needs_fewer_products():
    # the later stages of a step: right-hand sides close to the first (here 1 % apart)
    A, rng = _stage_like()
    b = rng.standard_normal(A.shape[0])
    s = RecyclingSolver(lambda v: A @ v)
    _, first = s.solve(b, b, rtol=1e-8, max_iterations=200)
    b2 = b + 0.01 * rng.standard_normal(b.size)
    x2, again = s.solve(b2, b2, rtol=1e-8, max_iterations=200)
    _, alone = RecyclingSolver(lambda v: A @ v).solve(b2, b2, rtol=1e-8, max_iterations=200)
    assert np.linalg.norm(b2 - A @ x2) <= 1e-8 * np.linalg.norm(b2) * (1 + 1e-6)
    assert again < alone, (first, again, alone)


def test_min_iterations_adds_a_direction_even_when_converged():
    A, rng = _stage_like()
    s = RecyclingSolver(lambda v: A @ v)
    b = rng.standard_normal(A.shape[0])
    s.solve(b, b, rtol=1e-3, max_iterations=200)
    _, its = s.solve(b, b, rtol=1e-3, max_iterations=200, min_iterations=1)
    assert its == 1


def test_a_preconditioner_changes_the_products_not_the_solution():
    # the exact inverse as M: one direction solves the system
    A, rng = _stage_like()
    b = rng.standard_normal(A.shape[0])
    Ainv = np.linalg.inv(A)
    x, its = RecyclingSolver(lambda v: A @ v).solve(b, np.zeros_like(b), rtol=1e-10, max_iterations=200,
                                                      precondition=lambda r: Ainv @ r)
    assert its == 1
    assert np.allclose(x, np.linalg.solve(A, b), rtol=1e-8, atol=0.0)


def test_too_few_iterations_is_a_failure_with_its_residual():
    A, rng = _stage_like()
    b = rng.standard_normal(A.shape[0])
    with pytest.raises(KrylovFailure) as info:
        RecyclingSolver(lambda v: A @ v).solve(b, b, rtol=1e-12, max_iterations=2)
    assert info.value.iterations == 2 and info.value.residual > 1e-12


def test_full_storage_drops_the_oldest_and_still_converges():
    A, rng = _stage_like()
    s = RecyclingSolver(lambda v: A @ v, max_directions=5)
    b = rng.standard_normal(A.shape[0])
    x, its = s.solve(b, b, rtol=1e-8, max_iterations=500)
    assert s.directions == 5 and its > 5
    assert np.linalg.norm(b - A @ x) <= 1e-8 * np.linalg.norm(b) * (1 + 1e-6)
