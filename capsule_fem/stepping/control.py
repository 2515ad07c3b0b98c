"""Error-controlled time stepping (``time.tolerance > 0``): the local error estimate of AB2
and the step-size controller.

Estimate: the AB3 - AB2 difference (an embedded pair that costs no evaluation)
-----------------------------------------------------------------------------
At t_n the integrator holds v_n, v_{n-1}, v_{n-2} (node velocities at t_n, t_n - h1,
t_n - h1 - h2).  AB2 integrates the line through the last two over [t_n, t_n + h]; AB3
the parabola through all three.  They differ by the second divided difference
``d2 = [(v_n - v_{n-1}) / h1 - (v_{n-1} - v_{n-2}) / h2] / (h1 + h2)`` times
``int_0^h s (s + h1) ds``::

    est(h) = |d2| (h^3 / 3 + h1 h^2 / 2)

which is, to leading order, the local truncation error of the AB2 step itself
(``int_0^h (v - line) ds = v''/2 int_0^h s (s + h1) ds + O(h^4)``, and ``d2 -> v''/2``;
at constant step it is the classical (5/12) h^3 x''').  The AB2 - AB1 difference,
``h^2 / 2 |(v_n - v_{n-1}) / h1|``, was not used: it is the error of the first-order
Euler step, one order larger than the error of the step taken, so a tolerance on it
would not mean the error of the run and would over-restrict the step by a factor that
changes with the dynamics.  The norm is the largest Euclidean length over the rows of the
state (nodes and tracked markers), in units of a (the equal-volume sphere radius).

Tolerance: error per unit time
------------------------------
``time.tolerance`` bounds ``est(h) / h``: the local displacement error of any node per
unit of simulated time, in units of a per 1/gammadot.  Per unit time (rather than per
step) the global error of a run to t_end stays near ``tolerance x t_end`` whatever the
number of steps, and halves when the tolerance halves (AB2: est / h ~ h^2).

Controller
----------
The estimate depends on h only through the known polynomial above (v_n, v_{n-1}, v_{n-2}
are known before the step), so the step is chosen a priori, with no rejected steps: the
largest h with ``|d2| (h^2 / 3 + h1 h / 2) <= SAFETY x tolerance``,

    h_err = 2 c / (b + sqrt(b^2 + 4 c / 3)),   b = h1 / 2,   c = SAFETY tolerance / |d2|,

then ``h = min(max(min(h_err, GROW h1), SHRINK h1), stability caps)``: consecutive steps
change by at most a factor 2 either way (AB2's variable-step weights
``(1 + r/2, -r/2)`` with r in [1/2, 2]; the real-axis stability bound of AB2 is
``lambda h <= 2 / (1 + r)``, so a growing step is the dangerous direction), and the
stability caps of :func:`capsule_fem.stepping.timestep.time_step` (shear ``dt_factor Ca
l_min``, bending ``bending_dt_factor Ca l_min^3 / kB``, ``max_dt``) are never exceeded.
When the shrink limit binds, the step is larger than h_err and the tolerance is exceeded
for that step (the next one shrinks further).  The first two steps (no second difference
yet) take ``START_FRACTION`` of the caps.

Landing on events: :func:`land_in_equal_steps` divides the distance to the next
observer time into equal steps no longer than h, so the remaining distance stays a
multiple of the step and steps do not jump at the event.  A landed step is never longer
than the proposal (growth stays <= 2); at the first step of an output interval of n steps
it can be shorter by the factor (n - 1) / n, so in the worst case (a shrink-limited proposal
there) a ratio can fall to (n - 1) / (2 n) of the previous step; tests/test_error_control.py
checks [1/2, 2] on one capsule run (the benchmark runs were not checked).  With
``output.interpolate_diagnostics`` the diagnostics are not among these events: a record is
taken from the dense output of the step that passes it (``Integrator.dense_state``), so the
steps do not depend on the record interval.

The controller's state is the integrator's history (v_{n-1}, v_{n-2}, h1, h2), which the
checkpoint holds; a resumed run is bit-identical to an uninterrupted one.

Third order (``time.scheme = "ab3"``): the AB4 - AB3 estimate
-------------------------------------------------------------
AB3 integrates the parabola through v_n, v_{n-1}, v_{n-2}; AB4 the cubic through those and
v_{n-3}.  They differ by the third divided difference
``d3 = [v_n, v_{n-1}, v_{n-2}, v_{n-3}]`` times ``int_0^h s (s + h1) (s + h1 + h2) ds``::

    est3(h) = |d3| (h^4 / 4 + (2 h1 + h2) h^3 / 3 + h1 (h1 + h2) h^2 / 2)

the leading term of AB3's local error (``d3 -> v^(3) / 6``; at constant step (3/8) h^4
x^(4)).  The tolerance means the same (est3 / h, error per unit time); the a priori step is
the root of the convex cubic ``|d3| (h^3 / 4 + ...) = SAFETY tolerance`` (Newton from above,
:func:`error_step3`), then the same ratio limits and caps.  The first three steps (no third
difference yet) follow the start rule.  AB3's real stability interval is 6/11 of AB2's, so
its default caps are AB2's times AB3_CAP_SCALE = 6/11 (measured: docs/reports/stability.md
section 6).  Its error per unit time falls as h^3 instead of h^2, so where the tolerance,
not a cap, would set AB2's step, AB3's steps are longer at the same accuracy.

AB3's estimate is filtered: the controller sees the median of |d3| at this step and at the
last AB3_MEDIAN_OF - 1 steps taken (fewer at the start of a run: the median of those known).
The bending load's mixed Voronoi area switches formula where a triangle corner turns obtuse,
which puts kinks in the node velocities, where one or two steps see a third difference many
times the smooth one; the raw estimate then halves the step and lets it
grow back over the next steps, and half of AB3's steps sat at the ratio limits on the paper's
heaviest case.  A median of 7 ignores up to three such steps in a row and follows a lasting
change within four steps (docs/reports/performance.md section 13).  The filter's values are
part of the integrator's history, so a resumed run stays bit-identical.

Fourth order (``time.scheme = "abm4"``): the PECE error from the fourth divided difference
-----------------------------------------------------------------------------------------
ABM4 predicts with AB3, evaluates v* there and corrects with the cubic through v*, v_n,
v_{n-1}, v_{n-2} (capsule_fem.stepping.pece.ABM4).  Its local error has two parts of
the same order, h^5: the corrector's own (the integral of v minus the cubic) and the error of
v*, which the predictor's error x* - x(t_n + h) puts there through the Jacobian J and which
the corrector passes on with v*'s weight w*.  With d4 the fourth divided difference of v_n
... v_{n-4} (d4 -> v^(4) / 24), I3(h) = int_0^h s (s + h1) (s + h1 + h2) ds (AB3's, as above)
and I4(h) = int_0^h s (h - s) (s + h1) (s + h1 + h2) ds::

    est4(h) = |d4| |4 w*(h) I3(h) - I4(h)|,   w*(h) = I3(h) / (h (h + h1) (h + h1 + h2))

The first term is w* J (d3 I3) with J v^(3) = v^(4) (d3 -> v^(3) / 6, v^(4) = 24 d4), exact
for a linear system with constant coefficients and the leading-order model elsewhere; the
second is the corrector's (v - cubic = d4 s (s - h) (s + h1) (s + h1 + h2)).  At constant
step they are (27/192) and (19/720) h^5 y^(5) (y' = v), the predictor's 5.3 times the
corrector's and of the other sign: est4 = (27/192 - 19/720) h^5 |y^(5)| = 0.1142 h^5 |y^(5)|
(AB3's error constant times v*'s weight, and AM4's: the local error of a PECE pair whose
predictor is one order lower).  The tolerance
means what it means for AB2 and AB3 (est4 / h, error per unit time, falling as h^4); the a
priori step is the largest h with est4(h) / h <= SAFETY tolerance (:func:`error_step4`: a
bracket, then bisection), then the ratio limits and the caps.  The first four steps (no
fourth difference yet) follow the start rule.  |d4| is filtered as |d3| is under AB3, by a
median over ABM4_MEDIAN_OF = 9 steps: a kink of the bending load (a jump in the slope of the
velocities) enters the four fourth differences whose stencils straddle it (three third
differences), and a median of 9 ignores up to four large values in a row.
ABM4's real stability interval is 1.93 times AB2's and its measured limits are 1.67-2.0 times
AB2's (docs/reports/stability.md section 7), so its default caps are AB2's times
ABM4_CAP_SCALE = 1.67, the smallest measured ratio.  Each step costs two velocity evaluations.
"""
from __future__ import annotations

