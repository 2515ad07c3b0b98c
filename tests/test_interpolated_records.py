"""Interpolated diagnostics records (``output.interpolate_diagnostics``, error control only).

A step that passes a record time is not shortened to land on it: the record is taken from the
step's dense output, the Adams-Bashforth polynomial of that step integrated to the record's
time (``Integrator.dense_state``), with the velocity of the particle stress from the solver's
kept densities extrapolated to that time (``StokesSolver.extrapolated_velocity``).

Tolerances: the compiled and the Python loop, a resumed and an uninterrupted run, and runs with
different record intervals are compared bitwise (the same operations on the same numbers, as
in tests/test_compiled_step.py).  Interpolated against landed records: each run's node error is
bounded by about ``time.tolerance`` per unit time (capsule_fem.stepping.control, "Tolerance:
error per unit time"), so two runs differ by at most 2 x tolerance x t_end; the stress's
extrapolated velocity has an error O(h^3) with h ~ tolerance^(1/3) for AB3, so its difference
must fall with the tolerance (asserted: at least 10x over a 100x tighter tolerance, where the
O(h^3) rate gives up to 100x and the stability caps, which do not shrink, set part of the steps).
Level-1 meshes (42 nodes) and t_end <= 0.6.
"""
import numpy as np
import pytest

from capsule_fem.model.fast_step import CompiledLoop
from capsule_fem.model.model import build_model
from capsule_fem.model.scene import SceneError, parse_scene
from capsule_fem.rundir.diagnostics import read_diagnostics
from capsule_fem.stepping.guards import Guards
from capsule_fem.stepping.integrators import make_integrator

from helpers.loops import run_in_loop, same_checkpoint, same_diagnostics, same_instability
from helpers.scenes import scene_from

SMALL = {
    "capsule": {"shape": "prolate", "aspect_ratio": 2.0, "mesh_level": 1, "orientation_deg": [90.0, 30.0]},
    "membrane": {"law": "skalak", "bending_modulus": 0.02},
    "flow": {"capillary_number": 0.2, "viscosity_ratio": 5.0},
    "time": {"t_end": 0.6, "volume_correction": True, "scheme": "ab3", "tolerance": 1e-5},
    "output": {"diagnostics_every": 0.05, "vtk_every": 0.0, "checkpoint_every": 0.3,
               "interpolate_diagnostics": True},
}


def _scene(**over):
    return scene_from(SMALL, **over)


@pytest.mark.parametrize("over", [
    {},
    {"flow__viscosity_ratio": 1.0},
    {"time__scheme": "ab2"},
], ids=["ab3-lambda5", "ab3-lambda1", "ab2-lambda5"])
def test_compiled_and_python_loops_give_the_same_interpolated_records(over, tmp_path, monkeypatch):
    sc = _scene(**over)
    sa = run_in_loop(sc, tmp_path / "compiled", "compiled", monkeypatch)
    sb = run_in_loop(sc, tmp_path / "python", "python", monkeypatch)
    d = same_diagnostics(tmp_path / "compiled", tmp_path / "python")
    same_checkpoint(tmp_path / "compiled", tmp_path / "python")
    assert sa["steps"] == sb["steps"] and sa["step_limits"] == sb["step_limits"]
    # the records still sit on their grid: interpolated at k * 0.05, not at step ends
    assert np.allclose(d["t"], np.arange(13) * 0.05, rtol=0, atol=1e-12)
    assert np.all(np.isfinite(d["particle_stress"]))


def test_steps_do_not_depend_on_the_record_interval(tmp_path, monkeypatch):
    # only the checkpoints (every 0.3) and t_end are landed on: the trajectory is the same
    # whatever output.diagnostics_every is
    # (intervals exact in binary, so that 3 x 0.0625 is 0.1875 and the shared records are at
    # the same times to the bit)
    runs = {}
    for every in (0.0625, 0.1875):
        out = tmp_path / f"every{every}"
        runs[every] = run_in_loop(_scene(output__diagnostics_every=every), out, "compiled", monkeypatch)
    same_checkpoint(tmp_path / "every0.0625", tmp_path / "every0.1875")
    assert runs[0.0625]["steps"] == runs[0.1875]["steps"]
    # and the records they share are the same numbers
    a = read_diagnostics(tmp_path / "every0.0625" / "diagnostics.h5")
    b = read_diagnostics(tmp_path / "every0.1875" / "diagnostics.h5")
    assert np.array_equal(a["markers"][::3], b["markers"])
    assert np.array_equal(a["particle_stress"][::3], b["particle_stress"])


def test_landing_costs_steps_that_interpolation_does_not(tmp_path, monkeypatch):
    landed = run_in_loop(_scene(output__interpolate_diagnostics=False), tmp_path / "landed", "compiled",
                  monkeypatch)
    interpolated = run_in_loop(_scene(), tmp_path / "interpolated", "compiled", monkeypatch)
    assert interpolated["steps"] < landed["steps"]


def test_resume_continues_an_interpolating_run_bitwise(tmp_path, monkeypatch):
    run_in_loop(_scene(), tmp_path / "straight", "compiled", monkeypatch)
    run_in_loop(_scene(time__t_end=0.3), tmp_path / "split", "compiled", monkeypatch)
    run_in_loop(_scene(), tmp_path / "split", "compiled", monkeypatch, resume=True)
    same_diagnostics(tmp_path / "straight", tmp_path / "split")
    same_checkpoint(tmp_path / "straight", tmp_path / "split")


