"""Two analysed runs of one case side by side: each result's difference in the first run's
error bars.

Run:  .venv/bin/python checks/compare_runs.py REFERENCE RUN [RUN ...]

Each directory needs an ``analysis.json`` (``capsule-fem analyze DIR``).  Printed per run:
its steps and step limits (summary.json), then (run - reference) / reference's error bar for
theta_bar_eq (its uncertainty), the period (its standard error, ``period_stderr``) and the
rheology (``*_stderr``, which holds the period estimate's share: capsule_fem.post.rheology).
With ``--same-window`` the rheology of each run is also averaged over the reference's window
(its period and end), which separates a difference of the periods from one of the stresses.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path


def _load(d: Path, name: str) -> dict:
    return json.loads((d / name).read_text())


def _same_window(run: Path, ref: dict) -> dict:
    from capsule_fem.post.rheology import rheology_averages
    from capsule_fem.rundir.diagnostics import read_diagnostics
    d = read_diagnostics(run / "diagnostics.h5")
    ra = ref["rheology_average"]
    span = ra["t_to"] - ra["t_from"]
    out = rheology_averages(d["t"], d["particle_stress"], ref["period"], span, flow=ref.get("flow", "simple-shear"))
    return {k: v.mean for k, v in out.items()}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("reference", type=Path)
    ap.add_argument("runs", type=Path, nargs="+")
    ap.add_argument("--same-window", action="store_true")
    args = ap.parse_args(argv)
    ref = _load(args.reference, "analysis.json")
    names = [k for k in ("intrinsic_viscosity", "N1", "N2") if ref.get(k) is not None]
    for run in args.runs:
        a = _load(run, "analysis.json")
        s = _load(run, "summary.json")
        cols = [f"{run}: {s['steps']} steps {s.get('step_limits', '')}"]
        cols.append("theta_bar_eq %+.2f" % ((a["theta_bar_eq"] - ref["theta_bar_eq"]) / ref["theta_bar_eq_uncertainty"]))
        if ref.get("period_stderr"):
            cols.append("period %+.2f" % ((a["period"] - ref["period"]) / ref["period_stderr"]))
        for k in names:
            cols.append("%s %+.2f" % (k, (a[k] - ref[k]) / ref[f"{k}_stderr"]))
        if args.same_window:
            m = _same_window(run, ref)
            cols += ["%s (reference window) %+.2f" % (k, (m[k] - ref[k]) / ref[f"{k}_stderr"]) for k in names]
        print("  ".join(cols))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
