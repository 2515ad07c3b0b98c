"""Orbit analysis of a capsule's long axis: theta_bar, plateaus, periods, orbit modes.

Pure functions of time series (numpy arrays); nothing here reads files or knows about
scenes.  Inputs are the diagnostics the runner records (see :mod:`capsule_fem.rundir.diagnostics`):

* ``t`` (n,), strictly increasing, units 1/gammadot;
* ``theta_deg`` (n,): polar angle of the long axis from the vorticity axis z, folded
  into [0, 90] (p and -p are the same axis); NaN where the axis is undefined
  (near-spherical shapes);
* ``phi_deg`` (n,): azimuth from y towards x, in (-180, 180]; when the axis lies in the
  shear plane the sign convention (``capsule_fem.post.shape.canonical_axis``) makes phi jump by 180
  deg every half turn, so phi is unwrapped with period 180 deg (:func:`unwrap_phi`);
* ``markers`` (n, k, 3), optional: material points; index 0 and 1 start on the two
  major-axis tips, 2.. on the equator.

Definitions
-----------
* ``theta_bar(t) = (1/t_avg) Int_{t - t_avg}^t theta dt`` with ``t_avg = 50`` (paper,
  Section III.A), computed by :func:`capsule_fem.post.shape.running_average`.
* Period (:func:`orbit_period`): for a rotating axis the Jeffery convention, the time in
  which phi advances by 360 deg (Jeffery 1922: ``T = 2 pi (r + 1/r)`` for a rigid
  spheroid); the shape, theta and the stress repeat twice in that time.  For an axis
  that does not turn over (swinging) the period of the phi oscillation, and failing
  that of the theta oscillation (of the signed elevation above the shear plane).  Near
  the vorticity axis (rolling), where phi is meaningless, the membrane's spin period
  from the markers.
* Modes (:func:`classify_orbit`), on the last window ``[t_end - t_avg, t_end]``:

  ========================  ==================================================
  ``rolling``               theta_bar < ``rolling_deg``: long axis along vorticity
  ``tumbling``              axis in the shear plane, phi turning over
  ``swinging``              axis in the shear plane, phi oscillating about a mean
  ``precessing``            axis off the plane and off the vorticity axis, phi
                            turning over, membrane moving with the shape
  ``wobbling``              as precessing, but the membrane tank-treads
  ``oscillating-swinging``  axis off the plane (oscillating about it), phi
                            oscillating about a mean
  ``unsettled``             theta_bar has not reached a plateau (:func:`plateau`)
  ``undefined``             the axis is undefined (NaN) in most of the window
  ========================  ==================================================

Thresholds (:class:`OrbitThresholds`) and why
---------------------------------------------
* ``rolling_deg = 10``: the paper's rolling attractors have theta_bar_eq = 0 and its
  wobbling ones intermediate values; for a rolling capsule the measured theta is
  discretisation noise, expected to be a few degrees at most (a polar angle is biased
  upward by noise, never below 0; not yet measured on our runs), so 10 deg leaves a
  margin on both sides.
* ``in_plane_deg = 80``: the axis is "in the shear plane" when its off-plane excursion
  ``90 - theta_5%`` (5th percentile of theta over the window) is at most 10 deg.  The
  paper's tumbling and swinging attractors sit at theta_bar_eq = 90 and its
  oscillating-swinging ones visibly below; a robust percentile, not the minimum, so one
  noisy sample does not decide.  (A rigid Jeffery orbit has theta >= 80 deg for orbit
  constant C >= tan 80 deg = 5.7.)
* ``rotation_deg = 180``: phi "turns over" when its unwrapped range over the window is at
  least 180 deg, i.e. the axis has passed through every in-plane direction at least once
  (one tumble).  A swinging capsule's phi oscillates by a few tens of degrees at most
  (Walter et al. 2011); a rigid AR = 2 spheroid turns by about 1150 deg in 50 time units.
* ``tank_treading_deg = 45``: the angle beta between the tip-to-tip marker line and the
  long axis is 0 for a body moving rigidly (the tips stay at the tips) and sweeps up to
  90 deg when the membrane rotates around the shape; the membrane tank-treads when the
  95th percentile of beta over the window exceeds the midpoint, 45 deg.  Membrane spin
  *about* the long axis (rolling) leaves the tips in place and is not detected; that is
  intended, rolling is decided by theta alone.
* Wobbling vs precessing: both precess about the vorticity axis at an intermediate
  theta.  In the paper wobbling is the soft (kB = 0.02), lambda = 1 capsule's mode
  (named after Dupont et al. 2013, who describe the membrane rotating around the shape
  in the neighbouring rolling and oscillating-swinging regimes), precessing the stiff
  (kB = 0.2), viscous (lambda >= 5) capsule's upper-branch orbit, shown with a marker on
  the major axis.  We tell them apart by the marker motion, assuming the soft capsule's
  membrane tank-treads while it wobbles; a wobbling capsule whose tips stay at the tips
  is labelled "precessing" (check this on the real kB = 0.02, Ca = 0.2 runs).
* Plateau (``plateau_tol_deg = 2``, ``plateau_drift_deg = 0.01`` per unit time over
  ``plateau_span = 100``): settled when theta_bar over the last ``plateau_span`` stays
  within +-2 deg (half-range; bounds the residual ripple of the window average, about
  ``A T / (pi t_avg)`` for a theta oscillation of amplitude A and period T) and its
  linear drift is below 0.01 deg per unit time (below 1 deg over the span).  2 deg is a
  choice, small against the 0-90 deg range the attractors span; revisit it with the
  real runs (``--tol-deg``, ``--span`` of ``capsule-fem analyze``).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

from .shape import running_average

__all__ = [
    "T_AVG", "MODES", "OrbitThresholds", "Plateau", "Period", "OrbitMode", "OrbitAnalysis",
    "fill_nan", "theta_bar", "axis_vectors", "unwrap_phi", "crossing_times", "plateau",
    "rotation_period", "spin_period", "oscillation_period", "orbit_period", "spacing_stderr", "tank_treading_angle",
    "window_features", "classify_orbit", "analysis_span", "analyze_orbit",
]

T_AVG = 50.0
MODES = ("rolling", "wobbling", "oscillating-swinging", "swinging", "tumbling",
         "precessing", "unsettled", "undefined")


@dataclass(frozen=True)
class OrbitThresholds:
    """Classification and plateau thresholds (degrees, time units 1/gammadot);
    the module docstring gives the reason for each default."""

    rolling_deg: float = 10.0
    in_plane_deg: float = 80.0
    rotation_deg: float = 180.0
    tank_treading_deg: float = 45.0
    plateau_tol_deg: float = 2.0
    plateau_drift_deg: float = 0.01
    plateau_span: float = 100.0
    min_defined_fraction: float = 0.5


# ----------------------------------------------------------------------------
# basic series
# ----------------------------------------------------------------------------
def fill_nan(t, y):
    """``y`` with NaN samples replaced by linear interpolation in ``t`` (constant beyond
    the ends); all-NaN input is returned unchanged."""
    t = np.asarray(t, float)
    y = np.asarray(y, float).copy()
    ok = np.isfinite(y)
    if ok.all() or not ok.any():
        return y
    y[~ok] = np.interp(t[~ok], t[ok], y[ok])
    return y


def theta_bar(t, theta_deg, window=T_AVG):
    """Running average of theta over the trailing ``window`` (paper Section III.A);
    NaN samples are interpolated first.  Before one full window has elapsed the average
    covers what is available (see :func:`capsule_fem.post.shape.running_average`)."""
    return running_average(t, fill_nan(t, theta_deg), window)


def axis_vectors(theta_deg, phi_deg):
    """Unit long-axis vectors ``p = (sin th sin ph, sin th cos ph, cos th)``, (n, 3)."""
    th, ph = np.radians(np.asarray(theta_deg, float)), np.radians(np.asarray(phi_deg, float))
    return np.stack([np.sin(th) * np.sin(ph), np.sin(th) * np.cos(ph), np.cos(th)], axis=-1)


def unwrap_phi(phi_deg):
    """phi made continuous: unwrapped with period 180 deg (p ~ -p; the in-plane sign
    convention jumps by 180, the general one by 360, both multiples of 180).  NaN
    samples stay NaN and are skipped.  Valid while phi moves by less than 90 deg between
    samples, which fails only near theta = 0 where phi is meaningless anyway."""
    phi = np.asarray(phi_deg, float)
    out = np.full_like(phi, np.nan)
    ok = np.isfinite(phi)
    if ok.any():
        out[ok] = np.unwrap(phi[ok], period=180.0)
    return out


def crossing_times(t, y, level, direction=+1):
    """Times at which the piecewise-linear ``y(t)`` crosses ``level`` upwards
    (``direction=+1``) or downwards (-1), by linear interpolation (NaN samples dropped)."""
    t = np.asarray(t, float)
    y = np.asarray(y, float)
    ok = np.isfinite(y)
    t, y = t[ok], (y[ok] - level) * direction
    i = np.nonzero((y[:-1] < 0.0) & (y[1:] >= 0.0))[0]
    return t[i] + (-y[i]) / (y[i + 1] - y[i]) * (t[i + 1] - t[i])


def _last(t, *arrays, span):
    sel = np.asarray(t) >= np.asarray(t)[-1] - span * (1.0 + 1e-12)
    return [np.asarray(a)[sel] for a in (t, *arrays)]


def _time_mean(t, y):
    ok = np.isfinite(y)
    t, y = t[ok], y[ok]
    if len(t) < 2:
        return float(y[0]) if len(y) else float("nan")
    return float(np.trapezoid(y, t) / (t[-1] - t[0]))


# ----------------------------------------------------------------------------
# plateau of theta_bar
# ----------------------------------------------------------------------------
@dataclass
class Plateau:
    """Whether theta_bar has settled and where (degrees, time 1/gammadot).

    ``theta_bar_eq``: time mean of theta_bar over the last ``span`` (NaN when not
    settled; the mean is still in ``theta_bar_span_mean`` if the span was available);
    ``uncertainty``: the half-range of theta_bar over that span (it contains the ripple
    and the drift within the span; NaN when not settled); ``drift_rate``: slope of a
    linear fit to theta_bar over the span, deg per unit time; ``t_settled``: the time
    after which theta_bar (full-window averages only) stays within ``tol_deg`` of
    theta_bar_eq (None when not settled); ``theta_bar_last``: theta_bar at the last
    sample; ``reason``: why not settled ("" when settled).
    """

    settled: bool
    theta_bar_eq: float
    uncertainty: float
    drift_rate: float
    t_settled: float | None
    theta_bar_last: float
    theta_bar_span_mean: float
    span: float
    tol_deg: float
    reason: str = ""

    def to_dict(self):
        return asdict(self)


def plateau(t, theta_deg, window=T_AVG, span=None, tol_deg=None, max_drift_rate=None,
            thresholds: OrbitThresholds = OrbitThresholds()) -> Plateau:
    """Detect a plateau of theta_bar over the last ``span`` time units (default
    ``thresholds.plateau_span``); the data must reach back ``window + span`` so that
    every theta_bar in the span is a full-window average."""
    span = thresholds.plateau_span if span is None else float(span)
    tol = thresholds.plateau_tol_deg if tol_deg is None else float(tol_deg)
    rate_max = thresholds.plateau_drift_deg if max_drift_rate is None else float(max_drift_rate)
    t = np.asarray(t, float)
    th = np.asarray(theta_deg, float)
    nan = float("nan")
    if len(t) < 3 or not np.isfinite(th).any():
        return Plateau(False, nan, nan, nan, None, nan, nan, span, tol,
                       "no defined theta" if len(t) >= 3 else "fewer than 3 records")
    tb = theta_bar(t, th, window)
    last = float(tb[-1])
    if t[-1] - t[0] < window + span - 1e-9 * max(1.0, t[-1]):
        need = t[0] + window + span
        return Plateau(False, nan, nan, nan, None, last, nan, span, tol,
                       f"too short: theta_bar needs t >= {need:g} (window {window:g} + span {span:g}), "
                       f"the run reaches {t[-1]:g}")
    ts, tbs = _last(t, tb, span=span)
    mean = _time_mean(ts, tbs)
    half_range = 0.5 * float(tbs.max() - tbs.min())
    rate = float(np.polyfit(ts - ts[0], tbs, 1)[0]) if len(ts) > 2 else 0.0
    reasons = []
    if half_range > tol:
        reasons.append(f"theta_bar varies by +-{half_range:.3g} deg over the last {span:g} (> {tol:g})")
    if abs(rate) > rate_max:
        reasons.append(f"theta_bar drifts at {rate:.3g} deg per unit time (|rate| > {rate_max:g})")
    settled = not reasons
    t_settled = None
    if settled:
        full = t >= t[0] + window - 1e-12
        tf, tbf = t[full], tb[full]
        out = np.nonzero(np.abs(tbf - mean) > tol)[0]
        t_settled = float(tf[0]) if len(out) == 0 else float(tf[min(out[-1] + 1, len(tf) - 1)])
    return Plateau(settled, mean if settled else nan, half_range if settled else nan, rate,
                   t_settled, last, mean, span, tol, "; ".join(reasons))


# ----------------------------------------------------------------------------
# periods
# ----------------------------------------------------------------------------
@dataclass
class Period:
    """``period`` (1/gammadot, NaN if none found), ``source`` ("phi rotation",
    "phi oscillation", "theta oscillation", "membrane spin" or "none"), ``cycles``:
    number of whole periods the estimate spans; ``stderr``: the standard error of
    ``period`` (:func:`spacing_stderr`; NaN with fewer than three crossings)."""

    period: float
    source: str
    cycles: float
    stderr: float = float("nan")

    def to_dict(self):
        return asdict(self)


def spacing_stderr(levels, times) -> float:
    """Standard error of the end-to-end spacing ``(t_b - t_a) / (k_b - k_a)`` of crossing
    times ``times`` at integer levels ``levels`` (the period estimates of this module).

    Model: ``t_k = t_0 + k T + e_k`` with independent errors e_k of one standard deviation
    eps (the interpolated crossing's error, the orbit's irregularity, a slow drift of T);
    then the end-to-end estimate has the standard error ``sqrt(2) eps / (k_b - k_a)``, and
    eps is estimated by the residuals of the least-squares line through (k, t_k) (n - 2
    degrees of freedom).  NaN with fewer than three crossings."""
    k = np.asarray(levels, float)
    tk = np.asarray(times, float)
    if len(k) < 3 or k[-1] == k[0]:
        return float("nan")
    res = tk - np.polyval(np.polyfit(k, tk, 1), k)
    eps = np.sqrt(np.sum(res ** 2) / (len(k) - 2))
    return float(np.sqrt(2.0) * eps / abs(k[-1] - k[0]))


def _level_crossings(t, angle, step):
    """(levels k, times) of the upward crossings of ``k * step`` by a turning angle (deg),
    one time per level (the mean of repeated crossings: noise may cross a level more than
    once)."""
    t = np.asarray(t, float)
    a = np.asarray(angle, float)
    ok = np.isfinite(a)
    t, a = t[ok], a[ok]
    if len(t) < 2:
        return [], []
    a = a if a[-1] >= a[0] else -a
    k0, k1 = int(np.ceil(a.min() / step)), int(np.floor(a.max() / step))
    ks, times = [], []
    for k in range(k0, k1 + 1):
        c = crossing_times(t, a, step * k, +1)
        if len(c):
            ks.append(k)
            times.append(float(c.mean()))
    return ks, times


def _end_to_end(levels, times):
    """(spacing, levels spanned) of crossing times at integer levels, the estimate whose
    standard error :func:`spacing_stderr` gives; (NaN, 0) with fewer than two."""
    if len(times) < 2:
        return float("nan"), 0
    span = levels[-1] - levels[0]
    return (times[-1] - times[0]) / span, span


def rotation_period(t, phi_unwrapped):
    """Jeffery period from a turning axis: ``2 x`` the mean time between successive
    crossings of the levels ``phi = 0 mod 180`` (axis in the vorticity-gradient plane,
    where a Jeffery orbit turns fastest and phi'' = 0, so linear interpolation of the
    crossing time is most accurate).  Returns ``(period, half_turns)``; NaN if fewer
    than two crossings."""
    return _rotation(*_level_crossings(t, phi_unwrapped, 180.0))[:2]


def _rotation(levels, times):
    """(period, half turns, standard error) of :func:`rotation_period` from its crossings of
    the 180-degree levels: twice their end-to-end spacing."""
    half, n = _end_to_end(levels, times)
    return 2.0 * half, n, 2.0 * spacing_stderr(levels, times)


def spin_period(t, markers):
    """Period of the membrane's rotation about the vorticity axis, from the azimuth (in
    the x-y plane) of equator marker 2 about the midpoint of the tip markers: the
    rolling capsule's period (4 pi for a rigid body spinning at 1/2).  Returns
    ``(period, turns)``."""
    return _end_to_end(*_spin_crossings(t, markers))


def _spin_crossings(t, markers):
    """(levels, times) of :func:`spin_period`: the 360-degree crossings of the unwrapped
    azimuth of equator marker 2 about the tips' midpoint; none for markers not (n, k >= 3, 3)."""
    m = np.asarray(markers, float)
    if m.ndim != 3 or m.shape[1] < 3:
        return [], []
    d = m[:, 2] - 0.5 * (m[:, 0] + m[:, 1])
    return _level_crossings(t, np.unwrap(np.degrees(np.arctan2(d[:, 0], d[:, 1])), period=360.0), 360.0)


