"""The compiled inner loop: AB2, AB3 or ABM4 steps of an elastic capsule, from t to the next
observer / checkpoint / progress event, in one Numba call.

What runs compiled (`capsule_fem.model._step_kernels.advance_ab2`), per step, exactly as the
Python loop (capsule_fem.run.loop.Segment._step) does it: the time-step rule
(``time_step``: dt_factor Ca l_min, the bending cap, max_dt) from the shortest edge, landing
on the event time (``land_on_event``), the membrane loads / Ca (the fused membrane kernel),
the Stokes velocity (at lambda = 1 the fused single-layer kernel; at lambda != 1 the same
single layer as right-hand side (filling the double layer's pair weights on the way), then
the deflated second-kind solve by the compiled GMRES
with the solver's warm start, extrapolated in time as StokesSolver._initial_guess does, held
in the loop and handed back), the volume-flux removal
when on, the AB2 update with its variable-step coefficients (Heun's first step when there is
no history), the oscillation guard and the per-step guards of Guards.check (non-finite,
degenerate, flipped and folded triangles, volume and area bounds).  Observers (and with them
the energy guard), checkpoints and progress stay in Python, at the event times, as today; the
first step after an observer's solve takes its velocity (``advance(..., v_first)``, from
Model.observed_state_velocity) instead of solving again, as the Python loop does.

Where it applies (:func:`unsupported`; anything else runs today's Python loop): an elastic
capsule (law skalak or neo-hookean, not a drop); ``time.scheme = "ab2"``, ``"ab3"`` or ``"abm4"`` (ABM4: two evaluations a step), with the fixed rule
or error control (``time.tolerance > 0``: v_n first, then the controller's step and the
landing in equal steps, by the kernels that capsule_fem.stepping.control calls); the default direct formulation, the dense backend and the "vertex"
single-layer rule, any viscosity ratio (:meth:`StokesSolver.compiled_single_layer` or
:meth:`~StokesSolver.compiled_second_kind` not None).
``CAPSULE_FEM_LOOP=python`` in the environment forces the Python loop everywhere
(``compiled`` makes an unsupported scene an error instead of a fallback; ``auto``, the default,
picks the compiled loop where it applies).

The results are bitwise those of the Python loop: the loop calls the same kernels and writes
the few numpy expressions between them (x + dt (b0 v + b1 v_prev), s / (8 pi) + u_inf, ...)
element by element in numpy's order (tests/test_compiled_step.py compares the two).  A guard
that trips stops the compiled loop before that step; the caller repeats the step in Python,
which raises the error with today's message and last_good.npz.  A GMRES solve that stops at
``max_iterations`` is handled the same way (the Python step repeats it and warns), and so is a
warm start restored from a checkpoint older than 0.3 (no call times; one Python step turns it
into the current form).
"""
from __future__ import annotations

import math
import os

import numpy as np

from capsule_fem.mesh.topology import edges

__all__ = ["LOOP_ENV", "CompiledLoop", "loop_choice", "unsupported"]

LOOP_ENV = "CAPSULE_FEM_LOOP"
_CHOICES = ("auto", "compiled", "python")


def loop_choice(choice: str | None = None) -> str:
    """"auto" (default), "compiled" or "python": ``choice`` if given, else $CAPSULE_FEM_LOOP."""
    c = (os.environ.get(LOOP_ENV, "auto") if choice is None else choice).strip().lower() or "auto"
    if c not in _CHOICES:
        raise ValueError(f"{LOOP_ENV} must be one of {_CHOICES}, got {c!r}")
    return c


def unsupported(scene, model) -> str | None:
    """Why the compiled loop does not apply to this scene and model (None: it does)."""
    if model.is_drop:
        return "a drop (membrane.law = \"tension\")"
    if scene.time.scheme not in ("ab2", "ab3", "abm4"):
        return f'time.scheme = "{scene.time.scheme}" (the compiled loop is AB2, AB3 or ABM4)'
    if model.solver.compiled_single_layer() is None and model.solver.compiled_second_kind() is None:
        return ("a Stokes solver other than the direct formulation with the dense backend and the "
                "vertex single-layer rule (another formulation, single-layer rule or backend)")
    return None


