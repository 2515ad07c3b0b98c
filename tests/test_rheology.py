"""Period averages of the particle stress (capsule_fem.post.rheology) on synthetic signals.

The averages integrate the piecewise-linear interpolant of the samples, so against a
smooth signal their error is bounded by the linear interpolation error
``max|y - I y| <= h^2 max|y''| / 8`` (h the largest sampling step).
"""
import numpy as np
import pytest
from scipy.stats import t as student_t

from capsule_fem.post import rheology as rh


def periodic(t, mean, P, a=0.7, b=0.3):
    w = 2 * np.pi / P
    y = mean + a * np.cos(w * t + 0.4) + b * np.sin(2 * w * t)
    ypp_max = a * w ** 2 + b * (2 * w) ** 2          # bound on |y''|
    return y, ypp_max


def test_interval_means_exact_for_linear_signal():
    t = np.cumsum(np.random.default_rng(1).uniform(0.01, 0.3, 400))
    y = 2.0 * t - 3.0
    e = np.linspace(t[3] + 0.05, t[-2] - 0.01, 7)
    exact = 2.0 * 0.5 * (e[1:] + e[:-1]) - 3.0
    # a linear signal is its own interpolant: exact to float64 round-off
    np.testing.assert_allclose(rh.interval_means(t, y, e), exact, rtol=1e-12)


def test_average_over_whole_periods_of_periodic_signal():
    rng = np.random.default_rng(2)
    t = np.cumsum(rng.uniform(0.02, 0.06, 4000))
    P, m0 = 7.3, 2.1
    y, ypp = periodic(t, m0, P)
    span = 3.7 * P
    a = rh.period_average(t, y, period=P, span=span)
    assert a.kind == "periods" and a.count == 3
    assert a.t_to == t[-1] and abs(a.t_from - (t[-1] - 3 * P)) < 1e-9
    h = np.diff(t).max()
    delta = h ** 2 * ypp / 8                           # interpolation error bound
    assert abs(a.mean - m0) <= delta
    # every period mean is within delta of m0, so |x_i - xbar| <= 2 delta and
    # SE = std(x, ddof=1)/sqrt(m) <= 2 delta / sqrt(m - 1)
    assert a.stderr <= 2 * delta / np.sqrt(a.count - 1)
    # the test discriminates: a plain mean over the 3.7 periods is far off
    sel = t >= t[-1] - span
    naive = np.trapezoid(y[sel], t[sel]) / (t[sel][-1] - t[sel][0])
    assert abs(naive - m0) > 20 * delta


def test_standard_error_is_calibrated_and_tends_to_zero():
    # periodic signal + white noise sigma per sample: each period mean has variance
    # sigma^2 h / P (trapezoid weights ~ h/P), so E[SE] = c4(m) sigma sqrt(h/(P m)),
    # c4 the bias of the sample standard deviation; and |mean - m0| <= 2 SE should hold
    # with the Student-t probability for m - 1 degrees of freedom
    rng = np.random.default_rng(7)
    P, m0, sigma, h, K = 8.0, 1.5, 0.2, 0.05, 200

    def c4(m):
        from math import gamma, sqrt
        return sqrt(2 / (m - 1)) * gamma(m / 2) / gamma((m - 1) / 2)

    results = {}
    for m in (10, 40):
        t = np.arange(0.0, m * P + 1e-9, h)
        y0, _ = periodic(t, m0, P)
        se, hit = [], 0
        for _ in range(K):
            a = rh.period_average(t, y0 + sigma * rng.standard_normal(len(t)), period=P)
            assert a.count == m
            se.append(a.stderr)
            hit += abs(a.mean - m0) <= 2 * a.stderr
        expected = c4(m) * sigma * np.sqrt(h / (P * m))
        # mean of K SE values: statistical relative error sqrt(1 - c4^2)/c4/sqrt(K) < 2%,
        # plus O(h/P) < 1% from the edge weights: 6% is 3 sigma
        assert abs(np.mean(se) / expected - 1.0) < 0.06
        # coverage: binomial std sqrt(p(1-p)/K) ~ 0.019 around p = P(|t_{m-1}| <= 2)
        p = 2 * student_t.cdf(2.0, m - 1) - 1
        assert abs(hit / K - p) < 4 * np.sqrt(p * (1 - p) / K)
        results[m] = np.mean(se)
    # SE tends to zero like 1/sqrt(m): ratio 1/2 times c4(40)/c4(10), within 6%
    assert abs(results[40] / results[10] / (0.5 * c4(40) / c4(10)) - 1.0) < 0.06


