"""Time integration of node positions: integrators, the adaptive step, stability guards.

This layer sees only a velocity function ``f(x, t) -> dx/dt`` on an (n, 3) state
array; it knows nothing of membranes, solvers, scenes or files.

Integrators (one small interface, :class:`Integrator`)
-----------------------------------------------------
* :class:`AB2` -- second-order Adams-Bashforth with variable step.  With
  ``r = dt_n / dt_{n-1}``::

      x_{n+1} = x_n + dt_n [ (1 + r/2) v_n - (r/2) v_{n-1} ]

  (the integral over [t_n, t_n + dt_n] of the line through (t_{n-1}, v_{n-1}) and
  (t_n, v_n)).  The constant-step coefficients (3/2, -1/2) would drop to first
  order whenever dt changes.  The first step (no history) is a Heun (RK2) step, so
  it keeps second order.  One velocity evaluation per step afterwards.
* :class:`RK2` -- Heun's method, two evaluations per step; a second scheme for
  comparison.

Both keep their history in plain arrays returned by ``history()`` and restored by
``restore()``, so a checkpoint can hold it and a resumed run continues bit-identically.

Time step (:func:`adaptive_dt`)
------------------------------
``dt = dt_factor Ca l_min`` (the paper's rule: the fastest in-plane elastic mode on
a mesh of spacing l relaxes at a rate ~ K / (mu l) with K ~ G (1 + 2C), so the
explicit limit scales like Ca l; measured for a Skalak C = 10 sphere at Ca = 0.02,
level 2: stable at dt_factor 0.1, unstable at 0.2, so the paper's 0.02 keeps a
factor of 5).  Bending is stiffer: a normal mode of wavenumber
k relaxes at ``omega = (kB / Ca) k^4 * 1 / (4 k)`` (bending force kB k^4 per unit
amplitude; Stokes single-layer mobility 1 / (4 mu k) of a surface mode).  On a
regular triangular mesh the largest discrete Laplacian eigenvalue is 6 / l^2, so
k_max^2 = 6 / l^2 and omega_max = (6^(3/2) / 4) kB / (Ca l^3) ~ 3.7 kB / (Ca l^3).
AB2 is stable for dt omega <= 1 on the negative real axis, which gives the
estimate dt <= 0.27 Ca l^3 / kB.  Measured (prolate AR 2, Ca 0.2, dt set by the
bending cap alone): stable at bending_dt_factor 0.8, unstable at 1.6, at both
level 2 (kB = 1) and level 3 (kB = 0.2); D after 0.3 strain units agrees to 1e-7
between 0.1, 0.2 and 0.4 and is off by 1% at 0.8 (ringing near the limit).  The
default ``bending_dt_factor = 0.2`` keeps a factor of 4 to the measured limit:

    dt = min(dt_factor Ca l_min, bending_dt_factor Ca l_min^3 / kB, max_dt).

Oscillation guard (in :class:`AB2`)
-----------------------------------
Past its limit, the explicit step does not always blow up: the growing parasitic
AB2 mode (root near -1) can saturate nonlinearly, and the run then completes with
node velocities that reverse every step, no fold and a volume/energy still inside
the guards' bounds -- measured (issue 9, docs/stability.md): AR-2 capsule, level 2,
Ca 0.05, kB 0.02, dt_factor 0.16 with the bending cap off ran its 700 steps to the
end with the membrane energy up to 10x too large and jumping between records, and 4.4 %
volume lost despite the volume correction.  AB2 therefore watches the change of the
velocity from step to step, dv_n = v_n - v_{n-1}: when ``max|dv_n| > 0.5 max|v_n|``
and ``dv_n`` points against ``dv_{n-1}`` (cosine < -0.5, a sign reversal every step)
for ``OSCILLATION_STEPS`` = 10 consecutive steps, it raises :class:`InstabilityError`.
Measured margins (checks/oscillation_probe.py, level 2, 700 steps): every stable run
had max|dv|/max|v| <= 0.080 (0.0004-0.036 after the first 50 steps; lambda 1-100,
Ca 0.05-10, kB 0-1, including dt_factor 0.113 and bending_dt_factor 0.8); every
oscillating one had a median of 1.5-2.0.  The alternation condition keeps a fast but monotonic decay (principal AB2
root in (0, 1), e.g. the velocity of a pure stiff relaxation) from triggering it.
The streak counter is not part of ``history()``: a resumed run only re-counts up
to 10 steps.

Guards (:class:`Guards`)
------------------------
After every step: non-finite positions; inverted triangles, i.e. a triangle normal
that turned by more than 90 degrees in one step or points against the average of
its vertices' normals (a fold); relative volume or area change past a bound.
At the observer's interval: runaway energy.  Each raises :class:`InstabilityError`
naming the cause, the time and a suggested (halved) dt_factor.  The runner saves
the last good state before letting it propagate.

Volume: the guards bound the drift; the optional correction that removes it acts on
the velocity (``kinematics.remove_volume_flux``, applied by the model), so the
integrators see a smooth field and keep their order.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.sparse import csr_matrix
from . import _step_kernels as _sk


__all__ = ["InstabilityError", "Integrator", "AB2", "RK2", "make_integrator", "ab2_coefficients",
           "adaptive_dt", "land_on_event", "Guards", "BENDING_DT_FACTOR", "OSCILLATION_RATIO",
           "OSCILLATION_STEPS"]

BENDING_DT_FACTOR = 0.2
# oscillation guard of AB2 (module docstring): max|v_n - v_{n-1}| / max|v_n| above this,
# with a step-to-step sign reversal of the change, for this many consecutive steps
OSCILLATION_RATIO = 0.5
OSCILLATION_STEPS = 10


class InstabilityError(RuntimeError):
    """The integration became unstable.

    Attributes: ``cause`` (short text), ``t`` (time of the failed step),
    ``suggested_dt_factor``.
    """

    def __init__(self, cause: str, t: float, suggested_dt_factor: float | None = None, hint: str = ""):
        self.cause = cause
        self.t = float(t)
        self.suggested_dt_factor = suggested_dt_factor
        self.hint = hint
        msg = f"instability at t = {self.t:.6g}: {cause}"
        if suggested_dt_factor is not None:
            msg += f"; try time.dt_factor = {suggested_dt_factor:.3g}"
        if hint:
            msg += f" {hint}"
        super().__init__(msg)


def ab2_coefficients(dt: float, dt_prev: float) -> tuple[float, float]:
    """Weights (b0, b1) of v_n and v_{n-1} in x_{n+1} = x_n + dt (b0 v_n + b1 v_{n-1})."""
    r = dt / dt_prev
    return 1.0 + 0.5 * r, -0.5 * r


class Integrator:
    """Interface: ``step(f, x, t, dt) -> x_new``; ``history()`` / ``restore(h)``.

    ``f(x, t)`` returns dx/dt with the shape of ``x``.  ``evaluations`` counts calls of f.
    """

    name = "base"
    order = 0
    evaluations_per_step = 1

    def __init__(self):
        self.evaluations = 0

    def step(self, f, x, t, dt):  # pragma: no cover - interface
        raise NotImplementedError

    def history(self) -> dict:
        return {}

    def restore(self, history: dict) -> None:
        pass

    def reset(self) -> None:
        """Forget the history (the next AB2 step starts like the first)."""


class RK2(Integrator):
    """Heun's method (explicit trapezoidal rule), second order, two evaluations."""

    name = "rk2"
    order = 2
    evaluations_per_step = 2

    def step(self, f, x, t, dt):
        k1 = f(x, t)
        k2 = f(x + dt * k1, t + dt)
        self.evaluations += 2
        return x + (0.5 * dt) * (k1 + k2)


