"""A linearly implicit step: ROS2, the two-stage Rosenbrock-W method of Verwer, Spee, Blom &
Hundsdorfer (SIAM J. Sci. Comput. 20, 1999, 1456-1480), for steps set by accuracy rather than
by the stability of the membrane's stiff modes.

The method (docs/theory.md, "Numerics", "The linearly implicit step")::

    (I - gamma h W) k1 = f(x_n, t_n)
    (I - gamma h W) k2 = f(x_n + h k1, t_n + h) - 2 k1
    x_{n+1} = x_n + (3/2) h k1 + (1/2) h k2,         gamma = 1 + 1/sqrt(2)

It is of second order for *any* matrix W (a W-method), and L-stable when W is the Jacobian
of f; for y' = mu y with W = mu / r its amplification factor tends, as h mu -> -inf, to
1 - 2 s + s^2 / 2 with s = r / gamma, inside [-1, 1] for 0 <= r <= 4 gamma = 6.8.  So W
need only capture the stiff part of the Jacobian to within a factor of a few.  The caller
gives W as ``stiff(x)``: a function returning v -> W v at the state x (for a capsule the
mobility times the tangent stiffness of the membrane load, capsule_fem.model.model).  Each
stage's linear system is solved matrix-free to the relative residual ``linear_rtol`` by GCR
(capsule_fem.stepping.krylov) from its right-hand side (no dense matrix is formed), the
stages of a step sharing their search directions (they share the matrix), and
right-preconditioned when the caller also
gives ``precondition``: a function (x, a) -> (v -> P^-1 v) approximating (I - a W)^-1 (for a
capsule a sparse incomplete LU, capsule_fem.model.preconditioner).  The preconditioner is
built at a step's start state and kept while it works: it is built again when a = gamma h
has moved by more than PC_RATIO from its own, or when a solve took more than
PC_REFRESH_ITERATIONS iterations.  Where it was built
(its state and a) and the last solve's iterations go into the history, so a resumed run builds
the same one and stays bit for bit the run that was not interrupted.  A run starts without
one and builds its first only after a solve of more than PC_START_ITERATIONS iterations: where
the solve converges in a few iterations unaided (up to 642 nodes on the paper's cases) building
and applying the factorisation costs more than it saves.

Error control (``time.tolerance > 0``): the embedded first-order solution x_n + h k1
differs from x_{n+1} by ``est = (h / 2) |k1 + k2|`` (largest over the rows), and the
tolerance bounds ``est / h``, per unit time as for the Adams schemes.  est / h grows like h,
so the next step is ``h SAFETY tolerance / (est / h)``, held within [SHRINK, GROW] times h;
a step whose est / h exceeds REJECT times the tolerance is refused
(:class:`StepRejected`, with the step to take instead) and the loop takes it again from
the same state.  The estimate is that of the first-order solution, so the step kept, of
second order, is more accurate than the tolerance says; the presets' tolerances for this
scheme are set by measurement (capsule_fem.model.scene.presets).

Dense output: the cubic Hermite polynomial through (x_n, f_n) and (x_{n+1}, f_{n+1}),
third-order accurate, with f_{n+1} evaluated at the end of the step and kept for the next
step's first stage (so it costs no evaluation).
"""
from __future__ import annotations

import math

import numpy as np

from .adams import Integrator
from .guards import InstabilityError
from .krylov import KrylovFailure, RecyclingSolver

__all__ = ["ROS2", "StepRejected", "GAMMA"]

GAMMA = 1.0 + 1.0 / math.sqrt(2.0)
SAFETY = 0.8
GROW = 2.0
SHRINK = 0.25
REJECT = 2.0
# the first step of an error-controlled run, in units of 1/gammadot, when no cap is smaller
START_STEP = 1e-3
# the stage solves: relative residual and most iterations (matrix products) of each.  GCR
# stops as soon as the residual is under it (restarted GMRES overshoots), and on the paper's
# heaviest case at 642 nodes (ros34pw2, tolerance 1e-4, t = 20) 1e-4 let the solves' error
# into the error estimate: twice the steps of 3e-5 (performance report, section 22)
LINEAR_RTOL = 3e-5
MAX_ITERATIONS = 400
# the preconditioner is built again when gamma h leaves [1 / PC_RATIO, PC_RATIO] times the
# gamma h it was built for, or after a solve of more than PC_REFRESH_ITERATIONS iterations
# (with a fresh one the paper's heaviest case took 3-6 iterations at 642 nodes and 5-9 at
# 2562; performance report, section 21)
PC_RATIO = 1.5
PC_REFRESH_ITERATIONS = 8
# no preconditioner until a solve takes more than this: unaided, the stage solves of that case
# took at most 9 iterations at 642 nodes (where a preconditioner made the run slower) and 15 on
# average at 2562 nodes (where it made it faster; performance report, section 21)
PC_START_ITERATIONS = 12


