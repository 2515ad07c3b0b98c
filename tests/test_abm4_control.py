"""Error-controlled ABM4 (``time.scheme = "abm4"`` with ``time.tolerance > 0``;
capsule_fem.stepping.control, "Fourth order").

The estimate is the leading term of the PECE step's local error: the corrector's own,
d4 int_0^h s (s - h) (s + h1) (s + h1 + h2) ds, and v*'s error, w* J (AB3's error), with
J v''' = v'''' (exact for x' = A x).  At constant step the two are AM4's error constant
-19/720 and v*'s weight 9/24 times AB3's error constant 3/8 (the local error of a PECE pair
whose predictor is one order below the corrector: Lambert, Computational Methods in Ordinary
Differential Equations, 1973, the chapter on predictor-corrector methods).
"""
import math

import numpy as np
import pytest
from scipy.linalg import expm

from helpers import ode
from helpers.caps import cap_bound_run
from helpers.convergence import assert_order
from helpers.crash import assert_same_diagnostics, crash_then_resume

from capsule_fem.model.scene import parse_scene
from capsule_fem.run.runner import run
from capsule_fem.stepping import control
from capsule_fem.stepping.integrators import make_integrator
from capsule_fem.stepping.pece import ABM4

# x' = x A^T: a decaying rotation and a decay (rows of three components)
A = np.array([[-0.3, 2.0, 0.0], [-2.0, -0.3, 0.0], [0.0, 0.0, -0.7]])
Y0 = np.array([[1.0, -0.5, 2.0]])


def _x(t):
    return Y0 @ expm(A * t).T


def _v(t):
    return _x(t) @ A.T


def _f(x, t):
    return x @ A.T


RATIOS = (1.0, 1.3, 0.8, 1.1)        # h1 .. h4 over h: uneven history


def _local_error_and_estimate(h, t=0.6):
    """One ABM4 step of size h from the exact state and history at t: (|error|, est4)."""
    h1, h2, h3, h4 = (r * h for r in RATIOS)
    a = ABM4(error_control=True)
    a.restore({"v_prev": _v(t - h1), "dt_prev": h1, "v_prev2": _v(t - h1 - h2), "dt_prev2": h2})
    x = a.step(_f, _x(t), t, h)
    err = float(np.linalg.norm(x - _x(t + h)))
    times = np.cumsum([0.0, h1, h2, h3, h4])
    d4 = control.fourth_difference_norm(*(_v(t - s) for s in times), h1, h2, h3, h4)
    return err, control.error_estimate4(d4, h, h1, h2)


def test_the_estimate_is_the_pece_local_error_on_a_linear_system():
    hs = [0.04, 0.02, 0.01, 0.005]
    errs, ests = zip(*(_local_error_and_estimate(h) for h in hs))
    reason = "PECE AB3-AM4: local error O(h^5) (predictor and corrector terms)"
    assert_order(hs, errs, 5.0, 0.15, reason)
    assert_order(hs, ests, 5.0, 0.15, reason + "; est4 is their leading term")
    dev = [abs(e / t - 1.0) for t, e in zip(errs, ests)]
    # est / err = 1 + O(h): the first neglected Taylor term
    assert_order(hs, dev, 1.0, 0.3, "est4 = err (1 + O(h))")
    assert dev[-1] < 0.05, dev


def test_the_constant_step_factor_is_lamberts():
    h = 0.01
    # est4 / |d4| at constant step, with d4 = y^(5) / 24: (27/192 - 19/720) h^5 y^(5)
    factor = control.error_estimate4(1.0, h, h, h) / h ** 5
    assert factor / 24.0 == pytest.approx(9 / 24 * 3 / 8 - 19 / 720, rel=1e-12)


def test_fourth_difference_of_a_quartic_is_its_leading_coefficient():
    c = np.array([[2.0, -1.0, 0.5]])
    v = lambda t: c * t ** 4 - 3.0 * t ** 3 + 4.0 * t * t - t + 3.0
    hs = (0.013, 0.02, 0.007, 0.011)
    times = np.cumsum([0.0, *hs])
    t = 0.4
    d4 = control.fourth_difference_norm(*(v(t - s) for s in times), *hs)
    # four divided differences of O(1) samples over ~0.01 spacings: 1e-6 relative is the
    # round-off (about 1e-16 / 0.01^4)
    assert d4 == pytest.approx(float(np.linalg.norm(c)), rel=1e-6)


