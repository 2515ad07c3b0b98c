#!/usr/bin/env python3
"""How the loss of stability of the in-plane orbit (set C: AR 2, kB 0.2, lambda 5, under "sum")
moves with the spurious rigid-body part of the pointwise bending load.

    python checks/torque_sensitivity.py [--beta 0.25,0.5] [--ca 0.8,1,1.25,1.5,1.75]
        [--theta0 86,89] [--t-probe 80] [--level 2] [--runs-root runs/torque]
        [--csv docs/data/torque_sensitivity_samples.csv] [--csv-fit docs/data/torque_sensitivity_fit.csv]
        [--plot docs/images/torque_sensitivity.png]

The balanced load is the pointwise Meyer load less its rigid-body part R (the net force and
torque spread as a rigid motion would spread them; docs/theory.md, the bending load). Here the
load is

    f_beta = f_balanced + beta (f_pointwise - f_balanced) = f_pointwise - (1 - beta) R,

so beta = 0 is the balanced load and beta = 1 the paper's raw one, and beta scales the net
torque the load carries. For each (beta, Ca) probes start at theta0 near 90 deg and run to
``--t-probe``; the drift rate of theta_bar (capsule_fem.drift.measure_probe, the first 10
units dropped) against x = 90 - theta_bar is fitted by rate = a x + b x^3 through the probes
(two probes: solved exactly, errors propagated from the probes' rate errors). a > 0: the plane
is stable; b > 0 at the crossing: the loss is supercritical (a stable off-plane branch is born),
b < 0: subcritical (checks/criticality_lambda5.py). The crossing a = 0 is interpolated linearly
in Ca between the grid points where a changes sign. The runs are in-process (the load
is replaced on the model the runner builds), one after the other, with ``ros34pw2`` at
tolerance 1e-4.
"""
from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from criticality_lambda5 import _floats, fit_odd_cubic  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SCENE = ROOT / "examples" / "paper" / "C_kb0.2_lam5_Ca0.8_alpha85.toml"


def _mixed_builder(beta: float):
    """build_model for the runner: the balanced scene's model with f_beta as its load."""
    from capsule_fem.model.model import build_model

    def build(scene):
        model = build_model(scene)
        raw = build_model(scene.model_copy(update={"membrane": scene.membrane.model_copy(
            update={"bending_force": "pointwise"})}))
        fb, fp = model.membrane.force_density, raw.membrane.force_density
        model.membrane.force_density = lambda x, out=None: (lambda b: b + beta * (fp(x) - b))(fb(x))
        return model
    return build


def probe(beta, ca, theta0, o) -> dict:
    import capsule_fem.run.runner as runner
    from capsule_fem.drift.probes import measure_probe
    from capsule_fem.model.scene import load_scene

    out = Path(o.runs_root) / f"beta{beta:g}_Ca{ca:g}_th{theta0:g}"
    if not (out / "summary.json").is_file():
        scene = load_scene(SCENE, [f"flow.capillary_number={ca}", f"capsule.orientation_deg=[90.0, {theta0}]",
                                   f"capsule.mesh_level={o.level}", "membrane.mean_curvature_convention=sum",
                                   'membrane.bending_force="balanced"', 'time.scheme="ros34pw2"',
                                   "time.tolerance=1e-4", f"time.t_end={o.t_probe}", "output.vtk_every=0",
                                   "output.checkpoint_every=0"])
        build = runner.build_model
        runner.build_model = _mixed_builder(beta)
        try:
            runner.run(scene, out, quiet=True, force=True)
        finally:
            runner.build_model = build
    r = measure_probe(out, t_discard=10.0)["theta"]
    return {"beta": beta, "capillary_number": ca, "theta0_deg": theta0, "theta_bar_deg": r["theta_bar_deg"],
            "rate_deg_per_time": r["rate_deg_per_time"], "rate_err": r["rate_err"]}


