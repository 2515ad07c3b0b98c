"""`make demo`: a short version of the paper's prolate-capsule case.

Runs examples/prolate_shear.toml to t = 5 (about 6000 steps; ~10 s on an idle
2-core machine after Numba's first compilation, which is cached) into
runs/demo/, with VTK frames every 0.5 time units, then renders the last frame to
runs/demo/snapshot.png (side view, markers in red, coloured by the speed).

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
    ap.add_argument("--t-end", type=float, default=5.0)
    args = ap.parse_args(argv)

    from capsule_fem.runner import run
    from capsule_fem.scene import load_scene

    scene = load_scene(HERE / "prolate_shear.toml",
                       [f"time.t_end={args.t_end}", "output.vtk_every=0.5", "output.checkpoint_every=4.0"])
    out = Path(args.out)
    summary = run(scene, out, force=True)
    f = summary["final"]
    print(f"final: theta = {f['theta_deg']:.2f} deg, phi = {f['phi_deg']:.2f} deg, "
          f"D = {f['taylor_deformation']:.4f}, [eta] = {f['intrinsic_viscosity']:.4f}")

    from capsule_fem.render import RendererUnavailable, check_renderer, snapshot
    ok, message = check_renderer()
    if not ok:  # say so loudly; the run itself succeeded
        print(f"no PNG snapshot: {message}", file=sys.stderr)
        return 0
    try:
        snapshot(out, out / "snapshot.png", view="side", scalars="velocity")
    except RendererUnavailable as exc:
        print(f"no PNG snapshot: {exc}", file=sys.stderr)
        return 0
    print(f"wrote {out / 'vtk' / 'capsule.pvd'} and {out / 'snapshot.png'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
