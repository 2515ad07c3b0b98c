"""The run loop: scene -> model -> stepper -> observers (diagnostics, VTK, checkpoints).

Output directory layout (``DIR`` = ``output.dir`` or ``--out``)::

    DIR/scene.toml          the resolved scene (written when a run starts)
    DIR/diagnostics.h5      a row every ``diagnostics_every``, written in blocks (2 s, checkpoints)
    DIR/vtk/capsule.pvd     + capsule_*.vtp frames every ``vtk_every`` (if > 0)
    DIR/vtk/markers.pvd     + markers_*.vtp: the marker points
    DIR/checkpoint.npz      every ``checkpoint_every`` and at the end (atomic)
    DIR/last_good.npz       only after an InstabilityError: the last good state
    DIR/summary.json        at the end
    DIR/.lock               advisory lock of the run using DIR (holds its pid; see below)

Diagnostics rows hold the datasets of issue 4 item 4 (see ``capsule_fem.rundir.diagnostics``) plus
``volume_drift_rate`` = (V/V0 - 1)/t; ``dt`` is the adaptive step at the recorded
state (dt_factor Ca l_min with its caps), not the shortened step that landed on
the record's time.  ``energy_shear`` holds the surface energy (tension x area) for
a drop.

Time stepping lands exactly on every observer time (see
:func:`capsule_fem.stepping.timestep.land_on_event`), so records sit on the uniform grid
``k * every`` and a resumed run takes exactly the steps of an uninterrupted one.
Observers fire in the order diagnostics, VTK, checkpoint.  They take the velocity from
``Model.observe``, which leaves the Stokes solver's warm start untouched and hands its
result to the step that starts at the recorded state (the same solve from the same warm
start); a checkpoint therefore holds exactly the warm start that step starts from, and
``--resume`` reproduces the uninterrupted run bit for bit (tested to 1e-12).

A run killed at any moment loses at most the work since the last checkpoint:
checkpoints are replaced atomically, and the diagnostics rows and VTK collection
listings kept in memory between block writes are written before every checkpoint; on
``--resume`` the diagnostics and VTK series are cut back to the checkpoint's
time before the run continues, so no time appears twice.  A run killed before its
first checkpoint (``DIR/scene.toml`` written, no ``checkpoint.npz``) is started again
from t = 0 by ``--resume`` (the scene must match ``DIR/scene.toml``).

One run per directory: a run holds an advisory lock (``fcntl.flock`` on
``DIR/.lock``, which records its pid) from its set-up checks to its end; the
operating system drops it when the process dies, SIGKILL included.  A second run
(fresh, ``--resume`` or ``--force``) pointed at a locked directory raises
:class:`RunError` "DIR is in use by another run (pid N)" before touching anything.

A failed write (full disk, read-only or vanished directory: any ``OSError`` while
the run writes its outputs) raises :class:`RunError` naming the path and the
cause; checkpoints and JSON files are replaced atomically, so what is on disk is
the previous complete version, and ``--resume`` continues from the last checkpoint.

Progress: on a terminal (stdout a TTY) a tqdm bar with simulated time, steps/s and
ETA; otherwise one log line every ``output.log_every_s`` wall seconds; nothing
with ``quiet``.
"""
from __future__ import annotations

import errno
import fcntl
import math
import os
import shutil
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from capsule_fem.mesh.surface import enclosed_volume, surface_area
from capsule_fem.model.model import Model, build_model
from capsule_fem.model.scene import (
    Scene,
    SceneError,
    scene_from_toml,
    scene_to_dict,
    scene_to_toml,
)
from capsule_fem.rundir.checkpoint import (
    CheckpointError,
    load_checkpoint,
    remove_stale_temporaries,
    save_checkpoint,
)
from capsule_fem.stepping.guards import Guards, InstabilityError
from capsule_fem.stepping.integrators import make_integrator
from capsule_fem.stepping.timestep import adaptive_dt, land_on_event

