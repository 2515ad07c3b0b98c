"""Time per velocity solve and per full step vs N (dense quadrature), with the fitted exponent.

Run:  NUMBA_NUM_THREADS=2 .venv/bin/python benchmarks/scaling.py [--max-level=5]

Icosphere levels 2..5 (162 / 642 / 2562 / 10242 nodes): the bare N^2 point-Stokeslet floor,
one lambda = 1 velocity solve (single layer with its local corrections), one lambda = 5 solve
in a warm-started stepping sequence (benchmarks/stokes.py), and a full runner step at
lambda = 1 of the AR-2 scene (benchmarks/step.py).  Exponents are least-squares slopes of
log(time) vs log(N) over the two largest sizes and over all sizes.  fmm3dpy is not installed
on this machine (checked at run time), so only the dense path is measured.
"""
from __future__ import annotations

import importlib.util
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from stokes import load, per_call, stepping_sequence  # noqa: E402


def main(argv):
    max_level = 5
    for a in argv:
        if a.startswith("--max-level="):
            max_level = int(a.split("=")[1])
    from capsule_fem import _bim_kernels as bk
    from capsule_fem.geometry import icosphere
    from capsule_fem.stokes import StokesSolver
    from step import Stepper, time_steps
    print(f"date (UTC) {time.strftime('%Y-%m-%d %H:%M', time.gmtime())}; NUMBA_NUM_THREADS="
          f"{os.environ.get('NUMBA_NUM_THREADS', 'unset')}; load average {os.getloadavg()[0]:.2f}; "
          f"fmm3dpy installed: {importlib.util.find_spec('fmm3dpy') is not None}")
    rows = []
    for level in range(2, max_level + 1):
        m = icosphere(level)
        x = m.points.copy()
        f = load(x)
        out = np.zeros_like(x)
        big = level >= 5
        tf = per_call(lambda: bk.stokeslet_sum(x, f, out), 0.05, 5 if big else 9)
        t0 = time.perf_counter()
        s1 = StokesSolver(m, 1.0)
        build = time.perf_counter() - t0
        t1 = per_call(lambda: s1.velocity(x, f), 0.05, 3 if big else 9)
        s5 = StokesSolver(m, 5.0)
        t5, it5 = stepping_sequence(s5, x, load, steps=4 if big else 8, repeats=1 if big else 3)
        st = Stepper(level, 1.0)
        for _ in range(3):
            st.step()
        ts = time_steps(st, 0.2, 3 if big else 5)
        rows.append((m.n_points, tf[0], t1[0], t5[0], it5, ts[0], build))
        print(f"{m.n_points:6d} floor {tf[0] * 1e3:9.3f} ms  solve(l=1) {t1[0] * 1e3:9.3f}  "
              f"solve(l=5) {t5[0] * 1e3:9.3f} ({it5:.1f} its)  step(l=1) {ts[0] * 1e3:9.3f}  "
              f"[solver set-up {build:.2f} s]", flush=True)
    n = np.array([r[0] for r in rows], float)
    print("\nexponent p of time ~ N^p (all sizes / two largest):")
    for k, name in ((1, "floor"), (2, "solve lambda=1"), (3, "solve lambda=5"), (5, "step lambda=1")):
        t = np.array([r[k] for r in rows])
        p_all = np.polyfit(np.log(n), np.log(t), 1)[0]
        p_big = np.log(t[-1] / t[-2]) / np.log(n[-1] / n[-2])
        print(f"  {name:16s} {p_all:5.2f} / {p_big:5.2f}")


if __name__ == "__main__":
    main(sys.argv[1:])
