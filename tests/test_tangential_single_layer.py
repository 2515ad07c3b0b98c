"""The single layer's strain subtraction (StokesSolver(single_layer_rule="strain-subtraction"),
scene key flow.single_layer_rule): the tangential part of a load converges at O(h^2).

Today's rule ("vertex", the default) subtracts the normal part of the target's density
(S[n] = 0), so normal loads converge at O(h^2), but the tangential part keeps the far-field
vertex rule's O(h) error (per triangle ~ h^4 / d^3 from the density at the target, summed over
the surface ~ h).  The strain subtraction also removes the tangential part a_i of the target's
density, as the field E_i . n of the linear strain E_i = b m + m b (E_i . n_i = a_i), and adds
back its single layer from the reciprocal identity (interior flow u = E . x, stress 2 E, at a
surface point; exact on any closed surface, see capsule_fem/stokes/_kernels.py):

    S[E . n](x_i) = (1/2) Int (E . (x - x_i)) . T(x - x_i) . n dS,

computed by the (second-order) vertex-rule double layer.  The remaining density vanishes at the
target and its vertex rule is O(h^2) too.

Closed forms on the unit sphere (unnormalised S[f] = Int G . f dS, G = I/r + r r/r^3):

* toroidal loads f = x x grad P_l (P_l a solid harmonic of degree l):
  S[f] = 8 pi / (2l + 1) f on the sphere.  Derivation as in test_stokes.py's
  reference_sphere_normal_harmonic: S[f] = 2 Phi - grad(x . Phi - Psi) with the Laplace single
  layers Phi_j = Int f_j / r dS and Psi = Int y . f / r dS; y . f = 0, and each Cartesian
  component of x x grad P_l is a degree-l harmonic, so Phi = 4 pi f / (2l + 1) inside and
  x . Phi = 0.  l = 1, f = x x omega, is the rigid rotation's: a sphere rotating at omega in
  a fluid of viscosity 1 puts the force density 3 omega x n on the fluid and moves it at
  omega x x on its surface (the rotlet of torque 8 pi omega), so S[omega x n] = (8 pi / 3)
  omega x x, the same closed form.
* poloidal l = 1: f = grad_s(e . x) = e - (e . n) n, S[f] = (16 pi / 3) e - S[(e . n) n]
  (Int G dS = 16 pi / 3 I, docs/theory.md "Reference values"; the normal harmonic load's
  closed form A_1 Y n + B_1 grad_s Y, A_1 = 32 pi / 15, B_1 = 24 pi / 15, from
  reference_sphere_normal_harmonic in test_stokes.py).

The l = 1 toroidal load is also the lambda != 1 check: the interior flow of a membrane carrying
f = omega x n is a rigid rotation (no stress), so the velocity is omega x x / 3 at every
viscosity ratio, and the strain subtraction is used in the second-kind equation's right side.

Errors are max-norm, relative to 16 pi / 3 (test_stokes.py's scale); h the mean edge length of
icosphere levels 2, 3, 4.  Measured numbers (when written) are in each test; thresholds are
the measured orders less ~0.15 and 1.25x the measured level-4 errors.
"""
import numpy as np
import pytest

from capsule_fem.mesh.shapes import icosphere, spheroid
from capsule_fem.mesh.topology import edge_lengths
from capsule_fem.stokes.flows import LinearFlow
from capsule_fem.stokes.solver import StokesSolver

from helpers.convergence import assert_order_above, observed_order

LEVELS = (2, 3, 4)
RULES = ("vertex", "strain-subtraction")
ZERO_FLOW = LinearFlow(np.zeros((3, 3)))
SCALE = 16 * np.pi / 3
OMEGA = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
E_DIR = np.array([0.2, 0.7, -0.4]) / np.linalg.norm([0.2, 0.7, -0.4])


def reference_sphere_loads(x):
    """{name: (load, Int G . load dS)} at the nodes x of a unit-sphere mesh (module docstring)."""
    n = x / np.linalg.norm(x, axis=1)[:, None]
    tor1 = np.cross(n, OMEGA)                                    # x x grad(omega . x)
    tor2 = np.cross(n, np.stack([n[:, 1], n[:, 0], 0 * n[:, 0]], 1))   # x x grad(x y)
    y = (n @ E_DIR)[:, None]
    pol1 = E_DIR - y * n
    a1, b1 = 32 * np.pi / 15, 24 * np.pi / 15
    normal = (n[:, 0] * n[:, 1])[:, None] * n                   # (x y) n, l = 2
    grad_s = np.stack([n[:, 1], n[:, 0], 0 * n[:, 0]], 1) - 2 * (n[:, 0] * n[:, 1])[:, None] * n
    a2, b2 = 16 * np.pi * 6 / 105, 24 * np.pi / 105
    return {"toroidal-1": (tor1, 8 * np.pi / 3 * tor1),
            "toroidal-2": (tor2, 8 * np.pi / 5 * tor2),
            "poloidal-1": (pol1, SCALE * E_DIR - a1 * y * n - b1 * pol1),
            "normal-2": (normal, a2 * (n[:, 0] * n[:, 1])[:, None] * n + b2 * grad_s)}


