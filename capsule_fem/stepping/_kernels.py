"""Numba kernels of the per-step bookkeeping of the time loop (no meshes objects, no scenes).

Each is the fused, allocation-light counterpart of a numpy expression used once per step:

* :func:`guard_scan` -- the checks of ``dynamics.Guards.check`` (non-finite positions,
  zero-area, flipped and folded triangles, volume, area) in two passes over the triangles;
* :func:`remove_volume_flux` -- ``kinematics.remove_volume_flux`` (nodal area vectors
  a_i = (1/6) sum_t (x1 - x0) x (x2 - x0), delta = sum a.v / sum |a|, v - delta a/|a|);
* :func:`shortest_edge` -- ``Model.shortest_edge`` over a precomputed edge list;
* :func:`ab2_advance` -- the AB2 combination x + dt (b0 v + b1 v_prev) with the oscillation
  guard's velocity change v - v_prev and its two maxima (the same arithmetic as the numpy
  expressions, so the result is bitwise the same).

The numpy versions are dominated by the call overhead of a dozen small array
operations at the paper's mesh size; what each costs is measured by benchmarks/step.py
(docs/reports/performance.md).
Conventions: triangles outward CCW; c_t = (x1 - x0) x (x2 - x0) = 2 A_t n_t.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from capsule_fem.mesh.primitives import triangle_cross

# guard_scan result codes
OK, NON_FINITE, DEGENERATE, FLIPPED, FOLDED = 0, 1, 2, 3, 4


@njit(cache=True)
def guard_scan(x, tri, n_old, have_old, n_new, vn, out):
    """Checks of one step, all arrays preallocated.

    x (N, 3) new node positions; tri (M, 3); n_old (M, 3) unit normals of the previous
    positions (used when ``have_old``); n_new (M, 3) filled with the new unit normals;
    vn (N, 3) scratch (area-weighted vertex normals).  ``out`` (4,) receives
    [code, first offending triangle (or -1), number of offenders, 0]; returns (volume, area).
    The checks run in the order non-finite, degenerate, flipped, folded and stop at the first
    failing kind (as Guards.check raises at the first)."""
    n = x.shape[0]
    m = tri.shape[0]
    out[0] = OK
    out[1] = -1
    out[2] = 0
    out[3] = 0
    for i in range(n):
        if not (math.isfinite(x[i, 0]) and math.isfinite(x[i, 1]) and math.isfinite(x[i, 2])):
            out[0] = NON_FINITE
            return 0.0, 0.0
        vn[i, 0] = 0.0
        vn[i, 1] = 0.0
        vn[i, 2] = 0.0
    vol = 0.0
    area = 0.0
    amin = np.inf
    imin = -1
    nflip = 0
    iflip = -1
    for t in range(m):
        i0 = tri[t, 0]
        i1 = tri[t, 1]
        i2 = tri[t, 2]
        cx, cy, cz = triangle_cross(x, i0, i1, i2)
        two_a = math.sqrt(cx * cx + cy * cy + cz * cz)
        if not (two_a > amin):
            amin = two_a
            imin = t
        vol += x[i0, 0] * cx + x[i0, 1] * cy + x[i0, 2] * cz
        area += two_a
        for k in range(3):
            j = tri[t, k]
            vn[j, 0] += cx
            vn[j, 1] += cy
            vn[j, 2] += cz
        if two_a > 0.0:
            inv = 1.0 / two_a
            n_new[t, 0] = cx * inv
            n_new[t, 1] = cy * inv
            n_new[t, 2] = cz * inv
            if have_old:
                if n_new[t, 0] * n_old[t, 0] + n_new[t, 1] * n_old[t, 1] + n_new[t, 2] * n_old[t, 2] <= 0.0:
                    if nflip == 0:
                        iflip = t
                    nflip += 1
    if not (amin > 0.0):
        out[0] = DEGENERATE
        out[1] = imin
        return vol / 6.0, 0.5 * area
    if nflip > 0:
        out[0] = FLIPPED
        out[1] = iflip
        out[2] = nflip
        return vol / 6.0, 0.5 * area
    for i in range(n):
        s = 1.0 / math.sqrt(vn[i, 0] * vn[i, 0] + vn[i, 1] * vn[i, 1] + vn[i, 2] * vn[i, 2])
        vn[i, 0] *= s
        vn[i, 1] *= s
        vn[i, 2] *= s
    nfold = 0
    ifold = -1
    for t in range(m):
        ax = 0.0
        ay = 0.0
        az = 0.0
        for k in range(3):
            j = tri[t, k]
            ax += vn[j, 0]
            ay += vn[j, 1]
            az += vn[j, 2]
        if n_new[t, 0] * ax + n_new[t, 1] * ay + n_new[t, 2] * az <= 0.0:
            if nfold == 0:
                ifold = t
            nfold += 1
    if nfold > 0:
        out[0] = FOLDED
        out[1] = ifold
        out[2] = nfold
    return vol / 6.0, 0.5 * area


@njit(cache=True)
def ab2_advance(x, v, v_prev, dt, b0, b1, x_new, dv):
    """x_new = x + dt (b0 v + b1 v_prev) and dv = v - v_prev (flat arrays of one length);
    returns (max |dv|, max |v|)."""
    dmax = 0.0
    vmax = 0.0
    for i in range(x.shape[0]):
        x_new[i] = x[i] + dt * (b0 * v[i] + b1 * v_prev[i])
        d = v[i] - v_prev[i]
        dv[i] = d
        dmax = max(dmax, abs(d))
        vmax = max(vmax, abs(v[i]))
    return dmax, vmax


@njit(cache=True)
def ab3_weights(h, h1, h2):
    """integrators.ab3_coefficients: (c0, c1, c2), the integral over [0, h] of the parabola
    through (0, v_n), (-h1, v_{n-1}), (-h1 - h2, v_{n-2})."""
    hh = h * h
    h3 = hh * h / 3.0
    c0 = (h3 + 0.5 * (2.0 * h1 + h2) * hh + h1 * (h1 + h2) * h) / (h1 * (h1 + h2))
    c1 = -(h3 + 0.5 * (h1 + h2) * hh) / (h1 * h2)
    c2 = (h3 + 0.5 * h1 * hh) / ((h1 + h2) * h2)
    return c0, c1, c2


@njit(cache=True)
def ab3_advance(x, v, v_prev, v_prev2, c0, c1, c2, x_new, dv):
    """x_new = x + ((c0 v + c1 v_prev) + c2 v_prev2) and dv = v - v_prev (flat arrays of one
    length); returns (max |dv|, max |v|)."""
    dmax = 0.0
    vmax = 0.0
    for i in range(x.shape[0]):
        x_new[i] = x[i] + ((c0 * v[i] + c1 * v_prev[i]) + c2 * v_prev2[i])
        d = v[i] - v_prev[i]
        dv[i] = d
        dmax = max(dmax, abs(d))
        vmax = max(vmax, abs(v[i]))
    return dmax, vmax


# two-point Gauss-Legendre nodes on [0, 1] (weights 1/2): exact for the cubic Lagrange basis
_G_LO = 0.5 - 0.5 / math.sqrt(3.0)
_G_HI = 0.5 + 0.5 / math.sqrt(3.0)


@njit(cache=True)
def adams_weights(h, times, out):
    """pece.adams_weights: out[j] = the integral over [0, h] of the Lagrange basis
    polynomial of times[j] through the distinct ``times`` (at most four, relative to t_n)."""
    k = times.shape[0]
    for j in range(k):
        acc = 0.0
        for g in (_G_LO, _G_HI):
            s = g * h
            basis = 0.5
            for m in range(k):
                if m != j:
                    basis *= (s - times[m]) / (times[j] - times[m])
            acc += basis
        out[j] = h * acc


@njit(cache=True)
def pece_correct(x, v_star, v, v_prev, v_prev2, w, x_new):
    """The Adams-Moulton corrector of pece.ABM4 (flat arrays of one length): x_new = x +
    (w[0] v* + ((w[1] v + w[2] v_prev) + w[3] v_prev2)), the last term only when w has four
    weights (the three-point formula of the second step leaves it out)."""
    if w.shape[0] == 4:
        for i in range(x.shape[0]):
            x_new[i] = x[i] + (w[0] * v_star[i] + ((w[1] * v[i] + w[2] * v_prev[i]) + w[3] * v_prev2[i]))
    else:
        for i in range(x.shape[0]):
            x_new[i] = x[i] + (w[0] * v_star[i] + (w[1] * v[i] + w[2] * v_prev[i]))


@njit(cache=True)
def pece_oscillation(big, change, count, dmax, vmax, ratio):
    """pece.ABM4's oscillation guard, one step: the window (big (W,) 0/1, change (W,)
    max|v_n - v_{n-1}|, oldest first, count[0] of them in use) takes this step's change; returns
    True when the window is full, at least 60 % of it has a change > ratio max|v_n| and the
    largest of its last five changes is at least half the largest of its first five (the
    window is then emptied)."""
    w = big.shape[0]
    c = count[0]
    if c == w:
        for i in range(w - 1):
            big[i] = big[i + 1]
            change[i] = change[i + 1]
        c = w - 1
    big[c] = 1.0 if dmax > ratio * vmax else 0.0
    change[c] = dmax
    c += 1
    count[0] = c
    if c < w:
        return False
    nbig = 0.0
    first = 0.0
    last = 0.0
    for i in range(w):
        nbig += big[i]
    for i in range(5):
        first = max(first, change[i])
        last = max(last, change[w - 5 + i])
    if nbig >= 0.6 * w and last >= 0.5 * first:
        count[0] = 0
        return True
    return False


# ---------------------------------------------------------------------------------------
# The error controller of capsule_fem.stepping.control, as kernels that the Python loop
# (through control's functions) and the compiled loop (model.fast_step) both call, so the two
# choose bitwise the same steps.  Step codes: control.LIMIT_NAMES[code].
# ---------------------------------------------------------------------------------------
TOLERANCE, GROWTH, SHRINK, START, SHEAR, BENDING, MAX_DT = 0, 1, 2, 3, 4, 5, 6


@njit(cache=True, inline="always")
def _larger_norm(best, s):
    """max(best, sqrt(s)), NaN once either is NaN (a NaN row makes the whole norm NaN)."""
    r = math.sqrt(s)
    if r != r or best != best:
        return math.nan
    return r if r > best else best


@njit(cache=True)
def second_difference_rows(v, v1, v2, h1, h2):
    """max over the rows of |d2|, d2 = [(v - v1) / h1 - (v1 - v2) / h2] / (h1 + h2), for
    (rows, 3) arrays (the row norm summed in component order); NaN if any row is NaN."""
    best = 0.0
    for i in range(v.shape[0]):
        s = 0.0
        for k in range(v.shape[1]):
            d = ((v[i, k] - v1[i, k]) / h1 - (v1[i, k] - v2[i, k]) / h2) / (h1 + h2)
            s += d * d
        best = _larger_norm(best, s)
    return best


@njit(cache=True)
def error_step(d2_norm, h1, tolerance, safety):
    """control.error_step: the largest h with est(h) / h <= safety tolerance."""
    if d2_norm <= 0.0 or not math.isfinite(d2_norm):
        return math.inf if d2_norm == 0.0 else 0.0
    b = 0.5 * h1
    c = safety * tolerance / d2_norm
    return 2.0 * c / (b + math.sqrt(b * b + 4.0 * c / 3.0))


@njit(cache=True, inline="always")
def _limited(h, cap, cap_code, h_prev, grow, shrink):
    """The ratio limits [shrink, grow] x h_prev on an error-set step h, then the cap."""
    code = TOLERANCE
    if h > grow * h_prev:
        h = grow * h_prev
        code = GROWTH
    elif h < shrink * h_prev:
        h = shrink * h_prev
        code = SHRINK
    if cap <= h:
        h = cap
        code = cap_code
    return h, code


@njit(cache=True, inline="always")
def _start(cap, cap_code, h_prev, grow, start_fraction):
    """The steps before the estimate exists: START_FRACTION of the cap, then the last step."""
    if h_prev <= 0.0:
        h = start_fraction * cap
    else:
        h = min(h_prev, grow * h_prev)
    code = START
    if cap <= h:
        h = cap
        code = cap_code
    return h, code


@njit(cache=True)
def propose_step(cap, cap_code, d2_norm, have_d2, h_prev, tolerance, safety, grow, shrink, start_fraction):
    """control.propose_step with codes: (h, code); h_prev <= 0 means no previous step."""
    if h_prev <= 0.0 or not have_d2:
        return _start(cap, cap_code, h_prev, grow, start_fraction)
    return _limited(error_step(d2_norm, h_prev, tolerance, safety), cap, cap_code, h_prev, grow,
                    shrink)


# ---------------------------------------------------------------------------------------
# AB3 (control's order-3 functions): the AB4 - AB3 estimate from the third divided difference
# ---------------------------------------------------------------------------------------
@njit(cache=True, inline="always")
def _third_difference(v0, v1, v2, v3, h1, h2, h3):
    """The third divided difference of the values v0 .. v3 at 0, -h1, -h1 - h2, -h1 - h2 - h3."""
    a = (v0 - v1) / h1
    b = (v1 - v2) / h2
    c = (v2 - v3) / h3
    return ((a - b) / (h1 + h2) - (b - c) / (h2 + h3)) / (h1 + h2 + h3)


@njit(cache=True)
def third_difference_rows(v, v1, v2, v3, h1, h2, h3):
    """max over the rows of |d3|, the third divided difference of v at t_n, t_n - h1,
    t_n - h1 - h2, t_n - h1 - h2 - h3 (v, v1, v2, v3 (rows, 3)); NaN if any row is NaN."""
    best = 0.0
    for i in range(v.shape[0]):
        s = 0.0
        for k in range(v.shape[1]):
            d = _third_difference(v[i, k], v1[i, k], v2[i, k], v3[i, k], h1, h2, h3)
            s += d * d
        best = _larger_norm(best, s)
    return best


@njit(cache=True)
def error_step3(d3_norm, h1, h2, tolerance, safety):
    """control.error_step3: the largest h with est3(h) / h <= safety tolerance, i.e. the root
    of |d3| (h^3 / 4 + (2 h1 + h2) h^2 / 3 + h1 (h1 + h2) h / 2) = safety tolerance (a convex
    increasing cubic: Newton from the smallest one-term bound converges from above)."""
    if d3_norm <= 0.0 or not math.isfinite(d3_norm):
        return math.inf if d3_norm == 0.0 else 0.0
    c = safety * tolerance / d3_norm
    a2 = (2.0 * h1 + h2) / 3.0
    a1 = 0.5 * h1 * (h1 + h2)
    h = min((4.0 * c) ** (1.0 / 3.0), math.sqrt(c / a2), c / a1)
    for _ in range(60):
        g = ((0.25 * h + a2) * h + a1) * h - c
        dg = (0.75 * h + 2.0 * a2) * h + a1
        step = g / dg
        h -= step
        if step <= 1e-15 * h:
            break
    return h


# ---------------------------------------------------------------------------------------
# ABM4 (control's order-4 functions): the PECE local error from the fourth divided difference
# ---------------------------------------------------------------------------------------
@njit(cache=True)
def fourth_difference_rows(v, v1, v2, v3, v4, h1, h2, h3, h4):
    """max over the rows of |d4|, the fourth divided difference of v at t_n, t_n - h1, ...,
    t_n - h1 - h2 - h3 - h4 (v .. v4 (rows, 3)); NaN if any row is NaN."""
    best = 0.0
    for i in range(v.shape[0]):
        s = 0.0
        for k in range(v.shape[1]):
            # the difference of the third differences of (v .. v3) and (v1 .. v4)
            d4 = (_third_difference(v[i, k], v1[i, k], v2[i, k], v3[i, k], h1, h2, h3)
                  - _third_difference(v1[i, k], v2[i, k], v3[i, k], v4[i, k], h2, h3, h4)) \
                / (h1 + h2 + h3 + h4)
            s += d4 * d4
        best = _larger_norm(best, s)
    return best


@njit(cache=True, inline="always")
def pece_error_factor(h, h1, h2):
    """control.error_estimate4 / |d4|: |4 w*(h) I3(h) - I4(h)| with I3(h) = int_0^h s (s + h1)
    (s + h1 + h2) ds, I4(h) = int_0^h s (h - s) (s + h1) (s + h1 + h2) ds and w*(h) = I3(h) /
    (h (h + h1) (h + h1 + h2)), the corrector's weight of v*."""
    p = h1
    q = h1 + h2
    hh = h * h
    i3 = hh * (hh / 4.0 + (p + q) * h / 3.0 + p * q / 2.0)
    i4 = hh * h * (hh / 20.0 + (p + q) * h / 12.0 + p * q / 6.0)
    w = i3 / (h * (h + p) * (h + q))
    return abs(4.0 * w * i3 - i4)


