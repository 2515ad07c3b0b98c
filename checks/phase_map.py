#!/usr/bin/env python3
"""The orbit-mode phase diagram over (Ca, lambda) from the stability of the two symmetric orbits.

    python checks/phase_map.py [--scene examples/paper/D_AR3_kb0.2_lam6_Ca1.4_alpha75.toml]
        [--lambdas 3,5,6] [--ca 0.4,0.6,0.8,1,1.4,2,3,4] [--convention sum] [--load balanced]
        [--models sum:balanced,half-sum:balanced,...]
        [--theta0-plane 86,89] [--theta0-axis 5] [--t-probe 80] [--level 2]
        [--runs-root runs/phase_map] [--csv PATH] [--plot PATH] [--analyze-only]

Two orbits exist for every parameter by symmetry: the in-plane orbit (theta = 90 deg,
tumbling or swinging) and rolling about the vorticity axis (theta = 0). Their stability
gives the mode a capsule settles in without running every initial orientation to t = 1000:

* near the plane, probes from ``--theta0-plane`` run to ``--t-probe``; the drift rate of
  theta_bar against x = 90 - theta_bar is fitted by rate = a x + b x^3
  (checks/criticality_lambda5.py; two probes: solved exactly, errors propagated);
  a > 0: the plane is stable;
* near the axis, the map is odd in theta as well, so one probe from ``--theta0-axis`` gives
  rate = -a0 theta_bar; a0 > 0: rolling is stable. A probe that leaves the axis
  (theta_bar beyond AXIS_NEIGHBOURHOOD) counts as rolling unstable, whatever a0.

A coefficient is called positive or negative only where it is more than two errors from
zero (capsule_fem.drift.rate.SIGNIFICANCE), else *undetermined*. The modes:

    plane stable,   axis unstable   in-plane    (tumbling or swinging, whatever the start)
    plane unstable, axis stable     rolling     (whatever the start)
    both unstable                   precessing  (an off-plane attractor between them)
    both stable                     bistable    (in-plane or rolling, by the start)

"bistable" can hide a third, precessing attractor between two unstable off-plane orbits;
the probes do not look there (the drift maps of capsule_fem.drift do). Probes run in this
process one after the other with ``ros34pw2`` at tolerance 1e-4 and are resumable: a probe
directory with a summary.json is read, not run again.
"""
from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from criticality_lambda5 import _floats, fit_odd_cubic  # noqa: E402
from torque_sensitivity import crossing  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SCENE = ROOT / "examples" / "paper" / "D_AR3_kb0.2_lam6_Ca1.4_alpha75.toml"
# an axis probe whose theta_bar (over t_probe, the transient dropped) is further than this from
# the axis (deg) has left it: rolling is unstable from its start, and a0 (its rate over
# theta_bar there) no longer describes the neighbourhood of the axis
AXIS_NEIGHBOURHOOD = 30.0
MODES = {(True, False): "in-plane", (False, True): "rolling", (False, False): "precessing",
         (True, True): "bistable"}


def probe(lam: float, ca: float, theta0: float, convention: str, load: str, o) -> dict:
    """One probe from [phi0, theta0] to t_probe: theta_bar and its drift rate (deg, deg per unit time)."""
    import capsule_fem.run.runner as runner
    from capsule_fem.drift.probes import measure_probe
    from capsule_fem.model.scene import load_scene

    out = Path(o.runs_root) / f"{convention}_{load}" / f"lam{lam:g}_Ca{ca:g}_th{theta0:g}"
    if not (out / "summary.json").is_file():
        if o.analyze_only:
            if (out / "last_good.npz").is_file():        # the guards stopped it
                from capsule_fem.stepping.guards import InstabilityError
                raise InstabilityError(f"the probe in {out} was stopped by a guard", float("nan"))
            raise FileNotFoundError(out)
        sets = [f"flow.capillary_number={ca}", f"flow.viscosity_ratio={lam}",
                f"capsule.orientation_deg=[90.0, {theta0}]", f"capsule.mesh_level={o.level}",
                f'membrane.bending_force="{load}"', 'time.scheme="ros34pw2"', "time.tolerance=1e-4",
                f"time.t_end={o.t_probe}", "output.vtk_every=0", "output.checkpoint_every=0"]
        if convention == "sum":
            sets.append('membrane.mean_curvature_convention="sum"')
        runner.run(load_scene(o.scene, sets), out, quiet=True, force=True)   # InstabilityError passes up
    r = measure_probe(out, t_discard=10.0)["theta"]
    return {"viscosity_ratio": lam, "capillary_number": ca, "theta0_deg": theta0,
            "theta_bar_deg": r["theta_bar_deg"], "rate_deg_per_time": r["rate_deg_per_time"],
            "rate_err": r["rate_err"]}