def test_error_step4_meets_the_tolerance():
    for d4, h1, h2, tol in [(3.0, 1e-3, 2e-3, 1e-6), (0.1, 2e-2, 1e-2, 1e-4),
                            (3.5e6, 5e-5, 5e-5, 1e-7), (1e-8, 1e-3, 1e-3, 1e-6)]:
        h = control.error_step4(d4, h1, h2, tol)
        # 60 bisections of a bracket [h, 2h]: the step to 2^-60, est4 / h to ~1e-15
        assert control.error_estimate4(d4, h, h1, h2) / h == pytest.approx(control.SAFETY * tol,
                                                                             rel=1e-12)
    assert control.error_step4(0.0, 1e-3, 1e-3, 1e-6) == math.inf


def test_propose_step4_start_limits_and_caps():
    assert control.propose_step4(0.04, "shear", None, None, None, 1e-6) == (0.01, "start")
    assert control.propose_step4(0.04, "shear", None, 0.01, 0.01, 1e-6) == (0.01, "start")
    assert control.propose_step4(1.0, "shear", 1e-30, 0.01, 0.01, 1e-6) == (0.02, "growth")
    assert control.propose_step4(1.0, "shear", 1e30, 0.01, 0.01, 1e-6) == (0.005, "shrink")
    assert control.propose_step4(0.003, "bending", 1e-30, 0.01, 0.01, 1e-6) == (0.003, "bending")


def _controlled(tol, f, x0, t_end, cap=0.02):
    a, x, t = ABM4(error_control=True), x0.copy(), 0.0
    while t < t_end - 1e-12:
        v = a.velocity_at(f, x, t)
        h, _ = a.propose(cap, "shear", v, tol)
        h, lands = control.land_in_equal_steps(t, h, t_end)
        x = a.step(f, x, t, h)
        t = t_end if lands else t + h
    return x, a


@pytest.mark.parametrize("tol", [1e-5, 1e-7])
def test_controlled_abm4_meets_its_tolerance_on_the_test_odes(tol):
    # tolerance = local error per unit time; both ODEs contract, so the global error stays
    # below tolerance x t_end (control docstring).  The first four steps take START_FRACTION
    # of the cap 0.02 uncontrolled (0.005: Heun's error ~ h^3 / 6 = 2e-8, below 1e-7 x t_end)
    x, a = _controlled(tol, _f, Y0, 3.0)
    assert float(np.abs(x - _x(3.0)).max()) <= tol * 3.0, tol
    x, _ = _controlled(tol, ode.f, ode.X0, 3.0)   # with forcing: est4 is the leading model
    assert float(np.abs(x - ode.exact(3.0)).max()) <= tol * 3.0, tol


def test_a_tenfold_tolerance_is_about_1_78_times_the_step():
    # est4 / h ~ h^4: a tolerance ten times larger gives steps 10^(1/4) = 1.78 times longer
    # where the tolerance sets them (here all but the start, cap 1 never reached)
    counts = []
    for tol in (1e-6, 1e-5):
        a, x, t, steps = ABM4(error_control=True), Y0.copy(), 0.0, 0
        while t < 3.0 - 1e-12:
            v = a.velocity_at(_f, x, t)
            h, limit = a.propose(1.0, "shear", v, tol)
            h, lands = control.land_in_equal_steps(t, h, 3.0)
            x = a.step(_f, x, t, h)
            t = 3.0 if lands else t + h
            steps += 1
        counts.append(steps)
    # the start steps and the landing make it inexact: 15 %
    assert counts[0] / counts[1] == pytest.approx(10 ** 0.25, rel=0.15), counts