class CompiledLoop:
    """The compiled loop of one Segment: the kernel argument groups and work arrays, built
    once.  :meth:`advance` runs it from the segment's state to the next event."""

    def __init__(self, scene, model, guards):
        sc = scene.time
        n = model.n_nodes
        tri = np.ascontiguousarray(model.triangles, dtype=np.int64)
        self.n = n
        from capsule_fem.stepping import control
        self.rule = (float(model.capillary_number), float(sc.dt_factor), float(model.bending_modulus),
                     float(sc.bending_dt_factor), float(sc.max_dt), bool(model.volume_correction),
                     float(sc.tolerance), (float(control.SAFETY), float(control.GROW),
                                           float(control.SHRINK), float(control.START_FRACTION)),
                     {"ab3": 3, "abm4": 4}.get(sc.scheme, 2))
        self.limit_names = control.LIMIT_NAMES
        # the recent |d3| (AB3's controller) or |d4| (ABM4's) kept
        self._recent_size = (control.ABM4_MEDIAN_OF if sc.scheme == "abm4" else control.AB3_MEDIAN_OF) - 1
        self.limit_counts = np.zeros(len(control.LIMIT_NAMES), np.int64)
        from capsule_fem.stepping.compiled import OSCILLATION_RATIO, OSCILLATION_STEPS
        m = tri.shape[0]
        self._n_old, self._n_new = np.empty((m, 3)), np.empty((m, 3))
        self._guard_head = (tri, np.ascontiguousarray(edges(tri), dtype=np.int64),
                            float(guards.reference_volume), float(guards.reference_area),
                            float(guards.max_volume_change), float(guards.max_area_change),
                            float(OSCILLATION_RATIO), int(OSCILLATION_STEPS))
        self._guard = self._guard_head + (self._n_old, self._n_new, np.empty((n, 3)),
                                          np.zeros(4, np.int64))
        self.membrane = model.membrane.kernel_arguments()
        self.solver = model.solver
        self.stokes = model.solver.compiled_single_layer()
        self.second, self.mat = None, None
        if self.stokes is None:           # lambda != 1: the groups without the matrix, which
            second = model.solver.compiled_second_kind()   # may be None (matrix-free)
            self.second, self.mat = second[:11] + second[12:], second[11]
        self.work = tuple(np.zeros((n, 3)) for _ in range(11))
        # after advance: whether its last step passed t_cross, and that step's start
        self.crossed, self.x_old, self.t_old = False, self.work[10], 0.0
        self._no_first = np.zeros((n, 3))
        from capsule_fem.stepping.pece import ABM4_WINDOW
        self._no_window = (np.zeros(ABM4_WINDOW), np.zeros(ABM4_WINDOW), np.zeros(1, np.int64))
        n3 = 3 * n
        # the warm start: rows, times, (rows in use, rows saved), guess, solution, saved copies
        self.warm = (np.zeros((3, n3)), np.zeros(3), np.zeros(2, np.int64), np.zeros(n3), np.zeros(n3),
                     np.zeros((3, n3)), np.zeros(3))
        # the loop embeds parallel kernels: Numba's thread pool must be up before a cached
        # copy of it runs (loaded from the cache, nothing else starts it: a segfault otherwise)
        import numba
        numba.get_num_threads()
        from . import (
            _step_kernels,  # the membrane and Stokes kernels, on first use only
        )
        self._kernels = _step_kernels

    @classmethod
    def build(cls, scene, model, guards, choice: str | None = None):
        """The loop for this segment, or None for today's Python loop (the rule of
        :func:`unsupported` and :func:`loop_choice`)."""
        c = loop_choice(choice)
        if c == "python":
            return None
        why = unsupported(scene, model)
        if why is not None:
            if c == "compiled":
                raise ValueError(f"{LOOP_ENV}=compiled, but the compiled loop does not cover {why}")
            return None
        return cls(scene, model, guards)

    def advance(self, state, t, t_event, t_stop, max_steps, integrator, v_first=None,
                t_cross=math.inf):
        """Steps from (``state``, ``t``) as Segment._step would take them (see
        `capsule_fem.model._step_kernels.advance_ab2`), the integrator's history taken over
        and handed back.  Returns (new state (a new array), t, steps, dt of the last step,
        lands, guard): ``guard`` True when the next step would trip a guard (not taken).
        ``v_first``: d(state)/dt at (state, t) already evaluated, with the solver's warm start
        advanced past that solve (Model.observed_state_velocity), so that the first step does
        not solve again; the results are the same bit for bit.  ``t_cross``: stop after the
        step that ends at or after it too (a record time to interpolate, which is not landed
        on); :attr:`crossed` then says so, with that step's start in :attr:`x_old` (a work
        array, overwritten by the next call) at :attr:`t_old`."""
        self.crossed = False
        v_prev, dt_prev, dv_prev, streak, v_prev2, dt_prev2, *older = integrator.loop_state()
        # the error controllers' history: AB3's (v_prev3, dt_prev3, d3_recent), ABM4's with
        # (v_prev4, dt_prev4) after d4_recent
        controlled = bool(older)
        v_prev3, dt_prev3, d_recent = older[:3] if controlled else (None, None, None)
        v_prev4, dt_prev4 = older[3:5] if len(older) > 3 else (None, None)
        n = self.n
        if self.second is not None and not self._load_warm_start():
            return np.array(state), float(t), 0, 0.0, False, True   # a legacy warm start
        x = np.array(state, dtype=np.float64, order="C")
        vp = np.zeros((n, 3)) if v_prev is None else np.array(v_prev, dtype=np.float64, order="C")
        have_dv = dv_prev is not None
        dvp = np.array(dv_prev, dtype=np.float64, order="C") if have_dv else np.zeros((n, 3))
        vp2 = np.zeros((n, 3)) if v_prev2 is None else np.array(v_prev2, dtype=np.float64, order="C")
        vp3 = np.zeros((n, 3)) if v_prev3 is None else np.array(v_prev3, dtype=np.float64, order="C")
        vp4 = np.zeros((n, 3)) if v_prev4 is None else np.array(v_prev4, dtype=np.float64, order="C")
        dt4 = np.array([-1.0 if dt_prev4 is None else float(dt_prev4)])
        self.limit_counts[:] = 0
        # the recent |d3| or |d4| (newest first) and how many are in use, in and out of the kernel
        recent, count = np.zeros(self._recent_size), np.zeros(1, np.int64)
        if d_recent is not None:
            recent[:len(d_recent)] = d_recent
            count[0] = len(d_recent)
        hist = (vp, dvp, -1.0 if dt_prev is None else float(dt_prev), have_dv, int(streak),
                vp2, -1.0 if dt_prev2 is None else float(dt_prev2), self.limit_counts,
                vp3, -1.0 if dt_prev3 is None else float(dt_prev3), recent, count,
                *self._oscillation_window(integrator), vp4, dt4)
        (t_new, steps, h, status, dt_new, have_dv, streak, evals, lands, dt_new2, dt_new3, crossed,
         t_old) = self._kernels.advance_ab2(x, float(t), float(t_event), float(t_cross), float(t_stop), int(max_steps),
                                                     self.rule, self._guard, hist, self.membrane, self.stokes,
                                                     self.second, self.mat, self.warm, self.work,
                                                     self._first(v_first))
        if self.second is not None:
            self._store_warm_start()
        self.crossed, self.t_old = bool(crossed) and steps > 0, float(t_old)
        if steps > 0 or v_prev is not None:
            older = {}
            if dt_new3 > 0.0:      # AB3's controller, ABM4's dense output
                older = {"v_prev3": vp3, "dt_prev3": dt_new3}
            if integrator.name == "abm4":   # the last step's corrector, for dense output
                if steps == 0:
                    older = {"v_prev3": integrator.v_prev3, "dt_prev3": integrator.dt_prev3,
                             "v_star": integrator.v_star}
                else:       # v* is left in u (None after Heun's step)
                    older["v_star"] = self.work[1].copy() if dt_new2 > 0.0 else None
                if controlled:
                    older.update(d4_recent=recent[:count[0]].copy(),
                                 v_prev4=vp4 if dt4[0] > 0.0 else None,
                                 dt_prev4=float(dt4[0]) if dt4[0] > 0.0 else None)
            elif controlled:
                older["d3_recent"] = recent[:count[0]].copy()
            integrator.set_loop_state(vp if dt_new > 0.0 else None, dt_new if dt_new > 0.0 else None,
                                      dvp if have_dv else None, streak, evals,
                                      vp2 if dt_new2 > 0.0 else None, dt_new2 if dt_new2 > 0.0 else None,
                                      **older)
        return x, float(t_new), int(steps), float(h), bool(lands), status == self._kernels.GUARD

    def _oscillation_window(self, integrator):
        """ABM4's oscillation window, continued in place (zeros for the other schemes)."""
        window = getattr(integrator, "oscillation_window", None)
        if window is None:
            window = self._no_window
        return window

    def _first(self, v_first):
        if v_first is None:
            return (False, self._no_first)
        return (True, np.ascontiguousarray(v_first, dtype=np.float64))

    def limits_taken(self) -> dict:
        """What set the steps of the last :meth:`advance` (error control), by limit name."""
        return {name: int(c) for name, c in zip(self.limit_names, self.limit_counts) if c}

    # the solver's warm start (StokesSolver.warm_start: (k, 3N + 1) rows, solution then time)
    # in and out of the loop's arrays
    def _load_warm_start(self) -> bool:
        W, T, counts = self.warm[0], self.warm[1], self.warm[2]
        ws = self.solver.warm_start
        if ws is None:
            counts[0] = 0
            return True
        if ws.ndim != 2 or ws.shape[1] != W.shape[1] + 1:
            return False      # no call times (a checkpoint before 0.3): the Python step
        k = ws.shape[0]
        W[:k] = ws[:, :-1]
        T[:k] = ws[:, -1]
        counts[0] = k
        return True

    def _store_warm_start(self) -> None:
        W, T, k = self.warm[0], self.warm[1], int(self.warm[2][0])
        self.solver.set_warm_start(None if k == 0 else np.column_stack([W[:k], T[:k]]))