class AB2(Integrator):
    """Variable-step second-order Adams-Bashforth; the first step is Heun's."""

    name = "ab2"
    order = 2
    evaluations_per_step = 1

    def __init__(self):
        super().__init__()
        self.v_prev = None
        self.dt_prev = None
        self._dv_prev = None   # v_{n-1} - v_{n-2}, for the oscillation guard
        self._streak = 0       # consecutive steps that looked like a step-scale oscillation

    def step(self, f, x, t, dt):
        v = f(x, t)
        self.evaluations += 1
        if self.v_prev is None:
            k2 = f(x + dt * v, t + dt)
            self.evaluations += 1
            x_new = x + (0.5 * dt) * (v + k2)
        else:
            b0, b1 = ab2_coefficients(dt, self.dt_prev)
            x_new, dv, dmax, vmax = self._advance(x, v, dt, b0, b1)
            self._watch_oscillation(v, t, dv, dmax, vmax)
        self.v_prev = v
        self.dt_prev = float(dt)
        return x_new

    def _advance(self, x, v, dt, b0, b1):
        """(x + dt (b0 v + b1 v_prev), v - v_prev, max |v - v_prev|, max |v|) in one compiled
        pass (bitwise the numpy expressions); numpy for arrays it cannot take flat."""
        vp = self.v_prev
        if (x.dtype == v.dtype == vp.dtype == np.float64 and x.shape == v.shape == vp.shape
                and x.flags.c_contiguous and v.flags.c_contiguous and vp.flags.c_contiguous):
            x_new = np.empty_like(x)
            dv = np.empty_like(v)
            dmax, vmax = _sk.ab2_advance(x.reshape(-1), v.reshape(-1), vp.reshape(-1), float(dt),
                                         float(b0), float(b1), x_new.reshape(-1), dv.reshape(-1))
            return x_new, dv, dmax, vmax
        dv = v - vp
        return x + dt * (b0 * v + b1 * vp), dv, np.abs(dv).max(), np.abs(v).max()

    def _watch_oscillation(self, v, t, dv, dmax, vmax):
        """The oscillation guard of the module docstring (call before v_prev moves on);
        dv = v - v_prev, dmax = max |dv|, vmax = max |v| (from :meth:`_advance`)."""
        dv_prev, self._dv_prev = self._dv_prev, dv
        if dv_prev is None:
            return
        big = dmax > OSCILLATION_RATIO * vmax
        reversing = False
        if big:
            dot = float(np.vdot(dv, dv_prev))
            norms = math.sqrt(float(np.vdot(dv, dv)) * float(np.vdot(dv_prev, dv_prev)))
            reversing = norms > 0.0 and dot < -0.5 * norms
        self._streak = self._streak + 1 if (big and reversing) else 0
        if self._streak >= OSCILLATION_STEPS:
            ratio = np.abs(dv).max() / max(np.abs(v).max(), 1e-300)
            self._streak = 0
            raise InstabilityError(
                f"step-scale oscillation (node velocities reversed every step for {OSCILLATION_STEPS} "
                f"steps, max|v_n - v_(n-1)| = {ratio:.3g} max|v_n|): the explicit step is past its "
                "stability limit", t, None,
                "(reduce time.dt_factor, or time.bending_dt_factor where the bending cap sets dt)")

    def history(self) -> dict:
        if self.v_prev is None:
            return {}
        return {"v_prev": self.v_prev.copy(), "dt_prev": self.dt_prev}

    def restore(self, history: dict) -> None:
        if history and history.get("v_prev") is not None:
            self.v_prev = np.array(history["v_prev"], dtype=np.float64)
            self.dt_prev = float(history["dt_prev"])
            self._dv_prev, self._streak = None, 0
        else:
            self.reset()

    def reset(self) -> None:
        self.v_prev = None
        self.dt_prev = None
        self._dv_prev = None
        self._streak = 0