def _finite(t, y):
    y = np.asarray(y, float)
    ok = np.isfinite(y)
    return np.asarray(t, float)[ok], y[ok]


def oscillation_period(t, y, hysteresis=0.25):
    """Period of an oscillation about its mean: mean spacing of the upward mean
    crossings, a crossing counting only after ``y`` has been below
    ``mean - hysteresis * half_amplitude`` (noise does not add crossings).  Returns
    ``(period, cycles)``; NaN if fewer than two crossings or no oscillation."""
    keep = _oscillation_crossings(*_finite(t, y), hysteresis)
    return _end_to_end(range(len(keep)), keep)


def _oscillation_crossings(t, y, hysteresis=0.25):
    """The upward mean crossings that :func:`oscillation_period` counts (one per cycle)."""
    if len(t) < 4:
        return []
    m = _time_mean(t, y)
    lo, hi = np.percentile(y, [2.0, 98.0])
    half_amp = 0.5 * (hi - lo)
    if not half_amp > 1e-9 * max(1.0, abs(m)):
        return []
    c = crossing_times(t, y, m, +1)
    idx = np.searchsorted(t, c)          # sample just after each crossing
    low = y < m - hysteresis * half_amp
    keep, last_i = [], 0
    for ci, i in zip(c, idx):
        # count a crossing only if y went low since the last counted one (or the start)
        if low[last_i:i].any():
            keep.append(ci)
            last_i = i
    return keep