def fit(rows) -> dict:
    """a, b of rate = a x + b x^3, x = 90 - theta_bar, with their errors
    (:func:`criticality_lambda5.fit_odd_cubic`; two probes: the exact solution and its errors
    propagated from the probes' rate errors)."""
    return fit_odd_cubic([90.0 - r["theta_bar_deg"] for r in rows], [r["rate_deg_per_time"] for r in rows],
                         [r["rate_err"] for r in rows])


def crossing(f0: dict, f1: dict, c0: float, c1: float) -> dict:
    """Ca where a, linear in Ca between two grid points, is zero; b there; errors from a's and b's."""
    a0, a1 = f0["a"], f1["a"]
    s = a0 / (a0 - a1)
    z = c0 + (c1 - c0) * s
    dz0, dz1 = (c1 - c0) * -a1 / (a0 - a1) ** 2, (c1 - c0) * a0 / (a0 - a1) ** 2
    b = f0["b"] + (f1["b"] - f0["b"]) * s
    return {"crossing_ca": z, "crossing_err": float(np.hypot(dz0 * f0["a_err"], dz1 * f1["a_err"])),
            "b_at_crossing": b, "b_err": float(np.hypot((1 - s) * f0["b_err"], s * f1["b_err"]))}


def plot(fits, path) -> None:
    """The crossing Ca against beta, with its errors and the paper's bracket (Ca 0.6-0.65)."""
    from matplotlib.figure import Figure     # no pyplot: no global state, no display

    rows = [f for f in fits if "crossing_ca" in f]
    fig = Figure(figsize=(5.0, 3.4))
    ax = fig.subplots()
    ax.axhspan(0.6, 0.65, color="0.85", label="the paper's bracket, Ca 0.6-0.65")
    ax.errorbar([f["beta"] for f in rows], [f["crossing_ca"] for f in rows],
                yerr=[f["crossing_err"] for f in rows], fmt="o-", capsize=3,
                label="our loss of the in-plane orbit")
    ax.set_xlabel("beta: share of the pointwise load's rigid-body part")
    ax.set_ylabel("Ca where the plane loses stability")
    ax.set_title("AR 2, kB 0.2, lambda 5, \"sum\", 162 nodes", fontsize=9)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--beta", default="0.25,0.5")
    p.add_argument("--ca", default="0.8,1,1.25,1.5,1.75")
    p.add_argument("--theta0", default="86,89")
    p.add_argument("--t-probe", type=float, default=80.0)
    p.add_argument("--level", type=int, default=2)
    p.add_argument("--runs-root", default="runs/torque")
    p.add_argument("--csv", default=None, help="the probes (samples)")
    p.add_argument("--csv-fit", default=None, help="the crossings per beta")
    p.add_argument("--plot", default=None, help="a picture of the crossings against beta (PNG)")
    o = p.parse_args(argv)
    rows, fits = [], []
    for beta in _floats(o.beta):
        grid = []
        for ca in _floats(o.ca):
            probes = [probe(beta, ca, th, o) for th in _floats(o.theta0)]
            f = fit(probes)
            rows += [{**r, "mesh_level": o.level} for r in probes]
            grid.append((ca, f))
            print(json.dumps({"beta": beta, "Ca": ca, **f}), flush=True)
        zeros = [crossing(f0, f1, c0, c1) for (c0, f0), (c1, f1) in zip(grid, grid[1:]) if f0["a"] * f1["a"] < 0]
        for z in zeros or [{}]:
            fits.append({"beta": beta, "mesh_level": o.level, **z})
        print(f"beta {beta:g}: " + ("; ".join(f"a = 0 at Ca {z['crossing_ca']:.3f} +- {z['crossing_err']:.3f}, "
                                               f"b there {z['b_at_crossing']:+.2e} +- {z['b_err']:.1e}" for z in zeros)
                                     or "no sign change of a on the grid"))
    if o.plot:
        plot(fits, o.plot)
    for path, table in ((o.csv, rows), (o.csv_fit, fits)):
        if path:
            keys = list(dict.fromkeys(k for r in table for k in r))
            with open(path, "w", newline="") as fh:
                w = csv.DictWriter(fh, fieldnames=keys)
                w.writeheader()
                w.writerows(table)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
