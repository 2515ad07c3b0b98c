"""Several linear solves with one matrix, each starting where the earlier ones left off:
the generalised conjugate residual method (GCR; Eisenstat, Elman & Schultz, SIAM J. Numer.
Anal. 20, 1983, 345-357) with its search directions kept between right-hand sides.

GCR builds pairs (p_j, q_j = A p_j) with the q_j orthonormal; the solution's correction from
them is x += sum_j p_j (q_j . r), the residual's r -= sum_j q_j (q_j . r), which is the least
squares solution over their span, as GMRES's (the two are the same method in exact
arithmetic).  Unlike GMRES's Arnoldi basis, the pairs stay valid for any later right-hand
side of the same A: a new solve first projects its residual onto them, at no matrix product,
and searches only for what they miss.  The stages of one Rosenbrock step share their matrix
(I - gamma h W) and have right-hand sides made of velocities at nearby states, so the later
stages start from a residual the first one's directions already mostly remove.

A right preconditioner M (v -> M v, approximating A^-1) only changes the directions searched
(p = M r): the pairs are valid whatever M, so M may change between solves (flexible GCR).
"""
from __future__ import annotations

import numpy as np

__all__ = ["RecyclingSolver", "KrylovFailure"]

# a new direction whose image keeps less than this fraction of its norm after the
# orthogonalisation is taken as already spanned (round-off is ~1e-16 of it)
DEPENDENT = 1e-10


class KrylovFailure(RuntimeError):
    """No convergence to the requested residual within the allowed matrix products."""

    def __init__(self, iterations: int, residual: float):
        self.iterations, self.residual = int(iterations), float(residual)
        super().__init__(f"GCR: relative residual {residual:.3g} after {iterations} iterations")


class RecyclingSolver:
    """Solves A x = b for a sequence of b, reusing every earlier solve's search directions.

    matvec: v -> A v on flat float64 arrays; max_directions: the most pairs kept (a solve that
    needs more goes on with the newest ones only).
    """

    def __init__(self, matvec, max_directions: int = 120):
        self.matvec = matvec
        self.max_directions = int(max_directions)
        self._P = self._Q = None      # (capacity, n) rows: the pairs kept
        self._k = 0                   # how many rows hold pairs

    @property
    def directions(self) -> int:
        return self._k

    def _keep(self, p, q) -> None:
        if self._P is None:
            self._P = np.empty((self.max_directions, p.size))
            self._Q = np.empty((self.max_directions, p.size))
        if self._k == self.max_directions:     # full: the oldest pair goes
            self._P[:-1] = self._P[1:]
            self._Q[:-1] = self._Q[1:]
            self._k -= 1
        self._P[self._k] = p
        self._Q[self._k] = q
        self._k += 1

    def solve(self, b, x0, rtol: float, max_iterations: int, precondition=None, min_iterations: int = 0):
        """(x, iterations) with |b - A x| <= rtol |b|; x0 the first guess (one product for its
        residual), ``precondition`` an optional v -> M v, ``min_iterations`` the fewest new
        directions to add even where the kept ones already meet rtol (fewer only where they
        span everything a new one could add).  iterations counts the new directions (one
        matrix product each).  Raises :class:`KrylovFailure`."""
        b = np.asarray(b, dtype=np.float64).ravel()
        x = np.array(x0, dtype=np.float64).ravel()
        r = b - self.matvec(x)
        b_norm = float(np.linalg.norm(b))
        target = rtol * b_norm
        if self._k:
            P, Q = self._P[:self._k], self._Q[:self._k]
            c = Q @ r
            x += c @ P
            r -= c @ Q
        norm = float(np.linalg.norm(r))
        its = 0
        while norm > target or its < min_iterations:
            if its >= max_iterations:
                raise KrylovFailure(its, norm / max(b_norm, 1e-300))
            p = np.array(precondition(r) if precondition is not None else r, dtype=np.float64).ravel()
            q = self.matvec(p)
            q_norm = float(np.linalg.norm(q))
            if self._k:
                # classical Gram-Schmidt, twice: as accurate as the modified one, in two
                # matrix products each
                P, Q = self._P[:self._k], self._Q[:self._k]
                for _ in range(2):
                    c = Q @ q
                    q -= c @ Q
                    p -= c @ P
            nq = float(np.linalg.norm(q))
            if not np.isfinite(nq):
                raise KrylovFailure(its, norm / max(b_norm, 1e-300))
            if nq <= DEPENDENT * q_norm:
                # the new direction adds nothing the kept ones do not span: the residual is
                # as small as this subspace makes it
                if norm <= target:
                    break
                raise KrylovFailure(its, norm / max(b_norm, 1e-300))
            p /= nq
            q /= nq
            c = float(q @ r)
            x += c * p
            r -= c * q
            norm = float(np.linalg.norm(r))
            its += 1
            self._keep(p, q)
        return x, its
