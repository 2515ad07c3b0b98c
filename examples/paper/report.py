#!/usr/bin/env python3
"""Collect the paper-case runs into the reproduction report's table and pictures.

    python examples/paper/report.py [--runs-root runs/paper] [--out docs]
        [--update-doc docs/reports/reproduction.md]

Reads every run directory under RUNS_ROOT that ``run_set.py`` made (analysis.json,
diagnostics.h5, run_set_log.json), and writes

    OUT/data/reproduction_table.csv     one row per case (ours beside the paper's)
    OUT/data/reproduction_table.md      the same as a markdown table (pasted into
                                        docs/reports/reproduction.md), face-value rows
    OUT/data/reproduction_table_models.md  one such table per other model (docs/theory.md)
    OUT/images/repro_<SET>_Ca<Ca>.png   theta_bar(t) of every alpha of one Ca (the
                                        paper's Figs. 2, 6, 7, 8 layout)
    OUT/images/repro_C_bifurcation.png  theta_bar_eq against Ca for set C (Fig. 11a)
    OUT/images/repro_uniqueness.png     the Ca 0.9 -> 1.0 restart (Fig. 11b)

The paper's expectations (Zhang & Graham 2020, Section III; values read from the text
and captions, not from digitised figures) are in :data:`PAPER`.
"""
from __future__ import annotations

import argparse
import csv
import json
import os
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent

# (set, Ca) -> {alpha or "all": (expected theta_bar_eq text, expected mode)}.
# Section III.A: kB 0.02, lambda 1: one attractor per Ca, 0 (rolling, Ca 0.08), wobbling
# (0.2), oscillating-swinging (0.7), 90 (swinging, 1.5); symmetry-breaking bifurcations
# between Ca 0.08 and 0.2 (away from 0) and between 0.7 and 1.5 (away from 90).
# Section III.B: kB 0.2, lambda 1: theta_bar -> 90 for all alpha (tumbling at low Ca,
# swinging at 1.5).  lambda 5: tumbling (90) at 0.2, rolling (0) at 2.0; multiplicity
# with alpha_c in (15, 30) at 0.65, (30, 45) at 0.8, (45, 60) at 0.9; the upper branch
# falls from 90 (tumbling) to intermediate (precessing) with Ca and is lost at the
# saddle-node near Ca 0.9, so rolling only at 1.0.
PAPER = {
    ("A", 0.08): {"all": ("0", "rolling")},
    # the paper's wobbling is a precession about the vorticity axis at an intermediate theta
    # ("the capsule exhibits a wobbling behavior while precessing about the vorticity axis
    # ...; this motion is named stable precession in [Cordasco & Bagchi 2013]", Sec. III.A);
    # our classifier says "wobbling" only when the membrane also tank-treads
    # (capsule_fem.post.orbits), so either label is the paper's mode here
    ("A", 0.2): {"all": ("between 0 and 90 (one value for all alpha)", "wobbling/precessing")},
    ("A", 0.7): {"all": ("between 0 and 90, above Ca 0.2's", "oscillating-swinging")},
    ("A", 1.5): {"all": ("90", "swinging")},
    ("B", 0.2): {"all": ("90", "tumbling")},
    ("B", 1.5): {"all": ("90", "swinging")},
    ("C", 0.2): {"all": ("90", "tumbling")},
    ("C", 0.65): {5: ("0 (alpha < alpha_c in (15, 30))", "rolling"),
                  "all": ("upper branch, just below 90 (bifurcation from 90 between Ca 0.6 and 0.65)",
                          "tumbling/precessing")},
    ("C", 0.8): {5: ("0 (alpha < alpha_c in (30, 45))", "rolling"),
                 30: ("0 (alpha < alpha_c in (30, 45))", "rolling"),
                 "all": ("upper branch, intermediate", "precessing")},
    ("C", 0.9): {"all": ("upper branch, intermediate (alpha 60 > alpha_c in (45, 60))", "precessing")},
    ("C", 1.0): {"all": ("0", "rolling")},
    ("C", 2.0): {"all": ("0", "rolling")},
    # AR 3, lambda 6, alpha 75: the modes of the paper's time-sequence figures (tumbling at
    # Ca 0.6, precessing at 1.4, rolling at 2.0); no theta_bar is given for them
    ("D", 0.6): {"all": ("90", "tumbling")},
    ("D", 1.4): {"all": ("between 0 and 90", "precessing")},
    ("D", 2.0): {"all": ("0", "rolling")},
}

