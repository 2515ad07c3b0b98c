"""Optional FMM backend (capsule_fem.stokes._fmm, StokesSolver(backend="fmm")) against the dense sums.

Tolerance source throughout: ``eps`` is the FMM's requested relative precision (FMM3D's
tolerance on the relative l2 error of each summed potential); the dense Numba sums are exact to
float64 round-off, so dense - fmm measures the FMM's error alone.  Where the velocity is a
GMRES solution (lambda != 1) the two answers can also differ by what each solve leaves of its
residual (relative ``tol`` each) times the conditioning of the deflated second-kind operator
(the deflated D has its eigenvalues mu in (-1, 1), so for lambda = 5, kappa = -2/3, those of
I - kappa D lie in (1/3, 5/3): a factor COND = 5 between relative residual and relative error).

At fmm_eps = 1e-9 FMM3D evaluates the 162- and 642-node sums (and 2562) by direct summation
(it only builds expansions for bigger boxes), so the level-2/3 checks also test the wiring
(normalisation, sign, subtraction, corrections, GMRES) to round-off; the level-4 check at
fmm_eps = 1e-6 and the 2000 random points exercise the multipole expansions themselves.
"""
import sys

import numpy as np
import pytest

from capsule_fem.stokes import _kernels as bk
from capsule_fem.stokes.flows import LinearFlow
from capsule_fem.mesh.shapes import icosphere, spheroid
from capsule_fem.stokes.greens import stokeslet_apply, stresslet_apply
from capsule_fem.stokes.solver import StokesSolver

REASON = ("fmm3dpy is not installed: the optional FMM backend is NOT tested "
          "(pip install 'capsule-fem[fmm]')")
COND = 5.0          # deflated second-kind operator, lambda = 5 (module docstring)
ZERO_FLOW = LinearFlow(np.zeros((3, 3)))


@pytest.fixture(scope="module")
def fmm3dpy():
    return pytest.importorskip("fmm3dpy", reason=REASON)


def load(x):
    """A smooth, nontrivial load with normal and tangential parts (viscous units)."""
    return np.stack([np.sin(2 * x[:, 1]) + x[:, 2], x[:, 0] * x[:, 2],
                     np.cos(x[:, 0]) - 0.5 * x[:, 1] ** 2], axis=1)


def rel_l2(a, b):
    return float(np.linalg.norm(a - b) / np.linalg.norm(b))


# ----------------------------------------------------------------------------- normalisation
def test_fmm_sums_match_our_kernels_exactly_at_small_n(fmm3dpy):
    # fmm3dpy's Stokeslet is G/(8 pi) and its stresslet (3/(4 pi)) r (r.mu)(r.nu)/r^5 with
    # r = target - source; ours use r = source - target and T = -6 rrr/r^5: _fmm scales both by
    # +8 pi.  Oracle: the numpy kernels in an explicit double loop.  200 points: FMM3D sums
    # directly, so round-off (eps 1e-12 requested, 1e-11 allowed).
    from capsule_fem.stokes import _fmm
    rng = np.random.default_rng(0)
    n = 200
    x, g, q, a = (rng.standard_normal((n, 3)) for _ in range(4))
    r = x[None, :, :] - x[:, None, :]                  # r[i, j] = x_j - x_i
    off = ~np.eye(n, dtype=bool)
    S = np.where(off[..., None], stokeslet_apply(np.where(off[..., None], r, 1.0), g[None]), 0).sum(1)
    K = np.where(off[..., None], stresslet_apply(np.where(off[..., None], r, 1.0), q[None], a[None]), 0).sum(1)
    assert rel_l2(_fmm.stokeslet_sums(x, g, 1e-12)[0], S) < 1e-11
    assert rel_l2(_fmm.stresslet_sum(x, q, a, 1e-12)[0], K) < 1e-11
    M = np.zeros((n, 3, 3))
    bk.stresslet_flux(x, a, M)
    assert rel_l2(_fmm.stresslet_flux(x, a, 1e-12), M) < 1e-11


