"""Output files of a run: HDF5 diagnostics, VTK time series, atomic JSON.

Crash safety
------------
* ``diagnostics.h5`` is written in HDF5 SWMR mode (single writer, multiple readers),
  flushed after every appended row, so a reader sees a consistent file while the run
  goes and after the writer is killed (SIGKILL included).  Read it with
  :func:`read_diagnostics` (which opens with ``swmr=True`` and trims the datasets to their
  common length, since a concurrent reader may catch a row that is half appended), or by
  hand with ``h5py.File(path, "r", libver="latest", swmr=True)`` and ``dataset.refresh()``.
  A file whose writer died keeps its "open for writing" flag: plain (non-SWMR) opens
  refuse it, so re-opening with ``mode="a"`` *rebuilds* it (read everything, write a
  fresh copy beside it, ``os.replace``) and then goes on appending.
* VTK frames are written under a temporary name and renamed; the ``.pvd`` collection
  is rewritten atomically after each frame, so it never lists a missing or partial
  frame.  A frame written but not yet listed when the run died is overwritten on resume.
* :func:`write_json_atomic` writes a temporary file, fsyncs it and renames it.
"""
from __future__ import annotations

import json
import math
import os
import tempfile
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import h5py
import numpy as np

__all__ = ["DiagnosticsFile", "read_diagnostics", "VTKSeries", "read_series",
           "write_json_atomic", "DIAGNOSTICS_ATTRS"]

# units and conventions of the standard diagnostics (dataset attributes "units", "description")
DIAGNOSTICS_ATTRS = {
    "t": ("1/gammadot", "simulated time"),
    "theta_deg": ("deg", "polar angle of the long axis from the vorticity axis z, in [0, 90]"),
    "phi_deg": ("deg", "azimuth of the long axis from y towards x, in (-180, 180]"),
    "taylor_deformation": ("1", "(L - B)/(L + B) of the equivalent ellipsoid (largest/smallest semi-axes)"),
    "inclination_deg": ("deg", "angle from +x towards +y of the major axis of the x-y projected profile"),
    "volume": ("a^3", "enclosed volume"),
    "area": ("a^2", "surface area"),
    "energy_shear": ("G a^2", "in-plane (shear and area) membrane energy"),
    "energy_bending": ("G a^2", "bending energy"),
    "dt": ("1/gammadot", "adaptive time step allowed at this state (dt_factor Ca l_min, bending cap); the step actually taken may be shorter to land on an output time"),
    "particle_stress": ("mu gammadot (per volume fraction)", "paper Eq. 9, (3, 3) per row"),
    "markers": ("a", "positions of the material marker points, (k, 3) per row"),
}

_TIME_KEY = "t"
_ROW_BYTES_PER_CHUNK = 64 * 1024


def _tmp_path(path: Path) -> Path:
    return path.with_name(f".{path.name}.tmp{os.getpid()}")


def _fsync_replace(tmp: Path, path: Path) -> None:
    fd = os.open(tmp, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)
    os.replace(tmp, path)


# ----------------------------------------------------------------------------
# HDF5 diagnostics
# ----------------------------------------------------------------------------
def read_diagnostics(path) -> dict:
    """All root datasets of a diagnostics file as numpy arrays, trimmed to the common
    number of rows.  Safe while a writer is appending (SWMR read)."""
    data, _ = _read_all(Path(path))
    return data


def _read_all(path: Path):
    with h5py.File(path, "r", libver="latest", swmr=True) as f:
        data, attrs = {}, {"__file__": dict(f.attrs)}
        for k, d in f.items():
            if isinstance(d, h5py.Dataset):
                d.refresh()
                data[k] = d[()]
                attrs[k] = dict(d.attrs)
    n = min((len(v) for v in data.values()), default=0)
    return {k: v[:n] for k, v in data.items()}, attrs


def _storage_dtype(v):
    kind = v.dtype.kind
    if kind == "f":
        return np.float64
    if kind in "iu":
        return np.int64
    if kind == "b":
        return np.bool_
    raise TypeError(f"diagnostics values must be numeric or boolean, got dtype {v.dtype}")


