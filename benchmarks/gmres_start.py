"""GMRES Arnoldi steps per solve and time per step for the warm-start orders and double-layer
forms of StokesSolver, along a real trajectory.

Run:  NUMBA_NUM_THREADS=1 .venv/bin/python benchmarks/gmres_start.py [--level=2] [--steps=1000]
      [--scene=examples/paper/C_kb0.2_lam5_Ca0.65_alpha30.toml]

For each variant (warm_start_order 1 and 2; at 642 nodes also the plain matrix-free sum) a new
model steps the scene with the fixed rule (AB2, the Python loop's calls: shortest edge, dt,
AB2.step of Model.state_velocity), no output.  Steps 21 on are counted: the histogram of
``solver.last_iterations`` over the velocity evaluations, its mean, and the wall time per step
(perf_counter over those steps, compile and cache load excluded by the first 21 steps).
The variants run one after another in the same process, in the order printed.
"""
from __future__ import annotations

import argparse
import time
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def run(scene, level: int, steps: int, **solver_kw):
    from capsule_fem.model.model import build_model
    from capsule_fem.model.scene import load_scene
    from capsule_fem.stepping.integrators import make_integrator
    from capsule_fem.stepping.timestep import adaptive_dt
    from capsule_fem.stokes.solver import StokesSolver
    saved = StokesSolver.__init__.__kwdefaults__
    StokesSolver.__init__.__kwdefaults__ = {**saved, **solver_kw}
    try:
        sc = load_scene(scene, [f"capsule.mesh_level={level}"])
        m = build_model(sc)
    finally:
        StokesSolver.__init__.__kwdefaults__ = saved
    integ, x, t = make_integrator("ab2"), m.initial_state(), 0.0
    hist = Counter()
    vel = m.solver.velocity

    def counted(p, f, tt=0.0):
        u = vel(p, f, tt)
        hist[m.solver.last_iterations] += 1
        return u
    m.solver.velocity = counted
    t0 = time.perf_counter()
    for k in range(steps):
        dt = adaptive_dt(m.shortest_edge(x), m.capillary_number, sc.time.dt_factor, m.bending_modulus,
                         sc.time.bending_dt_factor, sc.time.max_dt)
        x = integ.step(m.state_velocity, x, t, dt)
        t += dt
        if k == 20:
            hist.clear()
            t0 = time.perf_counter()
    per_step = (time.perf_counter() - t0) / (steps - 21)
    mean = sum(k * v for k, v in hist.items()) / max(sum(hist.values()), 1)
    return m.n_nodes, per_step, mean, dict(sorted(hist.items()))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--level", type=int, default=2)
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--scene", default=str(ROOT / "examples" / "paper" / "C_kb0.2_lam5_Ca0.65_alpha30.toml"))
    args = ap.parse_args(argv)
    variants = [("linear start (warm_start_order 1)", {"warm_start_order": 1}),
                ("quadratic start (warm_start_order 2, default)", {})]
    if args.level >= 3:
        variants.append(("quadratic start, plain matrix-free sum", {"pair_weights_max_nodes": 0}))
    else:
        variants.append(("quadratic start, dense matrix", {"pair_weights_max_nodes": 0}))
    rows = []
    for name, kw in variants:
        n, per_step, mean, hist = run(args.scene, args.level, args.steps, **kw)
        rows.append((name, per_step))
        print(f"{n} nodes, {name}: {per_step * 1e3:.3f} ms per step, {mean:.2f} Arnoldi steps per solve "
              f"(histogram {hist})", flush=True)
    base = rows[0][1]
    for name, per_step in rows[1:]:
        print(f"  {rows[0][0]} / {name}: {base / per_step:.2f}x time per step")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