def _elevation(theta_deg, phi_deg):
    """Signed elevation of the axis above the shear plane (deg), with the sign of p made
    continuous from sample to sample (p ~ -p), so an axis oscillating about the plane
    gives a signal oscillating about 0 at its own period (folded theta would show twice
    the frequency)."""
    p = axis_vectors(theta_deg, phi_deg)
    ok = np.isfinite(p).all(axis=1)
    q = p[ok].copy()
    if len(q) > 1:
        # flip sample i when it points away from sample i-1 (relative to the
        # canonical signs), accumulating the flips
        rel = np.where(np.einsum("ij,ij->i", q[1:], q[:-1]) < 0, -1.0, 1.0)
        q[1:] *= np.cumprod(rel)[:, None]
    out = np.full(len(p), np.nan)
    out[ok] = np.degrees(np.arcsin(np.clip(q[:, 2], -1.0, 1.0)))
    return out


def orbit_period(t, theta_deg, phi_deg, span=None, thresholds: OrbitThresholds = OrbitThresholds(),
                 markers=None) -> Period:
    """Orbit period over the last ``span`` (default: all the data).

    Near the vorticity axis (mean theta below ``rolling_deg``) phi is meaningless, so
    the period is the membrane's spin period from the markers (:func:`spin_period`,
    "membrane spin"; none without markers).  Otherwise from phi if it turns over
    (Jeffery convention, 360 deg), else from the phi oscillation, else from the
    oscillation of the axis' elevation above the shear plane ("theta oscillation").
    """
    t = np.asarray(t, float)
    if span is not None:
        if markers is not None:
            t, theta_deg, phi_deg, markers = _last(t, theta_deg, phi_deg, markers, span=span)
        else:
            t, theta_deg, phi_deg = _last(t, theta_deg, phi_deg, span=span)
    th = np.asarray(theta_deg, float)
    if np.isfinite(th).any() and _time_mean(t, fill_nan(t, th)) < thresholds.rolling_deg:
        if markers is not None:
            ks, times = _spin_crossings(t, markers)          # spin_period's crossings
            T, n = _end_to_end(ks, times)
            if np.isfinite(T):
                return Period(T, "membrane spin", float(n), spacing_stderr(ks, times))
        return Period(float("nan"), "none", 0.0)
    phu = unwrap_phi(phi_deg)
    if np.isfinite(phu).any() and np.nanmax(phu) - np.nanmin(phu) >= thresholds.rotation_deg:
        T, n, stderr = _rotation(*_level_crossings(t, phu, 180.0))   # rotation_period's
        if np.isfinite(T):
            return Period(T, "phi rotation", n / 2.0, stderr)
    for source, y in (("phi oscillation", phu), ("theta oscillation", None)):
        if y is None:
            y = _elevation(theta_deg, phi_deg)
        keep = _oscillation_crossings(*_finite(t, y))     # oscillation_period's crossings
        T, n = _end_to_end(range(len(keep)), keep)
        if np.isfinite(T):
            return Period(T, source, float(n), spacing_stderr(range(len(keep)), keep))
    return Period(float("nan"), "none", 0.0)