def make_integrator(scheme: str) -> Integrator:
    """``"ab2"`` or ``"rk2"``."""
    if scheme == "ab2":
        return AB2()
    if scheme == "rk2":
        return RK2()
    raise ValueError(f'time.scheme must be "ab2" or "rk2", got {scheme!r}')


def adaptive_dt(l_min: float, capillary_number: float, dt_factor: float,
                bending_modulus: float = 0.0, bending_dt_factor: float = BENDING_DT_FACTOR,
                max_dt: float = 0.0) -> float:
    """dt = min(dt_factor Ca l_min, bending_dt_factor Ca l_min^3 / kB [kB > 0], max_dt [> 0])."""
    dt = dt_factor * capillary_number * l_min
    if bending_modulus > 0.0:
        dt = min(dt, bending_dt_factor * capillary_number * l_min ** 3 / bending_modulus)
    if max_dt > 0.0:
        dt = min(dt, max_dt)
    return dt


def land_on_event(t: float, dt: float, t_event: float) -> tuple[float, bool]:
    """Step size that reaches ``t_event`` without a tiny last step.

    Returns ``(dt_used, lands)``.  When the event is within one step, the step is
    shortened to hit it; when it is within two steps, the remaining interval is
    split in two equal steps.  Consecutive step ratios thus stay in [1/2, 2] (up to
    the slow change of the adaptive dt), which keeps the AB2 weights bounded.
    """
    remaining = t_event - t
    if remaining <= dt * (1.0 + 1e-12):
        return remaining, True
    if remaining < 2.0 * dt:
        return 0.5 * remaining, False
    return dt, False