def test_fmm_expansions_meet_requested_precision(fmm3dpy):
    # 2000 random points in a unit cube: FMM3D uses its expansions at eps = 1e-6 (the error is
    # 4e-7 to 7e-7, far above round-off).  Bound: 10 eps, relative l2 (the FMM's precision
    # target; factor 10 for the norm and the points).
    from capsule_fem.stokes import _fmm
    rng = np.random.default_rng(3)
    n, eps = 2000, 1e-6
    x, g, a = rng.random((n, 3)), rng.standard_normal((n, 3)), rng.standard_normal((n, 3))
    S = np.zeros((n, 3))
    bk.stokeslet_sum(x, g, S)
    K = np.zeros((n, 3))
    bk.stresslet_sum(x, a, g, K)                       # subtracted: sum (g_j - g_i) . T . a_j
    M = _fmm.stresslet_flux(x, a, eps)
    Kf = _fmm.stresslet_sum(x, g, a, eps)[0] - np.einsum("ipm,im->ip", M, g)
    assert rel_l2(_fmm.stokeslet_sums(x, g, eps)[0], S) < 10 * eps
    assert rel_l2(Kf, K) < 10 * eps


# ----------------------------------------------------------------------------- solver
@pytest.mark.parametrize("level", [2, 3])
@pytest.mark.parametrize("lam", [1.0, 5.0])
def test_fmm_and_dense_velocities_agree(fmm3dpy, level, lam):
    # AR-2 prolate, nontrivial load, shear.  Bound: FMM eps (relative l2, 10x margin) plus, for
    # lambda != 1, COND x (both GMRES residuals, tol each) -- see the module docstring.
    m = spheroid(2.0, level)
    x, f = m.points, load(m.points)
    dense = StokesSolver(m, lam)
    fmm = StokesSolver(m, lam, backend="fmm")
    bound = 10 * fmm.fmm_eps + (0.0 if lam == 1.0 else COND * 2 * dense.tol)
    for step in range(3 if level == 2 else 2):          # cold start, then warm starts
        xs = x * (1.0 + 0.01 * step)
        ud, uf = dense.velocity(xs, f), fmm.velocity(xs, f)
        disturbance = ud - dense.flow.velocity(xs, 0.0)
        assert rel_l2(uf - dense.flow.velocity(xs, 0.0), disturbance) < bound
        # same algorithm, same stopping rule, operators equal to eps << tol: same count
        assert fmm.last_iterations == dense.last_iterations


@pytest.mark.parametrize("lam", [1.0, pytest.param(5.0, marks=pytest.mark.slow)])
def test_fmm_expansions_in_the_solver(fmm3dpy, lam):
    # Level 4 (2562 nodes) at fmm_eps = 1e-6: the far field really goes through the expansions
    # (errors seen: 1.7e-8 at lambda = 1, 9e-8 at lambda = 5, relative l2).  Bound as above,
    # the FMM term times COND for lambda != 1.  lambda = 5 costs ~14 FMM calls (3-10 s on the
    # shared 2 cores): in the slow set.
    m = spheroid(2.0, 4)
    x, f = m.points, load(m.points)
    dense = StokesSolver(m, lam)
    fmm = StokesSolver(m, lam, backend="fmm", fmm_eps=1e-6)
    ud, uf = dense.velocity(x, f), fmm.velocity(x, f)
    ui = dense.flow.velocity(x, 0.0)
    bound = 10 * fmm.fmm_eps * (1.0 if lam == 1.0 else COND) + (0.0 if lam == 1.0 else COND * 2 * dense.tol)
    assert rel_l2(uf - ui, ud - ui) < bound
    assert fmm.last_iterations == dense.last_iterations


