"""The implicit step's stage solves with and without the sparse preconditioner
(capsule_fem.model.preconditioner) on the paper's heaviest case (C_kb0.2_lam5_Ca0.65_alpha30),
per mesh level, measured in one run: wall and CPU seconds, GMRES iterations, preconditioner
builds, and theta_bar, [eta] over the last ``--window`` time units.

    .venv/bin/python benchmarks/preconditioner.py [--levels=3,4] [--t-end=20] [--window=5] \\
        [--scheme=ros34pw2] [--tolerance=1e-4] [--work=/tmp/capsule_pc]

Three rules per level: "off" (never built), "rule" (as shipped: built after a solve of more
than PC_START_ITERATIONS iterations) and "always" (from the first solve).  Each level first
runs to t = 0.2 (Numba's compile and cache load, not timed).  The ratios printed are "off"
over each other rule, from the same process.  docs/reports/performance.md records what it
printed, with the date and the machine.
"""
from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

from _timing import case_parser, timed_case_run  # noqa: E402
from _window import window_means  # noqa: E402  (theta_bar, [eta], N1 over the last units)

CASE = ROOT / "examples" / "paper" / "C_kb0.2_lam5_Ca0.65_alpha30.toml"
RULES = {"off": 10 ** 9, "rule": None, "always": -1}


def _run(level, scheme, tol, t_end, rule, work: Path, window: float) -> dict:
    import capsule_fem.stepping.rosenbrock as ros
    from capsule_fem.model.model import Model

    shipped, build, builds = ros.PC_START_ITERATIONS, Model.stiff_preconditioner, [0]

    def counted(self, state, a):
        builds[0] += 1
        return build(self, state, a)

    ros.PC_START_ITERATIONS = shipped if RULES[rule] is None else RULES[rule]
    Model.stiff_preconditioner = counted
    out = work / f"L{level}_{rule}"
    try:
        s, wall, cpu = timed_case_run(CASE, level, scheme, tol, t_end, out)
    finally:
        ros.PC_START_ITERATIONS, Model.stiff_preconditioner = shipped, build
    return {"level": level, "rule": rule, "wall_s": wall, "cpu_s": cpu, "steps": int(s["steps"]),
            "krylov": int(s.get("krylov_iterations", 0)), "builds": builds[0], **window_means(out, window)}


def main(argv=None) -> None:
    o = case_parser(__doc__, "3,4", "/tmp/capsule_pc").parse_args(argv)
    for level in (int(v) for v in o.levels.split(",")):
        _run(level, o.scheme, o.tolerance, 0.2, "always", o.work, 0.1)      # compile, not timed
        rows = [_run(level, o.scheme, o.tolerance, o.t_end, rule, o.work, o.window) for rule in RULES]
        base = rows[0]
        print(f"level {level}, {o.scheme} {o.tolerance:g}, t = {o.t_end:g}")
        print("| rule | wall s | CPU s | steps | GMRES its | builds | off / this (CPU) | theta_bar | [eta] |")
        print("|---|--:|--:|--:|--:|--:|--:|--:|--:|")
        for r in rows:
            print(f"| {r['rule']} | {r['wall_s']:.1f} | {r['cpu_s']:.1f} | {r['steps']} | {r['krylov']} | "
                  f"{r['builds']} | {base['cpu_s'] / r['cpu_s']:.2f} | {r['theta_bar']:.4f} | {r['eta']:.5f} |")
        print()


if __name__ == "__main__":
    main()
