"""Rheology per flow: simple shear reports [eta], N1, N2 (the 0.1 keys, unchanged); planar
extension reports the intrinsic planar extensional viscosities (capsule_fem.post.rheology):
in summary.json, analysis.json and `capsule-fem analyze`.

The physics check is the rigid-sphere limit (Einstein; Batchelor & Green, J. Fluid Mech.
56, 401 (1972): Sigma = 5 E per unit volume fraction, in mu x rate): [eta] = 5/2 in simple
shear, and in planar extension u = (x, -y, 0), E = diag(1, -1, 0), [eta_P] = Sigma_xx -
Sigma_yy = 10 = 4 x 5/2 and [eta_P2] = Sigma_zz - Sigma_yy = 5.  A stiff spherical capsule
(Ca = 0.01) approaches it; what separates the run from the limit, each measured:

* finite Ca: the O(Ca) particle stress of a slightly deformed capsule is built of the
  deviator of E.E and the Jaumann derivative of E (Barthes-Biesel & Rallison, J. Fluid
  Mech. 113, 251 (1981)); neither has an xy part in simple shear, nor an xx - yy part in
  steady planar extension, so [eta] - 5/2 and [eta_P] - 10 are O(Ca^2); [eta_P2] gets the
  O(Ca) term (E.E's deviator is diag(1, 1, -2)/3): measured 4.861 at Ca = 0.01 (-2.8 %);
* mesh level 2 (162 nodes): [eta_P] converged in time is 10.054 (+0.54 %; level 1: +5.2 %,
  so the error falls at least as h^2), [eta] 2.509 (+0.36 %);
* the elastic transient (time constant ~4 Ca): at t = 20 Ca [eta_P] is 0.27 % below its
  t = 40 Ca value, its average over the last 5 Ca 0.6 % below ([eta_P2]: 0.5 %, 0.9 %).

Measured here: [eta_P] 10.027 (final) / 9.994 (average), [eta_P2] 4.839 / 4.813, [eta]
2.5017 / 2.4924.  Hence the 1.5 % tolerance on [eta_P] and [eta] (the sum of the magnitudes,
0.54 + 0.6 %, with a margin), and 5 % on [eta_P2] (2.8 + 0.9 %, with a margin).  The two
runs take ~5 s CPU each (level 2, ~750 steps).
"""
import json
import math
import re

import numpy as np
import pytest

from capsule_fem.cli.main import main
from capsule_fem.model.scene import parse_scene
from capsule_fem.post import rheology as rh
from capsule_fem.post.analyze import analyze_run
from capsule_fem.run.runner import run

CA = 0.01
T_END = 20 * CA        # 20 elastic relaxation times Ca (see the module docstring)
WINDOW = 5 * CA        # summary's average window and the analysis window: the last 5 Ca
RTOL = 0.015           # [eta_P], [eta]: level-2 error 0.54 % + transient 0.6 %, with a margin
RTOL_SECOND = 0.05     # [eta_P2]: its O(Ca) term -2.8 % at Ca = 0.01 + transient 0.9 %, with a margin
SHEAR_KEYS = ("intrinsic_viscosity", "N1", "N2")
EXT_KEYS = ("intrinsic_extensional_viscosity", "intrinsic_second_extensional_viscosity")


def _stiff_sphere(tmp_path_factory, kind):
    scene = parse_scene({
        "capsule": {"shape": "sphere", "mesh_level": 2},
        "membrane": {"bending_modulus": 0.0},
        "flow": {"kind": kind, "capillary_number": CA},
        # dt_factor 0.1: stable here (0.2 is not: the guards stop it at t = 0.015)
        "time": {"t_end": T_END, "dt_factor": 0.1},
        "output": {"diagnostics_every": CA, "vtk_every": 0.0, "checkpoint_every": 0.0,
                   "average_window": WINDOW},
    }, source=f"stiff sphere in {kind}")
    out = tmp_path_factory.mktemp(kind)
    summary = run(scene, out, quiet=True)
    return out, summary


@pytest.fixture(scope="module")
def planar(tmp_path_factory):
    return _stiff_sphere(tmp_path_factory, "planar-extension")


@pytest.fixture(scope="module")
def shear(tmp_path_factory):
    return _stiff_sphere(tmp_path_factory, "simple-shear")


# --------------------------------------------------------------------- the definitions
def test_rigid_sphere_stress_gives_the_einstein_values_in_each_flow():
    # Sigma = 5 E exactly (plus any isotropic part, which no difference sees)
    E_shear = np.array([[0.0, 0.5, 0.0], [0.5, 0.0, 0.0], [0.0, 0.0, 0.0]])
    E_ext = np.diag([1.0, -1.0, 0.0])
    s_shear = np.stack([5 * E_shear - 3.0 * np.eye(3)] * 4)
    s_ext = np.stack([5 * E_ext + 2.0 * np.eye(3)] * 4)
    c = rh.stress_components(s_shear, "simple-shear")
    assert list(c) == list(SHEAR_KEYS)
    np.testing.assert_allclose([c[k][0] for k in SHEAR_KEYS], [2.5, 0.0, 0.0], atol=1e-15)  # round-off
    c = rh.stress_components(s_ext, "planar-extension")
    assert list(c) == list(EXT_KEYS)
    np.testing.assert_allclose([c[k][0] for k in EXT_KEYS], [10.0, 5.0], rtol=1e-15)
    # the Newtonian-fluid analogue: 4 [eta] and 2 [eta] (the planar Trouton ratios)
    assert c["intrinsic_extensional_viscosity"][0] == 4 * 2.5 and c["intrinsic_second_extensional_viscosity"][0] == 2 * 2.5
    assert list(rh.stress_components(s_shear)) == list(SHEAR_KEYS)   # the default flow: simple shear
    with pytest.raises(ValueError, match="flow must be one of"):
        rh.stress_components(s_ext, "uniaxial")
    assert set(rh.DEFINITIONS) == {k for ks in rh.FLOW_QUANTITIES.values() for k in ks}


