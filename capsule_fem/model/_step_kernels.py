"""The compiled inner loop of capsule_fem.model.fast_step (private to :mod:`capsule_fem.model`,
imported only when a compiled loop is built, so that importing the model does not import the
membrane and Stokes kernels): fixed-rule AB2 steps of an elastic capsule (any lambda) from t
to the next event, with the kernels the Python loop calls.
"""
from __future__ import annotations

import hashlib
import math
import os

import numpy as np
from numba import njit
from numba.core import caching as _caching

from capsule_fem.mesh.primitives import triangle_cross

from ._kernels import remove_volume_flux, shortest_edge

# ---------------------------------------------------------------------------------------
# Numba keys a cached function on the text of its own source file only, but the compiled loop
# below embeds the kernels it calls from other files (membrane, stokes, stepping, mesh): after
# an edit there, its cache would still hold the old kernels.  Its cache stamp therefore hashes
# those files too (_DependentLocator; the same cache directories numba would use).
# ---------------------------------------------------------------------------------------
_PACKAGE = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
_DEPENDENCIES = tuple(os.path.join(_PACKAGE, *p.split("/")) for p in (
    "model/_step_kernels.py", "model/_kernels.py", "membrane/_kernels.py", "membrane/_serial_kernels.py",
    "stokes/_kernels.py", "stokes/flows.py", "stepping/_kernels.py", "mesh/primitives.py"))
_LOOP_FUNCTIONS = ("state_velocity", "_unit_normals", "advance_ab2", "_warm_guess", "_warm_remember",
                   "_assemble", "_second_kind_velocity", "_rhs_single_layer", "_ab_step")


def _dependency_stamp():
    h = hashlib.sha256()
    for path in _DEPENDENCIES:
        with open(path, "rb") as fh:
            h.update(fh.read())
    return h.digest()


def _dependent(base):
    class _DependentLocator(base):
        def get_source_stamp(self):
            return _dependency_stamp()

        @classmethod
        def from_function(cls, py_func, py_file):
            if py_func.__module__ != __name__ or py_func.__name__ not in _LOOP_FUNCTIONS:
                return None
            return super().from_function(py_func, py_file)
    return _DependentLocator


_locators = [_dependent(c) for c in (_caching.UserProvidedCacheLocator,
                                     _caching.InTreeCacheLocator, _caching.UserWideCacheLocator)]
if not any(getattr(c, "__qualname__", "").endswith("_DependentLocator")
           and c.__module__ == __name__ for c in _caching.CacheImpl._locator_classes):
    _caching.CacheImpl._locator_classes = _locators + list(_caching.CacheImpl._locator_classes)