@njit(cache=True)
def error_step4(d4_norm, h1, h2, tolerance, safety):
    """control.error_step4: the largest h with |d4| pece_error_factor(h, h1, h2) / h <=
    safety tolerance (a bracket by doubling / halving from h1, then 60 bisections: the same
    steps in every loop)."""
    if d4_norm <= 0.0 or not math.isfinite(d4_norm):
        return math.inf if d4_norm == 0.0 else 0.0
    c = safety * tolerance / d4_norm
    lo = h1
    hi = h1
    found = False
    for _ in range(200):            # the first doubling of h1 past the bound
        if pece_error_factor(hi, h1, h2) / hi > c:
            found = True
            break
        lo = hi
        hi = 2.0 * hi
    if not found:
        return math.inf
    if lo == hi:                    # h1 itself is past it: halve down to a step within it
        found = False
        for _ in range(400):
            lo = 0.5 * lo
            if pece_error_factor(lo, h1, h2) / lo <= c:
                found = True
                break
        if not found:
            return 0.0
        hi = 2.0 * lo
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if pece_error_factor(mid, h1, h2) / mid <= c:
            lo = mid
        else:
            hi = mid
    return lo


@njit(cache=True)
def propose_step_high(order, cap, cap_code, d_norm, have_d, h_prev, h_prev2, tolerance, safety, grow,
                      shrink, start_fraction):
    """control.propose_step3 (order 3: AB3, d_norm = |d3|) and control.propose_step4 (order 4:
    ABM4, |d4|) with codes: (h, code); h_prev <= 0 means no previous step."""
    if h_prev <= 0.0 or not have_d:
        return _start(cap, cap_code, h_prev, grow, start_fraction)
    if order == 4:
        h = error_step4(d_norm, h_prev, h_prev2, tolerance, safety)
    else:
        h = error_step3(d_norm, h_prev, h_prev2, tolerance, safety)
    return _limited(h, cap, cap_code, h_prev, grow, shrink)


