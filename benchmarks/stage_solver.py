"""The implicit step's stage solves: GCR sharing its directions across a step's stages (as
shipped, capsule_fem.stepping.krylov) against restarted GMRES from each stage's right-hand
side alone (scipy.sparse.linalg.gmres, defined here as the baseline), on the paper's heaviest
case (C_kb0.2_lam5_Ca0.65_alpha30) per mesh level, measured in one run: wall and CPU seconds,
steps, Krylov iterations, products with W, and theta_bar, [eta], N1 over the last
``--window`` time units.

    .venv/bin/python benchmarks/stage_solver.py [--levels=2,3] [--t-end=20] [--window=5] \\
        [--scheme=ros34pw2] [--tolerance=1e-4] [--gmres-rtol=1e-4] [--work=/tmp/capsule_stage]

GCR solves each stage to the shipped relative residual (LINEAR_RTOL), GMRES to
``--gmres-rtol`` (default 1e-4, its residual when it was the shipped solver), both from the same
first guess (the right-hand side) and with the same preconditioner rule.  Each level first runs to t = 0.2
(Numba's compile and cache load, not timed).  The ratios printed are GMRES's CPU seconds over
GCR's, from the same process.  docs/reports/performance.md records what it printed, with the
date and the machine.
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

from _timing import case_parser, timed_case_run  # noqa: E402
from _window import window_means  # noqa: E402  (theta_bar, [eta], N1 over the last units)

CASE = ROOT / "examples" / "paper" / "C_kb0.2_lam5_Ca0.65_alpha30.toml"


def _gmres_solve(rtol: float):
    """The baseline, as a ROS2._solve: each stage by restarted GMRES (restart 40) to ``rtol``,
    right-preconditioned."""
    from scipy.sparse.linalg import LinearOperator, gmres

    import capsule_fem.stepping.rosenbrock as ros

    def solve(self, W, r, h):
        shape, a = r.shape, self.gamma * h
        M = self._preconditioner(a)

        def matvec(v):
            v = np.asarray(M(v) if M is not None else v).reshape(shape)
            return (v - a * W(v)).ravel()

        its = [0]
        y, info = gmres(LinearOperator((r.size, r.size), matvec=matvec, dtype=np.float64), r.ravel(),
                        x0=r.ravel(), rtol=rtol, atol=0.0, restart=40,
                        maxiter=ros.MAX_ITERATIONS // 40 + 1, callback=lambda _: its.__setitem__(0, its[0] + 1),
                        callback_type="pr_norm")
        if info != 0:
            raise ros.InstabilityError("GMRES did not converge", 0.0)
        self.krylov_iterations += its[0]
        self._pc_its = its[0]
        return (y if M is None else M(y)).reshape(shape)
    return solve


def _run(level, scheme, tol, t_end, solver, work: Path, window: float, gmres_rtol: float) -> dict:
    import capsule_fem.stepping.rosenbrock as ros
    from capsule_fem.model.model import Model

    shipped, jac, products = ros.ROS2._solve, Model.stiff_jacobian, [0]

    def counted(self, state):
        W = jac(self, state)

        def apply(v):
            products[0] += 1
            return W(v)
        return apply

    if solver == "gmres":
        ros.ROS2._solve = _gmres_solve(gmres_rtol)
    Model.stiff_jacobian = counted
    out = work / f"L{level}_{solver}"
    try:
        s, wall, cpu = timed_case_run(CASE, level, scheme, tol, t_end, out)
    finally:
        ros.ROS2._solve, Model.stiff_jacobian = shipped, jac
    return {"level": level, "solver": solver, "wall_s": wall, "cpu_s": cpu, "steps": int(s["steps"]),
            "krylov": int(s.get("krylov_iterations", 0)), "products": products[0],
            **window_means(out, window)}


def main(argv=None) -> None:
    p = case_parser(__doc__, "2,3", "/tmp/capsule_stage")
    p.add_argument("--gmres-rtol", type=float, default=1e-4)
    o = p.parse_args(argv)
    import capsule_fem.stepping.rosenbrock as ros
    for level in (int(v) for v in o.levels.split(",")):
        for solver in ("gmres", "gcr"):                                  # compile, not timed
            _run(level, o.scheme, o.tolerance, 0.2, solver, o.work, 0.1, o.gmres_rtol)
        rows = [_run(level, o.scheme, o.tolerance, o.t_end, s, o.work, o.window, o.gmres_rtol)
                for s in ("gmres", "gcr")]
        base = rows[0]
        print(f"level {level}, {o.scheme} {o.tolerance:g}, t = {o.t_end:g}; stage residual GMRES "
              f"{o.gmres_rtol:g}, GCR {ros.LINEAR_RTOL:g}")
        print("| stage solver | wall s | CPU s | steps | Krylov its | W products | GMRES / this (CPU) "
              "| theta_bar | [eta] | N1 |")
        print("|---|--:|--:|--:|--:|--:|--:|--:|--:|--:|")
        for r in rows:
            print(f"| {r['solver']} | {r['wall_s']:.1f} | {r['cpu_s']:.1f} | {r['steps']} | {r['krylov']} | "
                  f"{r['products']} | {base['cpu_s'] / r['cpu_s']:.2f} | {r['theta_bar']:.4f} | "
                  f"{r['eta']:.5f} | {r['N1']:.5f} |", flush=True)
        print()


if __name__ == "__main__":
    main()