import numpy as np

from . import _kernels as _k

__all__ = ["LIMIT_NAMES", "SAFETY", "GROW", "SHRINK", "START_FRACTION", "TOLERANCE_DT_FACTOR",
           "TOLERANCE_BENDING_DT_FACTOR", "viscosity_cap_scale", "tolerance_caps", "second_difference_norm", "error_estimate",
           "error_step", "propose_step", "land_in_equal_steps", "third_difference_norm",
           "error_estimate3", "error_step3", "propose_step3", "AB3_CAP_SCALE", "AB3_MEDIAN_OF",
           "filtered_difference", "ABM4_CAP_SCALE", "ROS2_CAP_SCALE", "ABM4_MEDIAN_OF", "fourth_difference_norm", "error_estimate4",
           "error_step4", "propose_step4", "cap_scale"]

# what set a step, by the controller kernels' codes (stepping._kernels: TOLERANCE = 0, ...)
LIMIT_NAMES = ("tolerance", "growth", "shrink", "start", "shear", "bending", "max_dt")
SAFETY = 0.8
GROW = 2.0
SHRINK = 0.5
START_FRACTION = 0.25
# stability caps used under a tolerance unless the scene gives dt_factor / bending_dt_factor:
# below the limits measured in docs/reports/stability.md section 3 (shear c_s in
# [0.113, 0.135) at levels 2-3, [0.095, 0.113) at level 4; bending c_b in [0.8, 0.95) at
# level 2, [0.67, 0.8) at level 3, [0.57, 0.67) at level 4)
TOLERANCE_DT_FACTOR = 0.08
TOLERANCE_BENDING_DT_FACTOR = 0.4
# AB3's caps: its real stability interval is [-6/11, 0] against AB2's [-1, 0] (constant
# step), so the AB2 caps times 6/11 keep AB2's margin to the limit; measured for AB3 in
# docs/reports/stability.md section 6
AB3_CAP_SCALE = 6.0 / 11.0
# ABM4's caps: its measured limits are 1.67-2.0 times AB2's at lambda 1 and 5, level 2
# (docs/reports/stability.md section 7), so AB2's caps times the smallest ratio keep AB2's
# margin to the limit
ABM4_CAP_SCALE = 1.67
# the linearly implicit ROS2 and ROS34PW2 (capsule_fem.stepping.rosenbrock, .ros34pw2) have no explicit stability
# limit: their caps are a safeguard far above the explicit ones, so that accuracy, not a cap,
# sets its steps
ROS2_CAP_SCALE = 1000.0
# the largest cap factor a scene accepts (time.dt_factor, time.bending_dt_factor <= 1e3)
LARGEST_CAP = 1e3
# AB3's controller takes the median of |d3| over this many steps (this one and the ones before)
AB3_MEDIAN_OF = 7
# ABM4's the median of |d4| (a kink enters four fourth differences)
ABM4_MEDIAN_OF = 9
# the lambda range over which viscosity_cap_scale was measured (stability.md section 4b)
_SCALE_MEASURED_UP_TO = 20.0


