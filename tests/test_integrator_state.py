"""Each integrator saves and restores its own state behind the one interface
(``history``, ``checkpoint_arrays``, ``checkpoint_history``, ``restore``), so the time loop
names no scheme, and checkpoints keep the array names earlier versions wrote.

The names below are the checkpoint format of capsule-fem 0.2.0 (the extra arrays of
``checkpoint.npz``, docs/guide/outputs.md): a checkpoint written then must resume now, so
they are a file-format contract, written out here rather than read from the code.
"""
from __future__ import annotations

import ast
from pathlib import Path

import numpy as np
import pytest

import capsule_fem
from capsule_fem.model.scene import parse_scene
from capsule_fem.rundir.checkpoint import load_checkpoint
from capsule_fem.run.runner import run
from capsule_fem.stepping.integrators import make_integrator

# scheme, error control -> the extra arrays (besides solver_w) of its checkpoint in 0.2.0
NAMES_0_2 = {
    ("ab2", False): set(),
    ("ab2", True): {"ab2_v_prev2", "ab2_dt_prev2"},
    ("ab3", False): {"ab2_v_prev2", "ab2_dt_prev2"},
    ("ab3", True): {"ab2_v_prev2", "ab2_dt_prev2", "ab3_v_prev3", "ab3_dt_prev3", "ab3_d3_recent"},
    ("abm4", False): {"ab2_v_prev2", "ab2_dt_prev2"},
    ("abm4", True): {"ab2_v_prev2", "ab2_dt_prev2", "ab3_v_prev3", "ab3_dt_prev3",
                     "abm4_v_prev4", "abm4_dt_prev4", "abm4_d4_recent"},
}

SMALL = {
    "capsule": {"shape": "prolate", "aspect_ratio": 2.0, "mesh_level": 1, "orientation_deg": [90.0, 30.0]},
    "flow": {"capillary_number": 0.2},
    "time": {"t_end": 0.3},
    "output": {"diagnostics_every": 0.05, "vtk_every": 0.0, "checkpoint_every": 0.0},
}


@pytest.mark.parametrize("scheme,controlled", sorted(NAMES_0_2))
def test_checkpoint_keeps_each_schemes_array_names(scheme, controlled, tmp_path):
    time = {"scheme": scheme, **({"tolerance": 1e-4} if controlled else {})}
    sc = parse_scene({**SMALL, "time": {**SMALL["time"], **time}})
    run(sc, tmp_path, quiet=True)
    ck = load_checkpoint(tmp_path / "checkpoint.npz")
    assert set(ck["arrays"]) - {"solver_w"} == NAMES_0_2[(scheme, controlled)]
    # the arrays give back the history the integrator had: restored into a fresh one, its
    # history (and so its next step) is the same
    integ = make_integrator(scheme, error_control=controlled)
    integ.restore(integ.checkpoint_history(ck["history"], ck["arrays"]))
    back = integ.history()
    again = integ.checkpoint_arrays(back)
    assert set(again) == NAMES_0_2[(scheme, controlled)]
    for name, a in again.items():
        assert np.array_equal(a, ck["arrays"][name]), name


def test_the_time_loop_names_no_scheme():
    # capsule_fem/run/loop.py reads no scheme by name: no string constant is a scheme's name
    src = Path(capsule_fem.__file__).parent / "run" / "loop.py"
    schemes = {"ab2", "ab3", "abm4", "ros2", "ros34pw2", "rk2"}
    found = [node.value for node in ast.walk(ast.parse(src.read_text()))
             if isinstance(node, ast.Constant) and isinstance(node.value, str)
             and node.value in schemes | {f"{s}_{k}" for s in schemes for k in ("v_prev2", "v_prev3")}]
    assert found == []