# ---------------------------------------------------------------------------------------
# The compiled inner loop (capsule_fem.model.fast_step): fixed-rule AB2 steps of an elastic
# capsule (any lambda) from t to the next event, with the kernels the Python loop calls.
# Every array operation below is written as the numpy expression of the Python path it
# replaces (named in the comments), element by element in the same order, so the results are
# bitwise those of the Python loop (tests/test_compiled_step.py).
# ---------------------------------------------------------------------------------------
from capsule_fem.membrane.compiled import force_density as _force_density
from capsule_fem.stepping.compiled import (
    OK as _GUARD_OK,
)
from capsule_fem.stepping.compiled import (
    ab2_advance as _ab2_advance,
)
from capsule_fem.stepping.compiled import (
    BENDING as _BENDING,
)
from capsule_fem.stepping.compiled import (
    MAX_DT as _MAX_DT,
)
from capsule_fem.stepping.compiled import (
    SHEAR as _SHEAR,
)
from capsule_fem.stepping.compiled import (
    guard_scan as _guard_scan,
)
from capsule_fem.stepping.compiled import (
    land_in_equal_steps as _land_in_equal_steps,
)
from capsule_fem.stepping.compiled import (
    propose_step as _propose_step,
)
from capsule_fem.stepping.compiled import (
    median_with as _median_with,
)
from capsule_fem.stepping.compiled import (
    push_recent as _push_recent,
)
from capsule_fem.stepping.compiled import (
    ab3_advance as _ab3_advance,
)
from capsule_fem.stepping.compiled import (
    ab3_weights as _ab3_weights,
)
from capsule_fem.stepping.compiled import (
    third_difference_rows as _third_difference_rows,
)
from capsule_fem.stepping.compiled import (
    fourth_difference_rows as _fourth_difference_rows,
)
from capsule_fem.stepping.compiled import (
    propose_step_high as _propose_step_high,
)
from capsule_fem.stepping.compiled import (
    adams_weights as _adams_weights,
)
from capsule_fem.stepping.compiled import (
    pece_correct as _pece_correct,
)
from capsule_fem.stepping.compiled import (
    pece_oscillation as _pece_oscillation,
)
from capsule_fem.stepping.compiled import (
    second_difference_rows as _second_difference_rows,
)
from capsule_fem.stokes.compiled import (
    apply_gradient as _apply_gradient,
)
from capsule_fem.stokes.compiled import (
    gmres_deflated as _gmres_deflated,
)
from capsule_fem.stokes.compiled import (
    nodal_geometry as _nodal_geometry,
)
from capsule_fem.stokes.compiled import (
    normal_field as _normal_field,
)
from capsule_fem.stokes.compiled import (
    remove_rigid_part as _remove_rigid_part,
)
from capsule_fem.stokes.compiled import (
    rigid_modes as _rigid_modes,
)
from capsule_fem.stokes.compiled import (
    single_layer as _single_layer,
)
from capsule_fem.stokes.compiled import (
    stresslet_matrix as _stresslet_matrix,
)
from capsule_fem.stokes.compiled import (
    single_layer_weights as _single_layer_weights,
)

# advance_ab2 status codes
LANDED, MAX_STEPS, GUARD = 0, 1, 2


@njit(cache=True, error_model="numpy")
def _warm_guess(b, t, W, T, k, order, out):
    """StokesSolver._initial_guess (the times-kept form) into ``out``: b without history,
    else the Lagrange polynomial through the newest min(k, order + 1) rows of W at times T,
    evaluated at t (the last row alone after a jump in time)."""
    if k == 0:
        for i in range(b.shape[0]):
            out[i] = b[i]
        return
    kk = min(k, order + 1)
    if kk >= 2:
        span = T[0] - T[1]
        ahead = t - T[0]
        if not (span > 0.0 and 0.0 <= ahead and ahead <= 4.0 * span):
            kk = 1
    if kk == 1:
        for i in range(b.shape[0]):
            out[i] = W[0, i]
        return
    weights = np.ones(kk)
    for j in range(kk):
        for m in range(kk):
            if m != j:
                weights[j] *= (t - T[m]) / (T[j] - T[m])
    for i in range(b.shape[0]):
        acc = weights[0] * W[0, i]
        for j in range(1, kk):
            acc += weights[j] * W[j, i]
        out[i] = acc


@njit(cache=True, error_model="numpy")
def _warm_remember(w, t, W, T, k, order):
    """StokesSolver._remember: w (the solution of the call at t) becomes row 0; returns the
    new row count (at most 3)."""
    if k == 0 or order == 0:
        W[0, :] = w
        T[0] = t
        return 1
    keep = 1 if t == T[0] else 0
    if t < T[0]:
        keep = k
    cnt = min(max(k - keep, 0), 2)
    if keep == 0:
        for r in range(cnt - 1, -1, -1):
            W[r + 1, :] = W[r, :]
            T[r + 1] = T[r]
    W[0, :] = w
    T[0] = t
    return 1 + cnt


@njit(cache=True, error_model="numpy")
def _assemble(x, a, mat):
    if mat is not None:           # the dense double-layer matrix (the pair weights: GMRES
        if mat.shape[0] == 3 * x.shape[0]:   # fills them; None: matrix-free)
            _stresslet_matrix(x, a, mat)