@pytest.mark.parametrize("lam", [0.2, 5.0, 100.0])
def test_fmm_gmres_iterations_unchanged(fmm3dpy, lam):
    # The Python GMRES of the fmm path is the compiled one's algorithm: identical counts on
    # cold and warm (extrapolated) starts, lambda from 0.2 to 100, AR-2 level 2.
    m = spheroid(2.0, 2)
    dense, fmm = StokesSolver(m, lam), StokesSolver(m, lam, backend="fmm")
    counts = []
    for step in range(4):
        xs = m.points @ np.diag([1.0 + 0.01 * step, 1.0, 1.0 - 0.01 * step])
        f = load(xs)
        dense.velocity(xs, f)
        fmm.velocity(xs, f)
        counts.append((dense.last_iterations, fmm.last_iterations))
    assert all(d == q for d, q in counts), counts
    assert all(d > 0 for d, _ in counts)               # GMRES really ran


@pytest.mark.parametrize("lam", [0.2, 5.0])
def test_fmm_rigid_body_flow_is_reproduced(fmm3dpy, lam):
    # As tests/test_stokes.py: with zero load the drop moves with a rigid-body flow; rigid
    # motions are exact discrete eigenvectors, so the error is GMRES tol (1e-12) x cond plus the
    # FMM's eps (1e-12 requested) x cond: 1e-10 allowed, as for the dense backend.
    m = spheroid(2.0, 2)
    W = np.array([[0.0, -0.5, 0.2], [0.5, 0.0, -0.1], [-0.2, 0.1, 0.0]])
    solver = StokesSolver(m, lam, flow=LinearFlow(W), tol=1e-12, backend="fmm", fmm_eps=1e-12)
    u = solver.velocity(m.points, np.zeros((m.n_points, 3)))
    assert np.abs(u - m.points @ W.T).max() < 1e-10


@pytest.mark.parametrize("lam", [1.0, 5.0])
def test_fmm_uniform_traction_translates_sphere(fmm3dpy, lam):
    # docs/theory.md "Reference values": uniform traction F/(4 pi a^2) moves a sphere at U = F/(6 pi mu a) for
    # every lambda.  Level 3: the dense solver's discretisation error there is 4.2e-3 (lambda =
    # 1) to 6.3e-3 (lambda = 0.01) (tests/test_stokes.py); 8e-3 allowed, and the FMM must add
    # nothing beyond eps (tol 1e-10: GMRES term negligible).
    m = icosphere(3)
    F = np.array([1.0, 0.3, -0.2])
    U = F / (6 * np.pi)
    f = np.tile(F / (4 * np.pi), (m.n_points, 1))
    uf = StokesSolver(m, lam, flow=ZERO_FLOW, tol=1e-10, backend="fmm").velocity(m.points, f)
    ud = StokesSolver(m, lam, flow=ZERO_FLOW, tol=1e-10).velocity(m.points, f)
    assert np.abs(uf - U).max() / np.linalg.norm(U) < 8e-3
    assert rel_l2(uf, ud) < 10 * 1e-9 + COND * 2e-10


def test_fmm_double_layer_matches_dense(fmm3dpy):
    # D[q] through the FMM (stresslet sum minus q_i . flux) equals the subtracted dense sum.
    m = spheroid(2.0, 3)
    q = load(m.points)
    d = StokesSolver(m, 5.0).double_layer(m.points, q)
    f = StokesSolver(m, 5.0, backend="fmm").double_layer(m.points, q)
    assert rel_l2(f, d) < 10 * 1e-9


# ----------------------------------------------------------------------------- without fmm3dpy
def test_fmm_backend_without_fmm3dpy_names_the_extra(monkeypatch):
    # Runs whether or not fmm3dpy is installed: a None entry in sys.modules makes the import fail.
    monkeypatch.setitem(sys.modules, "fmm3dpy", None)
    with pytest.raises(ImportError, match=r"capsule-fem\[fmm\]"):
        StokesSolver(icosphere(1), 1.0, backend="fmm")
    StokesSolver(icosphere(1), 1.0)                     # the dense default does not need it


def test_bad_backend_is_rejected():
    with pytest.raises(ValueError, match="backend"):
        StokesSolver(icosphere(1), 1.0, backend="gpu")
