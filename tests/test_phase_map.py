"""checks/phase_map.py: the mode it names from the two symmetric orbits' stability, and the
transitions it reads off a Ca grid, on synthetic drift rates whose answers are set by
construction (the normal form rate = a x + b x^3 near the plane, rate = -a0 theta near the
axis; checks/criticality_lambda5.py). Exact checks (float rounding only)."""
from __future__ import annotations

from pathlib import Path

import pytest
from helpers.examples import load_example_module

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def pm():
    return load_example_module(ROOT / "checks" / "phase_map.py")


def _probes(a, b, a0, err=1e-5):
    plane = [{"theta_bar_deg": 90.0 - x, "rate_deg_per_time": a * x + b * x ** 3, "rate_err": err}
             for x in (1.0, 4.0)]
    axis = {"theta_bar_deg": 3.0, "rate_deg_per_time": -a0 * 3.0, "rate_err": err}
    return plane, axis


@pytest.mark.parametrize("a,a0,mode", [(2e-3, -1e-3, "in-plane"), (-2e-3, 1e-3, "rolling"),
                                       (-2e-3, -1e-3, "precessing"), (2e-3, 1e-3, "bistable"),
                                       (1e-6, 1e-3, "undetermined")])
def test_the_mode_follows_the_signs_of_the_two_coefficients(pm, a, a0, mode):
    # a > 0: a probe off the plane returns (plane stable); a0 > 0: a probe off the axis returns
    # (rolling stable); within two errors of zero (the last case, a = 1e-6 against an error of
    # about 4e-6) no sign is called
    c = pm.classify(*_probes(a, -1e-5, a0))
    assert c["mode"] == mode
    assert c["a"] == pytest.approx(a, rel=1e-6, abs=1e-12) and c["a0"] == pytest.approx(a0, rel=1e-9)


def test_an_axis_probe_that_left_the_axis_means_rolling_is_unstable(pm):
    # a probe from theta0 5 whose theta_bar is 60 deg went away from rolling, whatever the sign
    # of its slow drift there
    plane, axis = _probes(2e-3, -1e-5, 1e-3)
    axis = {**axis, "theta_bar_deg": 60.0, "rate_deg_per_time": -0.06}
    c = pm.classify(plane, axis)
    assert c["axis_left"] and c["mode"] == "in-plane"


def test_transitions_find_each_sign_change_on_the_grid(pm):
    # a linear in Ca through zero at Ca 2.5 (plane lost), a0 through zero at Ca 0.7 (rolling
    # gained): both crossings come back to rounding, and nothing else
    rows = []
    for ca in (0.5, 1.0, 2.0, 3.0):
        a, a0 = 1e-3 * (2.5 - ca), 1e-3 * (ca - 0.7)
        rows.append({"convention": "sum", "bending_force": "balanced", "viscosity_ratio": 5.0,
                     "capillary_number": ca, **pm.classify(*_probes(a, -1e-5, a0))})
    out = {t["orbit"]: t for t in pm.transitions(rows)}
    assert set(out) == {"plane", "axis"}
    assert out["plane"]["change"] == "loses stability"
    assert out["plane"]["crossing_ca"] == pytest.approx(2.5, rel=1e-6)
    assert (out["plane"]["ca_from"], out["plane"]["ca_to"]) == (2.0, 3.0)
    assert (out["plane"]["significant_from"], out["plane"]["significant_to"]) == (2.0, 3.0)
    assert out["axis"]["change"] == "gains stability"
    assert out["axis"]["crossing_ca"] == pytest.approx(0.7, rel=1e-9)


def test_an_axis_probe_that_left_the_axis_is_a_change_with_no_interpolated_crossing(pm):
    # rolling stable at Ca 1 and 2 (a0 > 0), then the axis probe at Ca 3 leaves the axis
    # (theta_bar 60): rolling loses stability between 2 and 3, and a0 there describes no
    # neighbourhood of the axis, so nothing is interpolated
    rows = []
    for ca, th in ((1.0, 3.0), (2.0, 3.0), (3.0, 60.0)):
        plane, axis = _probes(2e-3, -1e-5, 1e-3)
        axis = {**axis, "theta_bar_deg": th, "rate_deg_per_time": -1e-3 * th}
        rows.append({"convention": "sum", "bending_force": "balanced", "viscosity_ratio": 5.0,
                     "capillary_number": ca, **pm.classify(plane, axis)})
    (t,) = [t for t in pm.transitions(rows) if t["orbit"] == "axis"]
    assert t["change"] == "loses stability" and (t["ca_from"], t["ca_to"]) == (2.0, 3.0)
    assert t["crossing_ca"] is None
    assert (t["significant_from"], t["significant_to"]) == (2.0, 3.0)
