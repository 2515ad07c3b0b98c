"""Error-controlled time stepping (``time.tolerance > 0``; capsule_fem.stepping.control).

The estimate is the AB3 - AB2 difference, ``est(h) = |d2| (h^3 / 3 + h1 h^2 / 2)``, which
by Taylor expansion equals the local truncation error of the variable-step AB2 step to
leading order (module docstring of capsule_fem.stepping.control); the tolerance bounds
est / h (error per unit time, units of a per 1/gammadot).
"""
import math

import numpy as np
import pytest

from helpers.convergence import assert_order
from helpers.crash import assert_same_diagnostics, crash_then_resume

from capsule_fem.mesh.topology import shortest_edge
from capsule_fem.model.scene import parse_scene
from capsule_fem.rundir.checkpoint import load_checkpoint
from capsule_fem.run.runner import run
from capsule_fem.stepping import control
from capsule_fem.stepping.integrators import AB2
from capsule_fem.stepping.timestep import time_step

SMALL = {
    "capsule": {"shape": "prolate", "aspect_ratio": 2.0, "mesh_level": 1, "orientation_deg": [90.0, 30.0]},
    "membrane": {"law": "skalak", "bending_modulus": 0.02},
    "flow": {"capillary_number": 0.2, "viscosity_ratio": 1.0},
    "time": {"t_end": 0.6, "tolerance": 1e-4},
    "output": {"diagnostics_every": 0.05, "vtk_every": 0.0, "checkpoint_every": 0.3},
}


def _scene(**over):
    data = {k: dict(v) for k, v in SMALL.items()}
    for dotted, v in over.items():
        sec, key = dotted.split("__")
        if v is None:
            data[sec].pop(key, None)
        else:
            data[sec][key] = v
    return parse_scene(data)


# --------------------------------------------------------------- the estimate (test ODE)
# x' = -x + cos t, x(0) = x0 (three components): x(t) = (cos t + sin t) / 2 + (x0 - 1/2) e^-t
X0 = np.array([[1.0, -0.5, 2.0]])


def _exact(t):
    return 0.5 * (math.cos(t) + math.sin(t)) + (X0 - 0.5) * math.exp(-t)


def _f(x, t):
    return -x + math.cos(t)


def _local_error_and_estimate(h, t_n=0.7, r=1.5, r_prev=1.2):
    """One AB2 step of size h from the exact x(t_n), with exact history at t_n - h1 and
    t_n - h1 - h2 (h = r h1, h1 = r_prev h2): (true local error, estimate), max over rows."""
    h1 = h / r
    h2 = h1 / r_prev
    ab = AB2(error_control=True)
    ab.restore({"v_prev": _f(_exact(t_n - h1), t_n - h1), "dt_prev": h1,
                "v_prev2": _f(_exact(t_n - h1 - h2), t_n - h1 - h2), "dt_prev2": h2})
    x = _exact(t_n)
    v = ab.velocity_at(_f, x, t_n)
    est = control.error_estimate(ab.second_difference_norm(v), h, h1)
    x_new = ab.step(_f, x, t_n, h)
    err = float(np.sqrt(((_exact(t_n + h) - x_new) ** 2).sum(axis=1)).max())   # the same norm
    return err, est


def test_estimate_is_third_order_and_equals_the_ab2_local_error():
    hs = [0.08, 0.04, 0.02, 0.01, 0.005]
    errs, ests = zip(*(_local_error_and_estimate(h) for h in hs))
    reason = "AB2's local error is O(h^3) (leading term v''/2 int_0^h s (s + h1) ds)"
    assert_order(hs, errs, 3.0, 0.1, reason)
    assert_order(hs, ests, 3.0, 0.1, reason + "; the AB3 - AB2 difference is that leading term")
    # est / err = 1 + O(h): the next Taylor term is relatively O(h |v'''| / |v''|) (~h here)
    dev = [abs(e / t - 1.0) for t, e in zip(errs, ests)]
    assert_order(hs, dev, 1.0, 0.2, "est = err (1 + O(h)): first neglected Taylor term")
    assert dev[-1] < 0.02, dev


def test_error_step_meets_the_tolerance_exactly():
    # the a priori step: est(h) / h = SAFETY tolerance, solved in closed form
    for d2, h1, tol in [(3.0, 1e-3, 1e-6), (0.1, 2e-2, 1e-4), (350.0, 5e-5, 1e-7)]:
        h = control.error_step(d2, h1, tol)
        assert control.error_estimate(d2, h, h1) / h == pytest.approx(control.SAFETY * tol, rel=1e-12)
    assert control.error_step(0.0, 1e-3, 1e-6) == math.inf


