"""ROS34PW2, the third-order Rosenbrock-W step (capsule_fem.stepping.ros34pw2), on problems
whose answers are known, and on capsules against the explicit schemes.

Sources of the conditions and tolerances:
* Hairer & Wanner, Solving ODEs II (2nd ed.), Table IV.7.1: the order conditions of a
  Rosenbrock method up to order 3 in its coefficients (b, alpha, gamma).
* Rang & Angermann (BIT 45, 2005): ROS34PW2 is of order 3 for any W (a W-method), its
  embedded solution of order 2, and it is L-stable with W the Jacobian.
* The module docstring: with W = J / r its amplification factor on the stiffest modes
  (h mu -> -inf) is inside [-1, 1] for 0 < r <= 1.628, so W may overestimate the stiff part
  by any factor but underestimate it by at most 1.6x.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from helpers.loops import same_checkpoint, same_diagnostics
from test_ros2_capsule import _scene as _ros2_scene
from test_rosenbrock import X_SLOW, _integrate, _problem

from capsule_fem.model.scene import SceneError, parse_scene
from capsule_fem.run.runner import run
from capsule_fem.rundir.diagnostics import read_diagnostics
from capsule_fem.stepping import ros34pw2 as ros3
from capsule_fem.stepping.ros34pw2 import (
    ALPHA,
    B_EMBEDDED,
    GAMMA,
    GAMMA_MATRIX,
    ROS34PW2,
    B,
)
from capsule_fem.stepping.rosenbrock import ROS2


def test_the_tableau_meets_the_order_conditions():
    # Hairer & Wanner, Table IV.7.1, with beta = alpha + gamma (off the diagonal), c = sum alpha:
    # order 1: sum b = 1; 2: sum b beta = 1/2 - gamma; 3: sum b c^2 = 1/3 and
    # sum b beta beta = 1/6 - gamma + gamma^2.  The embedded solution: orders 1 and 2.
    # Tolerance: the coefficients are given to 17 digits, so 1e-14 is round-off
    beta = ALPHA + np.tril(GAMMA_MATRIX, -1)
    c = ALPHA.sum(axis=1)
    bsum = beta.sum(axis=1)
    for b in (B, B_EMBEDDED):
        assert b.sum() == pytest.approx(1.0, abs=1e-14)
        assert b @ bsum == pytest.approx(0.5 - GAMMA, abs=1e-14)
    assert B @ c ** 2 == pytest.approx(1.0 / 3.0, abs=1e-14)
    assert B @ (beta @ bsum) == pytest.approx(1.0 / 6.0 - GAMMA + GAMMA ** 2, abs=1e-14)
    # and the embedded solution is not of third order (else the estimate would vanish)
    assert abs(B_EMBEDDED @ (beta @ bsum) - (1.0 / 6.0 - GAMMA + GAMMA ** 2)) > 1e-3


@pytest.mark.parametrize("ratio", [1.0, 0.5, 1.5])
def test_order_three_for_any_w(ratio):
    # the linear stiff problem of test_rosenbrock (rates -20, -5, -1 with a forcing in t), W the
    # Jacobian or a multiple inside the stable range; the observed order between h/2 and h/4
    # (h mu down to -0.1, the asymptotic range) is 3 to within 0.3.  The stage solves to
    # 1e-12: GMRES stopped at the default 1e-4 leaves each stage a residual that, on this
    # problem's 1e-6 errors, is no longer small (the tableau is tested here, not the solves)
    e1, e2, e3 = (_integrate(h, ratio, method=ROS34PW2, linear_rtol=1e-12) for h in (0.02, 0.01, 0.005))
    p = math.log2(e2 / e3)
    assert 2.7 < p < 3.3, (e1, e2, e3)
    # and more accurate than ROS2 at the same step (both at h = 0.01)
    assert e2 < _integrate(0.01, ratio, method=ROS2, linear_rtol=1e-12)


def _amplification(r, z=-1e12):
    """R(z) of one step on y' = mu y, z = h mu, with W = mu / r, from the stage equations
    of the module docstring (in the variables u)."""
    w, U = z / r, []
    for i in range(ros3.STAGES):
        rhs = z * (1.0 + sum(ros3._A[i, j] * U[j] for j in range(i))) - sum(ros3._G[i, j] * U[j] for j in range(i))
        U.append(GAMMA * rhs / (1.0 - GAMMA * w))
    return 1.0 + sum(ros3._M[i] * U[i] for i in range(ros3.STAGES))


def test_l_stable_with_the_jacobian_and_its_range_for_an_inexact_w():
    # the integrator, one step of y' = mu y at h mu = -1e8 with W = J: R -> 0 (L-stable)
    integ = ROS34PW2()
    mu = -1e8
    integ.stiff = lambda x: (lambda v: mu * v)
    y = integ.step(lambda x, t: mu * x, np.ones((1, 3)), 0.0, 1.0)
    assert np.abs(y).max() < 1e-6
    # the stiff limit is stable for an overestimating W (r < 1) and up to r = 1.628, not above
    assert all(abs(_amplification(r)) <= 1.0 for r in (0.05, 0.5, 1.0, 1.5, 1.62))
    assert abs(_amplification(1.64)) > 1.0 and abs(_amplification(2.0)) > 1.0
    # the integrator agrees with the formula at r = 0.5
    integ.stiff = lambda x: (lambda v: (2.0 * mu) * v)
    y = integ.step(lambda x, t: mu * x, np.ones((1, 3)), 0.0, 1.0)
    assert y[0, 0] == pytest.approx(_amplification(0.5, -1e8), abs=1e-6)


def test_its_estimate_is_of_second_order():
    # est / h of one step from the slow state: ~ h^2 under ROS34PW2, ~ h under ROS2 (a factor
    # 4, resp. 2, per halving, to within 15 %: the next term is one order higher; h mu down
    # to -0.04, the asymptotic range)
    f, stiff = _problem()
    for method, p in ((ROS34PW2, 2), (ROS2, 1)):
        rates = []
        for h in (0.002, 0.001):
            integ = method(error_control=True)
            integ.stiff = stiff(1.0)
            integ.tolerance = 1.0
            integ._control = lambda rate_of, h_, seen=rates: seen.append(rate_of())   # read only
            integ.step(f, X_SLOW.copy(), 0.0, h)
        assert rates[0] / rates[1] == pytest.approx(2.0 ** p, rel=0.15), (method.name, rates)


# ----------------------------------------------------------------------------- capsules
def _scene(level=1, **over):
    # the scene of tests/test_ros2_capsule.py at lambda 5 under this scheme
    return _ros2_scene(level, **{"flow__viscosity_ratio": 5.0, "time__scheme": "ros34pw2",
                                 "time__tolerance": 1e-3, **over})


def _fixed_step(h, scheme):
    # a fixed step h: caps far above it (1e3 x Ca l_min and 1e3 x Ca l_min^3 / kB) and max_dt h
    # (records every 0.25, a multiple of every h, so that no step is cut short to land on one)
    return _scene(time__scheme=scheme, time__tolerance=0.0, time__dt_factor=1e3,
                  time__bending_dt_factor=1e3, time__max_dt=h, time__t_end=1.0,
                  output__diagnostics_every=0.25)


@pytest.mark.parametrize("scheme,order", [("ros34pw2", 3), ("ros2", 2)])
def test_observed_order_on_a_capsule(tmp_path, monkeypatch, scheme, order):
    # the heavy case's parameters (AR 2, kB 0.2, lambda 5, Ca 0.65) at level 1, fixed steps
    # h = 1/8 ... 1/64 to t = 1: the Taylor deformation and theta at t = 1 converge at the
    # scheme's order: p = log2 |y(h) - y(h/2)| / |y(h/2) - y(h/4)| over the three finest steps
    # is at least the order less 0.5 (the margin pytential's convergence tests take for the
    # pre-asymptotic range), and D's at most one above it (a higher-order term still
    # comparable on this short interval can make the convergence look faster, never slower).
    # Measured with the stage solves to 1e-8: D 3.21, theta 3.22 for ros34pw2; D 1.93 and
    # theta 5.93 for ros2, whose theta error has a vanishing h^2 term on this case (hence no
    # upper bound on theta).  The stage solves to 1e-8 because at the default relative
    # residual of 1e-4 their error, not the step's, sets the differences between the two
    # finest steps (measured: p 0.5 and 0.7 for ros34pw2): this tests the tableau on a
    # capsule, not the solves
    import capsule_fem.stepping.rosenbrock as ros
    monkeypatch.setattr(ros, "LINEAR_RTOL", 1e-8)
    out = []
    for h in (1 / 8, 1 / 16, 1 / 32, 1 / 64):
        run(parse_scene(_fixed_step(h, scheme)), tmp_path / f"{h}", quiet=True)
        d = read_diagnostics(tmp_path / f"{h}" / "diagnostics.h5")
        out.append(np.array([d["taylor_deformation"][-1], d["theta_deg"][-1]]))
    d1, d2 = np.abs(out[1] - out[2]), np.abs(out[2] - out[3])
    p = np.log2(d1 / d2)
    assert np.all(p > order - 0.5) and p[0] < order + 1.0, (scheme, p)


def test_agrees_with_abm4_within_the_time_error(tmp_path):
    # level 1 to t = 1: D and theta of ros34pw2 at tolerance 1e-3 against abm4 at 1e-6
    # (whose time error is far smaller); the bounds are the ones ros2 meets at 1e-3
    # (tests/test_ros2_capsule.py)
    a = run(parse_scene(_scene()), tmp_path / "r", quiet=True)
    run(parse_scene(_scene(time__scheme="abm4", time__tolerance=1e-6)), tmp_path / "a", quiet=True)
    da, db = (read_diagnostics(tmp_path / k / "diagnostics.h5") for k in ("r", "a"))
    assert np.allclose(da["t"], db["t"], atol=1e-12)
    assert np.abs(da["taylor_deformation"] - db["taylor_deformation"]).max() < 1e-3
    assert np.abs(da["theta_deg"] - db["theta_deg"]).max() < 0.1
    assert set(a["step_limits"]) <= {"start", "tolerance"}, a["step_limits"]
    assert a["krylov_iterations"] > 0


def test_resume_is_bitwise_the_uninterrupted_run(tmp_path):
    run(parse_scene(_scene()), tmp_path / "whole", quiet=True)
    run(parse_scene(_scene(time__t_end=0.5)), tmp_path / "parts", quiet=True)
    run(parse_scene(_scene()), tmp_path / "parts", quiet=True, resume=True)
    same_diagnostics(tmp_path / "whole", tmp_path / "parts")
    same_checkpoint(tmp_path / "whole", tmp_path / "parts")


def test_a_drop_is_refused_in_one_line():
    with pytest.raises(SceneError) as ei:
        parse_scene({"membrane": {"law": "tension"}, "time": {"scheme": "ros34pw2"}}, source="s.toml")
    msg = str(ei.value)
    assert "\n" not in msg and msg.startswith("s.toml: time.scheme:") and '"ros34pw2"' in msg


@pytest.mark.parametrize("changes", [{"flow__viscosity_ratio": 0.01}, {"flow__viscosity_ratio": 1e4},
                                     {"flow__capillary_number": 0.005}, {"flow__capillary_number": 10.0},
                                     {"membrane__bending_modulus": 5.0}],
                         ids=["lambda=0.01", "lambda=1e4", "Ca=0.005", "Ca=10", "kB=5"])
def test_stable_at_the_extremes_of_the_parameters(tmp_path, changes):
    # W leaves out the double layer's (I - kappa D)^-1, so it is furthest from the Jacobian at
    # the extreme viscosity ratios (measured at level 2 along node noise: |J v| / |W v| = 0.94 at
    # lambda 0.01, 7.7 at 1000, where W itself is small, 2 / (1 + lambda)); the stiffest loads
    # are a small Ca and a large kB.  The run reaches t = 1 with every step set by the tolerance
    # and at most 10 % refused (a W outside the method's stable range makes the stiff modes grow,
    # and the controller would refuse step after step)
    s = run(parse_scene(_scene(**changes)), tmp_path, quiet=True)
    assert s["t_final"] == pytest.approx(1.0)
    assert set(s["step_limits"]) <= {"start", "tolerance"}, s["step_limits"]
    assert s["rejected_steps"] <= 0.1 * s["steps"], s


@pytest.mark.parametrize("scheme,level,tolerance", [("ros34pw2", 1, 3e-7), ("ros2", 1, 1e-4)])
def test_a_refused_step_is_taken_again_shorter(tmp_path, scheme, level, tolerance):
    # tolerances at which a few steps of the run are refused (measured: 2 of 301 and 1 of 2162):
    # the time loop takes it again at the shorter step and the run reaches its end
    s = run(parse_scene(_scene(level, time__scheme=scheme, time__tolerance=tolerance)), tmp_path, quiet=True)
    assert s["rejected_steps"] >= 1 and s["t_final"] == pytest.approx(1.0)


def test_a_linear_solve_that_fails_stops_the_run_with_its_cause(tmp_path, monkeypatch, capsys):
    # the contract of every guard (docs/theory.md, "Guards"): exit 3, the cause named in one
    # line, the last good state saved.  A stage solve held to one iteration cannot reach a
    # relative residual of 1e-10 on a capsule's stiff system at a step of 1/8
    import capsule_fem.stepping.rosenbrock as ros
    from capsule_fem.cli.main import main
    from capsule_fem.model.scene import scene_to_toml
    monkeypatch.setattr(ros, "MAX_ITERATIONS", 1)
    monkeypatch.setattr(ros, "LINEAR_RTOL", 1e-10)
    scene = tmp_path / "s.toml"
    scene.write_text(scene_to_toml(parse_scene(_fixed_step(1 / 8, "ros34pw2"))))
    assert main(["run", str(scene), "--out", str(tmp_path / "run"), "--quiet"]) == 3
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "linear solve of the implicit step did not converge" in err[0]
    assert (tmp_path / "run" / "last_good.npz").exists()
