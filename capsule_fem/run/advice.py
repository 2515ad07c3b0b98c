"""What to change when a guard stops a run: one scene key and a value that cures the cause
the guard found.

The guards (:mod:`capsule_fem.stepping.guards`) say *what* failed (``InstabilityError.kind``);
the time loop knows *what set the failing step* (the limit: ``"shear"``, ``"bending"``,
``"max_dt"`` under the fixed rule and at the first steps of error control; the error estimate,
``"tolerance"``, and the controller's ``"growth"``/``"shrink"``, under ``time.tolerance``).
From the two:

* a steady volume drift with ``time.volume_correction = false`` is the discretisation's
  spurious volume flux, not the step: the advice is the correction (a finer mesh leaks
  less, docs/theory.md "Motion of the nodes").  With the correction on, the semi-discrete
  system keeps the volume exactly, so a drift left is the time error: the step advice;
* an area or an energy past its bound that got there smoothly (a stretch that grows step by
  step, an energy that less than doubled since the last record) is the physics of the case
  outrunning its bound: the advice raises the bound (``time.max_area_change`` to twice the
  change, ``time.max_energy`` to ten times the energy, neither below its default);
* everything else (an oscillation, a fold, a blow-up of the volume, area or energy) is a step
  past the explicit stability limit: the advice names what set that step.  A stability cap is
  brought to at most the error-controlled cap of the scheme at the scene's viscosity ratio
  (:func:`capsule_fem.stepping.control.tolerance_caps`, below the measured limits of
  docs/reports/stability.md with a margin), or halved if it is already below; under error
  control a step the estimate set gets a tenfold tighter ``time.tolerance``.  Under the
  linearly implicit ``ros2`` and ``ros34pw2`` no cap is a stability limit: a failed step was too long for
  accuracy, so the advice is a tighter tolerance (or, under the fixed rule, half the cap).
"""
from __future__ import annotations

import math

from capsule_fem.model.scene import SHAPES, TimeSection
from capsule_fem.stepping.control import tolerance_caps
from capsule_fem.stepping.guards import InstabilityError
from capsule_fem.stepping.integrators import make_integrator

__all__ = ["advise"]

# a bound raised by the advice is at least the scene's default
DEFAULT_AREA_CHANGE = TimeSection.model_fields["max_area_change"].default
DEFAULT_ENERGY = TimeSection.model_fields["max_energy"].default
# the limits of an error-controlled step that the estimate (not a cap) set; "start" (the
# first steps, a fraction of the caps) is a cap's
ESTIMATE_LIMITS = ("tolerance", "growth", "shrink")


def _round_up(x: float) -> float:
    """x rounded up to one significant digit (a bound to write in a scene)."""
    e = math.floor(math.log10(x))
    return math.ceil(x / 10.0 ** e) * 10.0 ** e


def _smaller(value: float, cap: float) -> float:
    """A stability factor to try: the error-controlled cap, or half the value if below it."""
    return cap if value > cap else 0.5 * value