def test_propose_step_limits_and_caps():
    # growth and shrink limited to [1/2, 2] of the last step; the stability cap always wins
    assert control.propose_step(1.0, "shear", 1e-30, 0.01, 1e-6) == (0.02, "growth")
    assert control.propose_step(1.0, "shear", 1e30, 0.01, 1e-6) == (0.005, "shrink")
    assert control.propose_step(0.003, "bending", 1e-30, 0.01, 1e-6) == (0.003, "bending")
    h, lim = control.propose_step(1.0, "shear", 1.0, 0.001, 1e-6)
    assert lim == "tolerance" and control.error_estimate(1.0, h, 0.001) / h == pytest.approx(0.8e-6)
    assert control.propose_step(0.04, "shear", None, None, 1e-6) == (0.01, "start")


def test_land_in_equal_steps():
    t, h = 0.0, 0.013
    steps = []
    while True:
        dt, lands = control.land_in_equal_steps(t, h, 0.05)
        steps.append(dt)
        t = 0.05 if lands else t + dt
        if lands:
            break
    assert len(steps) == 4 and max(steps) <= h and np.ptp(steps) < 1e-15
    assert t == 0.05


# ------------------------------------------------------------------------ capsule runs
@pytest.fixture(scope="module")
def reference_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("ec_ref")
    summary = run(_scene(), out, quiet=True)
    return out, summary


@pytest.fixture(scope="module")
def fine_run(tmp_path_factory):
    # fixed rule at dt_factor 0.0025 (8x below the paper's): its own time error is
    # (1/8)^2 of dt_factor 0.02's, far below the tolerances asked below
    out = tmp_path_factory.mktemp("ec_fine")
    run(_scene(time__tolerance=None, time__dt_factor=0.0025), out, quiet=True)
    return load_checkpoint(out / "checkpoint.npz")["state"]


@pytest.mark.parametrize("tol", [1e-4, 1e-5])
def test_controller_meets_its_tolerance_on_a_capsule(tmp_path, fine_run, tol):
    s = run(_scene(time__tolerance=tol), tmp_path / "r", quiet=True)
    x = load_checkpoint(tmp_path / "r" / "checkpoint.npz")["state"]
    err = float(np.sqrt(((x - fine_run) ** 2).sum(axis=1)).max())
    # tolerance = local error per unit time; for a non-expansive (viscous, dissipative)
    # flow the global error stays below tolerance x t_end (control module docstring)
    assert err <= tol * 0.6, (tol, err, s["step_limits"])
    # ... and the tolerance is what sets the steps (not only the caps)
    assert s["step_limits"].get("tolerance", 0) > 0, s["step_limits"]


def test_tighter_tolerance_takes_more_steps_and_is_more_accurate(tmp_path, fine_run):
    errs, steps = [], []
    for tol in (1e-4, 1e-6):
        s = run(_scene(time__tolerance=tol), tmp_path / f"r{tol:g}", quiet=True)
        x = load_checkpoint(tmp_path / f"r{tol:g}" / "checkpoint.npz")["state"]
        errs.append(float(np.sqrt(((x - fine_run) ** 2).sum(axis=1)).max()))
        steps.append(s["steps"])
    # AB2 under an error-per-unit-time bound: global error ~ tolerance, steps ~ tol^(-1/2),
    # so 100x in tolerance is 10x in steps where the tolerance binds; ask for a factor 2 / 10
    assert steps[1] > 2 * steps[0], steps
    assert errs[1] < errs[0] / 10, errs


def test_resume_with_tolerance_is_bit_identical(reference_run, tmp_path):
    ref, ref_summary = reference_run
    out = tmp_path / "crashed"
    ck, s = crash_then_resume(_scene(), out, 0.45)
    assert ck["t"] == pytest.approx(0.3)
    assert "ab2_v_prev2" in ck["arrays"]        # the controller's state is in the checkpoint
    assert_same_diagnostics(ref, out)
    assert s["steps"] == ref_summary["steps"]
    fa = load_checkpoint(ref / "checkpoint.npz")["state"]
    fb = load_checkpoint(out / "checkpoint.npz")["state"]
    assert np.array_equal(fa, fb)