# ----------------------------------------------------------------------------
# membrane motion
# ----------------------------------------------------------------------------
def tank_treading_angle(theta_deg, phi_deg, markers):
    """Angle beta (deg, in [0, 90]) between the line through the two tip markers
    (``markers[:, 0] - markers[:, 1]``) and the long axis; 0 while the tips stay at the
    tips, sweeping to 90 as the membrane rotates around the shape.  NaN where the axis
    is undefined."""
    m = np.asarray(markers, float)
    if m.ndim != 3 or m.shape[1] < 2 or m.shape[2] != 3:
        raise ValueError(f"markers must have shape (n, k >= 2, 3), got {m.shape}")
    d = m[:, 0] - m[:, 1]
    p = axis_vectors(theta_deg, phi_deg)
    c = np.abs(np.einsum("ij,ij->i", d, p)) / np.linalg.norm(d, axis=1)
    return np.degrees(np.arccos(np.clip(c, 0.0, 1.0)))


# ----------------------------------------------------------------------------
# classification
# ----------------------------------------------------------------------------
def window_features(t, theta_deg, phi_deg, markers=None, window=T_AVG):
    """The quantities the classification uses, over the last ``window``."""
    tw, thw, phw = _last(t, theta_deg, phi_deg, span=window)
    ok = np.isfinite(thw)
    feats = {"window_from": float(tw[0]), "window_to": float(tw[-1]),
             "defined_fraction": float(ok.mean()) if len(ok) else 0.0}
    if ok.sum() < 2:
        return feats
    th = thw[ok]
    p05, p95 = np.percentile(th, [5.0, 95.0])
    phu = unwrap_phi(phw)
    feats.update({
        "theta_mean": _time_mean(tw, fill_nan(tw, thw)),
        "theta_p05": float(p05), "theta_p95": float(p95),
        "theta_amplitude": float(0.5 * (p95 - p05)),
        "off_plane_excursion": float(90.0 - p05),
        "phi_range": float(np.nanmax(phu) - np.nanmin(phu)),
        "phi_net_change": float(phu[np.isfinite(phu)][-1] - phu[np.isfinite(phu)][0]),
        # the in-plane direction of an unoriented axis is defined modulo 180 deg
        "phi_mean_mod180": float((_time_mean(tw, fill_nan(tw, phu)) + 90.0) % 180.0 - 90.0),
    })
    if markers is not None:
        mw = _last(t, np.asarray(markers, float), span=window)[1]
        beta = tank_treading_angle(thw, phw, mw)
        if np.isfinite(beta).any():
            feats["tip_marker_angle_p95"] = float(np.nanpercentile(beta, 95.0))
            feats["tip_marker_angle_max"] = float(np.nanmax(beta))
    return feats