def viscosity_cap_scale(viscosity_ratio: float) -> float:
    """Factor on the error-controlled stability caps at viscosity ratio lambda.

    A membrane mode of wavenumber k on a flat interface between viscosities mu and lambda mu
    relaxes at a rate ~ 1 / (mu (1 + lambda) k) (the traction jump drives both fluids), so the
    explicit limits of AB2 scale as (1 + lambda) / 2 relative to lambda = 1.  Measured
    (docs/reports/stability.md section 4b, AR 2, Ca 0.2, level 2; lambda 5 also at level 3):
    the shear limit is 0.50x (lambda 0.01 and 0.1), 1.67x (3), 2.37x (5), 8.0x (20) the
    lambda = 1 one and the bending limit 0.50x, 0.60x, 2.0x, 2.83x, >= 8x.  The factor is
    (1 + lambda) / 2 for lambda <= 1 (a smaller cap: at lambda 0.1 the unscaled 0.08 is
    itself unstable) and 1 + 0.4 (lambda - 1) above, a little under the measured shear ratios
    so that the margin to the measured limit stays that of lambda = 1 (shear 1.5-1.7, bending
    1.9-2.2), held at its value at lambda = 20, the largest measured."""
    lam = float(viscosity_ratio)
    if lam <= 1.0:
        return 0.5 * (1.0 + lam)
    return 1.0 + 0.4 * (min(lam, _SCALE_MEASURED_UP_TO) - 1.0)


