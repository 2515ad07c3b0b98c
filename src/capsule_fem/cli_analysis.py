"""``capsule-fem analyze RUN_DIR``: orbit plateau, mode, period and averaged rheology.

    capsule-fem analyze RUN_DIR [--window 50] [--span 100] [--tol-deg 2] [--json PATH] [--quiet]

Reads ``RUN_DIR/diagnostics.h5`` (safe while the run is still writing it), prints a
short report and writes ``RUN_DIR/analysis.json`` (or ``--json PATH``) with
theta_bar_eq and its uncertainty (null while theta_bar has not settled), the orbit
mode, the period, and [eta], N1, N2 with their standard errors over whole periods.
Exit codes: 0 success, 2 bad input (not a run directory, unreadable diagnostics), with
a one-line message on stderr.  The lead wires :func:`add_analyze_parser` into
:mod:`capsule_fem.cli`.
"""
from __future__ import annotations

import json
import math
import sys
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np

__all__ = ["add_analyze_parser", "analyze_run", "cmd_analyze", "AnalyzeError"]

EXIT_OK, EXIT_BAD_INPUT = 0, 2
REQUIRED = ("t", "theta_deg", "phi_deg")


class AnalyzeError(ValueError):
    """The run directory cannot be analysed (missing or unreadable diagnostics)."""


def _load(run_dir: Path) -> dict:
    from .io import read_diagnostics

    if not run_dir.exists():
        raise AnalyzeError(f"{run_dir}: no such directory")
    if not run_dir.is_dir():
        raise AnalyzeError(f"{run_dir}: not a directory")
    path = run_dir / "diagnostics.h5"
    if not path.is_file():
        raise AnalyzeError(f"{path}: not found (is {run_dir} a run directory?)")
    try:
        d = read_diagnostics(path)
    except Exception as exc:  # h5py raises OSError and friends for broken files
        raise AnalyzeError(f"{path}: cannot read diagnostics ({type(exc).__name__}: {exc})") from None
    missing = [k for k in REQUIRED if k not in d]
    if missing:
        raise AnalyzeError(f"{path}: missing datasets {', '.join(missing)}")
    t = np.asarray(d["t"], float)
    if len(t) < 3:
        raise AnalyzeError(f"{path}: only {len(t)} records; need at least 3")
    if np.any(np.diff(t) <= 0):
        raise AnalyzeError(f"{path}: times are not strictly increasing")
    return d


def _parameters(run_dir: Path):
    s = run_dir / "summary.json"
    if s.is_file():
        try:
            return json.loads(s.read_text()).get("parameters")
        except (OSError, ValueError):
            pass
    sc = run_dir / "scene.toml"
    if sc.is_file():
        try:
            import tomllib
            return tomllib.loads(sc.read_text())
        except (OSError, ValueError):
            pass
    return None


def analyze_run(run_dir, window=50.0, span=None, tol_deg=None) -> dict:
    """Analyse a run directory; returns the analysis.json content (does not write it).
    Raises :class:`AnalyzeError` for a bad directory."""
    from .orbits import OrbitThresholds, analyze_orbit
    from .rheology import rheology_averages

    run_dir = Path(run_dir)
    for name, v in (("--window", window), ("--span", span), ("--tol-deg", tol_deg)):
        if v is None and name != "--window":
            continue
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
            raise AnalyzeError(f"{name} must be a finite number > 0, got {v!r}")
    d = _load(run_dir)
    th = OrbitThresholds()
    if span is not None:
        th = replace(th, plateau_span=float(span))
    if tol_deg is not None:
        th = replace(th, plateau_tol_deg=float(tol_deg))
    t = np.asarray(d["t"], float)
    markers = d.get("markers")
    if markers is not None and (markers.ndim != 3 or markers.shape[1] < 2):
        markers = None
    oa = analyze_orbit(t, d["theta_deg"], d["phi_deg"], markers, window, th)
    pl, om, per = oa.plateau, oa.orbit, oa.period
    out = {
        "run_dir": str(run_dir),
        "records": int(len(t)),
        "t_from": float(t[0]),
        "t_to": float(t[-1]),
        "window": float(window),
        "settled": bool(pl.settled),
        "theta_bar_eq": pl.theta_bar_eq,
        "theta_bar_eq_uncertainty": pl.uncertainty,
        "t_settled": pl.t_settled,
        "theta_bar_last": pl.theta_bar_last,
        "mode": om.mode,
        "motion": om.motion,
        "tank_treading": om.tank_treading,
        "period": per.period,
        "period_source": per.source,
        "period_cycles": per.cycles,
    }
    rheo = {}
    if "particle_stress" in d and np.asarray(d["particle_stress"]).shape[1:] == (3, 3):
        span_avg = oa.analysis_to - oa.analysis_from
        rheo = rheology_averages(t, d["particle_stress"], per.period, span_avg)
    for k in ("intrinsic_viscosity", "N1", "N2"):
        a = rheo.get(k)
        out[k] = a.mean if a else None
        out[f"{k}_stderr"] = a.stderr if a else None
    first = next(iter(rheo.values()), None)
    out["rheology_average"] = ({"kind": first.kind, "count": first.count, "length": first.length,
                                "t_from": first.t_from, "t_to": first.t_to} if first else None)
    out["details"] = {"orbit": oa.to_dict(), "rheology": {k: v.to_dict() for k, v in rheo.items()}}
    out["thresholds"] = asdict(th)
    out["parameters"] = _parameters(run_dir)
    return out


