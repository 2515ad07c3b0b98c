"""Public handles on the Stokes kernels of the lambda = 1 velocity, for compiled inner loops
built in higher layers (capsule_fem.model.fast_step).  With the groups of
:meth:`StokesSolver.compiled_single_layer`, the calls

    nodal_geometry(x, tri, w, a); apply_gradient(L, x, uinf)
    single_layer((x, tri, w, a), f, load, rule, near, skip, s)
    u = s * scale + uinf

are those :meth:`StokesSolver.velocity` makes at lambda = 1 (the same kernels, the same
arithmetic).  At lambda != 1, with the groups of :meth:`StokesSolver.compiled_second_kind`,
the same single layer gives the right-hand side (``single_layer_weights`` where the double
layer uses pair weights: it fills them, and ``gmres_deflated(..., filled=True)`` reads them), and ``normal_field``, ``rigid_modes``,
``stresslet_matrix`` (dense), ``gmres_deflated`` and ``remove_rigid_part`` are the calls of
``StokesSolver._solve_second_kind``."""
from __future__ import annotations

from ._kernels import (
    gmres_deflated,
    nodal_geometry,
    normal_field,
    remove_rigid_part,
    rigid_modes,
    single_layer,
    single_layer_weights,
    stresslet_matrix,
)
from .flows import _apply_gradient as apply_gradient

__all__ = ["apply_gradient", "gmres_deflated", "nodal_geometry", "normal_field", "remove_rigid_part",
           "rigid_modes", "single_layer", "single_layer_weights", "stresslet_matrix"]