@pytest.mark.parametrize("tol", [1e-4, 1e-6])
def test_interpolated_records_agree_with_landed_ones_to_the_tolerance(tol, tmp_path, monkeypatch):
    d = {}
    for interp in (False, True):
        out = tmp_path / f"i{interp}"
        run_in_loop(_scene(time__tolerance=tol, output__interpolate_diagnostics=interp), out, "compiled",
             monkeypatch)
        d[interp] = read_diagnostics(out / "diagnostics.h5")
    assert np.array_equal(d[False]["t"], d[True]["t"])
    # node positions (the markers are the nodes here): both runs within tolerance x t_end
    t_end = SMALL["time"]["t_end"]
    assert np.abs(d[False]["markers"] - d[True]["markers"]).max() <= 2 * tol * t_end
    assert np.abs(d[False]["volume"] - d[True]["volume"]).max() <= 2 * tol * t_end * 20  # |dV| <= A |dx|, A ~ 20 a^2 here


def test_the_stress_of_interpolated_records_converges_with_the_tolerance(tmp_path, monkeypatch):
    diff = {}
    for tol in (1e-4, 1e-6):
        d = {}
        for interp in (False, True):
            out = tmp_path / f"t{tol}_{interp}"
            run_in_loop(_scene(time__tolerance=tol, output__interpolate_diagnostics=interp), out,
                 "compiled", monkeypatch)
            d[interp] = read_diagnostics(out / "diagnostics.h5")["particle_stress"]
        diff[tol] = np.abs(d[False] - d[True]).max()
    assert diff[1e-6] <= diff[1e-4] / 10


def test_dense_state_at_the_step_end_is_the_step(monkeypatch):
    # s = h reproduces the step bit for bit (the same compiled pass with the same weights)
    rng = np.random.default_rng(3)
    f = lambda x, t: np.sin(x + t)   # noqa: E731
    for scheme in ("ab2", "ab3"):
        integ = make_integrator(scheme, error_control=True)
        x, t = rng.standard_normal((5, 3)), 0.0
        for h in (0.01, 0.013, 0.011, 0.02, 0.017):
            x_old = x
            x = integ.step(f, x_old, t, h)
            t += h
            dense = integ.dense_state(x_old, h)
            if dense is None:        # Heun's first step keeps no polynomial
                assert integ.v_prev2 is None
                continue
            assert np.array_equal(dense, x)
            # and inside the step it is the step formula with the shorter step
            mid = integ.dense_state(x_old, 0.5 * h)
            assert np.all(np.isfinite(mid)) and not np.array_equal(mid, x)
    # without error control the history that keeps the polynomial is not kept
    plain = make_integrator("ab3")
    assert not plain.can_interpolate and plain.dense_state(np.zeros((2, 3)), 0.1) is None


def test_compiled_advance_stops_after_the_step_that_passes_t_cross():
    sc = _scene()
    model = build_model(sc)
    x0 = model.reference.points
    from capsule_fem.mesh.surface import enclosed_volume, surface_area
    guards = Guards(model.triangles, enclosed_volume(x0, model.triangles),
                    surface_area(x0, model.triangles), 0.1, 2.0, 100.0, sc.time.dt_factor)
    loop = CompiledLoop(sc, model, guards)
    integ = make_integrator("ab3", error_control=True)
    x, t, steps, h, lands, guard = loop.advance(model.initial_state(), 0.0, 1.0, 1.0, 1, integ)
    assert steps == 1 and not loop.crossed           # Heun's step, no t_cross
    before = x.copy()
    x, t2, steps, h, lands, guard = loop.advance(x, t, 1.0, 1.0, 1000, integ, t_cross=t + 1e-9)
    assert steps == 1 and loop.crossed and not lands and not guard
    assert loop.t_old == t and np.array_equal(loop.x_old, before) and t2 > t + 1e-9


def test_interpolation_needs_a_tolerance():
    with pytest.raises(SceneError, match="interpolate_diagnostics.*time.tolerance"):
        parse_scene({"output": {"interpolate_diagnostics": True}})
    assert parse_scene({"time": {"tolerance": 1e-5},
                        "output": {"interpolate_diagnostics": True}}).output.interpolate_diagnostics


def test_a_drop_interpolates_its_records_and_markers(tmp_path, monkeypatch):
    # a constant-tension drop runs the Python loop (tests/test_compiled_step.py); its separately
    # tracked markers are interpolated with the nodes and put back onto the surface
    over = {"membrane__law": "tension", "membrane__bending_modulus": 0.0, "flow__viscosity_ratio": 1.0,
            "time__t_end": 0.3}
    d = {}
    for interp in (False, True):
        out = tmp_path / f"i{interp}"
        run_in_loop(_scene(output__interpolate_diagnostics=interp, **over), out, "auto", monkeypatch)
        d[interp] = read_diagnostics(out / "diagnostics.h5")
    assert np.array_equal(d[False]["t"], d[True]["t"])
    tol = SMALL["time"]["tolerance"]
    assert np.abs(d[False]["markers"] - d[True]["markers"]).max() <= 2 * tol * over["time__t_end"]


def test_a_guard_stops_both_loops_alike_when_interpolating(tmp_path, monkeypatch):
    # as tests/test_compiled_step.py for landed records: the same error at the same time, and
    # a last_good.npz at the same state of the trajectory (a step's end, not a record's state)
    sc = _scene(time__max_volume_change=2e-4, time__volume_correction=False, time__t_end=5.0)
    assert "volume changed" in same_instability(sc, tmp_path, monkeypatch)
    same_diagnostics(tmp_path / "compiled", tmp_path / "python")