def _fmt(v, spec=".4g"):
    return "n/a" if v is None or (isinstance(v, float) and not math.isfinite(v)) else format(v, spec)


def _report(a: dict) -> str:
    lines = [f"run: {a['run_dir']} (t = {a['t_from']:g} .. {a['t_to']:g}, {a['records']} records, "
             f"window {a['window']:g})"]
    if a["settled"]:
        lines.append(f"theta_bar_eq = {_fmt(a['theta_bar_eq'])} +- {_fmt(a['theta_bar_eq_uncertainty'], '.2g')} deg "
                     f"(settled by t = {_fmt(a['t_settled'], '.4g')})")
    else:
        reason = a["details"]["orbit"]["plateau"]["reason"]
        lines.append(f"theta_bar not settled yet: {reason}; theta_bar(t_end) = {_fmt(a['theta_bar_last'])} deg")
    lines.append(f"mode: {a['mode']}; {a['details']['orbit']['orbit']['reason']}")
    lines.append(f"period: {_fmt(a['period'])} ({a['period_source']}, {_fmt(a['period_cycles'], 'g')} cycles)")
    ra = a["rheology_average"]
    if ra:
        lines.append("[eta] = {} +- {}, N1 = {} +- {}, N2 = {} +- {} (over {} {} of {}, t = {:g} .. {:g})".format(
            _fmt(a["intrinsic_viscosity"]), _fmt(a["intrinsic_viscosity_stderr"], ".2g"),
            _fmt(a["N1"]), _fmt(a["N1_stderr"], ".2g"), _fmt(a["N2"]), _fmt(a["N2_stderr"], ".2g"),
            ra["count"], ra["kind"], _fmt(ra["length"]), ra["t_from"], ra["t_to"]))
    else:
        lines.append("rheology: no particle_stress in the diagnostics")
    return "\n".join(lines)


def cmd_analyze(args) -> int:
    """Handler of ``capsule-fem analyze`` (argparse namespace in, exit code out)."""
    from .io import write_json_atomic

    run_dir = Path(args.run_dir)
    try:
        a = analyze_run(run_dir, window=args.window, span=getattr(args, "span", None),
                        tol_deg=getattr(args, "tol_deg", None))
    except AnalyzeError as exc:
        print(f"capsule-fem analyze: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    dest = Path(args.json) if args.json else run_dir / "analysis.json"
    try:
        write_json_atomic(dest, a)
    except OSError as exc:
        print(f"capsule-fem analyze: error: cannot write {dest}: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    if not getattr(args, "quiet", False):
        print(_report(a))
        print(f"wrote {dest}")
    return EXIT_OK


def add_analyze_parser(subparsers) -> None:
    """Register ``analyze`` on an argparse ``subparsers`` object (handler via set_defaults)."""
    p = subparsers.add_parser(
        "analyze", help="orbit mode, theta_bar plateau and averaged rheology of a run",
        description="Analyse RUN_DIR/diagnostics.h5: running average theta_bar (window t_avg), "
                    "its plateau, the orbit mode of the last window, the period, and [eta], N1, N2 "
                    "averaged over whole periods; writes RUN_DIR/analysis.json.")
    p.add_argument("run_dir", metavar="RUN_DIR", help="a run directory (holds diagnostics.h5)")
    p.add_argument("--window", type=float, default=50.0, metavar="T",
                   help="running-average window t_avg (default 50, paper Section III.A)")
    p.add_argument("--span", type=float, default=None, metavar="T",
                   help="span over which theta_bar must stay flat to count as settled (default 100)")
    p.add_argument("--tol-deg", dest="tol_deg", type=float, default=None, metavar="DEG",
                   help="plateau tolerance, half-range of theta_bar over the span (default 2)")
    p.add_argument("--json", metavar="PATH", default=None,
                   help="where to write the JSON (default RUN_DIR/analysis.json)")
    p.add_argument("--quiet", action="store_true", help="write the JSON only, print nothing")
    p.set_defaults(func=cmd_analyze)
