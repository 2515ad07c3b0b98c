#!/usr/bin/env python3
"""Run a set of the paper's cases until theta_bar settles, and collect the table.

    python examples/paper/run_set.py SET [SET ...] [--runs-root runs/paper] [--csv PATH]
        [--chunk 100] [--t-min 200] [--t-max 1000] [--jobs 1] [--set KEY=VALUE ...]
        [--analyze-only] [--dry-run]

SET is one of
    A    AR 2, kB 0.02, lambda 1, Ca in {0.08, 0.2, 0.7, 1.5}, alpha in {5, 85}   (8 runs)
    B    AR 2, kB 0.2,  lambda 1, Ca in {0.2, 1.5},  alpha in {5, 85}             (4 runs)
    C    AR 2, kB 0.2,  lambda 5, Ca in {0.2, 0.65, 0.8, 1.0, 2.0}, alpha in {5, 30, 60, 85} (20 runs)
    D    AR 3, kB 0.2,  lambda 6, Ca in {0.6, 1.4, 2.0}, alpha 75: the snapshot cases  (3 runs)
    L3   the starred cases (Ca 0.08 of A, Ca 0.65 of C) at mesh level 3 (642 nodes)   (6 runs)
    U    the uniqueness test: Ca 0.9, alpha 60 (lambda 5, kB 0.2) until settled, then
         continued at Ca = 1.0 from its final state (``capsule-fem run ... --set
         flow.capillary_number=1.0 --initial-state-from RUN_DIR``: a new run whose t
         starts at 0; ``--resume`` refuses a changed Ca) until settled again
    all  everything above
or a glob over the scene names in this folder (e.g. 'C_*Ca0.65*').

Each case runs with ``capsule-fem run`` (a subprocess) in RUNS_ROOT/NAME, first to
``--t-min``, then resumed (``--resume --set time.t_end=...``, checkpoints every 10 time
units) in chunks of ``--chunk`` until :func:`capsule_fem.post.analyze.analyze_run` says
theta_bar has settled or ``--t-max`` is reached.  Interrupted (Ctrl-C, a logout, a shut-down
machine), the script can simply be started again: it resumes every case from its last
checkpoint.  Each case's wall time is accumulated in RUNS_ROOT/NAME/run_set_log.json.
The table (one row per case: theta_bar_eq, mode, period, [eta], N1, N2 with errors,
when it settled, wall time) goes to ``--csv`` (default RUNS_ROOT/table.csv); the rows of the
cases run are merged into an existing table by case name, the others are kept.
"""
from __future__ import annotations

import argparse
import csv
import fnmatch
import json
import os
import shutil
import subprocess
import sys
import time
import tomllib
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from report import case_wall_s  # noqa: E402  (one rule for a case's cost: log or the run's own counter)
SETS = ("A", "B", "C", "D", "L3", "U", "all")
RESTART_CA = 1.0
COLUMNS = ["case", "set", "mesh_level", "bending_modulus", "viscosity_ratio", "capillary_number", "alpha_deg",
           "status", "t_end", "settled", "t_settled", "theta_bar_eq", "theta_bar_eq_err", "theta_bar_last",
           "mode", "motion", "period", "period_source", "eta", "eta_err", "N1", "N1_err", "N2", "N2_err",
           "wall_s", "note"]


# ----------------------------------------------------------------------------- cases
def discover(folder: Path = HERE) -> dict:
    """{name: scene path} of the scene files in ``folder``."""
    return {p.stem: p for p in sorted(folder.glob("*.toml")) if not p.stem.startswith("sweep_")}  # sweep files are not scenes


def select(tokens, cases: dict) -> list[str]:
    """Case names for the SET tokens (see the module docstring), in a stable order."""
    chosen = []
    for tok in tokens:
        if tok == "all":
            names = list(cases)
        elif tok == "L3":
            names = [n for n in cases if n.endswith("_L3")]
        elif tok in ("A", "B", "C", "D", "U"):
            names = [n for n in cases if n.startswith(tok + "_") and not n.endswith("_L3")]
        else:
            names = fnmatch.filter(cases, tok)
            if not names:
                raise SystemExit(f"run_set: no scene matches {tok!r} (sets: {', '.join(SETS)})")
        chosen += [n for n in names if n not in chosen]
    return chosen


def scene_parameters(path: Path) -> dict:
    d = tomllib.loads(path.read_text())
    return {"mesh_level": d["capsule"]["mesh_level"], "bending_modulus": d["membrane"]["bending_modulus"],
            "viscosity_ratio": d["flow"]["viscosity_ratio"], "capillary_number": d["flow"]["capillary_number"],
            "alpha_deg": d["capsule"]["orientation_deg"][1]}


