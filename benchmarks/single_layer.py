"""Time of one single-layer velocity against the N^2 floor, in both of its layouts.

Run:  NUMBA_NUM_THREADS=2 .venv/bin/python benchmarks/single_layer.py [--levels=2,3] [--threads=2,1]

For an ellipsoid (an icosphere of 162 / 642 / ... nodes scaled by 1.3 x 0.9 x 0.8) and a smooth
load, at each Numba thread count:
  velocity   ``StokesSolver(mesh).velocity(x, f)`` at lambda = 1: the fused single layer
             (point sum + self-triangle and near-triangle corrections)
  floor      the bare N^2 point-Stokeslet sum ``capsule_fem.stokes._kernels.stokeslet_sum``
             (the nodes read by component)
  rows       the same sum reading (N, 3) rows (benchmarks/_floor_rows.py), the floor of the
             performance report up to its section 9
min / median over batches of the mean time per call (benchmarks/_timing.py), and the ratios
velocity / floor and rows / floor of the minima, all measured in this run.  First calls (Numba
compile or cache load) are made before timing and not counted.
"""
from __future__ import annotations

import os
import sys
import time

import numpy as np

import _timing  # benchmarks/_timing.py (this folder is on sys.path when run as a script)
from _floor_rows import stokeslet_sum_rows


def main(argv):
    import numba
    from capsule_fem.mesh.shapes import icosphere
    from capsule_fem.stokes import _kernels as bk
    from capsule_fem.stokes.solver import StokesSolver
    levels, counts = (2, 3), sorted({numba.config.NUMBA_NUM_THREADS, 1}, reverse=True)
    for a in argv:
        if a.startswith("--levels="):
            levels = tuple(int(v) for v in a.split("=", 1)[1].split(","))
        if a.startswith("--threads="):
            counts = [int(v) for v in a.split("=", 1)[1].split(",")]
    print(f"date (UTC): {time.strftime('%Y-%m-%d %H:%M', time.gmtime())}; cpu count {os.cpu_count()}; "
          f"load average {os.getloadavg()[0]:.2f}")
    print(f"{'nodes':>6} {'threads':>7} {'velocity us min/med':>21} {'floor us':>9} {'rows us':>9} "
          f"{'velocity/floor':>14} {'rows/floor':>10}")
    for level in levels:
        mesh = icosphere(level)
        x = np.ascontiguousarray(mesh.points * np.array([1.3, 0.9, 0.8]))
        f = np.sin(2.0 * x[:, [1, 2, 0]]) - 0.3 * x
        solver = StokesSolver(mesh)
        out = np.zeros_like(x)
        for nth in counts:
            numba.set_num_threads(nth)
            tv = _timing.per_call(lambda: solver.velocity(x, f), 0.2, 9)
            tf = _timing.per_call(lambda: bk.stokeslet_sum(x, f, out), 0.1, 9)
            tr = _timing.per_call(lambda: stokeslet_sum_rows(x, f, out), 0.1, 9)
            print(f"{x.shape[0]:6d} {nth:7d} {tv[0] * 1e6:10.1f}/{tv[1] * 1e6:10.1f} "
                  f"{tf[0] * 1e6:9.1f} {tr[0] * 1e6:9.1f} {tv[0] / tf[0]:14.2f} {tr[0] / tf[0]:10.2f}",
                  flush=True)
        numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)


if __name__ == "__main__":
    main(sys.argv[1:])
