"""Benchmark of the boundary-integral velocity solve against the bare N^2 point-Stokeslet sum.

Run:  .venv/bin/python benchmarks/stokes.py
Prints, for icospheres of 162 / 642 / 2562 nodes: the floor (one parallel Numba point-Stokeslet
sum over the nodes), the lambda = 1 and lambda = 5 solve times, their ratio to the floor
measured in the same run, and GMRES iterations.  The lambda != 1 solves are a time-stepping
sequence (the nodes follow an explicit-Euler trajectory of the solver's own velocity with
dt = 0.01, warm start carried from call to call), which is how the runner uses the solver.  First-call (JIT compile / cache load) time is
reported separately and excluded.
"""
from __future__ import annotations

import os
import time

import numpy as np

import _timing  # benchmarks/_timing.py (this folder is on sys.path when run as a script)
from capsule_fem.stokes import _kernels as bk
from capsule_fem.mesh.shapes import icosphere
from capsule_fem.stokes.solver import StokesSolver


def per_call(fn, batch_time=0.01, batches=15):
    return _timing.per_call(fn, batch_time, batches)


def load(x):
    """A smooth, non-trivial membrane load (viscous units)."""
    return np.sin(2.0 * x[:, [1, 2, 0]]) - 0.3 * x


def trajectory(solver, x0, f_of_x, steps=8, dt=0.01):
    """Positions of a short explicit-Euler trajectory x_{k+1} = x_k + dt u(x_k)."""
    xs = [x0.copy()]
    for _ in range(steps - 1):
        xs.append(xs[-1] + dt * solver.velocity(xs[-1], f_of_x(xs[-1])))
    return xs


def stepping_sequence(solver, x0, f_of_x, steps=8, dt=0.01, repeats=7):
    """Replay a stepping-like sequence (warm start carried from call to call, as in the
    runner); returns ((min, median) over repeats of the mean time per call, mean iterations)."""
    xs = trajectory(solver, x0, f_of_x, steps, dt)
    fs = [f_of_x(x) for x in xs]
    solver.velocity(xs[0], fs[0])
    w0 = None if solver._w_prev is None else solver._w_prev.copy()
    means, its = [], []
    for _ in range(repeats):
        solver._w_prev = None if w0 is None else w0.copy()
        t0 = time.perf_counter()
        for x, f in zip(xs[1:], fs[1:]):
            solver.velocity(x, f)
            its.append(solver.last_iterations)
        means.append((time.perf_counter() - t0) / (len(xs) - 1))
    return (min(means), float(np.median(means))), float(np.mean(its))


def main():
    print(f"numba threads: {os.environ.get('NUMBA_NUM_THREADS', 'default')}  "
          f"(cpu count {os.cpu_count()})")
    # --- compile / cache-load time (first calls on a tiny mesh)
    m1 = icosphere(1)
    t0 = time.perf_counter()
    s1 = StokesSolver(m1)
    s1.velocity(m1.points, load(m1.points))
    out = np.zeros_like(m1.points)
    bk.stokeslet_sum(m1.points, m1.points, out)
    StokesSolver(m1, 5.0).velocity(m1.points, load(m1.points))
    StokesSolver(m1, 5.0, dense_max_nodes=0).velocity(m1.points, load(m1.points))
    StokesSolver(m1, 5.0, dense_max_nodes=0, pair_weights_max_nodes=0).velocity(m1.points, load(m1.points))
    StokesSolver(m1, 5.0, pair_weights_max_nodes=0).velocity(m1.points, load(m1.points))
    print(f"first-call (compile or cache load) time: {time.perf_counter() - t0:.2f} s\n")

    import numba
    for nth in sorted({numba.config.NUMBA_NUM_THREADS, 1}, reverse=True):
        numba.set_num_threads(nth)
        print(f"===== Numba threads: {nth}")
        timing_tables()
    numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
    iteration_table()