def capsule_fem_command() -> list[str]:
    exe = Path(sys.executable).with_name("capsule-fem")
    if exe.is_file():
        return [str(exe)]
    found = shutil.which("capsule-fem")
    return [found] if found else [sys.executable, "-m", "capsule_fem"]


# ----------------------------------------------------------------------------- running
class Case:
    def __init__(self, name, scene: Path, out: Path, opts, extra_set=(), restart_from: Path | None = None):
        self.name, self.scene, self.out, self.opts = name, scene, out, opts
        self.extra_set = list(extra_set)
        self.restart_from = restart_from
        self.log_path = out / "run_set_log.json"

    # persistent log of segments (wall time across interrupted invocations)
    def log(self) -> dict:
        try:
            return json.loads(self.log_path.read_text())
        except (OSError, ValueError):
            return {"segments": []}

    def _append_log(self, seg):
        from capsule_fem.rundir.atomic import write_json_atomic
        lg = self.log()
        lg["segments"].append(seg)
        write_json_atomic(self.log_path, lg)

    def reached(self) -> float:
        """Simulated time of the last checkpoint (0 if none)."""
        ck = self.out / "checkpoint.npz"
        if not ck.is_file():
            return 0.0
        from capsule_fem.rundir.checkpoint import CheckpointError, load_checkpoint
        try:
            return float(load_checkpoint(ck)["t"])
        except (CheckpointError, OSError, KeyError, ValueError):
            return 0.0

    def command(self, t_end: float, resume: bool) -> list[str]:
        cmd = capsule_fem_command() + ["run", str(self.scene), "--out", str(self.out), "--quiet",
                                       "--set", f"time.t_end={t_end:g}"]
        for s in self.extra_set:
            cmd += ["--set", s]
        if resume:
            cmd.append("--resume")
        else:
            if self.restart_from is not None:
                # the uniqueness test: a new run (t from 0, this Ca) from the settled state
                cmd += ["--initial-state-from", str(self.restart_from)]
            if self.out.exists():
                cmd.append("--force")
        return cmd

    def analyze(self):
        from capsule_fem.post.analyze import AnalyzeError, analyze_run
        from capsule_fem.rundir.atomic import write_json_atomic
        try:
            a = analyze_run(self.out, window=50.0)
        except AnalyzeError as exc:
            return None, str(exc)
        write_json_atomic(self.out / "analysis.json", a)
        return a, ""

    def run(self) -> dict:
        o = self.opts
        status, note = "running", ""
        if self.restart_from is not None and not (self.restart_from / "checkpoint.npz").is_file():
            return row(self, None, "no source run", f"{self.restart_from} has no checkpoint")
        a = self.analyze()[0] if (self.out / "diagnostics.h5").is_file() else None
        while True:
            t_now = self.reached()
            if a is not None and a["settled"] and t_now >= o.t_min - 1e-9:
                status = "settled"
                break
            if t_now >= o.t_max - 1e-9:
                status = "not settled by t_max"
                break
            if o.analyze_only:
                status = "analysed only"
                break
            resume = t_now > 0
            target = min(o.t_max, max(o.t_min, t_now + o.chunk) if t_now > 0 else o.t_min)
            cmd = self.command(target, resume)
            if o.dry_run:
                print(" ".join(cmd))
                status = "dry run"
                break
            t0 = time.perf_counter()
            proc = subprocess.run(cmd, capture_output=True, text=True, env=o.child_env)
            wall = time.perf_counter() - t0
            self._append_log({"from": t_now, "to": target, "wall_s": wall, "rc": proc.returncode,
                              "command": cmd, "stderr_tail": proc.stderr[-2000:]})
            if proc.returncode == 130:
                raise KeyboardInterrupt
            if proc.returncode != 0:
                status = {2: "bad input", 3: "unstable"}.get(proc.returncode, f"failed (rc {proc.returncode})")
                note = (proc.stderr.strip().splitlines() or [""])[-1][:300]
                break
            if self.reached() <= t_now:
                status, note = "no progress", f"the run did not get past t = {t_now:g}"
                break
            a, err = self.analyze()
            if a is None:
                status, note = "analysis failed", err
                break
        if a is None and (self.out / "diagnostics.h5").is_file():
            a = self.analyze()[0]
        return row(self, a, status, note)


def row(case: Case, a, status: str, note: str) -> dict:
    p = scene_parameters(case.scene)
    for s in case.extra_set:
        if s.startswith("flow.capillary_number="):
            p["capillary_number"] = float(s.split("=", 1)[1])
    r = {"case": case.out.name, "set": case.name.split("_")[0], **p, "status": status, "note": note,
         "wall_s": round(case_wall_s(case.out), 1)}
    if a:
        r.update({"t_end": a["t_to"], "settled": a["settled"], "t_settled": a["t_settled"],
                  "theta_bar_eq": a["theta_bar_eq"], "theta_bar_eq_err": a["theta_bar_eq_uncertainty"],
                  "theta_bar_last": a["theta_bar_last"], "mode": a["mode"], "motion": a["motion"],
                  "period": a["period"], "period_source": a["period_source"],
                  "eta": a["intrinsic_viscosity"], "eta_err": a["intrinsic_viscosity_stderr"],
                  "N1": a["N1"], "N1_err": a["N1_stderr"], "N2": a["N2"], "N2_err": a["N2_stderr"]})
    return r


