"""Orbit analysis (capsule_fem.post.orbits) on synthetic series with known answers.

Jeffery orbits (Jeffery 1922; closed form derived in tests/helpers/orbit_series.py) give the
period exactly: T = 2 pi (r + 1/r) (docs/theory.md "Reference values").  Mode tests use series built
to be unambiguous examples of each mode as the paper (Section III) describes it.
"""
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from capsule_fem.post import orbits as ob

from helpers.orbit_series import (angles_of, in_plane_axis, jeffery_axis, jeffery_period, rigid_markers,
                                  rolling_markers, tank_treading_markers, tilted_axis)

H = 0.05            # sampling interval, the runner's default diagnostics_every
T_END = 300.0


def grid(t_end=T_END, h=H):
    return np.arange(0.0, t_end + 0.5 * h, h)


def jeffery_B(r):
    return (r * r - 1.0) / (r * r + 1.0)


# --------------------------------------------------------------------------- fixtures
def test_jeffery_closed_form_solves_jeffery_equation():
    r, C = 2.5, 0.8
    B = jeffery_B(r)
    W = np.array([[0.0, 0.5, 0.0], [-0.5, 0.0, 0.0], [0.0, 0.0, 0.0]])   # u = (y, 0, 0)
    E = np.array([[0.0, 0.5, 0.0], [0.5, 0.0, 0.0], [0.0, 0.0, 0.0]])

    def rhs(_, p):
        Ep = E @ p
        return W @ p + B * (Ep - (p @ Ep) * p)

    t = np.linspace(0.0, 40.0, 401)
    p_exact = jeffery_axis(t, r, C)
    sol = solve_ivp(rhs, (0.0, 40.0), p_exact[0], t_eval=t, rtol=1e-11, atol=1e-12, method="DOP853")
    # integrator tolerance 1e-11 over ~3 periods: agreement to ~1e-9; 1e-7 leaves margin
    np.testing.assert_allclose(sol.y.T, p_exact, atol=1e-7)


# --------------------------------------------------------------------------- periods
@pytest.mark.parametrize("r, C", [(2.0, 0.3), (2.0, 1.0), (2.0, 5.0), (2.0, np.inf), (3.0, 1.0)])
def test_jeffery_period_detected(r, C):
    t = grid()
    th, ph = angles_of(jeffery_axis(t, r, C))
    per = ob.orbit_period(t, th, ph)
    T = jeffery_period(r)
    assert per.source == "phi rotation"
    # each crossing time is found by linear interpolation of phi; its error is
    # <= h^2 max|phi''| / (8 |phi'|) <= B h^2 / 8 (|phi''| / phi' = B |sin 2 phi| for a
    # Jeffery orbit); the period is 2 (t_last - t_first) / n_half: |dT| <= B h^2 / (2 n_half)
    n_half = 2 * per.cycles
    assert n_half >= 2 * np.floor(T_END / T) - 1
    assert abs(per.period - T) <= jeffery_B(r) * H ** 2 / (2 * n_half) + 1e-9


def test_jeffery_period_on_irregular_grid_with_nan_samples():
    rng = np.random.default_rng(3)
    t = np.cumsum(rng.uniform(0.02, 0.08, 5000))
    r = 2.0
    th, ph = angles_of(jeffery_axis(t, r, np.inf))
    bad = rng.random(len(t)) < 0.02               # sporadic undefined-axis samples
    th[bad], ph[bad] = np.nan, np.nan
    per = ob.orbit_period(t, th, ph)
    # dropping NaN samples widens a gap to at most a few samples; bound the step by the
    # largest gap between finite samples and use the same interpolation bound as above
    h = np.diff(t[~bad]).max()
    assert abs(per.period - jeffery_period(r)) <= jeffery_B(r) * h ** 2 / (2 * 2 * per.cycles) + 1e-9


def test_crossing_times_exact_for_linear_pieces():
    t = np.array([0.0, 1.0, 2.0, 3.0])
    y = np.array([-1.0, 1.0, -1.0, 3.0])
    # exact crossings of a piecewise-linear signal (float64 round-off)
    np.testing.assert_allclose(ob.crossing_times(t, y, 0.0, +1), [0.5, 2.25], rtol=1e-14)
    np.testing.assert_allclose(ob.crossing_times(t, y, 0.0, -1), [1.5], rtol=1e-14)


def test_unwrap_phi_counts_in_plane_half_turns():
    t = grid(100.0)
    th, ph = angles_of(in_plane_axis(np.degrees(0.5 * t)))     # turns at 1/2, phi jumps by 180
    assert np.abs(np.diff(ph)).max() > 170                      # the convention's jumps are there
    u = ob.unwrap_phi(ph)
    # unwrapping restores the continuous angle 0.5 t (deg) up to a constant (round-off)
    np.testing.assert_allclose(u - u[0], np.degrees(0.5 * t), atol=1e-9)


