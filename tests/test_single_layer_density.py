"""The paper's lambda != 1 formulation (flow.formulation = "single-layer-density",
capsule_fem.stokes.single_layer_density): u = u_inf + S[q] with the density q of
q - kappa D'[q] = f / (4 pi (1 + lambda)) + kappa f_inf / (4 pi).

Mirrors the direct form's tests (tests/test_stokes.py, tests/test_jeffery_rigid.py) on
icospheres / spheroids of levels 1, 2, 3 (h the mean edge length), with observed orders
(tests/helpers/convergence.py).  Measured values are recorded in each test; thresholds are the
measured order less ~0.3 and the measured finest-level error times ~1.3.
"""
import numpy as np
import pytest

from capsule_fem.mesh.shapes import icosphere, spheroid
from capsule_fem.mesh.topology import edge_lengths
from capsule_fem.stokes import _kernels as bk
from capsule_fem.stokes.flows import LinearFlow, SimpleShear
from capsule_fem.stokes.single_layer_density import SingleLayerDensitySolver, make_solver
from capsule_fem.stokes.solver import StokesSolver, rigid_modes

from helpers.convergence import assert_order_above
from helpers.rigid import rigid_fit

LEVELS = (1, 2, 3)
ZERO_FLOW = LinearFlow(np.zeros((3, 3)))


@pytest.fixture(scope="module")
def spheres():
    return {lev: icosphere(lev) for lev in LEVELS}


def h_of(m):
    return float(np.mean(edge_lengths(m.points, m.triangles)))


def geometry(m):
    w, a = np.zeros(m.n_points), np.zeros((m.n_points, 3))
    bk.nodal_geometry(m.points, m.triangles, w, a)
    return w, a


# ----------------------------------------------------------------------------- the operator
def test_lambda_one_is_the_single_layer_bitwise():
    # At lambda = 1 q = f / (8 pi) and u = u_inf + S[f] / (8 pi): the solver runs
    # StokesSolver's own code, so the two formulations agree bit for bit.
    m = spheroid(2.0, 2)
    f = np.random.default_rng(1).normal(size=m.points.shape)
    u_direct = StokesSolver(m, 1.0).velocity(m.points, f, 0.3)
    s = SingleLayerDensitySolver(m, 1.0)
    assert np.array_equal(s.velocity(m.points, f, 0.3), u_direct)
    assert np.array_equal(s.density(m.points, f), f / (8 * np.pi))
    assert s.warm_start is None and s.last_iterations == 0


def test_adjoint_is_the_weighted_transpose_of_the_double_layer():
    # D'_h = W^{-1} D_h^T W (_adjoint module docstring): <p, D' q>_W = <D p, q>_W to round-off,
    # and the rigid motions are exact left eigenvectors with eigenvalue -1 (D_h V = -V,
    # test_stokes.py), so V^T W D'[q] = -V^T W q to round-off.
    m = spheroid(2.0, 2)
    x = m.points + 0.02 * np.random.default_rng(2).normal(size=m.points.shape)
    w, _ = geometry(m.copy(points=x))
    p, q = np.sin(2 * x) + 0.5, np.cos(3 * x[:, [1, 2, 0]])
    s = SingleLayerDensitySolver(m, 5.0)
    lhs = (w[:, None] * p * s.adjoint_double_layer(x, q)).sum()
    rhs = (w[:, None] * s.double_layer(x, p) * q).sum()
    assert abs(lhs - rhs) < 1e-12 * abs(lhs)
    V = rigid_modes(x, w)
    W = np.repeat(w, 3)
    left = V.T @ (W * s.adjoint_double_layer(x, q).reshape(-1))
    assert np.abs(left + V.T @ (W * q.reshape(-1))).max() < 1e-12 * np.abs(q).max()


def test_adjoint_maps_the_normal_to_itself(spheres):
    # Continuum: D'[n] = n on a closed surface (PV Int T_ijk n_k dS = -4 pi delta_ij,
    # docs/theory.md "Reference values"; S[n] = 0 is its single-layer twin).  Measured, levels
    # 1-3, exact normals: 2.6e-1, 6.8e-2, 1.9e-2 (order 1.9, the double layer's O(h^2) of
    # test_stokes.py); threshold: less the margin.
    hs, errs = [], []
    for lev in LEVELS:
        m = spheres[lev]
        n = m.points / np.linalg.norm(m.points, axis=1)[:, None]
        errs.append(np.abs(SingleLayerDensitySolver(m, 5.0).adjoint_double_layer(m.points, n) - n).max())
        hs.append(h_of(m))
    assert_order_above(hs, errs, 1.6, "measured 1.9 less the margin")


