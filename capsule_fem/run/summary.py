"""``summary.json``: what a completed run reports, computed from its diagnostics file (so a
resumed run's summary covers all of it): the final values, time averages over
``output.average_window``, the volume drift and the cost.

Rheology per flow (:mod:`capsule_fem.post.rheology`): in simple shear ``final`` and
``time_averaged`` hold ``intrinsic_viscosity`` ([eta] = Sigma_xy), ``N1``, ``N2`` as in 0.1;
in planar extension they hold ``intrinsic_extensional_viscosity`` ([eta_P] = Sigma_xx -
Sigma_yy) and ``intrinsic_second_extensional_viscosity`` ([eta_P2] = Sigma_zz - Sigma_yy),
and ``intrinsic_viscosity``, ``N1``, ``N2`` are null (Sigma_xy vanishes there; the keys stay
so that readers of the shear keys find them).  ``rheology`` says which flow and what each
reported quantity is."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from capsule_fem.model.scene import Scene, scene_to_dict
from capsule_fem.rundir.names import DIAGNOSTICS

from .events import EVENT_TOL

__all__ = ["summarise"]


def _clean(v):
    """JSON-safe: NaN/Inf -> None, numpy -> python."""
    if isinstance(v, dict):
        return {k: _clean(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_clean(x) for x in v]
    if isinstance(v, np.ndarray):
        return _clean(v.tolist())
    if isinstance(v, (np.floating, float)):
        v = float(v)
        return v if math.isfinite(v) else None
    if isinstance(v, np.integer):
        return int(v)
    return v


def summarise(out, scene: Scene, steps: int, wall_s: float, V0: float, evaluations: int = 0) -> dict:
    """summary.json content from the diagnostics file (so resumed runs cover all of it)."""
    # h5py and the analysis load on use: importing the runner stays cheap
    from capsule_fem.post.rheology import DEFINITIONS, QUANTITIES, stress_components
    from capsule_fem.rundir.diagnostics import read_diagnostics

    d = read_diagnostics(Path(out) / DIAGNOSTICS)
    t = np.asarray(d["t"])
    flow = scene.flow.kind
    rheology = stress_components(np.asarray(d["particle_stress"]), flow)
    series = {"theta_deg": d["theta_deg"], "phi_deg": d["phi_deg"],
              "taylor_deformation": d["taylor_deformation"], "inclination_deg": d["inclination_deg"],
              **rheology}
    window = scene.output.average_window
    t_last = float(t[-1])
    sel = t >= t_last - window - EVENT_TOL
    final, avg = {}, {}
    for k, y in series.items():
        y = np.asarray(y, float)
        final[k] = float(y[-1])
        ys, ts = y[sel], t[sel]
        if len(ts) > 1 and np.isfinite(ys).all():
            avg[k] = float(np.trapezoid(ys, ts) / (ts[-1] - ts[0]))
        else:
            avg[k] = float(np.nanmean(ys)) if np.isfinite(ys).any() else float("nan")
    for k in QUANTITIES:   # the shear keys are a contract: null where they mean nothing
        final.setdefault(k, None)
        avg.setdefault(k, None)
    vol = np.asarray(d["volume"], float) / V0 - 1.0
    drift_rate = float(np.polyfit(t, vol, 1)[0]) if len(t) > 1 else 0.0
    return _clean({
        "parameters": scene_to_dict(scene),
        "steps": int(steps),
        "velocity_evaluations_this_segment": int(evaluations),
        "t_final": t_last,
        "records": int(len(t)),
        "wall_s": float(wall_s),
        "wall_per_step_s": float(wall_s / steps) if steps else float("nan"),
        "final": final,
        "time_averaged": avg,
        "average_window": {"requested": window, "from": float(t[sel][0]), "to": t_last},
        "rheology": {"flow": flow, "quantities": {k: DEFINITIONS[k] for k in rheology}},
        "volume": {"initial": V0, "final_relative_change": float(vol[-1]),
                   "max_abs_relative_change": float(np.abs(vol).max()),
                   "drift_per_unit_time": drift_rate,
                   "correction": scene.time.volume_correction},
    })
