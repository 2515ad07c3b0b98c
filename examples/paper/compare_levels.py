#!/usr/bin/env python3
"""theta_bar(t) of the same case at two mesh levels, side by side (a resolution check).

    python examples/paper/compare_levels.py COARSE_DIR FINE_DIR [COARSE_DIR FINE_DIR ...]
        [--every 50] [--window 50]

Each argument pair is two run directories of one case (e.g. runs/paper/<case> at 162 nodes
and runs/paper_L3/<case>_L3 at 642 nodes).  Prints one markdown table per pair: the running
average theta_bar (window ``--window``, the paper's t_avg = 50) at t = every, 2 every, ...
up to the shorter run's end, and the difference fine - coarse.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from capsule_fem.rundir.diagnostics import read_diagnostics


def theta_bar_at(t, theta_deg, times, window: float):
    """theta_bar over (t - window, t] at each of ``times`` (NaN where the run has not reached it)."""
    out = []
    for T in times:
        m = (t > T - window) & (t <= T + 1e-9)
        out.append(float(np.nanmean(theta_deg[m])) if t[-1] >= T - 1e-9 and m.any() else float("nan"))
    return np.array(out)


def table(coarse: Path, fine: Path, every: float, window: float) -> str:
    dc, df = (read_diagnostics(d / "diagnostics.h5") for d in (coarse, fine))
    times = np.arange(every, min(dc["t"][-1], df["t"][-1]) + 1e-9, every)
    a = theta_bar_at(dc["t"], dc["theta_deg"], times, window)
    b = theta_bar_at(df["t"], df["theta_deg"], times, window)
    rows = [f"{coarse.name} (coarse) vs {fine.name} (fine): theta_bar, window {window:g}",
            "", "| t | coarse (deg) | fine (deg) | fine - coarse |", "|--:|--:|--:|--:|"]
    rows += [f"| {T:g} | {x:.2f} | {y:.2f} | {y - x:+.2f} |" for T, x, y in zip(times, a, b)]
    return "\n".join(rows)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("dirs", nargs="+", type=Path, help="pairs COARSE_DIR FINE_DIR")
    p.add_argument("--every", type=float, default=50.0)
    p.add_argument("--window", type=float, default=50.0)
    o = p.parse_args(argv)
    if len(o.dirs) % 2:
        p.error("give the run directories in pairs: COARSE_DIR FINE_DIR")
    for c, f in zip(o.dirs[::2], o.dirs[1::2]):
        for d in (c, f):
            if not (d / "diagnostics.h5").is_file():
                p.error(f"{d} has no diagnostics.h5")
        print(table(c, f, o.every, o.window))
        print()
    return 0


if __name__ == "__main__":
    sys.exit(main())