@dataclass
class Guards:
    """Stability checks on the node positions (see the module docstring).

    ``reference_volume`` / ``reference_area`` are V0 and A0; ``dt_factor`` is only used
    to suggest a smaller one in the error.
    """

    triangles: np.ndarray
    reference_volume: float
    reference_area: float
    max_volume_change: float = 0.1
    max_area_change: float = 2.0
    max_energy: float = 100.0
    dt_factor: float = 0.02

    def __post_init__(self):
        tri = np.ascontiguousarray(self.triangles, dtype=np.int64)
        self.triangles = tri
        n = int(tri.max()) + 1
        m = tri.shape[0]
        # node-triangle incidence: (inc @ c)_i = sum of c_t over the triangles of node i
        self._inc = csr_matrix((np.ones(3 * m), (tri.T.reshape(-1), np.tile(np.arange(m), 3))),
                               shape=(n, m))
        self._prev = None  # (x, unit normals) of the last accepted check
        self._nbuf = None  # work arrays of the Numba path, allocated on first use

    def _fail(self, cause, t, hint=""):
        raise InstabilityError(cause, t, 0.5 * self.dt_factor, hint)

    def _normals(self, x):
        tri = self.triangles
        x0 = x[tri[:, 0]]
        c = np.cross(x[tri[:, 1]] - x0, x[tri[:, 2]] - x0)   # 2 A_t n_t
        two_a = np.sqrt(np.einsum("ij,ij->i", c, c))
        return x0, c, two_a

    def check(self, x_new: np.ndarray, x_old: np.ndarray, t: float) -> dict:
        """Raise :class:`InstabilityError` if ``x_new`` (nodes only) is bad; else
        return {"volume": V, "area": A}.  One fused Numba pass
        (:func:`capsule_fem._step_kernels.guard_scan`) on preallocated arrays; the checks,
        their order and messages are those of :meth:`check_reference`."""
        x = np.ascontiguousarray(x_new, dtype=np.float64)
        if self._nbuf is None:
            m = self.triangles.shape[0]
            self._nbuf = (np.empty((m, 3)), np.empty((m, 3)))
            self._vn = np.empty((x.shape[0], 3))
            self._res = np.zeros(4, np.int64)
        if self._prev is not None and self._prev[0] is x_old:
            n_old = self._prev[1]
        else:
            _, c_old, a_old = self._normals(np.asarray(x_old, dtype=np.float64))
            n_old = np.ascontiguousarray(c_old / a_old[:, None])
        # alternate the two normal buffers: n_old may be the one filled last step
        n_new = self._nbuf[1] if n_old is self._nbuf[0] else self._nbuf[0]
        vol, area = _sk.guard_scan(x, self.triangles, n_old, True, n_new, self._vn, self._res)
        code, idx, count = int(self._res[0]), int(self._res[1]), int(self._res[2])
        if code == _sk.NON_FINITE:
            self._fail("non-finite node positions (NaN or Inf)", t)
        if code == _sk.DEGENERATE:
            self._fail(f"degenerate (zero-area) triangle {idx}", t)
        if code == _sk.FLIPPED:
            self._fail(f"inverted triangle {idx} (normal flipped within one step; {count} in all)", t)
        if code == _sk.FOLDED:
            self._fail(f"inverted triangle {idx} (normal opposite to its vertices' normals; "
                       f"{count} in all)", t)
        return self._check_totals(float(vol), float(area), x_new, n_new, t)

    def _check_totals(self, vol, area, x_new, n_new, t):
        dv = vol / self.reference_volume - 1.0
        if abs(dv) > self.max_volume_change:
            self._fail(f"volume changed by {100 * dv:+.3g}% (bound {100 * self.max_volume_change:.3g}%, "
                       "time.max_volume_change)", t,
                       "(a slow drift rather than a blow-up is the discretisation's spurious flux: "
                       "set time.volume_correction = true or refine capsule.mesh_level)")
        da = area / self.reference_area - 1.0
        if abs(da) > self.max_area_change:
            self._fail(f"area changed by {100 * da:+.3g}% (bound {100 * self.max_area_change:.3g}%, "
                       "time.max_area_change)", t)
        self._prev = (x_new, n_new)
        return {"volume": vol, "area": area}

    def check_reference(self, x_new: np.ndarray, x_old: np.ndarray, t: float) -> dict:
        """numpy version of :meth:`check` (same checks, order and messages): the oracle
        the Numba path is tested against."""
        if not np.isfinite(x_new).all():
            self._fail("non-finite node positions (NaN or Inf)", t)
        x0, c, two_a = self._normals(x_new)
        if not (two_a > 0.0).all():
            self._fail(f"degenerate (zero-area) triangle {int(np.argmin(two_a))}", t)
        n_new = c / two_a[:, None]
        if self._prev is not None and self._prev[0] is x_old:
            n_old = self._prev[1]
        else:
            _, c_old, a_old = self._normals(x_old)
            n_old = c_old / a_old[:, None]
        flipped = np.flatnonzero(np.einsum("ij,ij->i", n_new, n_old) <= 0.0)
        if flipped.size:
            self._fail(f"inverted triangle {flipped[0]} (normal flipped within one step; "
                       f"{flipped.size} in all)", t)
        vn = self._inc @ c                       # area-weighted vertex normals (unnormalised)
        vn /= np.sqrt(np.einsum("ij,ij->i", vn, vn))[:, None]
        avg = vn[self.triangles].sum(axis=1)
        folded = np.flatnonzero(np.einsum("ij,ij->i", n_new, avg) <= 0.0)
        if folded.size:
            self._fail(f"inverted triangle {folded[0]} (normal opposite to its vertices' normals; "
                       f"{folded.size} in all)", t)
        vol = float(np.einsum("ij,ij->", x0, c)) / 6.0
        return self._check_totals(vol, 0.5 * float(two_a.sum()), x_new, n_new, t)

    def check_energy(self, energy: float, t: float) -> None:
        """Runaway energy: membrane energy per reference area above ``max_energy`` (G units)."""
        e = energy / self.reference_area
        if not math.isfinite(e) or e > self.max_energy:
            self._fail(f"runaway membrane energy ({energy:.4g}, i.e. {e:.4g} per unit reference area; "
                       f"bound {self.max_energy:g}, time.max_energy)", t)