class DiagnosticsFile:
    """Row-appended HDF5 diagnostics (one resizable root dataset per key).

    ``DiagnosticsFile(path, mode="w")`` starts a new file (replacing any); ``mode="a"``
    continues an existing one (or starts one if missing).  The first
    :meth:`append` fixes the keys, shapes and dtypes: each value (float -> float64,
    int -> int64, bool) becomes a dataset of shape ``(n, *value.shape)``; every later record must have exactly the same keys.
    Known keys (:data:`DIAGNOSTICS_ATTRS`) get ``units``/``description`` attributes;
    ``attrs`` (a dict) is stored on the file (e.g. the resolved scene as TOML/JSON); with
    ``mode="a"`` the given attributes replace stored ones of the same name.

    ``flush_every_s``: 0 (default) writes and flushes every row as it is appended (~0.7 ms
    per row of 13 datasets on this 2-core machine, ~1 ms in a run); > 0 keeps appended rows in
    memory and writes them in one block per dataset when that many wall-clock seconds have
    passed since the last write, on :meth:`flush`, :meth:`truncate_after` and :meth:`close`.
    A reader (SWMR) sees the rows written so far; the runner flushes before every checkpoint,
    so the rows a resume keeps are always on disk.
    """

    def __init__(self, path, mode="w", attrs=None, flush_every_s: float = 0.0):
        if mode not in ("w", "a"):
            raise ValueError(f"mode must be 'w' or 'a', got {mode!r}")
        self.path = Path(path)
        self._file_attrs = dict(attrs or {})
        self._f = None
        self._keys = None
        self._n = 0
        self.flush_every_s = float(flush_every_s)
        self._pending = []          # validated rows not yet written
        self._last_write = time.monotonic()
        if mode == "a" and self.path.exists():
            data, attrs_all = _read_all(self.path)
            self._rebuild(data, attrs_all)
        else:
            self._open_new()

    # -- file management ------------------------------------------------------
    def _open_new(self):
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._f = h5py.File(self.path, "w", libver="latest")
        self._f.attrs["conventions"] = ("capsule-fem diagnostics: simple shear u = (y, 0, 0); "
                                        "length a, time 1/gammadot, stress mu gammadot")
        for k, v in self._file_attrs.items():
            self._f.attrs[k] = v
        self._keys, self._n = None, 0

    def _create(self, shapes_dtypes, data=None, attrs_all=None):
        """Create the datasets (before SWMR starts; no datasets can be added after)."""
        for k, (shape, dtype) in shapes_dtypes.items():
            row = int(np.prod(shape, dtype=np.int64)) * np.dtype(dtype).itemsize
            chunk_rows = max(16, min(4096, _ROW_BYTES_PER_CHUNK // max(row, 1)))
            init = np.empty((0, *shape), dtype) if data is None else data[k]
            d = self._f.create_dataset(k, data=init, maxshape=(None, *shape),
                                       chunks=(chunk_rows, *shape), dtype=dtype)
            old = (attrs_all or {}).get(k, {})
            if old:
                for a, val in old.items():
                    d.attrs[a] = val
            elif k in DIAGNOSTICS_ATTRS:
                d.attrs["units"], d.attrs["description"] = DIAGNOSTICS_ATTRS[k]
        self._keys = list(shapes_dtypes)
        self._shapes = {k: tuple(s) for k, (s, _) in shapes_dtypes.items()}
        self._datasets = {k: self._f[k] for k in self._keys}
        self._n = 0 if data is None else len(next(iter(data.values())))
        self._f.swmr_mode = True
        self._f.flush()

    def _rebuild(self, data, attrs_all):
        """Write ``data`` into a fresh file beside ``path`` and swap it in."""
        if self._f is not None:
            self._f.close()
            self._f = None
        tmp = _tmp_path(self.path)
        final = self.path
        self.path = tmp
        try:
            file_attrs = {**attrs_all.get("__file__", {}), **self._file_attrs}
            self._file_attrs = file_attrs
            self._open_new()
            if data:
                self._create({k: (v.shape[1:], v.dtype) for k, v in data.items()}, data, attrs_all)
            self._f.close()
            self._f = None
            _fsync_replace(tmp, final)
        finally:
            self.path = final
            if tmp.exists():
                tmp.unlink()
        self._f = h5py.File(final, "a", libver="latest")
        if data:
            self._f.swmr_mode = True
            self._keys = list(data)
            self._shapes = {k: v.shape[1:] for k, v in data.items()}
            self._datasets = {k: self._f[k] for k in self._keys}
            self._n = len(next(iter(data.values())))

    # -- public API -----------------------------------------------------------
    @property
    def n_rows(self) -> int:
        return self._n + len(self._pending)

    @property
    def keys(self):
        return list(self._keys or [])

    def append(self, record: dict) -> None:
        """Append one row; ``record`` maps key -> scalar or array (same keys every time)."""
        vals = {k: np.asarray(v) for k, v in record.items()}
        if self._keys is None:
            self._create({k: (v.shape, _storage_dtype(v)) for k, v in vals.items()})
        if set(vals) != set(self._keys):
            missing = sorted(set(self._keys) - set(vals))
            extra = sorted(set(vals) - set(self._keys))
            raise KeyError(f"{self.path}: record keys differ from the file's: missing {missing}, extra {extra}")
        for k in self._keys:
            if vals[k].shape != self._shapes[k]:
                raise ValueError(f"{self.path}: '{k}' has shape {vals[k].shape}, the file holds {self._shapes[k]}")
        self._pending.append(vals)
        if self.flush_every_s <= 0.0 or time.monotonic() - self._last_write >= self.flush_every_s:
            self.flush()

    def flush(self) -> None:
        """Write the buffered rows (one block per dataset) and flush the file."""
        self._last_write = time.monotonic()
        if not self._pending or self._f is None:
            return
        n, m = self._n, len(self._pending)
        for k in self._keys:
            d = self._datasets[k]
            d.resize(n + m, axis=0)
            # low-level hyperslab write: ~2.5x faster than d[n:n+m] = v (h5py selection overhead)
            block = np.ascontiguousarray(np.stack([row[k] for row in self._pending]), dtype=d.dtype)
            fspace = d.id.get_space()
            fspace.select_hyperslab((n,) + (0,) * (block.ndim - 1), block.shape)
            d.id.write(h5py.h5s.create_simple(block.shape), fspace, block)
        self._n = n + m
        self._pending = []
        self._f.flush()

    def truncate_after(self, t) -> int:
        """Drop the rows whose time ``t`` exceeds ``t`` (for resume: no duplicate times).
        Returns the number of rows kept."""
        self.flush()
        if self._keys is None or self._n == 0:
            return 0
        times = self._f[_TIME_KEY][: self._n]
        keep = int(np.searchsorted(times, t, side="right")) if np.all(np.diff(times) > 0) \
            else int(np.count_nonzero(times <= t))
        if keep == self._n:
            return keep
        mask = times <= t
        data = {k: self._f[k][: self._n][mask] for k in self._keys}
        attrs_all = {"__file__": dict(self._f.attrs)}
        attrs_all.update({k: dict(self._f[k].attrs) for k in self._keys})
        self._rebuild(data, attrs_all)
        return self._n

    def close(self) -> None:
        if self._f is not None:
            try:
                self.flush()
            finally:
                self._f.close()
                self._f = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def __del__(self):
        try:
            self.close()
        except Exception:
            pass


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
        tmp = self.directory / f".tmp_{fname}"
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
        tmp = _tmp_path(self.pvd_path)
        tmp.write_bytes(b'<?xml version="1.0"?>\n' + ET.tostring(root) + b"\n")
        _fsync_replace(tmp, self.pvd_path)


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
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        with os.fdopen(fd, "w") as fh:
            fh.write(text + "\n")
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