def _sign(value: float, err: float) -> bool | None:
    """True (> 0), False (< 0), or None (within two errors of zero)."""
    from capsule_fem.drift.rate import SIGNIFICANCE
    return None if abs(value) <= SIGNIFICANCE * err else value > 0


def classify(plane: list[dict], axis: dict) -> dict:
    """The stability coefficients a (plane) and a0 (axis), with errors, and the mode."""
    f = fit_odd_cubic([90.0 - p["theta_bar_deg"] for p in plane], [p["rate_deg_per_time"] for p in plane],
                      [p["rate_err"] for p in plane])
    th = max(axis["theta_bar_deg"], 1e-12)
    a0, a0_err = -axis["rate_deg_per_time"] / th, axis["rate_err"] / th
    s_plane, s_axis = _sign(f["a"], f["a_err"]), _sign(a0, a0_err)
    left = th > AXIS_NEIGHBOURHOOD
    if left:     # the probe did not stay near the axis: rolling is not where it went
        s_axis = False
    mode = "undetermined" if None in (s_plane, s_axis) else MODES[(s_plane, s_axis)]
    return {"a": f["a"], "a_err": f["a_err"], "b": f["b"], "b_err": f["b_err"], "a0": a0, "a0_err": a0_err,
            "axis_theta_bar_deg": axis["theta_bar_deg"], "axis_left": left, "mode": mode}


COLOURS = {"in-plane": "tab:blue", "rolling": "tab:red", "precessing": "tab:green",
           "bistable": "tab:purple", "undetermined": "0.6", "probe stopped": "k"}


def plot(panels, path, title, paper=()) -> None:
    """One panel per model ({label: rows}), each (Ca, lambda) point coloured by its mode; the
    paper's cases as rings in the colour of the paper's mode."""
    from matplotlib.figure import Figure     # no pyplot: no global state, no display
    from matplotlib.ticker import NullFormatter

    rows_all = [r for rows in panels.values() for r in rows]
    cas = sorted({r["capillary_number"] for r in rows_all})
    fig = Figure(figsize=(6.6, 0.9 + 1.9 * len(panels)))
    axes = fig.subplots(len(panels), 1, sharex=True, squeeze=False)[:, 0]
    seen = set()
    for ax, (label, rows) in zip(axes, panels.items()):
        for mode, colour in COLOURS.items():
            pts = [r for r in rows if r["mode"] == mode]
            if pts:
                ax.scatter([r["capillary_number"] for r in pts], [r["viscosity_ratio"] for r in pts], s=50,
                           color=colour, label=None if mode in seen else mode, zorder=3)
                seen.add(mode)
        lams = sorted({r["viscosity_ratio"] for r in rows})
        for ca, lam, mode in paper:
            if lam in lams:
                ax.scatter([ca], [lam], s=190, facecolors="none", edgecolors=COLOURS.get(mode, "k"),
                           linewidths=1.8, zorder=2,
                           label=None if "ring" in seen else "the paper's mode (ring)")
                seen.add("ring")
        ax.set_yticks(lams)
        ax.set_ylim(min(lams) - 0.8, max(lams) + 0.8)
        ax.set_ylabel("lambda")
        ax.set_title(label, fontsize=8)
    ax = axes[-1]
    ax.set_xscale("log")
    ax.set_xticks(cas)
    ax.set_xticklabels([f"{c:g}" for c in cas])
    ax.xaxis.set_minor_formatter(NullFormatter())
    ax.set_xlabel("Ca")
    fig.suptitle(title, fontsize=9)
    fig.legend(fontsize=7, loc="center right")
    fig.tight_layout(rect=(0, 0, 0.74, 1))
    fig.savefig(path, dpi=120)


def _left(row, coef) -> bool:
    """Whether ``coef`` is a0 of an axis probe that left the axis (classify): rolling unstable,
    and no a0 that describes the axis's neighbourhood."""
    return coef == "a0" and bool(row.get("axis_left"))


def _stable(row, coef) -> bool | None:
    """The orbit's stability from a (plane) or a0 (axis): its sign at two errors, None within
    them; an axis probe that left the axis is unstable."""
    return False if _left(row, coef) else _sign(row[coef], row[coef + "_err"])


def unstable_orbits(drift_dirs) -> list[dict]:
    """The off-symmetry fixed orbits (alpha_c) of drift maps (capsule-fem drift's drift.json):
    Ca, theta_bar (deg) with its error, and stability."""
    out = []
    for d in drift_dirs:
        res = json.loads((Path(d) / "drift.json").read_text())
        ca = float(res["scene"]["capillary_number"])
        for f in res.get("fixed_points", []):
            if f["source"] != "symmetry":
                out.append({"capillary_number": ca, "theta_bar_deg": float(f["theta_bar_deg"]),
                            "err_deg": float(f["err_deg"]), "stable": bool(f["stable"]), "map": Path(d).name})
    return sorted(out, key=lambda r: r["capillary_number"])


