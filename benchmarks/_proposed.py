"""Proposed replacements for per-step bookkeeping in files this benchmark's author may not edit
(dynamics.Guards.check, kinematics.remove_volume_flux as used by model.py, Model.shortest_edge).
``apply()`` monkeypatches them so that ``benchmarks/step.py --proposed`` measures their effect;
the lead can paste the bodies into the real modules (same results: tests/test_step_kernels.py
checks the kernels against the numpy expressions)."""
from __future__ import annotations

import numpy as np

from capsule_fem import _step_kernels as _sk


def guards_check(self, x_new, x_old, t):
    """Drop-in body for dynamics.Guards.check (same checks, order and messages)."""
    x = np.ascontiguousarray(x_new, dtype=np.float64)
    tri = self.triangles
    if getattr(self, "_nbuf", None) is None:
        m = tri.shape[0]
        self._nbuf = (np.empty((m, 3)), np.empty((m, 3)))
        self._vn = np.empty((x.shape[0], 3))
        self._res = np.zeros(4, np.int64)
    if self._prev is not None and self._prev[0] is x_old:
        n_old = self._prev[1]
    else:
        _, c_old, a_old = self._normals(x_old)
        n_old = c_old / a_old[:, None]
    n_new = self._nbuf[1] if n_old is self._nbuf[0] else self._nbuf[0]
    vol, area = _sk.guard_scan(x, tri, n_old, True, n_new, self._vn, self._res)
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
    return {"volume": float(vol), "area": float(area)}


def remove_volume_flux(points, triangles, v, incidence=None):
    """Drop-in for kinematics.remove_volume_flux (``incidence`` no longer needed)."""
    x = np.ascontiguousarray(points, dtype=np.float64)
    vv = np.ascontiguousarray(v, dtype=np.float64)
    out = np.empty_like(vv)
    _sk.remove_volume_flux(x, np.ascontiguousarray(triangles, np.int64), vv, np.empty_like(x), out)
    return out


def model_shortest_edge(self, state) -> float:
    """Drop-in for Model.shortest_edge."""
    return float(_sk.shortest_edge(np.ascontiguousarray(state[: self.n_nodes]), self._edges))


def apply():
    import capsule_fem.dynamics as dyn
    import capsule_fem.model as mdl
    dyn.Guards.check = guards_check
    mdl.remove_volume_flux = remove_volume_flux
    mdl.Model.shortest_edge = model_shortest_edge
