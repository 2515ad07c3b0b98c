"""The time-step rule and its active limit (capsule_fem.stepping.timestep; the rule is
docs/theory.md "Numerics": dt = min(dt_factor Ca l, bending_dt_factor Ca l^3 / kB, max_dt)).

The values are the formula evaluated by hand; the limits are which term is smallest."""
import pytest

from capsule_fem.stepping.timestep import adaptive_dt, time_step


def test_shear_limit_without_bending():
    s = time_step(0.1, 0.2, 0.02)
    assert s.limit == "shear" and s.dt == pytest.approx(0.02 * 0.2 * 0.1, rel=1e-15)


def test_bending_limit_when_stiff():
    # shear: 0.02 * 0.2 * 0.1 = 4e-4; bending: 0.2 * 0.2 * 1e-3 / 1.0 = 4e-5
    s = time_step(0.1, 0.2, 0.02, bending_modulus=1.0, bending_dt_factor=0.2)
    assert s.limit == "bending" and s.dt == pytest.approx(4e-5, rel=1e-14)


def test_max_dt_limit():
    s = time_step(0.1, 0.2, 0.02, bending_modulus=1.0, bending_dt_factor=0.2, max_dt=1e-5)
    assert s.limit == "max_dt" and s.dt == 1e-5


def test_adaptive_dt_is_the_step_alone():
    for args in [(0.1, 0.2, 0.02), (0.1, 0.2, 0.02, 1.0, 0.2), (0.05, 2.0, 0.05, 0.02, 0.2, 1e-3)]:
        assert adaptive_dt(*args) == time_step(*args).dt
