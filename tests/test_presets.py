"""Accuracy presets: the top-level scene key ``accuracy = "draft" | "paper" | "converged"``.

The expected values below are the documented ones (docs/reports/performance.md, sections 7,
14 and 18, docs/guide/speed-and-accuracy.md and the docstring of
``capsule_fem.model.scene.presets``), written out here rather than read from the code's
tables, so a change of the code's table without the documentation fails here.  Every preset
is error-controlled: a mesh level and a ``time.tolerance`` per scheme, under the scheme's
stability caps, with the diagnostics records interpolated (``output.interpolate_diagnostics
= true``, performance report section 15) except where a scene turns the tolerance off.  A
scene that names no scheme gets the fastest one at its mesh level (abm4 up to level 2,
ros34pw2 from level 3);
one that asks for a fixed rule (tolerance 0) gets the one-evaluation ab2.
"""
from __future__ import annotations

import tomllib

import numpy as np
import pytest

from capsule_fem.cli.main import main
from capsule_fem.model.scene import (Scene,
    SceneError,
    apply_overrides,
    load_scene,
    parse_scene,
    scene_from_toml,
    scene_to_dict,
    scene_to_toml)

# documented preset values per scheme: (mesh_level, tolerance).  AB2 (second order) needs
# the tightest tolerance; AB3 (third order) reaches the same accuracy at a looser one
# (performance report section 14); ABM4 (fourth order: 1e-4 gives time errors 0.006-0.03x
# the fixed rule's on the speed-accuracy cases, section 18) at a looser one still
DOCUMENTED_AB2 = {"draft": (2, 1e-5), "paper": (2, 1e-6), "converged": (3, 1e-6)}
DOCUMENTED_AB3 = {"draft": (2, 1e-4), "paper": (2, 1e-5), "converged": (3, 1e-5)}
DOCUMENTED_ABM4 = {"draft": (2, 1e-3), "paper": (2, 1e-4), "converged": (3, 1e-5)}
DOCUMENTED_BY_SCHEME = {"ab2": DOCUMENTED_AB2, "ab3": DOCUMENTED_AB3, "abm4": DOCUMENTED_ABM4}
# the linearly implicit ones (performance report sections 19 and 20): ros2's estimate is of
# first order, ros34pw2's of second
DOCUMENTED_ROS2 = {"draft": (2, 3e-2), "paper": (2, 1e-2), "converged": (3, 3e-3)}
DOCUMENTED_ROS34PW2 = {"draft": (2, 1e-3), "paper": (2, 3e-4), "converged": (3, 1e-4)}
DOCUMENTED_BY_SCHEME.update(ros2=DOCUMENTED_ROS2, ros34pw2=DOCUMENTED_ROS34PW2)
# the scheme a preset runs at each mesh level when the scene names none: abm4 where it is the
# fastest at the preset's accuracy, ros34pw2 from 642 nodes (docs/guide/speed-and-accuracy.md,
# performance report section 20)
PICKED = {0: "abm4", 1: "abm4", 2: "abm4", 3: "ros34pw2", 4: "ros34pw2", 5: "ros34pw2"}
# a scene that names no scheme and no level: the preset's own level and the scheme picked there
DOCUMENTED = {name: DOCUMENTED_BY_SCHEME[PICKED[level]][name]
              for name, (level, _) in DOCUMENTED_ABM4.items()}
# (dt_factor, bending_dt_factor) under a tolerance at lambda = 1: AB2's (0.08, 0.4), abm4's
# 1.67 times those (docs/reports/stability.md section 7) and the implicit schemes' 1000 times,
# a safeguard only (docs/theory.md, "The linearly implicit step")
CAPS_AB2 = (0.08, 0.4)
CAPS_BY_SCHEME = {"abm4": (0.08 * 1.67, 0.4 * 1.67), "ros34pw2": (80.0, 400.0)}
CAPS = CAPS_BY_SCHEME["abm4"]


def _picked(name):
    return PICKED[DOCUMENTED_ABM4[name][0]]


