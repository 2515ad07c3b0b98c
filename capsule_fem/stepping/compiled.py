"""Public handles on the per-step kernels of this subpackage, for compiled inner loops built
in higher layers (capsule_fem.model.fast_step): the guards' fused scan and its result codes,
the AB2 combination and the oscillation guard's constants.  The Python loop uses the same
kernels (Guards.check, AB2._advance), so a compiled loop calling these does the same
arithmetic."""
from __future__ import annotations

from ._kernels import (
           DEGENERATE,
           FLIPPED,
           FOLDED,
           NON_FINITE,
           OK,
           ab2_advance,
           guard_scan,
)
from .guards import OSCILLATION_RATIO, OSCILLATION_STEPS

__all__ = [
           "DEGENERATE",
           "FLIPPED",
           "FOLDED",
           "NON_FINITE",
           "OK",
           "OSCILLATION_RATIO",
           "OSCILLATION_STEPS",
           "ab2_advance",
           "guard_scan",
]
