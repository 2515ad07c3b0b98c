"""Plots (capsule_fem.pictures.plots): files written and non-empty; the run table; the
bifurcation-diagram content (branches, alpha_c intervals, unstable solutions) for the
paper's Fig. 7a scenario."""
import math

import imageio.v3 as iio
import numpy as np
import pytest

from capsule_fem.pictures import plots

from helpers.synthetic_run import make_run

DIAG_T = np.round(np.arange(0.0, 100.0 + 1e-9, 0.1), 10)


def assert_picture(path, min_bytes=5000):
    # a figure with axes, ticks and curves is tens of kB as PNG; a blank canvas of the same
    # size compresses to ~2 kB.  A blank image also has zero pixel variance; axes, labels and
    # lines on white give a channel std well above 10 grey levels.
    assert path.exists() and path.stat().st_size > min_bytes
    img = iio.imread(path)[..., :3]
    assert img.reshape(-1, 3).std(axis=0).min() > 10


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("runs")
    out = []
    def theta(t):
        return 45.0 + 10.0 * np.sin(2 * t)

    for ca, alpha in ((0.2, 5.0), (0.2, 85.0), (0.7, 45.0)):
        out.append(make_run(root / f"ca{ca}_a{alpha:g}", times=(0.0,), diag_times=DIAG_T,
                            capillary_number=ca, alpha_deg=alpha, theta=theta))
    return out


def test_load_run_reads_series_and_parameters(runs):
    run = plots.load_run(runs[0])
    assert run["capillary_number"] == 0.2 and run["alpha_deg"] == 5.0 and run["viscosity_ratio"] == 1.0
    np.testing.assert_array_equal(run["t"], DIAG_T)
    # synthetic particle stress: xy = 2.5, N1 = 1 - (-0.5), N2 = -0.5 - (-0.5) (exact)
    assert np.all(run["intrinsic_viscosity"] == 2.5) and np.all(run["N1"] == 1.5) and np.all(run["N2"] == 0.0)
    assert run["label"] == "α = 5°"


def test_run_plots_are_written_and_non_empty(runs, tmp_path):
    paths = plots.plot_run(runs[0], tmp_path)
    assert sorted(p.name for p in paths) == ["deformation.png", "phi.png", "stress.png", "theta.png"]
    for p in paths:
        assert_picture(p)


def test_theta_bar_of_several_runs(runs, tmp_path):
    p = plots.plot_theta_bar([plots.load_run(d) for d in runs], tmp_path / "theta_bar.png")
    assert_picture(p)


def test_table_from_runs_takes_the_running_average(runs):
    rows = plots.table_from_runs(runs)
    assert [r["alpha_deg"] for r in rows] == [5.0, 85.0, 45.0]
    t1, w = DIAG_T[-1], plots.AVERAGE_WINDOW
    # exact mean of 45 + 10 sin 2t over [t1 - 50, t1]; the trapezoid rule on the dt = 0.1 grid
    # errs by at most h^2/12 max|f''| = 0.01/12 * 40 = 0.034 deg
    exact = 45.0 + 10.0 * (math.cos(2 * (t1 - w)) - math.cos(2 * t1)) / (2 * w)
    for r in rows:
        assert r["theta_bar_eq"] == pytest.approx(exact, abs=0.034)
        assert r["intrinsic_viscosity"] == pytest.approx(2.5, rel=1e-12)   # constant: round-off
        assert r["stable"] is True
        # the running average of an oscillation of amplitude 10 over windows of 50 moves by
        # at most 2 * 10 / (2 * 50) * 2 = 0.4 deg: half its range is <= 0.2 deg
        assert 0.0 <= r["theta_bar_err"] <= 0.2


# The paper's Fig. 7a scenario (lambda = 5, kB = 0.2), from Section III.B's text: only theta = 90
# attracts at Ca <= 0.4; theta = 0 is stable from Ca = 0.52, theta = 90 is unstable from
# Ca = 0.65; an upper branch of intermediate orbits until the saddle node near Ca = 0.9;
# alpha_c in (15, 30) at 0.65, (30, 45) at 0.8, (45, 60) at 0.9; only rolling at Ca >= 1.
ALPHAS = (5.0, 15.0, 30.0, 45.0, 60.0, 75.0, 85.0)
UPPER = {0.2: 90.0, 0.4: 90.0, 0.52: 90.0, 0.6: 90.0, 0.65: 78.0, 0.8: 66.0, 0.9: 55.0}
ALPHA_C = {0.52: (5.0, 15.0), 0.6: (5.0, 15.0), 0.65: (15.0, 30.0), 0.8: (30.0, 45.0), 0.9: (45.0, 60.0)}