@pytest.mark.parametrize("name", sorted(DOCUMENTED))
def test_preset_resolves_to_documented_values(name):
    s = parse_scene({"accuracy": name})
    level, tol = DOCUMENTED[name]
    assert s.accuracy == name
    assert s.time.scheme == _picked(name)
    assert (s.capsule.mesh_level, s.time.tolerance) == (level, tol)
    assert (s.time.dt_factor, s.time.bending_dt_factor) == pytest.approx(CAPS_BY_SCHEME[_picked(name)], rel=1e-12)
    assert s.output.interpolate_diagnostics is True
    # every other key keeps its default: the preset touches only what it documents
    d, base = scene_to_dict(s), scene_to_dict(Scene())
    changed = {(sec, k) for sec in d for k in d[sec] if d[sec][k] != base[sec].get(k)}
    assert changed <= {("capsule", "mesh_level"), ("time", "tolerance"), ("time", "dt_factor"),
                       ("time", "bending_dt_factor"), ("time", "scheme"),
                       ("output", "interpolate_diagnostics")}



@pytest.mark.parametrize("level", sorted(PICKED))
@pytest.mark.parametrize("name", sorted(DOCUMENTED))
def test_preset_picks_the_fastest_scheme_at_each_mesh_level(name, level):
    s = parse_scene({"accuracy": name, "capsule": {"mesh_level": level}})
    scheme = PICKED[level]
    assert (s.time.scheme, s.time.tolerance) == (scheme, DOCUMENTED_BY_SCHEME[scheme][name][1])


@pytest.mark.parametrize("name", sorted(DOCUMENTED))
def test_preset_fixed_rule_without_a_scheme_is_ab2(name):
    # tolerance 0 asks for the fixed rule dt = dt_factor Ca l_min; at a given step the
    # cheapest scheme is the one with one velocity evaluation a step, ab2
    s = parse_scene({"accuracy": name, "time": {"tolerance": 0.0, "dt_factor": 0.02}})
    assert (s.time.scheme, s.time.tolerance, s.time.dt_factor) == ("ab2", 0.0, 0.02)
    assert s.output.interpolate_diagnostics is False


@pytest.mark.parametrize("scheme,name", [(sc, n) for sc in sorted(DOCUMENTED_BY_SCHEME)
                                         for n in sorted(DOCUMENTED)])
def test_scheme_preset_resolves_to_its_documented_tolerance(scheme, name):
    level, tol = DOCUMENTED_BY_SCHEME[scheme][name]
    s = parse_scene({"accuracy": name, "time": {"scheme": scheme}})
    assert (s.time.scheme, s.capsule.mesh_level, s.time.tolerance) == (scheme, level, tol)
    # the caps are the scheme's own under a tolerance (AB2's times 6/11 or 1.67), as without a
    # preset
    plain = parse_scene({"time": {"scheme": scheme, "tolerance": tol}})
    assert (s.time.dt_factor, s.time.bending_dt_factor) == (plain.time.dt_factor, plain.time.bending_dt_factor)
    # nothing else moves: the scene equals the same keys written out without a preset
    written = parse_scene({"capsule": {"mesh_level": level},
                           "time": {"scheme": scheme, "tolerance": tol},
                           "output": {"interpolate_diagnostics": True}})
    assert scene_to_dict(s) == scene_to_dict(written)
    # an explicit tolerance still wins, and the resolved value is what the TOML keeps
    assert parse_scene({"accuracy": name, "time": {"scheme": scheme, "tolerance": 1e-6}}).time.tolerance == 1e-6
    assert tomllib.loads(scene_to_toml(s))["time"]["tolerance"] == tol


def test_paper_example_scenes_keep_the_papers_method_under_a_preset():
    # the paper's scenes name scheme = "ab2" (they reproduce its method): a preset given on
    # top keeps it, with AB2's own preset tolerance
    from pathlib import Path
    for p in sorted(Path("examples/paper").glob("*.toml"))[:3]:
        assert load_scene(p).time.scheme == "ab2"
        s = load_scene(p, overrides=['accuracy="paper"'])
        assert (s.time.scheme, s.time.tolerance) == ("ab2", DOCUMENTED_AB2["paper"][1])
        # the guide's one-line change to the fast way
        fast = load_scene(p, overrides=['accuracy="paper"', 'time.scheme="abm4"'])
        assert (fast.time.scheme, fast.time.tolerance) == ("abm4", DOCUMENTED_ABM4["paper"][1])


