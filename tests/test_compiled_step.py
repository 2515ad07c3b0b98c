"""The compiled inner loop (capsule_fem.model.fast_step) against today's Python loop.

Tolerance: none.  The compiled loop calls the same Numba kernels as the Python path
(membrane force density, fused single layer, volume-flux removal, AB2 combination, guard
scan) and writes the few numpy expressions between them element by element in numpy's
order (capsule_fem.model._kernels.advance_ab2), so the two loops do the same floating-point
operations on the same numbers: the states, diagnostics and checkpoints are asserted
bitwise equal (np.array_equal), not to a round-off tolerance.  Level-1 meshes (42 nodes) and
t_end <= 0.6, like tests/test_runner.py.
"""
import numpy as np
import pytest

from capsule_fem.model.fast_step import LOOP_ENV, CompiledLoop, loop_choice, unsupported
from capsule_fem.model.model import build_model
from capsule_fem.run.loop import Segment
from capsule_fem.run.runner import run
from capsule_fem.rundir.checkpoint import load_checkpoint
from capsule_fem.rundir.diagnostics import read_diagnostics
from capsule_fem.stepping.guards import Guards

from helpers.loops import run_in_loop, same_checkpoint, same_diagnostics, same_instability
from helpers.scenes import scene_from

SMALL = {
    "capsule": {"shape": "prolate", "aspect_ratio": 2.0, "mesh_level": 1, "orientation_deg": [90.0, 30.0]},
    "membrane": {"law": "skalak", "bending_modulus": 0.02},
    "flow": {"capillary_number": 0.2, "viscosity_ratio": 1.0},
    "time": {"t_end": 0.6, "volume_correction": True},
    "output": {"diagnostics_every": 0.05, "vtk_every": 0.0, "checkpoint_every": 0.3},
}


def _scene(**over):
    return scene_from(SMALL, **over)


def _same_run(a, b):
    da = same_diagnostics(a, b)
    ca, cb = same_checkpoint(a, b)
    assert np.array_equal(ca["history"]["v_prev"], cb["history"]["v_prev"])
    return da


@pytest.mark.parametrize("over", [
    {},                                                     # bending cap, volume correction on
    {"time__volume_correction": False, "membrane__law": "neo-hookean"},
    {"time__max_dt": 0.002, "membrane__bending_modulus": 0.0},   # max_dt sets dt, no bending
    {"flow__viscosity_ratio": 5.0},                         # dense second-kind solve, GMRES
    {"flow__viscosity_ratio": 0.2, "time__volume_correction": False},
    {"time__tolerance": 1e-4},                              # error control, its caps
    {"time__tolerance": 1e-5, "flow__viscosity_ratio": 5.0, "membrane__bending_modulus": 0.2},
    {"time__scheme": "ab3"},                                # AB3, fixed rule
    {"time__scheme": "ab3", "time__tolerance": 1e-5},       # AB3, its controller and caps
    {"time__scheme": "ab3", "time__tolerance": 1e-5, "flow__viscosity_ratio": 5.0},
    {"time__scheme": "abm4", "time__dt_factor": 0.1},       # ABM4: predictor, corrector
    {"time__scheme": "abm4", "time__dt_factor": 0.1, "flow__viscosity_ratio": 5.0},
    {"time__scheme": "abm4", "time__dt_factor": 0.1, "flow__viscosity_ratio": 5.0,
     "output__interpolate_diagnostics": True},              # ABM4's dense output, record solves
    {"time__scheme": "abm4", "time__tolerance": 1e-6},      # ABM4's controller and caps
    {"time__scheme": "abm4", "time__tolerance": 1e-6, "flow__viscosity_ratio": 5.0},
    {"time__scheme": "abm4", "time__tolerance": 1e-6, "flow__viscosity_ratio": 5.0,
     "output__interpolate_diagnostics": True},
], ids=["default", "neo-hookean-no-correction", "max_dt-no-bending", "lambda5", "lambda0.2-no-correction",
        "tolerance", "tolerance-lambda5", "ab3", "ab3-tolerance", "ab3-tolerance-lambda5", "abm4",
        "abm4-lambda5", "abm4-interpolated-lambda5", "abm4-tolerance", "abm4-tolerance-lambda5",
        "abm4-tolerance-interpolated-lambda5"])
