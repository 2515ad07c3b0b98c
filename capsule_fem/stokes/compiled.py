"""Public handles on the Stokes kernels of the lambda = 1 velocity, for compiled inner loops
built in higher layers (capsule_fem.model.fast_step).  With the groups of
:meth:`StokesSolver.compiled_single_layer`, the calls

    nodal_geometry(x, tri, w, a); apply_gradient(L, x, uinf)
    single_layer((x, tri, w, a), f, load, rule, near, skip, s)
    u = s * scale + uinf

are those :meth:`StokesSolver.velocity` makes at lambda = 1 (the same kernels, the same
arithmetic)."""
from __future__ import annotations

from ._kernels import nodal_geometry, single_layer
from .flows import _apply_gradient as apply_gradient

__all__ = ["apply_gradient", "nodal_geometry", "single_layer"]