def test_scheme_chosen_by_set_picks_its_preset_tolerance(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text('accuracy = "paper"\n[time]\nt_end = 1.0\n')
    assert load_scene(p).time.tolerance == DOCUMENTED["paper"][1]
    assert load_scene(p, overrides=['time.scheme="ab2"']).time.tolerance == DOCUMENTED_AB2["paper"][1]
    assert load_scene(p, overrides=['time.scheme="ab3"']).time.tolerance == DOCUMENTED_AB3["paper"][1]
    assert load_scene(p, overrides=['time.scheme="abm4"']).time.tolerance == DOCUMENTED_ABM4["paper"][1]


def test_absent_preset_is_todays_behaviour():
    s = parse_scene({})
    assert s.accuracy is None
    assert s == Scene()
    assert scene_to_dict(s) == Scene().model_dump(mode="json")
    assert "accuracy" not in scene_to_toml(s)


def test_explicit_keys_override_the_preset(tmp_path):
    s = parse_scene({"accuracy": "converged", "time": {"dt_factor": 0.01}})
    assert (s.capsule.mesh_level, s.time.dt_factor, s.time.tolerance) == (3, 0.01, DOCUMENTED["converged"][1])
    s = parse_scene({"accuracy": "draft", "capsule": {"mesh_level": 3, "shape": "sphere"}})
    assert (s.capsule.mesh_level, s.time.tolerance, s.capsule.shape) == (3, 1e-3, "sphere")
    # tolerance 0 with an explicit dt_factor restores a fixed rule under a preset, which
    # then lands on its records (interpolation needs the controller's history)
    s = parse_scene({"accuracy": "paper", "time": {"tolerance": 0.0, "dt_factor": 0.02}})
    assert (s.time.tolerance, s.time.dt_factor) == (0.0, 0.02)
    assert s.output.interpolate_diagnostics is False
    # ... and a preset scene may keep the landing with an explicit false
    s = parse_scene({"accuracy": "paper", "output": {"interpolate_diagnostics": False}})
    assert (s.time.tolerance, s.output.interpolate_diagnostics) == (1e-4, False)
    # --set overrides win too, and --set may choose the preset itself
    p = tmp_path / "s.toml"
    p.write_text('accuracy = "draft"\n[time]\nt_end = 1.0\n')
    s = load_scene(p, overrides=["time.dt_factor=0.04"])
    assert (s.accuracy, s.capsule.mesh_level, s.time.dt_factor, s.time.t_end) == ("draft", 2, 0.04, 1.0)
    s = load_scene(p, overrides=["accuracy=converged"])
    assert (s.accuracy, s.capsule.mesh_level, s.time.tolerance) == ("converged", 3, DOCUMENTED["converged"][1])
    assert apply_overrides({}, ['accuracy="paper"']) == {"accuracy": "paper"}


@pytest.mark.parametrize("name", sorted(DOCUMENTED))
def test_toml_round_trip_keeps_preset_and_values(name):
    s = parse_scene({"accuracy": name, "flow": {"capillary_number": 0.3}})
    text = scene_to_toml(s)
    raw = tomllib.loads(text)
    # the preset is recorded, and so are the resolved values (a resume does not depend
    # on the preset table staying the same)
    assert raw["accuracy"] == name
    assert (raw["capsule"]["mesh_level"], raw["time"]["tolerance"]) == DOCUMENTED[name]
    assert (raw["time"]["dt_factor"], raw["time"]["bending_dt_factor"]) == pytest.approx(CAPS_BY_SCHEME[_picked(name)], rel=1e-12)
    assert raw["time"]["scheme"] == _picked(name)
    back = scene_from_toml(text)
    assert back == s and back.accuracy == name
    assert scene_to_toml(back) == text


@pytest.mark.parametrize("data", [{"accuracy": "fast"}, {"accuracy": 2}, {"accuracy": "Draft"},
                                  {"accuracy": {"level": 2}}, {"accuracy": ["draft"]}])
def test_bad_value_is_one_line_scene_error(data):
    with pytest.raises(SceneError) as exc:
        parse_scene(data, source="s.toml")
    msg = str(exc.value)
    assert "\n" not in msg
    assert msg.startswith("s.toml: accuracy:")
    for allowed in ('"draft"', '"paper"', '"converged"'):
        assert allowed in msg


def test_bad_value_through_cli_exits_2_with_one_line(tmp_path, capsys):
    p = tmp_path / "s.toml"
    p.write_text('accuracy = "fastest"\n')
    out = tmp_path / "run"
    assert main(["run", str(p), "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "accuracy" in err[0] and '"draft"' in err[0]
    assert not out.exists()


def test_draft_run_end_to_end_and_resume(tmp_path):
    """A short accuracy = "draft" run completes, records the preset and runs under its
    tolerance and caps, and a resume (longer t_end) of it is accepted and reproduces the scene."""
    from capsule_fem.mesh.topology import shortest_edge
    from capsule_fem.rundir.diagnostics import read_diagnostics
    from capsule_fem.model.model import reference_mesh
    from capsule_fem.run.runner import run

    text = ('accuracy = "draft"\n[capsule]\nshape = "sphere"\n[membrane]\nbending_modulus = 0.0\n'
            '[flow]\ncapillary_number = 0.1\n[time]\nt_end = 0.2\nvolume_correction = true\n'
            '[output]\ndiagnostics_every = 0.1\nvtk_every = 0.0\ncheckpoint_every = 0.1\n')
    p = tmp_path / "draft.toml"
    p.write_text(text)
    scene = load_scene(p)
    out = tmp_path / "run"
    summary = run(scene, out, quiet=True)
    assert summary["t_final"] == pytest.approx(0.2, abs=1e-12)
    written = scene_from_toml((out / "scene.toml").read_text())
    assert written == scene and written.accuracy == "draft"
    # under a tolerance the diagnostics' dt column records the stability cap at the state,
    # dt_factor Ca l_min with the preset's cap 0.08 (bending is off, so no bending cap);
    # tolerance: float64 round-off of one product
    ref = reference_mesh(scene.capsule)
    d = read_diagnostics(out / "diagnostics.h5")
    expected = CAPS[0] * 0.1 * shortest_edge(ref.points, ref.triangles)
    assert np.asarray(d["dt"])[0] == pytest.approx(expected, rel=1e-12)
    # the controller's step counts are in the summary (what set each step)
    assert sum(summary["step_limits"].values()) == summary["steps"]
    # the sphere stays a capsule: a small, finite deformation after 0.2 strain units
    # (D grows at 5 / (2 (2 lambda + 3)) = 0.5 per unit time initially, docs/theory.md "Reference values",
    # so D(0.2) < 0.1); a check that the preset's larger step gave a sane run
    D = np.asarray(d["taylor_deformation"])
    assert np.all(np.isfinite(D)) and 0.0 < D[-1] < 0.1
    # resume with a longer t_end (a resumable change) from the same file
    longer = load_scene(p, overrides=["time.t_end=0.3"])
    s2 = run(longer, out, resume=True, quiet=True)
    assert s2["t_final"] == pytest.approx(0.3, abs=1e-12)
    assert scene_from_toml((out / "scene.toml").read_text()).accuracy == "draft"


@pytest.mark.parametrize("over", [
    {"time": {"tolerance": 0.0, "dt_factor": 0.02}},          # the fixed rule under a preset
    {"output": {"interpolate_diagnostics": False}},           # landing under a preset
], ids=["tolerance-0", "landing"])
def test_resolved_text_keeps_keys_set_back_to_their_defaults(over):
    # a resolved scene leaves a key at its default out of the text (LEFT_OUT_AT_DEFAULT);
    # read back, the preset must not fill it in again (it did for tolerance 0 before 0.2)
    s = parse_scene({"accuracy": "paper", **over})
    back = scene_from_toml(scene_to_toml(s))
    assert back == s and back.accuracy == "paper"


def test_resume_of_a_landing_preset_run_names_the_interpolation(tmp_path):
    # a run directory made with a preset before the presets interpolated records holds the
    # text a preset scene with interpolate_diagnostics = false writes today: resuming it
    # from the preset alone must be refused by name, and --set ...=false continue it
    from capsule_fem.run.runner import RunError, run
    p = tmp_path / "s.toml"
    p.write_text('accuracy = "draft"\n[capsule]\nmesh_level = 1\n[time]\nt_end = 0.1\n'
                 '[output]\ndiagnostics_every = 0.05\nvtk_every = 0.0\ncheckpoint_every = 0.05\n')
    out = tmp_path / "run"
    run(load_scene(p, overrides=["output.interpolate_diagnostics=false"]), out, quiet=True)
    assert "interpolate_diagnostics" not in (out / "scene.toml").read_text()
    longer = ["time.t_end=0.2"]
    with pytest.raises(RunError, match=r"output\.interpolate_diagnostics \(checkpoint: False, now: True\)"):
        run(load_scene(p, overrides=longer), out, resume=True, quiet=True)
    s = run(load_scene(p, overrides=longer + ["output.interpolate_diagnostics=false"]), out,
            resume=True, quiet=True)
    assert s["t_final"] == pytest.approx(0.2, abs=1e-12)