@dataclass
class OrbitMode:
    """``mode`` (one of :data:`MODES`); ``motion``: the same classification ignoring
    whether theta_bar has settled (so an unsettled run still says what it is doing);
    ``tank_treading``: True/False, or None without markers; ``features``: the numbers
    behind the decision; ``reason``: one line."""

    mode: str
    motion: str
    tank_treading: bool | None
    rotating: bool | None
    in_plane: bool | None
    features: dict = field(default_factory=dict)
    reason: str = ""

    def to_dict(self):
        return asdict(self)


def _classify_features(f, th: OrbitThresholds):
    if f.get("defined_fraction", 0.0) < th.min_defined_fraction or "theta_mean" not in f:
        return "undefined", None, None, None, (
            f"long axis undefined in {100 * (1 - f.get('defined_fraction', 0.0)):.0f}% of the window")
    tt = None
    if "tip_marker_angle_p95" in f:
        tt = f["tip_marker_angle_p95"] >= th.tank_treading_deg
    rotating = f["phi_range"] >= th.rotation_deg
    in_plane = f["theta_p05"] >= th.in_plane_deg
    if f["theta_mean"] < th.rolling_deg:
        return "rolling", tt, rotating, in_plane, f"theta_bar {f['theta_mean']:.3g} < {th.rolling_deg:g} deg"
    if in_plane:
        mode = "tumbling" if rotating else "swinging"
        why = (f"theta_5% {f['theta_p05']:.3g} >= {th.in_plane_deg:g} deg (in the shear plane), phi "
               + (f"turns ({f['phi_range']:.4g} deg)" if rotating else f"oscillates (range {f['phi_range']:.3g} deg)")
               + {True: ", membrane tank-treads", False: ", tips stay at the tips", None: ""}[tt])
        return mode, tt, rotating, in_plane, why
    if rotating:
        mode = "wobbling" if tt else "precessing"
        why = (f"theta_5% {f['theta_p05']:.3g} < {th.in_plane_deg:g} deg, phi turns ({f['phi_range']:.4g} deg), "
               + ("membrane tank-treads" if tt else "membrane moves with the shape" if tt is False
                  else "no markers: taken as rigid-like"))
        return mode, tt, rotating, in_plane, why
    return "oscillating-swinging", tt, rotating, in_plane, (
        f"theta_5% {f['theta_p05']:.3g} < {th.in_plane_deg:g} deg (off the plane), phi oscillates "
        f"(range {f['phi_range']:.3g} deg)")


