"""Membrane laws against closed forms (docs/theory.md "Reference values") and hypothesis checks.

Tolerances: closed forms evaluated in float64 agree to ~1e-15 relative; we allow
1e-12 (a few hundred ulps of cancellation in l^2 - 1).  Finite-difference checks use
central differences with step h = 1e-6: truncation ~h^2 W''' ~ 1e-12 and round-off
~eps W / h ~ 1e-10, so 1e-7 relative (plus 1e-9 absolute near zero) is the bound.
"""
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import brentq

from capsule_fem.membrane.laws import NeoHookean, Skalak, Tension, invariants

from helpers.finite_differences import central_difference

RTOL = 1e-12
ELASTIC = [Skalak(1.0), Skalak(10.0), NeoHookean()]


def test_skalak_reference_values():
    # docs/theory.md "Reference values": Skalak C=10 at (1.2, 1.0): T1 = 5.808 G, T2 = 5.280 G (exact decimals)
    T1, T2 = Skalak(10.0).tensions(1.2, 1.0)
    assert T1 == pytest.approx(5.808, rel=RTOL)
    assert T2 == pytest.approx(5.280, rel=RTOL)


@pytest.mark.parametrize("l1", [0.8, 1.05, 1.3, 2.0])
@pytest.mark.parametrize("C", [1.0, 10.0])
def test_skalak_uniaxial(l1, C):
    # uniaxial tension: T2 = 0 solved numerically; closed form l2^2 = (1 + C l1^2)/(1 + C l1^4)
    law = Skalak(C)
    l2 = brentq(lambda s: law.tensions(l1, s)[1], 0.05, 5.0, xtol=1e-15, rtol=1e-15)
    l2_exact = np.sqrt((1 + C * l1**2) / (1 + C * l1**4))
    assert l2 == pytest.approx(l2_exact, rel=1e-12)
    T1 = (l1 / l2_exact) * (l1**2 - 1 + C * l2_exact**2 * (l1**2 * l2_exact**2 - 1))
    assert law.tensions(l1, l2)[0] == pytest.approx(T1, rel=1e-10)


@pytest.mark.parametrize("l1", [0.8, 1.05, 1.3, 2.0])
def test_neo_hookean_uniaxial(l1):
    # T2 = 0 gives l2 = l1^(-1/2) and T1 = l1^(-1/2) (l1^2 - 1/l1)
    law = NeoHookean()
    l2 = brentq(lambda s: law.tensions(l1, s)[1], 0.05, 5.0, xtol=1e-15, rtol=1e-15)
    assert l2 == pytest.approx(l1**-0.5, rel=1e-12)
    assert law.tensions(l1, l2)[0] == pytest.approx(l1**-0.5 * (l1**2 - 1 / l1), rel=1e-10)


@pytest.mark.parametrize("lam", [0.7, 1.0, 1.1, 1.5])
def test_equibiaxial(lam):
    for C in (1.0, 10.0):
        T1, T2 = Skalak(C).tensions(lam, lam)
        exact = lam**2 - 1 + C * lam**2 * (lam**4 - 1)
        np.testing.assert_allclose([T1, T2], exact, rtol=RTOL, atol=1e-15)
    T1, T2 = NeoHookean().tensions(lam, lam)
    np.testing.assert_allclose([T1, T2], 1 - lam**-6, rtol=RTOL, atol=1e-15)
    T1, T2 = Tension(2.5).tensions(lam, lam)
    np.testing.assert_allclose([T1, T2], 2.5, rtol=RTOL)


@pytest.mark.parametrize("lam", [0.7, 1.0, 1.1, 1.5])
def test_area_preserving(lam):
    # l1 = lam, l2 = 1/lam: I2 = 0
    l2 = 1 / lam
    for C in (1.0, 10.0):
        law = Skalak(C)
        np.testing.assert_allclose(law.tensions(lam, l2), [lam**2 * (lam**2 - 1), l2**2 * (l2**2 - 1)],
                                   rtol=RTOL, atol=1e-14)
        I1 = lam**2 + l2**2 - 2
        assert law.energy_density(lam, l2) == pytest.approx((I1**2 + 2 * I1) / 4, rel=RTOL, abs=1e-15)
    np.testing.assert_allclose(NeoHookean().tensions(lam, l2), [lam**2 - 1, l2**2 - 1], rtol=RTOL, atol=1e-14)
    W = NeoHookean().energy_density(lam, l2)
    assert W == pytest.approx(0.5 * (lam**2 + l2**2 - 2), rel=RTOL, abs=1e-15)


@pytest.mark.parametrize("J", [0.6, 1.0, 1.2, 2.0])
def test_pure_areal(J):
    # l1 = l2 = sqrt(J): Skalak W = (J-1)^2/2 + C (J^2-1)^2/4 ; NH W = J - 3/2 + 1/(2 J^2);
    # drop W = tension J; the isotropic tension is dW/dJ
    s = np.sqrt(J)
    for C in (1.0, 10.0):
        law = Skalak(C)
        assert law.energy_density(s, s) == pytest.approx((J - 1) ** 2 / 2 + C * (J**2 - 1) ** 2 / 4,
                                                         rel=RTOL, abs=1e-15)
        assert law.tensions(s, s)[0] == pytest.approx((J - 1) + C * J * (J**2 - 1), rel=RTOL, abs=1e-14)
    assert NeoHookean().energy_density(s, s) == pytest.approx(J - 1.5 + 0.5 / J**2, rel=RTOL, abs=1e-15)
    assert NeoHookean().tensions(s, s)[0] == pytest.approx(1 - J**-3, rel=RTOL, abs=1e-15)
    assert Tension(0.7).energy_density(s, s) == pytest.approx(0.7 * J, rel=RTOL)