@njit(cache=True, error_model="numpy")
def _ab_step(third, x, v, v_prev, v_prev2, h, dt_prev, dt_prev2, out, dv):
    """AB3._advance3 (``third``) or AB2._advance (ab2_coefficients) of the step h into out, with
    dv = v - v_prev ((N, 3) arrays); returns (max |dv|, max |v|).  The AB step of AB2 and AB3,
    and ABM4's predictor."""
    n3 = 3 * x.shape[0]
    if third:
        c0, c1, c2 = _ab3_weights(h, dt_prev, dt_prev2)
        return _ab3_advance(x.reshape(n3), v.reshape(n3), v_prev.reshape(n3), v_prev2.reshape(n3),
                            c0, c1, c2, out.reshape(n3), dv.reshape(n3))
    r = h / dt_prev
    b0 = 1.0 + 0.5 * r
    b1 = -0.5 * r
    return _ab2_advance(x.reshape(n3), v.reshape(n3), v_prev.reshape(n3), h, b0, b1,
                        out.reshape(n3), dv.reshape(n3))


@njit(cache=True, error_model="numpy")
def _rhs_single_layer(surf, f, load, rule, near, skip, s, mat):
    """The right-hand side's single layer into s, as StokesSolver.velocity computes it: with
    the pair weights (mat (N, N)) filled in the same pair loop (returns True), else alone."""
    if mat is None:
        _single_layer(surf, f, load, rule, near, skip, s)
        return False
    if mat.shape[0] == surf[0].shape[0]:
        _single_layer_weights(surf, f, load, rule, near, skip, s, mat)
        return True
    _single_layer(surf, f, load, rule, near, skip, s)
    return False


@njit(cache=True, error_model="numpy")
def _second_kind_velocity(x, t, f, s, uinf, rhs, second, mat, warm):
    """StokesSolver.velocity at lambda != 1 (direct formulation, dense backend) into s (the
    velocity, (N, 3)); returns the GMRES Arnoldi steps.  second: compiled_second_kind()
    without its mat; warm: (W, T, counts, guess, sol) with counts[0] the rows of W in use."""
    tri, w, a, groups, L, c_inf, c_s, kappa, c_und, nv3, V, ctl = second
    tol, restart, max_iterations, order, unit = ctl
    W, T, counts, guess, sol = warm[0], warm[1], warm[2], warm[3], warm[4]
    n = x.shape[0]
    n3 = 3 * n
    _nodal_geometry(x, tri, w, a)            # StokesSolver._geometry
    _apply_gradient(L, x, uinf)              # flow.velocity(x, t)
    load, rule, near, skip = groups
    filled = _rhs_single_layer((x, tri, w, a), f, load, rule, near, skip, s, mat)
    for i in range(n):                       # rhs = c_inf u_inf + s / c_s
        for k in range(3):
            rhs[i, k] = c_inf * uinf[i, k] + s[i, k] / c_s
    _normal_field(w, a, unit, nv3)           # StokesSolver._solve_second_kind (unit: True)
    _rigid_modes(x, w, V)
    op = (x, a, a.reshape(n3), nv3.reshape(n3), w, V, kappa)
    _assemble(x, a, mat)
    b = rhs.reshape(n3)
    _warm_guess(b, t, W, T, counts[0], order, guess)
    its = _gmres_deflated(op, mat, b, guess, tol, restart, max_iterations, sol, filled)
    counts[0] = _warm_remember(sol, t, W, T, counts[0], order)
    _remove_rigid_part(sol, V, w, c_und, s.reshape(n3))
    return its


