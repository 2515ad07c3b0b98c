"""Public handles on the per-step kernels of this subpackage, for compiled inner loops built
in higher layers (capsule_fem.model.fast_step): the guards' fused scan and its result codes,
the AB2, AB3 and ABM4 combinations, the oscillation guard's constants and the error controller's kernels
(step proposal, landing, the second, third and fourth differences, the median filter; the functions of :mod:`.control` call them).  The Python loop uses the same
kernels (Guards.check, AB2._advance), so a compiled loop calling these does the same
arithmetic."""
from __future__ import annotations

from ._kernels import (
           BENDING,
           DEGENERATE,
           FLIPPED,
           FOLDED,
           NON_FINITE,
           MAX_DT,
           OK,
           SHEAR,
           ab2_advance,
           ab3_advance,
           adams_weights,
           pece_correct,
           pece_oscillation,
           ab3_weights,
           guard_scan,
           land_in_equal_steps,
           median_with,
           propose_step,
           push_recent,
           second_difference_rows,
           third_difference_rows,
           fourth_difference_rows,
           propose_step_high,
)
from .guards import OSCILLATION_RATIO, OSCILLATION_STEPS

__all__ = [
           "BENDING",
           "DEGENERATE",
           "FLIPPED",
           "FOLDED",
           "NON_FINITE",
           "MAX_DT",
           "OK",
           "OSCILLATION_RATIO",
           "OSCILLATION_STEPS",
           "SHEAR",
           "ab2_advance",
           "ab3_advance",
           "adams_weights",
           "pece_correct",
           "pece_oscillation",
           "ab3_weights",
           "guard_scan",
           "land_in_equal_steps",
           "median_with",
           "propose_step",
           "push_recent",
           "second_difference_rows",
           "third_difference_rows",
           "fourth_difference_rows",
           "propose_step_high",
]
