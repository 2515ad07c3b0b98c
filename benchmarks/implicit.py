"""The linearly implicit ``ros2`` against the explicit ``abm4`` on the paper's heaviest case
(C_kb0.2_lam5_Ca0.65_alpha30: AR 2, kB 0.2, lambda 5, Ca 0.65) per mesh level, measured in one
run: wall time, steps, velocity evaluations, GMRES iterations, the fraction of steps a stability
cap set, and theta_bar, [eta], N1 over the last ``--window`` time units.

    .venv/bin/python benchmarks/implicit.py [--levels=2,3] [--t-end=30] [--window=10] \\
        [--abm4-tol=1e-5] [--ros2-tol=1e-2] [--schemes=abm4:1e-5,ros2:3e-3,ros34pw2:1e-3] \\
        [--reference=ros34pw2:1e-6] [--results=benchmarks/implicit_results.json] \\
        [--work=/tmp/capsule_implicit]

Each level first runs every scheme to t = 0.2 (Numba's compile and cache load, not timed),
then each to --t-end, the explicit schemes in the compiled loop and the implicit ones in the
Python loop (the loop each runs in).  The ratios printed are the first scheme's over each
other's, from the same process; wall and CPU seconds are both given (with NUMBA_NUM_THREADS=1
the CPU seconds are one core's work, which other jobs on a shared machine do not inflate).
With --reference, a run at a tight tolerance per level gives the time-converged values, and
each run's errors against it make the speed-accuracy map per level.  docs/reports/
performance.md records what it printed, with the date and the machine.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

from _window import window_means  # noqa: E402  (theta_bar, [eta], N1 over the last units)

CASE = ROOT / "examples" / "paper" / "C_kb0.2_lam5_Ca0.65_alpha30.toml"


def _scene(level: int, scheme: str, tol: float, t_end: float):
    from capsule_fem.model.scene import load_scene
    return load_scene(CASE, [f"capsule.mesh_level={level}", f'time.scheme="{scheme}"',
                             f"time.tolerance={tol!r}", f"time.t_end={t_end!r}",
                             "output.interpolate_diagnostics=true", "output.vtk_every=0",
                             "output.checkpoint_every=0"])


def _run(level, scheme, tol, t_end, work: Path, window: float) -> dict:
    from capsule_fem.run.runner import run
    out = work / f"L{level}_{scheme}_{tol:g}"
    w0, c0 = time.perf_counter(), time.process_time()
    s = run(_scene(level, scheme, tol, t_end), out, quiet=True, force=True)
    wall, cpu = time.perf_counter() - w0, time.process_time() - c0
    limits = s.get("step_limits", {})
    capped = sum(v for k, v in limits.items() if k in ("shear", "bending", "max_dt"))
    return {"level": level, "scheme": scheme, "tolerance": tol, "wall_s": wall, "cpu_s": cpu,
            "steps": int(s["steps"]), "evaluations": int(s["velocity_evaluations_this_segment"]),
            "krylov_iterations": s.get("krylov_iterations"), "rejected": s.get("rejected_steps"),
            "cap_fraction": capped / max(sum(limits.values()), 1), **window_means(out, window)}


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--levels", default="2,3")
    p.add_argument("--t-end", type=float, default=30.0)
    p.add_argument("--window", type=float, default=10.0)
    p.add_argument("--abm4-tol", type=float, default=1e-5)
    p.add_argument("--ros2-tol", type=float, default=1e-2)
    p.add_argument("--schemes", default=None,
                   help="SCHEME:TOL,... (default abm4:ABM4_TOL,ros2:ROS2_TOL); the ratios are "
                        "the first scheme's over each other's")
    p.add_argument("--reference", default=None,
                   help="SCHEME:TOL run at each level as the time-converged reference: each "
                        "run's theta_bar, [eta] and N1 are then printed as errors against it")
    p.add_argument("--results", type=Path, default=None)
    p.add_argument("--work", type=Path, default=Path("/tmp/capsule_implicit"))
    o = p.parse_args(argv)
    spec = o.schemes or f"abm4:{o.abm4_tol!r},ros2:{o.ros2_tol!r}"

    def parse(text):
        return [(name, float(tol)) for name, tol in (item.split(":") for item in text.split(","))]
    schemes = parse(spec)
    reference = parse(o.reference)[0] if o.reference else None
    rows = []
    for level in (int(v) for v in o.levels.split(",")):
        for scheme, tol in dict.fromkeys(schemes + ([reference] if reference else [])):
            _run(level, scheme, tol, 0.2, o.work / "warm", 0.1)        # compile, not timed
        ref = _run(level, *reference, o.t_end, o.work, o.window) if reference else None
        runs = [_run(level, scheme, tol, o.t_end, o.work, o.window) for scheme, tol in schemes]
        for r in runs + ([ref] if ref else []):
            if ref is not None:
                r["error"] = {k: r[k] - ref[k] for k in ("theta_bar", "eta", "N1")}
            rows.append(dict(r, reference=r is ref))
            tag = "  (reference)" if r is ref else ""
            errs = "" if ref is None or r is ref else (
                f"  errors: theta_bar {r['error']['theta_bar']:+.2e} deg, [eta] "
                f"{r['error']['eta'] / ref['eta']:+.1e}, N1 {r['error']['N1'] / ref['N1']:+.1e} (relative)")
            print(f"level {level} {r['scheme']:8s} tol {r['tolerance']:.0e}: {r['wall_s']:8.1f} s wall "
                  f"{r['cpu_s']:8.1f} s cpu  {r['steps']:7d} steps  {r['evaluations']:7d} evaluations  "
                  f"krylov {r['krylov_iterations']}  capped {100 * r['cap_fraction']:.1f} %  "
                  f"theta_bar {r['theta_bar']:.3f}  [eta] {r['eta']:.5f}  N1 {r['N1']:.5f}{errs}{tag}",
                  flush=True)
        a = runs[0]
        for b in runs[1:]:
            print(f"level {level}: {a['scheme']} / {b['scheme']} wall {a['wall_s'] / b['wall_s']:.2f}x, "
                  f"cpu {a['cpu_s'] / b['cpu_s']:.2f}x, steps {a['steps'] / b['steps']:.2f}x; "
                  f"{b['scheme']} - {a['scheme']}: theta_bar {b['theta_bar'] - a['theta_bar']:+.3f}, "
                  f"[eta] {b['eta'] - a['eta']:+.5f}, N1 {b['N1'] - a['N1']:+.5f}", flush=True)
    if o.results is not None:
        o.results.write_text(json.dumps(rows, indent=1) + "\n")


if __name__ == "__main__":
    main()
