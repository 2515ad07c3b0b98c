"""Crash safety (issue 9, item 4): SIGKILL at random moments, failed writes, the run lock.

* ``kill -9`` of a ``capsule-fem run`` subprocess at a random moment (uniform over
  the run's wall time, start-up included) or while a checkpoint is being written (the
  test hook ``CAPSULE_FEM_CHECKPOINT_PAUSE_S`` of checkpoint.py holds the written
  temporary file for a while before its rename; the kill lands in that window), then
  ``capsule-fem run --resume``: the resume must succeed, the diagnostics hold every
  record time exactly once (no gap, no duplicate), and every diagnostics value, the
  VTK series' times and the final positions equal an uninterrupted run to 1e-12.
  Tolerance: the resumed run repeats the uninterrupted run's operations on the same
  float64 numbers (runner.py docstring), so 1e-12 (asked by issue 4) is round-off
  headroom.  Some trials kill the resuming process too.  The default suite runs 5
  trials; ``-m slow`` runs 24 more.
* A full disk (``OSError(ENOSPC)`` injected into the checkpoint and the diagnostics
  writers mid-run) and an unwritable directory (``EROFS``/``EACCES`` injected: the
  tests run as root, where chmod does not stop writes) give exit code 2, one line
  naming the directory and the cause, and leave complete files that ``--resume``
  continues from to the uninterrupted result.
* Two runs on one directory: the second refuses with "DIR is in use by another run
  (pid N)", exit 2, whatever its options; the lock goes with the holder's death.
"""
import errno
import fnmatch
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from capsule_fem.rundir.atomic import TEMPORARY_GLOB
from capsule_fem.rundir.checkpoint import PAUSE_ENV, load_checkpoint
from capsule_fem.cli.main import main
from capsule_fem.rundir.diagnostics import read_diagnostics
from capsule_fem.rundir.vtk import read_series

# prolate AR 1.5, level 1 (42 nodes), no bending: ~80 steps, a few seconds per run
SCENE = """
[capsule]
shape = "prolate"
aspect_ratio = 1.5
mesh_level = 1
orientation_deg = [90.0, 30.0]
[membrane]
bending_modulus = 0.0
[time]
t_end = 0.3
dt_factor = 0.04
[output]
diagnostics_every = 0.02
vtk_every = 0.1
checkpoint_every = 0.04
"""
DIAG_EVERY, T_END = 0.02, 0.3
TOL = 1e-12  # see the module docstring


def _console():
    exe = Path(sys.executable).with_name("capsule-fem")
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "capsule_fem"]


@pytest.fixture(scope="module")
def scene_file(tmp_path_factory):
    p = tmp_path_factory.mktemp("scene") / "crash.toml"
    p.write_text(SCENE)
    return p