def test_four_spikes_are_ignored_and_a_lasting_rise_is_followed():
    # a kink in the velocities enters four consecutive fourth differences: the median of
    # ABM4_MEDIAN_OF = 9 ignores four large values, and follows a lasting rise within five
    n = control.ABM4_MEDIAN_OF - 1
    recent = np.full(n, 1.0)
    assert control.filtered_difference(recent, n, 1e3) == 1.0
    recent[:3] = 1e3                   # three spikes before this one: four in a row
    assert control.filtered_difference(recent, n, 1e3) == 1.0
    recent[:4] = 1e3                   # a fifth: the median follows
    assert control.filtered_difference(recent, n, 1e3) == 1e3


def test_history_and_scene_rules(tmp_path):
    a = make_integrator("abm4", error_control=True)
    assert isinstance(a, ABM4) and a.error_control
    x, a = _controlled(1e-6, _f, Y0, 0.3)
    h = a.history()
    assert {"v_prev3", "v_prev4", "d4_recent"} <= set(h)
    b = ABM4(error_control=True)
    b.restore(h)
    v = a.velocity_at(_f, x, 0.3)
    assert b.propose(0.02, "shear", b.velocity_at(_f, x, 0.3), 1e-6) == \
        a.propose(0.02, "shear", v, 1e-6)
    # a fixed-rule ABM4 keeps none of it
    assert "v_prev4" not in _fixed_history()
    caps = parse_scene({"time": {"scheme": "abm4", "tolerance": 1e-6}}).time
    ab2 = control.tolerance_caps(1.0)
    assert (caps.dt_factor, caps.bending_dt_factor) == pytest.approx(
        (ab2[0] * control.ABM4_CAP_SCALE, ab2[1] * control.ABM4_CAP_SCALE), rel=1e-15)


def _fixed_history():
    a, x, t = ABM4(), Y0.copy(), 0.0
    for _ in range(6):
        x = a.step(_f, x, t, 0.01)
        t += 0.01
    return a.history()


SMALL = {
    "capsule": {"shape": "prolate", "aspect_ratio": 2.0, "mesh_level": 1, "orientation_deg": [90.0, 30.0]},
    "membrane": {"law": "skalak", "bending_modulus": 0.02},
    "flow": {"capillary_number": 0.2, "viscosity_ratio": 1.0},
    "time": {"t_end": 0.6, "scheme": "abm4", "tolerance": 1e-6},
    "output": {"diagnostics_every": 0.05, "vtk_every": 0.0, "checkpoint_every": 0.3},
}


def test_resume_of_controlled_abm4_is_bit_identical(tmp_path):
    scene = parse_scene(SMALL)
    ref = run(scene, tmp_path / "ref", quiet=True)
    assert ref["step_limits"].get("tolerance", 0) > 0, ref["step_limits"]
    ck, s = crash_then_resume(scene, tmp_path / "crashed", 0.45)
    assert ck["t"] == pytest.approx(0.3)
    # the estimate's history and the filter's recent values travel with the checkpoint
    assert {"ab3_v_prev3", "abm4_v_prev4", "abm4_d4_recent"} <= set(ck["arrays"])
    assert ck["arrays"]["abm4_d4_recent"].shape == (control.ABM4_MEDIAN_OF - 1,)
    assert_same_diagnostics(tmp_path / "ref", tmp_path / "crashed")
    assert s["steps"] == ref["steps"]


def _cap_bound_run(tmp_path, name, **time):
    """ABM4 in the shear-cap-bound trial of tests/helpers/caps.py."""
    return cap_bound_run(tmp_path / name, "abm4", SMALL["capsule"], SMALL["flow"], **time)


def test_abm4s_cap_is_stable_and_a_step_past_its_measured_limit_is_stopped(tmp_path):
    # Measured (docs/reports/stability.md section 7): ABM4's shear limit at lambda 1, level 2
    # lies in [0.226, 0.269); its error-control cap 0.08 x 1.67 = 0.1336 completes 600 steps
    # set by the cap, and 0.3, past the limit, is stopped by its oscillation guard
    from capsule_fem.stepping.guards import InstabilityError
    s = _cap_bound_run(tmp_path, "abm4-cap")
    assert s["step_limits"].get("shear", 0) > 500, s["step_limits"]
    with pytest.raises(InstabilityError, match="oscillation"):
        _cap_bound_run(tmp_path, "past-limit", dt_factor=0.3)