def fig7a_table():
    rows = []
    for ca in (0.2, 0.4, 0.52, 0.6, 0.65, 0.8, 0.9, 1.0, 2.0):
        for k, a in enumerate(ALPHAS):
            lower = ca >= 1.0 or (ca in ALPHA_C and a <= ALPHA_C[ca][0])
            theta = 0.3 if lower else UPPER[ca] + (0.4 if k % 2 else -0.4)   # runs scatter a little
            rows.append({"capillary_number": ca, "alpha_deg": a, "theta_bar_eq": theta,
                         "theta_bar_err": 0.5, "viscosity_ratio": 5.0,
                         "intrinsic_viscosity": 2.0 - ca, "N1": ca, "N2": -0.1 * ca})
    return rows


def test_bifurcation_data_for_the_fig7a_scenario():
    d = plots.bifurcation_data(fig7a_table())
    assert list(d) == ["λ = 5"]
    d = d["λ = 5"]
    branches = sorted(d["branches"], key=lambda b: b[0]["capillary_number"])
    assert len(branches) == 2
    upper, lower = branches
    assert [p["capillary_number"] for p in upper] == list(UPPER)
    assert [p["capillary_number"] for p in lower] == [0.52, 0.6, 0.65, 0.8, 0.9, 1.0, 2.0]
    for p in upper:
        ca = p["capillary_number"]
        # the orbit is the mean of the runs that reached it (float64 round-off); the error
        # bar the larger of their half spread (0.4) and their own theta_bar_err (0.5)
        mine = [r["theta_bar_eq"] for r in fig7a_table() if r["capillary_number"] == ca and r["theta_bar_eq"] > 10]
        assert p["theta"] == pytest.approx(np.mean(mine), abs=1e-12)
        assert sorted(p["alphas"]) == [a for a in ALPHAS if ca not in ALPHA_C or a > ALPHA_C[ca][0]]
        assert p["err"] == pytest.approx(0.5, abs=1e-12)
    assert all(p["theta"] == pytest.approx(0.3, abs=1e-12) for p in lower)
    got = {a["capillary_number"]: (a["lo"], a["hi"]) for a in d["alpha_c"]}
    assert got == ALPHA_C
    # theta = 0 unstable where only theta = 90 attracts; theta = 90 unstable from Ca = 0.65
    assert d["unstable"] == sorted([(0.2, 0.0), (0.4, 0.0)] + [(ca, 90.0) for ca in (0.65, 0.8, 0.9, 1.0, 2.0)])


def test_explicit_unstable_rows_and_branch_names():
    rows = [{"capillary_number": 0.1, "theta_bar_eq": 0.0, "alpha_deg": 5, "branch": "rolling"},
            {"capillary_number": 0.2, "theta_bar_eq": 30.0, "alpha_deg": 5, "branch": "rolling"},
            {"capillary_number": 0.2, "theta_bar_eq": 0.0, "stable": "false"}]
    d = plots.bifurcation_data(rows, infer_unstable=False)[""]
    assert [[p["theta"] for p in b] for b in d["branches"]] == [[0.0, 30.0]]
    assert d["unstable"] == [(0.2, 0.0)]
    assert d["alpha_c"] == []


def test_bifurcation_and_rheology_plots_from_a_csv_table(tmp_path):
    csv = plots.write_table(fig7a_table(), tmp_path / "runs.csv")
    back = plots.read_table(csv)
    assert len(back) == 9 * len(ALPHAS) and back[0]["stable"] is True
    assert math.isnan(back[0]["bending_modulus"])           # missing column -> NaN
    assert_picture(plots.plot_bifurcation(csv, tmp_path / "bifurcation.png"))
    assert_picture(plots.plot_rheology(csv, tmp_path / "rheology.png"))


def test_bad_tables_are_refused_with_the_row_and_column(tmp_path):
    with pytest.raises(ValueError, match="row 1: missing required column 'theta_bar_eq'"):
        plots.normalize_table([{"capillary_number": 1.0}])
    with pytest.raises(ValueError, match="row 2: 'capillary_number' must be a number"):
        plots.normalize_table([{"capillary_number": 1, "theta_bar_eq": 3},
                               {"capillary_number": "fast", "theta_bar_eq": 3}])
    with pytest.raises(ValueError, match="'stable' must be true/false"):
        plots.normalize_table([{"capillary_number": 1, "theta_bar_eq": 3, "stable": "maybe"}])
    bad = tmp_path / "bad.csv"
    bad.write_text("Ca,theta\n0.1,3\n")
    with pytest.raises(ValueError, match="missing column"):
        plots.read_table(bad)
    with pytest.raises(ValueError, match="no intrinsic_viscosity"):
        plots.plot_rheology([{"capillary_number": 1, "theta_bar_eq": 3}], tmp_path / "r.png")


def test_load_run_refuses_a_directory_without_diagnostics(tmp_path):
    with pytest.raises(FileNotFoundError, match="diagnostics.h5"):
        plots.load_run(tmp_path)
