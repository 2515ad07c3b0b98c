"""Third-order Adams-Bashforth (``time.scheme = "ab3"``; capsule_fem.stepping.integrators.AB3)
and its error controller (capsule_fem.stepping.control, the AB4 - AB3 estimate).

AB3 integrates the parabola through the last three velocities, so it is exact for a velocity
quadratic in time, its global error is O(h^3), and its local error is, to leading order,
``[v_n, v_{n-1}, v_{n-2}, v_{n-3}] int_0^h s (s + h1) (s + h1 + h2) ds`` (the next Newton
term of the interpolant), which is the estimate the controller bounds per unit time.
"""
import math

import numpy as np
import pytest

from helpers import ode
from helpers.caps import cap_bound_run
from helpers.convergence import assert_order
from helpers.crash import assert_same_diagnostics, crash_then_resume

from capsule_fem.model.scene import parse_scene
from capsule_fem.rundir.checkpoint import load_checkpoint
from capsule_fem.run.runner import run
from capsule_fem.stepping import control
from capsule_fem.stepping.integrators import AB3, ab3_coefficients, make_integrator

X0 = ode.X0
_exact, _f, _variable_steps = ode.exact, ode.f, ode.variable_steps


def test_constant_step_weights_are_the_classical_ones():
    c = ab3_coefficients(0.1, 0.1, 0.1)
    assert c == pytest.approx((23 / 12 * 0.1, -16 / 12 * 0.1, 5 / 12 * 0.1), rel=1e-14)


def test_exact_for_a_velocity_quadratic_in_time():
    # v = 1 + 2 t - 3 t^2: the parabola through three samples is v itself, so every AB3 step
    # is exact; the Heun and AB2 start steps are exact for it too only up to O(h^3), so the
    # history starts from exact samples instead
    v = lambda t: 1.0 + 2.0 * t - 3.0 * t * t
    X = lambda t: t + t * t - t ** 3
    steps = _variable_steps(0.05, 2.0)
    a = AB3()
    t0, t1 = -steps[1] - steps[0], -steps[0]
    a.restore({"v_prev": np.full((1, 1), v(t1)), "dt_prev": steps[0],
               "v_prev2": np.full((1, 1), v(t0)), "dt_prev2": steps[1]})
    x, t = np.full((1, 1), X(0.0)), 0.0
    for dt in steps:
        x = a.step(lambda x_, s: np.full_like(x_, v(s)), x, t, dt)
        t += dt
    # round-off of ~60 steps of O(1) numbers: 1e-12 is 1e4 ulp
    assert abs(x[0, 0] - X(t)) < 1e-12


def test_ab3_is_third_order_on_variable_steps():
    hs = [0.04, 0.02, 0.01, 0.005]
    errs = []
    for h in hs:
        a, x, t = AB3(), X0.copy(), 0.0
        for dt in _variable_steps(h, 3.0):
            x = a.step(_f, x, t, dt)
            t += dt
        errs.append(float(np.abs(x - _exact(t)).max()))
    # slope tolerance 0.15: the Heun / AB2 start steps and the cycling ratios add O(h^4)
    assert_order(hs, errs, 3.0, 0.15, "variable-step AB3 is third order (module docstring)")


def _local_error_and_estimate(h, t_n=0.7, ratios=(1.5, 1.2, 0.8)):
    """One AB3 step of size h from the exact x(t_n) and exact history at t_n - h1,
    t_n - h1 - h2, t_n - h1 - h2 - h3: (true local error, AB4 - AB3 estimate)."""
    h1 = h / ratios[0]
    h2 = h1 / ratios[1]
    h3 = h2 / ratios[2]
    ts = [t_n - h1, t_n - h1 - h2, t_n - h1 - h2 - h3]
    a = AB3(error_control=True)
    a.restore({"v_prev": _f(_exact(ts[0]), ts[0]), "dt_prev": h1,
               "v_prev2": _f(_exact(ts[1]), ts[1]), "dt_prev2": h2,
               "v_prev3": _f(_exact(ts[2]), ts[2]), "dt_prev3": h3})
    x = _exact(t_n)
    v = a.velocity_at(_f, x, t_n)
    est = control.error_estimate3(a.difference_norm(v), h, h1, h2)
    x_new = a.step(_f, x, t_n, h)
    err = float(np.sqrt(((_exact(t_n + h) - x_new) ** 2).sum(axis=1)).max())
    return err, est


