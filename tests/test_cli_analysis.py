"""``capsule-fem analyze`` (capsule_fem.cli.analyze) on a synthetic run directory: a rigid
AR = 2 spheroid tumbling on its Jeffery orbit (Jeffery 1922, period 2 pi (r + 1/r),
docs/theory.md "Reference values") with a particle stress of known mean, written with the project's
own diagnostics writer."""
import argparse
import json

import numpy as np
import pytest

from capsule_fem.cli.analyze import add_analyze_parser
from capsule_fem.rundir.diagnostics import DiagnosticsFile

from helpers.orbit_series import angles_of, jeffery_axis, jeffery_period, rigid_markers

R, H, T_END = 2.0, 0.1, 250.0
ETA, N1, N2, AMP = 2.0, 1.5, 0.0, 0.5


def _parser():
    p = argparse.ArgumentParser(prog="capsule-fem")
    add_analyze_parser(p.add_subparsers(dest="command"))
    return p


def _run(argv):
    args = _parser().parse_args(argv)
    return args.func(args)


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    root = tmp_path_factory.mktemp("tumbling_run")
    t = np.arange(0.0, T_END + 0.5 * H, H)
    p = jeffery_axis(t, R, np.inf)
    th, ph = angles_of(p)
    mk = rigid_markers(p, R)
    w = 4 * np.pi / jeffery_period(R)          # the stress repeats every half turn
    with DiagnosticsFile(root / "diagnostics.h5") as f:
        for i, ti in enumerate(t):
            s = np.diag([0.5 + N1 + AMP * np.sin(w * ti), 0.5, 0.5])
            s[0, 1] = s[1, 0] = ETA + AMP * np.cos(w * ti)
            f.append({"t": ti, "theta_deg": th[i], "phi_deg": ph[i], "particle_stress": s, "markers": mk[i]})
    return root


def test_analyze_writes_json_and_prints(run_dir, capsys):
    assert _run(["analyze", str(run_dir)]) == 0
    out = capsys.readouterr().out
    assert "mode: tumbling" in out and "theta_bar_eq = 90" in out
    a = json.loads((run_dir / "analysis.json").read_text())
    assert a["mode"] == "tumbling" and a["settled"] is True and a["tank_treading"] is False
    # theta = 90 exactly (round-off)
    assert abs(a["theta_bar_eq"] - 90.0) < 1e-9
    T = jeffery_period(R)
    B = (R * R - 1) / (R * R + 1)
    # crossing-interpolation bound (see test_orbits.test_jeffery_period_detected)
    dT = B * H ** 2 / (2 * 2 * a["period_cycles"])
    assert a["period_source"] == "phi rotation" and abs(a["period"] - T) <= dT + 1e-9
    # means over m whole periods: interpolation error <= h^2 AMP w^2 / 8, plus the part of
    # AMP cos(w t) left over by a window m |dT| too long or short: <= AMP m dT / (m T)
    w = 4 * np.pi / T
    tol = H ** 2 * AMP * w ** 2 / 8 + AMP * dT / T
    assert a["rheology_average"]["kind"] == "periods" and a["rheology_average"]["count"] >= 5
    assert abs(a["intrinsic_viscosity"] - ETA) <= tol
    assert abs(a["N1"] - N1) <= tol
    assert abs(a["N2"] - N2) <= 1e-12            # Sigma_yy = Sigma_zz exactly
    # every period mean within tol of ETA: SE <= 2 tol / sqrt(m - 1)
    assert a["intrinsic_viscosity_stderr"] <= 2 * tol / np.sqrt(a["rheology_average"]["count"] - 1)


def test_json_path_option(run_dir, tmp_path):
    dest = tmp_path / "sub" / "a.json"
    assert _run(["analyze", str(run_dir), "--json", str(dest), "--quiet", "--window", "40"]) == 0
    assert json.loads(dest.read_text())["window"] == 40.0


@pytest.mark.parametrize("kind", ["missing", "file", "empty_dir", "corrupt"])
def test_bad_run_directory_exit_2_one_line(tmp_path, capsys, kind):
    d = tmp_path / "run"
    if kind == "file":
        d.write_text("not a directory")
    elif kind == "empty_dir":
        d.mkdir()
    elif kind == "corrupt":
        d.mkdir()
        (d / "diagnostics.h5").write_text("garbage")
    assert _run(["analyze", str(d)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("capsule-fem analyze: error:") and err.count("\n") == 1
    assert not (d / "analysis.json").exists() if d.is_dir() else True


def test_bad_window_exit_2(run_dir, capsys):
    assert _run(["analyze", str(run_dir), "--window", "0"]) == 2
    assert "--window" in capsys.readouterr().err
