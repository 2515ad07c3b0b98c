"""The compiled inner loop of capsule_fem.model.fast_step (private to :mod:`capsule_fem.model`,
imported only when a compiled loop is built, so that importing the model does not import the
membrane and Stokes kernels): fixed-rule AB2 steps of an elastic capsule at lambda = 1 from t
to the next event, with the kernels the Python loop calls.
"""
from __future__ import annotations

import hashlib
import math
import os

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
_LOOP_FUNCTIONS = ("state_velocity_lambda1", "_unit_normals", "advance_ab2")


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
# capsule at lambda = 1 from t to the next event, with the kernels the Python loop calls.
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
    guard_scan as _guard_scan,
)
from capsule_fem.stokes.compiled import (
    apply_gradient as _apply_gradient,
)
from capsule_fem.stokes.compiled import (
    nodal_geometry as _nodal_geometry,
)
from capsule_fem.stokes.compiled import (
    single_layer as _single_layer,
)

# advance_ab2 status codes
LANDED, MAX_STEPS, GUARD = 0, 1, 2


@njit(cache=True, error_model="numpy")
def state_velocity_lambda1(x, ca, membrane, stokes, volume_correction, work):
    """Model.state_velocity of an elastic capsule at lambda = 1 into work[1] (u):
    f = Membrane.force_density(x) / Ca; u = StokesSolver.velocity(x, f) =
    S[f] / (8 pi) + L . x; u - (its volume flux) when ``volume_correction``.

    membrane: Membrane.kernel_arguments(); stokes: StokesSolver.compiled_single_layer();
    work: (f, u, s, uinf, area) (N, 3) scratch."""
    f, u, s, uinf, area = work
    ref, law, bending, loads = membrane
    _force_density(x, ref, law, bending, loads)
    density = loads[2]
    n = x.shape[0]
    for i in range(n):                       # force_density(nodes) / capillary_number
        f[i, 0] = density[i, 0] / ca
        f[i, 1] = density[i, 1] / ca
        f[i, 2] = density[i, 2] / ca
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
def advance_ab2(x, t, t_event, t_stop, max_steps, rule, guard, hist, membrane, stokes, work):
    """Fixed-rule AB2 steps of Segment._step from (x, t) until a step lands on ``t_event``,
    t reaches ``t_stop``, ``max_steps`` steps were taken, or a guard trips.

    x (N, 3): the state, advanced in place.  rule: (Ca, dt_factor, kB, bending_dt_factor,
    max_dt, volume_correction), the time_step rule and the model.  guard: (tri, edges, V0,
    A0, max_volume_change, max_area_change, oscillation_ratio, oscillation_steps, n_old,
    n_new, vn, res), Guards.check and the AB2 oscillation guard.  hist: (v_prev, dv_prev)
    (N, 3), AB2's history (in/out).  work: (f, u, s, uinf, area, x_new, x_mid, dv, v)
    (N, 3) scratch.  ``dt_prev`` <= 0 means no history (the first step is Heun's).

    Returns (t, steps, dt of the last step, status, dt_prev, have_dv_prev, streak,
    evaluations, lands).  Status LANDED: the last step landed on t_event (``lands``) or t
    reached t_stop; MAX_STEPS; GUARD: a guard (Guards.check or the oscillation guard) would
    raise on the next step, which is NOT taken: x, t and the history are those before it
    (the caller repeats it in Python, which raises the same error with its message)."""
    ca, dt_factor, kb, bending_dt_factor, max_dt, volume_correction = rule
    tri, edges, V0, A0, max_dv, max_da, osc_ratio, osc_steps, n_old, n_new, vn, res = guard
    v_prev, dv_prev, dt_prev, have_dv, streak = hist
    f, u, s, uinf, area, x_new, x_mid, dv, v = work
    velocity_work = (f, u, s, uinf, area)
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
        # time_step(l_min, Ca, dt_factor, kB, bending_dt_factor, max_dt)
        l_min = shortest_edge(x, edges)
        dt = dt_factor * ca * l_min
        if kb > 0.0:
            bend = bending_dt_factor * ca * math.pow(l_min, 3.0) / kb
            dt = min(dt, bend)
        if 0.0 < max_dt < dt:
            dt = max_dt
        # land_on_event(t, dt, t_event)
        remaining = t_event - t
        step_lands = False
        if remaining <= dt * (1.0 + 1e-12):
            h = remaining
            step_lands = True
        elif remaining < 2.0 * dt:
            h = 0.5 * remaining
        else:
            h = dt
        # AB2.step(model.state_velocity, x, t, h)
        state_velocity_lambda1(x, ca, membrane, stokes, volume_correction, velocity_work)
        for i in range(n):
            v[i, 0] = u[i, 0]
            v[i, 1] = u[i, 1]
            v[i, 2] = u[i, 2]
        new_have_dv = have_dv
        new_streak = streak
        if dt_prev <= 0.0:       # Heun: k2 = f(x + dt v); x + (0.5 dt) (v + k2)
            for i in range(n):
                for k in range(3):
                    x_mid[i, k] = x[i, k] + h * v[i, k]
            state_velocity_lambda1(x_mid, ca, membrane, stokes, volume_correction, velocity_work)
            hh = 0.5 * h
            for i in range(n):
                for k in range(3):
                    x_new[i, k] = x[i, k] + hh * (v[i, k] + u[i, k])
            step_evaluations = 2
        else:                    # ab2_coefficients; AB2._advance; AB2._watch_oscillation
            r = h / dt_prev
            b0 = 1.0 + 0.5 * r
            b1 = -0.5 * r
            dmax, vmax = _ab2_advance(x.reshape(n3), v.reshape(n3), v_prev.reshape(n3), h, b0,
                                      b1, x_new.reshape(n3), dv.reshape(n3))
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
        # accept: the state, t, the history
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
        t = t_event if step_lands else t + h
        steps += 1
        evaluations += step_evaluations
        if step_lands:
            status = LANDED
            lands = True
            break
    return t, steps, h_last, status, dt_prev, have_dv, streak, evaluations, lands