@njit(cache=True, error_model="numpy")
def state_velocity(x, t, ca, membrane, stokes, second, mat, volume_correction, work, warm):
    """Model.state_velocity of an elastic capsule into work[1] (u): f = Membrane.force_density(x)
    / Ca; u = StokesSolver.velocity(x, f, t) -- at lambda = 1 (``second`` None) S[f] / (8 pi)
    + L . x, else the deflated second-kind solve; u - (its volume flux) when
    ``volume_correction``.  Returns the GMRES Arnoldi steps (0 at lambda = 1).

    membrane: Membrane.kernel_arguments(); stokes: StokesSolver.compiled_single_layer() (or
    None); second, mat, warm: see _second_kind_velocity; work: (f, u, s, uinf, area, rhs)
    (N, 3) scratch."""
    f, u, s, uinf, area, rhs = work
    ref, law, bending, loads = membrane
    _force_density(x, ref, law, bending, loads)
    density = loads[2]
    n = x.shape[0]
    for i in range(n):                       # force_density(nodes) / capillary_number
        f[i, 0] = density[i, 0] / ca
        f[i, 1] = density[i, 1] / ca
        f[i, 2] = density[i, 2] / ca
    # Numba prunes a branch only on a test of an argument that is None: hence the nesting
    if second is None:
        if stokes is not None:
            tri, w, a, groups, L, scale = stokes
            _nodal_geometry(x, tri, w, a)            # StokesSolver._geometry
            _apply_gradient(L, x, uinf)              # flow.velocity(x, t)
            load, rule, near, skip = groups
            _single_layer((x, tri, w, a), f, load, rule, near, skip, s)
            if volume_correction:
                for i in range(n):                   # s *= 1 / (8 pi); s += uinf
                    s[i, 0] = s[i, 0] * scale + uinf[i, 0]
                    s[i, 1] = s[i, 1] * scale + uinf[i, 1]
                    s[i, 2] = s[i, 2] * scale + uinf[i, 2]
                remove_volume_flux(x, tri, s, area, u)   # Model._remove_volume_flux
            else:
                for i in range(n):
                    u[i, 0] = s[i, 0] * scale + uinf[i, 0]
                    u[i, 1] = s[i, 1] * scale + uinf[i, 1]
                    u[i, 2] = s[i, 2] * scale + uinf[i, 2]
        return 0
    its = _second_kind_velocity(x, t, f, s, uinf, rhs, second, mat, warm)
    if volume_correction:
        remove_volume_flux(x, second[0], s, area, u)
    else:
        for i in range(n):
            u[i, 0] = s[i, 0]
            u[i, 1] = s[i, 1]
            u[i, 2] = s[i, 2]
    return its


@njit(cache=True, error_model="numpy")
def _unit_normals(x, tri, out):
    """Guards._normals(x) -> c / |c| (the numpy expression of Guards.check for x_old)."""
    for t in range(tri.shape[0]):
        i0 = tri[t, 0]
        i1 = tri[t, 1]
        i2 = tri[t, 2]
        cx, cy, cz = triangle_cross(x, i0, i1, i2)
        two_a = math.sqrt(cx * cx + cy * cy + cz * cz)
        out[t, 0] = cx / two_a
        out[t, 1] = cy / two_a
        out[t, 2] = cz / two_a