def build_cases(names, cases, opts) -> list[list[Case]]:
    """Chains of cases (a chain runs in order: the uniqueness test's restart after its source)."""
    root = Path(opts.runs_root)
    chains = []
    for n in names:
        base = Case(n, cases[n], root / n, opts, extra_set=opts.set)
        chain = [base]
        if n.startswith("U_"):
            chain.append(Case(n, cases[n], root / f"{n}_restart_Ca{RESTART_CA:g}", opts,
                              extra_set=[*opts.set, f"flow.capillary_number={RESTART_CA:g}"],
                              restart_from=root / n))
        chains.append(chain)
    return chains


def run_chain(chain):
    rows = []
    for c in chain:
        r = c.run()
        rows.append(r)
        print(f"{r['case']}: {r['status']}, mode {r.get('mode')}, theta_bar_eq {r.get('theta_bar_eq')}, "
              f"t {r.get('t_end')}, wall {r['wall_s']} s", flush=True)
        if r["status"] not in ("settled", "analysed only", "dry run", "not settled by t_max"):
            break
    return rows


def _cell(v):
    if v is None or (isinstance(v, float) and v != v):   # None, NaN -> empty
        return ""
    return v


def merge_rows(rows, path: Path):
    """The rows of an existing table at ``path`` with ``rows`` put in by case name (new rows
    replace old ones of the same case; cases not run this time keep their old row)."""
    old = []
    if path.is_file():
        with open(path, newline="") as fh:
            old = list(csv.DictReader(fh))
    new = {r["case"]: r for r in rows}
    merged = [new.pop(r["case"], r) for r in old]
    return merged + [r for r in rows if r["case"] in new]


def write_csv(rows, path: Path):
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    with open(tmp, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=COLUMNS, extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow({k: _cell(r.get(k)) for k in COLUMNS})
    os.replace(tmp, path)


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__)
    p.add_argument("sets", nargs="+", metavar="SET", help=f"{', '.join(SETS)} or a glob over scene names")
    p.add_argument("--runs-root", default="runs/paper", help="where the run directories go (default runs/paper)")
    p.add_argument("--csv", default=None, help="table path (default RUNS_ROOT/table.csv)")
    p.add_argument("--chunk", type=float, default=100.0, help="resume in chunks of this simulated time (default 100)")
    p.add_argument("--t-min", dest="t_min", type=float, default=200.0,
                   help="first chunk; a plateau needs window 50 + span 100 (default 200)")
    p.add_argument("--t-max", dest="t_max", type=float, default=1000.0,
                   help="stop a case here even if not settled (default 1000, the paper's horizon)")
    p.add_argument("--jobs", type=int, default=1, help="cases run at once (default 1; the machine has 2 cores)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="a scene key for every case (repeatable), e.g. a model variant (docs/theory.md): "
                        "--set membrane.mean_curvature_convention=sum with its own --runs-root")
    p.add_argument("--analyze-only", action="store_true", help="no runs: analyse what exists and write the table")
    p.add_argument("--dry-run", action="store_true", help="print the first command of each case and stop")
    return p.parse_args(argv)


def main(argv=None) -> int:
    opts = parse_args(argv)
    # Cases running side by side get one Numba thread each unless the caller chose: two
    # 2-thread kernels on 2 cores oversubscribe them and run many times slower.
    opts.child_env = dict(os.environ)
    if opts.jobs > 1:
        for var in ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
            opts.child_env.setdefault(var, "1")
    cases = discover()
    names = select(opts.sets, cases)
    chains = build_cases(names, cases, opts)
    rows = []
    try:
        if opts.jobs > 1 and not opts.dry_run:
            with ThreadPoolExecutor(max_workers=opts.jobs) as ex:
                for rs in ex.map(run_chain, chains):
                    rows += rs
        else:
            for ch in chains:
                rows += run_chain(ch)
    except KeyboardInterrupt:
        print("run_set: interrupted; start it again to resume from the checkpoints", file=sys.stderr)
        return 130
    finally:
        if rows and not opts.dry_run:
            dest = Path(opts.csv) if opts.csv else Path(opts.runs_root) / "table.csv"
            table = merge_rows(rows, dest)
            write_csv(table, dest)
            print(f"wrote {dest} ({len(rows)} rows updated, {len(table)} in all)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