def test_steps_respect_the_stability_caps_and_ratio_limits(tmp_path, monkeypatch):
    steps = []
    orig = AB2.step

    def spy(self, f, x, t, dt):
        steps.append((float(dt), x.copy()))
        return orig(self, f, x, t, dt)

    monkeypatch.setattr(AB2, "step", spy)
    # the Python loop, whose steps the spy sees (the compiled loop takes bitwise the same
    # steps: tests/test_compiled_step.py)
    from capsule_fem.run.loop import Segment
    monkeypatch.setattr(Segment, "loop", "python")
    # a loose tolerance: the caps set most steps; kB = 0.2 so the bending cap is in play
    sc = _scene(time__tolerance=1e-2, membrane__bending_modulus=0.2)
    from capsule_fem.model.model import build_model
    m = build_model(sc)
    n = m.reference.points.shape[0]
    s = run(sc, tmp_path / "r", quiet=True)
    assert s["step_limits"].get("shear", 0) + s["step_limits"].get("bending", 0) > 0
    assert sc.time.dt_factor == control.TOLERANCE_DT_FACTOR
    assert sc.time.bending_dt_factor == control.TOLERANCE_BENDING_DT_FACTOR
    for dt, x in steps:
        cap = time_step(shortest_edge(x[:n], m.triangles), sc.flow.capillary_number,
                        sc.time.dt_factor, sc.membrane.bending_modulus,
                        sc.time.bending_dt_factor, sc.time.max_dt).dt
        assert dt <= cap * (1 + 1e-12)
    h = np.array([dt for dt, _ in steps])
    r = h[1:] / h[:-1]
    assert r.max() <= 2.0 * (1 + 1e-12), r.max()
    assert r.min() >= 0.5 * (1 - 1e-12), r.min()


def test_no_tolerance_is_the_fixed_rule():
    s = parse_scene({})
    assert s.time.tolerance == 0.0 and s.time.dt_factor == 0.02 and s.time.bending_dt_factor == 0.2
    with pytest.raises(Exception, match="tolerance"):
        parse_scene({"time": {"tolerance": 1e-5, "scheme": "rk2"}})


def test_caps_scale_with_the_viscosity_ratio():
    # viscosity_cap_scale: (1 + lambda) / 2 up to 1 (continuous there), 1 + 0.4 (lambda - 1)
    # above, held from lambda 20 (the measured range, docs/reports/stability.md section 4b);
    # filled in only where the scene gives no cap, and never under the fixed rule
    g = control.viscosity_cap_scale
    assert g(1.0) == 1.0 and g(0.1) == pytest.approx(0.55) and g(5.0) == pytest.approx(2.6)
    assert g(20.0) == g(1e4) == pytest.approx(8.6)
    lams = np.geomspace(1e-3, 1e3, 61)
    assert np.all(np.diff([g(x) for x in lams]) >= 0)
    for lam in (0.01, 1.0, 5.0, 100.0):
        sc = _scene(flow__viscosity_ratio=lam)
        assert sc.time.dt_factor == pytest.approx(control.TOLERANCE_DT_FACTOR * g(lam), rel=1e-15)
        assert sc.time.bending_dt_factor == pytest.approx(control.TOLERANCE_BENDING_DT_FACTOR * g(lam), rel=1e-15)
    sc = _scene(flow__viscosity_ratio=5.0, time__dt_factor=0.05)
    assert sc.time.dt_factor == 0.05 and sc.time.bending_dt_factor == pytest.approx(1.04)
    sc = _scene(flow__viscosity_ratio=5.0, time__tolerance=0.0)
    assert (sc.time.dt_factor, sc.time.bending_dt_factor) == (0.02, 0.2)


def _cap_bound_run(tmp_path, name, **over):
    """AR 2, level 2, Ca 0.2, kB 0, lambda 0.1 under a tolerance so loose that the shear cap
    sets the steps: 600 rest-shape steps, records every 60 (checks/stability_map.py's trial)."""
    from capsule_fem.mesh.shapes import spheroid
    l_min = shortest_edge(spheroid(2.0, 2).points, spheroid(2.0, 2).triangles)
    sc = _scene(capsule__mesh_level=2, membrane__bending_modulus=0.0, flow__viscosity_ratio=0.1,
                time__tolerance=1.0, **over)
    dt = sc.time.dt_factor * 0.2 * l_min
    sc = _scene(capsule__mesh_level=2, membrane__bending_modulus=0.0, flow__viscosity_ratio=0.1,
                time__tolerance=1.0, time__t_end=600 * dt, output__diagnostics_every=60 * dt,
                output__checkpoint_every=0.0, **over)
    return run(sc, tmp_path / name, quiet=True)


def test_the_scaled_cap_is_stable_where_the_unscaled_one_is_not(tmp_path):
    # Measured (docs/reports/stability.md section 4b): at lambda = 0.1 the shear limit lies in
    # [0.0673, 0.08) -- the lambda = 1 cap 0.08 is unstable there and the run stops with the
    # oscillation guard; the scaled default, 0.08 x 0.55 = 0.044, has the margin of lambda = 1.
    from capsule_fem.stepping.guards import InstabilityError
    s = _cap_bound_run(tmp_path, "scaled")
    assert s["step_limits"].get("shear", 0) > 300
    with pytest.raises(InstabilityError, match="oscillation"):
        _cap_bound_run(tmp_path, "unscaled", time__dt_factor=control.TOLERANCE_DT_FACTOR)
