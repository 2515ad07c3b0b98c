"""Per-step wall time of the compiled inner loop (capsule_fem.model.fast_step) against today's
Python loop, in the same process, on the demo scene.

Run:  .venv/bin/python benchmarks/compiled_step.py [--t-end=2] [--repeats=3] [--threads=1,2]
      [--level=2] [--set KEY=VALUE ...] [--scene FILE]

Scene: examples/prolate_shear.toml with the settings of examples/demo.py (diagnostics every
0.05, VTK every 0.5, checkpoint every 5; AR 2 prolate, Skalak C = 10, kB = 0.02, lambda = 1,
Ca = 0.2, volume correction on; level 2 = 162 nodes), to ``--t-end``.  Each repeat runs the
scene once with Segment.loop = "compiled" and once with "python" (alternating, so that a
drift of the shared machine's speed hits both), into a temporary directory, and reads
summary.json ``wall_per_step_s`` (the whole run's wall time over its steps: observers and
output included, as a user sees it) and the process CPU seconds per step of the same run
(time.process_time: on a shared, loaded machine the wall time mostly measures the waiting,
the CPU time what the step costs).  Printed: min and median over repeats of each, and the
min / median of the per-pair ratio python / compiled, for each Numba thread count
(numba.set_num_threads).  Both loops' diagnostics are compared bitwise in every pair.

Compile cost is kept out: before the timed runs the compiled loop is built and one compiled
step taken (Numba compiles advance_ab2 on the first call, or loads it from its cache), and
that first call's wall time is printed separately, as is a warm-up run of each loop.
"""
from __future__ import annotations

import argparse
import hashlib
import json
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SCENE = ROOT / "examples" / "prolate_shear.toml"
DEMO = ["output.vtk_every=0.5", "output.checkpoint_every=5.0"]


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def first_call_seconds(sets, scene=SCENE) -> float:
    """Wall seconds of building the compiled loop and its first (one-step) call."""
    from capsule_fem.model.fast_step import CompiledLoop
    from capsule_fem.model.model import build_model
    from capsule_fem.model.scene import load_scene
    from capsule_fem.stepping.guards import Guards
    from capsule_fem.stepping.integrators import make_integrator
    sc = load_scene(scene, sets)
    model = build_model(sc)
    guards = Guards(model.triangles, 1.0, 1.0, max_volume_change=1e9, max_area_change=1e9)
    t0 = time.perf_counter()
    loop = CompiledLoop.build(sc, model, guards, "compiled")
    loop.advance(model.initial_state(), 0.0, 1.0, 1.0, 1,
                 make_integrator("ab2", error_control=sc.time.tolerance > 0))
    return time.perf_counter() - t0


def one_run(loop: str, sets, out: Path, scene=SCENE) -> tuple[float, int, str, float]:
    from capsule_fem.model.scene import load_scene
    from capsule_fem.run.loop import Segment
    from capsule_fem.run.runner import run
    Segment.loop = loop
    sc = load_scene(scene, sets)
    c0 = time.process_time()
    try:
        s = run(sc, out, force=True, quiet=True)
    finally:
        Segment.loop = None
    cpu = (time.process_time() - c0) / max(int(s["steps"]), 1)
    return float(s["wall_per_step_s"]), int(s["steps"]), _sha(out / "diagnostics.h5"), cpu


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--t-end", type=float, default=2.0)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--threads", default="1,2")
    ap.add_argument("--level", type=int, default=2)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--json", default=None, help="write the results here")
    ap.add_argument("--scene", default=str(SCENE),
                    help="scene file (default examples/prolate_shear.toml, the demo's)")
    args = ap.parse_args(argv)
    scene = Path(args.scene)
    import numba
    sets = DEMO + [f"time.t_end={args.t_end}", f"capsule.mesh_level={args.level}"] + args.set
    print(f"scene {scene.name} {' '.join(sets)}")
    print(f"compiled loop: build + first call (compile or cache load) {first_call_seconds(sets, scene):.2f} s")
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for nt in [int(x) for x in args.threads.split(",")]:
            numba.set_num_threads(nt)
            w0 = time.perf_counter()
            one_run("compiled", sets, tmp / "warm_c", scene)
            one_run("python", sets, tmp / "warm_p", scene)
            print(f"threads {nt}: warm-up runs {time.perf_counter() - w0:.1f} s")
            comp, pyth, ratio, cc, cp, cratio = [], [], [], [], [], []
            for _ in range(args.repeats):
                wc, nc, hc, uc = one_run("compiled", sets, tmp / "c", scene)
                wp, npy, hp, up = one_run("python", sets, tmp / "p", scene)
                cc.append(uc)
                cp.append(up)
                cratio.append(up / uc)
                if (nc, hc) != (npy, hp):
                    print(f"  WARNING: the loops differ (steps {nc} / {npy}, diagnostics sha "
                          f"{hc[:12]} / {hp[:12]})")
                comp.append(wc)
                pyth.append(wp)
                ratio.append(wp / wc)
            row = {"steps": nc, "compiled_s": [min(comp), float(np.median(comp))],
                   "python_s": [min(pyth), float(np.median(pyth))],
                   "ratio_python_over_compiled": [min(ratio), float(np.median(ratio))],
                   "cpu_compiled_s": [min(cc), float(np.median(cc))],
                   "cpu_python_s": [min(cp), float(np.median(cp))],
                   "cpu_ratio_python_over_compiled": [min(cratio), float(np.median(cratio))],
                   "diagnostics_sha256": hc}
            results[nt] = row
            print(f"threads {nt}: {nc} steps; wall_per_step_s min / median: compiled "
                  f"{1e3 * row['compiled_s'][0]:.3f} / {1e3 * row['compiled_s'][1]:.3f} ms, "
                  f"python {1e3 * row['python_s'][0]:.3f} / {1e3 * row['python_s'][1]:.3f} ms; "
                  f"ratio python/compiled min / median {row['ratio_python_over_compiled'][0]:.2f} / "
                  f"{row['ratio_python_over_compiled'][1]:.2f}")
            print(f"threads {nt}: CPU s per step min / median: compiled "
                  f"{1e3 * row['cpu_compiled_s'][0]:.3f} / {1e3 * row['cpu_compiled_s'][1]:.3f} ms, "
                  f"python {1e3 * row['cpu_python_s'][0]:.3f} / {1e3 * row['cpu_python_s'][1]:.3f} ms; "
                  f"ratio min / median {row['cpu_ratio_python_over_compiled'][0]:.2f} / "
                  f"{row['cpu_ratio_python_over_compiled'][1]:.2f}")
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