COLUMNS = ["model", "case", "set", "mesh_level", "capillary_number", "alpha_deg", "paper_theta_bar_eq", "paper_mode",
           "theta_bar_eq", "theta_bar_eq_err", "mode", "agrees", "t_end", "t_settled", "period",
           "eta", "eta_err", "N1", "N1_err", "N2", "N2_err", "wall_s", "status"]


# The model conventions a run may differ in (docs/theory.md): a run's model is "face value" when
# each of these scene keys has its default (the paper's equations read at face value, with
# the default discretisation), else the list of the keys that differ.
MODEL_KEYS = (("membrane", "bending_force"), ("membrane", "spontaneous_curvature"),
              ("membrane", "spontaneous_curvature_laplacian"), ("membrane", "mean_curvature_convention"),
              ("flow", "formulation"),
              ("flow", "single_layer_rule"), ("capsule", "mesh_mapping"), ("capsule", "mesh_axis_through"))
FACE_VALUE = "face value"


def model_label(scene) -> str:
    """The model of a run's resolved scene: "face value" or "key=value; ..." of the
    convention keys that differ from the scene defaults (a key this version lacks is skipped)."""
    from capsule_fem.model.scene import Scene

    default = Scene()
    diff = []
    for sec, key in MODEL_KEYS:
        if not hasattr(getattr(default, sec), key):
            continue
        v, d = getattr(getattr(scene, sec), key), getattr(getattr(default, sec), key)
        if v != d:
            diff.append(f"{sec}.{key}={v}")
    return "; ".join(diff) or FACE_VALUE


def agreement_counts(rows, sets=None) -> dict:
    """model -> (cases on the paper's mode, cases judged): the 162-node cases only (the
    paper's resolution), of ``sets`` or, by default, of every set but D (the paper's table,
    without the AR 3 snapshot cases), as in the report's summary."""
    out = {}
    for r in rows:
        in_sets = r.get("set") != "D" if sets is None else r.get("set") in sets
        if str(r.get("mesh_level")) != "2" or r.get("agrees") not in ("yes", "no") or not in_sets:
            continue
        yes, n = out.get(r.get("model") or FACE_VALUE, (0, 0))
        out[r.get("model") or FACE_VALUE] = (yes + (r["agrees"] == "yes"), n + 1)
    return out


def read_table(path: Path) -> list[dict]:
    """The rows of an earlier reproduction_table.csv (a file without a ``model`` column
    holds face-value rows: it predates the model variants)."""
    if not path.is_file():
        return []
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    for r in rows:
        r["model"] = r.get("model") or FACE_VALUE
        r["mesh_level"] = int(r["mesh_level"])
        for k in ("capillary_number", "alpha_deg", "theta_bar_eq", "theta_bar_eq_err", "t_end", "t_settled",
                  "period", "eta", "eta_err", "N1", "N1_err", "N2", "N2_err", "wall_s"):
            r[k] = float(r[k]) if r.get(k) not in (None, "") else float("nan")
    return rows


def paper_expectation(set_name: str, ca: float, alpha: float):
    exp = PAPER.get((set_name, round(ca, 3)))
    if exp is None:
        return "", ""
    return exp.get(int(round(alpha)), exp["all"])


def _mode_agrees(expected: str, mode: str, theta: float) -> str:
    """'yes' / 'no' / '' (not judged): does our orbit mode match the paper's (either of
    an 'a/b' pair)?  The angle itself is compared in the text, case by case."""
    if not mode or not expected or theta != theta:
        return ""
    return "yes" if any(m in mode for m in expected.split("/")) else "no"


def case_wall_s(run_dir: Path) -> float:
    """Wall seconds a case has cost so far (nan if nothing says).

    The largest of the run's own counter (time-stepping wall time summed over every
    segment, carried across resumes by the checkpoint; read from ``summary.json``, written
    at a segment's end, and from ``checkpoint.npz``, written during it) and the sum of the
    segments in ``run_set_log.json``.  Each alone can fall short: a segment killed before it
    ends (a logout, a shut-down machine) never reaches the log nor the summary (its time up to the last
    checkpoint is in the checkpoint), and a run continued by hand is only in the counter."""
    from capsule_fem.rundir.checkpoint import load_checkpoint

    counters = (
        lambda: json.loads((run_dir / "summary.json").read_text())["wall_s"],
        lambda: load_checkpoint(run_dir / "checkpoint.npz")["wall_s"],
        lambda: sum(float(s["wall_s"]) for s in json.loads((run_dir / "run_set_log.json").read_text())["segments"]),
    )
    walls = []
    for read in counters:
        try:
            walls.append(float(read()))
        except (OSError, ValueError, KeyError, TypeError):  # absent or unreadable: that source says nothing
            pass
    return max(walls) if walls else float("nan")