def plot_bifurcation(rows, orbits, lam, path, title, paper=()) -> None:
    """theta_bar of the fixed orbits against Ca at one lambda: the plane and the axis drawn
    solid where stable and dashed where not (by the probes' significant signs), the
    off-symmetry orbits of the drift maps (open: unstable), the paper's modes on top."""
    from matplotlib.figure import Figure     # no pyplot: no global state, no display
    from matplotlib.ticker import NullFormatter

    grid = sorted((r for r in rows if r["viscosity_ratio"] == lam and "a" in r), key=lambda r: r["capillary_number"])
    fig = Figure(figsize=(5.6, 3.6))
    ax = fig.subplots()
    for theta, coef in ((90.0, "a"), (0.0, "a0")):
        for r0, r1 in zip(grid, grid[1:]):
            g = _stable(r0, coef), _stable(r1, coef)
            style = "-" if g == (True, True) else ("--" if g == (False, False) else ":")
            ax.plot([r0["capillary_number"], r1["capillary_number"]], [theta, theta], style, color="k", lw=1.5)
    ax.errorbar([o["capillary_number"] for o in orbits], [o["theta_bar_deg"] for o in orbits],
                yerr=[o["err_deg"] for o in orbits], fmt="o--", mfc="none", color="tab:blue", capsize=3,
                label="alpha_c (unstable, drift maps)")
    for ca, plam, mode in paper:
        if plam == lam:
            ax.annotate(mode[0].upper(), (ca, 95), ha="center", fontsize=8, color="tab:red")
    ax.plot([], [], "-", color="k", label="stable (probes)")
    ax.plot([], [], "--", color="k", label="unstable (probes)")
    ax.plot([], [], ":", color="k", label="changes, or unresolved, between")
    if paper:
        ax.plot([], [], " ", label="red letters: the paper's mode (T, P, R)")
    ax.set_xscale("log")
    cas = [r["capillary_number"] for r in grid]
    ax.set_xticks(cas)
    ax.set_xticklabels([f"{c:g}" for c in cas])
    ax.xaxis.set_minor_formatter(NullFormatter())
    ax.set_ylim(-5, 102)
    ax.set_xlabel("Ca")
    ax.set_ylabel("theta_bar of the fixed orbits (deg)")
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=7, loc="center right")
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def transitions(rows) -> list[dict]:
    """Per (model, lambda): the Ca where the plane loses stability (a from + to -) and where
    rolling gains it (a0 from - to +), each interpolated linearly in Ca between the grid
    points where the sign changes (torque_sensitivity.crossing: errors from the two
    coefficients', not the interpolation's), and the bracket between the nearest grid
    points whose signs are significant (two errors).  Several sign changes give several
    rows."""
    out = []
    key = lambda r: (r["convention"], r["bending_force"], r["viscosity_ratio"])   # noqa: E731
    for k in sorted({key(r) for r in rows}):
        grid = sorted((r for r in rows if key(r) == k and "a" in r), key=lambda r: r["capillary_number"])
        for name, coef in (("plane", "a"), ("axis", "a0")):
            # the sign of each point's coefficient, significant or not (left the axis: -)
            positive = [r[coef] > 0 and not _left(r, coef) for r in grid]
            for (r0, p0), (r1, p1) in zip(zip(grid, positive), zip(grid[1:], positive[1:])):
                if p0 != p1:
                    if _left(r0, coef) or _left(r1, coef):
                        c = {"crossing_ca": None, "crossing_err": None}    # no a0 to interpolate
                    else:
                        f0, f1 = ({"a": r[coef], "a_err": r[coef + "_err"], "b": 0.0, "b_err": 0.0} for r in (r0, r1))
                        c = crossing(f0, f1, r0["capillary_number"], r1["capillary_number"])
                    before = p0
                    # the bracket by significant signs: the last point below with the old sign
                    # at two errors, the first above with the new one (None: none on the grid)
                    sig = [(r["capillary_number"], _stable(r, coef)) for r in grid]
                    lo = [ca for ca, g in sig if ca <= r0["capillary_number"] and g is before]
                    hi = [ca for ca, g in sig if ca >= r1["capillary_number"] and g is (not before)]
                    out.append({"convention": k[0], "bending_force": k[1], "viscosity_ratio": k[2], "orbit": name,
                                "change": "loses stability" if before else "gains stability",
                                "ca_from": r0["capillary_number"], "ca_to": r1["capillary_number"],
                                "crossing_ca": c["crossing_ca"], "crossing_err": c["crossing_err"],
                                "significant_from": max(lo) if lo else None,
                                "significant_to": min(hi) if hi else None})
    return out


