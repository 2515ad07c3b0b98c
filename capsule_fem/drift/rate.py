"""Slow drift of an orbit from a short probe, and the fixed orbits of a set of probes.

Pure functions of time series (numpy arrays); nothing here reads files or runs anything.

The quantity
------------
``y(t)`` is theta (deg, the polar angle of the long axis from the vorticity axis, in
[0, 90]) by default.  On a probe it is a fast oscillation (period ``P``: half a Jeffery
period for a tumbling or precessing axis, the swinging period for a swinging one) on top
of a slow drift ``theta_bar(t)``, the paper's running average.  Its rate
``d theta_bar / dt`` as a function of ``theta_bar`` is the drift map; its zeros are the
orbits the paper's long runs end on (stable) or separate (unstable).

:func:`orbit_constant_deg` gives the alternative quantity ``atan C`` (deg) of Jeffery's
orbit constant ``C = tan(theta) sqrt(r^2 cos^2 phi + sin^2 phi) / r`` (phi from the
gradient axis y, as recorded), which is constant along a rigid spheroid's orbit, so the
fast oscillation is (nearly) divided out before averaging.  Both are 0 on the rolling
orbit and 90 on the in-plane one.

The estimator (:func:`drift_rate`)
----------------------------------
1. The transient (``t < t_discard``) is dropped.
2. The period ``P`` of the remaining oscillation is measured from its upward mean
   crossings (:func:`capsule_fem.post.orbits.oscillation_period`, on the series minus its
   trend: first the straight-line fit, then twice the slope of step 4, since a residual
   ramp shifts the crossings); no oscillation (rolling) -> ``P`` = span / ``blocks_if_flat``.
3. The kept span is cut, from its end backwards, into ``n`` whole periods; the mean of
   ``y`` over each (trapezoid rule) is a sample of ``theta_bar`` at the block's midpoint:
   averaging over a whole period removes the oscillation (to the extent it repeats).
4. A straight line through the block means (ordinary least squares): its slope is the
   rate, its standard error (from the scatter of the block means about the line) is
   ``rate_err``, and the mean of the block means is ``theta_bar`` of the sample.  The
   blocks are one period each, so consecutive blocks are treated as independent; a
   probe with fewer than 3 blocks has no error estimate (``rate_err`` = inf).

Fixed points (:func:`fixed_points`)
-----------------------------------
Samples are sorted by ``theta_bar``; a rate is *significant* when ``|rate| > k rate_err``
(``k = 2`` by default).  A fixed orbit is reported

* between two neighbouring significant samples of opposite sign: the zero of the straight
  line through them (linear interpolation), its error propagated from the two rates'
  errors; ``+`` then ``-`` is stable, ``-`` then ``+`` unstable;
* at a run of samples whose rate is zero within ``k`` errors and whose significant
  neighbours have opposite signs (a probe sitting on the orbit): ``theta_bar`` of the
  weighted line through the run and those neighbours at rate 0, clipped to the run's
  range, error from the run's spread and the line's; stability from the neighbours.  A
  run at the lowest or highest sampled theta_bar has one neighbour only: its stability
  is read from that side (``source: "zero-rate samples (one side)"``);
* every rule assumes no further zero between neighbouring samples: where the map has
  one there, it is missed (and a one-sided stability can be wrong), so sample densely
  where the rate is small;
* at 0 and 90 deg, which are orbits for every parameter by symmetry (paper, Section
  III.A: the axis along z and the axis in the shear plane), when no fixed point was found
  within ``end_tol_deg`` of them: stable when the nearest significant sample drifts
  towards them, unstable when it drifts away (``source: "symmetry"``, error 0: the
  position is exact).
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from capsule_fem.post.orbits import oscillation_period

__all__ = ["RateEstimate", "drift_rate", "orbit_constant_deg", "fixed_points", "block_means",
           "SIGNIFICANCE", "MIN_BLOCKS"]

SIGNIFICANCE = 2.0   # |rate| > 2 rate_err: a drift; else zero within the error (about 95 %)
MIN_BLOCKS = 3       # a line through 2 points has no residual, so no error estimate
BLOCKS_IF_FLAT = 6
REFINE = 2


@dataclass
class RateEstimate:
    theta_bar_deg: float     # mean of the block means
    rate_deg_per_time: float
    rate_err: float          # standard error of the slope (1 sigma)
    t_from: float
    t_to: float
    period: float            # block length (the oscillation period, or span/BLOCKS_IF_FLAT)
    oscillating: bool
    blocks: int
    block_t: list
    block_mean: list

    def to_dict(self) -> dict:
        return asdict(self)


def orbit_constant_deg(theta_deg, phi_deg, r):
    """``atan C`` in degrees of Jeffery's orbit constant for aspect ratio ``r``:
    ``C = tan(theta) sqrt(r^2 cos^2 phi + sin^2 phi) / r`` (phi from y towards x)."""
    th = np.radians(np.asarray(theta_deg, float))
    ph = np.radians(np.asarray(phi_deg, float))
    g = np.sqrt(r * r * np.cos(ph) ** 2 + np.sin(ph) ** 2) / r
    # atan(tan(th) g) without overflow at th = 90: atan2(sin th g, cos th)
    return np.degrees(np.arctan2(np.sin(th) * g, np.cos(th)))


def _trapz_mean(t, y):
    if len(t) < 2:
        return float(y[0])
    return float(np.trapezoid(y, t) / (t[-1] - t[0])) if hasattr(np, "trapezoid") \
        else float(np.trapz(y, t) / (t[-1] - t[0]))


def block_means(t, y, period):
    """Means of ``y`` over whole blocks of length ``period`` ending at ``t[-1]``:
    (block midpoints, block means); the part before the first whole block is left out.
    Samples are interpolated at the block edges."""
    t = np.asarray(t, float)
    y = np.asarray(y, float)
    n = int(math.floor((t[-1] - t[0]) / period * (1 + 1e-9)))
    mids, means = [], []
    for k in range(n):
        b = t[-1] - (n - k) * period
        e = b + period
        inside = (t > b) & (t < e)
        tt = np.concatenate([[b], t[inside], [e]])
        yy = np.concatenate([[np.interp(b, t, y)], y[inside], [np.interp(e, t, y)]])
        mids.append(0.5 * (b + e))
        means.append(_trapz_mean(tt, yy))
    return np.array(mids), np.array(means)


def drift_rate(t, y, t_discard=0.0, period=None, blocks_if_flat=BLOCKS_IF_FLAT) -> RateEstimate:
    """The slow drift of ``y(t)`` after ``t_discard`` (module docstring, steps 1-4).
    ``period``: the block length, when known; else measured."""
    t = np.asarray(t, float)
    y = np.asarray(y, float)
    ok = np.isfinite(t) & np.isfinite(y) & (t >= t_discard)
    t, y = t[ok], y[ok]
    if len(t) < 4 or t[-1] - t[0] <= 0:
        raise ValueError(f"drift_rate: fewer than 4 finite samples after t_discard = {t_discard:g}")
    span = t[-1] - t[0]
    oscillating = True
    if period is None:
        # the straight-line fit to the raw series is biased by the oscillation over a span of
        # a non-integer number of periods, and a residual ramp shifts the crossings; so the
        # period is measured again about the block fit's slope (REFINE passes)
        slope = np.polyfit(t - t[0], y, 1)[0]
        for _ in range(1 + REFINE):
            period, _ = oscillation_period(t, y - slope * (t - t[0]))
            if not math.isfinite(period) or period <= 0 or period > span / 2:
                # no oscillation to average out (rolling), or one too slow for this span
                oscillating = math.isfinite(period) and period > 0
                period = span / blocks_if_flat
                break
            bt, bm = block_means(t, y, period)
            if len(bt) < 2:
                break
            slope = np.polyfit(bt, bm, 1)[0]
    bt, bm = block_means(t, y, period)
    n = len(bt)
    if n >= 2:
        x = bt - bt.mean()
        sxx = float(np.sum(x * x))
        slope = float(np.sum(x * (bm - bm.mean())) / sxx)
        if n >= MIN_BLOCKS:
            resid = bm - bm.mean() - slope * x
            err = float(math.sqrt(np.sum(resid ** 2) / (n - 2) / sxx))
        else:
            err = math.inf
    else:
        slope, err = math.nan, math.inf
    mean = float(bm.mean()) if n else _trapz_mean(t, y)
    return RateEstimate(mean, slope, err, float(t[0]), float(t[-1]), float(period), bool(oscillating),
                        int(n), [float(v) for v in bt], [float(v) for v in bm])


# ----------------------------------------------------------------------------
# fixed points
# ----------------------------------------------------------------------------
def _sign(rate, err, k):
    if not math.isfinite(rate):
        return None
    if math.isfinite(err) and abs(rate) <= k * err:
        return 0
    return 1 if rate > 0 else -1


def _zero_between(a, b):
    """Zero of the line through samples a, b (dicts) and its propagated error."""
    x1, r1, e1 = a["theta_bar_deg"], a["rate_deg_per_time"], a["rate_err"]
    x2, r2, e2 = b["theta_bar_deg"], b["rate_deg_per_time"], b["rate_err"]
    d = r2 - r1
    x0 = x1 - r1 * (x2 - x1) / d
    # x0 = (x1 r2 - x2 r1) / (r2 - r1): partial derivatives in r1 and r2
    dx_dr1 = (x2 - x1) * r2 / d ** 2 * -1.0
    dx_dr2 = (x2 - x1) * r1 / d ** 2
    e1 = e1 if math.isfinite(e1) else 0.0
    e2 = e2 if math.isfinite(e2) else 0.0
    return x0, math.hypot(dx_dr1 * e1, dx_dr2 * e2)


def _zero_of_fit(pts):
    """theta at rate 0 of the weighted line rate = a + b theta through ``pts`` and its error."""
    x = np.array([p["theta_bar_deg"] for p in pts], float)
    r = np.array([p["rate_deg_per_time"] for p in pts], float)
    e = np.array([p["rate_err"] for p in pts], float)
    finite = np.isfinite(e) & (e > 0)
    floor = float(np.max(e[finite])) if finite.any() else 1.0   # no error estimate: the largest one
    w = 1.0 / np.where(finite, e, floor) ** 2
    A = np.vstack([np.ones_like(x), x]).T
    cov = np.linalg.pinv(A.T @ (A * w[:, None]))
    a, b = cov @ (A.T @ (w * r))
    if b == 0:
        return float(np.mean(x)), math.inf, 0.0
    x0 = -a / b
    g = np.array([-1.0 / b, a / b ** 2])          # d x0 / d(a, b)
    return float(x0), float(math.sqrt(max(g @ cov @ g, 0.0))), float(b)


def fixed_points(samples, k=SIGNIFICANCE, end_tol_deg=3.0, ends=(0.0, 90.0)) -> list[dict]:
    """Fixed orbits from drift samples (dicts with ``theta_bar_deg``, ``rate_deg_per_time``,
    ``rate_err``), see the module docstring.  Returns dicts ``theta_bar_deg``, ``err_deg``,
    ``stable``, ``source`` ("crossing" | "zero-rate samples" | "symmetry"), sorted by theta."""
    pts = sorted((p for p in samples if _sign(p["rate_deg_per_time"], p["rate_err"], k) is not None),
                 key=lambda p: p["theta_bar_deg"])
    sig = [_sign(p["rate_deg_per_time"], p["rate_err"], k) for p in pts]
    found = []
    i, n = 0, len(pts)
    while i < n:
        if sig[i] != 0:
            if i + 1 < n and sig[i + 1] != 0 and sig[i + 1] != sig[i]:
                x0, err = _zero_between(pts[i], pts[i + 1])
                found.append({"theta_bar_deg": x0, "err_deg": err, "stable": sig[i] > 0,
                              "source": "crossing"})
            i += 1
            continue
        j = i
        while j < n and sig[j] == 0:
            j += 1
        run = pts[i:j]                      # zero within the error: samples on an orbit
        left = sig[i - 1] if i > 0 else None
        right = sig[j] if j < n else None
        xs = [p["theta_bar_deg"] for p in run]
        lo, hi = min(xs), max(xs)
        source = "zero-rate samples"
        if left is not None and right is not None and left != right:
            stable = left > 0
        elif left is None and right is not None:
            stable = right < 0              # the lowest samples: measured from above only
            source = "zero-rate samples (one side)"
        elif right is None and left is not None:
            stable = left > 0               # the highest samples: measured from below only
            source = "zero-rate samples (one side)"
        else:
            i = j                           # a slow stretch between like signs: no orbit
            continue
        fit = run + ([pts[i - 1]] if i > 0 else []) + ([pts[j]] if j < n else [])
        x0, err, _ = _zero_of_fit(fit) if len(fit) >= 2 else (xs[0], math.inf, 0.0)
        if not math.isfinite(x0):
            x0 = float(np.mean(xs))
        x0 = min(max(x0, lo), hi)
        spread = 0.5 * (hi - lo)
        found.append({"theta_bar_deg": float(x0),
                      "err_deg": float(max(spread, err if math.isfinite(err) else spread)),
                      "stable": bool(stable), "source": source})
        i = j
    # the symmetric orbits at 0 and 90
    signed = [(p, s) for p, s in zip(pts, sig) if s != 0]
    measured = list(found)
    for e in ends:
        if not signed or any(abs(f["theta_bar_deg"] - e) <= end_tol_deg for f in measured):
            continue
        p, s = min(signed, key=lambda ps: abs(ps[0]["theta_bar_deg"] - e))
        between = [f for f in measured if abs(f["theta_bar_deg"] - e) < abs(p["theta_bar_deg"] - e)]
        if between:   # an orbit lies between the end and the nearest drift: simple zeros alternate
            q = min(between, key=lambda f: abs(f["theta_bar_deg"] - e))
            stable = not q["stable"]
        else:         # stable when the nearest drift goes towards the end
            stable = (s > 0) == (e > p["theta_bar_deg"])
        found.append({"theta_bar_deg": float(e), "err_deg": 0.0, "stable": bool(stable),
                      "source": "symmetry"})
    return sorted(found, key=lambda f: f["theta_bar_deg"])