def case_row(run_dir: Path) -> dict | None:
    from capsule_fem.model.scene import load_scene

    a_path = run_dir / "analysis.json"
    if not a_path.is_file() or not (run_dir / "scene.toml").is_file():
        return None
    a = json.loads(a_path.read_text())
    sc = load_scene(run_dir / "scene.toml")
    name = run_dir.name
    set_name = "U" if name.startswith("U_") else name.split("_")[0]
    ca, alpha = sc.flow.capillary_number, sc.capsule.orientation_deg[1]
    exp_theta, exp_mode = paper_expectation("C" if set_name == "U" else set_name, ca, alpha)
    wall = case_wall_s(run_dir)
    theta = a.get("theta_bar_eq")
    theta = float("nan") if theta is None else float(theta)
    return {"model": model_label(sc), "case": name, "set": set_name, "mesh_level": sc.capsule.mesh_level, "capillary_number": ca,
            "alpha_deg": alpha, "paper_theta_bar_eq": exp_theta, "paper_mode": exp_mode,
            "theta_bar_eq": theta, "theta_bar_eq_err": a.get("theta_bar_eq_uncertainty"),
            "mode": a.get("mode") or "", "agrees": _mode_agrees(exp_mode, a.get("mode") or "", theta),
            "t_end": a.get("t_to"), "t_settled": a.get("t_settled"), "period": a.get("period"),
            "eta": a.get("intrinsic_viscosity"), "eta_err": a.get("intrinsic_viscosity_stderr"),
            "N1": a.get("N1"), "N1_err": a.get("N1_stderr"), "N2": a.get("N2"), "N2_err": a.get("N2_stderr"),
            "wall_s": wall, "status": "settled" if a.get("settled") else "not settled"}


def _f(v, fmt):
    if v is None or v == "" or (isinstance(v, float) and v != v):
        return "–"
    return format(v, fmt) if isinstance(v, (int, float)) else str(v)


def markdown(rows) -> str:
    head = ("| case | L | Ca | α | paper θ̄_eq | paper mode | θ̄_eq (deg) | mode | agrees | settled by t | "
            "t run | period | [η] | N1 | N2 | wall s |")
    out = [head, "|" + "---|" * (head.count("|") - 1)]
    for r in rows:
        th = _f(r["theta_bar_eq"], ".1f")
        if th != "–" and r["theta_bar_eq_err"] is not None:
            th += f" ± {_f(r['theta_bar_eq_err'], '.1f')}"
        out.append("| " + " | ".join([
            r["case"], str(r["mesh_level"]), _f(r["capillary_number"], "g"), _f(r["alpha_deg"], "g"),
            r["paper_theta_bar_eq"], r["paper_mode"], th, r["mode"] or r["status"], r["agrees"] or "–",
            _f(r["t_settled"], ".0f") if r["status"] == "settled" else "not settled",
            _f(r["t_end"], ".0f"), _f(r["period"], ".2f"), _f(r["eta"], ".3f"), _f(r["N1"], ".3f"),
            _f(r["N2"], ".3f"), _f(r["wall_s"], ".0f")]) + " |")
    return "\n".join(out) + "\n"


def pictures(root: Path, rows, images: Path) -> list[Path]:
    from capsule_fem.pictures.plots import load_run, plot_bifurcation, plot_theta_bar

    made = []
    groups = {}
    for r in rows:
        if r["set"] in ("A", "B", "C"):
            groups.setdefault((r["set"], r["mesh_level"], r["capillary_number"]), []).append(r)
    for (s, lev, ca), rs in sorted(groups.items()):
        runs = [load_run(root / r["case"]) for r in sorted(rs, key=lambda r: r["alpha_deg"])]
        tag = f"repro_{s}_Ca{ca:g}" + ("" if lev == 2 else f"_L{lev}")
        made.append(plot_theta_bar(runs, images / f"{tag}.png"))
    c_rows = [{"capillary_number": r["capillary_number"], "theta_bar_eq": r["theta_bar_eq"],
               "theta_bar_err": r["theta_bar_eq_err"] or 0.0, "alpha_deg": r["alpha_deg"], "series": "λ = 5"}
              for r in rows if r["set"] == "C" and r["mesh_level"] == 2 and r["theta_bar_eq"] == r["theta_bar_eq"]]
    if c_rows:
        made.append(plot_bifurcation(c_rows, images / "repro_C_bifurcation.png",
                                     title="AR 2, κB 0.2, λ 5 (162 nodes)"))
    u = sorted(root / r["case"] for r in rows if r["set"] == "U")   # the source sorts before its restart
    if u:
        runs, t_shift = [], 0.0
        for d in u:
            run = load_run(d)
            # the restart is a new run from the source's final state: its t starts at 0
            run["t"] = run["t"] + t_shift
            t_shift = float(run["t"][-1])
            run["label"] = f"Ca = {run.get('capillary_number', float('nan')):g}"
            runs.append(run)
        made.append(plot_theta_bar(runs, images / "repro_uniqueness.png",
                                   title="α = 60°: settled at Ca 0.9, then continued at Ca 1.0"))
    return made


