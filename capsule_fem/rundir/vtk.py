"""The VTK time series of a run (``vtk/capsule.pvd`` and ``vtk/markers.pvd`` with one
``.vtu`` / ``.vtp`` per frame), written through pyvista and read back.
"""
from __future__ import annotations

import os
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from .atomic import fsync_replace, temporary_path

__all__ = ['VTKSeries', 'read_series']


# ----------------------------------------------------------------------------
# VTK time series
# ----------------------------------------------------------------------------
def _format_time(t: float) -> str:
    return repr(float(t))   # shortest round-trip representation


class VTKSeries:
    """A ParaView collection ``directory/name.pvd`` of frames ``name_000123.vtp``.

    ``write(t, points, triangles, point_data, cell_data)``: one frame; ``triangles=None``
    writes points only, as vertex cells (the marker series).  Reopening an existing
    directory continues the collection (frame numbers go on after the last listed one).
    The time is also stored in each frame's field data ``"time"``.

    ``list_every_s``: 0 (default) rewrites the collection file after every frame; > 0 lists
    new frames in it at most that often (wall-clock seconds), and on :meth:`sync` and
    :meth:`truncate_after` -- the collection is rewritten whole, so listing every frame of a
    long series costs O(frames) per frame (~10 ms at 1000 frames).  The runner syncs before
    every checkpoint, so every frame a resume keeps is listed.
    """

    def __init__(self, directory, name, list_every_s: float = 0.0):
        self.directory = Path(directory)
        self.name = str(name)
        self.pvd_path = self.directory / f"{self.name}.pvd"
        self.directory.mkdir(parents=True, exist_ok=True)
        self._entries = _read_pvd_entries(self.pvd_path) if self.pvd_path.exists() else []
        self._next = 1 + max((_frame_number(f, self.name) for _, f in self._entries), default=-1)
        self.list_every_s = float(list_every_s)
        self._unlisted = False
        self._last_list = time.monotonic()

    @property
    def times(self):
        return [t for t, _ in self._entries]

    def write(self, t, points, triangles=None, point_data=None, cell_data=None) -> Path:
        import pyvista as pv

        pts = np.asarray(points, dtype=np.float64)
        if triangles is None:
            mesh = pv.PolyData(pts)   # one vertex cell per point
        else:
            mesh = pv.PolyData.from_regular_faces(pts, np.asarray(triangles, dtype=np.int64))
        for k, v in (point_data or {}).items():
            mesh.point_data[k] = np.asarray(v)
        for k, v in (cell_data or {}).items():
            mesh.cell_data[k] = np.asarray(v)
        mesh.field_data["time"] = np.array([float(t)])
        fname = f"{self.name}_{self._next:06d}.vtp"
        path = self.directory / fname
        tmp = temporary_path(path)
        mesh.save(tmp, binary=True)
        os.replace(tmp, path)
        self._entries.append((float(t), fname))
        self._next += 1
        self._unlisted = True
        if self.list_every_s <= 0.0 or time.monotonic() - self._last_list >= self.list_every_s:
            self.sync()
        return path

    def sync(self) -> None:
        """List every frame written so far in the collection file (if any is unlisted)."""
        if self._unlisted:
            self._write_pvd()

    def _write_pvd(self):
        self._write_pvd_file()
        self._unlisted = False
        self._last_list = time.monotonic()

    def truncate_after(self, t) -> int:
        """Drop (and delete) the frames with time > t; returns the number kept."""
        keep = [(tt, f) for tt, f in self._entries if tt <= t]
        drop = [f for tt, f in self._entries if tt > t]
        self._entries = keep
        self._write_pvd()
        for f in drop:
            try:
                (self.directory / f).unlink()
            except FileNotFoundError:
                pass
        self._next = 1 + max((_frame_number(f, self.name) for _, f in self._entries), default=-1)
        return len(keep)

    def _write_pvd_file(self):
        root = ET.Element("VTKFile", type="Collection", version="0.1", byte_order="LittleEndian")
        coll = ET.SubElement(root, "Collection")
        for t, f in self._entries:
            ET.SubElement(coll, "DataSet", timestep=_format_time(t), group="", part="0", file=f)
        ET.indent(root)
        tmp = temporary_path(self.pvd_path)
        tmp.write_bytes(b'<?xml version="1.0"?>\n' + ET.tostring(root) + b"\n")
        fsync_replace(tmp, self.pvd_path)


def _frame_number(fname: str, name: str) -> int:
    stem = Path(fname).stem
    try:
        return int(stem[len(name) + 1:]) if stem.startswith(name + "_") else -1
    except ValueError:
        return -1


def _read_pvd_entries(pvd_path: Path):
    root = ET.parse(pvd_path).getroot()
    out = [(float(d.get("timestep")), d.get("file")) for d in root.iter("DataSet")]
    return sorted(out, key=lambda e: e[0])


def read_series(pvd_path):
    """``[(t, pyvista.PolyData), ...]`` of a collection, in time order."""
    import pyvista as pv

    pvd_path = Path(pvd_path)
    return [(t, pv.read(pvd_path.parent / f)) for t, f in _read_pvd_entries(pvd_path)]
