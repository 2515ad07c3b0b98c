"""The time loop: scene -> model -> integrator -> observers (diagnostics, VTK, checkpoints).

The files of the run directory ``DIR`` (``output.dir`` or ``--out``) are listed in
:mod:`capsule_fem.rundir.names`; observers are in :mod:`capsule_fem.run.observers`.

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

import math
import shutil
import sys
import time
from pathlib import Path
from typing import NamedTuple

import numpy as np

from capsule_fem.mesh.surface import enclosed_volume, surface_area
from capsule_fem.model.model import Model, build_model
from capsule_fem.model.scene import (
    RESUMABLE_CHANGES,
    Scene,
    SceneError,
    scene_differences,
    scene_from_toml,
    scene_to_toml,
)
from capsule_fem.rundir.atomic import (
    remove_stale_temporaries,
    write_json_atomic,
    write_text_atomic,
)
from capsule_fem.rundir.checkpoint import (
    CheckpointError,
    load_checkpoint,
    save_checkpoint,
)
from capsule_fem.rundir.lock import DirectoryInUse, DirectoryLock
from capsule_fem.rundir.names import (
    CAPSULE_SERIES,
    CHECKPOINT,
    DIAGNOSTICS,
    LAST_GOOD,
    LOCK,
    MARKER_SERIES,
    RUN_FILES,
    SCENE,
    SUMMARY,
    VTK_DIR,
)
from capsule_fem.stepping.guards import Guards, InstabilityError
from capsule_fem.stepping.integrators import make_integrator
from capsule_fem.stepping.timestep import adaptive_dt, land_on_event

from .events import EVENT_TOL
from .observers import Checkpoints, Diagnostics, VTKFrames
from .progress import Progress
from .summary import summarise

__all__ = ["run", "RunError", "Run", "Segment", "Snapshot", "summarise", "RUN_FILES", "LOCK_FILE"]

LOCK_FILE = LOCK  # 0.1 name

# wall seconds between block writes of diagnostics rows and VTK collection listings
OUTPUT_FLUSH_S = 2.0


class RunError(ValueError):
    """A run cannot start (existing output without --resume, scene mismatch on resume...)."""


class Snapshot(NamedTuple):
    """Everything a checkpoint holds: the state and what continues it bit for bit."""

    state: np.ndarray
    t: float
    step: int
    dt: float
    history: dict
    events: dict          # observer name -> next firing index
    solver_w: object      # the Stokes solver's warm start (None at lambda = 1)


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
        self._lock = DirectoryLock(self.out)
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
        try:
            self._lock.acquire(create)
        except DirectoryInUse as exc:
            raise RunError(str(exc)) from None

    def _release_lock(self) -> None:
        self._lock.release()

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
            ck = src / CHECKPOINT if src.is_dir() else src
            try:
                self._initial_state = load_checkpoint(ck)["state"]
            except CheckpointError as exc:
                raise RunError(f"initial state: {exc}") from None
        if self.resume:
            ck = out / CHECKPOINT
            if not ck.is_file():
                self._restart_before_first_checkpoint(ck)
                return
            self._checkpoint = load_checkpoint(ck)
            try:
                old = scene_from_toml(self._checkpoint["scene_toml"], source=str(ck))
            except SceneError as exc:
                raise RunError(f"--resume: the checkpoint's scene is invalid: {exc}") from None
            diff = scene_differences(self.scene, old)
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
        started = self.out / SCENE
        if not started.is_file() or (self.out / SUMMARY).exists():
            raise RunError(f"--resume: {ck} not found; nothing to resume (run without --resume)")
        try:
            old = scene_from_toml(started.read_text(), source=str(started))
        except (SceneError, UnicodeDecodeError, OSError) as exc:
            raise RunError(f"--resume: {ck} not found and {started} is unreadable ({exc}); "
                           "start again with --force") from None
        diff = scene_differences(self.scene, old)
        if diff:
            raise RunError(f"--resume: {ck} not found, and the scene differs from {started} in "
                           + "; ".join(diff) + "; start again with --force or choose another --out")
        self.resume, self.force, self.restarted = False, True, True

    # --------------------------------------------------------------- main loop
    def execute(self) -> dict:
        """Run to ``time.t_end``; returns the summary.  Raises RunError for a failed
        write (OSError: full disk, read-only directory) or a directory in use."""
        try:
            self._open_directory()
            return Segment(self).execute()
        except OSError as exc:
            where = exc.filename or self.out
            why = exc.strerror or str(exc) or type(exc).__name__
            raise RunError(f"cannot write the output in {self.out} ({where}: {why}); files already "
                           "written are complete (checkpoints are replaced atomically); free space "
                           "or fix the directory, then --resume") from None
        finally:
            self._release_lock()

    def _open_directory(self) -> None:
        """Lock DIR, clear what killed writers left (and the old run with --force), write
        DIR/scene.toml."""
        out = self.out
        out.mkdir(parents=True, exist_ok=True)
        self._acquire_lock(create=True)
        self._lock.write_pid()
        remove_stale_temporaries(out)  # left by a writer killed mid-write; we hold the lock
        if not self.resume and self.force and out.is_dir():
            for n in RUN_FILES:
                p = out / n
                if p.is_dir():
                    shutil.rmtree(p)
                elif p.exists():
                    p.unlink()
        self.scene_toml = scene_to_toml(self.scene)
        write_text_atomic(out / SCENE, self.scene_toml)


class Segment:
    """One execution of a :class:`Run`: from its start (t = 0 or the checkpoint) to t_end.

    Holds the integrator, the guards, the observers and the open output files; ``state``,
    ``t``, ``step`` and ``dt`` are mirrored on the run (``run.t`` ...) for callbacks."""

    def __init__(self, run: Run):
        self.run, self.scene, self.model, self.out = run, run.scene, run.model, run.out
        sc, model = self.scene, self.model
        tri = model.triangles
        x0 = model.reference.points
        self.V0 = run.V0 = enclosed_volume(x0, tri)
        self.A0 = run.A0 = surface_area(x0, tri)
        self.integ = make_integrator(sc.time.scheme)
        self.guards = Guards(tri, self.V0, self.A0, sc.time.max_volume_change,
                             sc.time.max_area_change, sc.time.max_energy, sc.time.dt_factor)
        self._start_state()
        self._open_outputs()

    # ------------------------------------------------------------------ set-up
    def _start_state(self) -> None:
        run, model = self.run, self.model
        if run.resume:
            ck = run._checkpoint
            self.state, self.t, self.step, self.dt = ck["state"], ck["t"], ck["step"], ck["dt"]
            self.integ.restore(ck["history"])
            model.restore_solver_state(ck["arrays"].get("solver_w"))
            self.wall_before = ck["wall_s"]
            self._resume_events = ck["events"]
        else:
            self.state = (model.initial_state() if run._initial_state is None
                          else run._initial_state.copy())
            self.t, self.step, self.dt = 0.0, 0, 0.0
            self.wall_before = 0.0
            self._resume_events = None

    def _open_outputs(self) -> None:
        """The observers and their files.  Rows and frames are written in blocks every
        OUTPUT_FLUSH_S of wall time and before every checkpoint (a resume keeps only what
        precedes its checkpoint): per-record writes would cost an HDF5 write and a growing
        collection rewrite each."""
        from capsule_fem.rundir.diagnostics import DiagnosticsFile
        from capsule_fem.rundir.vtk import VTKSeries

        sc, out, resume = self.scene, self.out, self.run.resume
        self.diagnostics_file = DiagnosticsFile(out / DIAGNOSTICS, "a" if resume else "w",
                                                attrs={"scene_toml": self.run.scene_toml},
                                                flush_every_s=OUTPUT_FLUSH_S)
        self.observers = [Diagnostics(sc.output.diagnostics_every, self.diagnostics_file,
                                      self.run.on_record)]
        self.frames = None
        if sc.output.vtk_every > 0:
            self.frames = VTKFrames(sc.output.vtk_every,
                                    VTKSeries(out / VTK_DIR, CAPSULE_SERIES, list_every_s=OUTPUT_FLUSH_S),
                                    VTKSeries(out / VTK_DIR, MARKER_SERIES, list_every_s=OUTPUT_FLUSH_S))
            self.observers.append(self.frames)
        if sc.output.checkpoint_every > 0:
            self.observers.append(Checkpoints(sc.output.checkpoint_every))
        if resume:
            for ob in self.observers:
                if ob.name in self._resume_events and ob is not self.frames:
                    ob.schedule.index = int(self._resume_events[ob.name])
            if self.frames is not None:  # vtk_every may change on resume
                every = self.frames.schedule.every
                self.frames.schedule.index = int(math.floor(self.t / every + EVENT_TOL)) + 1
            self.diagnostics_file.truncate_after(self.t)
            if self.frames is not None:
                self.frames.capsule.truncate_after(self.t)
                self.frames.markers.truncate_after(self.t)
        self.last_checkpoint_t = self.t if resume else None
        self.last_good = None

    # ------------------------------------------------------------- snapshots
    def event_indices(self) -> dict:
        return {ob.name: ob.schedule.index for ob in self.observers}

    def snapshot(self, t: float) -> Snapshot:
        """The state at observer time ``t`` (the step and dt of the loop now)."""
        return Snapshot(self.state, t, self.step, self.dt, self.integ.history(),
                        self.event_indices(), self.model.solver_state())

    def remember_good(self, t: float) -> None:
        self.last_good = self.snapshot(t)

    def flush_outputs(self) -> None:
        self.diagnostics_file.flush()
        if self.frames is not None:
            self.frames.sync()

    def checkpoint(self, name: str, snap: Snapshot) -> None:
        """Write DIR/name (checkpoint.npz or last_good.npz) after flushing the outputs."""
        self.flush_outputs()
        save_checkpoint(self.out / name, state=snap.state, t=snap.t, dt=snap.dt, step=snap.step,
                        scene_toml=self.run.scene_toml, history=snap.history, events=snap.events,
                        wall_s=self.wall_before + time.perf_counter() - self.wall0,
                        arrays={"solver_w": snap.solver_w})
        if name == CHECKPOINT:
            self.last_checkpoint_t = snap.t

    def fire(self, t: float) -> None:
        """The observers due at ``t``, in order (diagnostics, VTK, checkpoint)."""
        for ob in self.observers:
            if ob.schedule.due(t):
                ob.fire(self, t)

    def _mirror(self) -> None:
        self.run.t, self.run.step, self.run.dt = self.t, self.step, self.dt

    # ------------------------------------------------------------------- loop
    def _step(self) -> bool:
        """One time step, landing on the next event; True if it landed on one."""
        sc, model, state, t = self.scene, self.model, self.state, self.t
        nodes = model.nodes(state)
        l_min = model.shortest_edge(state)
        dt_ad = adaptive_dt(l_min, model.capillary_number, sc.time.dt_factor,
                            model.bending_modulus, sc.time.bending_dt_factor, sc.time.max_dt)
        t_ev = min([ob.schedule.next_time for ob in self.observers] + [sc.time.t_end])
        h, lands = land_on_event(t, dt_ad, t_ev)
        before = Snapshot(state, t, self.step, self.dt, self.integ.history(),
                          self.event_indices(), model.solver_state())
        try:
            new = self.integ.step(model.state_velocity, state, t, h)
            t_new = t_ev if lands else t + h
            self.guards.check(model.nodes(new), nodes, t_new)
        except InstabilityError as exc:
            self.checkpoint(LAST_GOOD, before)
            raise self._explain(exc, dt_ad, l_min) from None
        self.state, self.t = model.project_markers(new), t_new
        self.step += 1
        self.dt = h
        self._mirror()
        return lands

    def _explain(self, exc: InstabilityError, dt_ad: float, l_min: float) -> InstabilityError:
        """The error to raise: with a suggested dt_factor, or the bending factor when the
        bending cap set this step."""
        sc, model = self.scene, self.model
        if exc.suggested_dt_factor is None:   # raised inside the integrator
            exc = InstabilityError(exc.cause, exc.t, 0.5 * sc.time.dt_factor, exc.hint)
        if dt_ad < sc.time.dt_factor * model.capillary_number * l_min * (1 - 1e-12) \
                and model.bending_modulus > 0:
            return InstabilityError(exc.cause, exc.t, exc.suggested_dt_factor,
                                    "(the bending limit set dt here: try time.bending_dt_factor = "
                                    f"{0.5 * sc.time.bending_dt_factor:.3g})")
        return exc

    def execute(self) -> dict:
        run, sc, model, out = self.run, self.scene, self.model, self.out
        progress = Progress(sc.time.t_end, self.t, run.quiet, sc.output.log_every_s, run.stream)
        if not run.quiet:
            progress.log(("resuming " if run.resume else
                          "no checkpoint yet, starting again " if run.restarted else "starting ")
                         + f"{out} at t = {self.t:g}")
            progress.log(model.describe(sc.time.scheme, model.measure_velocity_cost()))
        self.wall0 = time.perf_counter()
        self._mirror()
        t_end = sc.time.t_end
        status = "failed"
        try:
            if not run.resume:
                self.fire(self.t)
            progress.start(self.step)
            tol_end = EVENT_TOL * max(t_end, 1.0)
            while self.t < t_end - tol_end:
                if self._step():
                    try:
                        self.fire(self.t)
                    except InstabilityError:
                        if self.last_good is not None:
                            self.checkpoint(LAST_GOOD, self.last_good)
                        raise
                progress.update(self.t, self.step)
            # final checkpoint (so a longer t_end can be resumed) unless one was just written
            if self.last_checkpoint_t != self.t:
                self.checkpoint(CHECKPOINT, self.snapshot(self.t))
            status = "completed"
        except InstabilityError:
            status = "unstable"
            raise
        except KeyboardInterrupt:
            status = "interrupted"
            raise
        finally:
            progress.close(self.t, self.step)
            try:
                if self.frames is not None:
                    self.frames.sync()
            finally:
                self.diagnostics_file.close()
            run.wall_s = self.wall_before + time.perf_counter() - self.wall0
            if status == "completed":
                self._finish(progress)
        return run.summary

    def _finish(self, progress: Progress) -> None:
        run, out = self.run, self.out
        wall = run.wall_s
        run.summary = summarise(out, self.scene, steps=self.step, wall_s=wall, V0=self.V0,
                                evaluations=self.integ.evaluations)
        if run.initial_state_from is not None:
            run.summary["initial_state_from"] = str(run.initial_state_from)
        write_json_atomic(out / SUMMARY, run.summary)
        if not run.quiet:
            s, fin = run.summary, run.summary["final"]
            fmt = lambda v: "nan" if v is None else f"{v:.4g}"  # noqa: E731
            progress.log(f"done: t = {self.t:g}, {self.step} steps, {wall:.1f} s wall "
                         f"({1e3 * s['wall_per_step_s']:.3g} ms/step); "
                         f"theta = {fmt(fin['theta_deg'])} deg, D = {fmt(fin['taylor_deformation'])}, "
                         f"[eta] = {fmt(fin['intrinsic_viscosity'])}; summary in {out / SUMMARY}")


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
