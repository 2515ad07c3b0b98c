"""Cost of one membrane force evaluation: Numba fused kernel vs scikit-fem assembly.

Prints, for 162 / 642 / 2562 nodes (icosphere levels 2-4 mapped to a prolate AR 2
spheroid, evaluated on a deformed shape), the time of one ``force_density`` call for
shear alone (Skalak C = 10) and shear + bending (K_B = 0.2, c0 = "rest"; pointwise
Meyer load, and the variational option on the Numba path only), by the
Numba path the time loop uses and by the scikit-fem assembly of record (LinearForm
residual; bending by skfem's P1 stiffness + numpy), and their ratio, all measured in
the same run.  First-call (JIT compile or on-disk cache load) time is reported
separately (in this process, and in a fresh process with an empty Numba cache, i.e.
the true compile time) and excluded from the per-call numbers (best of 5 repeats).

    .venv/bin/python benchmarks/membrane.py [--quick]
"""
from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time

import numpy as np

from capsule_fem.mesh.shapes import spheroid
from capsule_fem.membrane.laws import Skalak
from capsule_fem.membrane.membrane import Membrane


def per_call(fn, min_time=0.2, repeats=5):
    """Best-of-``repeats`` mean time of one call, each repeat lasting >= min_time."""
    fn()
    n = 1
    while True:
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        dt = time.perf_counter() - t0
        if dt >= min_time:
            break
        n *= 2 if dt == 0 else max(2, int(1.2 * min_time / dt))
    best = dt / n
    for _ in range(repeats - 1):
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        best = min(best, (time.perf_counter() - t0) / n)
    return best


def first_call_times():
    """ms of the first force_density call for shear / +bending / +variational bending."""
    m, x = shape(1)
    out = []
    for kb, kind in ((0.0, "pointwise"), (0.2, "pointwise"), (0.2, "variational")):
        mem = Membrane(m, Skalak(10.0), kb, "rest", bending_force=kind)
        t0 = time.perf_counter()
        mem.force_density(x)
        out.append((time.perf_counter() - t0) * 1e3)
    return out


def fresh_compile_times():
    """first_call_times() in a subprocess whose numba cache directory is empty."""
    with tempfile.TemporaryDirectory() as tmp:
        env = dict(os.environ, NUMBA_CACHE_DIR=tmp)
        code = ("import sys; sys.path.insert(0, %r); import membrane as b; "
                "print(*b.first_call_times())" % os.path.dirname(os.path.abspath(__file__)))
        res = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                             check=True)
    return [float(v) for v in res.stdout.split()]


def shape(level):
    m = spheroid(2.0, level)
    X = m.points
    x = X * [1.2, 0.9, 1.0] + 0.05 * np.stack([np.sin(2 * X[:, 1]), np.cos(X[:, 0]), X[:, 0] * X[:, 1]], 1)
    return m, np.ascontiguousarray(x)


def main(argv):
    quick = "--quick" in argv
    min_time = 0.05 if quick else 0.2

    # first call of the fused kernel: compile (or load from the on-disk cache, cache=True)
    first = first_call_times()
    print("first force_density call, membrane set-up excluded [ms]:")
    print(f"  this process (numba on-disk cache as found): shear {first[0]:.1f}, "
          f"shear+bending {first[1]:.1f}, shear+bending(var) {first[2]:.1f}")
    fresh = fresh_compile_times()
    print(f"  fresh process, empty cache (true JIT compile): shear {fresh[0]:.1f}, "
          f"shear+bending {fresh[1]:.1f}, shear+bending(var) {fresh[2]:.1f}")
    print()
    print(f"{'nodes':>6} {'terms':>14} {'numba [us]':>11} {'skfem [us]':>11} {'skfem/numba':>12}")
    for level in (2, 3, 4):
        m, x = shape(level)
        for label, kb in (("shear", 0.0), ("shear+bending", 0.2)):
            mem = Membrane(m, Skalak(10.0), kb, "rest")
            d_nb = mem.force_density(x).copy()
            d_sk = mem.force_density_skfem(x)
            # the two paths agree (tests/test_membrane_shear.py, test_bending.py)
            assert np.abs(d_nb - d_sk).max() <= 1e-9 * np.abs(d_sk).max()
            t_nb = per_call(lambda: mem.force_density(x), min_time)
            t_sk = per_call(lambda: mem.force_density_skfem(x), min_time, repeats=3)
            print(f"{m.n_points:>6} {label:>14} {t_nb * 1e6:>11.2f} {t_sk * 1e6:>11.1f} {t_sk / t_nb:>12.0f}")
        # the variational bending force (exact gradient) has no skfem counterpart
        mem = Membrane(m, Skalak(10.0), 0.2, "rest", bending_force="variational")
        t_nb = per_call(lambda: mem.force_density(x), min_time)
        print(f"{m.n_points:>6} {'shear+bend(var)':>14} {t_nb * 1e6:>11.2f} {'-':>11} {'-':>12}")
    print()
    print("targets: shear+bending at 162 nodes < 50 us (numba); numba >= 50x faster than skfem")


if __name__ == "__main__":
    main(sys.argv[1:])
