"""The lambda != 1 velocity with the pair weights filled by the right-hand side's single layer
against the same velocity with them filled by GMRES's first application, alternating in one
process.

Run:  .venv/bin/python benchmarks/pair_weights_fill.py [--levels=2,3] [--threads=1,2] [--batches=15]

Scene: the paper's heaviest case (examples/paper/C_kb0.2_lam5_Ca0.65_alpha30.toml: AR 2, Skalak
C = 10, kB = 0.2, lambda = 5, Ca = 0.65) at the given mesh levels, at its rest shape and
membrane load.  Each batch calls ``StokesSolver.velocity`` repeatedly (the time advanced by
1e-3 per call, so the warm start extrapolates as in a run), once with the fill in the single
layer (``single_layer_weights``, the default) and once with it in GMRES (the form before, by
making ``_fills_weights`` return False on that solver), the two batches in turn.  Printed per
level and thread count: ms per call (min and median over batches) of each form, and the ratio
fused / separate of each pair of batches (min / median / max).  A first call of each form, not
counted, loads the Numba cache (or compiles).
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SCENE = ROOT / "examples" / "paper" / "C_kb0.2_lam5_Ca0.65_alpha30.toml"


def _solver(level: int):
    from capsule_fem.model.model import build_model
    from capsule_fem.model.scene import load_scene
    model = build_model(load_scene(SCENE, [f"capsule.mesh_level={level}", "output.vtk_every=0"]))
    x = model.reference.points.copy()
    f = model.membrane.force_density(x) / model.capillary_number
    return model.solver, x, f


def _batch(solver, x, f, fused: bool, calls: int, clock: list) -> float:
    solver._fills_weights = (lambda: fused)
    t0 = time.perf_counter()
    for _ in range(calls):
        clock[0] += 1e-3
        solver.velocity(x, f, clock[0])
    return (time.perf_counter() - t0) / calls * 1e3


def main() -> None:
    import numba
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--levels", default="2,3")
    ap.add_argument("--threads", default="1,2")
    ap.add_argument("--batches", type=int, default=15)
    args = ap.parse_args()
    print(f"{'nodes':>5} {'threads':>7} {'separate ms min/med':>20} {'fused ms min/med':>17} "
          f"{'ratio min/med/max':>18}")
    for level in (int(v) for v in args.levels.split(",")):
        solver, x, f = _solver(level)
        calls = 200 if len(x) < 500 else 40
        clock = [0.0]
        for threads in (int(v) for v in args.threads.split(",")):
            numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))
            for fused in (False, True):
                _batch(solver, x, f, fused, 5, clock)     # cache load / compile, warm start
            sep, fus = [], []
            for _ in range(args.batches):
                sep.append(_batch(solver, x, f, False, calls, clock))
                fus.append(_batch(solver, x, f, True, calls, clock))
            r = np.array(fus) / np.array(sep)
            print(f"{len(x):>5} {numba.get_num_threads():>7} {min(sep):>9.3f} / {np.median(sep):<8.3f} "
                  f"{min(fus):>7.3f} / {np.median(fus):<7.3f} "
                  f"{r.min():>6.3f} / {np.median(r):.3f} / {r.max():.3f}", flush=True)


if __name__ == "__main__":
    main()
