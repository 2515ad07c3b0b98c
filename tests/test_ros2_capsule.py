"""The linearly implicit scheme on capsules (``time.scheme = "ros2"``): its stiff matrix, its
order, its steps' independence of the mesh, and the contracts every scheme keeps
(resume bit for bit, guards, bad input).

W = (2 / (1 + lambda)) S K / Ca (capsule_fem.model.model.Model.stiff_jacobian) leaves out the
non-stiff parts of the Jacobian; on mesh-scale perturbations, where the stiffness lives, they
are the smaller part, and the W-method keeps its order and stability for any W within a
factor 4 gamma = 6.8 of the stiff part (Verwer et al. 1999; tests/test_rosenbrock.py).
"""
from __future__ import annotations

import numpy as np
import pytest

from capsule_fem.model.model import build_model
from capsule_fem.model.scene import SceneError, parse_scene
from capsule_fem.rundir.diagnostics import read_diagnostics
from capsule_fem.run.runner import run
from helpers.loops import same_checkpoint, same_diagnostics


def _scene(level=1, **over):
    d = {"capsule": {"shape": "prolate", "aspect_ratio": 2.0, "mesh_level": level,
                     "orientation_deg": [90.0, 30.0]},
         "membrane": {"bending_modulus": 0.2}, "flow": {"capillary_number": 0.65},
         "time": {"t_end": 1.0, "scheme": "ros2", "tolerance": 1e-2},
         "output": {"diagnostics_every": 0.05, "vtk_every": 0.0, "checkpoint_every": 0.5}}
    for k, v in over.items():
        sec, key = k.split("__")
        d[sec][key] = v
    return d


@pytest.mark.parametrize("lam,bound", [(1.0, 0.1), (5.0, 0.3)])
def test_stiff_matrix_holds_the_mesh_scale_jacobian(lam, bound):
    # J v by central differences of the state velocity along node-to-node noise, against W v:
    # measured 0.033 (lambda 1) and 0.11 (lambda 5) at level 2, falling with refinement; the
    # bounds leave a margin and stay far inside the W-method's factor 6.8
    sc = parse_scene(_scene(2, flow__viscosity_ratio=lam, time__volume_correction=False))
    m = build_model(sc)
    x = m.initial_state() * [1.05, 1.0, 0.97]
    v = np.random.default_rng(0).normal(size=x.shape)
    e = 1e-6
    jv = (m.state_velocity(x + e * v, 0.0) - m.state_velocity(x - e * v, 0.0)) / (2 * e)
    wv = m.stiff_jacobian(x)(v)
    assert np.linalg.norm(wv - jv) / np.linalg.norm(jv) < bound


@pytest.mark.parametrize("scheme,tolerance", [("ros2", 1e-2), ("ros34pw2", 1e-3)])
def test_steps_are_set_by_accuracy_not_by_the_mesh(tmp_path, scheme, tolerance):
    # the explicit bending cap shrinks as l_min^3 (8x per level); the implicit schemes' caps
    # do not bind and their step count at one tolerance moves little from level 1 to level 2
    counts = {}
    for level in (1, 2):
        sc = _scene(level, time__scheme=scheme, time__tolerance=tolerance)
        s = run(parse_scene(sc), tmp_path / f"L{level}", quiet=True)
        counts[level] = s["steps"]
        assert set(s["step_limits"]) <= {"start", "tolerance"}, s["step_limits"]
    assert counts[2] <= 2.0 * counts[1], counts


def test_resume_is_bitwise_the_uninterrupted_run(tmp_path):
    sc = parse_scene(_scene(1, flow__viscosity_ratio=5.0))
    run(sc, tmp_path / "whole", quiet=True)
    half = parse_scene(_scene(1, flow__viscosity_ratio=5.0, time__t_end=0.5))
    run(half, tmp_path / "parts", quiet=True)
    run(sc, tmp_path / "parts", quiet=True, resume=True)
    same_diagnostics(tmp_path / "whole", tmp_path / "parts")
    same_checkpoint(tmp_path / "whole", tmp_path / "parts")


def test_agrees_with_abm4_within_the_time_error(tmp_path):
    # the heavy case's parameters (kB 0.2, lambda 5, Ca 0.65) at level 1 to t = 1: D and
    # theta of ros2 at tolerance 1e-3 against abm4 at 1e-6 (whose time error is far smaller)
    a = run(parse_scene(_scene(1, flow__viscosity_ratio=5.0, time__tolerance=1e-3)), tmp_path / "r",
            quiet=True)
    b = run(parse_scene(_scene(1, flow__viscosity_ratio=5.0, time__scheme="abm4", time__tolerance=1e-6)),
            tmp_path / "a", quiet=True)
    da, db = read_diagnostics(tmp_path / "r" / "diagnostics.h5"), read_diagnostics(tmp_path / "a" / "diagnostics.h5")
    assert np.allclose(da["t"], db["t"], atol=1e-12)
    assert np.abs(da["taylor_deformation"] - db["taylor_deformation"]).max() < 1e-3
    assert np.abs(da["theta_deg"] - db["theta_deg"]).max() < 0.1
    assert a["rejected_steps"] >= 0 and a["krylov_iterations"] > 0


def test_a_drop_is_refused_in_one_line():
    with pytest.raises(SceneError) as ei:
        parse_scene({"membrane": {"law": "tension"}, "time": {"scheme": "ros2"}}, source="s.toml")
    msg = str(ei.value)
    assert "\n" not in msg and msg.startswith("s.toml: time.scheme:") and '"ab2"' in msg
