"""Tangent stiffness of the elastic residual and the Jacobian of the membrane load.

Tolerances.  Central differences with step h along a direction v err by the truncation
h^2 |R'''| / 6 plus the round-off eps |R| / h.  On these level 1-2 meshes (edges ~0.2-0.4 a,
deformations of O(1)) the error is observed to fall as h^2 (3e-8 relative at h = 1e-5,
3e-10 at h = 1e-6) and the round-off at h = 1e-6 is ~1e-16 / 1e-6 = 1e-10: the 1e-6
relative tolerance leaves a margin of over 100 for the differences of
:func:`force_density_jacobian` itself (step 1e-5 of the mean edge) and of the check.
Identities exact in exact arithmetic (symmetry, the rigid modes) are held to round-off,
1e-12 of the largest entry times |v| (sums of a few dozen O(1) products: ~100 ulps).
"""
import numpy as np
import pytest

from capsule_fem.membrane.fem import ReferenceSurface, elastic_residual
from capsule_fem.membrane.laws import NeoHookean, Skalak, Tension
from capsule_fem.membrane.membrane import Membrane
from capsule_fem.membrane.tangent import (
    SparsePlusLowRank,
    elastic_tangent,
    force_density_jacobian,
    greedy_colours,
    load_pattern,
)
from capsule_fem.mesh.shapes import icosphere, spheroid

LAWS = [Skalak(1.0), Skalak(10.0), NeoHookean(), Tension(1.7)]
FD_RTOL = 1e-6        # central-difference truncation + round-off bound (module docstring)
ROUND_OFF = 1e-12     # exact identities (module docstring)
H = 1e-6              # step of the checks' own central differences


def deformed(points, seed):
    """Stretched, sheared and noisy copy of the reference points."""
    rng = np.random.default_rng(seed)
    stretch_shear = np.array([[1.25, 0.15, 0.0], [0.0, 0.85, 0.1], [0.05, 0.0, 1.05]])
    return points @ stretch_shear + 0.02 * rng.standard_normal(points.shape)


def direction(shape, seed):
    v = np.random.default_rng(seed).standard_normal(shape)
    return v / np.abs(v).max()


def rel_err(a, b):
    return np.abs(a - b).max() / np.abs(b).max()


@pytest.fixture(scope="module")
def sphere2():
    m = icosphere(2)
    return m, ReferenceSurface.build(m.points, m.triangles)


@pytest.mark.parametrize("law", LAWS, ids=repr)
def test_laws_second_derivatives_match_finite_differences(law):
    rng = np.random.default_rng(1)
    I1, I2 = rng.uniform(0.0, 1.0, 20), rng.uniform(-0.3, 1.0, 20)
    W11, W12, W22 = law.d2W_dI2(I1, I2)
    h = 1e-6   # the FD bound above, for O(1) derivatives
    d1 = [(p - m) / (2 * h) for p, m in zip(law.dW_dI(I1 + h, I2), law.dW_dI(I1 - h, I2))]
    d2 = [(p - m) / (2 * h) for p, m in zip(law.dW_dI(I1, I2 + h), law.dW_dI(I1, I2 - h))]
    for exact, fd in [(W11, d1[0]), (W12, d1[1]), (W12, d2[0]), (W22, d2[1])]:
        np.testing.assert_allclose(exact, fd, rtol=FD_RTOL, atol=FD_RTOL)


@pytest.mark.parametrize("law", LAWS, ids=repr)
def test_tangent_matches_residual_differences(sphere2, law):
    m, ref = sphere2
    x = deformed(m.points, 0)
    K = elastic_tangent(ref, x, law)
    for seed in (1, 2):
        v = direction(x.shape, seed)
        fd = (elastic_residual(ref, x + H * v, law) - elastic_residual(ref, x - H * v, law)) / (2 * H)
        assert rel_err(K @ v.ravel(), fd.ravel()) <= FD_RTOL


