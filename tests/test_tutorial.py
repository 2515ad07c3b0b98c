"""The tutorial (examples/tutorial.py) runs, and the documentation shows the tutorial as it is.

Behaviour only: the script runs to its end at a small size and writes its pictures
(the snapshot only where an off-screen renderer exists: skipped loudly otherwise), and
docs/guide/tutorial.md carries exactly the tutorial's code cells (regenerate it with
``python scripts/tutorial_page.py`` after editing the tutorial).
"""
from __future__ import annotations

import importlib.util
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
TUTORIAL = ROOT / "examples" / "tutorial.py"
PAGE = ROOT / "docs" / "guide" / "tutorial.md"


def _page_module():
    spec = importlib.util.spec_from_file_location("tutorial_page", ROOT / "scripts" / "tutorial_page.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_tutorial_runs_at_a_small_size(tmp_path):
    env = {**os.environ, "TUTORIAL_T_END": "0.3", "TUTORIAL_OUT": str(tmp_path / "tut"),
           "MPLBACKEND": "Agg"}
    proc = subprocess.run([sys.executable, str(TUTORIAL)], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    out = tmp_path / "tut"
    for name in ("diagnostics.h5", "summary.json", "vtk/capsule.pvd", "tutorial_theta.png"):
        assert (out / name).is_file(), name
    assert "frames; the last" in proc.stdout
    from capsule_fem.pictures.render import check_renderer
    ok, why = check_renderer()
    if not ok:
        pytest.skip(f"SNAPSHOT NOT CHECKED: no off-screen renderer here ({why})")
    assert (out / "tutorial_snapshot.png").stat().st_size > 1000


def test_the_docs_page_shows_the_tutorial_as_it_is():
    code = [body for kind, body in _page_module().cells(TUTORIAL.read_text()) if kind == "code"]
    shown = re.findall(r"```python\n(.*?)\n```", PAGE.read_text(), flags=re.S)
    assert shown == code, "docs/guide/tutorial.md is stale: run python scripts/tutorial_page.py"
    for pic in re.findall(r"\]\((\.\./images/tutorial/[^)]+)\)", PAGE.read_text()):
        assert (PAGE.parent / pic).resolve().is_file(), pic