def cap_scale(scheme: str) -> float:
    """The factor on AB2's error-controlled caps for a scheme: AB3_CAP_SCALE for "ab3",
    ABM4_CAP_SCALE for "abm4", ROS2_CAP_SCALE for the linearly implicit "ros2" and
    "ros34pw2", else 1."""
    return {"ab3": AB3_CAP_SCALE, "abm4": ABM4_CAP_SCALE, "ros2": ROS2_CAP_SCALE,
            "ros34pw2": ROS2_CAP_SCALE}.get(scheme, 1.0)


def tolerance_caps(viscosity_ratio: float = 1.0, scheme: str = "ab2") -> tuple[float, float]:
    """(dt_factor, bending_dt_factor) that cap an error-controlled step when the scene gives
    neither: TOLERANCE_DT_FACTOR and TOLERANCE_BENDING_DT_FACTOR times
    :func:`viscosity_cap_scale`, times :func:`cap_scale` of the scheme (AB3_CAP_SCALE for
    ``"ab3"``, ABM4_CAP_SCALE for ``"abm4"``)."""
    g = viscosity_cap_scale(viscosity_ratio) * cap_scale(scheme)
    return min(TOLERANCE_DT_FACTOR * g, LARGEST_CAP), min(TOLERANCE_BENDING_DT_FACTOR * g, LARGEST_CAP)


def second_difference_norm(v, v1, v2, h1: float, h2: float) -> float:
    """max over rows of |d2|, d2 = [(v - v1) / h1 - (v1 - v2) / h2] / (h1 + h2) (a compiled
    sum for (rows, 3) float arrays, the one the compiled loop calls; numpy otherwise)."""
    arrays = [np.asarray(a) for a in (v, v1, v2)]
    if all(a.ndim == 2 and a.shape == arrays[0].shape and a.dtype == np.float64 for a in arrays):
        return float(_k.second_difference_rows(*(np.ascontiguousarray(a) for a in arrays),
                                               float(h1), float(h2)))
    d2 = ((v - v1) / h1 - (v1 - v2) / h2) / (h1 + h2)
    d2 = np.asarray(d2, dtype=np.float64)
    if d2.ndim >= 2:
        return float(np.sqrt(np.einsum("ij,ij->i", d2.reshape(d2.shape[0], -1),
                                       d2.reshape(d2.shape[0], -1))).max())
    return float(np.abs(d2).max())


def error_estimate(d2_norm: float, h: float, h1: float) -> float:
    """est(h) = |d2| (h^3 / 3 + h1 h^2 / 2): the local error of an AB2 step of size h."""
    return d2_norm * (h ** 3 / 3.0 + 0.5 * h1 * h * h)


def error_step(d2_norm: float, h1: float, tolerance: float, safety: float = SAFETY) -> float:
    """The largest h with error_estimate(d2_norm, h, h1) / h <= safety * tolerance."""
    return float(_k.error_step(float(d2_norm), float(h1), float(tolerance), float(safety)))


def propose_step(cap: float, cap_limit: str, d2_norm: float | None, h_prev: float | None,
                 tolerance: float) -> tuple[float, str]:
    """(h, what set it): "tolerance", "growth" / "shrink" (the ratio limits), "start", or the
    cap's own name ("shear", "bending", "max_dt")."""
    h, code = _k.propose_step(float(cap), LIMIT_NAMES.index(cap_limit),
                              0.0 if d2_norm is None else float(d2_norm), d2_norm is not None,
                              -1.0 if h_prev is None else float(h_prev), float(tolerance),
                              SAFETY, GROW, SHRINK, START_FRACTION)
    return float(h), LIMIT_NAMES[code]


def third_difference_norm(v, v1, v2, v3, h1: float, h2: float, h3: float) -> float:
    """max over rows of |d3|, the third divided difference of (v, v1, v2, v3) at t_n, t_n - h1,
    t_n - h1 - h2, t_n - h1 - h2 - h3 ((rows, 3) float arrays; compiled)."""
    arrays = [np.ascontiguousarray(a, dtype=np.float64) for a in (v, v1, v2, v3)]
    arrays = [a.reshape(a.shape[0], -1) for a in arrays]
    return float(_k.third_difference_rows(*arrays, float(h1), float(h2), float(h3)))


