"""One segment of a run: from its start (t = 0, or the checkpoint it resumes) to t_end.

Each step: the adaptive dt (landing exactly on the next observer time), the integrator
step, the guards; then the observers due at the new time.  With ``time.tolerance > 0`` the
dt is the error controller's (capsule_fem.stepping.control), capped by the same stability
limits, and the distance to the next observer time is split into equal steps.  A failing step saves the state
before it as ``last_good.npz``; a failing observer saves the last recorded state.

Where it applies (capsule_fem.model.fast_step: an elastic capsule, AB2 with the fixed rule or
error control, the direct formulation with the dense backend, any lambda), the steps between two events run in one compiled call
(:class:`~capsule_fem.model.fast_step.CompiledLoop`) with bitwise the results of
:meth:`Segment._step`; Python then fires the observers as before.  ``CAPSULE_FEM_LOOP=python``
(or ``Segment.loop = "python"``) forces the Python loop.
"""
from __future__ import annotations

import math
import time
import warnings
from typing import NamedTuple

import numpy as np

from capsule_fem.mesh.surface import enclosed_volume, surface_area
from capsule_fem.model.fast_step import CompiledLoop
from capsule_fem.rundir.atomic import write_json_atomic
from capsule_fem.rundir.checkpoint import save_checkpoint
from capsule_fem.rundir.names import (
    CAPSULE_SERIES,
    CHECKPOINT,
    DIAGNOSTICS,
    LAST_GOOD,
    MARKER_SERIES,
    SUMMARY,
    VTK_DIR,
)
from capsule_fem.stepping.control import land_in_equal_steps
from capsule_fem.stepping.guards import Guards, InstabilityError
from capsule_fem.stepping.integrators import StepRejected, make_integrator
from capsule_fem.stepping.timestep import land_on_event, time_step

from .advice import advise
from .events import EVENT_TOL
from .observers import Checkpoints, Diagnostics, VTKFrames
from .progress import LongRunWarning, Progress, long_run_warning
from .summary import summarise

__all__ = ["Segment", "Snapshot", "OUTPUT_FLUSH_S"]

# wall seconds between block writes of diagnostics rows and VTK collection listings
OUTPUT_FLUSH_S = 2.0

# the compiled loop hands back to Python (progress, Ctrl-C) after about this much wall time
# even when no event is due
COMPILED_CHUNK_S = 0.25


class Snapshot(NamedTuple):
    """Everything a checkpoint holds: the state and what continues it bit for bit."""

    state: np.ndarray
    t: float
    step: int
    dt: float
    history: dict
    events: dict          # observer name -> next firing index
    solver_w: object      # the Stokes solver's warm start (None at lambda = 1)