def test_dense_and_matrix_free_adjoint_agree():
    # Two code paths of the same operator (and two GMRES of the same algorithm): round-off.
    m = spheroid(2.0, 2)
    f = np.random.default_rng(8).normal(size=m.points.shape)
    u_dense = SingleLayerDensitySolver(m, 0.2, tol=1e-12).velocity(m.points, f)
    u_free = SingleLayerDensitySolver(m, 0.2, tol=1e-12, dense_max_nodes=0).velocity(m.points, f)
    assert np.abs(u_dense - u_free).max() < 1e-10 * np.abs(u_dense).max()


# ----------------------------------------------------------------------------- physics
@pytest.mark.parametrize("lam", [0.01, 0.2, 5.0, 100.0])
def test_uniform_traction_translates_sphere_at_stokes_velocity(spheres, lam):
    # docs/theory.md "Reference values": uniform traction F/(4 pi a^2) on a sphere moves it rigidly
    # at U = F / (6 pi mu a) for every lambda (Hadamard-Rybczynski).  The load's net force goes
    # into q exactly (P b / (1 + kappa) = P f / (8 pi), module docstring).  Measured, levels
    # 1-3, at every lambda: 6.3e-2, 1.5e-2, 4.2e-3 (order 2.0; the direct form 1.8-2.3 on the
    # same meshes); thresholds: less the margin, 1.3x at level 3.  GMRES (tol 1e-10, cold)
    # 4-7 iterations at every lambda, as the direct form's 6-9: asserted <= 10.
    F = np.array([1.0, 0.3, -0.2])
    U = F / (6 * np.pi)
    hs, errs = [], []
    for lev in LEVELS:
        m = spheres[lev]
        s = SingleLayerDensitySolver(m, lam, flow=ZERO_FLOW, tol=1e-10)
        u = s.velocity(m.points, np.tile(F / (4 * np.pi), (m.n_points, 1)))
        assert s.last_iterations <= 10
        hs.append(h_of(m))
        errs.append(np.abs(u - U).max() / np.linalg.norm(U))
    assert_order_above(hs, errs, 1.7, f"lambda = {lam}: measured 2.0 less the margin")
    assert errs[-1] < 5.5e-3


@pytest.mark.parametrize("lam, order, finest", [(0.01, 1.5, 7e-3), (0.2, 1.5, 5e-3),
                                                (5.0, 0.8, 5e-3)])
def test_unloaded_sphere_in_shear_deforms_at_taylor_rate(spheres, lam, order, finest):
    # docs/theory.md "Reference values": dD/dt = 5 / (2 (2 lambda + 3)) at t = 0, i.e.
    # u.n = k n_x n_y with k = 5/(2 lambda + 3) (see test_stokes.py).  Errors relative to k/2,
    # levels 1-3, measured: lambda 0.01: 5.7e-2, 1.8e-2, 5.2e-3 (order 1.8); 0.2: 4.0e-2,
    # 1.3e-2, 3.7e-3 (1.8); 5: 1.6e-2, 9.8e-3, 3.8e-3 (1.1, local orders 0.8 then 1.4:
    # pre-asymptotic, smaller than the direct form's 7.5e-2, 2.1e-2, 5.3e-3 at every level).
    # Thresholds: the order less ~0.3, the level-3 error times 1.3.
    k = 5.0 / (2 * lam + 3)
    hs, errs = [], []
    for lev in LEVELS:
        m = spheres[lev]
        x = m.points
        n = x / np.linalg.norm(x, axis=1)[:, None]
        u = SingleLayerDensitySolver(m, lam).velocity(x, np.zeros_like(x))
        hs.append(h_of(m))
        errs.append(np.abs((u * n).sum(1) - k * n[:, 0] * n[:, 1]).max() / (k / 2))
    assert_order_above(hs, errs, order, f"lambda = {lam}: measured order less the margin")
    assert errs[-1] < finest


def test_taylor_rate_at_large_lambda_has_an_absolute_error(spheres):
    # At lambda = 100 the deformation rate k = 5/203 is O(1/lambda) while q is O(1): u is
    # u_inf + S[q] with the strain of u_inf cancelled to O(1/lambda), so the single layer's
    # quadrature error of the O(1) density is not reduced by 1/lambda (the direct form's is:
    # its right-hand side is 2 u_inf / (1 + lambda)).  Error of u.n relative to the rate of
    # strain |E| = 1/2, levels 1-3, measured: 3.6e-2, 6.2e-3, 7.5e-4 (order 2.9; the direct
    # form 3.1e-3, 8.1e-4, 2.1e-4, order 2.0); relative to k/2: 1.4, 0.25, 0.030.
    lam = 100.0
    k = 5.0 / (2 * lam + 3)
    hs, errs = [], []
    for lev in LEVELS:
        m = spheres[lev]
        x = m.points
        n = x / np.linalg.norm(x, axis=1)[:, None]
        u = SingleLayerDensitySolver(m, lam).velocity(x, np.zeros_like(x))
        hs.append(h_of(m))
        errs.append(np.abs((u * n).sum(1) - k * n[:, 0] * n[:, 1]).max() / 0.5)
    assert_order_above(hs, errs, 2.5, "measured 2.9 less the margin")
    assert errs[-1] < 1e-3


