"""Time per velocity solve and per full step vs N, dense and FMM far field, with the fitted
exponents and the dense/FMM crossover.

Run:  NUMBA_NUM_THREADS=1 OMP_NUM_THREADS=1 .venv/bin/python benchmarks/scaling.py
          [--max-level=5] [--sums-max-level=6] [--fmm-eps=1e-9] [--no-fmm] [--no-step]

Icosphere levels 2..5 (162 / 642 / 2562 / 10242 nodes): the bare N^2 point-Stokeslet floor,
one lambda = 1 velocity solve (single layer with its local corrections), one lambda = 5 solve
in a warm-started stepping sequence (benchmarks/stokes.py), and a full runner step at
lambda = 1 of the AR-2 scene (benchmarks/step.py).  Exponents are least-squares slopes of
log(time) vs log(N) over the two largest sizes and over all sizes.

With fmm3dpy installed (optional extra ``fmm``) the same solves run with
StokesSolver(backend="fmm", fmm_eps=...), whose only difference is the far-field point sums
(the local corrections are the same kernels), beside the bare FMM Stokeslet sum over the same
nodes; the solves' max relative difference from dense is printed as a check.  Up to
--sums-max-level (default 6, 40962 nodes) the two bare far-field sums (dense floor and FMM,
nd = 1) are also timed alone -- they decide the crossover, since everything else is common.
The crossover N* solves a N^p = b N^q from the fits over the two largest common sizes.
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


def _fit(n, t):
    """(exponent over all sizes, exponent over the last two, log prefactor of the last two)."""
    n, t = np.log(np.asarray(n, float)), np.log(np.asarray(t, float))
    p_all = np.polyfit(n, t, 1)[0] if len(n) > 1 else np.nan
    p_big = (t[-1] - t[-2]) / (n[-1] - n[-2]) if len(n) > 1 else np.nan
    return p_all, p_big, t[-1] - p_big * n[-1]


def crossover(n, t_dense, t_fmm):
    """N where the FMM becomes cheaper: interpolated where the measured times cross, else
    extrapolated from the power laws of the two largest sizes (None if they diverge)."""
    n, d, f = (np.asarray(v, float) for v in (n, t_dense, t_fmm))
    r = np.log(d / f)
    for k in range(len(n) - 1):
        if r[k] < 0.0 <= r[k + 1]:
            s = -r[k] / (r[k + 1] - r[k])
            return float(np.exp(np.log(n[k]) + s * (np.log(n[k + 1]) - np.log(n[k])))), "measured"
    if r[-1] >= 0.0:
        return float(n[-1]), "already at the last size or below"
    _, pd, cd = _fit(n, d)
    _, pf, cf = _fit(n, f)
    if pd <= pf:
        return None, "no crossover (dense exponent not above the FMM's)"
    return float(np.exp((cf - cd) / (pd - pf))), "extrapolated"


def main(argv):
    max_level, sums_max_level, eps = 5, 6, 1e-9
    do_fmm, do_step = True, True
    for a in argv:
        if a.startswith("--max-level="):
            max_level = int(a.split("=")[1])
        elif a.startswith("--sums-max-level="):
            sums_max_level = int(a.split("=")[1])
        elif a.startswith("--fmm-eps="):
            eps = float(a.split("=")[1])
        elif a == "--no-fmm":
            do_fmm = False
        elif a == "--no-step":
            do_step = False
    do_fmm = do_fmm and importlib.util.find_spec("fmm3dpy") is not None
    from capsule_fem.stokes import _kernels as bk
    from capsule_fem.mesh.shapes import icosphere
    from capsule_fem.stokes.solver import StokesSolver
    from step import Stepper, time_steps
    from capsule_fem.stokes import _fmm
    print(f"date (UTC) {time.strftime('%Y-%m-%d %H:%M', time.gmtime())}; NUMBA_NUM_THREADS="
          f"{os.environ.get('NUMBA_NUM_THREADS', 'unset')}; OMP_NUM_THREADS="
          f"{os.environ.get('OMP_NUM_THREADS', 'unset')}; load average {os.getloadavg()[0]:.2f}; "
          f"fmm3dpy installed: {importlib.util.find_spec('fmm3dpy') is not None}"
          + (f"; fmm_eps {eps:g}" if do_fmm else ""))
    rows, frows = [], []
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
        if do_step:
            st = Stepper(level, 1.0)
            for _ in range(3):
                st.step()
            ts = time_steps(st, 0.2, 3 if big else 5)
        else:
            ts = (np.nan,)
        rows.append((m.n_points, tf[0], t1[0], t5[0], it5, ts[0], build))
        print(f"{m.n_points:6d} floor {tf[0] * 1e3:9.3f} ms  solve(l=1) {t1[0] * 1e3:9.3f}  "
              f"solve(l=5) {t5[0] * 1e3:9.3f} ({it5:.1f} its)  step(l=1) {ts[0] * 1e3:9.3f}  "
              f"[solver set-up {build:.2f} s; load {os.getloadavg()[0]:.2f}]", flush=True)
        if do_fmm:
            tff = per_call(lambda: _fmm.stokeslet_sums(x, f, eps), 0.05, 2 if big else 5)
            f1 = StokesSolver(m, 1.0, backend="fmm", fmm_eps=eps)
            tf1 = per_call(lambda: f1.velocity(x, f), 0.05, 2 if big else 5)
            d1 = np.abs(f1.velocity(x, f) - s1.velocity(x, f)).max() / np.abs(s1.velocity(x, f)).max()
            f5 = StokesSolver(m, 5.0, backend="fmm", fmm_eps=eps)
            tf5, itf5 = stepping_sequence(f5, x, load, steps=3 if big else 6, repeats=1 if big else 2)
            frows.append((m.n_points, tff[0], tf1[0], tf5[0], itf5))
            print(f"{m.n_points:6d}   fmm sum {tff[0] * 1e3:9.3f} ms  solve(l=1) {tf1[0] * 1e3:9.3f} "
                  f"(max rel diff from dense {d1:.1e})  solve(l=5) {tf5[0] * 1e3:9.3f} ({itf5:.1f} its)"
                  f"  [load {os.getloadavg()[0]:.2f}]", flush=True)
    # bare far-field sums alone beyond the solver sizes (no solver set-up)
    sums = [(r[0], r[1], fr[1]) for r, fr in zip(rows, frows)]
    for level in range(max_level + 1, sums_max_level + 1 if do_fmm else 0):
        x = icosphere(level).points.copy()
        f = load(x)
        out = np.zeros_like(x)
        td = per_call(lambda: bk.stokeslet_sum(x, f, out), 0.05, 1)
        tff = per_call(lambda: _fmm.stokeslet_sums(x, f, eps), 0.05, 1)
        sums.append((x.shape[0], td[0], tff[0]))
        print(f"{x.shape[0]:6d} floor {td[0] * 1e3:9.3f} ms  fmm sum {tff[0] * 1e3:9.3f} ms  "
              f"[load {os.getloadavg()[0]:.2f}]", flush=True)
    n = np.array([r[0] for r in rows], float)
    print("\nexponent p of time ~ N^p (all sizes / two largest):")
    cols = [(1, "floor", rows), (2, "solve lambda=1", rows), (3, "solve lambda=5", rows)]
    if do_step:
        cols.append((5, "step lambda=1", rows))
    if do_fmm:
        cols += [(1, "fmm sum", frows), (2, "fmm solve l=1", frows), (3, "fmm solve l=5", frows)]
    for k, name, tab in cols:
        p_all, p_big, _ = _fit([r[0] for r in tab], [r[k] for r in tab])
        print(f"  {name:16s} {p_all:5.2f} / {p_big:5.2f}")
    if do_fmm:
        ns = [r[0] for r in sums]
        print(f"  {'floor (to ' + str(ns[-1]) + ')':16s} {_fit(ns, [r[1] for r in sums])[0]:5.2f} / "
              f"{_fit(ns, [r[1] for r in sums])[1]:5.2f}")
        print(f"  {'fmm sum (to ' + str(ns[-1]) + ')':16s} {_fit(ns, [r[2] for r in sums])[0]:5.2f} / "
              f"{_fit(ns, [r[2] for r in sums])[1]:5.2f}")
        print(f"\ncrossover N (fmm cheaper above), fmm_eps {eps:g}:")
        for name, nn, d, q in (("bare far-field sum", ns, [r[1] for r in sums], [r[2] for r in sums]),
                               ("solve lambda=1", n, [r[2] for r in rows], [r[2] for r in frows]),
                               ("solve lambda=5", n, [r[3] for r in rows], [r[3] for r in frows])):
            nx, how = crossover(nn, d, q)
            print(f"  {name:20s} " + (f"{nx:9.0f} ({how})" if nx is not None else how))
    print(f"load average at the end {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main(sys.argv[1:])