def classify_orbit(t, theta_deg, phi_deg, markers=None, window=T_AVG, plateau_result: Plateau | None = None,
                   thresholds: OrbitThresholds = OrbitThresholds()) -> OrbitMode:
    """Orbit mode of the last ``window`` (module docstring for the rules and thresholds).
    ``plateau_result`` (default: computed) decides "unsettled"."""
    f = window_features(t, theta_deg, phi_deg, markers, window)
    motion, tt, rot, inpl, why = _classify_features(f, thresholds)
    pl = plateau(t, theta_deg, window, thresholds=thresholds) if plateau_result is None else plateau_result
    mode = motion
    if motion != "undefined" and not pl.settled:
        mode, why = "unsettled", f"{pl.reason} (motion in the last window: {motion}; {why})"
    return OrbitMode(mode, motion, tt, rot, inpl, f, why)


@dataclass
class OrbitAnalysis:
    plateau: Plateau
    orbit: OrbitMode
    period: Period
    window: float
    analysis_from: float
    analysis_to: float

    def to_dict(self):
        return {"window": self.window, "analysis_from": self.analysis_from, "analysis_to": self.analysis_to,
                "plateau": self.plateau.to_dict(), "orbit": self.orbit.to_dict(), "period": self.period.to_dict()}


def analysis_span(t, pl: Plateau, window=T_AVG):
    """The stretch of the run that represents the final orbit: from ``t_settled`` on if
    settled (at least one window), else the last window."""
    t = np.asarray(t, float)
    span = window
    if pl.settled and pl.t_settled is not None:
        span = max(window, float(t[-1] - pl.t_settled))
    return min(span, float(t[-1] - t[0]))


def analyze_orbit(t, theta_deg, phi_deg, markers=None, window=T_AVG,
                  thresholds: OrbitThresholds = OrbitThresholds()) -> OrbitAnalysis:
    """Plateau, mode and period of a run's orientation series (see the module docstring)."""
    t = np.asarray(t, float)
    if t.ndim != 1 or len(t) < 2 or np.any(np.diff(t) <= 0):
        raise ValueError("t must be 1-D, strictly increasing, with at least 2 samples")
    pl = plateau(t, theta_deg, window, thresholds=thresholds)
    om = classify_orbit(t, theta_deg, phi_deg, markers, window, pl, thresholds)
    span = analysis_span(t, pl, window)
    per = orbit_period(t, theta_deg, phi_deg, span=span, thresholds=thresholds, markers=markers)
    return OrbitAnalysis(pl, om, per, float(window), float(t[-1] - span), float(t[-1]))
