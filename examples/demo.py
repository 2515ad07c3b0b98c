"""`make demo`: a short version of the paper's prolate-capsule case, with pictures.

Runs examples/prolate_shear.toml (AR = 2, kB = 0.02, lambda = 1, Ca = 0.2,
alpha = 5 deg; 162 nodes) to t = 10 into runs/demo/, with VTK frames every 0.5
time units, then writes

* runs/demo/vtk/capsule.pvd, markers.pvd  -- the VTK time series (ParaView, pyvista)
* runs/demo/snapshot.png                  -- last frame, side view, coloured by speed |u|
* runs/demo/sequence.png                  -- side and front views at 6 times (paper Fig. 3 layout)
* runs/demo/plots/theta.png (+ phi, D, stress) -- theta(t) with its running average

The first run also compiles Numba's kernels (cached afterwards; docs/reports/performance.md
has the measured times).  Exit code 1 if no picture could be
made (the message says what the renderer needs); the run itself is kept.

Usage: python examples/demo.py [--out DIR] [--t-end T]
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="runs/demo")
    ap.add_argument("--t-end", type=float, default=10.0)
    args = ap.parse_args(argv)

    from capsule_fem.run.runner import run
    from capsule_fem.model.scene import load_scene

    scene = load_scene(HERE / "prolate_shear.toml",
                       [f"time.t_end={args.t_end}", "output.vtk_every=0.5", "output.checkpoint_every=5.0"])
    out = Path(args.out)
    summary = run(scene, out, force=True)
    f = summary["final"]
    print(f"final: theta = {f['theta_deg']:.2f} deg, phi = {f['phi_deg']:.2f} deg, "
          f"D = {f['taylor_deformation']:.4f}, [eta] = {f['intrinsic_viscosity']:.4f}")

    from capsule_fem.pictures.plots import plot_run
    plots = plot_run(out, out / "plots")

    from capsule_fem.pictures.render import RendererUnavailable, check_renderer, snapshot
    ok, message = check_renderer()
    if not ok:
        print(f"ERROR: no PNG pictures: {message}", file=sys.stderr)
        return 1
    try:
        snapshot(out, out / "snapshot.png", view="side", scalars="velocity")
    except RendererUnavailable as exc:
        print(f"ERROR: no PNG pictures: {exc}", file=sys.stderr)
        return 1
    from capsule_fem.pictures.sequence import load_frames, select_frames, sequence_image
    frames = load_frames(out)
    pick = select_frames([fr.t for fr in frames], count=6)
    sequence_image([frames[k] for k in pick], views=("side", "front"), color_by="tension",
                   file=out / "sequence.png")
    print(f"wrote {out / 'vtk' / 'capsule.pvd'}, {out / 'snapshot.png'}, {out / 'sequence.png'}, "
          + ", ".join(str(p) for p in plots))
    return 0


if __name__ == "__main__":
    sys.exit(main())