def test_steady_signal_without_period_uses_blocks():
    t = np.arange(0.0, 100.0, 0.05)
    a = rh.period_average(t, np.full_like(t, 2.5), period=None, span=50.0)
    assert a.kind == "blocks" and a.count == 5 and abs(a.t_from - (t[-1] - 50.0)) < 1e-9
    # a constant is integrated exactly; SE = 0 (float64 round-off)
    assert abs(a.mean - 2.5) < 1e-13 and a.stderr < 1e-13


def test_single_period_has_no_standard_error():
    t = np.arange(0.0, 12.0, 0.05)
    a = rh.period_average(t, np.sin(t), period=10.0)
    assert a.count == 1 and np.isnan(a.stderr)


def test_rheology_averages_of_stress_components():
    # Sigma(t) with periodic components of known means: [eta] = Sigma_xy,
    # N1 = Sigma_xx - Sigma_yy, N2 = Sigma_yy - Sigma_zz (paper, after Eq. 9)
    h, P = 0.05, 6.0
    t = np.arange(0.0, 60.0, h)
    sxx, ppx = periodic(t, 1.2, P, 0.5, 0.1)
    syy, ppy = periodic(t, -0.4, P, 0.2, 0.3)
    szz, ppz = periodic(t, -0.8, P, 0.1, 0.05)
    sxy, ppxy = periodic(t, 2.3, P, 0.6, 0.2)
    S = np.zeros((len(t), 3, 3))
    S[:, 0, 0], S[:, 1, 1], S[:, 2, 2] = sxx, syy, szz
    S[:, 0, 1] = S[:, 1, 0] = sxy
    out = rh.rheology_averages(t, S, period=P, span=40.0)
    assert set(out) == {"intrinsic_viscosity", "N1", "N2"}
    delta = h ** 2 / 8                         # times the |y''| bound of each combination
    assert abs(out["intrinsic_viscosity"].mean - 2.3) <= delta * ppxy
    assert abs(out["N1"].mean - 1.6) <= delta * (ppx + ppy)
    assert abs(out["N2"].mean - 0.4) <= delta * (ppy + ppz)
    assert all(v.count == 6 for v in out.values())


def test_bad_inputs_raise():
    with pytest.raises(ValueError):
        rh.stress_components(np.zeros((5, 3)))
    with pytest.raises(ValueError):
        rh.interval_means([0.0, 1.0, 2.0], [0.0, 1.0, 2.0], [0.5, 3.0])


def test_particle_stress_sums_equal_the_p1_formula_term_by_term():
    # analysis.particle_stress (compiled) against the docstring's formula written out with
    # numpy: A/12 [sum_a f_a x_a^T + (sum f)(sum x)^T] + (lambda - 1) A (mean u n^T + n mean u^T),
    # over V; random loads and velocities on a perturbed AR-2 spheroid (round-off: 1e-13).
    from capsule_fem.post.shape import particle_stress
    from capsule_fem.mesh.surface import enclosed_volume, volume_centroid
    from capsule_fem.mesh.shapes import spheroid
    rng = np.random.default_rng(11)
    m = spheroid(2.0, 2)
    x = m.points + 0.02 * rng.normal(size=m.points.shape) + np.array([0.3, -0.2, 0.1])
    f, u = rng.normal(size=x.shape), rng.normal(size=x.shape)
    tri = m.triangles
    c = np.cross(x[tri[:, 1]] - x[tri[:, 0]], x[tri[:, 2]] - x[tri[:, 0]])
    area = 0.5 * np.linalg.norm(c, axis=1)
    n = c / (2 * area[:, None])
    xr = x - volume_centroid(x, tri)
    fa, xa = -f[tri], xr[tri]
    ref = (np.einsum("t,tai,taj->ij", area, fa, xa)
           + np.einsum("t,ti,tj->ij", area, fa.sum(1), xa.sum(1))) / 12.0
    un = np.einsum("t,ti,tj->ij", area, u[tri].mean(1), n)
    for lam in (1.0, 0.2, 5.0):
        want = (ref + (lam - 1.0) * (un + un.T)) / enclosed_volume(x, tri)
        got = particle_stress(x, tri, f, u, lam)
        assert np.abs(got - want).max() < 1e-13 * np.abs(want).max()
