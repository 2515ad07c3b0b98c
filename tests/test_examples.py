"""The examples under examples/ run as shipped, so they cannot go stale.

* ``examples/demo.py`` (``make demo``) runs end to end at a small size (t_end 0.5, 162
  nodes: ~10 s) and writes everything its docstring promises;
* every scene file parses with the scene loader: the top-level scenes here, the paper's
  scenes in test_paper_examples.py (which also checks them against the paper's case list);
* every sweep file (examples/sweeps/, examples/paper/sweep_*.toml) loads with the sweep
  loader and each planned run's scene is valid;
* the paper scripts (run_set.py, report.py, compare_levels.py) and demo.py answer
  ``--help``: they import and parse their command line;
* examples/tutorial.py is run by test_tutorial.py (which also checks its generated page).

The tolerances here are exact: a file exists, a loader accepts a file, an exit code is 0.
"""
import subprocess
import sys

import pytest

import capsule_fem
from capsule_fem.model.scene import Scene, parse_scene
from capsule_fem.pictures.render import check_renderer
from capsule_fem.rundir.vtk import read_series

from helpers.examples import EXAMPLES, PAPER, ROOT

SCENES = sorted(EXAMPLES.glob("*.toml"))
PAPER_SCENES = sorted(p for p in PAPER.glob("*.toml") if not p.stem.startswith("sweep_"))
SWEEPS = sorted(EXAMPLES.glob("sweeps/*.toml")) + sorted(PAPER.glob("sweep_*.toml"))
SCRIPTS = [EXAMPLES / "demo.py", PAPER / "run_set.py", PAPER / "report.py", PAPER / "compare_levels.py",
           PAPER / "hypotheses.py"]
RUN_ELSEWHERE = {EXAMPLES / "tutorial.py": "test_tutorial.py"}


def _rel(p):
    return str(p.relative_to(ROOT))


def test_every_example_file_is_checked_somewhere():
    # a new .toml or script under examples/ must land in one of the lists of this file (or
    # the paper scenes of test_paper_examples.py, RUN_ELSEWHERE), so that it is executed or parsed
    tomls = set(EXAMPLES.rglob("*.toml"))
    assert tomls == set(SCENES) | set(PAPER_SCENES) | set(SWEEPS), sorted(map(_rel, tomls))
    assert set(EXAMPLES.rglob("*.py")) == set(SCRIPTS) | set(RUN_ELSEWHERE), sorted(map(_rel, EXAMPLES.rglob("*.py")))
    for script, test in RUN_ELSEWHERE.items():
        assert script.name in (ROOT / "tests" / test).read_text(), (script, test)
    assert SCENES and PAPER_SCENES and SWEEPS


@pytest.mark.parametrize("path", SCENES, ids=_rel)
def test_example_scene_parses(path):
    scene = capsule_fem.load_scene(path)
    assert isinstance(scene, Scene)
    assert scene.time.t_end > 0


@pytest.mark.parametrize("path", SWEEPS, ids=_rel)
def test_example_sweep_loads_and_every_run_is_a_valid_scene(path):
    sweep = capsule_fem.load_sweep(path)
    assert sweep.runs and sweep.axes, path
    for run_id, run in sweep.runs.items():
        assert isinstance(parse_scene(run.scene, source=f"{path.name}:{run_id}"), Scene)
        assert run.predecessor is None or run.predecessor in sweep.runs, run_id


@pytest.mark.parametrize("script", SCRIPTS, ids=_rel)
def test_example_script_answers_help(script):
    res = subprocess.run([sys.executable, str(script), "--help"], capture_output=True, text=True,
                         cwd=ROOT, timeout=120)
    assert res.returncode == 0, res.stderr
    assert res.stdout.startswith(f"usage: {script.name}"), res.stdout


def test_demo_writes_the_run_the_plots_and_the_pictures(tmp_path):
    # examples/demo.py's docstring lists its outputs; t_end 0.5 (two VTK frames, 0 and 0.5)
    out = tmp_path / "demo"
    res = subprocess.run([sys.executable, str(EXAMPLES / "demo.py"), "--out", str(out), "--t-end", "0.5"],
                         capture_output=True, text=True, cwd=ROOT, timeout=600)
    log = f"stdout:\n{res.stdout}\nstderr:\n{res.stderr}"
    # the run and the plots (matplotlib) need no renderer
    assert (out / "vtk" / "capsule.pvd").is_file(), log
    assert [t for t, _ in read_series(out / "vtk" / "capsule.pvd")] == [0.0, 0.5], log
    assert (out / "vtk" / "markers.pvd").is_file(), log
    for name in ("theta", "phi", "deformation", "stress"):
        assert (out / "plots" / f"{name}.png").stat().st_size > 0, (name, log)
    ok, why = check_renderer()
    if not ok:
        # the demo's documented behaviour without a renderer: exit code 1, the reason said
        assert res.returncode == 1 and "no PNG pictures" in res.stderr, log
        pytest.skip(f"no off-screen renderer, so snapshot.png and sequence.png are not made "
                    f"(test_render.py fails on this): {why}")
    assert res.returncode == 0, log
    for name in ("snapshot.png", "sequence.png"):
        assert (out / name).stat().st_size > 0, (name, log)