TABLE_MARKS = ("<!-- table: examples/paper/report.py -->", "<!-- end table -->")
PICTURE_MARKS = ("<!-- pictures -->", "<!-- end pictures -->")


def update_doc(doc: Path, table_md: str, images, image_dir: str = "images") -> None:
    """Replace what lies between the table and the picture markers of ``doc`` (see
    docs/reports/reproduction.md) by the new table and one image link per repro_*.png;
    ``image_dir`` is the images' folder as a link from ``doc`` (``../images`` there)."""
    text = doc.read_text()
    pics = "\n".join(f"![{p.stem[len('repro_'):]}]({image_dir}/{p.name})" for p in sorted(images))
    for (start, end), body in ((TABLE_MARKS, table_md.rstrip()), (PICTURE_MARKS, pics)):
        i = text.index(start) + len(start)
        j = text.index(end, i)
        text = text[:i] + "\n" + body + "\n" + text[j:]
    doc.write_text(text)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--runs-root", default=["runs/paper"], nargs="+",
                   help="one or more folders of run directories (one per model, e.g. runs/paper and a "
                        "variant's); rows of the table already in OUT/data whose (model, case) is not "
                        "among them are kept")
    p.add_argument("--out", default="docs")
    p.add_argument("--no-pictures", action="store_true")
    p.add_argument("--update-doc", default=None, metavar="MD",
                   help="also put the table and the picture links into MD between its markers "
                        "(docs/reports/reproduction.md)")
    o = p.parse_args(argv)
    roots, out = [Path(r) for r in o.runs_root], Path(o.out)
    rows = [r for root in roots if root.is_dir() for d in sorted(root.iterdir())
            if d.is_dir() and (r := case_row(d))]
    if not rows:
        print(f"report: no analysed runs under {', '.join(map(str, roots))}", file=sys.stderr)
        return 1
    fresh = {(r["model"], r["case"]) for r in rows}
    rows += [r for r in read_table(out / "data" / "reproduction_table.csv") if (r["model"], r["case"]) not in fresh]
    root = roots[0]
    order = {"A": 0, "B": 1, "C": 2, "U": 3, "D": 4}
    rows.sort(key=lambda r: (r["model"] != FACE_VALUE, r["model"], order.get(r["set"], 9), r["mesh_level"], r["capillary_number"], r["alpha_deg"],
                             r["case"]))
    (out / "data").mkdir(parents=True, exist_ok=True)
    with open(out / "data" / "reproduction_table.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=COLUMNS)
        w.writeheader()
        for r in rows:
            w.writerow({k: ("" if (isinstance(r[k], float) and r[k] != r[k]) or r[k] is None else r[k])
                        for k in COLUMNS})
    for model, (yes, n) in agreement_counts(rows).items():
        print(f"agreement ({model}): {yes} of {n} judged 162-node cases on the paper's mode")
    for model, (yes, n) in agreement_counts(rows, sets=("D",)).items():
        print(f"agreement ({model}), AR 3 snapshot cases: {yes} of {n} on the paper's mode")
    md = markdown([r for r in rows if r["model"] == FACE_VALUE])
    others = sorted({r["model"] for r in rows} - {FACE_VALUE})
    if others:   # one table per other model, for the report's model section
        (out / "data" / "reproduction_table_models.md").write_text("".join(
            f"Model: {m}\n\n" + markdown([r for r in rows if r["model"] == m]) + "\n" for m in others))
    (out / "data" / "reproduction_table.md").write_text(md)
    print(md)
    if not o.no_pictures:
        in_root = [r for r in rows if (root / r["case"]).is_dir() and (r["model"], r["case"]) in fresh]
        for path in pictures(root, in_root, out / "images"):
            print("wrote", path)
    if o.update_doc:
        doc = Path(o.update_doc)
        image_dir = Path(os.path.relpath((out / "images").resolve(), doc.resolve().parent)).as_posix()
        update_doc(doc, md, (out / "images").glob("repro_*.png"), image_dir)
        print("updated", o.update_doc)
    return 0


if __name__ == "__main__":
    sys.exit(main())
