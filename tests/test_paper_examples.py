"""examples/paper/: one valid scene per case of the paper's Section III (Zhang & Graham 2020;
docs/reports/reproduction.md), and run_set.py's selection. No simulation runs here (the cases
take hours); the scenes are validated by the scene loader and checked against the case list
below."""
import itertools
import json

import numpy as np
import pytest

from capsule_fem.model.scene import load_scene

from helpers.examples import PAPER, load_example_module

ROOT = PAPER.parent.parent
from helpers.synthetic_run import make_run


def _run_set():
    return load_example_module(PAPER / "run_set.py")


# the paper's Section III cases: (kB, lambda, Ca values, alpha values); starred cases at level 3 too
CASES = [(0.02, 1.0, (0.08, 0.2, 0.7, 1.5), (5, 85)),
         (0.2, 1.0, (0.2, 1.5), (5, 85)),
         (0.2, 5.0, (0.2, 0.65, 0.8, 1.0, 2.0), (5, 30, 60, 85))]
STARRED = {(0.02, 1.0, 0.08), (0.2, 5.0, 0.65)}


def _key(sc):
    return (sc.membrane.bending_modulus, sc.flow.viscosity_ratio, sc.flow.capillary_number,
            sc.capsule.orientation_deg[1])


def test_every_case_has_a_valid_scene_at_the_paper_resolution():
    # sweep_*.toml beside the scenes are sweep files (docs/guide/sweeps.md), not scenes
    scenes = {p.stem: load_scene(p) for p in sorted(PAPER.glob("*.toml")) if not p.stem.startswith("sweep_")}
    level2 = {_key(s) for n, s in scenes.items() if s.capsule.mesh_level == 2 and n[:2] not in ("U_", "D_")}
    level3 = {_key(s) for s in scenes.values() if s.capsule.mesh_level == 3}
    want = {(kb, lam, ca, float(al)) for kb, lam, cas, als in CASES for ca, al in itertools.product(cas, als)}
    assert level2 == want
    assert level3 == {k for k in want if k[:3] in STARRED}
    for n, s in scenes.items():
        # the paper's numerics (Section II): AR 2 prolate (AR 3 for its lambda = 6 snapshot
        # cases, set D), Skalak C = 10, dt = 0.02 Ca l_min, [phi0, theta0] = [90, alpha]; c0
        # from the rest shape
        ar = 3.0 if n.startswith("D_") else 2.0
        assert (s.capsule.shape, s.capsule.aspect_ratio, s.membrane.law, s.membrane.skalak_C) == \
            ("prolate", ar, "skalak", 10.0), n
        assert s.time.dt_factor == 0.02 and s.capsule.orientation_deg[0] == 90.0, n
        assert s.membrane.spontaneous_curvature == "rest", n
        assert (s.capsule.mesh_level == 3) == n.endswith("_L3"), n
        assert s.output.dir == f"runs/paper/{n}", n
    u = [s for n, s in scenes.items() if n.startswith("U_")]
    assert len(u) == 1 and _key(u[0]) == (0.2, 5.0, 0.9, 60.0)
    # the snapshot cases: Ca 0.6 (tumbling), 1.4 (precessing), 2.0 (rolling), lambda 6, alpha 75
    d = {_key(s) for n, s in scenes.items() if n.startswith("D_")}
    assert d == {(0.2, 6.0, ca, 75.0) for ca in (0.6, 1.4, 2.0)}


