"""Timing helper shared by the benchmarks (scripts in this folder import it directly)."""
from __future__ import annotations

import time

import numpy as np


def per_call(fn, batch_time=0.01, batches=15):
    """(min, median) over batches of the mean seconds per call, after one warm-up call.
    The machine may be shared: the minimum is the capability, the median shows the
    interference."""
    fn()
    t0 = time.perf_counter()
    fn()
    n = max(1, int(batch_time / max(time.perf_counter() - t0, 1e-7)))
    ts = []
    for _ in range(batches):
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        ts.append((time.perf_counter() - t0) / n)
    return min(ts), float(np.median(ts))


def timed_case_run(case, level: int, scheme: str, tol: float, t_end: float, out):
    """Run the scene file ``case`` at mesh ``level`` with ``scheme`` at ``tol`` to ``t_end``
    (no VTK, no checkpoints) into ``out``: (summary, wall s, CPU s)."""
    from capsule_fem.model.scene import load_scene
    from capsule_fem.run.runner import run

    scene = load_scene(case, [f"capsule.mesh_level={level}", f'time.scheme="{scheme}"',
                              f"time.tolerance={tol!r}", f"time.t_end={t_end!r}",
                              "output.vtk_every=0", "output.checkpoint_every=0"])
    w0, c0 = time.perf_counter(), time.process_time()
    s = run(scene, out, quiet=True, force=True)
    return s, time.perf_counter() - w0, time.process_time() - c0


def case_parser(doc: str, levels: str, work: str):
    """The arguments of the benchmarks that time the paper's heaviest case per mesh level:
    --levels, --t-end, --window, --scheme, --tolerance, --work."""
    import argparse
    from pathlib import Path

    p = argparse.ArgumentParser(description=doc.split("\n\n")[0])
    p.add_argument("--levels", default=levels)
    p.add_argument("--t-end", type=float, default=20.0)
    p.add_argument("--window", type=float, default=5.0)
    p.add_argument("--scheme", default="ros34pw2")
    p.add_argument("--tolerance", type=float, default=1e-4)
    p.add_argument("--work", type=Path, default=Path(work))
    return p