def timing_tables():
    rows = []
    for level in (2, 3, 4):
        m = icosphere(level)
        x = m.points.copy()
        f = load(x)
        g = f * 0.01
        out = np.zeros_like(x)
        t_floor = per_call(lambda: bk.stokeslet_sum(x, g, out))
        s1 = StokesSolver(m, 1.0)
        t1 = per_call(lambda: s1.velocity(x, f))
        s0 = StokesSolver(m, 1.0, normal_subtraction=None)
        t0 = per_call(lambda: s0.velocity(x, f))
        s5 = StokesSolver(m, 5.0)
        t5, it5 = stepping_sequence(s5, x, load, repeats=7 if level < 4 else 3)
        rows.append((m.n_points, t_floor, t1, t0, t5, it5))
    print(f"load average at start: {os.getloadavg()[0]:.2f}; times in ms, min / median over batches")
    print(f"{'nodes':>6} {'floor':>15} {'lambda=1':>15} {'x floor':>6} {'lam=1 no subtr.':>15} "
          f"{'x floor':>6} {'lambda=5':>15} {'x floor':>6} {'its':>5}")
    for n, tf, t1, t0, t5, it5 in rows:
        print(f"{n:6d} {tf[0] * 1e3:7.4f}/{tf[1] * 1e3:7.4f} {t1[0] * 1e3:7.4f}/{t1[1] * 1e3:7.4f} "
              f"{t1[0] / tf[0]:6.2f} {t0[0] * 1e3:7.4f}/{t0[1] * 1e3:7.4f} {t0[0] / tf[0]:6.2f} "
              f"{t5[0] * 1e3:7.4f}/{t5[1] * 1e3:7.4f} {t5[0] / tf[0]:6.2f} {it5:5.1f}")
    print("(x floor: ratio of the minima; 'no subtr.': normal_subtraction=None, the solver before "
          "the normal-load subtraction; lambda=5 is the mean per call of a warm-started "
          "8-call stepping sequence, its = mean GMRES iterations per call)")

    dense_vs_free()


def iteration_table():
    print("\nGMRES iterations (tol 1e-8): cold start / mean per call of the warm stepping sequence")
    print(f"{'nodes':>6} " + " ".join(f"{'lambda=' + str(l):>14}" for l in (0.01, 0.2, 1, 5, 100)))
    for level in (2, 3, 4):
        m = icosphere(level)
        cells = []
        for lam in (0.01, 0.2, 1.0, 5.0, 100.0):
            s = StokesSolver(m, lam)
            s.velocity(m.points, load(m.points))
            cold = s.last_iterations
            _, warm = stepping_sequence(s, m.points, load, repeats=1)
            cells.append(f"{cold:>5d} / {warm:5.1f}")
        print(f"{m.n_points:6d} " + " ".join(f"{c:>14}" for c in cells))



def dense_vs_free():
    print("\npair weights (the default up to 1000 nodes) vs dense vs matrix-free double layer "
          "(lambda = 5, warm stepping sequence), ms per solve, min/median")
    for level in (2, 3):
        m = icosphere(level)
        tw, _ = stepping_sequence(StokesSolver(m, 5.0), m.points, load)
        td, _ = stepping_sequence(StokesSolver(m, 5.0, pair_weights_max_nodes=0, dense_max_nodes=10 ** 6),
                                  m.points, load)
        tm, _ = stepping_sequence(StokesSolver(m, 5.0, dense_max_nodes=0, pair_weights_max_nodes=0),
                                  m.points, load)
        print(f"{m.n_points:6d}  pair weights {tw[0] * 1e3:8.3f}/{tw[1] * 1e3:8.3f}   "
              f"dense {td[0] * 1e3:8.3f}/{td[1] * 1e3:8.3f}   matrix-free {tm[0] * 1e3:8.3f}/{tm[1] * 1e3:8.3f}")

    print("\ndense LU alternative (lambda = 5): assemble the deflated operator, LU-factor, solve; ms")
    import scipy.linalg as sla
    from capsule_fem.stokes.solver import rigid_modes
    for level in (2, 3):
        m = icosphere(level)
        x = m.points.copy()
        n3 = 3 * m.n_points
        s5 = StokesSolver(m, 5.0)
        rhs = np.ones(n3)

        def lu_solve():
            s5._geometry(x)
            mat = np.empty((n3, n3))
            bk.stresslet_matrix(x, s5._a, mat)
            a = s5._a.reshape(-1)
            nv = (s5._a / np.linalg.norm(s5._a, axis=1)[:, None]).reshape(-1)
            V = rigid_modes(x, s5._w)
            VW = (V * np.repeat(s5._w, 3)[:, None]).T
            D = mat / (4 * np.pi) - np.eye(n3) - np.outer(nv, a) / (a @ nv) + V @ VW
            A = np.eye(n3) - s5.kappa * D
            return sla.lu_solve(sla.lu_factor(A), rhs)
        t = per_call(lu_solve, batches=5)
        print(f"{m.n_points:6d}  LU {t[0] * 1e3:8.3f}/{t[1] * 1e3:8.3f}")
    print()


if __name__ == "__main__":
    main()
