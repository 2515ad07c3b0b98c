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

import time
from pathlib import Path

import h5py
import numpy as np

from .atomic import fsync_replace, temporary_path

__all__ = ["DiagnosticsFile", "read_diagnostics", "DIAGNOSTICS_ATTRS"]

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
        tmp = temporary_path(self.path)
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
            fsync_replace(tmp, final)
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
