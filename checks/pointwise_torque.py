#!/usr/bin/env python3
"""The net torque of the raw pointwise bending load on the states a run reached.

    python checks/pointwise_torque.py RUN_DIR [RUN_DIR ...]

For each run directory, the state of its checkpoint, with the run's scene but
``membrane.bending_force = "pointwise"``: the nodal forces F_i (``Membrane.nodal_forces``),
their torque T about the mean of the nodes, and T / (r sum |F_bend|) and T / (r sum |F|), r
the largest distance of a node from that centre and F_bend = F - F_elastic the bending part
(F_elastic from the same scene with ``bending_modulus = 0``). The elastic load is variational
and the balanced load torque-free, so T is the pointwise bending load's own.
"""
from __future__ import annotations

import sys

import numpy as np

from capsule_fem.model.model import build_model
from capsule_fem.model.scene import load_scene
from capsule_fem.rundir.checkpoint import load_checkpoint


def nodal_forces(run_dir: str, overrides):
    model = build_model(load_scene(f"{run_dir}/scene.toml", overrides))
    x = np.array(model.nodes(np.asarray(load_checkpoint(f"{run_dir}/checkpoint.npz")["state"])))
    return x, model.membrane.nodal_forces(x)


def main(argv=None) -> int:
    for run_dir in (argv if argv is not None else sys.argv[1:]):
        x, F = nodal_forces(run_dir, ['membrane.bending_force="pointwise"'])
        _, F_elastic = nodal_forces(run_dir, ["membrane.bending_modulus=0.0"])
        c = x.mean(axis=0)
        r = float(np.linalg.norm(x - c, axis=1).max())
        T = float(np.linalg.norm(np.cross(x - c, F).sum(axis=0)))
        bend = float(np.linalg.norm(F - F_elastic, axis=1).sum())
        print(f"{run_dir}: {len(x)} nodes, T / (r sum|F_bend|) = {T / (r * bend):.3g}, "
              f"T / (r sum|F|) = {T / (r * float(np.linalg.norm(F, axis=1).sum())):.3g}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