def _write_csv(path, rows) -> None:
    cols = []
    for r in rows:
        cols += [k for k in r if k not in cols]
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=cols, restval="")
        w.writeheader()
        for r in rows:
            w.writerow({k: f"{v:.6g}" if isinstance(v, float) else ("" if v is None else v) for k, v in r.items()})
    print("wrote", path)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__)
    p.add_argument("--scene", type=Path, default=SCENE)
    p.add_argument("--lambdas", type=_floats, default=[3.0, 5.0, 6.0])
    p.add_argument("--ca", type=_floats, default=[0.4, 0.6, 0.8, 1.0, 1.4, 2.0, 3.0, 4.0])
    p.add_argument("--convention", choices=["sum", "half-sum"], default="sum")
    p.add_argument("--load", choices=["balanced", "pointwise", "variational"], default="balanced")
    p.add_argument("--models", default=None,
                   help="several models in one call, CONVENTION:LOAD,... (instead of --convention, --load)")
    p.add_argument("--theta0-plane", dest="theta0_plane", type=_floats, default=[86.0, 89.0])
    p.add_argument("--theta0-axis", dest="theta0_axis", type=float, default=5.0)
    p.add_argument("--t-probe", dest="t_probe", type=float, default=80.0)
    p.add_argument("--level", type=int, default=2)
    p.add_argument("--runs-root", default="runs/phase_map")
    p.add_argument("--csv", default=None, help="one row per (lambda, Ca): coefficients and mode")
    p.add_argument("--csv-transitions", default=None, help="the Ca where each orbit's stability changes")
    p.add_argument("--plot", default=None, help="the phase diagram (PNG)")
    p.add_argument("--title", default=None)
    p.add_argument("--paper", default="", help="the paper's cases to ring: CA:LAMBDA:MODE;...")
    p.add_argument("--analyze-only", action="store_true")
    p.add_argument("--drift-maps", default="", help="drift-map folders (capsule-fem drift --out) of one lambda, "
                   "comma-separated, for --plot-bifurcation")
    p.add_argument("--plot-bifurcation", default=None, metavar="LAMBDA:PNG",
                   help="the fixed orbits against Ca at LAMBDA for the first model, with the drift maps' alpha_c")
    p.add_argument("--csv-orbits", default=None, help="the drift maps' off-symmetry orbits (CSV)")
    o = p.parse_args(argv)
    from capsule_fem.stepping.guards import InstabilityError
    models = ([tuple(m.split(":")) for m in o.models.split(",")] if o.models else [(o.convention, o.load)])
    rows, panels = [], {}
    for convention, load in models:
        base = {"convention": convention, "bending_force": load, "mesh_level": o.level}
        name = '"half-sum" (face value)' if convention == "half-sum" else f'"{convention}"'
        panel = panels.setdefault(f"{name}, {load} load", [])
        for lam in o.lambdas:
            for ca in o.ca:
                key = {"viscosity_ratio": lam, "capillary_number": ca, **base}
                try:
                    plane = [probe(lam, ca, th, convention, load, o) for th in o.theta0_plane]
                    axis = probe(lam, ca, o.theta0_axis, convention, load, o)
                except FileNotFoundError as exc:
                    print(f"{convention} {load} lambda {lam:g} Ca {ca:g}: no probe ({exc})", file=sys.stderr)
                    continue
                except InstabilityError as exc:      # a probe the guards stopped: a row that says so
                    print(f"{convention} {load} lambda {lam:g} Ca {ca:g}: {exc}", file=sys.stderr)
                    row = {**key, "mode": "probe stopped"}
                else:
                    row = {**key, **classify(plane, axis)}
                rows.append(row)
                panel.append(row)
                print(json.dumps(row), flush=True)
    if o.csv:
        _write_csv(o.csv, rows)
    if o.csv_transitions:
        _write_csv(o.csv_transitions, transitions(rows))
    orbits = unstable_orbits([d for d in o.drift_maps.split(",") if d])
    if o.csv_orbits and orbits:
        _write_csv(o.csv_orbits, orbits)
    paper = [(float(c), float(lm), m) for c, lm, m in (s.split(":") for s in o.paper.split(";") if s)]
    if o.plot_bifurcation and rows:
        lam, png = o.plot_bifurcation.split(":", 1)
        first = next(iter(panels))
        plot_bifurcation(panels[first], orbits, float(lam), png, f"{o.title or o.scene.stem}: {first}, lambda {lam}",
                         paper)
        print("wrote", png)
    if o.plot and rows:
        plot({k: v for k, v in panels.items() if v}, o.plot, o.title or f"{o.scene.stem}, level {o.level}", paper)
        print("wrote", o.plot)
    return 0


if __name__ == "__main__":
    sys.exit(main())
