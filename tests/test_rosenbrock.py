"""ROS2, the linearly implicit Rosenbrock-W step (capsule_fem.stepping.rosenbrock), on
problems whose answers are known.

Verwer, Spee, Blom & Hundsdorfer (SIAM J. Sci. Comput. 20, 1999): ROS2 is of order two for
any matrix W (a W-method), L-stable when W is the Jacobian, and -- from its amplification
factor R(z) with W = J / r, which tends to 1 - 2 s + s^2 / 2, s = r / gamma, as z -> -inf --
stable on the stiffest modes for 0 <= r <= 4 gamma = 6.83 (the module docstring derives it).
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from capsule_fem.stepping.guards import InstabilityError
from capsule_fem.stepping.ros34pw2 import ROS34PW2
from capsule_fem.stepping.rosenbrock import GAMMA, ROS2, StepRejected

# a linear system y' = A y + g(t), (n, 3) state: two fast decays and a slow one
RATES = np.array([-20.0, -5.0, -1.0])


def _problem():
    def f(x, t):
        return x * RATES[None, :] + np.array([[math.cos(t), math.sin(t), 0.0]])

    def stiff(ratio):
        return lambda x: (lambda v: v * (RATES[None, :] / ratio))
    return f, stiff


def _exact(t, x0):
    # y_k' = r_k y_k + g_k(t): y = e^{rt} (y0 - p(0)) + p(t), p the particular solution
    out = np.empty_like(x0)
    for k, r in enumerate(RATES):
        a, b = (1.0, 0.0) if k == 0 else (0.0, 1.0)   # g = a cos t + b sin t
        if k == 2:
            a = b = 0.0
        # p = c cos t + d sin t with -c sin + d cos = r (c cos + d sin) + a cos + b sin:
        # r c - d = -a, c + r d = -b
        c, d = np.linalg.solve([[r, -1.0], [1.0, r]], [-a, -b]) if (a or b) else (0.0, 0.0)
        p0, pt = c, c * math.cos(t) + d * math.sin(t)
        out[:, k] = math.exp(r * t) * (x0[:, k] - p0) + pt
    return out


def _integrate(h, ratio=1.0, t_end=1.0, method=ROS2, linear_rtol=None):
    f, stiff = _problem()
    integ = method()
    if linear_rtol is not None:
        integ.linear_rtol = linear_rtol
    integ.stiff = stiff(ratio)
    x0 = np.array([[1.0, 2.0, 3.0]])
    x, t = x0.copy(), 0.0
    n = round(t_end / h)
    for _ in range(n):
        x = integ.step(f, x, t, h)
        t += h
    return np.abs(x - _exact(t, x0)).max()


@pytest.mark.parametrize("ratio", [1.0, 3.0, 0.5])
def test_order_two_for_any_w(ratio):
    # observed order between h/2 and h/4 (h mu down to -0.1, the asymptotic range), with W the
    # Jacobian or a multiple of it: 2 to within 0.3.  The stage solves to 1e-12: the order is
    # the method's, with exact stages (at the default 1e-4 the solves' error, ~1e-4 of k per
    # step, is as large as the step's at h = 0.005)
    e1, e2, e3 = (_integrate(h, ratio, linear_rtol=1e-12) for h in (0.02, 0.01, 0.005))
    p = math.log2(e2 / e3)
    assert 1.7 < p < 2.3, (e1, e2, e3)


def _amplification(z, r):
    """|R| of one ROS2 step on y' = mu y, z = h mu, with W = mu / r (the method's formula)."""
    w = z / r
    k1 = z / (1.0 - GAMMA * w)
    k2 = (z * (1.0 + k1) - 2.0 * k1) / (1.0 - GAMMA * w)
    return abs(1.0 + 1.5 * k1 + 0.5 * k2)


def test_l_stable_with_the_jacobian_and_stable_to_four_gamma():
    # the integrator itself, one step of y' = mu y at h mu = -1e8: R -> 0 with W = J
    integ = ROS2()
    mu = -1e8   # a stiff mode
    integ.stiff = lambda x: (lambda v: mu * v)
    y = integ.step(lambda x, t: mu * x, np.ones((1, 3)), 0.0, 1.0)
    assert np.abs(y).max() < 1e-6
    # and the limit 1 - 2 s + s^2/2 of the module docstring: stable for r < 4 gamma, not above
    assert _amplification(-1e9, 6.5) < 1.0 < _amplification(-1e9, 7.0)
    # the integrator agrees with the formula at a stiff z and r = 3
    integ.stiff = lambda x: (lambda v: (mu / 3.0) * v)
    y = integ.step(lambda x, t: mu * x, np.ones((1, 3)), 0.0, 1.0)
    assert y[0, 0] == pytest.approx(1.0 - 2 * (3 / GAMMA) + 0.5 * (3 / GAMMA) ** 2, abs=1e-6)


X_SLOW = np.array([[0.0, 0.0, 3.0]])   # near the slow manifold: the fast modes at rest


@pytest.mark.parametrize("method,tolerance", [(ROS2, 1e-3), (ROS34PW2, 1e-6)])
def test_error_control_refuses_a_step_far_past_its_tolerance(method, tolerance):
    f, stiff = _problem()
    integ = method(error_control=True)
    integ.stiff = stiff(1.0)
    h, why = integ.propose(10.0, "shear", None, tolerance)
    assert why == "start"
    with pytest.raises(StepRejected) as ei:
        integ.step(f, X_SLOW, 0.0, 0.5)
    assert 0.0 < ei.value.h < 0.5
    # the loop retries at the step propose() gives: the shorter one, not the refused one
    assert integ.propose(10.0, "shear", None, tolerance) == (ei.value.h, "tolerance")
    # the refused step's first stage is kept: the retry evaluates f at its later stages and
    # at its end (the next step's first stage), not at its first again
    before = integ.evaluations
    integ.step(f, X_SLOW, 0.0, 1e-6)
    assert integ.evaluations - before == method.evaluations_per_step


def test_history_round_trip_gives_the_same_next_step():
    f, stiff = _problem()
    a = ROS2(error_control=True)
    a.stiff = stiff(1.0)
    a.propose(1.0, "shear", None, 1e-1)
    x = a.step(f, X_SLOW, 0.0, 1e-3)
    b = ROS2(error_control=True)
    b.stiff = stiff(1.0)
    b.restore(b.checkpoint_history({k: v for k, v in a.history().items() if k in ("v_prev", "dt_prev")},
                                   b.checkpoint_arrays(a.history()) | a.checkpoint_arrays(a.history())))
    assert b.propose(1.0, "shear", None, 1e-1) == a.propose(1.0, "shear", None, 1e-1)
    assert np.array_equal(a.step(f, x, 1e-3, 2e-3), b.step(f, x, 1e-3, 2e-3))


def test_a_linear_solve_that_fails_is_an_instability_with_its_cause(monkeypatch):
    import capsule_fem.stepping.rosenbrock as ros
    monkeypatch.setattr(ros, "MAX_ITERATIONS", 1)
    rng = np.random.default_rng(1)
    A = rng.normal(size=(30, 30)) * 50.0
    integ = ROS2()
    integ.stiff = lambda x: (lambda v: (A @ v.ravel()).reshape(v.shape))
    with pytest.raises(InstabilityError, match="linear solve of the implicit step did not converge"):
        integ.step(lambda x, t: (A @ x.ravel()).reshape(x.shape), np.ones((10, 3)), 0.0, 1.0)