@pytest.mark.parametrize("lam", [0.01, 0.2, 5.0, 100.0, 1000.0])
def test_rigid_body_flow_is_reproduced(lam):
    # With zero load and a rigid-body undisturbed flow, f_inf = (L + L^T) . n = 0, so q = 0
    # and u = u_inf exactly (the single layer of nothing), at any lambda.
    m = spheroid(2.0, 2)
    W = np.array([[0.0, -0.5, 0.2], [0.5, 0.0, -0.1], [-0.2, 0.1, 0.0]])
    s = SingleLayerDensitySolver(m, lam, flow=LinearFlow(W), tol=1e-12)
    u = s.velocity(m.points, np.zeros((m.n_points, 3)))
    assert np.abs(u - m.points @ W.T).max() < 1e-12


def _rotation_to(axis):
    z = np.array([0.0, 0.0, 1.0])
    v = np.cross(z, axis)
    s, c = np.linalg.norm(v), float(z @ axis)
    vx = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + vx + vx @ vx * ((1 - c) / s**2)


@pytest.mark.parametrize("psi_deg, finest", [(0.0, 3.5e-3), (90.0, 1e-3)])
def test_viscous_spheroid_turns_at_jefferys_rate(psi_deg, finest):
    # Jeffery (1922), as tests/test_jeffery_rigid.py: an unloaded spheroid (r = 2) at
    # lambda = 1e3 turns at dpsi/dt = -(r^2 sin^2 psi + cos^2 psi)/(r^2 + 1).  Relative rate
    # errors, levels 1-3, measured: psi 0: 2.4e-2, 5.9e-3, 2.7e-3 (order 1.6); psi 90: 7.2e-3,
    # 1.8e-3, 7.7e-4 (1.6).  The direct form is 100x closer (4.6e-5 at level 2): its rigid
    # modes are exact eigenvectors, while here the rotation is u_inf + S[q] of an O(1) density
    # with the single layer's O(h)-O(h^2) quadrature error (the large-lambda caveat of the
    # module docstring).  Thresholds: order less ~0.4, level-3 error times ~1.3.
    R, lam = 2.0, 1.0e3
    a = np.radians(psi_deg)
    jeffery = -(R**2 * np.sin(a) ** 2 + np.cos(a) ** 2) / (R**2 + 1)
    hs, errs = [], []
    for lev in LEVELS:
        mesh = spheroid(R, lev)
        x = mesh.points @ _rotation_to(np.array([np.cos(a), np.sin(a), 0.0])).T
        m = mesh.copy(points=x)
        u = SingleLayerDensitySolver(m, lam).velocity(x, np.zeros_like(x))
        _, omega, _ = rigid_fit(x, u)
        hs.append(h_of(m))
        errs.append(abs(omega[2] / jeffery - 1.0))
    assert_order_above(hs, errs, 1.2, "measured 1.6 less the margin")
    assert errs[-1] < finest


@pytest.mark.parametrize("lam", [0.2, 5.0])
def test_agrees_with_the_direct_form_as_the_mesh_is_refined(lam):
    # Both discretise the same continuum velocity; their difference is the sum of their
    # discretisation errors.  Spheroid r = 2, smooth generic load (tangential and normal),
    # shear flow; levels 1-3, measured: lambda 0.2: 2.2e-2, 5.9e-3, 2.2e-3 (order 1.7);
    # 5: 3.5e-2, 7.9e-3, 3.2e-3 (1.7); the single layer of the tangential part of a load is
    # O(h) (test_stokes.py module docstring), the orders here are pre-asymptotic between 1
    # and 2.  Thresholds: order > 1.2, the level-3 difference times 1.3.
    hs, errs = [], []
    for lev in LEVELS:
        m = spheroid(2.0, lev)
        x = m.points
        f = np.sin(2 * x) + np.cos(x[:, [1, 2, 0]])
        ud = StokesSolver(m, lam, tol=1e-11).velocity(x, f)
        us = SingleLayerDensitySolver(m, lam, tol=1e-11).velocity(x, f)
        hs.append(h_of(m))
        errs.append(np.abs(us - ud).max() / np.abs(ud).max())
    assert_order_above(hs, errs, 1.2, f"lambda = {lam}: measured 1.7 less the margin")
    assert errs[-1] < {0.2: 3e-3, 5.0: 4.2e-3}[lam]