@njit(cache=True)
def median_with(recent, count, value):
    """The median of ``value`` and the newest ``count`` entries of ``recent`` (newest first,
    at most len(recent) of them): the filtered |d3| of AB3's controller (control.AB3_MEDIAN_OF);
    an even number of values gives the mean of the middle two."""
    m = min(count, recent.shape[0]) + 1
    buf = np.empty(m)
    buf[0] = value
    for i in range(m - 1):
        buf[i + 1] = recent[i]
    buf.sort()
    if m % 2 == 1:
        return buf[m // 2]
    return 0.5 * (buf[m // 2 - 1] + buf[m // 2])


@njit(cache=True)
def push_recent(recent, count, value):
    """Put ``value`` first in ``recent`` (newest first; the oldest drops out); returns the new
    count of entries in use."""
    for i in range(recent.shape[0] - 1, 0, -1):
        recent[i] = recent[i - 1]
    recent[0] = value
    return min(count + 1, recent.shape[0])


@njit(cache=True)
def land_in_equal_steps(t, h, t_event):
    """control.land_in_equal_steps: (dt_used, lands)."""
    remaining = t_event - t
    if remaining <= h * (1.0 + 1e-12):
        return remaining, True
    n = math.ceil(remaining / h * (1.0 - 1e-12))
    return remaining / n, False
