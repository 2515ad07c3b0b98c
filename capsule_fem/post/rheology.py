"""Orbit-averaged rheology of a dilute suspension: [eta], N1, N2 with standard errors.

Input: a particle-stress series ``Sigma(t)`` (n, 3, 3), the paper's Eq. 9 per unit
volume fraction (see :func:`capsule_fem.post.shape.particle_stress`), in units of
``mu gammadot``; ``[eta] = Sigma_xy``, ``N1 = Sigma_xx - Sigma_yy``,
``N2 = Sigma_yy - Sigma_zz`` (:func:`capsule_fem.post.shape.intrinsic_viscosity_and_normal_stresses`).

Averaging (:func:`period_average`): over the largest whole number ``m`` of orbit periods
that fits in the span ending at the last sample, so that the oscillation the orbit puts
into the stress averages out exactly (an average over a fraction of a period would be
biased by up to ``A T / (pi span)`` for an oscillation of amplitude A).  The mean of each
period is the time integral of the piecewise-linear interpolant of the samples (exact
at the period boundaries, which need not be sample times); the reported mean is the
mean of the m period means, and its standard error ``std(period means, ddof=1)/sqrt(m)``
(NaN for m = 1): for a converged periodic orbit it tends to 0, a residual drift or
irregularity makes it grow.  Without a period (a steady orbit such as rolling, or an
unknown one) the span is cut into ``n_blocks`` equal blocks instead and the same
formulas are used ("blocks" in the result; the error then also contains any
oscillation that the blocks do not resolve).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from .shape import intrinsic_viscosity_and_normal_stresses

__all__ = ["Average", "interval_means", "period_average", "stress_components", "rheology_averages"]

QUANTITIES = ("intrinsic_viscosity", "N1", "N2")


@dataclass
class Average:
    """``mean`` and ``stderr`` of a series over ``count`` whole periods (``kind`` =
    "periods") or blocks (``kind`` = "blocks") of length ``length`` covering
    ``[t_from, t_to]``; ``block_means`` are the per-period (per-block) means."""

    mean: float
    stderr: float
    count: int
    kind: str
    length: float
    t_from: float
    t_to: float
    block_means: list

    def to_dict(self):
        return asdict(self)


def _cumulative(t, y):
    return np.concatenate([[0.0], np.cumsum(0.5 * np.diff(t) * (y[1:] + y[:-1]))])


def _integral_to(t, y, cum, s):
    """Int_{t0}^{s} of the piecewise-linear interpolant of (t, y), s inside [t0, t_end]."""
    k = np.clip(np.searchsorted(t, s, side="right") - 1, 0, len(t) - 2)
    ys = y[k] + (s - t[k]) / (t[k + 1] - t[k]) * (y[k + 1] - y[k])
    return cum[k] + 0.5 * (s - t[k]) * (y[k] + ys)


def interval_means(t, y, edges):
    """Means of the piecewise-linear interpolant of ``y(t)`` over the intervals
    ``[edges[i], edges[i+1]]`` (edges inside ``[t[0], t[-1]]``, increasing)."""
    t = np.asarray(t, float)
    y = np.asarray(y, float)
    e = np.asarray(edges, float)
    if len(t) < 2:
        raise ValueError("need at least 2 samples")
    if np.any(np.diff(t) <= 0):
        raise ValueError("t must be strictly increasing")
    tol = 1e-9 * max(1.0, abs(t[-1]))
    if e[0] < t[0] - tol or e[-1] > t[-1] + tol or np.any(np.diff(e) <= 0):
        raise ValueError(f"edges must increase within [{t[0]}, {t[-1]}]")
    e = np.clip(e, t[0], t[-1])
    F = _integral_to(t, y, _cumulative(t, y), e)
    return np.diff(F) / np.diff(e)


def period_average(t, y, period=None, span=None, n_blocks=5) -> Average:
    """Mean and standard error of ``y(t)`` over whole periods ending at ``t[-1]``.

    ``span``: how far back to look (default: all the data); ``period``: the orbit
    period (None/NaN: ``n_blocks`` equal blocks).  NaN samples are dropped.
    """
    t = np.asarray(t, float)
    y = np.asarray(y, float)
    ok = np.isfinite(y)
    t, y = t[ok], y[ok]
    nan = float("nan")
    if len(t) < 2:
        return Average(nan, nan, 0, "none", nan, nan, nan, [])
    avail = float(t[-1] - t[0])
    span = avail if span is None else min(float(span), avail)
    if period is not None and np.isfinite(period) and period > 0 and span >= period * (1 - 1e-9):
        m = max(1, int(np.floor(span / period * (1 + 1e-9))))
        length, kind = float(period), "periods"
    else:
        m = int(n_blocks)
        length, kind = span / m, "blocks"
    edges = t[-1] - length * np.arange(m, -1, -1)
    means = interval_means(t, y, edges)
    se = float(np.std(means, ddof=1) / np.sqrt(m)) if m > 1 else nan
    return Average(float(means.mean()), se, int(m), kind, length, float(edges[0]), float(t[-1]),
                   [float(v) for v in means])


def stress_components(particle_stress):
    """``{"intrinsic_viscosity": Sigma_xy, "N1": ..., "N2": ...}`` series from (n, 3, 3)."""
    s = np.asarray(particle_stress, float)
    if s.ndim != 3 or s.shape[1:] != (3, 3):
        raise ValueError(f"particle_stress must have shape (n, 3, 3), got {s.shape}")
    eta, n1, n2 = intrinsic_viscosity_and_normal_stresses(s)
    return dict(zip(QUANTITIES, (eta, n1, n2)))


def rheology_averages(t, particle_stress, period=None, span=None, n_blocks=5) -> dict:
    """Period averages (:func:`period_average`) of [eta], N1 and N2."""
    return {k: period_average(t, v, period, span, n_blocks)
            for k, v in stress_components(particle_stress).items()}
