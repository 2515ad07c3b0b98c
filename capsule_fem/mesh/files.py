"""Mesh files through meshio, and the icospheres shipped as package data.

Every mesh loaded here goes through :func:`~capsule_fem.mesh.validation.validate_mesh`.
"""
from __future__ import annotations

import contextlib
import io
import signal
import threading
from importlib import resources
from pathlib import Path

import numpy as np

from .shapes import icosphere
from .surface import SurfaceMesh
from .validation import MeshError, validate_mesh

__all__ = ['MESH_DIR', 'load_mesh', 'save_mesh', 'shipped_mesh_path', 'write_shipped_meshes']

# the shipped meshes are package data (capsule_fem/meshes/), found through importlib.resources
MESH_DIR = Path(str(resources.files("capsule_fem") / "meshes"))


# ----------------------------------------------------------------------------
# I/O through meshio
# ----------------------------------------------------------------------------
# Some meshio readers loop for ever on a truncated file (tetgen .node/.ele and PLY read lines
# until a non-empty one comes, also past the end of the file): the read gets this many seconds
# of wall-clock time. The limit needs SIGALRM, so it holds in the main thread (the command line)
# only, and not while the caller has an alarm of its own set.
READ_TIME_LIMIT_S = 30.0


class _ReadTimeout(Exception):
    pass


@contextlib.contextmanager
def _time_limit(seconds: float):
    if (threading.current_thread() is not threading.main_thread() or not hasattr(signal, "setitimer")
            or signal.getitimer(signal.ITIMER_REAL) != (0.0, 0.0)):
        yield
        return

    def fire(signum, frame):
        raise _ReadTimeout(f"no answer from the reader in {seconds:g} s: a truncated or malformed file")

    old = signal.signal(signal.SIGALRM, fire)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old if old is not None else signal.SIG_DFL)


def _one_line(text: str, n: int = 200) -> str:
    text = " ".join(str(text).split())
    return text if len(text) <= n else text[: n - 3] + "..."


def load_mesh(path) -> SurfaceMesh:
    """Read any closed triangle surface that meshio reads, and validate it.

    Raises :class:`MeshError` for a missing/unreadable file, a file without
    triangles, or a surface that fails :func:`validate_mesh`.
    """
    import meshio

    path = Path(path)
    try:
        found = path.is_file()
    except OSError as exc:  # e.g. a name longer than the OS allows
        raise MeshError(f"{path}: cannot be a mesh file ({exc.strerror or exc})") from None
    if not found:
        raise MeshError(f"{path}: mesh file not found")
    try:
        # meshio raises many exception types for garbage input, and for some
        # formats prints an error and calls sys.exit: catch that too.
        with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()), \
                _time_limit(READ_TIME_LIMIT_S):
            m = meshio.read(path)
    except (Exception, SystemExit) as exc:
        detail = (str(exc) if isinstance(exc, _ReadTimeout) else "unrecognised content"
                  if isinstance(exc, SystemExit) else _one_line(f"{type(exc).__name__}: {exc}"))
        raise MeshError(f"{path}: cannot be read as a mesh ({detail})") from None
    tris = [c.data for c in m.cells if c.type == "triangle"]
    if not tris:
        kinds = sorted({c.type for c in m.cells}) or ["none"]
        raise MeshError(f"{path}: no triangle cells (found: {', '.join(kinds)})")
    triangles = np.concatenate(tris).astype(np.int64)
    points = np.asarray(m.points, dtype=np.float64)
    if points.ndim == 2 and points.shape[1] == 2:
        raise MeshError(f"{path}: points are 2-D; a closed surface in 3-D is required")
    validate_mesh(points, triangles, str(path))
    return SurfaceMesh(points, triangles, name=path.stem)


def save_mesh(mesh: SurfaceMesh, path) -> None:
    import meshio

    meshio.write(path, meshio.Mesh(mesh.points, [("triangle", mesh.triangles)]))


def shipped_mesh_path(level: int) -> Path:
    """Path of the shipped unit icosphere of ``level`` in the package data folder ``capsule_fem/meshes/``."""
    return MESH_DIR / f"icosphere_L{level}.vtu"


def write_shipped_meshes(levels=range(6)) -> list[Path]:
    """(Re)write capsule_fem/meshes/icosphere_L*.vtu; used by scripts/make_meshes.py."""
    MESH_DIR.mkdir(exist_ok=True)
    out = []
    for lev in levels:
        p = shipped_mesh_path(lev)
        save_mesh(icosphere(lev), p)
        out.append(p)
    return out