def test_compiled_loop_equals_python_loop_bitwise(over, tmp_path, monkeypatch):
    sc = _scene(**over)
    sa = run_in_loop(sc, tmp_path / "compiled", "compiled", monkeypatch)
    sb = run_in_loop(sc, tmp_path / "python", "python", monkeypatch)
    d = _same_run(tmp_path / "compiled", tmp_path / "python")
    assert sa["steps"] == sb["steps"]
    assert sa["velocity_evaluations_this_segment"] == sb["velocity_evaluations_this_segment"]
    assert sa["final"] == sb["final"]
    assert sa.get("step_limits") == sb.get("step_limits")
    # the events landed on the same times, which are the observer times themselves
    assert np.allclose(d["t"], np.arange(13) * 0.05, rtol=0, atol=1e-12)


def test_events_land_exactly_on_observer_times(tmp_path, monkeypatch):
    # odd intervals: the last step before each event is shortened (or halved) to land on it
    sc = _scene(output__diagnostics_every=0.037, output__checkpoint_every=0.11, time__t_end=0.25)
    run_in_loop(sc, tmp_path / "c", "compiled", monkeypatch)
    run_in_loop(sc, tmp_path / "p", "python", monkeypatch)
    d = _same_run(tmp_path / "c", tmp_path / "p")
    assert len(d["t"]) == 7       # 0, 0.037, ..., 0.222
    assert np.allclose(d["t"], 0.037 * np.arange(7), rtol=0, atol=1e-12)
    assert load_checkpoint(tmp_path / "c" / "checkpoint.npz")["t"] == 0.25    # t_end itself


def test_resume_from_checkpoint_is_bitwise_on_the_compiled_path(tmp_path, monkeypatch):
    sc = _scene()
    run_in_loop(sc, tmp_path / "full", "compiled", monkeypatch)
    run_in_loop(_scene(time__t_end=0.3), tmp_path / "resumed", "compiled", monkeypatch)
    s = run_in_loop(sc, tmp_path / "resumed", "compiled", monkeypatch, resume=True)
    _same_run(tmp_path / "full", tmp_path / "resumed")
    assert s["steps"] == load_checkpoint(tmp_path / "full" / "checkpoint.npz")["step"]
    # and the Python loop resuming the compiled loop's checkpoint continues it bit for bit
    run_in_loop(_scene(time__t_end=0.3), tmp_path / "mixed", "compiled", monkeypatch)
    run_in_loop(sc, tmp_path / "mixed", "python", monkeypatch, resume=True)
    _same_run(tmp_path / "full", tmp_path / "mixed")


def test_a_guard_stops_both_loops_alike(tmp_path, monkeypatch):
    # the volume bound trips after some steps: the compiled loop stops before the failing
    # step and Python repeats it, so the error, its time and last_good.npz are today's
    sc = _scene(time__max_volume_change=2e-4, time__volume_correction=False, time__t_end=5.0)
    assert "volume changed" in same_instability(sc, tmp_path, monkeypatch)


def test_abm4s_oscillation_guard_stops_both_loops_alike(tmp_path, monkeypatch):
    # past ABM4's shear limit (dt_factor 0.5; 0.3 ran to t = 20 here, and at level 2 0.25
    # was stable and 0.3 not, benchmarks/abm4.py) its own oscillation guard trips at t = 9.5;
    # the compiled loop stops before that step and the Python step raises, with the same
    # error and last_good.npz (a larger step inverts a triangle first)
    sc = _scene(time__scheme="abm4", time__dt_factor=0.5, membrane__bending_modulus=0.0,
                time__t_end=12.0)
    assert "oscillation" in same_instability(sc, tmp_path, monkeypatch)


