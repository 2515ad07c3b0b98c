"""Landed against interpolated diagnostics records on one scene, alternating in one process.

Run:  NUMBA_NUM_THREADS=1 .venv/bin/python benchmarks/records.py [--t-end=100] [--pairs=3]
      [--scene=examples/paper/C_kb0.2_lam5_Ca0.65_alpha30.toml] [--set KEY=VALUE ...]

The scene (default: the paper's heaviest case) is run with ``accuracy = "paper"``, no explicit
``time.dt_factor`` and ``time.scheme = "ab3"`` (the error-controlled way to the paper's
numbers, docs/reports/performance.md sections 14-15), VTK off, to ``--t-end``, once with
``output.interpolate_diagnostics = false`` (records landed on) and once with ``true``,
``--pairs`` times in turn.  Printed per run: steps, velocity evaluations and loop wall time
(summary.json ``wall_s``); then per pair the ratio interpolated / landed, and the median of
those ratios.  A first run to t = 1 of each variant, not counted, loads the Numba cache.
The two variants' step counts are deterministic; their times are only comparable within the
pairs (the machine drifts).
"""
from __future__ import annotations

import argparse
import statistics
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
HEAVIEST = ROOT / "examples" / "paper" / "C_kb0.2_lam5_Ca0.65_alpha30.toml"


def _scene(path: Path, t_end: float, interpolate: bool, extra: list[str]):
    from capsule_fem.model.scene import load_scene, parse_scene, scene_to_dict
    base = scene_to_dict(load_scene(path, [f"time.t_end={t_end}", "output.vtk_every=0", *extra]))
    base["time"].pop("dt_factor")
    base["time"].pop("bending_dt_factor")
    base["time"]["scheme"] = "ab3"
    base["output"]["interpolate_diagnostics"] = interpolate
    return parse_scene({"accuracy": "paper", **base}, base_dir=path.parent)


def _run(scene, out: Path) -> dict:
    from capsule_fem.run.runner import run
    return run(scene, out, quiet=True, force=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", type=Path, default=HEAVIEST)
    ap.add_argument("--t-end", type=float, default=100.0)
    ap.add_argument("--pairs", type=int, default=3)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for interp in (False, True):     # Numba cache load, not counted
            _run(_scene(args.scene, 1.0, interp, args.set), tmp / "warm")
        ratios = []
        print(f"{args.scene.name}, t_end = {args.t_end:g}")
        print(f"{'pair':>4} {'records':>12} {'steps':>8} {'evaluations':>12} {'loop s':>8}")
        for k in range(args.pairs):
            walls = {}
            for interp in (False, True):
                s = _run(_scene(args.scene, args.t_end, interp, args.set), tmp / f"r{interp}")
                walls[interp] = s["wall_s"]
                name = "interpolated" if interp else "landed"
                print(f"{k + 1:>4} {name:>12} {s['steps']:>8} "
                      f"{s['velocity_evaluations_this_segment']:>12} {s['wall_s']:>8.2f}")
            ratios.append(walls[True] / walls[False])
        print("loop wall, interpolated / landed, per pair: "
              + ", ".join(f"{r:.3f}" for r in ratios)
              + f"; median {statistics.median(ratios):.3f}")


if __name__ == "__main__":
    main()
