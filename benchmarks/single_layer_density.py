"""Per-call cost of the two lambda != 1 formulations: the direct (velocity) equation of
StokesSolver and the paper's single-layer density (SingleLayerDensitySolver,
flow.formulation = "single-layer-density").

Run:  NUMBA_NUM_THREADS=1 .venv/bin/python benchmarks/single_layer_density.py
For icospheres of 162 nodes (dense double layer) and 642 nodes (matrix-free above
dense_max_nodes = 400), lambda = 5 (and 0.01, 100 for the iterations): the mean time per call
along a stepping-like sequence (explicit-Euler trajectory of the direct solver, dt = 0.01, warm
start carried from call to call as in the runner), a cold call (no warm start), the ratio
density / direct measured in the same run and the GMRES iterations.  The first-call (JIT compile
or cache load) time is printed separately and excluded.
"""
from __future__ import annotations

import os
import time

import numpy as np

import _timing  # benchmarks/_timing.py (this folder is on sys.path when run as a script)
from capsule_fem.mesh.shapes import icosphere
from capsule_fem.stokes.single_layer_density import SingleLayerDensitySolver
from capsule_fem.stokes.solver import StokesSolver


def load(x):
    """A smooth, non-trivial membrane load (viscous units), as benchmarks/stokes.py."""
    return np.sin(2.0 * x[:, [1, 2, 0]]) - 0.3 * x


def trajectory(x0, lam, steps=8, dt=0.01):
    s = StokesSolver(icosphere_like(x0), lam)
    xs = [x0.copy()]
    for _ in range(steps - 1):
        xs.append(xs[-1] + dt * s.velocity(xs[-1], load(xs[-1])))
    return xs


_MESHES = {}


def icosphere_like(x):
    return _MESHES[x.shape[0]]


def sequence(solver, xs, repeats=5):
    """((min, median) over repeats of the mean seconds per call, mean iterations) along xs."""
    fs = [load(x) for x in xs]
    solver.set_warm_start(None)
    solver.velocity(xs[0], fs[0])
    w0 = solver.warm_start
    means, its = [], []
    for _ in range(repeats):
        solver.set_warm_start(w0)
        t0 = time.perf_counter()
        for x, f in zip(xs[1:], fs[1:]):
            solver.velocity(x, f)
            its.append(solver.last_iterations)
        means.append((time.perf_counter() - t0) / (len(xs) - 1))
    return (min(means), float(np.median(means))), float(np.mean(its))


def cold(solver, x):
    f = load(x)

    def call():
        solver.set_warm_start(None)
        solver.velocity(x, f)
    return _timing.per_call(call, batch_time=0.05, batches=7), solver.last_iterations


def main():
    print(f"numba threads: {os.environ.get('NUMBA_NUM_THREADS', 'default')}  "
          f"(cpu count {os.cpu_count()})")
    m1 = icosphere(1)
    t0 = time.perf_counter()
    for cls in (StokesSolver, SingleLayerDensitySolver):
        for dmax in (400, 0):
            cls(m1, 5.0, dense_max_nodes=dmax).velocity(m1.points, load(m1.points))
    print(f"first-call (compile or cache load) time: {time.perf_counter() - t0:.2f} s\n")
    print(f"{'nodes':>6} {'lambda':>7} {'path':>11} {'direct ms':>10} {'density ms':>11} {'ratio':>6} "
          f"{'its direct':>10} {'its density':>11}")
    for level in (2, 3):
        m = icosphere(level)
        _MESHES[m.n_points] = m
        for lam in (5.0, 0.01, 100.0):
            xs = trajectory(m.points, lam)
            d, s = StokesSolver(m, lam), SingleLayerDensitySolver(m, lam)
            # the double layer of each: the direct one's pair weights, the density's dense K'
            path = ("weights" if d.pair_weights else "dense" if d.dense else "free") + "/" + (
                "dense" if s.dense else "free")
            (td, _), itd = sequence(d, xs)
            (ts, _), its = sequence(s, xs)
            print(f"{m.n_points:>6} {lam:>7g} {path:>11} {1e3 * td:>10.3f} {1e3 * ts:>11.3f} "
                  f"{ts / td:>6.2f} {itd:>10.1f} {its:>11.1f}   (stepping sequence, warm start)")
            if lam == 5.0:
                (td, _), itd = cold(d, m.points)
                (ts, _), its = cold(s, m.points)
                print(f"{m.n_points:>6} {lam:>7g} {path:>11} {1e3 * td:>10.3f} {1e3 * ts:>11.3f} "
                      f"{ts / td:>6.2f} {itd:>10d} {its:>11d}   (cold call)")


if __name__ == "__main__":
    main()