@pytest.mark.parametrize("dense,weights", [(400, 0), (0, 0)], ids=["dense-matrix", "plain-sum"])
def test_other_double_layers_and_resume_at_lambda_5(dense, weights, tmp_path, monkeypatch):
    # lambda 5 with the other double-layer forms (the default, pair weights, is in the test
    # above): the dense matrix, or the plain matrix-free sum; resumed half way: the
    # warm start (three solutions and their times) goes through the checkpoint, so the
    # resumed compiled run, and the Python loop resuming it, equal the uninterrupted one
    from capsule_fem.stokes.solver import StokesSolver
    monkeypatch.setattr(StokesSolver.__init__, "__kwdefaults__",
                        {**StokesSolver.__init__.__kwdefaults__, "dense_max_nodes": dense,
                         "pair_weights_max_nodes": weights})
    sc = _scene(flow__viscosity_ratio=5.0)
    solver = build_model(sc).solver
    assert solver.dense == (dense > 0) and not solver.pair_weights
    run_in_loop(sc, tmp_path / "python", "python", monkeypatch)
    run_in_loop(sc, tmp_path / "full", "compiled", monkeypatch)
    _same_run(tmp_path / "full", tmp_path / "python")
    run_in_loop(_scene(flow__viscosity_ratio=5.0, time__t_end=0.3), tmp_path / "resumed", "compiled", monkeypatch)
    run_in_loop(sc, tmp_path / "resumed", "compiled", monkeypatch, resume=True)
    _same_run(tmp_path / "full", tmp_path / "resumed")
    run_in_loop(_scene(flow__viscosity_ratio=5.0, time__t_end=0.3), tmp_path / "mixed", "compiled", monkeypatch)
    run_in_loop(sc, tmp_path / "mixed", "python", monkeypatch, resume=True)
    _same_run(tmp_path / "full", tmp_path / "mixed")


def test_gmres_at_max_iterations_is_repeated_in_python(tmp_path, monkeypatch):
    # a GMRES solve that stops at max_iterations: the compiled loop hands the step to Python,
    # which warns (RuntimeWarning, as the Python loop does) and takes it; results unchanged
    from capsule_fem.stokes.solver import StokesSolver
    monkeypatch.setattr(StokesSolver.__init__, "__kwdefaults__",
                        {**StokesSolver.__init__.__kwdefaults__, "max_iterations": 2})
    sc = _scene(flow__viscosity_ratio=5.0, time__t_end=0.1)
    with pytest.warns(RuntimeWarning, match="GMRES stopped"):
        run_in_loop(sc, tmp_path / "c", "compiled", monkeypatch)
    with pytest.warns(RuntimeWarning, match="GMRES stopped"):
        run_in_loop(sc, tmp_path / "p", "python", monkeypatch)
    _same_run(tmp_path / "c", tmp_path / "p")


@pytest.mark.parametrize("over,why", [
    ({"membrane__law": "tension", "membrane__bending_modulus": 0.0}, "drop"),
    ({"time__scheme": "rk2"}, "scheme"),
    ({"flow__viscosity_ratio": 5.0, "flow__formulation": "single-layer-density"}, "Stokes solver"),
])
def test_fallback_rule(over, why, monkeypatch):
    sc = _scene(**over)
    model = build_model(sc)
    assert why in unsupported(sc, model)
    guards = Guards(model.triangles, 1.0, 1.0)
    assert CompiledLoop.build(sc, model, guards, "auto") is None
    with pytest.raises(ValueError, match="does not cover"):
        CompiledLoop.build(sc, model, guards, "compiled")


def test_supported_scene_and_the_opt_out(monkeypatch):
    sc = _scene()
    model = build_model(sc)
    guards = Guards(model.triangles, 1.0, 1.0)
    assert unsupported(sc, model) is None
    monkeypatch.delenv(LOOP_ENV, raising=False)
    assert loop_choice() == "auto"
    assert isinstance(CompiledLoop.build(sc, model, guards), CompiledLoop)
    monkeypatch.setenv(LOOP_ENV, "python")
    assert CompiledLoop.build(sc, model, guards) is None
    monkeypatch.setenv(LOOP_ENV, "bogus")
    with pytest.raises(ValueError, match=LOOP_ENV):
        CompiledLoop.build(sc, model, guards)