@pytest.fixture(scope="module")
def reference(scene_file, tmp_path_factory):
    """The uninterrupted run (in process) and the wall time of a subprocess run."""
    out = tmp_path_factory.mktemp("ref") / "run"
    assert main(["run", str(scene_file), "--out", str(out), "--quiet"]) == 0
    t0 = time.perf_counter()
    sub = tmp_path_factory.mktemp("ref_sub") / "run"
    r = subprocess.run(_console() + ["run", str(scene_file), "--out", str(sub), "--quiet"],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    wall = time.perf_counter() - t0
    return {"dir": out, "diag": read_diagnostics(out / "diagnostics.h5"),
            "state": load_checkpoint(out / "checkpoint.npz")["state"],
            "vtk": [t for t, _ in read_series(out / "vtk" / "capsule.pvd")], "wall": wall}


def _assert_equals_reference(out: Path, ref: dict):
    d = read_diagnostics(out / "diagnostics.h5")
    t = d["t"]
    n = int(round(T_END / DIAG_EVERY)) + 1
    # every record time k * 0.02 exactly once: no gap, no duplicate (grid: round-off only)
    assert len(t) == n and np.allclose(t, DIAG_EVERY * np.arange(n), rtol=0, atol=TOL), t
    for key, a in ref["diag"].items():
        assert np.allclose(d[key], a, rtol=TOL, atol=TOL, equal_nan=True), key
    assert np.allclose(load_checkpoint(out / "checkpoint.npz")["state"], ref["state"], rtol=TOL, atol=TOL)
    assert [t for t, _ in read_series(out / "vtk" / "capsule.pvd")] == pytest.approx(ref["vtk"], abs=TOL)
    assert (out / "summary.json").is_file()
    # no temporary file of an interrupted writer survives the resume
    assert not [p for p in out.rglob(".*") if p.name != ".lock"], list(out.rglob(".*"))


def _kill_trial(scene_file, ref, out: Path, rng, mode: str) -> str:
    """Start a run, SIGKILL it (mode "random" | "checkpoint"), maybe kill a resume too,
    then resume to the end in process.  Returns a one-line outcome."""
    env = dict(os.environ)
    env[PAUSE_ENV] = "0.15" if mode == "checkpoint" else "0.02"
    notes = []
    for attempt in range(2 if rng.random() < 0.4 else 1):
        resume = ["--resume"] if attempt > 0 else []
        proc = subprocess.Popen(_console() + ["run", str(scene_file), "--out", str(out), "--quiet"] + resume,
                                env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        try:
            if mode == "checkpoint":
                # wait for a checkpoint's temporary file (written, not yet renamed), then kill
                k_target = int(rng.integers(1, 7))   # the k-th checkpoint write we see
                seen, deadline, was = 0, time.time() + 300, False
                while time.time() < deadline and proc.poll() is None:
                    now = bool(list(out.glob(".checkpoint.npz.tmp-*")))
                    if now and not was:
                        seen += 1
                        if seen >= k_target:
                            break
                    was = now
                    time.sleep(0.005)
                in_write = bool(list(out.glob(".checkpoint.npz.tmp-*")))
                proc.send_signal(signal.SIGKILL)
                notes.append(f"kill during checkpoint write #{seen} (temporary present: {in_write})")
            else:
                delay = float(rng.uniform(0.0, 0.85 * ref["wall"]))
                try:
                    proc.wait(timeout=delay)
                    notes.append(f"finished before the kill at {delay:.2f} s")
                except subprocess.TimeoutExpired:
                    proc.send_signal(signal.SIGKILL)
                    notes.append(f"kill at {delay:.2f} s")
            proc.wait(timeout=60)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
        ck = out / "checkpoint.npz"
        notes[-1] += f", checkpoint t = {load_checkpoint(ck)['t']:.2f}" if ck.is_file() else ", no checkpoint"
    if (out / "scene.toml").is_file():
        rc = main(["run", str(scene_file), "--out", str(out), "--quiet", "--resume"])
    else:
        # killed during start-up, before the run wrote anything (at most an empty directory,
        # its lock, and the temporary of the scene.toml write it was killed in, which the
        # next run removes): nothing to resume, a plain run starts it
        left = {p.name for p in out.iterdir()} if out.exists() else set()
        assert all(n == ".lock" or fnmatch.fnmatch(n, TEMPORARY_GLOB) for n in left), left
        notes.append("nothing written yet: started without --resume")
        rc = main(["run", str(scene_file), "--out", str(out), "--quiet"])
    assert rc == 0, notes
    _assert_equals_reference(out, ref)
    return "; ".join(notes) + " -> resumed, equal"


def _trials(scene_file, ref, tmp_path, n, seed):
    rng = np.random.default_rng(seed)
    outcomes = []
    for i in range(n):
        mode = "checkpoint" if i % 2 else "random"
        outcomes.append(f"trial {i} ({mode}): " + _kill_trial(scene_file, ref, tmp_path / f"t{i}", rng, mode))
    print("\n".join(outcomes))   # the record of what was killed where (pytest -s shows it)
    return outcomes


def test_sigkill_then_resume_equals_uninterrupted(scene_file, reference, tmp_path):
    assert len(_trials(scene_file, reference, tmp_path, 5, seed=20261212)) == 5


@pytest.mark.slow
def test_sigkill_then_resume_many_trials(scene_file, reference, tmp_path):
    assert len(_trials(scene_file, reference, tmp_path, 24, seed=4)) == 24


# ------------------------------------------------------------------ failed writes
def _enospc():
    return OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))