def test_estimate_is_fourth_order_and_equals_the_ab3_local_error():
    hs = [0.08, 0.04, 0.02, 0.01]
    errs, ests = zip(*(_local_error_and_estimate(h) for h in hs))
    reason = "AB3's local error is O(h^4): v''' / 6 int_0^h s (s + h1) (s + h1 + h2) ds"
    assert_order(hs, errs, 4.0, 0.15, reason)
    assert_order(hs, ests, 4.0, 0.15, reason + "; the AB4 - AB3 difference is that term")
    dev = [abs(e / t - 1.0) for t, e in zip(errs, ests)]
    # est / err = 1 + O(h) (the first neglected Taylor term)
    assert_order(hs, dev, 1.0, 0.25, "est = err (1 + O(h))")
    assert dev[-1] < 0.05, dev


def test_third_difference_of_a_cubic_is_its_leading_coefficient():
    # [v_n, ..., v_{n-3}] of v = c t^3 + ... is c exactly (any spacing)
    c = np.array([[2.0, -1.0, 0.5]])
    v = lambda t: c * t ** 3 + 4.0 * t * t - t + 3.0
    h1, h2, h3 = 0.013, 0.02, 0.007
    t = 0.4
    d3 = control.third_difference_norm(v(t), v(t - h1), v(t - h1 - h2), v(t - h1 - h2 - h3),
                                       h1, h2, h3)
    # divided differences of O(1) samples over ~0.01 spacings: 1e-8 relative is the round-off
    assert d3 == pytest.approx(float(np.linalg.norm(c)), rel=1e-8)


def test_error_step3_meets_the_tolerance_exactly():
    for d3, h1, h2, tol in [(3.0, 1e-3, 2e-3, 1e-6), (0.1, 2e-2, 1e-2, 1e-4),
                            (3.5e4, 5e-5, 5e-5, 1e-7), (1e-8, 1e-3, 1e-3, 1e-6)]:
        h = control.error_step3(d3, h1, h2, tol)
        # Newton on a convex cubic, converged to 1e-15 relative in the step
        assert control.error_estimate3(d3, h, h1, h2) / h == pytest.approx(control.SAFETY * tol,
                                                                             rel=1e-12)
    assert control.error_step3(0.0, 1e-3, 1e-3, 1e-6) == math.inf


def test_propose_step3_start_limits_and_caps():
    assert control.propose_step3(0.04, "shear", None, None, None, 1e-6) == (0.01, "start")
    assert control.propose_step3(0.04, "shear", None, 0.01, None, 1e-6) == (0.01, "start")
    assert control.propose_step3(1.0, "shear", 1e-30, 0.01, 0.01, 1e-6) == (0.02, "growth")
    assert control.propose_step3(1.0, "shear", 1e30, 0.01, 0.01, 1e-6) == (0.005, "shrink")
    assert control.propose_step3(0.003, "bending", 1e-30, 0.01, 0.01, 1e-6) == (0.003, "bending")


def test_controlled_ab3_meets_its_tolerance_on_the_test_ode():
    # tolerance = local error per unit time; the ODE contracts (-x), so the global error
    # stays below tolerance x t_end (capsule_fem.stepping.control docstring).  The first three
    # steps have no third difference and take START_FRACTION of the cap uncontrolled: the cap
    # 0.02 makes them 0.005, whose Heun / AB2 errors (~h^3 / 2 = 6e-8) are below 1e-7 x t_end
    for tol in (1e-5, 1e-7):
        a, x, t, t_end = AB3(error_control=True), X0.copy(), 0.0, 3.0
        while t < t_end - 1e-12:
            v = a.velocity_at(_f, x, t)
            h, _ = a.propose(0.02, "shear", v, tol)
            h, lands = control.land_in_equal_steps(t, h, t_end)
            x = a.step(_f, x, t, h)
            t = t_end if lands else t + h
        assert float(np.abs(x - _exact(t_end)).max()) <= tol * t_end, tol


# ------------------------------------------------------------------- the median filter
def test_filtered_difference_is_the_median_of_this_and_the_recent_ones():
    # numpy's median is the reference (an even count of values: the mean of the middle two)
    rng = np.random.default_rng(7)
    recent = rng.random(control.AB3_MEDIAN_OF - 1)
    for count in range(control.AB3_MEDIAN_OF):
        d = float(rng.random())
        assert control.filtered_difference(recent, count, d) == np.median([d, *recent[:count]])


