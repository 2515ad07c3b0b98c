"""Public handle on the membrane's fused load kernel, for compiled inner loops built in higher
layers (capsule_fem.model.fast_step).  ``force_density(x, *Membrane.kernel_arguments())`` is
the call :meth:`Membrane.force_density` makes; the density is left in the last group's
third array (``Loads.density``)."""
from __future__ import annotations

# the serial kernels: faster than the gather at the sizes and thread counts measured
from ._kernels import membrane_force_density_serial as force_density

__all__ = ["force_density"]