def test_environment_opt_out_runs_the_python_loop(tmp_path, monkeypatch):
    monkeypatch.setenv(LOOP_ENV, "python")
    monkeypatch.setattr(Segment, "loop", None)
    seen = []
    orig = Segment._step

    def spy(self):
        seen.append(self.compiled)
        return orig(self)
    monkeypatch.setattr(Segment, "_step", spy)
    run(_scene(time__t_end=0.05), tmp_path, quiet=True)
    assert seen and all(c is None for c in seen)


_FRESH = """
import numpy as np
from capsule_fem.model.fast_step import CompiledLoop
from capsule_fem.model.model import build_model
from capsule_fem.model.scene import parse_scene
from capsule_fem.stepping.guards import Guards
from capsule_fem.stepping.integrators import make_integrator
sc = parse_scene({"capsule": {"shape": "prolate", "aspect_ratio": 2.0, "mesh_level": 1},
                  "membrane": {"law": "skalak", "bending_modulus": 0.02},
                  "time": {"t_end": 0.01, "volume_correction": True}})
model = build_model(sc)
loop = CompiledLoop.build(sc, model, Guards(model.triangles, 1.0, 1.0, 1e9, 1e9), "compiled")
x, t, steps, h, lands, guard = loop.advance(model.initial_state(), 0.0, 0.01, 0.01, 5,
                                            make_integrator("ab2"))
assert steps == 5 and np.isfinite(x).all() and not guard
print("ok")
"""


def test_first_call_in_a_fresh_process(tmp_path):
    # the compiled loop as the process's first parallel code, compiled and then loaded from
    # Numba's cache: the thread pool must be started first (a cached copy segfaulted before)
    import subprocess
    import sys
    for _ in range(2):
        r = subprocess.run([sys.executable, "-c", _FRESH], capture_output=True, text=True, timeout=600,
                           check=False)
        assert r.returncode == 0 and r.stdout.strip() == "ok", r.stderr[-2000:]


def test_the_step_after_a_record_takes_the_observed_velocity(tmp_path, monkeypatch):
    # the diagnostics solve for the state they record (Model.observe); the compiled loop's
    # first step after a record takes that velocity instead of solving again.  The bits stay
    # those of the Python loop (test_compiled_loop_equals_python_loop_bitwise, lambda = 5 and
    # 1, records every 0.05); here: every record but the last (t_end) is followed by a step
    # that took it
    given = []
    advance = CompiledLoop.advance

    def spy(self, state, t, t_event, t_stop, max_steps, integrator, v_first=None, **kw):
        given.append(v_first is not None)
        return advance(self, state, t, t_event, t_stop, max_steps, integrator, v_first, **kw)

    monkeypatch.setattr(CompiledLoop, "advance", spy)
    for lam in (1.0, 5.0):
        given.clear()
        out = tmp_path / f"lam{lam}"
        run_in_loop(_scene(flow__viscosity_ratio=lam), out, "compiled", monkeypatch)
        records = len(read_diagnostics(out / "diagnostics.h5")["t"])
        assert sum(given) == records - 1 and records == 13


def test_observed_velocity_and_its_undo():
    sc = _scene(flow__viscosity_ratio=5.0)
    m = build_model(sc)
    x = m.initial_state()
    assert m.observed_state_velocity(x, 0.0) is None          # nothing observed yet
    before = m.solver_state()
    f, u = m.observe(m.nodes(x), 0.0)
    v, undo = m.observed_state_velocity(x, 0.0)
    assert np.array_equal(v, m._remove_volume_flux(m.nodes(x), u))    # volume correction on
    after = m.solver_state()
    assert after is not None and (before is None or not np.array_equal(before, after))
    undo()
    # the observation and the warm start are back: the next solve is the observed one
    assert (m.solver_state() is None) == (before is None)
    v2, _ = m.observed_state_velocity(x, 0.0)
    assert np.array_equal(v2, v) and np.array_equal(m.solver_state(), after)
    assert m.observed_state_velocity(x, 0.1) is None           # another time: no