# --------------------------------------------------------------------------- modes
def test_log_rolling_C0_is_rolling():
    t = grid()
    th, ph = angles_of(jeffery_axis(t, 2.0, 0.0))
    a = ob.analyze_orbit(t, th, ph, rolling_markers(t, 2.0))
    assert a.orbit.mode == "rolling"
    assert a.plateau.settled
    # theta = 0 exactly: theta_bar_eq = 0 to float64 round-off
    assert abs(a.plateau.theta_bar_eq) < 1e-12
    # period from the membrane spin at 1/2 (rigid rotation, docs/theory.md "Reference values"): 4 pi;
    # the marker azimuth is linear in t, so the crossing interpolation is exact (round-off)
    assert a.period.source == "membrane spin"
    assert abs(a.period.period - 4 * np.pi) < 1e-9


def test_tumbling_C_inf_with_body_fixed_markers():
    t = grid()
    p = jeffery_axis(t, 2.0, np.inf)
    th, ph = angles_of(p)
    a = ob.analyze_orbit(t, th, ph, rigid_markers(p, 2.0))
    assert a.orbit.mode == "tumbling", a.orbit.reason
    assert a.orbit.tank_treading is False
    assert a.orbit.rotating and a.orbit.in_plane
    # theta = 90 exactly (float64 round-off)
    assert abs(a.plateau.theta_bar_eq - 90.0) < 1e-9
    assert abs(a.period.period - jeffery_period(2.0)) <= jeffery_B(2.0) * H ** 2 / 2


def _swinging(t, phi_mean=65.0, amp=8.0, P=8.0):
    phi = phi_mean + amp * np.sin(2 * np.pi * t / P)
    p = in_plane_axis(phi)
    # membrane turns once around the shape per two swings (swinging is at twice the
    # tank-treading frequency, Walter et al. 2011), in the sense of the vorticity
    chi = -np.pi * t / P
    return p, tank_treading_markers(p, 2.0, chi)


def test_swinging_in_plane_oscillating_phi_tank_treading():
    t = grid()
    P = 8.0
    p, mk = _swinging(t, P=P)
    th, ph = angles_of(p)
    a = ob.analyze_orbit(t, th, ph, mk)
    assert a.orbit.mode == "swinging", a.orbit.reason
    assert a.orbit.tank_treading is True and not a.orbit.rotating
    assert a.period.source == "phi oscillation"
    # mean-crossing interpolation error <= h^2 max|y''| / (8 |y'|) = h^2 w / 8 (sinusoid,
    # crossing within 1% of the amplitude of the centre: the span mean is off the centre
    # by <= amp P / (pi span)), the period estimate 2 x that over its cycles
    w = 2 * np.pi / P
    assert abs(a.period.period - P) <= 2 * 1.01 * H ** 2 * w / 8 / a.period.cycles + 1e-9


def test_period_from_oscillation_about_the_shear_plane():
    # phi fixed, the axis rocking through the shear plane: folded theta repeats twice per
    # rocking period, the signed elevation once; the period is the rocking period P
    t = grid()
    P = 6.0
    th, ph = angles_of(tilted_axis(np.full_like(t, 60.0), 20.0 * np.sin(2 * np.pi * t / P)))
    per = ob.orbit_period(t, th, ph)
    assert per.source == "theta oscillation"
    # same mean-crossing interpolation bound as for swinging (sinusoidal elevation)
    assert abs(per.period - P) <= 2 * 1.01 * H ** 2 * (2 * np.pi / P) / 8 / per.cycles + 1e-9


def test_tumbling_shape_with_rigid_markers_vs_swinging_markers_angle():
    t = grid(60.0)
    p = jeffery_axis(t, 2.0, np.inf)
    th, ph = angles_of(p)
    beta_rigid = ob.tank_treading_angle(th, ph, rigid_markers(p, 2.0))
    # tips on the axis: beta = 0 up to round-off in arccos near 1 (~1e-6 deg)
    assert np.nanmax(beta_rigid) < 1e-5
    p2, mk = _swinging(t)
    th2, ph2 = angles_of(p2)
    beta_tt = ob.tank_treading_angle(th2, ph2, mk)
    # tips going round the shape pass through the equator: beta reaches 90 deg within
    # one sampling step of the membrane angle (pi h / P rad)
    assert np.nanmax(beta_tt) > 90.0 - np.degrees(np.pi * H / 8.0) - 1e-9


def test_intermediate_jeffery_orbit_is_precessing_and_with_tank_treading_wobbling():
    t = grid()
    p = jeffery_axis(t, 2.0, 1.0)           # theta between 45 and 63.4 deg
    th, ph = angles_of(p)
    rigid = ob.analyze_orbit(t, th, ph, rigid_markers(p, 2.0))
    assert rigid.orbit.mode == "precessing", rigid.orbit.reason
    soft = ob.analyze_orbit(t, th, ph, tank_treading_markers(p, 2.0, -0.4 * t))
    assert soft.orbit.mode == "wobbling", soft.orbit.reason
    # theta_bar_eq of a Jeffery orbit: the time mean of theta lies between its extremes
    assert np.degrees(np.arctan(1.0)) < rigid.plateau.theta_bar_eq < np.degrees(np.arctan(2.0))