@pytest.mark.parametrize("law", LAWS, ids=repr)
def test_tangent_is_symmetric(sphere2, law):
    # the second variation of an energy; the form is symmetric term by term
    m, ref = sphere2
    K = elastic_tangent(ref, deformed(m.points, 3), law)
    assert abs(K - K.T).max() <= ROUND_OFF * abs(K).max()


@pytest.mark.parametrize("law", LAWS, ids=repr)
def test_tangent_rigid_modes(sphere2, law):
    m, ref = sphere2
    x = deformed(m.points, 4)
    omega = np.array([0.3, -0.7, 0.5])
    K = elastic_tangent(ref, x, law)
    scale = ROUND_OFF * abs(K).max() * np.sqrt(3 * m.n_points)
    # translations: R depends on gradients of x only
    assert np.abs(K @ np.tile([0.2, -1.0, 0.4], m.n_points)).max() <= scale
    # rotating x rotates R (frame indifference), so K (omega x x) = omega x R at any state
    KR = (K @ np.cross(omega, x).ravel()).reshape(-1, 3)
    assert np.abs(KR - np.cross(omega, elastic_residual(ref, x, law))).max() <= scale
    if law.elastic:   # stress-free rest state: R = 0, so both rigid modes are null
        K0 = elastic_tangent(ref, m.points, law)
        assert np.abs(K0 @ np.cross(omega, m.points).ravel()).max() <= ROUND_OFF * abs(K0).max()


def test_colouring_is_valid_and_counts_match_the_docstring():
    # counts quoted in capsule_fem.membrane.tangent's docstring
    for level, n_colours in [(1, 21), (2, 34), (3, 35), (4, 36)]:
        m = icosphere(level)
        pattern = load_pattern(m.triangles, m.n_points)
        colour = greedy_colours(pattern)
        assert colour.max() + 1 == n_colours
        assert greedy_colours(load_pattern(m.triangles, m.n_points, rings=1)).max() + 1 == (
            12 if level == 1 else 14)
        rows = np.repeat(np.arange(m.n_points), np.diff(pattern.indptr))
        pairs = rows * n_colours + colour[pattern.indices]
        assert len(np.unique(pairs)) == len(pairs)   # no row meets a colour twice


def membrane(level, bending_force):
    """AR 2 prolate capsule as in the paper's scenes: Skalak C = 10, kB 0.2, c0 = "rest"."""
    m = spheroid(2.0, level)
    if bending_force is None:
        return m, Membrane(m, Skalak(10.0))
    return m, Membrane(m, Skalak(10.0), bending_modulus=0.2, spontaneous_curvature="rest",
                       bending_force=bending_force)


@pytest.mark.parametrize("bending_force", ["balanced", "pointwise", "variational", None])
def test_force_density_jacobian_matches_differences(bending_force):
    m, mem = membrane(2, bending_force)
    x = deformed(m.points, 5)
    J = force_density_jacobian(mem, x)
    assert isinstance(J, SparsePlusLowRank) == (bending_force == "balanced")
    for seed in (6, 7):
        v = direction(x.shape, seed)
        fd = (mem.force_density(x + H * v) - mem.force_density(x - H * v)) / (2 * H)
        assert rel_err(J @ v.ravel(), fd.ravel()) <= FD_RTOL


@pytest.mark.parametrize("bending_force", ["balanced", "pointwise"])
def test_force_density_jacobian_has_every_entry(bending_force):
    # level 1 (42 nodes): the dense Jacobian, column by column
    m, mem = membrane(1, bending_force)
    x = deformed(m.points, 8)
    n = 3 * m.n_points
    dense = np.empty((n, n))
    for k in range(n):
        e = np.zeros(n)
        e[k] = H
        e = e.reshape(-1, 3)
        dense[:, k] = (mem.force_density(x + e) - mem.force_density(x - e)).ravel() / (2 * H)
    J = force_density_jacobian(mem, x)
    assert np.abs(dense - J.toarray()).max() <= FD_RTOL * np.abs(dense).max()