# x' = -x + cos t + 0.3 |sin 7t|: a kink in the velocity every pi/7 (as the bending load's
# mixed-area switch puts kinks in a capsule's node velocities)
def _kinked(x, t):
    return -x + math.cos(t) + 0.3 * abs(math.sin(7.0 * t))


def _kinked_reference(t_end):
    from scipy.integrate import solve_ivp
    y, t0 = X0[0].copy(), 0.0
    for tk in [k * math.pi / 7.0 for k in range(1, 64) if k * math.pi / 7.0 < t_end] + [t_end]:
        # smooth between kinks: DOP853 at rtol 1e-13 is exact to ~1e-12 here
        y = solve_ivp(lambda t, z: _kinked(z, t), (t0, tk), y, method="DOP853",
                      rtol=1e-13, atol=1e-14).y[:, -1]
        t0 = tk
    return y


def _controlled_kinked(tol, filtered, t_end=6.0, cap=0.05):
    a, x, t, limits = AB3(error_control=True), X0.copy(), 0.0, {}
    while t < t_end - 1e-12:
        v = a.velocity_at(_kinked, x, t)
        if filtered:
            h, limit = a.propose(cap, "shear", v, tol)
        else:          # the raw estimate, as the controller had it before the filter
            h, limit = control.propose_step3(cap, "shear", a.difference_norm(v), a.dt_prev,
                                             a.dt_prev2, tol)
        limits[limit] = limits.get(limit, 0) + 1
        h, lands = control.land_in_equal_steps(t, h, t_end)
        x = a.step(_kinked, x, t, h)
        t = t_end if lands else t + h
    return float(np.abs(x - _kinked_reference(t_end)).max()), limits


@pytest.mark.parametrize("tol", [1e-5, 1e-7])
def test_the_filter_steps_through_kinks_within_the_tolerance(tol):
    err, limits = _controlled_kinked(tol, True)
    raw_err, raw_limits = _controlled_kinked(tol, False)
    # the controller's contract on a contracting ODE: global error below tolerance x t_end
    # (capsule_fem.stepping.control docstring), kinks included
    assert err <= tol * 6.0, (err, limits)
    # the raw estimate halves the step at every kink and grows it back (the chatter of the
    # paper's heaviest case, docs/reports/performance.md section 12); the median does not
    def chatter(lim):
        return lim.get("shrink", 0) + lim.get("growth", 0)
    assert chatter(limits) < 0.5 * chatter(raw_limits), (limits, raw_limits)
    # and not at the price of more steps: measured 0.99x (1e-5) and 1.002x (1e-7) the raw
    # estimate's count (docs/reports/performance.md section 13); 2 % is the slack allowed
    assert sum(limits.values()) <= 1.02 * sum(raw_limits.values())


def test_up_to_three_spikes_are_ignored_and_a_lasting_rise_is_followed():
    n = control.AB3_MEDIAN_OF - 1
    # estimates 1000x the recent ones: the median stays at 1.0 through three such steps in
    # a row (the chatter's episodes last two or three steps) and takes the new level at the
    # fourth (4 of the 7 values)
    for spikes in range(4):
        recent = np.array([1000.0] * spikes + [1.0] * (n - spikes))
        assert control.filtered_difference(recent, n, 1000.0) == (1000.0 if spikes == 3 else 1.0)


def test_history_keeps_the_recent_estimates_and_an_older_one_starts_the_filter_empty():
    a, x, t, h = AB3(error_control=True), X0.copy(), 0.0, 0.01
    for _ in range(12):
        v = a.velocity_at(_f, x, t)
        a.propose(0.02, "shear", v, 1e-6)
        x, t = a.step(_f, x, t, h), t + h
    hist = a.history()
    # the last AB3_MEDIAN_OF - 1 estimates (steps 4 to 12 had one each), newest first
    assert hist["d3_recent"].shape == (control.AB3_MEDIAN_OF - 1,)
    b = AB3(error_control=True)
    b.restore(hist)
    assert np.array_equal(b.d3_recent, a.d3_recent)
    # a history written before the filter (no "d3_recent"): an empty filter, which refills
    del hist["d3_recent"]
    c = AB3(error_control=True)
    c.restore(hist)
    assert c.d3_recent.size == 0
    v = c.velocity_at(_f, x, t)
    c.propose(0.02, "shear", v, 1e-6)
    c.step(_f, x, t, h)
    assert c.d3_recent.size == 1


