"""The period's standard error and what it puts into the period averages of the rheology.

An orbit average over m estimated periods T + dT is not a whole number of true periods:
its mean moves by dT (y(t_from) - mean) / T to first order (d/dT of
(1/(m T)) Int_{t_e - m T}^{t_e} y dt), the same in every period, so the scatter of the
period means cannot show it (capsule_fem.post.rheology.period_average).  The analysis
therefore estimates the period's standard error (capsule_fem.post.orbits.spacing_stderr)
and adds its effect on the mean to the standard error.
"""
import numpy as np

from capsule_fem.post import orbits as ob
from capsule_fem.post import rheology as rh

from helpers.orbit_series import angles_of, jeffery_axis


def test_spacing_stderr_is_the_standard_deviation_of_the_end_to_end_period():
    # crossing times t_k = t0 + k T + eps e_k, e_k standard normal: the end-to-end
    # spacing (t_n - t_0) / n has the standard deviation sqrt(2) eps / n exactly
    rng = np.random.default_rng(11)
    T, eps, n, K = 9.9, 4e-3, 34, 2000
    k = np.arange(n + 1)
    est, se = [], []
    for _ in range(K):
        tk = 3.0 + k * T + eps * rng.standard_normal(n + 1)
        est.append((tk[-1] - tk[0]) / n)
        se.append(ob.spacing_stderr(k, tk))
    expected = np.sqrt(2.0) * eps / n
    # the residual standard deviation has n - 1 = 33 degrees of freedom: E[s] = c4 sigma with
    # c4(34) = 0.9925, and the mean of K values a relative sampling error of
    # sqrt(1 - c4^2) / c4 / sqrt(K) = 0.27 %: 2 % is the bias plus 4 standard deviations
    assert abs(np.mean(se) / expected - 1.0) < 0.02
    # the spread of the K estimates: relative sampling error of a standard deviation
    # 1 / sqrt(2 (K - 1)) = 1.6 %; 7 % is 4 of them
    assert abs(np.std(est, ddof=1) / expected - 1.0) < 0.07


def test_spacing_stderr_needs_three_crossings():
    assert np.isnan(ob.spacing_stderr([0, 1], [0.0, 9.9]))
    # exact crossings of a constant period: zero (float64 round-off of the fit)
    k = np.arange(10)
    assert ob.spacing_stderr(k, 1.0 + 9.9 * k) < 1e-12


def test_orbit_period_reports_its_standard_error():
    # a Jeffery orbit sampled at h = 0.05: each crossing time is interpolated with an error
    # of at most delta = B h^2 / 8 (tests/test_orbits.py).  The least-squares line leaves
    # residuals whose sum of squares is at most that of these errors, (n + 1) delta^2 for
    # n + 1 crossings, so eps <= delta sqrt((n + 1) / (n - 1)) and the period's standard
    # error (2 x the half-turn spacing's) <= 2 sqrt(2) eps / n
    t = np.arange(0.0, 300.0, 0.05)
    r = 2.0
    th, ph = angles_of(jeffery_axis(t, r, np.inf))
    per = ob.orbit_period(t, th, ph)
    B = (r * r - 1) / (r * r + 1)
    n = int(round(2 * per.cycles))
    delta = B * 0.05 ** 2 / 8
    assert per.source == "phi rotation" and np.isfinite(per.stderr)
    assert per.stderr <= 2 * np.sqrt(2) * delta * np.sqrt((n + 1) / (n - 1)) / n


def _signal(t, mean, P):
    w = 2 * np.pi / P
    return mean + 0.05 * np.cos(w * t + 0.4) + 0.02 * np.sin(2 * w * t)


def test_period_term_covers_the_bias_of_a_wrong_period():
    P, m0 = 19.84, -0.19
    t = np.arange(0.0, 1000.0 + 1e-9, 0.05)
    y = _signal(t, m0, P)
    dT = 2.6e-4                                    # the size of the period's error in a run
    exact = rh.period_average(t, y, period=P, span=340.0)
    off = rh.period_average(t, y, period=P + dT, span=340.0, period_stderr=dT)
    bias = off.mean - m0
    # first order: bias = dT (y(t_from) - m0) / P; the term is that, evaluated by a central
    # difference, to O(dT^2 / P^2) relative
    first_order = dT * (_signal(off.t_from, m0, P) - m0) / P
    assert abs(bias - first_order) <= 0.02 * abs(first_order)
    assert abs(off.stderr_period_estimate - abs(bias)) <= 0.02 * abs(bias)
    # the scatter of the period means does not see the bias (every period is moved alike) ...
    assert off.stderr_periods < 0.2 * abs(bias)
    # ... the combined standard error does
    assert abs(bias) <= off.stderr
    assert off.stderr == np.hypot(off.stderr_periods, off.stderr_period_estimate)
    # the exact period: the mean is exact to the interpolation error, h^2 max|y''| / 8
    assert abs(exact.mean - m0) <= 0.05 ** 2 * (0.05 + 4 * 0.02) * (2 * np.pi / P) ** 2 / 8


def test_without_a_period_error_nothing_is_added():
    P = 7.3
    t = np.arange(0.0, 100.0, 0.05)
    y = _signal(t, 1.0, P)
    a = rh.period_average(t, y, period=P)
    b = rh.period_average(t, y, period=P, period_stderr=float("nan"))
    assert a.stderr_period_estimate == 0.0 and a.stderr == a.stderr_periods
    assert b.stderr == a.stderr and b.mean == a.mean
