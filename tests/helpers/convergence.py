"""Observed order of convergence, one definition for the whole suite.

Convention.  ``h`` is the discretisation parameter that goes to zero: a mesh size (edge
length, or the nominal ``2**-level`` when each subdivision halves the edges) or a time
step.  ``err`` is a positive error measured at each ``h``.  If ``err ~ C h**p`` then

    log err = p log h + log C,

and the *observed order* is the least-squares slope ``p`` of ``log err`` against
``log h`` over all the points (an EOC fit, as pytential's EOC recorder does; docs/theory.md
"How we test").  A positive ``p`` means the error falls as ``h`` falls; ``p = 2`` is
second order.  The order of ``h`` in the sequence does not matter.  With two points the
fit is the two-point order ``log(e0/e1) / log(h0/h1)`` (``log2(e0/e1)`` when h halves).

``local_orders`` gives the two-point orders of consecutive pairs (a pre-asymptotic fit
shows as local orders that still drift).  ``assert_order`` and ``assert_order_above``
assert on the fitted order and, on failure, print the table of h, error and local order
together with the reason for the tolerance, which each test cites.
"""
import numpy as np


def observed_order(h, err):
    """Least-squares slope of ``log(err)`` against ``log(h)`` (the observed order p of
    ``err ~ C h**p``); ``h`` and ``err`` are sequences of the same length >= 2."""
    h, err = _arrays(h, err)
    return float(np.polyfit(np.log(h), np.log(err), 1)[0])


def local_orders(h, err):
    """Two-point orders ``log(err[i] / err[i+1]) / log(h[i] / h[i+1])`` of consecutive
    pairs (length ``len(h) - 1``)."""
    h, err = _arrays(h, err)
    return np.log(err[:-1] / err[1:]) / np.log(h[:-1] / h[1:])


def order_table(h, err):
    """The h / error / local-order table, one row per point, as text."""
    h, err = _arrays(h, err)
    with np.errstate(divide="ignore", invalid="ignore"):
        loc = local_orders(h, err)
    rows = ["%14s %14s %12s" % ("h", "error", "local order")]
    for i, (hi, ei) in enumerate(zip(h, err)):
        rows.append("%14.6g %14.6g %12s" % (hi, ei, "" if i == 0 else "%.3f" % loc[i - 1]))
    return "\n".join(rows)


def assert_order(h, err, expected, tol, reason):
    """Assert ``|p - expected| < tol`` for the observed order p; returns p.

    ``reason`` says where ``expected`` and ``tol`` come from (printed on failure with the
    table of h, error and local orders)."""
    p = observed_order(h, err)
    assert abs(p - expected) < tol, _message(h, err, p, f"expected {expected} +- {tol}", reason)
    return p


def assert_order_above(h, err, minimum, reason):
    """Assert ``p > minimum`` for the observed order p (a lower bound: the order is at
    least that, faster convergence passes); returns p.  ``reason`` as for assert_order."""
    p = observed_order(h, err)
    assert p > minimum, _message(h, err, p, f"expected > {minimum}", reason)
    return p


def _arrays(h, err):
    h, err = np.asarray(h, float), np.asarray(err, float)
    if h.shape != err.shape or h.ndim != 1 or len(h) < 2:
        raise ValueError(f"h and err must be 1-d of the same length >= 2, got {h.shape} and {err.shape}")
    return h, err


def _message(h, err, p, want, reason):
    return f"observed order {p:.3f}, {want} ({reason})\n{order_table(h, err)}"
