"""End to end: a spurious membrane torque changes the orbit a capsule reaches (slow).

Paper (Zhang & Graham 2020, Section III.B, Fig. 8): AR 2, kB 0.2, lambda 5, Ca 1.0 has a
single attractor, rolling (theta_bar_eq = 0).  Released at alpha = 5 deg the capsule must
therefore drift towards the vorticity axis.  With the raw pointwise bending load (net
torque up to ~2 % of sum |F| with c0 = "rest") our capsule instead drifted towards the
shear plane (theta_bar 7.8 -> 19.8 deg over t = 50 -> 150); with the balanced load (the
default) and with the variational load it rolls (5.1 -> 3.0).  docs/reports/reproduction.md.
"""
import numpy as np
import pytest

from capsule_fem.rundir.diagnostics import read_diagnostics
from capsule_fem.membrane.membrane import Membrane
from capsule_fem.model.model import build_model
from capsule_fem.post.orbits import theta_bar
from capsule_fem.run.runner import Run
from capsule_fem.model.scene import parse_scene

pytestmark = pytest.mark.slow


def _scene(out):
    return parse_scene({
        "capsule": {"shape": "prolate", "aspect_ratio": 2.0, "mesh_level": 2, "orientation_deg": [90.0, 5.0]},
        "membrane": {"law": "skalak", "skalak_C": 10.0, "bending_modulus": 0.2, "spontaneous_curvature": "rest"},
        "flow": {"kind": "simple-shear", "capillary_number": 1.0, "viscosity_ratio": 5.0},
        "time": {"t_end": 150.0, "dt_factor": 0.02, "volume_correction": True},
        "output": {"dir": str(out), "diagnostics_every": 0.1, "vtk_every": 0.0, "checkpoint_every": 50.0},
    })


def _theta_bar_drift(tmp_path, bending_force):
    out = tmp_path / bending_force
    sc = _scene(out)
    model = build_model(sc)
    m = model.membrane
    model.membrane = Membrane(model.reference, m.law, bending_modulus=m.bending_modulus,
                              spontaneous_curvature="rest", bending_force=bending_force)
    Run(sc, out, quiet=True, model=model).execute()
    d = read_diagnostics(out / "diagnostics.h5")
    t, th = np.asarray(d["t"]), np.asarray(d["theta_deg"])
    tb = theta_bar(t, th, 50.0)
    return tb[np.searchsorted(t, 50.0)], tb[-1]


@pytest.mark.parametrize("bending_force", ["balanced", "variational"])
def test_torque_free_bending_load_rolls_like_the_paper(tmp_path, bending_force):
    early, late = _theta_bar_drift(tmp_path, bending_force)
    # seen 5.1 -> 3.0 deg (both loads); the paper's attractor is 0: theta_bar must fall by
    # at least 1 deg over t = 50..150 and end below the 5 deg release angle
    assert late < early - 1.0 and late < 5.0


def test_raw_pointwise_load_drifts_away_from_the_paper(tmp_path):
    # documents why the raw load is not the default: seen 7.8 -> 19.8 deg
    early, late = _theta_bar_drift(tmp_path, "pointwise")
    assert late > early + 5.0
