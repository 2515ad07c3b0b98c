"""The run directory's owner (capsule_fem.rundir): one precedence for a run's parameters,
one atomic-write scheme, stale temporaries, the directory lock.

Behaviours asserted, not numbers: these follow from the contracts in the module docstrings
(rundir.parameters: scene.toml first; rundir.atomic: old file or new file, never half).
"""
from __future__ import annotations

import builtins
import json
import os
import subprocess
import sys

import pytest

from capsule_fem.rundir import atomic, parameters
from capsule_fem.rundir.lock import DirectoryInUse, DirectoryLock
from capsule_fem.rundir.names import RUN_FILES, SCENE, SUMMARY

SCENE_TEXT = '[flow]\ncapillary_number = 0.2\n[time]\nt_end = 20.0\n'


def test_parameters_prefer_scene_toml(tmp_path):
    (tmp_path / SCENE).write_text(SCENE_TEXT)
    # summary.json of an earlier segment (before a resume raised t_end)
    (tmp_path / SUMMARY).write_text(json.dumps({"parameters": {"time": {"t_end": 10.0}}}))
    assert parameters.read_parameters(tmp_path)["time"]["t_end"] == 20.0


def test_parameters_fall_back_to_summary(tmp_path):
    (tmp_path / SUMMARY).write_text(json.dumps({"parameters": {"time": {"t_end": 10.0}}}))
    assert parameters.read_parameters(tmp_path)["time"]["t_end"] == 10.0
    (tmp_path / SCENE).write_text("this is [not toml")     # unreadable: the fallback again
    assert parameters.read_parameters(tmp_path)["time"]["t_end"] == 10.0


def test_parameters_none_without_either_file(tmp_path):
    assert parameters.read_parameters(tmp_path) is None
    (tmp_path / SUMMARY).write_text("[1, 2]")               # JSON, but no parameters
    assert parameters.read_parameters(tmp_path) is None


def test_python_310_path_reads_toml_with_tomli(tmp_path, monkeypatch):
    """On Python 3.10 there is no tomllib: the tomli backport must be used (it once was
    imported bare inside an ``except``, and analyze crashed without summary.json)."""
    pytest.importorskip("tomli", reason="TOMLI NOT INSTALLED: the 3.10 branch is not tested "
                                        "(pip install tomli; it is in the test extra)")
    real_import = builtins.__import__
    used = []

    def no_tomllib(name, *args, **kwargs):
        if name == "tomllib":
            raise ModuleNotFoundError("No module named 'tomllib'")
        if name == "tomli":
            used.append(name)
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_tomllib)
    monkeypatch.delitem(sys.modules, "tomllib", raising=False)
    (tmp_path / SCENE).write_text(SCENE_TEXT)
    assert parameters.read_parameters(tmp_path)["flow"]["capillary_number"] == 0.2
    assert used == ["tomli"]


def test_atomic_write_keeps_the_old_file_on_failure(tmp_path):
    p = tmp_path / "x.json"
    atomic.write_json_atomic(p, {"a": 1})
    with pytest.raises(RuntimeError):
        with atomic.atomic_file(p, "w") as fh:
            fh.write('{"a": 2')                 # half written, then the writer dies
            raise RuntimeError("killed")
    assert json.loads(p.read_text()) == {"a": 1}
    assert not list(tmp_path.glob(atomic.TEMPORARY_GLOB))


def test_temporaries_keep_the_extension_and_are_found_by_one_pattern(tmp_path):
    for name in ("checkpoint.npz", "diagnostics.h5", "summary.json", "vtk/capsule_000001.vtp"):
        tmp = atomic.temporary_path(tmp_path / name)
        assert tmp.suffix == (tmp_path / name).suffix and tmp.name.startswith(".")
        tmp.parent.mkdir(exist_ok=True)
        tmp.write_text("partial")
    legacy = tmp_path / "vtk" / ".tmp_capsule_000002.vtp"     # a 0.1 writer's temporary
    legacy.write_text("partial")
    keep = tmp_path / "vtk" / "capsule_000001.vtp"
    keep.write_text("frame")
    removed = atomic.remove_stale_temporaries(tmp_path)
    assert len(removed) == 5
    assert keep.exists() and not legacy.exists()


def test_lock_refuses_a_second_holder_and_names_its_pid(tmp_path):
    code = ("import sys, time; from capsule_fem.rundir.lock import DirectoryLock; "
            "l = DirectoryLock(sys.argv[1]); l.acquire(); l.write_pid(); print('held', flush=True); "
            "time.sleep(30)")
    proc = subprocess.Popen([sys.executable, "-c", code, str(tmp_path)], stdout=subprocess.PIPE)
    try:
        assert proc.stdout.readline().strip() == b"held"
        with pytest.raises(DirectoryInUse, match=f"pid {proc.pid}"):
            DirectoryLock(tmp_path).acquire()
    finally:
        proc.kill()
        proc.wait()
    lock = DirectoryLock(tmp_path)       # the OS dropped the dead holder's lock
    lock.acquire()
    assert lock.held
    lock.release()


def test_check_only_lock_writes_nothing(tmp_path):
    DirectoryLock(tmp_path).acquire(create=False)
    assert os.listdir(tmp_path) == []


def test_run_files_are_what_the_runner_clears():
    from capsule_fem.run import runner
    assert runner.RUN_FILES is RUN_FILES