@pytest.fixture(scope="module")
def errors():
    """{(rule, load): [error at each level]}, h: the mean edge lengths, and the level-4
    single layers {(rule, load): S[f]} (one solver per level and rule)."""
    out, hs, s4 = {}, [], {}
    for lev in LEVELS:
        m = icosphere(lev)
        hs.append(np.mean(edge_lengths(m.points, m.triangles)))
        loads = reference_sphere_loads(m.points)
        for rule in RULES:
            s = StokesSolver(m, single_layer_rule=rule)
            for name, (f, exact) in loads.items():
                u = s.single_layer(m.points, f) * 8 * np.pi
                out.setdefault((rule, name), []).append(np.abs(u - exact).max() / SCALE)
                if lev == 4:
                    s4[(rule, name)] = u
    return out, hs, s4


# measured (levels 2, 3, 4; level 5 in brackets), strain subtraction / today's vertex rule:
#   toroidal-1: 7.6e-3, 2.2e-3, 5.6e-4 (1.4e-4): order 1.89  /  5.8e-3, 4.9e-4, 9.6e-4 (6.6e-4): 1.30
#   toroidal-2: 9.1e-3, 2.0e-3, 4.5e-4 (1.1e-4): order 2.18  /  7.1e-3, 8.8e-4, 1.2e-3 (1.8e-4): 1.30
#   poloidal-1: 1.0e-2, 2.8e-3, 7.4e-4 (1.9e-4): order 1.92  /  8.6e-3, 2.1e-3, 7.5e-4 (5.6e-4): 1.77
# (the vertex rule's small level-3 errors are a cancellation of its O(h) quadrature error
# against the flat polyhedron's geometric error, which is 1.3e-2 / 3.1e-3 at levels 2 / 3 for
# toroidal-1: converged quadrature on the same polyhedron; the O(h) stall shows from level 4)
TANGENTIAL = {"toroidal-1": (1.89, 5.6e-4), "toroidal-2": (2.18, 4.5e-4), "poloidal-1": (1.92, 7.4e-4)}


@pytest.mark.parametrize("load", sorted(TANGENTIAL))
def test_tangential_load_is_second_order_with_strain_subtraction(errors, load):
    out, hs, _ = errors
    order, e4 = TANGENTIAL[load]
    errs = out[("strain-subtraction", load)]
    assert_order_above(hs, errs, max(1.75, order - 0.15),
                       f"{load}: measured {order} (module docstring), less ~0.15")
    assert errs[-1] < 1.25 * e4, errs


@pytest.mark.parametrize("load", ["toroidal-1", "toroidal-2"])
def test_todays_rule_is_not_second_order_on_tangential_loads(errors, load):
    # documents the O(h) of the default rule: fitted order 1.30 for both toroidal loads over
    # levels 2-4, local orders 3.6 / -1.0 and 3.0 / -0.4 (the level-3 cancellation above), and
    # the level-4 error above the strain subtraction's (9.6e-4 vs 5.6e-4, 1.2e-3 vs 4.5e-4)
    out, hs, _ = errors
    old, new = out[("vertex", load)], out[("strain-subtraction", load)]
    assert observed_order(hs, old) < 1.5, old
    assert old[-1] > 1.5 * new[-1], (old, new)


def test_normal_part_stays_second_order(errors):
    # the normal harmonic load (x y) n (test_stokes.py: 2.9e-3, 6.2e-4, 1.3e-4, order 2.26 with
    # today's rule); the strain subtraction measured 2.87e-3, 6.18e-4, 1.27e-4, order 2.26, and
    # differs from today's rule by 3e-6 at level 4 (the load's tangential part with respect to
    # the discrete vertex normals is O(h^2) small)
    out, hs, s4 = errors
    errs = out[("strain-subtraction", "normal-2")]
    assert_order_above(hs, errs, 1.8, "measured 2.26 less the margin of test_stokes.py")
    assert errs[-1] < 1.6e-4
    diff = np.abs(s4[("strain-subtraction", "normal-2")] - s4[("vertex", "normal-2")]).max() / SCALE
    assert diff < 1e-5