@njit(cache=True, error_model="numpy")
def advance_ab2(x, t, t_event, t_cross, t_stop, max_steps, rule, guard, hist, membrane, stokes, second,
                mat, warm, work, first):
    """AB2 steps of Segment._step from (x, t) until a step lands on ``t_event``, t reaches
    ``t_stop``, ``max_steps`` steps were taken, or a guard trips: the fixed rule, or with
    tolerance > 0 the error controller (v_n first, control.propose_step, then
    control.land_in_equal_steps; the controller's kernels themselves).

    x (N, 3): the state, advanced in place.  rule: (Ca, dt_factor, kB, bending_dt_factor,
    max_dt, volume_correction, tolerance, (safety, grow, shrink, start_fraction), order), the
    time_step rule, the model, the controller and the scheme (order 2: AB2; 3: AB3, whose
    second step is AB2's, with the order-3 controller; 4: ABM4, with the order-4 controller).  guard: (tri, edges, V0,
    A0, max_volume_change, max_area_change, oscillation_ratio, oscillation_steps, n_old,
    n_new, vn, res), Guards.check and the AB2 oscillation guard.  hist: (v_prev, dv_prev,
    dt_prev, have_dv_prev, streak, v_prev2, dt_prev2, limit_counts, v_prev3, dt_prev3, recent,
    recent_count): the history (arrays in/out; v_prev2, dt_prev2 (<= 0: none) under AB3 or a tolerance, v_prev3,
    dt_prev3 under AB3 with a tolerance, and under ABM4), the count of the steps each limit set
    (control.LIMIT_NAMES order; added to), and AB3's recent |d3| (ABM4's |d4|; newest first)
    with the count in use (a (1,) int array), in/out: its controller sees their median with
    this step's; then ABM4's oscillation window (big, change, count) and, under ABM4 with a
    tolerance, v_prev4 with dt_prev4 in a (1,) array (<= 0: none), in/out.
    work: (f, u, s, uinf, area, rhs, x_new, x_mid, dv, v, x_old) (N, 3) scratch.  ``dt_prev`` <= 0 means no history (the first step is Heun's).  first:
    (have, v (N, 3)): with ``have``, v is v_n of the first step, already evaluated at (x, t)
    (by an observer: Model.observed_state_velocity) with the warm start advanced past its
    solve, and the loop does not evaluate it again.

    Returns (t, steps, dt of the last step, status, dt_prev, have_dv_prev, streak,
    evaluations, lands, dt_prev2, dt_prev3, crossed, t_old).  Status LANDED: the last step landed on t_event (``lands``) or t
    reached t_stop; MAX_STEPS; GUARD: a guard (Guards.check or the oscillation guard) would
    raise on the next step, which is NOT taken: x, t and the history are those before it
    (the caller repeats it in Python, which raises the same error with its message); also
    when a GMRES solve of the step stopped at max_iterations (the Python step repeats it,
    with its warning).  ``crossed``: the last step ended at or after ``t_cross`` (a record
    time it passed, output.interpolate_diagnostics; inf: none) and the loop stopped there
    (status LANDED), with the state at the start of that step in x_old (work[10]) and its
    time t_old."""
    ca, dt_factor, kb, bending_dt_factor, max_dt, volume_correction, tolerance, controller, order = rule
    safety, grow, shrink, start_fraction = controller
    tri, edges, V0, A0, max_dv, max_da, osc_ratio, osc_steps, n_old, n_new, vn, res = guard
    (v_prev, dv_prev, dt_prev, have_dv, streak, v_prev2, dt_prev2, limit_counts, v_prev3, dt_prev3,
     recent, recent_count, osc_big, osc_change, osc_count, v_prev4, dt_prev4) = hist
    keep2 = tolerance > 0.0 or order >= 3     # v_prev2 kept (the controller's, AB3's, ABM4's)
    # ABM4's oscillation window as it was before the step under way (put back if not taken)
    osc_saved = (osc_big.copy(), osc_change.copy(), osc_count.copy())
    am_times = (np.empty(3), np.empty(4))
    am_weights = (np.empty(3), np.empty(4))
    keep3 = (tolerance > 0.0 and order == 3) or order == 4   # v_prev3 kept (AB3's controller,
    # ABM4's dense output and controller)
    keep4 = tolerance > 0.0 and order == 4                    # v_prev4 kept (ABM4's controller)
    f, u, s, uinf, area, rhs, x_new, x_mid, dv, v, x_old = work
    crossed = False
    t_old = t
    velocity_work = (f, u, s, uinf, area, rhs)
    max_iterations = 0
    if second is not None:
        max_iterations = second[11][2]
    W, T, counts, W_saved, T_saved = warm[0], warm[1], warm[2], warm[5], warm[6]
    n = x.shape[0]
    n3 = 3 * n
    _unit_normals(x, tri, n_old)
    steps = 0
    evaluations = 0
    h_last = 0.0
    status = MAX_STEPS
    lands = False
    while steps < max_steps:
        if not (t < t_stop):
            status = LANDED
            break
        # time_step(l_min, Ca, dt_factor, kB, bending_dt_factor, max_dt): the cap and its name
        l_min = shortest_edge(x, edges)
        dt = dt_factor * ca * l_min
        cap_code = _SHEAR
        if kb > 0.0:
            bend = bending_dt_factor * ca * math.pow(l_min, 3.0) / kb
            if bend < dt:
                dt = bend
                cap_code = _BENDING
        if 0.0 < max_dt < dt:
            dt = max_dt
            cap_code = _MAX_DT
        # the solver's warm start (and ABM4's window) kept for a step that is not taken
        if order == 4:
            osc_saved[0][:] = osc_big
            osc_saved[1][:] = osc_change
            osc_saved[2][:] = osc_count
        if second is not None:
            W_saved[:, :] = W
            T_saved[:] = T
            counts[1] = counts[0]
        # v_n = f(x, t): AB2.velocity_at under a tolerance, else the start of AB2.step (the
        # fixed rule's step does not depend on it, so it may come first)
        if steps == 0 and first[0]:
            v_first = first[1]
            for i in range(n):
                v[i, 0] = v_first[i, 0]
                v[i, 1] = v_first[i, 1]
                v[i, 2] = v_first[i, 2]
        else:
            its = state_velocity(x, t, ca, membrane, stokes, second, mat, volume_correction,
                                 velocity_work, warm)
            if second is not None and its >= max_iterations:
                status = GUARD
                break
            for i in range(n):
                v[i, 0] = u[i, 0]
                v[i, 1] = u[i, 1]
                v[i, 2] = u[i, 2]
        code = cap_code
        have_dk = False       # AB3's |d3| or ABM4's |d4| for the recent list, once taken
        dk_norm = 0.0
        if tolerance > 0.0 and order >= 3:   # AB3.propose / ABM4.propose, land_in_equal_steps
            dk_used = 0.0
            if order == 4:
                have_dk = dt_prev4[0] > 0.0
                if have_dk:
                    dk_norm = _fourth_difference_rows(v, v_prev, v_prev2, v_prev3, v_prev4, dt_prev,
                                                      dt_prev2, dt_prev3, dt_prev4[0])
            else:
                have_dk = dt_prev3 > 0.0
                if have_dk:
                    dk_norm = _third_difference_rows(v, v_prev, v_prev2, v_prev3, dt_prev, dt_prev2,
                                                     dt_prev3)
            if have_dk:
                dk_used = _median_with(recent, recent_count[0], dk_norm)
            h_proposed, code = _propose_step_high(order, dt, cap_code, dk_used, have_dk, dt_prev,
                                                  dt_prev2, tolerance, safety, grow, shrink,
                                                  start_fraction)
            h, step_lands = _land_in_equal_steps(t, h_proposed, t_event)
        elif tolerance > 0.0:    # propose_step, then land_in_equal_steps
            have_d2 = dt_prev2 > 0.0
            d2_norm = 0.0
            if have_d2:
                d2_norm = _second_difference_rows(v, v_prev, v_prev2, dt_prev, dt_prev2)
            h_proposed, code = _propose_step(dt, cap_code, d2_norm, have_d2, dt_prev, tolerance,
                                             safety, grow, shrink, start_fraction)
            h, step_lands = _land_in_equal_steps(t, h_proposed, t_event)
        else:                    # land_on_event(t, dt, t_event)
            remaining = t_event - t
            step_lands = False
            if remaining <= dt * (1.0 + 1e-12):
                h = remaining
                step_lands = True
            elif remaining < 2.0 * dt:
                h = 0.5 * remaining
            else:
                h = dt
        new_have_dv = have_dv
        new_streak = streak
        if dt_prev <= 0.0:       # Heun: k2 = f(x + dt v); x + (0.5 dt) (v + k2)
            for i in range(n):
                for k in range(3):
                    x_mid[i, k] = x[i, k] + h * v[i, k]
            its = state_velocity(x_mid, t + h, ca, membrane, stokes, second, mat, volume_correction,
                                 velocity_work, warm)
            if second is not None and its >= max_iterations:
                status = GUARD
                break
            hh = 0.5 * h
            for i in range(n):
                for k in range(3):
                    x_new[i, k] = x[i, k] + hh * (v[i, k] + u[i, k])
            step_evaluations = 2
        elif order == 4:         # ABM4.step: AB2 / AB3 predicts into x_mid, v* into u, AM corrects
            third = dt_prev2 > 0.0
            dmax, vmax = _ab_step(third, x, v, v_prev, v_prev2, h, dt_prev, dt_prev2, x_mid, dv)
            tm, wt = am_times[1 if third else 0], am_weights[1 if third else 0]
            tm[0] = h
            tm[1] = 0.0
            tm[2] = -dt_prev
            older = v_prev
            if third:
                tm[3] = -dt_prev - dt_prev2
                older = v_prev2
            its = state_velocity(x_mid, t + h, ca, membrane, stokes, second, mat, volume_correction,
                                 velocity_work, warm)
            if second is not None and its >= max_iterations:
                status = GUARD
                break
            _adams_weights(h, tm, wt)
            _pece_correct(x.reshape(n3), u.reshape(n3), v.reshape(n3), v_prev.reshape(n3),
                          older.reshape(n3), wt, x_new.reshape(n3))
            step_evaluations = 2
            if _pece_oscillation(osc_big, osc_change, osc_count, dmax, vmax, osc_ratio):
                status = GUARD
                break
            new_have_dv = True
        else:                    # AB2 (ab2_coefficients; AB2._advance) or AB3._advance3;
            dmax, vmax = _ab_step(order == 3 and dt_prev2 > 0.0, x, v, v_prev, v_prev2, h, dt_prev,
                                  dt_prev2, x_new, dv)        # then AB2._watch_oscillation
            step_evaluations = 1
            if have_dv:
                big = dmax > osc_ratio * vmax
                reversing = False
                if big:
                    dot = 0.0
                    nn = 0.0
                    pp = 0.0
                    for i in range(n):
                        for k in range(3):
                            dot += dv[i, k] * dv_prev[i, k]
                            nn += dv[i, k] * dv[i, k]
                            pp += dv_prev[i, k] * dv_prev[i, k]
                    norms = math.sqrt(nn * pp)
                    reversing = norms > 0.0 and dot < -0.5 * norms
                new_streak = streak + 1 if (big and reversing) else 0
                if new_streak >= osc_steps:
                    status = GUARD
                    break
            new_have_dv = True
        # Guards.check(x_new, x, t_new)
        vol, ar = _guard_scan(x_new, tri, n_old, True, n_new, vn, res)
        if res[0] != _GUARD_OK:
            status = GUARD
            break
        if abs(vol / V0 - 1.0) > max_dv or abs(ar / A0 - 1.0) > max_da:
            status = GUARD
            break
        # accept: the state, t, the history (v_prev4 = v_prev3, v_prev3 = v_prev2, then
        # v_prev2 = v_prev where kept), the limit that set the step
        if keep4:
            if dt_prev3 > 0.0:
                v_prev4[:, :] = v_prev3
            dt_prev4[0] = dt_prev3
        if keep3:
            if dt_prev2 > 0.0:
                v_prev3[:, :] = v_prev2
            dt_prev3 = dt_prev2
            if have_dk:
                recent_count[0] = _push_recent(recent, recent_count[0], dk_norm)
        if keep2:
            if dt_prev > 0.0:
                v_prev2[:, :] = v_prev
            dt_prev2 = dt_prev
        if tolerance > 0.0:
            limit_counts[code] += 1
        t_next = t_event if step_lands else t + h
        if t_next >= t_cross:     # a record inside (or at the end of) this step: its start kept
            crossed = True
            t_old = t
            x_old[:, :] = x
        for i in range(n):
            for k in range(3):
                x[i, k] = x_new[i, k]
                v_prev[i, k] = v[i, k]
        if dt_prev > 0.0:
            for i in range(n):
                for k in range(3):
                    dv_prev[i, k] = dv[i, k]
        for tt in range(tri.shape[0]):
            n_old[tt, 0] = n_new[tt, 0]
            n_old[tt, 1] = n_new[tt, 1]
            n_old[tt, 2] = n_new[tt, 2]
        have_dv = new_have_dv
        streak = new_streak
        dt_prev = h
        h_last = h
        t = t_next
        steps += 1
        evaluations += step_evaluations
        if step_lands:
            status = LANDED
            lands = True
            break
        if crossed:
            status = LANDED
            break
    if status == GUARD and second is not None:   # the step not taken: its warm start back
        W[:, :] = W_saved
        T[:] = T_saved
        counts[0] = counts[1]
    if status == GUARD and order == 4:           # and ABM4's oscillation window
        osc_big[:] = osc_saved[0]
        osc_change[:] = osc_saved[1]
        osc_count[:] = osc_saved[2]
    return (t, steps, h_last, status, dt_prev, have_dv, streak, evaluations, lands, dt_prev2, dt_prev3,
            crossed, t_old)
