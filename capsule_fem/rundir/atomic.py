"""Atomic writes, one scheme for every file of a run directory.

A file is written to a temporary beside it, ``.NAME.tmp-PID`` followed by NAME's own
extension (so a writer that picks its format by extension, such as pyvista, writes the
same format), flushed and fsynced, then renamed over the target with ``os.replace``,
which is atomic on POSIX: a reader, or a run killed by SIGKILL at any moment, sees the
old file or the new one, never half of one.  A writer killed mid-write leaves only a
temporary, which :func:`remove_stale_temporaries` deletes once the run directory's
lock is held.
"""
from __future__ import annotations

import contextlib
import json
import math
import os
from pathlib import Path

import numpy as np

__all__ = ["temporary_path", "fsync_replace", "atomic_file", "write_text_atomic",
           "write_json_atomic", "remove_stale_temporaries", "TEMPORARY_GLOB"]

TEMPORARY_GLOB = ".*.tmp-*"
# the temporaries of capsule-fem 0.1's writers (a directory written by 0.1 may hold them)
_LEGACY_GLOBS = (".*.h5.tmp[0-9]*", ".*.pvd.tmp[0-9]*", ".tmp_*.vtp", ".summary.json.*",
                 ".results.csv.tmp")


def temporary_path(path) -> Path:
    """The temporary that an atomic write of ``path`` goes through."""
    path = Path(path)
    return path.with_name(f".{path.name}.tmp-{os.getpid()}{path.suffix}")


def fsync_replace(tmp, path) -> None:
    """fsync ``tmp`` and rename it over ``path``."""
    fd = os.open(tmp, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)
    os.replace(tmp, path)


@contextlib.contextmanager
def atomic_file(path, mode: str = "wb", **open_kwargs):
    """``with atomic_file(p, "w") as fh: ...`` writes ``p`` atomically; on any error the
    temporary is removed and the old ``p`` stays.  An OSError names ``p``."""
    path = Path(path)
    tmp = temporary_path(path)
    try:
        with open(tmp, mode, **open_kwargs) as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException as exc:
        with contextlib.suppress(OSError):
            tmp.unlink()
        if isinstance(exc, OSError) and exc.filename is None:
            exc.filename = str(path)
        raise


def write_text_atomic(path, text: str) -> None:
    with atomic_file(path, "w") as fh:
        fh.write(text)


# ----------------------------------------------------------------------------
# JSON
# ----------------------------------------------------------------------------
def _json_default(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"{type(o).__name__} is not JSON serialisable")


def _finite_or_none(o):
    """NaN/Inf are not JSON: write them as null."""
    if isinstance(o, float):
        return o if math.isfinite(o) else None
    if isinstance(o, dict):
        return {k: _finite_or_none(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_finite_or_none(v) for v in o]
    return o


def write_json_atomic(path, obj, indent=2) -> None:
    """Write ``obj`` as JSON (numpy values converted, NaN/Inf as null) atomically."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    text = json.dumps(_finite_or_none(json.loads(json.dumps(obj, default=_json_default))),
                      indent=indent, allow_nan=False)
    write_text_atomic(path, text + "\n")


def remove_stale_temporaries(directory) -> list[Path]:
    """Delete the temporaries killed writers left in ``directory`` and its subfolders
    (call only while holding the run directory's lock); returns what was removed."""
    directory = Path(directory)
    out = []
    for pattern in (TEMPORARY_GLOB, *_LEGACY_GLOBS):
        for p in [*directory.glob(pattern), *directory.glob(f"*/{pattern}")]:
            try:
                p.unlink()
                out.append(p)
            except OSError:  # pragma: no cover - vanished or a directory: harmless
                pass
    return out