def test_agrees_with_todays_rule_within_its_error_at_level_4(errors):
    # sphere: |new - old| at level 4 measured 1.48e-3, 1.55e-3, 1.44e-3 for toroidal-1, -2 and
    # poloidal-1, i.e. 1.3-1.9x today's error there and the new rule the closer to the closed form
    out, _, s4 = errors
    for load in TANGENTIAL:
        diff = np.abs(s4[("strain-subtraction", load)] - s4[("vertex", load)]).max() / SCALE
        old, new = out[("vertex", load)][-1], out[("strain-subtraction", load)][-1]
        assert diff < 2.0 * old, (load, diff, old)
        assert new < old, (load, new, old)


def test_agrees_with_todays_rule_on_a_spheroid():
    # AR 2 prolate spheroid, a smooth generic load (normal and tangential parts, no closed form):
    # |new - old| / max |S| measured 2.3e-2, 4.4e-3, 2.7e-3 at levels 2, 3, 4 (1.4e-3 at level 5,
    # falling as O(h): today's rule's tangential error).  Against the level-5 strain subtraction
    # the strain subtraction converges as O(h^2) (1.3e-2, 3.2e-3, 6.9e-4: order 2.14) and today's
    # rule stalls (2.2e-2, 4.6e-3, 2.6e-3).  Level 4 only here (~1 s); bound 1.25x measured.
    m = spheroid(2.0, 4)
    x = m.points
    f = np.stack([np.sin(2 * x[:, 1]) + x[:, 2] ** 2, np.cos(x[:, 0]) * x[:, 2], 0.5 + x[:, 0] * x[:, 1]], 1)
    old = StokesSolver(m).single_layer(x, f)
    new = StokesSolver(m, single_layer_rule="strain-subtraction").single_layer(x, f)
    assert np.abs(new - old).max() / np.abs(new).max() < 1.25 * 2.7e-3


@pytest.mark.parametrize("lam", [0.2, 5.0])
def test_rotational_load_at_viscosity_ratio(lam):
    # module docstring: u = omega x x / 3 for the load omega x n at every lambda.  Measured
    # (max error relative to |omega| / 3): lambda 0.2: 1.5e-2, 4.4e-3, 1.1e-3, order 1.88;
    # lambda 5: 1.5e-2, 4.2e-3, 1.1e-3, order 1.92.  Today's rule: 1.2e-2, 1.4e-3, 2.2e-3 and
    # 1.2e-2, 5.3e-4, 1.6e-3 (orders 1.22, 1.42).
    hs, errs = [], []
    for lev in LEVELS:
        m = icosphere(lev)
        x = m.points
        n = x / np.linalg.norm(x, axis=1)[:, None]
        s = StokesSolver(m, lam, flow=ZERO_FLOW, single_layer_rule="strain-subtraction")
        u = s.velocity(x, np.cross(OMEGA, n))
        hs.append(np.mean(edge_lengths(x, m.triangles)))
        errs.append(np.abs(u - np.cross(OMEGA, n) / 3).max() * 3)
    assert_order_above(hs, errs, 1.75, f"lambda = {lam}: measured 1.88-1.92 less ~0.15")
    assert errs[-1] < 1.25 * 1.15e-3


def test_rule_is_checked():
    m = icosphere(1)
    with pytest.raises(ValueError, match="single_layer_rule"):
        StokesSolver(m, single_layer_rule="exact")
    with pytest.raises(ValueError, match="normal_subtraction"):
        StokesSolver(m, single_layer_rule="strain-subtraction", normal_subtraction=None)
    with pytest.raises(ValueError, match="backend"):
        StokesSolver(m, single_layer_rule="strain-subtraction", backend="fmm")


def test_scene_key_builds_the_solver_and_is_not_resumable():
    from capsule_fem.model.model import build_model
    from capsule_fem.model.scene import SceneError, parse_scene, scene_differences, scene_to_toml

    base = parse_scene({})
    new = parse_scene({"flow": {"single_layer_rule": "strain-subtraction"}})
    assert build_model(base).solver.single_layer_rule == "vertex"
    assert build_model(new).solver.single_layer_rule == "strain-subtraction"
    # the default is left out of the resolved TOML (existing runs keep their text)
    assert "single_layer_rule" not in scene_to_toml(base)
    assert 'single_layer_rule = "strain-subtraction"' in scene_to_toml(new)
    # changes physics: refused on resume, both ways
    assert any("flow.single_layer_rule" in d for d in scene_differences(new, base))
    assert any("flow.single_layer_rule" in d for d in scene_differences(base, new))
    assert scene_differences(base, parse_scene({"flow": {"single_layer_rule": "vertex"}})) == []
    with pytest.raises(SceneError):
        parse_scene({"flow": {"single_layer_rule": "gauss"}})
