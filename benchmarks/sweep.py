"""Benchmark of a sweep on 1 and 2 Dask workers: the same 4-run sweep, the speed-up printed.

Run:  .venv/bin/python benchmarks/sweep.py [--t-end 2.0] [--level 2] [--repeat 2] [--out DIR]

The 4 runs: a prolate capsule (AR 2, Skalak C = 10, kB = 0.02, lambda = 1) at
Ca = 0.1, 0.15, 0.2, 0.25, mesh level 2 (162 nodes), ``t_end`` as given, no VTK.
For each worker count a fresh LocalCluster (one thread per worker, Numba / BLAS threads
pinned to 1) is started; its start-up time and a warm-up on every worker (importing
capsule_fem and loading Numba's cached kernels, a 0.05-time-unit run) are timed and
reported separately, then excluded: the sweep itself is timed from submission to the
last result, each time into an empty output directory.  The speed-up is the ratio of
the best sweep times (of ``--repeat``, order alternated) measured in this run.
The worker CPU seconds of the runs are printed beside their wall seconds: when the
wall time per run grows with 2 workers while the CPU time does not, the cores were
busy with something else (other processes), not with sweep overhead.  The machine is shared: the load average
at the start is printed, and 2 workers cannot beat 2x on 2 cores.
"""
from __future__ import annotations

import argparse
import os
import shutil
import tempfile
import time
from pathlib import Path

from capsule_fem.sweep.spec import parse_sweep
from capsule_fem.sweep.execute import open_client, run_sweep

CAS = [0.1, 0.15, 0.2, 0.25]


def _sweep(out: Path, t_end: float, level: int):
    data = {
        "sweep": {"name": "bench", "out": str(out), "analyze": False},
        "base": {"capsule": {"shape": "prolate", "aspect_ratio": 2.0, "mesh_level": level,
                             "orientation_deg": [90.0, 30.0]},
                 "membrane": {"law": "skalak", "bending_modulus": 0.02},
                 "time": {"t_end": t_end},
                 "output": {"diagnostics_every": 0.05, "vtk_every": 0.0, "checkpoint_every": 1.0}},
        "axes": {"flow.capillary_number": CAS},
    }
    return parse_sweep(data, "benchmark")


def _warm(level: int) -> float:
    """On a worker: a tiny run, so imports and Numba cache loads are not timed later."""
    from capsule_fem.run.runner import run
    from capsule_fem.model.scene import parse_scene

    t0 = time.perf_counter()
    sc = parse_scene({"capsule": {"mesh_level": level}, "time": {"t_end": 0.05},
                      "output": {"vtk_every": 0.0, "checkpoint_every": 0.0}})
    with tempfile.TemporaryDirectory() as d:
        run(sc, d, quiet=True)
    return time.perf_counter() - t0


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--t-end", type=float, default=2.0)
    ap.add_argument("--level", type=int, default=2)
    ap.add_argument("--repeat", type=int, default=2, help="measurements per worker count (best is kept)")
    ap.add_argument("--out", default=None, help="scratch directory (default: a temporary one)")
    args = ap.parse_args()
    root = Path(args.out or tempfile.mkdtemp(prefix="sweep-bench-"))
    print(f"load average at start: {os.getloadavg()[0]:.2f} (cores: {os.cpu_count()}); "
          f"4 runs: prolate AR 2, level {args.level}, t_end {args.t_end:g}, Ca {CAS}")
    results = {1: [], 2: []}
    for rep in range(args.repeat):
        for n in ((1, 2) if rep % 2 == 0 else (2, 1)):  # alternate the order: drifting load
            out = root / f"w{n}"
            shutil.rmtree(out, ignore_errors=True)
            sweep = _sweep(out, args.t_end, args.level)
            t0 = time.perf_counter()
            with open_client(n) as client:
                t_start = time.perf_counter() - t0
                warm = client.run(_warm, args.level)
                t1 = time.perf_counter()
                outcome = run_sweep(sweep, client=client, quiet=True)
                t_sweep = time.perf_counter() - t1
            assert outcome.ok, outcome["counts"]
            run_wall = sum(float(r["wall_s"]) for r in outcome["rows"])
            cpu = sum(o.get("cpu_s") or 0.0 for o in outcome["outcomes"].values())
            steps = sum(int(r["steps"]) for r in outcome["rows"])
            results[n].append(t_sweep)
            print(f"workers {n}: cluster start {t_start:5.2f} s, warm-up {max(warm.values()):5.2f} s (max over "
                  f"workers, excluded); sweep {t_sweep:6.2f} s; sum of run wall times {run_wall:6.2f} s "
                  f"(worker CPU {cpu:6.2f} s), {steps} steps; load average now {os.getloadavg()[0]:.2f}")
    t1, t2 = min(results[1]), min(results[2])
    print(f"speed-up 2 workers vs 1 (best of {args.repeat} each): {t1 / t2:.2f}x  "
          f"(sweep wall {t1:.2f} s -> {t2:.2f} s; ideal 2.00x on 2 idle cores)")
    if args.out is None:
        shutil.rmtree(root, ignore_errors=True)


if __name__ == "__main__":
    main()