# ------------------------------------------------------------------------ capsule runs
SMALL = {
    "capsule": {"shape": "prolate", "aspect_ratio": 2.0, "mesh_level": 1, "orientation_deg": [90.0, 30.0]},
    "membrane": {"law": "skalak", "bending_modulus": 0.02},
    "flow": {"capillary_number": 0.2, "viscosity_ratio": 1.0},
    "time": {"t_end": 0.6, "scheme": "ab3", "tolerance": 1e-5},
    "output": {"diagnostics_every": 0.05, "vtk_every": 0.0, "checkpoint_every": 0.3},
}


def _scene(**time):
    data = {k: dict(v) for k, v in SMALL.items()}
    data["time"].update(time)
    data["time"] = {k: v for k, v in data["time"].items() if v is not None}
    return parse_scene(data)


def test_scene_caps_under_ab3_are_ab2s_times_6_11():
    sc = _scene()
    ab2 = control.tolerance_caps(1.0)
    assert (sc.time.dt_factor, sc.time.bending_dt_factor) == pytest.approx(
        (ab2[0] * 6 / 11, ab2[1] * 6 / 11), rel=1e-15)
    assert make_integrator("ab3", error_control=True).order == 3
    with pytest.raises(Exception, match="ab3"):
        parse_scene({"time": {"tolerance": 1e-5, "scheme": "rk2"}})


@pytest.fixture(scope="module")
def fine_and_reference(tmp_path_factory):
    # fixed-rule AB2 at dt_factor 0.0025: its time error ((1/8)^2 of dt_factor 0.02's) is far
    # below the tolerance asked here
    fine = tmp_path_factory.mktemp("ab3_fine")
    run(_scene(scheme="ab2", tolerance=None, dt_factor=0.0025), fine, quiet=True)
    ref = tmp_path_factory.mktemp("ab3_ref")
    summary = run(_scene(), ref, quiet=True)
    return load_checkpoint(fine / "checkpoint.npz")["state"], ref, summary


def test_controlled_ab3_meets_its_tolerance_on_a_capsule(fine_and_reference):
    fine, ref, s = fine_and_reference
    x = load_checkpoint(ref / "checkpoint.npz")["state"]
    err = float(np.sqrt(((x - fine) ** 2).sum(axis=1)).max())
    # global error below tolerance x t_end, as for AB2 (tests/test_error_control.py)
    assert err <= 1e-5 * 0.6, (err, s["step_limits"])
    assert s["step_limits"].get("tolerance", 0) > 0, s["step_limits"]


def test_resume_of_ab3_with_tolerance_is_bit_identical(fine_and_reference, tmp_path):
    _, ref, ref_summary = fine_and_reference
    ck, s = crash_then_resume(_scene(), tmp_path / "crashed", 0.45)
    assert ck["t"] == pytest.approx(0.3)
    assert "ab2_v_prev2" in ck["arrays"] and "ab3_v_prev3" in ck["arrays"]
    # the median filter's recent estimates travel with the checkpoint (a full window by t = 0.3)
    assert ck["arrays"]["ab3_d3_recent"].shape == (control.AB3_MEDIAN_OF - 1,)
    assert_same_diagnostics(ref, tmp_path / "crashed")
    assert s["steps"] == ref_summary["steps"]


def _ab3_cap_bound_run(tmp_path, name, **time):
    """AB3 in the shear-cap-bound trial of tests/helpers/caps.py."""
    return cap_bound_run(tmp_path / name, "ab3", SMALL["capsule"], SMALL["flow"], **time)


def test_ab3_needs_its_smaller_cap(tmp_path):
    # Measured (docs/reports/stability.md section 6): AB3's shear limit at lambda 1, level 2
    # lies in [0.0673, 0.08), so AB2's error-control cap 0.08 is unstable under AB3 (the
    # oscillation guard stops it) and AB3's default, 0.08 x 6/11 = 0.0436, completes.
    from capsule_fem.stepping.guards import InstabilityError
    s = _ab3_cap_bound_run(tmp_path, "ab3-cap")
    assert s["step_limits"].get("shear", 0) > 300, s["step_limits"]
    with pytest.raises(InstabilityError, match="oscillation"):
        _ab3_cap_bound_run(tmp_path, "ab2-cap", dt_factor=control.TOLERANCE_DT_FACTOR)