def test_translation_and_rotation_invariance():
    # Differences of positions only and vector-covariant quadrature: u(R x + c, R f; R L R^T)
    # = R u(x, f; L) to round-off x GMRES tolerance (as test_stokes.py).
    m = spheroid(2.0, 2)
    rng = np.random.default_rng(11)
    x = m.points + 0.03 * rng.normal(size=m.points.shape)
    f = rng.normal(size=x.shape)
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    R = q * np.sign(np.linalg.det(q))
    c = np.array([0.4, -1.2, 2.0])
    L = SimpleShear().gradient()
    base = SingleLayerDensitySolver(m, 5.0, flow=ZERO_FLOW, tol=1e-13).velocity(x, f)
    moved = SingleLayerDensitySolver(m, 5.0, flow=ZERO_FLOW, tol=1e-13).velocity(x @ R.T + c, f @ R.T)
    assert np.abs(moved - base @ R.T).max() < 1e-10 * np.abs(base).max()
    u1 = SingleLayerDensitySolver(m, 5.0, flow=LinearFlow(L), tol=1e-13).velocity(x, f)
    u2 = SingleLayerDensitySolver(m, 5.0, flow=LinearFlow(R @ L @ R.T), tol=1e-13).velocity(x @ R.T, f @ R.T)
    assert np.abs(u2 - u1 @ R.T).max() < 1e-10 * np.abs(u1).max()


@pytest.mark.parametrize("lam", [0.01, 100.0, 1.0e4])
def test_solve_stays_well_conditioned(lam):
    # The deflation keeps the iterations bounded at the ends of the lambda range (module
    # docstring; D'_h has D_h's spectrum).  Measured (tol 1e-8, cold, level 2, load sin 2x),
    # lambda 0.01 / 100 / 1e4: AR 2: 9 / 10 / 10 (the direct form 9 / 12 / 13); AR 5: 21 / 23 /
    # 22 (direct 19 / 26 / 27).  Bound: 25, above the AR-5 counts of both forms.
    for r in (2.0, 5.0):
        m = spheroid(r, 2)
        f = np.sin(2 * m.points)
        s = SingleLayerDensitySolver(m, lam)
        s.velocity(m.points, f)
        assert s.last_iterations <= 25 and s.last_residual is None


def test_warm_start_reduces_iterations_and_keeps_answer():
    # As the direct form's: the same configuration again needs no Arnoldi step; the warm start
    # round-trips through warm_start / set_warm_start (restarts).
    m = spheroid(2.0, 2)
    f = np.random.default_rng(6).normal(size=m.points.shape)
    s = SingleLayerDensitySolver(m, 5.0, tol=1e-10)
    u_cold = s.velocity(m.points, f)
    cold = s.last_iterations
    saved = s.warm_start
    u_again = s.velocity(m.points, f)
    assert s.last_iterations == 0
    assert np.abs(u_again - u_cold).max() < 1e-8 * np.abs(u_cold).max()
    s.velocity(m.points * 1.001, f)
    assert s.last_iterations < cold
    s.set_warm_start(saved)
    assert np.array_equal(s.warm_start, saved)


# ----------------------------------------------------------------------------- wiring
def test_make_solver_and_backend():
    m = icosphere(1)
    assert type(make_solver(m, 5.0)) is StokesSolver
    assert type(make_solver(m, 5.0, formulation="single-layer-density")) is SingleLayerDensitySolver
    with pytest.raises(ValueError, match="formulation"):
        make_solver(m, 5.0, formulation="indirect")
    with pytest.raises(ValueError, match="backend"):
        SingleLayerDensitySolver(m, 5.0, backend="fmm")


def test_scene_key():
    from capsule_fem.model.model import build_model
    from capsule_fem.model.scene import SceneError, parse_scene, scene_differences, scene_to_toml

    base = parse_scene({"capsule": {"mesh_level": 1}, "flow": {"viscosity_ratio": 5.0}})
    assert base.flow.formulation == "direct"
    assert "formulation" not in scene_to_toml(base)       # the default leaves the text as it was
    assert type(build_model(base).solver) is StokesSolver
    other = parse_scene({"capsule": {"mesh_level": 1},
                         "flow": {"viscosity_ratio": 5.0, "formulation": "single-layer-density"}})
    assert 'formulation = "single-layer-density"' in scene_to_toml(other)
    assert type(build_model(other).solver) is SingleLayerDensitySolver
    # physics: not a change a resume may make
    assert any(d.startswith("flow.formulation") for d in scene_differences(other, base))
    with pytest.raises(SceneError, match="formulation"):
        parse_scene({"flow": {"formulation": "indirect"}})