class Segment:
    """One execution of a :class:`Run`: from its start (t = 0 or the checkpoint) to t_end.

    Holds the integrator, the guards, the observers and the open output files; ``state``,
    ``t``, ``step`` and ``dt`` are mirrored on the run (``run.t`` ...) for callbacks.

    ``loop``: "auto" (the compiled loop where capsule_fem.model.fast_step supports the scene),
    "compiled" (an error where it does not) or "python"; None (the default) reads
    $CAPSULE_FEM_LOOP (unset: "auto")."""

    loop = None

    def __init__(self, run):
        self.run, self.scene, self.model, self.out = run, run.scene, run.model, run.out
        sc, model = self.scene, self.model
        tri = model.triangles
        x0 = model.reference.points
        self.V0 = run.V0 = enclosed_volume(x0, tri)
        self.A0 = run.A0 = surface_area(x0, tri)
        self.tolerance = float(sc.time.tolerance)
        self.integ = make_integrator(sc.time.scheme, error_control=self.tolerance > 0)
        if self.integ.needs_jacobian:     # a linearly implicit scheme: the model's stiff part
            self.integ.stiff = model.stiff_jacobian
            self.integ.precondition = model.stiff_preconditioner
        if self.tolerance > 0:
            # the error norm over the membrane nodes: a drop's separately tracked markers
            # are passive (and re-projected onto the surface after every step)
            self.integ.error_rows = model.n_nodes
        self.limits = {}      # error control: how many steps each limit set (summary)
        self.rejected_steps = 0   # steps refused by an a-posteriori error estimate
        self.guards = Guards(tri, self.V0, self.A0, sc.time.max_volume_change,
                             sc.time.max_area_change, sc.time.max_energy, sc.time.dt_factor)
        # the compiled inner loop, or None for the Python one (capsule_fem.model.fast_step)
        self.compiled = CompiledLoop.build(sc, model, self.guards, self.loop)
        self._chunk = 16      # steps per compiled call when no event comes first (adapted)
        # output.interpolate_diagnostics: records from the steps' dense output (the error
        # controller's history, or ABM4's corrector: the scene allows it only there)
        self.interpolate = bool(sc.output.interpolate_diagnostics)
        self._crossed = None  # (state, t) at the start of the last step, when it passed a record
        self._start_state()
        self._open_outputs()

    # ------------------------------------------------------------------ set-up
    def _start_state(self) -> None:
        run, model = self.run, self.model
        if run.resume:
            ck = run.resume_checkpoint
            self.state, self.t, self.step, self.dt = ck["state"], ck["t"], ck["step"], ck["dt"]
            self.integ.restore(self.integ.checkpoint_history(ck["history"], ck["arrays"]))
            model.restore_solver_state(ck["arrays"].get("solver_w"))
            self.wall_before = ck["wall_s"]
            self._resume_events = ck["events"]
        else:
            self.state = (model.initial_state() if run.initial_state is None
                          else run.initial_state.copy())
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
                        arrays={"solver_w": snap.solver_w, **self.integ.checkpoint_arrays(snap.history)})
        if name == CHECKPOINT:
            self.last_checkpoint_t = snap.t

    def fire(self, t: float) -> None:
        """The observers due at ``t``, in order (diagnostics, VTK, checkpoint)."""
        for ob in self.observers:
            if ob.schedule.due(t):
                ob.fire(self, t)

    def _mirror(self) -> None:
        self.run.t, self.run.step, self.run.dt = self.t, self.step, self.dt

    # ------------------------------------------------- events and interpolated records
    def _event_times(self) -> tuple[float, float]:
        """(the time the next steps land on, the next record time they may pass): without
        interpolation the diagnostics are landed on like every observer (and the second is
        inf); with it, they are passed (a step with no polynomial, Heun's first, stops on a
        record it would pass: :meth:`_step`)."""
        t_end = self.scene.time.t_end
        if not self.interpolate:
            return min([ob.schedule.next_time for ob in self.observers] + [t_end]), math.inf
        t_land = min([ob.schedule.next_time for ob in self.observers[1:]] + [t_end])
        return t_land, self.observers[0].schedule.next_time

    @property
    def _record_margin(self) -> float:
        """How close before a record time a step may end and count as passing it (the event
        tolerance of the record interval, as for landing)."""
        return EVENT_TOL * self.observers[0].schedule.every

    def _fire_crossed(self, lands: bool) -> None:
        """The records whose times the last step passed, from its dense output; one at the
        step's end too when the step did not land there (it ended on it by chance)."""
        if self._crossed is None:
            return
        (x_old, t_old), self._crossed = self._crossed, None
        diag = self.observers[0]
        sched = diag.schedule
        close = self._record_margin
        while sched.due(self.t) and not (lands and sched.next_time >= self.t - close):
            t_r = sched.next_time
            state = self.integ.dense_state(x_old, t_r - t_old)
            if state is None:      # cannot happen: the loop lands where there is no polynomial
                raise RuntimeError(f"no dense output for the record at t = {t_r:g}")
            diag.fire_interpolated(self, t_r, state)

    # ------------------------------------------------------------------- loop
    def _step(self) -> bool:
        """One time step, landing on the next event; True if it landed on one."""
        model, state, t = self.model, self.state, self.t
        nodes = model.nodes(state)
        cap, cap_limit = self._cap(state)
        t_ev0, t_cross = self._event_times()
        # what the step changes, kept for last_good.npz (the event indices it does not change)
        history, solver_w = self.integ.history(), model.solver_state()
        while True:
            t_ev = t_ev0
            if self.tolerance > 0.0:
                # v_n first: the Adams schemes' error estimate depends on h through a known
                # polynomial, so their controller picks h before the step (no rejections);
                # a scheme whose estimate comes after the step may refuse it (StepRejected,
                # having chosen the shorter step to take instead)
                v = self.integ.velocity_at(model.state_velocity, state, t)
                dt_ad, limit = self.integ.propose(cap, cap_limit, v, self.tolerance)
                h, lands = land_in_equal_steps(t, dt_ad, t_ev)
            else:
                limit = cap_limit
                h, lands = land_on_event(t, cap, t_ev)
            close = self._record_margin
            if t + h >= t_cross - close and not self.integ.can_interpolate:
                # no polynomial to interpolate with (Heun's step): end on the record instead, and
                # only this step is shorter (the steps do not depend on the record times)
                h, lands, t_ev = t_cross - t, True, t_cross
            try:
                new = self.integ.step(model.state_velocity, state, t, h)
                t_new = t_ev if lands else t + h
                self.guards.check(model.nodes(new), nodes, t_new)
            except StepRejected:
                self.rejected_steps += 1
                continue
            except InstabilityError as exc:
                self.checkpoint(LAST_GOOD, Snapshot(state, t, self.step, self.dt, history,
                                                    self.event_indices(), solver_w))
                raise self._explain(exc, limit) from None
            break
        if self.tolerance > 0.0:
            self.limits[limit] = self.limits.get(limit, 0) + 1
        self.state, self.t = model.project_markers(new), t_new
        self.step += 1
        self.dt = h
        self._mirror()
        if t_new >= t_cross - close:
            self._crossed = (state, t)
        return lands

    def _advance(self, t_stop: float) -> bool:
        """Compiled steps up to the next event (or ``t_stop``, or about COMPILED_CHUNK_S of
        wall time); True if the last one landed on the event.  A step a guard would fail is
        repeated by :meth:`_step`, which raises as the Python loop does."""
        if self.interpolate and not self.integ.can_interpolate:
            return self._step()     # Heun's step, which may stop on a record: as _step takes it
        t_ev, t_cross = self._event_times()
        w0 = time.perf_counter()
        # the diagnostics just solved for this state: the first step takes that velocity
        # instead of solving again (one solve fewer per record, same bits)
        observed = self.model.observed_state_velocity(self.state, self.t)
        v_first, undo = observed if observed is not None else (None, None)
        close = self._record_margin
        state, t, steps, h, lands, guard = self.compiled.advance(self.state, self.t, t_ev, t_stop,
                                                                 self._chunk, self.integ, v_first,
                                                                 t_cross=t_cross - close)
        if guard and steps == 0 and undo is not None:
            undo()      # the Python step repeats this one from the observation, as without it
        for name, count in self.compiled.limits_taken().items():
            self.limits[name] = self.limits.get(name, 0) + count
        if steps:
            self.state, self.t, self.step, self.dt = state, t, self.step + steps, h
            self._mirror()
            if self.compiled.crossed:      # the last step passed a record: its start
                self._crossed = (self.compiled.x_old.copy(), self.compiled.t_old)
            per_step = (time.perf_counter() - w0) / steps
            self._chunk = max(1, min(100_000, int(COMPILED_CHUNK_S / max(per_step, 1e-7))))
        if guard:
            return self._step()
        return lands

    def _explain(self, exc: InstabilityError, limit: str | None) -> InstabilityError:
        """The error to raise: the guard's cause with the scene key to change
        (capsule_fem.run.advice).  ``limit`` None: a guard at a record (the energy), not
        at a step; under the fixed rule the cap that sets dt at the current state is known,
        and so it is at the first (``"start"``) steps under error control."""
        sc = self.scene
        # the first steps of error control take a fraction of the caps: the binding cap's
        if (limit is None and not self.tolerance > 0.0) or limit == "start":
            limit = self._cap(self.state).limit
        return advise(exc, sc, limit)

    def _cap(self, state):
        """The stability caps' step at ``state`` and the cap that sets it
        (capsule_fem.stepping.timestep.time_step)."""
        tm, model = self.scene.time, self.model
        return time_step(model.shortest_edge(state), model.capillary_number, tm.dt_factor,
                         model.bending_modulus, tm.bending_dt_factor, tm.max_dt)

    def execute(self) -> dict:
        run, sc, model, out = self.run, self.scene, self.model, self.out
        # the cost of a run far longer than intended (e.g. a mistyped Ca), before the bar and
        # the first step: a warning, not an error, so on stderr also when quiet (as the
        # Stokes solver's), and the run goes on
        long_run = long_run_warning(sc, model, self.state, self.t)
        if long_run is not None:
            warnings.warn(long_run, LongRunWarning, stacklevel=3)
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
                lands = self._advance(t_end - tol_end) if self.compiled is not None else self._step()
                if lands or self._crossed is not None:
                    try:
                        self._fire_crossed(lands)
                        if lands:
                            self.fire(self.t)
                    except InstabilityError as exc:
                        if self.last_good is not None:
                            self.checkpoint(LAST_GOOD, self.last_good)
                        raise self._explain(exc, None) from None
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
        if self.tolerance > 0.0:
            # what set the error-controlled steps of this segment (tolerance, growth, shrink,
            # start, shear, bending, max_dt), counted before landing on events
            run.summary["step_limits"] = dict(sorted(self.limits.items()))
        if self.integ.needs_jacobian:
            # a linearly implicit scheme: its refused steps and its linear solves' work
            run.summary["rejected_steps"] = self.rejected_steps
            run.summary["krylov_iterations"] = int(getattr(self.integ, "krylov_iterations", 0))
        if run.initial_state_from is not None:
            run.summary["initial_state_from"] = str(run.initial_state_from)
        write_json_atomic(out / SUMMARY, run.summary)
        if not run.quiet:
            s, fin = run.summary, run.summary["final"]
            fmt = lambda v: "nan" if v is None else f"{v:.4g}"  # noqa: E731
            progress.log(f"done: t = {self.t:g}, {self.step} steps, {wall:.1f} s wall "
                         f"({1e3 * s['wall_per_step_s']:.3g} ms/step); "
                         f"theta = {fmt(fin['theta_deg'])} deg, D = {fmt(fin['taylor_deformation'])}, "
                         f"{self._rheology_text(fin, fmt)}; summary in {out / SUMMARY}")

    @staticmethod
    def _rheology_text(final: dict, fmt) -> str:
        """The flow's own viscosity for the closing line ([eta] in shear, [eta_P] in planar
        extension; summary.json holds null for the other flow's keys)."""
        if final.get("intrinsic_viscosity") is None and "intrinsic_extensional_viscosity" in final:
            return f"[eta_P] = {fmt(final['intrinsic_extensional_viscosity'])}"
        return f"[eta] = {fmt(final.get('intrinsic_viscosity'))}"