def test_run_set_selection_and_dry_run(tmp_path, capsys):
    rs = _run_set()
    cases = rs.discover(PAPER)
    assert len(rs.select(["A"], cases)) == 8 and len(rs.select(["B"], cases)) == 4
    assert len(rs.select(["C"], cases)) == 20 and len(rs.select(["L3"], cases)) == 6
    assert len(rs.select(["D"], cases)) == 3
    assert len(rs.select(["all"], cases)) == len(cases) == 42
    assert rs.select(["C_*Ca0.65_alpha30*"], cases) == ["C_kb0.2_lam5_Ca0.65_alpha30",
                                                         "C_kb0.2_lam5_Ca0.65_alpha30_L3"]
    with pytest.raises(SystemExit):
        rs.select(["nothing-like-this"], cases)
    assert rs.main(["U", "--dry-run", "--runs-root", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert " run " in out and "--set time.t_end=200" in out and "U_kb0.2_lam5_Ca0.9_alpha60" in out
    assert not any(tmp_path.iterdir())           # a dry run writes nothing


def test_run_set_table_merges_by_case(tmp_path):
    # running a subset must not drop the other cases' rows from the collected table
    rs = _run_set()
    path = tmp_path / "table.csv"
    rs.write_csv([{"case": "a", "mode": "rolling"}, {"case": "b", "mode": "unsettled"}], path)
    merged = rs.merge_rows([{"case": "b", "mode": "tumbling"}, {"case": "c", "mode": "swinging"}], path)
    assert [(r["case"], r["mode"]) for r in merged] == [("a", "rolling"), ("b", "tumbling"), ("c", "swinging")]
    assert rs.merge_rows([{"case": "z", "mode": "x"}], tmp_path / "none.csv") == [{"case": "z", "mode": "x"}]


def test_compare_levels_windowed_theta_bar(tmp_path):
    # theta(t) = t on a 0.05 grid: the mean over (T - 50, T] is T - 24.975 (arithmetic
    # series, exact in float64 to ~1e-12); fine - coarse of theta = t + 1 vs t is +1
    cl = load_example_module(PAPER / "compare_levels.py")
    grid = np.round(np.arange(0, 120.0001, 0.05), 10)
    coarse = make_run(tmp_path / "coarse", times=(0.0,), diag_times=grid, theta=lambda t: t)
    fine = make_run(tmp_path / "fine", times=(0.0,), diag_times=grid[grid <= 100.0 + 1e-9],
                    theta=lambda t: t + 1.0)
    t = grid
    tb = cl.theta_bar_at(t, t.copy(), [50.0, 100.0, 150.0], 50.0)
    assert abs(tb[0] - 25.025) < 1e-9 and abs(tb[1] - 75.025) < 1e-9 and np.isnan(tb[2])
    text = cl.table(coarse, fine, 50.0, 50.0)
    rows = [r.strip("|").split("|") for r in text.splitlines() if r.startswith("| ") and r[2].isdigit()]
    assert [float(r[0]) for r in rows] == [50.0, 100.0]        # up to the shorter run's end
    for r, want in zip(rows, (25.025, 75.025)):
        assert abs(float(r[1]) - want) < 0.006 and abs(float(r[2]) - (want + 1)) < 0.006
        assert r[3].strip() == "+1.00"


def test_report_update_doc_replaces_only_between_markers(tmp_path):
    rp = load_example_module(PAPER / "report.py")
    doc = tmp_path / "doc.md"
    doc.write_text("intro\n<!-- table: examples/paper/report.py -->\nOLD\n<!-- end table -->\nmiddle\n"
                   "<!-- pictures -->\n![x](images/x.png)\n<!-- end pictures -->\nend\n")
    imgs = [tmp_path / "repro_B_Ca0.2.png", tmp_path / "repro_A_Ca1.5.png"]
    rp.update_doc(doc, "| new | table |\n", imgs)
    assert doc.read_text() == ("intro\n<!-- table: examples/paper/report.py -->\n| new | table |\n"
                               "<!-- end table -->\nmiddle\n<!-- pictures -->\n"
                               "![A_Ca1.5](images/repro_A_Ca1.5.png)\n![B_Ca0.2](images/repro_B_Ca0.2.png)\n"
                               "<!-- end pictures -->\nend\n")


def test_report_case_wall_takes_the_largest_of_log_and_run_counters(tmp_path):
    # Bookkeeping, exact: a segment killed before it ends is missing from run_set's log
    # but counted by the run itself (summary.json wall_s, cumulative over resumes), and a
    # run continued by hand is only in the counter, and a segment killed after a checkpoint
    # has its newest counter only in checkpoint.npz; the report must not under-state the cost.
    rp = load_example_module(PAPER / "report.py")
    run = tmp_path / "case"
    run.mkdir()
    assert rp.case_wall_s(run) != rp.case_wall_s(run)          # nothing recorded: nan
    (run / "run_set_log.json").write_text(json.dumps({"segments": [{"wall_s": 4.0}, {"wall_s": 6.0}]}))
    assert rp.case_wall_s(run) == 10.0
    (run / "summary.json").write_text(json.dumps({"wall_s": 25.0}))
    assert rp.case_wall_s(run) == 25.0
    (run / "summary.json").write_text(json.dumps({"wall_s": 3.0}))
    assert rp.case_wall_s(run) == 10.0
    # a segment killed after its last checkpoint: only checkpoint.npz has the newer counter
    from capsule_fem.rundir.checkpoint import save_checkpoint
    save_checkpoint(run / "checkpoint.npz", state=np.zeros(3), t=1.0, dt=0.1, step=10, scene_toml="",
                    wall_s=40.0)
    assert rp.case_wall_s(run) == 40.0


def test_report_model_column_names_the_conventions_that_differ(tmp_path):
    # Bookkeeping, exact: a run's model is "face value" when every
    # convention key has its default, else the keys that differ; the agreement count is per
    # model over the judged 162-node rows; an old table without the column reads as face value.
    rp = load_example_module(PAPER / "report.py")
    from capsule_fem.model.scene import Scene
    assert rp.model_label(Scene()) == rp.FACE_VALUE
    sc = Scene.model_validate({"membrane": {"bending_force": "variational", "spontaneous_curvature": 0.0}})
    assert rp.model_label(sc) == "membrane.bending_force=variational; membrane.spontaneous_curvature=0.0"
    rows = [{"model": "face value", "mesh_level": 2, "agrees": "yes"},
            {"model": "face value", "mesh_level": 2, "agrees": "no"},
            {"model": "face value", "mesh_level": 3, "agrees": "yes"},      # 642 nodes: not counted
            {"model": "face value", "mesh_level": 2, "agrees": ""},         # not settled: not judged
            {"model": "m2", "mesh_level": 2, "agrees": "yes"}]
    assert rp.agreement_counts(rows) == {"face value": (1, 2), "m2": (1, 1)}
    old = tmp_path / "t.csv"
    old.write_text("case,mesh_level,agrees,capillary_number\nA_x,2,yes,0.2\n")
    (row,) = rp.read_table(old)
    assert row["model"] == rp.FACE_VALUE and row["mesh_level"] == 2 and row["capillary_number"] == 0.2


def test_reproduction_table_agreement_count_is_the_reports():
    # The published table (docs/data/reproduction_table.csv) against the report's summary
    # sentence, "17 of the 32 settled cases reach the paper's orbit mode" (162 nodes).
    rp = load_example_module(PAPER / "report.py")
    rows = rp.read_table(ROOT / "docs" / "data" / "reproduction_table.csv")
    assert rp.agreement_counts(rows)[rp.FACE_VALUE] == (17, 32)


def test_hypotheses_plan_is_one_valid_run_per_variant_and_case(tmp_path):
    # Bookkeeping, exact: every variant's keys are scene keys with valid values (the plan
    # validates each run as a scene), every (variant, case) is its own run except where two
    # variants are the same physics, and a variant's changed key reaches the run's scene.
    hy = load_example_module(PAPER / "hypotheses.py")
    sweep, ids = hy.plan(list(hy.VARIANTS), 300.0, tmp_path)
    assert set(ids) == {(v, c) for v, var in hy.VARIANTS.items() for c in var.cases}
    assert len(set(ids.values())) == len(ids)
    r = sweep.runs[ids[("kB x4", "B Ca0.2 a85")]].scene
    assert r["membrane"]["bending_modulus"] == 0.8 and r["time"]["dt_factor"] == 0.08
    r = sweep.runs[ids[("single-layer-density", "C Ca2 a85")]].scene
    assert r["flow"]["formulation"] == "single-layer-density" and r["flow"]["viscosity_ratio"] == 5.0
    doc = tmp_path / "r.md"
    doc.write_text(f"a\n{hy.MARKER}\nold\n<!-- end table -->\nb\n")
    hy.update_doc(doc, "| new |\n")
    assert doc.read_text() == f"a\n{hy.MARKER}\n| new |\n<!-- end table -->\nb\n"
