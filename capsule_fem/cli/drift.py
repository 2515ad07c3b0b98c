"""``capsule-fem drift``: an orbit-drift map of a scene (short probes on Dask).

    capsule-fem drift SCENE.toml [--theta0 5,30,60,85] [--t-probe T] [--discard T0]
                     [--from RUN_DIR ...] [--quantity theta|orbit-constant]
                     [--set section.key=value ...] [--workers N | --scheduler ADDRESS]
                     [--out DIR] [--quiet]

Writes DIR/drift.json (samples, fixed orbits, method, scene parameters) and DIR/drift.png;
the probes are runs in DIR/runs/<id>, so running the same command again runs nothing
that has finished.  Exit codes: 0 the map was written and every probe completed; 1 it
was written but some probes did not complete (see drift.json "samples"); 2 bad input
(one line on stderr naming the option; nothing written); 130 interrupted (run it again
to resume).
"""
from __future__ import annotations

import math
import sys

__all__ = ["add_drift_parser", "cmd_drift"]

EXIT_OK, EXIT_INCOMPLETE, EXIT_BAD_INPUT, EXIT_INTERRUPTED = 0, 1, 2, 130
PROG = "capsule-fem drift"
OPTION = {"theta0_deg": "--theta0", "t_probe": "--t-probe", "t_discard": "--discard",
          "from_runs": "--from", "quantity": "--quantity", "workers": "--workers",
          "scheduler": "--scheduler", "scene": "SCENE", "out": "--out"}


def _error(msg: str) -> int:
    print(f"{PROG}: error: {msg}".replace("\n", " "), file=sys.stderr)
    return EXIT_BAD_INPUT


def _angles(text: str):
    vals = []
    for part in text.split(","):
        part = part.strip()
        if not part:
            raise ValueError(f"an empty entry in {text!r}")
        v = float(part)
        if not math.isfinite(v):
            raise ValueError(f"{part!r} is not finite")
        vals.append(v)
    return vals


def cmd_drift(args) -> int:
    """Handler of ``capsule-fem drift`` (argparse namespace in, exit code out)."""
    try:
        theta0 = _angles(args.theta0)
    except ValueError as exc:
        return _error(f"--theta0: must be comma-separated degrees in [0, 90], e.g. 5,30,60,85 ({exc})")
    if args.workers is not None and args.scheduler:
        return _error("--workers starts a local cluster; with --scheduler the cluster's own workers "
                      "run the probes: give one of them")
    from capsule_fem.drift.probes import DriftError, drift_map

    try:
        result = drift_map(args.scene, theta0, t_probe=args.t_probe, t_discard=args.discard,
                           out=args.out, from_runs=args.from_runs, quantity=args.quantity,
                           workers=args.workers, scheduler=args.scheduler, overrides=args.set,
                           quiet=args.quiet)
    except DriftError as exc:
        return _error(f"{OPTION.get(exc.key, exc.key)}: {exc.detail}")
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted; run the same command again to resume", file=sys.stderr)
        return EXIT_INTERRUPTED
    if not args.quiet:
        for f in result["fixed_points"]:
            print(f"{'stable' if f['stable'] else 'unstable'} orbit at theta_bar = "
                  f"{f['theta_bar_deg']:.2f} +- {f['err_deg']:.2f} deg ({f['source']})")
        print(f"wrote {result['out']}/drift.json, drift.png")
    done = result["probes"]["completed"] == result["probes"]["total"]
    return EXIT_OK if done else EXIT_INCOMPLETE


def add_drift_parser(subparsers) -> None:
    """Register ``drift`` on an argparse ``subparsers`` object (handler via set_defaults)."""
    from capsule_fem.drift.defaults import (
        DEFAULT_T_DISCARD,
        DEFAULT_T_PROBE,
        QUANTITIES,
    )

    p = subparsers.add_parser(
        "drift", help="orbit-drift map: fixed orbits (stable and unstable) from short probes",
        description="Run short probes of a scene from several initial orientations (on Dask, "
                    "resumably), measure the slow drift rate of theta_bar against theta_bar, and "
                    "find its zeros: the stable and unstable orbits. Writes DIR/drift.json and "
                    "DIR/drift.png.")
    p.add_argument("scene", metavar="SCENE", help="scene file (TOML)")
    p.add_argument("--theta0", default="5,30,60,85", metavar="DEG,DEG,...",
                   help="initial orientations theta0 (deg, in [0, 90]; phi0 stays the scene's); "
                        "default 5,30,60,85")
    p.add_argument("--t-probe", type=float, default=DEFAULT_T_PROBE, metavar="T",
                   help=f"length of each probe (default {DEFAULT_T_PROBE:g})")
    p.add_argument("--discard", type=float, default=DEFAULT_T_DISCARD, metavar="T0",
                   help=f"transient dropped at the start of each probe (default {DEFAULT_T_DISCARD:g})")
    p.add_argument("--from", dest="from_runs", action="append", default=[], metavar="RUN_DIR",
                   help="also probe from the final state of this finished run (repeatable)")
    p.add_argument("--quantity", default="theta", choices=QUANTITIES,
                   help="theta (theta_bar, default) or orbit-constant (atan of Jeffery's C)")
    p.add_argument("--set", metavar="section.key=value", action="append", default=[],
                   help="override a scene key (repeatable), as for capsule-fem run")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="local worker processes, one thread each (default: cores, at most the probes)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="use an existing Dask scheduler, e.g. tcp://head:8786")
    p.add_argument("--out", default=None, metavar="DIR", help="output directory (default runs/drift/SCENE)")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.set_defaults(func=cmd_drift)
