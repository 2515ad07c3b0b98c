"""Atomic checkpoints of a run: write to a temporary file, fsync, rename.

A checkpoint is a NumPy ``.npz`` archive (no pickles) holding

* ``state`` (n, 3): the integrated positions (nodes, then any separately tracked
  markers), bit-exact;
* the integrator history (``v_prev`` and ``dt_prev`` for AB2; absent for RK2 or
  before the first step);
* ``t``, ``dt`` (the last step), ``step``, ``wall_s`` (wall time so far);
* ``events``: the observers' next-event indices, so a resumed run lands on the
  same times;
* ``scene_toml``: the resolved scene, as text.

``os.replace`` is atomic on POSIX, so a reader (or a run killed by SIGKILL at any
moment) sees either the previous complete checkpoint or the new one, never a torn file.
A write that fails (full disk, I/O error) removes its temporary file and re-raises the
``OSError``; the previous checkpoint is untouched.  A run killed during a write leaves
a stale temporary beside it (the scheme of :mod:`capsule_fem.rundir.atomic`), which
:func:`~capsule_fem.rundir.atomic.remove_stale_temporaries` deletes.

Test hook: when the environment variable ``CAPSULE_FEM_CHECKPOINT_PAUSE_S`` holds a
number of seconds, :func:`save_checkpoint` sleeps that long between writing the
temporary file and renaming it, so a crash-safety test can kill a run in that window.
It is read on every call and has no effect when unset.
"""
from __future__ import annotations

import json
import os
import time
from pathlib import Path

import numpy as np

from .atomic import remove_stale_temporaries, temporary_path

__all__ = ["save_checkpoint", "load_checkpoint", "CheckpointError", "FORMAT_VERSION",
           "remove_stale_temporaries", "PAUSE_ENV"]

FORMAT_VERSION = 1
PAUSE_ENV = "CAPSULE_FEM_CHECKPOINT_PAUSE_S"


class CheckpointError(ValueError):
    """A checkpoint file is missing, unreadable or of an unknown format."""


def save_checkpoint(path, *, state, t, dt, step, scene_toml, history=None, events=None,
                    wall_s=0.0, extra=None, arrays=None) -> Path:
    """Write the checkpoint atomically to ``path``; returns the path.

    ``extra`` is a JSON-able dict; ``arrays`` a dict of further float arrays (e.g. the
    Stokes solver's warm start), stored bit-exactly and returned under ``"arrays"``.
    """
    path = Path(path)
    history = history or {}
    more = arrays or {}
    arrays = {
        "format_version": np.array(FORMAT_VERSION),
        "state": np.asarray(state, dtype=np.float64),
        "t": np.array(float(t)),
        "dt": np.array(float(dt)),
        "step": np.array(int(step)),
        "wall_s": np.array(float(wall_s)),
        "scene_toml": np.array(scene_toml),
        "events": np.array(json.dumps(events or {})),
        "extra": np.array(json.dumps(extra or {})),
        "has_history": np.array(bool(history)),
    }
    if history:
        arrays["v_prev"] = np.asarray(history["v_prev"], dtype=np.float64)
        arrays["dt_prev"] = np.array(float(history["dt_prev"]))
    for name, a in more.items():
        if a is not None:
            arrays[f"array_{name}"] = np.asarray(a, dtype=np.float64)
    tmp = temporary_path(path)
    try:
        with open(tmp, "wb") as fh:
            np.savez(fh, **arrays)
            fh.flush()
            os.fsync(fh.fileno())
        pause = os.environ.get(PAUSE_ENV)
        if pause:
            time.sleep(float(pause))
        os.replace(tmp, path)
    except BaseException as exc:
        # full disk, I/O error, interrupt: no partial file left, the old checkpoint stays
        try:
            tmp.unlink()
        except OSError:
            pass
        if isinstance(exc, OSError) and exc.filename is None:
            exc.filename = str(path)  # name the checkpoint in the error message
        raise
    try:  # make the rename itself durable
        dfd = os.open(path.parent, os.O_RDONLY)
        try:
            os.fsync(dfd)
        finally:
            os.close(dfd)
    except OSError:  # pragma: no cover - some file systems refuse fsync on directories
        pass
    return path




def load_checkpoint(path) -> dict:
    """Read a checkpoint written by :func:`save_checkpoint` into a plain dict."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: no checkpoint to resume from")
    try:
        with np.load(path, allow_pickle=False) as z:
            version = int(z["format_version"])
            if version != FORMAT_VERSION:
                raise CheckpointError(f"{path}: checkpoint format {version}, expected {FORMAT_VERSION}")
            out = {
                "state": z["state"].copy(),
                "t": float(z["t"]),
                "dt": float(z["dt"]),
                "step": int(z["step"]),
                "wall_s": float(z["wall_s"]),
                "scene_toml": str(z["scene_toml"]),
                "events": json.loads(str(z["events"])),
                "extra": json.loads(str(z["extra"])),
                "history": {},
                "arrays": {k[len("array_"):]: z[k].copy() for k in z.files if k.startswith("array_")},
            }
            if bool(z["has_history"]):
                out["history"] = {"v_prev": z["v_prev"].copy(), "dt_prev": float(z["dt_prev"])}
    except CheckpointError:
        raise
    except Exception as exc:  # zipfile / KeyError / ValueError for a damaged file
        raise CheckpointError(f"{path}: unreadable checkpoint ({type(exc).__name__}: {exc})") from None
    return out
