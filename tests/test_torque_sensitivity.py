"""checks/torque_sensitivity.py: the load it runs is the balanced load plus beta times the
pointwise load's rigid-body part, and its fit and crossing are the normal-form arithmetic of
checks/criticality_lambda5.py. Exact checks (float rounding only)."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from helpers.examples import load_example_module

from capsule_fem.model.model import build_model
from capsule_fem.model.scene import parse_scene

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def ts():
    return load_example_module(ROOT / "checks" / "torque_sensitivity.py")


def _scene(force):
    return parse_scene({"capsule": {"shape": "prolate", "aspect_ratio": 2.0, "mesh_level": 1},
                        "membrane": {"bending_modulus": 0.2, "bending_force": force,
                                     "spontaneous_curvature": 0.0}})


@pytest.mark.parametrize("beta", [0.0, 0.3, 1.0])
def test_the_mixed_load_interpolates_the_two_loads(ts, beta):
    # c0 = 0 on a prolate shape: the bending load is not zero and the pointwise one carries a
    # net torque; the mixture is linear in beta, the balanced load at 0, the pointwise at 1
    x = build_model(_scene("balanced")).reference.points
    x = x + 0.01 * np.random.default_rng(0).standard_normal(x.shape)
    fb = build_model(_scene("balanced")).membrane.force_density(x)
    fp = build_model(_scene("pointwise")).membrane.force_density(x)
    assert np.abs(fp - fb).max() > 1e-3 * np.abs(fb).max()      # the two loads differ here
    mixed = ts._mixed_builder(beta)(_scene("balanced")).membrane.force_density(x)
    assert np.allclose(mixed, fb + beta * (fp - fb), rtol=0, atol=1e-12 * np.abs(fb).max())


def test_fit_and_crossing_recover_a_known_normal_form(ts):
    # rate = a x + b x^3 at two probes, a linear in Ca through zero at Ca 1.3: the fit returns
    # (a, b) and the crossing 1.3, to rounding
    def probes(a, b):
        return [{"theta_bar_deg": 90.0 - x, "rate_deg_per_time": a * x + b * x ** 3, "rate_err": 1e-4}
                for x in (0.8, 3.5)]
    f0, f1 = ts.fit(probes(2e-3, -1e-5)), ts.fit(probes(-1e-3, -1e-5))
    assert f0["a"] == pytest.approx(2e-3, rel=1e-9) and f0["b"] == pytest.approx(-1e-5, rel=1e-9)
    z = ts.crossing(f0, f1, 1.0, 1.45)
    assert z["crossing_ca"] == pytest.approx(1.3, rel=1e-12)
    assert z["b_at_crossing"] == pytest.approx(-1e-5, rel=1e-9)