__all__ = ["run", "RunError", "Run", "summarise", "RUN_FILES", "LOCK_FILE"]

LOCK_FILE = ".lock"  # advisory lock of the run using DIR (fcntl.flock), holds its pid

RUN_FILES = ("scene.toml", "diagnostics.h5", "checkpoint.npz", "last_good.npz", "summary.json", "vtk")
# keys that may differ between a checkpoint's scene and the scene given to --resume
RESUMABLE_CHANGES = {("time", "t_end")} | {("output", k) for k in
                                           ("dir", "vtk_every", "log_every_s", "average_window")}
# two event times closer than this (relative to the interval) are the same time
_EVENT_TOL = 1e-9


class RunError(ValueError):
    """A run cannot start (existing output without --resume, scene mismatch on resume...)."""


@dataclass
class _Event:
    name: str
    every: float
    index: int = 0  # next firing time = index * every

    @property
    def next_time(self) -> float:
        return self.index * self.every

    def due(self, t: float) -> bool:
        return t >= self.next_time - _EVENT_TOL * self.every

    def advance_past(self, t: float) -> None:
        while self.due(t):
            self.index += 1


@dataclass
class _Progress:
    """tqdm on a TTY, periodic log lines otherwise, nothing when quiet."""

    t_end: float
    t0: float
    quiet: bool
    log_every_s: float
    stream: object = None
    bar: object = None
    _last_log: float = 0.0
    _last_post: float = 0.0
    _wall0: float = field(default_factory=time.perf_counter)
    _step0: int = 0

    def __post_init__(self):
        self.stream = self.stream or sys.stdout
        tty = hasattr(self.stream, "isatty") and self.stream.isatty()
        if not self.quiet and tty:
            import shutil as _sh

            from tqdm import tqdm
            size = _sh.get_terminal_size((100, 24))
            # a pty without a size reports 0 x 0; tqdm then hides the bar (nrows = 0)
            cols, rows = size.columns or 100, size.lines or 24
            self.bar = tqdm(total=self.t_end, initial=self.t0, unit="t", file=self.stream,
                            bar_format="{desc}{percentage:3.0f}%|{bar}| t = {n:.3f}/{total:g} "
                                       "[{elapsed}<{remaining}{postfix}]",
                            ncols=max(cols, 60), nrows=max(rows, 2), leave=True, desc="simulating ")
        self._last_log = time.perf_counter()

    def start(self, step: int):
        self._step0 = step
        self._wall0 = time.perf_counter()

    def update(self, t: float, step: int):
        now = time.perf_counter()
        if self.bar is not None:
            if now - self._last_post > 0.25:
                rate = (step - self._step0) / max(now - self._wall0, 1e-9)
                self.bar.n = min(t, self.t_end)
                self.bar.set_postfix_str(f"{rate:.0f} steps/s, step {step}", refresh=False)
                self.bar.refresh()
                self._last_post = now
        elif not self.quiet and now - self._last_log >= self.log_every_s:
            self._last_log = now
            self.log(self.line(t, step))

    def line(self, t, step):
        el = time.perf_counter() - self._wall0
        rate = (step - self._step0) / max(el, 1e-9)
        frac = (t - self.t0) / max(self.t_end - self.t0, 1e-300)
        eta = el * (1 - frac) / frac if frac > 0 else float("nan")
        return (f"t = {t:.4g} / {self.t_end:g}  step {step}  {rate:.0f} steps/s  "
                f"elapsed {el:.0f} s  ETA {eta:.0f} s")

    def log(self, text: str):
        if self.quiet:
            return
        if self.bar is not None:
            self.bar.write(text, file=self.stream)
        else:
            print(text, file=self.stream, flush=True)

    def close(self, t, step):
        if self.bar is not None:
            rate = (step - self._step0) / max(time.perf_counter() - self._wall0, 1e-9)
            self.bar.set_postfix_str(f"{rate:.0f} steps/s, step {step}", refresh=False)
            self.bar.n = min(t, self.t_end)
            self.bar.refresh()
            self.bar.close()


