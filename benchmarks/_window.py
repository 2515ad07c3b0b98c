"""theta_bar, [eta] and N1 of a run over its last time units, shared by the benchmarks
(scripts in this folder import it directly)."""
from __future__ import annotations

from pathlib import Path

import numpy as np


def window_means(run_dir: Path, window: float) -> dict:
    """The means over the run's last ``window`` time units (the record at t_end - window
    included) of theta (deg), [eta] and N1, from its diagnostics.h5."""
    from capsule_fem.post.rheology import stress_components
    from capsule_fem.rundir.diagnostics import read_diagnostics

    d = read_diagnostics(Path(run_dir) / "diagnostics.h5")
    t = np.asarray(d["t"])
    last = t >= t[-1] - window
    stress = stress_components(np.asarray(d["particle_stress"]))
    return {"theta_bar": float(np.mean(np.asarray(d["theta_deg"])[last])),
            "eta": float(np.mean(np.asarray(stress["intrinsic_viscosity"])[last])),
            "N1": float(np.mean(np.asarray(stress["N1"])[last]))}