# --------------------------------------------------------------------- planar extension
def test_planar_extension_summary_reports_the_extensional_viscosities(planar):
    out, s = planar
    assert s["rheology"]["flow"] == "planar-extension" and list(s["rheology"]["quantities"]) == list(EXT_KEYS)
    for block in ("final", "time_averaged"):
        # [eta], N1, N2 mean nothing here: kept as keys (a contract), null
        assert all(s[block][k] is None for k in SHEAR_KEYS)
        assert math.isclose(s[block]["intrinsic_extensional_viscosity"], 10.0, rel_tol=RTOL)
        assert math.isclose(s[block]["intrinsic_second_extensional_viscosity"], 5.0, rel_tol=RTOL_SECOND)
    on_disk = json.loads((out / "summary.json").read_text())
    assert on_disk["final"]["intrinsic_extensional_viscosity"] == s["final"]["intrinsic_extensional_viscosity"]


def test_planar_extension_analysis_and_cli(planar, capsys):
    out, s = planar
    a = analyze_run(out, window=WINDOW)
    assert a["flow"] == "planar-extension" and list(a["rheology_quantities"]) == list(EXT_KEYS)
    assert all(a[k] is None and a[k + "_stderr"] is None for k in SHEAR_KEYS)
    assert math.isclose(a["intrinsic_extensional_viscosity"], 10.0, rel_tol=RTOL)
    assert math.isclose(a["intrinsic_second_extensional_viscosity"], 5.0, rel_tol=RTOL_SECOND)
    # the same window as the summary's time average: the same trapezoidal mean (round-off)
    assert math.isclose(a["intrinsic_extensional_viscosity"], s["time_averaged"]["intrinsic_extensional_viscosity"],
                        rel_tol=1e-12)
    # blocks of the last 5 Ca: their spread is the tail of the transient (0.012 here), inside the tolerance
    assert 0 <= a["intrinsic_extensional_viscosity_stderr"] < RTOL * 10.0
    assert set(a["details"]["rheology"]) == set(EXT_KEYS)
    assert main(["analyze", str(out), "--window", str(WINDOW)]) == 0
    text = capsys.readouterr().out
    m = re.search(r"\[eta_P\] \(planar extensional\) = (\S+) \+- \S+, \[eta_P2\] = (\S+) \+-", text)
    assert m and math.isclose(float(m[1]), 10.0, rel_tol=RTOL), text
    assert "[eta] =" not in text and "N1 =" not in text
    written = json.loads((out / "analysis.json").read_text())
    assert written["intrinsic_viscosity"] is None and written["intrinsic_extensional_viscosity"] is not None


# --------------------------------------------------------------------- simple shear
def test_simple_shear_keys_unchanged_and_rigid_limit(shear, capsys):
    out, s = shear
    for block in ("final", "time_averaged"):
        assert list(s[block]) == ["theta_deg", "phi_deg", "taylor_deformation", "inclination_deg", *SHEAR_KEYS]
        assert math.isclose(s[block]["intrinsic_viscosity"], 2.5, rel_tol=RTOL)
        # N1, N2 are O(Ca) for a capsule (0.15, -0.03 here): reported, finite
        assert all(math.isfinite(s[block][k]) for k in ("N1", "N2"))
    assert s["rheology"]["flow"] == "simple-shear" and list(s["rheology"]["quantities"]) == list(SHEAR_KEYS)
    a = analyze_run(out, window=WINDOW)
    assert a["flow"] == "simple-shear" and not any(k in a for k in EXT_KEYS)
    assert math.isclose(a["intrinsic_viscosity"], 2.5, rel_tol=RTOL)
    assert all(a[k] is not None and a[k + "_stderr"] is not None for k in SHEAR_KEYS)
    assert main(["analyze", str(out), "--window", str(WINDOW)]) == 0
    text = capsys.readouterr().out
    m = re.search(r"\[eta\] = (\S+) \+- \S+, N1 = \S+ \+- \S+, N2 = \S+ \+- \S+ \(over", text)
    assert m and math.isclose(float(m[1]), 2.5, rel_tol=RTOL) and "eta_P" not in text, text


def test_sweep_table_carries_the_flow_s_own_rheology(planar, shear):
    """results.csv rows (capsule_fem.sweep.results.run_row): a planar-extension run fills the
    extensional columns and leaves the shear ones empty; a shear run the other way round."""
    from types import SimpleNamespace

    from capsule_fem.rundir.parameters import read_parameters
    from capsule_fem.sweep.results import run_row

    sweep = SimpleNamespace(axes={}, analyze=True)
    rows = {}
    for name, (out, _) in (("planar", planar), ("shear", shear)):
        spec = SimpleNamespace(run_dir=str(out), t_end=T_END, run_id=name, label="", chain="",
                               chain_step=None, predecessor=None, scene=read_parameters(out),
                               overrides={})
        rows[name] = run_row(spec, sweep)
        assert rows[name]["status"] == "completed"
    for name, filled, empty in (("planar", EXT_KEYS, SHEAR_KEYS), ("shear", SHEAR_KEYS, EXT_KEYS)):
        assert all(math.isfinite(rows[name][k]) for k in filled), name
        assert all(math.isnan(rows[name][k]) for k in empty), name
    # the same values as the run's own analysis (rigid-sphere limits as above)
    assert math.isclose(rows["planar"]["intrinsic_extensional_viscosity"], 10.0, rel_tol=RTOL)
    assert math.isclose(rows["shear"]["intrinsic_viscosity"], 2.5, rel_tol=RTOL)