def test_oscillating_swinging_off_plane_oscillating_phi():
    t = grid()
    phi = 60.0 + 10.0 * np.sin(2 * np.pi * t / 9.0)
    elev = 25.0 * np.sin(2 * np.pi * t / 9.0 + 0.7)      # oscillates about the shear plane
    p = tilted_axis(phi, elev)
    th, ph = angles_of(p)
    a = ob.analyze_orbit(t, th, ph, tank_treading_markers(p, 2.0, -np.pi * t / 9.0))
    assert a.orbit.mode == "oscillating-swinging", a.orbit.reason
    assert a.orbit.tank_treading is True


def test_drifting_theta_bar_is_unsettled():
    # drifting precession towards the vorticity axis (paper: "drifting precession"), with
    # the Jeffery-like oscillation on top; theta_bar still falls at ~0.06 deg per unit time
    t = grid()
    envelope = 70.0 * np.exp(-t / 600.0)
    th = envelope * (1.0 + 0.1 * np.sin(2 * np.pi * t / 7.85))
    ph = np.degrees(2 * np.pi * t / 15.7) % 360.0 - 180.0
    a = ob.analyze_orbit(t, th, ph)
    assert a.orbit.mode == "unsettled"
    assert not a.plateau.settled and "drift" in a.plateau.reason
    assert a.orbit.motion == "precessing"        # what it is doing meanwhile
    # the least-squares slope of theta_bar over the span [200, 300] is the derivative of the
    # smooth part's window average at the span midpoint, (70/W)(e^{-t/600} - e^{-(t-W)/600}),
    # up to (L/tau)^2/40 ~ 1e-3 (curvature) and 12 a/(w L^2) ~ 3e-4 deg/unit from the
    # ripple a <= 0.1 * 45 * 7.85/(pi * 50) of the oscillation: 2% is ample
    tm = 250.0
    expected = (70.0 / 50.0) * (np.exp(-tm / 600.0) - np.exp(-(tm - 50.0) / 600.0))
    assert abs(a.plateau.drift_rate - expected) < 0.02 * abs(expected)


def test_short_run_is_unsettled_with_reason():
    t = grid(120.0)
    th, ph = angles_of(jeffery_axis(t, 2.0, np.inf))
    pl = ob.plateau(t, th)
    assert not pl.settled and "too short" in pl.reason
    assert ob.classify_orbit(t, th, ph).mode == "unsettled"


def test_plateau_of_decaying_oscillation():
    # theta relaxes to eq with an oscillating, decaying transient, plus a steady
    # oscillation (the orbit's own) at a period incommensurate with the window
    t = grid(600.0)
    eq, D, tau, P1, A1, P2, W = 37.0, 40.0, 60.0, 9.0, 6.0, 7.3, 50.0
    th = eq + D * np.exp(-t / tau) * (1.0 + 0.5 * np.cos(2 * np.pi * t / P1)) + A1 * np.sin(2 * np.pi * t / P2)
    pl = ob.plateau(t, th, window=W)
    assert pl.settled, pl.reason
    # window average of A1 sin: |.| <= A1 P2/(pi W) (ripple); of the transient, with
    # 0.5 <= 1 + 0.5 cos <= 1.5: between 0.5 and 1.5 times D K e^{-t/tau},
    # K = (tau/W)(e^{W/tau} - 1), for t >= W
    ripple = A1 * P2 / (np.pi * W)
    K = tau / W * (np.exp(W / tau) - 1.0)
    transient = 1.5 * D * K * np.exp(-(600.0 - 100.0) / tau)   # at the span start
    err = abs(pl.theta_bar_eq - eq)
    assert err <= ripple + transient
    assert pl.uncertainty <= ripple + transient + 1e-9
    # theta_bar is within tol of theta_bar_eq for t >= t_up and outside it for t < t_low
    tol = pl.tol_deg
    t_up = tau * np.log(1.5 * D * K / (tol - ripple - err))
    t_low = tau * np.log(0.5 * D * K / (tol + ripple + err))
    assert t_low - H <= pl.t_settled <= t_up + H


def test_nan_axis_is_undefined():
    t = grid(200.0)
    nan = np.full_like(t, np.nan)
    a = ob.analyze_orbit(t, nan, nan)
    assert a.orbit.mode == "undefined"


def test_thresholds_are_documented_defaults():
    th = ob.OrbitThresholds()
    # the values the module docstring states and justifies
    assert (th.rolling_deg, th.in_plane_deg, th.rotation_deg, th.tank_treading_deg) == (10.0, 80.0, 180.0, 45.0)
    assert (th.plateau_tol_deg, th.plateau_drift_deg, th.plateau_span) == (2.0, 0.01, 100.0)
    for k in ("rolling_deg = 10", "in_plane_deg = 80", "rotation_deg = 180", "tank_treading_deg = 45",
              "plateau_tol_deg = 2", "plateau_drift_deg = 0.01", "plateau_span = 100"):
        assert k in ob.__doc__