def _scene_differences(a: Scene, b: Scene) -> list[str]:
    da, db = scene_to_dict(a), scene_to_dict(b)
    out = []
    for sec in da:
        for key in da[sec]:
            if (sec, key) in RESUMABLE_CHANGES:
                continue
            if da[sec][key] != db.get(sec, {}).get(key):
                out.append(f"{sec}.{key} (checkpoint: {db.get(sec, {}).get(key)!r}, now: {da[sec][key]!r})")
    return out


def _clean(v):
    """JSON-safe: NaN/Inf -> None, numpy -> python."""
    if isinstance(v, dict):
        return {k: _clean(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_clean(x) for x in v]
    if isinstance(v, np.ndarray):
        return _clean(v.tolist())
    if isinstance(v, (np.floating, float)):
        v = float(v)
        return v if math.isfinite(v) else None
    if isinstance(v, np.integer):
        return int(v)
    return v


class Run:
    """One simulation in one output directory; :func:`run` is the convenience wrapper.

    ``on_record(run, record)`` (optional) is called after each diagnostics record;
    tests use it to interrupt a run as a crash would.

    ``initial_state_from`` (optional): a run directory (its ``checkpoint.npz``) or a
    checkpoint file whose final state is this run's initial state -- a continuation,
    e.g. a parameter sweep that follows a branch.  The run itself is new: t = 0, fresh
    diagnostics, a first Heun step; the rest shape (the membrane's reference) stays
    this scene's own, so the membrane starts with the strain it ended with.  The
    checkpoint must hold a state of the same shape (same mesh); otherwise
    :class:`RunError` before anything is written.
    """

    def __init__(self, scene: Scene, out_dir=None, *, resume=False, force=False, quiet=False,
                 stream=None, on_record=None, model: Model | None = None, initial_state_from=None):
        self.scene = scene
        self.out = Path(out_dir if out_dir is not None else scene.output.dir)
        self.resume = resume
        self.force = force
        self.quiet = quiet
        self.stream = stream or sys.stdout
        self.on_record = on_record
        self._checkpoint = None
        self._lock_fd = None
        self.restarted = False  # --resume found no checkpoint yet and starts from t = 0
        self.initial_state_from = None if initial_state_from is None else Path(initial_state_from)
        self._initial_state = None
        try:
            self._prepare()  # every check before anything is written
            self.model = model or build_model(scene)
            if self._initial_state is not None:
                want = self.model.initial_state().shape
                if self._initial_state.shape != want:
                    raise RunError(f"initial state from {self.initial_state_from}: shape "
                                   f"{self._initial_state.shape}, but this scene's mesh needs {want}")
        except BaseException:
            self._release_lock()
            raise

    # ------------------------------------------------------------ directory lock
    def _acquire_lock(self, create: bool) -> None:
        """Take DIR/.lock (non-blocking); RunError naming the holder's pid if taken.
        ``create=False`` only checks an existing lock file (nothing is written)."""
        if self._lock_fd is not None:
            return
        path = self.out / LOCK_FILE
        try:
            fd = os.open(path, os.O_RDWR | (os.O_CREAT if create else 0), 0o644)
        except FileNotFoundError:
            if create:
                raise
            return  # no lock file: no run has used this directory
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            if exc.errno not in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                os.close(fd)
                raise
            try:
                pid = os.pread(fd, 64, 0).decode(errors="replace").strip() or "unknown"
            finally:
                os.close(fd)
            raise RunError(f"{self.out} is in use by another run (pid {pid})") from None
        self._lock_fd = fd

    def _write_lock_pid(self) -> None:
        os.ftruncate(self._lock_fd, 0)
        os.pwrite(self._lock_fd, f"{os.getpid()}\n".encode(), 0)

    def _release_lock(self) -> None:
        if self._lock_fd is not None:
            try:
                os.close(self._lock_fd)  # closing the descriptor drops the flock
            finally:
                self._lock_fd = None

    def __del__(self):
        try:
            self._release_lock()
        except Exception:
            pass

    # ------------------------------------------------------------ set-up checks
    def _prepare(self):
        out = self.out
        if out.exists() and not out.is_dir():
            raise RunError(f"--out {out}: exists and is not a directory")
        if out.is_dir():
            # first: a run in progress here must not be touched, whatever the options
            self._acquire_lock(create=False)
        if self.initial_state_from is not None:
            if self.resume:
                raise RunError("--resume and an initial state from another run exclude each other")
            src = self.initial_state_from
            ck = src / "checkpoint.npz" if src.is_dir() else src
            try:
                self._initial_state = load_checkpoint(ck)["state"]
            except CheckpointError as exc:
                raise RunError(f"initial state: {exc}") from None
        if self.resume:
            ck = out / "checkpoint.npz"
            if not ck.is_file():
                self._restart_before_first_checkpoint(ck)
                return
            self._checkpoint = load_checkpoint(ck)
            try:
                old = scene_from_toml(self._checkpoint["scene_toml"], source=str(ck))
            except SceneError as exc:
                raise RunError(f"--resume: the checkpoint's scene is invalid: {exc}") from None
            diff = _scene_differences(self.scene, old)
            if diff:
                allowed = ", ".join(sorted(f"{s}.{k}" for s, k in RESUMABLE_CHANGES))
                raise RunError("--resume: the scene differs from the checkpoint's in " + "; ".join(diff)
                               + f". Only these may change on resume: {allowed}")
        elif out.is_dir():
            present = [n for n in RUN_FILES if (out / n).exists()]
            if present and not self.force:
                raise RunError(f"{out} already holds a run ({', '.join(present)}); pass --resume to "
                               "continue it, --force to start it again, or choose another --out")

    def _restart_before_first_checkpoint(self, ck: Path) -> None:
        """--resume without a checkpoint: a run killed before its first checkpoint
        (DIR/scene.toml present, no summary) starts again from t = 0; else RunError."""
        started = self.out / "scene.toml"
        if not started.is_file() or (self.out / "summary.json").exists():
            raise RunError(f"--resume: {ck} not found; nothing to resume (run without --resume)")
        try:
            old = scene_from_toml(started.read_text(), source=str(started))
        except (SceneError, UnicodeDecodeError, OSError) as exc:
            raise RunError(f"--resume: {ck} not found and {started} is unreadable ({exc}); "
                           "start again with --force") from None
        diff = _scene_differences(self.scene, old)
        if diff:
            raise RunError(f"--resume: {ck} not found, and the scene differs from {started} in "
                           + "; ".join(diff) + "; start again with --force or choose another --out")
        self.resume, self.force, self.restarted = False, True, True

    # --------------------------------------------------------------- main loop
    def execute(self) -> dict:
        """Run to ``time.t_end``; returns the summary.  Raises RunError for a failed
        write (OSError: full disk, read-only directory) or a directory in use."""
        try:
            return self._execute()
        except OSError as exc:
            where = exc.filename or self.out
            why = exc.strerror or str(exc) or type(exc).__name__
            raise RunError(f"cannot write the output in {self.out} ({where}: {why}); files already "
                           "written are complete (checkpoints are replaced atomically); free space "
                           "or fix the directory, then --resume") from None
        finally:
            self._release_lock()

    def _execute(self) -> dict:
        from capsule_fem.rundir.atomic import write_json_atomic
        from capsule_fem.rundir.diagnostics import DiagnosticsFile
        from capsule_fem.rundir.vtk import VTKSeries

        sc, model = self.scene, self.model
        out = self.out
        tri = model.triangles
        out.mkdir(parents=True, exist_ok=True)
        self._acquire_lock(create=True)
        self._write_lock_pid()
        _remove_stale_temporaries(out)  # left by a writer killed mid-write; we hold the lock
        if not self.resume and self.force and out.is_dir():
            for n in RUN_FILES:
                p = out / n
                if p.is_dir():
                    shutil.rmtree(p)
                elif p.exists():
                    p.unlink()
        scene_toml = scene_to_toml(sc)
        tmp = out / f".scene.toml.tmp-{os.getpid()}"
        try:
            tmp.write_text(scene_toml)
            os.replace(tmp, out / "scene.toml")  # atomic: never a torn scene.toml
        finally:
            if tmp.exists():
                tmp.unlink()

        x0 = model.reference.points
        self.V0 = enclosed_volume(x0, tri)
        self.A0 = surface_area(x0, tri)
        integ = make_integrator(sc.time.scheme)
        guards = Guards(tri, self.V0, self.A0, sc.time.max_volume_change, sc.time.max_area_change,
                        sc.time.max_energy, sc.time.dt_factor)
        events = [_Event("diagnostics", sc.output.diagnostics_every)]
        if sc.output.vtk_every > 0:
            events.append(_Event("vtk", sc.output.vtk_every))
        if sc.output.checkpoint_every > 0:
            events.append(_Event("checkpoint", sc.output.checkpoint_every))
        by_name = {e.name: e for e in events}

        if self.resume:
            ck = self._checkpoint
            state, t, step, dt = ck["state"], ck["t"], ck["step"], ck["dt"]
            integ.restore(ck["history"])
            for name, idx in ck["events"].items():
                if name in by_name and name != "vtk":
                    by_name[name].index = int(idx)
            if "vtk" in by_name:  # vtk_every may change on resume
                by_name["vtk"].index = int(math.floor(t / by_name["vtk"].every + _EVENT_TOL)) + 1
            model.restore_solver_state(ck["arrays"].get("solver_w"))
            wall_before = ck["wall_s"]
        else:
            state = model.initial_state() if self._initial_state is None else self._initial_state.copy()
            t, step, dt = 0.0, 0, 0.0
            wall_before = 0.0

        # rows and frames are written in blocks every _OUTPUT_FLUSH_S of wall time and before
        # every checkpoint (a resume keeps only what precedes its checkpoint): per-record
        # writes cost ~1 ms of HDF5 and a growing collection rewrite (docs/performance.md)
        diag = DiagnosticsFile(out / "diagnostics.h5", "a" if self.resume else "w",
                               attrs={"scene_toml": scene_toml}, flush_every_s=_OUTPUT_FLUSH_S)
        vtk = mvtk = None
        if "vtk" in by_name:
            vtk = VTKSeries(out / "vtk", "capsule", list_every_s=_OUTPUT_FLUSH_S)
            mvtk = VTKSeries(out / "vtk", "markers", list_every_s=_OUTPUT_FLUSH_S)

        def flush_outputs():
            diag.flush()
            if vtk is not None:
                vtk.sync()
                mvtk.sync()
        if self.resume:
            diag.truncate_after(t)
            if vtk is not None:
                vtk.truncate_after(t)
                mvtk.truncate_after(t)

        progress = _Progress(sc.time.t_end, t, self.quiet, sc.output.log_every_s, self.stream)
        if not self.quiet:
            progress.log(("resuming " if self.resume else
                          "no checkpoint yet, starting again " if self.restarted else "starting ")
                         + f"{out} at t = {t:g}")
            progress.log(model.describe(sc.time.scheme, model.measure_velocity_cost()))
        wall0 = time.perf_counter()
        self.t, self.step, self.dt = t, step, dt

        last_ckpt_t = t if self.resume else None

        def checkpoint(path, st, tt, stp, dtt, hist, evs, solver_w):
            nonlocal last_ckpt_t
            flush_outputs()
            save_checkpoint(path, state=st, t=tt, dt=dtt, step=stp, scene_toml=scene_toml,
                            history=hist, events=evs, wall_s=wall_before + time.perf_counter() - wall0,
                            arrays={"solver_w": solver_w})
            if path.name == "checkpoint.npz":
                last_ckpt_t = tt

        def fire(t_now):
            nonlocal last_good
            for ev in events:
                if not ev.due(t_now):
                    continue
                if ev.name == "diagnostics":
                    rec = self._record(state, t_now, self.dt)
                    guards.check_energy(rec["_energy_total"], t_now)
                    rec.pop("_energy_total")
                    _check_record_finite(rec, t_now)   # no NaN ever reaches diagnostics.h5
                    diag.append(rec)
                    ev.advance_past(t_now)
                    last_good = (state, t_now, self.step, self.dt, integ.history(),
                                 {e.name: e.index for e in events}, model.solver_state())
                    if self.on_record is not None:
                        self.on_record(self, rec)
                    continue
                elif ev.name == "vtk":
                    self._write_vtk(vtk, mvtk, state, t_now)
                elif ev.name == "checkpoint":
                    ev.advance_past(t_now)
                    checkpoint(out / "checkpoint.npz", state, t_now, self.step, self.dt, integ.history(),
                               {e.name: e.index for e in events}, model.solver_state())
                    continue
                ev.advance_past(t_now)

        last_good = None
        t_end = sc.time.t_end
        status = "failed"
        try:
            if not self.resume:
                fire(t)
            progress.start(step)
            tol_end = _EVENT_TOL * max(t_end, 1.0)
            while t < t_end - tol_end:
                nodes = model.nodes(state)
                l_min = model.shortest_edge(state)
                dt_ad = adaptive_dt(l_min, model.capillary_number, sc.time.dt_factor,
                                    model.bending_modulus, sc.time.bending_dt_factor, sc.time.max_dt)
                t_ev = min([e.next_time for e in events] + [t_end])
                h, lands = land_on_event(t, dt_ad, t_ev)
                hist = integ.history()
                solver_w = model.solver_state()
                try:
                    new = integ.step(model.state_velocity, state, t, h)
                    t_new = t_ev if lands else t + h
                    new_nodes = model.nodes(new)
                    guards.check(new_nodes, nodes, t_new)
                except InstabilityError as exc:
                    checkpoint(out / "last_good.npz", state, t, step, self.dt, hist,
                               {e.name: e.index for e in events}, solver_w)
                    if exc.suggested_dt_factor is None:   # raised inside the integrator
                        exc = InstabilityError(exc.cause, exc.t, 0.5 * sc.time.dt_factor, exc.hint)
                    if dt_ad < sc.time.dt_factor * model.capillary_number * l_min * (1 - 1e-12) \
                            and model.bending_modulus > 0:
                        # the bending cap set this step: that is the factor to reduce
                        raise InstabilityError(exc.cause, exc.t, exc.suggested_dt_factor,
                                               "(the bending limit set dt here: try time.bending_dt_factor = "
                                               f"{0.5 * sc.time.bending_dt_factor:.3g})") from None
                    raise exc from None
                state, t = model.project_markers(new), t_new
                step += 1
                self.t, self.step, self.dt = t, step, h
                if lands:
                    try:
                        fire(t)
                    except InstabilityError:
                        if last_good is not None:
                            st, tt, stp, dtt, hh, evs, sw = last_good
                            checkpoint(out / "last_good.npz", st, tt, stp, dtt, hh, evs, sw)
                        raise
                progress.update(t, step)
            # final checkpoint (so a longer t_end can be resumed) unless one was just written
            if last_ckpt_t != t:
                checkpoint(out / "checkpoint.npz", state, t, step, self.dt, integ.history(),
                           {e.name: e.index for e in events}, model.solver_state())
            status = "completed"
        except InstabilityError:
            status = "unstable"
            raise
        except KeyboardInterrupt:
            status = "interrupted"
            raise
        finally:
            progress.close(t, step)
            try:
                if vtk is not None:
                    vtk.sync()
                    mvtk.sync()
            finally:
                diag.close()
            wall = wall_before + time.perf_counter() - wall0
            self.wall_s = wall
            if status == "completed":
                self.summary = summarise(out, sc, steps=step, wall_s=wall, V0=self.V0,
                                         evaluations=integ.evaluations)
                if self.initial_state_from is not None:
                    self.summary["initial_state_from"] = str(self.initial_state_from)
                write_json_atomic(out / "summary.json", self.summary)
                if not self.quiet:
                    s, fin = self.summary, self.summary["final"]
                    fmt = lambda v: "nan" if v is None else f"{v:.4g}"  # noqa: E731
                    progress.log(f"done: t = {t:g}, {step} steps, {wall:.1f} s wall "
                                 f"({1e3 * s['wall_per_step_s']:.3g} ms/step); "
                                 f"theta = {fmt(fin['theta_deg'])} deg, D = {fmt(fin['taylor_deformation'])}, "
                                 f"[eta] = {fmt(fin['intrinsic_viscosity'])}; summary in {out / 'summary.json'}")
        return self.summary

    # --------------------------------------------------------------- observers
    def _record(self, state, t, dt) -> dict:
        from capsule_fem.post.shape import (
            inclination_angle,
            orientation_angles,
            particle_stress,
            taylor_deformation,
        )

        model = self.model
        tri = model.triangles
        nodes = model.nodes(state)
        f, u = model.observe(nodes, t)
        theta, phi = orientation_angles(nodes, tri)
        e = model.membrane.energy(nodes)
        e_shear = e.get("tension", e["shear"]) if model.is_drop else e["shear"]
        e_bend = e.get("bending", 0.0)
        vol = enclosed_volume(nodes, tri)
        return {
            "t": float(t),
            "theta_deg": theta,
            "phi_deg": phi,
            "taylor_deformation": taylor_deformation(nodes, tri),
            "inclination_deg": inclination_angle(nodes, tri),
            "volume": vol,
            "area": surface_area(nodes, tri),
            "energy_shear": float(e_shear),
            "energy_bending": float(e_bend),
            # the adaptive step at this state (dt_factor Ca l_min, capped), not the
            # shortened step that landed on this record's time
            "dt": float(adaptive_dt(model.shortest_edge(state), model.capillary_number,
                                    self.scene.time.dt_factor, model.bending_modulus,
                                    self.scene.time.bending_dt_factor, self.scene.time.max_dt)),
            # relative volume change per unit time since t = 0 (0 at t = 0)
            "volume_drift_rate": (vol / self.V0 - 1.0) / t if t > 0 else 0.0,
            "particle_stress": particle_stress(nodes, tri, f, u, model.viscosity_ratio),
            "markers": np.array(model.markers(state)),
            "_energy_total": float(e_shear + e_bend),
        }

    def _write_vtk(self, vtk, mvtk, state, t):
        model = self.model
        nodes = model.nodes(state)
        f, u = model.observe(nodes, t)
        mem = model.membrane
        pt = mem.principal_tensions(nodes)
        vtk.write(t, nodes, model.triangles,
                  point_data={"velocity": u, "force_density": f,
                              "mean_curvature": mem.mean_curvature(nodes)},
                  cell_data={"tension_1": pt[:, 0], "tension_2": pt[:, 1]})
        mk = np.array(model.markers(state))
        mvtk.write(t, mk, None, point_data={"marker_id": np.arange(len(mk), dtype=float)})


# wall seconds between block writes of diagnostics rows and VTK collection listings
_OUTPUT_FLUSH_S = 2.0

# orientation angles are NaN by design for a round shape (no long axis); everything else
# in a diagnostics record must be finite
_MAY_BE_NAN = ("theta_deg", "phi_deg", "inclination_deg")


def _check_record_finite(rec: dict, t: float) -> None:
    """InstabilityError naming the first non-finite field of a diagnostics record."""
    for k, v in rec.items():
        if k not in _MAY_BE_NAN and not np.all(np.isfinite(np.asarray(v, float))):
            raise InstabilityError(f"non-finite {k} in the diagnostics record", t)


# temporary names of the atomic writers (checkpoint, scene.toml, io's HDF5 rebuild,
# JSON, VTK frames and collections): a leftover is from a writer that was killed
_STALE = (".*.npz.tmp-*", ".scene.toml.tmp-*", ".diagnostics.h5.tmp*", ".summary.json.*",
          "vtk/.tmp_*.vtp", "vtk/.*.pvd.tmp*")


def _remove_stale_temporaries(out: Path) -> None:
    remove_stale_temporaries(out)
    for pattern in _STALE[1:]:
        for p in out.glob(pattern):
            try:
                p.unlink()
            except OSError:  # pragma: no cover - vanished or a directory: harmless
                pass


def summarise(out, scene: Scene, steps: int, wall_s: float, V0: float, evaluations: int = 0) -> dict:
    """summary.json content from the diagnostics file (so resumed runs cover all of it)."""
    from capsule_fem.post.shape import intrinsic_viscosity_and_normal_stresses
    from capsule_fem.rundir.diagnostics import read_diagnostics

    d = read_diagnostics(Path(out) / "diagnostics.h5")
    t = np.asarray(d["t"])
    eta, n1, n2 = intrinsic_viscosity_and_normal_stresses(np.asarray(d["particle_stress"]))
    series = {"theta_deg": d["theta_deg"], "phi_deg": d["phi_deg"],
              "taylor_deformation": d["taylor_deformation"], "inclination_deg": d["inclination_deg"],
              "intrinsic_viscosity": eta, "N1": n1, "N2": n2}
    window = scene.output.average_window
    t_last = float(t[-1])
    sel = t >= t_last - window - _EVENT_TOL
    final, avg = {}, {}
    for k, y in series.items():
        y = np.asarray(y, float)
        final[k] = float(y[-1])
        ys, ts = y[sel], t[sel]
        if len(ts) > 1 and np.isfinite(ys).all():
            avg[k] = float(np.trapezoid(ys, ts) / (ts[-1] - ts[0]))
        else:
            avg[k] = float(np.nanmean(ys)) if np.isfinite(ys).any() else float("nan")
    vol = np.asarray(d["volume"], float) / V0 - 1.0
    drift_rate = float(np.polyfit(t, vol, 1)[0]) if len(t) > 1 else 0.0
    return _clean({
        "parameters": scene_to_dict(scene),
        "steps": int(steps),
        "velocity_evaluations_this_segment": int(evaluations),
        "t_final": t_last,
        "records": int(len(t)),
        "wall_s": float(wall_s),
        "wall_per_step_s": float(wall_s / steps) if steps else float("nan"),
        "final": final,
        "time_averaged": avg,
        "average_window": {"requested": window, "from": float(t[sel][0]), "to": t_last},
        "volume": {"initial": V0, "final_relative_change": float(vol[-1]),
                   "max_abs_relative_change": float(np.abs(vol).max()),
                   "drift_per_unit_time": drift_rate,
                   "correction": scene.time.volume_correction},
    })


def run(scene: Scene, out_dir=None, *, resume=False, force=False, quiet=False, stream=None,
        on_record=None, initial_state_from=None) -> dict:
    """Run (or resume) the scene; returns the summary dict (also in DIR/summary.json).

    Raises :class:`RunError` before writing anything if the output directory holds a
    run and neither ``resume`` nor ``force`` is given, or if ``resume`` finds a
    checkpoint of a different scene; :class:`~capsule_fem.stepping.guards.InstabilityError`
    when the integration fails (after saving ``DIR/last_good.npz``).
    ``initial_state_from``: start from another run's final state (see :class:`Run`).
    """
    return Run(scene, out_dir, resume=resume, force=force, quiet=quiet, stream=stream,
               on_record=on_record, initial_state_from=initial_state_from).execute()