def _step_advice(scene, limit: str | None) -> tuple[tuple[str, object], str]:
    """((key, value), why) for a step past its stability limit."""
    tm = scene.time
    given = {"shear": tm.dt_factor, "bending": tm.bending_dt_factor}
    key = {"shear": "time.dt_factor", "bending": "time.bending_dt_factor"}
    formula = {"shear": "dt_factor Ca l_min", "bending": "bending_dt_factor Ca l_min^3 / kB"}
    if make_integrator(tm.scheme).needs_jacobian:
        # a linearly implicit scheme has no explicit stability limit: a step that went
        # wrong was too long for accuracy
        if tm.tolerance > 0.0:
            return (("time.tolerance", 0.1 * tm.tolerance),
                    f"(the linearly implicit {tm.scheme} has no explicit stability limit: its "
                    f"steps under time.tolerance = {tm.tolerance:.3g} were too long to follow "
                    "the dynamics)")
        which = "bending" if limit == "bending" else "shear"
        return ((key[which], 0.5 * given[which]), f"(the {which} limit set dt here: too long a "
                                                  f"step for {tm.scheme} to follow the dynamics)")
    cap = dict(zip(("shear", "bending"), tolerance_caps(scene.flow.viscosity_ratio, tm.scheme)))
    if tm.tolerance > 0.0 and (limit is None or limit in ESTIMATE_LIMITS):
        # the caps are what keeps an error-controlled step stable: one above the scheme's
        # error-controlled cap is the first thing to bring down, else the tolerance
        over = {"shear": given["shear"] / cap["shear"],
                "bending": (given["bending"] / cap["bending"]
                            if scene.membrane.bending_modulus > 0 else 0.0)}
        worst = max(over, key=over.get)
        if over[worst] <= 1.0:
            return (("time.tolerance", 0.1 * tm.tolerance),
                    f"(error control under time.tolerance = {tm.tolerance:.3g} set this step, "
                    "inside the stable caps: a tighter tolerance takes shorter steps)")
        return ((key[worst], cap[worst]),
                f"(error control under time.tolerance = {tm.tolerance:.3g} set this step, "
                f"but the {worst} cap {formula[worst]} allows steps past the stable limit)")
    under = f"under time.tolerance = {tm.tolerance:.3g}, " if tm.tolerance > 0.0 else ""
    if limit == "max_dt":
        return (("time.max_dt", 0.5 * tm.max_dt), f"({under}time.max_dt set dt here)")
    which = "bending" if limit == "bending" else "shear"
    return ((key[which], _smaller(given[which], cap[which])),
            f"({under}the {which} limit set dt here: {formula[which]})")


def advise(exc: InstabilityError, scene, limit: str | None) -> InstabilityError:
    """The error to raise for ``exc``: the same cause and time, with the key to change.

    ``scene`` is the run's :class:`capsule_fem.model.scene.Scene`; ``limit`` what set the
    failing step (None when not known: the energy guard runs at the records)."""
    tm = scene.time
    if exc.kind == "volume-drift" and not tm.volume_correction:
        level = scene.capsule.mesh_level
        finer = (f"capsule.mesh_level = {level + 1} leaks about 10x less than {level}"
                 if scene.capsule.shape in SHAPES and level < 5 else "a finer mesh leaks less")
        return InstabilityError(exc.cause, exc.t, None,
                                "(the discretisation's spurious volume flux, not the step: the "
                                f"correction removes it; without it, {finer})",
                                kind=exc.kind, advice=("time.volume_correction", "true"))
    if exc.kind == "area-drift" and exc.measured is not None:
        return InstabilityError(exc.cause, exc.t, None,
                                "(the surface stretched steadily, not a blow-up: this capsule at "
                                "this Ca stretches more than the bound allows)", kind=exc.kind,
                                advice=("time.max_area_change",
                                        max(_round_up(2.0 * abs(exc.measured)), DEFAULT_AREA_CHANGE)))
    if exc.kind == "energy-bound" and exc.measured is not None:
        return InstabilityError(exc.cause, exc.t, None,
                                "(the energy grew steadily, not a runaway: the bound is below "
                                "this capsule's elastic energy)", kind=exc.kind,
                                advice=("time.max_energy",
                                        max(_round_up(10.0 * exc.measured), DEFAULT_ENERGY)))
    advice, why = _step_advice(scene, limit)
    if exc.kind == "energy":
        why = why[:-1] + "; or raise time.max_energy if this energy is the physics)"
    elif exc.kind == "area":
        why = why[:-1] + "; or raise time.max_area_change if this stretch is the physics)"
    suggested = advice[1] if advice[0] == "time.dt_factor" else None
    return InstabilityError(exc.cause, exc.t, suggested, why, kind=exc.kind, advice=advice)