def _checkpoint_names(scheme: str) -> dict:
    return {"h_next": f"{scheme}_h_next", "pc_x": f"{scheme}_pc_x", "pc_a": f"{scheme}_pc_a",
            "pc_its": f"{scheme}_pc_its"}


class StepRejected(RuntimeError):
    """The step's error estimate exceeded REJECT times the tolerance: take ``h`` instead."""

    def __init__(self, h: float, rate: float):
        self.h = float(h)
        super().__init__(f"step rejected (error estimate per unit time {rate:.3g}); retry with h = {h:.3g}")


def _row_max(a, rows) -> float:
    a = a if rows is None else a[:rows]
    return float(np.sqrt(np.einsum("ij,ij->i", a, a)).max())


class ROS2(Integrator):
    """The Rosenbrock-W method ROS2 of the module docstring; ``stiff`` must be set (the
    function x -> (v -> W v)) before the first step."""

    name = "ros2"
    order = 2
    evaluations_per_step = 2
    can_interpolate = True
    interpolated_records_solve = True
    needs_jacobian = True
    checkpoint_names = _checkpoint_names("ros2")
    #: the diagonal of the stage matrices (I - gamma h W)
    gamma = GAMMA
    #: the error estimate per unit time grows like h ** estimate_power
    estimate_power = 1

    def __init__(self, error_control: bool = False):
        super().__init__()
        self.error_control = error_control
        self.error_rows = None
        self.stiff = None
        self.precondition = None       # (x, a) -> (v -> P^-1 v), or None: no preconditioner
        self.linear_rtol = LINEAR_RTOL
        self.tolerance = 0.0
        self.h_next = None
        self.krylov_iterations = 0     # Krylov iterations over the run (all stages)
        self._pending = None           # (x, t, f(x, t)) to use as the next step's f_n
        self._dense = None             # (x_n, f_n, x_{n+1}, f_{n+1}, h) of the last step
        self._x_step = None            # the state the step in progress started from
        self._pc = None                # the preconditioner's v -> P^-1 v (False: none could be built)
        self._pc_x = self._pc_a = None  # where it was built: state and gamma h
        self._pc_its = 0               # iterations of the last solve
        self._krylov = None            # (W, gamma h, RecyclingSolver) of the step in progress

    # ------------------------------------------------------------------ history
    def history(self) -> dict:
        """The velocity at the current state (the next step's f_n, kept so that a resumed run
        does not evaluate it again: bit for bit the same run), the last step and the next."""
        if self._pending is None:
            return {}
        h = {"v_prev": self._pending[2].copy(), "dt_prev": float(self._dense[4]) if self._dense else 0.0}
        if self.h_next is not None:
            h["h_next"] = float(self.h_next)
        h["pc_its"] = float(self._pc_its)
        if self._pc_x is not None:
            h.update(pc_x=self._pc_x.copy(), pc_a=float(self._pc_a))
        return h

    def restore(self, history: dict) -> None:
        self.reset()
        if history and history.get("v_prev") is not None:
            self._pending = (None, None, np.array(history["v_prev"], dtype=np.float64))
            if history.get("h_next") is not None:
                self.h_next = float(history["h_next"])
            self._pc_its = int(history.get("pc_its") or 0)
            if history.get("pc_x") is not None and history.get("pc_a") is not None:
                # rebuilt where it was built, at the first solve
                self._pc_x = np.array(history["pc_x"], dtype=np.float64)
                self._pc_a = float(history["pc_a"])

    def reset(self) -> None:
        self.h_next = None
        self._pending = None
        self._dense = None
        self._pc = self._pc_x = self._pc_a = None
        self._pc_its = 0
        self._krylov = None

    # ------------------------------------------------------------ step control
    def velocity_at(self, f, x, t):
        """f_n, kept for the next :meth:`step` from the same state and time."""
        return self._velocity(f, x, t, keep=True)

    def propose(self, cap: float, cap_limit: str, v, tolerance: float) -> tuple[float, str]:
        """The next step under ``cap``: (h, what set it)."""
        self.tolerance = float(tolerance)
        if self.h_next is None:
            return (START_STEP, "start") if START_STEP < cap else (cap, cap_limit)
        return (self.h_next, "tolerance") if self.h_next < cap else (cap, cap_limit)

    def _velocity(self, f, x, t, keep=False):
        p = self._pending
        # a restored history holds the velocity at the checkpoint's state (p[0] None)
        if p is not None and (p[0] is None or (p[1] == t and (p[0] is x or np.array_equal(p[0], x)))):
            if p[0] is None:
                p = (x, t, p[2])
            self._pending = p if keep else None
            return p[2]
        v = f(x, t)
        self.evaluations += 1
        self._pending = (x, t, v) if keep else None
        return v

    # --------------------------------------------------------------- the step
    def _preconditioner(self, a: float):
        """v -> P^-1 v for this solve, built again where the module docstring says, or None."""
        if self.precondition is None or (self._pc_x is None and self._pc_its <= PC_START_ITERATIONS):
            return None
        if (self._pc_x is None or not 1.0 / PC_RATIO <= a / self._pc_a <= PC_RATIO
                or self._pc_its > PC_REFRESH_ITERATIONS):
            self._pc, self._pc_x, self._pc_a = None, self._x_step.copy(), a
        if self._pc is None:
            self._pc = self.precondition(self._pc_x, self._pc_a) or False
        return self._pc or None

    def _solve(self, W, r, h: float):
        """k solving (I - gamma h W) k = r by GCR (capsule_fem.stepping.krylov), started from
        k = r and from the directions the step's earlier stages found, right-preconditioned
        by P^-1 (module docstring) where there is one."""
        shape = r.shape
        a = self.gamma * h
        M = self._preconditioner(a)
        try:
            k, its = self._stage_solver(W, a, shape).solve(r, r, self.linear_rtol, MAX_ITERATIONS, M, 1)
        except KrylovFailure as exc:
            k, its = None, exc.iterations
        self.krylov_iterations += its
        self._pc_its = its
        if k is None and M is not None and not np.array_equal(self._pc_x, self._x_step):
            self._pc_x = None          # built at an earlier state: once more with a fresh one
            return self._solve(W, r, h)
        if k is None or not np.all(np.isfinite(k)):
            raise InstabilityError(f"the linear solve of the implicit step did not converge "
                                   f"(GCR, {its} iterations, relative residual "
                                   f"{self.linear_rtol:g} not reached)", 0.0)
        return k.reshape(shape)

    def _stage_solver(self, W, a: float, shape):
        """The step's solver of (I - a W) k = r: one per step (W and a), so its stages share
        their search directions; a retried step starts a new one."""
        s = self._krylov
        if s is None or s[0] is not W or s[1] != a:
            def matvec(v):
                return v - a * W(v.reshape(shape)).ravel()
            s = self._krylov = (W, a, RecyclingSolver(matvec))
        return s[2]

    def _begin(self, f, x, t):
        """The step's start: the state as floats, f_n and W at x_n."""
        if self.stiff is None:
            raise RuntimeError(f"{type(self).__name__}.stiff (x -> (v -> W v)) is not set")
        x = np.asarray(x, dtype=np.float64)
        self._x_step = x
        return x, self._velocity(f, x, t, keep=True), self.stiff(x)

    def step(self, f, x, t, h):
        x, f0, W = self._begin(f, x, t)
        try:
            k1 = self._solve(W, f0, h)
            f1 = f(x + h * k1, t + h)
            self.evaluations += 1
            k2 = self._solve(W, f1 - 2.0 * k1, h)
        except InstabilityError as exc:
            raise InstabilityError(exc.cause, t + h) from None
        x_new = x + (1.5 * h) * k1 + (0.5 * h) * k2
        self._control(lambda: 0.5 * _row_max(k1 + k2, self.error_rows), h)      # est / h
        return self._finish(f, x, f0, x_new, t, h)

    def _control(self, rate_of, h: float) -> None:
        """Under error control, refuse the step (StepRejected) or set the next one from the
        estimate per unit time ``rate_of()``, which grows like h ** estimate_power."""
        if not (self.error_control and self.tolerance > 0.0):
            self.h_next = None
            return
        rate = rate_of()
        factor = (SAFETY * self.tolerance / max(rate, 1e-300)) ** (1.0 / self.estimate_power)
        if rate > REJECT * self.tolerance:
            # the loop takes the step again from the same state at the step propose() gives
            self.h_next = h * max(SHRINK, factor)
            raise StepRejected(self.h_next, rate)
        self.h_next = h * min(GROW, max(SHRINK, factor))

    def _finish(self, f, x, f0, x_new, t, h):
        """f at the step's end, kept as the next step's f_n and for the dense output."""
        f_new = f(x_new, t + h)
        self.evaluations += 1
        self._pending = (x_new, t + h, f_new)
        self._dense = (x, f0, x_new, f_new, h)
        return x_new

    # ------------------------------------------------------------ dense output
    def dense_state(self, x_old, s: float):
        """The cubic Hermite state at s into the step just taken from ``x_old``."""
        d = self._dense
        if d is None or not (d[0] is x_old or np.array_equal(d[0], x_old)):
            return None
        x0, f0, x1, f1, h = d
        u = s / h
        h00, h10 = (1 + 2 * u) * (1 - u) ** 2, u * (1 - u) ** 2
        h01, h11 = u * u * (3 - 2 * u), u * u * (u - 1)
        return h00 * x0 + (h10 * h) * f0 + h01 * x1 + (h11 * h) * f1