@pytest.mark.parametrize("law,K", [(Skalak(1.0), 3.0), (Skalak(10.0), 21.0), (NeoHookean(), 3.0)])
def test_small_strain_moduli(law, K):
    # docs/theory.md "Reference values": K = G(1 + 2C) Skalak, 3G neo-Hookean; shear modulus G = 1:
    # T = K (J - 1) + O(eps^2) and T1 - T2 = 2 G (e1 - e2) + O(eps^2); eps = 1e-6 -> rel error ~1e-5
    assert law.area_modulus == K
    eps = 1e-6
    s = np.sqrt(1 + eps)
    assert law.tensions(s, s)[0] / eps == pytest.approx(K, rel=1e-4)
    T1, T2 = law.tensions(1 + eps, 1 / (1 + eps))
    assert (T1 - T2) / (2 * 2 * eps) == pytest.approx(law.shear_modulus, rel=1e-4)
    assert law.shear_modulus == 1.0


def test_tension_law_has_no_shear_resistance():
    law = Tension(1.3)
    l1 = np.array([0.5, 1.0, 1.7])
    l2 = np.array([2.0, 1.0, 0.9])
    np.testing.assert_allclose(law.tensions(l1, l2), [[1.3] * 3, [1.3] * 3], rtol=RTOL)
    np.testing.assert_allclose(law.energy_density(l1, l2), 1.3 * l1 * l2, rtol=RTOL)
    assert law.shear_modulus == 0.0 and law.area_modulus == 0.0 and not law.elastic


def test_vectorised():
    l1 = np.linspace(0.8, 1.5, 7)[:, None]
    l2 = np.linspace(0.9, 1.2, 5)[None, :]
    for law in ELASTIC + [Tension()]:
        T1, T2 = law.tensions(l1, l2)
        assert T1.shape == T2.shape == (7, 5)
        assert law.energy_density(l1, l2).shape == (7, 5)
        assert T1[3, 2] == pytest.approx(law.tensions(l1[3, 0], l2[0, 2])[0], rel=1e-15)


def test_invalid_parameters():
    with pytest.raises(ValueError):
        Skalak(-1.0)
    with pytest.raises(ValueError):
        Tension(float("nan"))


stretch = st.floats(0.5, 2.0, allow_nan=False, allow_infinity=False)


@settings(max_examples=60, deadline=None)
@given(l1=stretch, l2=stretch)
def test_symmetry(l1, l2):
    # isotropic laws: swapping the principal directions swaps the tensions
    for law in ELASTIC + [Tension(0.8)]:
        a1, a2 = law.tensions(l1, l2)
        b1, b2 = law.tensions(l2, l1)
        assert a1 == pytest.approx(b2, rel=1e-13, abs=1e-13)
        assert a2 == pytest.approx(b1, rel=1e-13, abs=1e-13)
        assert law.energy_density(l1, l2) == pytest.approx(law.energy_density(l2, l1), rel=1e-13, abs=1e-13)


@settings(max_examples=30, deadline=None)
@given(C=st.floats(0.0, 100.0))
def test_zero_tension_at_rest(C):
    # the reference state is stress- and energy-free, exactly (W1 + W2 = 0 at I = 0)
    for law in (Skalak(C), NeoHookean()):
        T1, T2 = law.tensions(1.0, 1.0)
        assert T1 == 0.0 and T2 == 0.0
        assert law.energy_density(1.0, 1.0) == 0.0


@settings(max_examples=60, deadline=None)
@given(l1=stretch, l2=stretch)
def test_tensions_are_energy_derivatives(l1, l2):
    # T1 = (1/l2) dW/dl1, T2 = (1/l1) dW/dl2 by central differences (tolerance: module docstring)
    h = 1e-6
    for law in ELASTIC + [Tension(0.8)]:
        T1, T2 = law.tensions(l1, l2)
        d1 = central_difference(lambda a: law.energy_density(a, l2), l1, 1.0, h)
        d2 = central_difference(lambda b: law.energy_density(l1, b), l2, 1.0, h)
        assert T1 == pytest.approx(d1 / l2, rel=1e-7, abs=1e-8)
        assert T2 == pytest.approx(d2 / l1, rel=1e-7, abs=1e-8)


@settings(max_examples=60, deadline=None)
@given(l1=stretch, l2=stretch)
def test_invariant_derivatives(l1, l2):
    h = 1e-6
    I1, I2 = invariants(l1, l2)
    for law in ELASTIC + [Tension(0.8)]:
        W1, W2 = law.dW_dI(I1, I2)
        e = law.energy_invariants
        assert W1 == pytest.approx(central_difference(lambda a: e(a, I2), I1, 1.0, h), rel=1e-7, abs=1e-8)
        assert W2 == pytest.approx(central_difference(lambda b: e(I1, b), I2, 1.0, h), rel=1e-7, abs=1e-8)