def error_estimate3(d3_norm: float, h: float, h1: float, h2: float) -> float:
    """est3(h) = |d3| (h^4 / 4 + (2 h1 + h2) h^3 / 3 + h1 (h1 + h2) h^2 / 2): the local error
    of an AB3 step of size h (the AB4 - AB3 difference)."""
    return d3_norm * (h ** 4 / 4.0 + (2.0 * h1 + h2) * h ** 3 / 3.0 + 0.5 * h1 * (h1 + h2) * h * h)


def error_step3(d3_norm: float, h1: float, h2: float, tolerance: float,
                safety: float = SAFETY) -> float:
    """The largest h with error_estimate3(d3_norm, h, h1, h2) / h <= safety * tolerance."""
    return float(_k.error_step3(float(d3_norm), float(h1), float(h2), float(tolerance),
                                float(safety)))


def propose_step3(cap: float, cap_limit: str, d3_norm: float | None, h_prev: float | None,
                  h_prev2: float | None, tolerance: float) -> tuple[float, str]:
    """:func:`propose_step` for AB3: the step from the order-3 estimate (``d3_norm`` None
    before three steps, and then the start rule)."""
    return _propose_high(3, cap, cap_limit, d3_norm, h_prev, h_prev2, tolerance)


def _propose_high(order, cap, cap_limit, d_norm, h_prev, h_prev2, tolerance) -> tuple[float, str]:
    have = d_norm is not None
    h, code = _k.propose_step_high(order, float(cap), LIMIT_NAMES.index(cap_limit),
                                   float(d_norm) if have else 0.0, have,
                                   -1.0 if h_prev is None else float(h_prev),
                                   -1.0 if h_prev2 is None else float(h_prev2), float(tolerance),
                                   SAFETY, GROW, SHRINK, START_FRACTION)
    return float(h), LIMIT_NAMES[code]


def fourth_difference_norm(v, v1, v2, v3, v4, h1: float, h2: float, h3: float, h4: float) -> float:
    """max over rows of |d4|, the fourth divided difference of (v, v1, v2, v3, v4) at t_n,
    t_n - h1, ..., t_n - h1 - h2 - h3 - h4 ((rows, 3) float arrays; compiled)."""
    arrays = [np.ascontiguousarray(a, dtype=np.float64) for a in (v, v1, v2, v3, v4)]
    arrays = [a.reshape(a.shape[0], -1) for a in arrays]
    return float(_k.fourth_difference_rows(*arrays, float(h1), float(h2), float(h3), float(h4)))


def error_estimate4(d4_norm: float, h: float, h1: float, h2: float) -> float:
    """est4(h) = |d4| |4 w*(h) I3(h) - I4(h)|: the local error of an ABM4 (PECE) step of size
    h (module docstring)."""
    return float(d4_norm) * float(_k.pece_error_factor(float(h), float(h1), float(h2)))


def error_step4(d4_norm: float, h1: float, h2: float, tolerance: float,
                safety: float = SAFETY) -> float:
    """The largest h with error_estimate4(d4_norm, h, h1, h2) / h <= safety * tolerance."""
    return float(_k.error_step4(float(d4_norm), float(h1), float(h2), float(tolerance),
                                float(safety)))


def propose_step4(cap: float, cap_limit: str, d4_norm: float | None, h_prev: float | None,
                  h_prev2: float | None, tolerance: float) -> tuple[float, str]:
    """:func:`propose_step` for ABM4: the step from the order-4 estimate (``d4_norm`` None
    before four steps, and then the start rule)."""
    return _propose_high(4, cap, cap_limit, d4_norm, h_prev, h_prev2, tolerance)


def filtered_difference(recent, count: int, d_norm: float) -> float:
    """The median of ``d_norm`` and the newest ``count`` values of ``recent`` (a float64 array
    of AB3_MEDIAN_OF - 1 entries, newest first; ABM4_MEDIAN_OF - 1 for ABM4): what AB3's (and
    ABM4's) controller feeds the step rule."""
    return float(_k.median_with(recent, int(count), float(d_norm)))


def land_in_equal_steps(t: float, h: float, t_event: float) -> tuple[float, bool]:
    """``(dt_used, lands)``: the distance to ``t_event`` in equal steps no longer than h."""
    dt, lands = _k.land_in_equal_steps(float(t), float(h), float(t_event))
    return float(dt), bool(lands)