def test_full_disk_during_checkpoint(scene_file, reference, tmp_path, capsys, monkeypatch):
    out = tmp_path / "run"
    real = np.savez
    calls = {"n": 0}

    def savez(fh, **arrays):  # the third checkpoint write hits a full disk half-way
        calls["n"] += 1
        if calls["n"] == 3:
            fh.write(b"PK\x03\x04 partial")
            raise _enospc()
        return real(fh, **arrays)

    monkeypatch.setattr(np, "savez", savez)
    assert main(["run", str(scene_file), "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "No space left on device" in err and str(out) in err, err
    assert "checkpoint.npz" in err and "--resume" in err, err
    # the previous checkpoint is intact, no partial file, no summary
    assert load_checkpoint(out / "checkpoint.npz")["t"] == pytest.approx(0.04, abs=TOL)
    assert not list(out.glob(".checkpoint*")) and not (out / "summary.json").exists()
    read_diagnostics(out / "diagnostics.h5")
    monkeypatch.setattr(np, "savez", real)
    assert main(["run", str(scene_file), "--out", str(out), "--quiet", "--resume"]) == 0
    _assert_equals_reference(out, reference)


def test_full_disk_during_diagnostics(scene_file, reference, tmp_path, capsys, monkeypatch):
    from capsule_fem.rundir import diagnostics as io
    out = tmp_path / "run"
    real = io.DiagnosticsFile.append
    calls = {"n": 0}

    def append(self, record):
        calls["n"] += 1
        if calls["n"] == 7:
            raise _enospc()
        return real(self, record)

    monkeypatch.setattr(io.DiagnosticsFile, "append", append)
    assert main(["run", str(scene_file), "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "No space left on device" in err and str(out) in err, err
    d = read_diagnostics(out / "diagnostics.h5")          # complete rows, readable
    assert np.allclose(d["t"], DIAG_EVERY * np.arange(6), atol=TOL)
    assert load_checkpoint(out / "checkpoint.npz")["t"] == pytest.approx(0.08, abs=TOL)
    monkeypatch.setattr(io.DiagnosticsFile, "append", real)
    assert main(["run", str(scene_file), "--out", str(out), "--quiet", "--resume"]) == 0
    _assert_equals_reference(out, reference)


def test_unwritable_output_directory(scene_file, tmp_path, capsys, monkeypatch):
    # a read-only file system: creating the directory fails -> nothing is written
    out = tmp_path / "ro" / "run"
    real_mkdir = Path.mkdir

    def mkdir(self, *a, **k):
        if str(self).startswith(str(tmp_path / "ro")):
            raise OSError(errno.EROFS, os.strerror(errno.EROFS), str(self))
        return real_mkdir(self, *a, **k)

    monkeypatch.setattr(Path, "mkdir", mkdir)
    assert main(["run", str(scene_file), "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Read-only file system" in err and str(out) in err, err
    assert not (tmp_path / "ro").exists()
    monkeypatch.setattr(Path, "mkdir", real_mkdir)
    # an existing directory where files cannot be created (permission denied)
    out2 = tmp_path / "locked_down"
    out2.mkdir()
    real_open = os.open

    def os_open(path, flags, *a, **k):
        if str(path).startswith(str(out2)) and flags & os.O_CREAT:
            raise PermissionError(errno.EACCES, os.strerror(errno.EACCES), str(path))
        return real_open(path, flags, *a, **k)

    monkeypatch.setattr(os, "open", os_open)
    assert main(["run", str(scene_file), "--out", str(out2), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Permission denied" in err and str(out2) in err, err
    assert list(out2.iterdir()) == []


# ------------------------------------------------------------------ the lock
def test_second_run_on_the_same_directory_is_refused(scene_file, tmp_path, capsys):
    out = tmp_path / "busy"
    env = dict(os.environ)
    env[PAUSE_ENV] = "0.05"
    proc = subprocess.Popen(_console() + ["run", str(scene_file), "--out", str(out), "--quiet",
                                          "--set", "time.t_end=100.0"],
                            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        deadline = time.time() + 120
        while time.time() < deadline and not (out / "checkpoint.npz").is_file():
            assert proc.poll() is None, proc.stderr.read()
            time.sleep(0.05)
        assert (out / "checkpoint.npz").is_file()
        assert (out / ".lock").read_text().strip() == str(proc.pid)
        scene_before = (out / "scene.toml").read_bytes()
        for extra in ([], ["--resume"], ["--force"]):
            rc = main(["run", str(scene_file), "--out", str(out), "--quiet", "--set", "time.t_end=100.0"]
                      + extra)
            err = capsys.readouterr().err
            assert rc == 2 and err.count("\n") == 1, err
            assert f"{out} is in use by another run (pid {proc.pid})" in err, err
        # --force did not delete the running run's files
        assert (out / "scene.toml").read_bytes() == scene_before and (out / "diagnostics.h5").is_file()
        assert proc.poll() is None
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=60)
    # the lock died with its holder: the same directory resumes at once
    rc = main(["run", str(scene_file), "--out", str(out), "--quiet", "--resume",
               "--set", f"time.t_end={load_checkpoint(out / 'checkpoint.npz')['t'] + 0.04:.6g}"])
    assert rc == 0, capsys.readouterr().err
    assert (out / ".lock").read_text().strip() == str(os.getpid())


def test_lock_is_released_after_a_run_in_process(scene_file, tmp_path):
    # a finished (or failed) run releases the lock: two runs in a row in one process
    from capsule_fem.run.runner import Run
    from capsule_fem.model.scene import load_scene
    sc = load_scene(scene_file, ["time.t_end=0.02"])
    Run(sc, tmp_path / "r", quiet=True).execute()
    Run(load_scene(scene_file, ["time.t_end=0.04"]), tmp_path / "r", resume=True, quiet=True).execute()
    d = read_diagnostics(tmp_path / "r" / "diagnostics.h5")
    assert np.allclose(d["t"], [0.0, 0.02, 0.04], atol=TOL)
