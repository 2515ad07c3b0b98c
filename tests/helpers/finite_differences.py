"""Central differences, the oracle of the tests that check a derivative.

``minus_energy_gradient``: minus the gradient of a membrane's total energy (the
variational nodal forces); ``central_difference``: the derivative of any function along a
direction.  Both are second order: truncation error ~ h^2 |f'''|, round-off ~ eps |f| / h.
"""
import numpy as np


def minus_energy_gradient(membrane, x, h=1e-6):
    """-dE/dx (N, 3) of ``membrane.energy(x)["total"]`` by central differences of step h."""
    G = np.empty_like(x)
    for i in range(x.shape[0]):
        for k in range(3):
            xp = x.copy()
            xp[i, k] += h
            xm = x.copy()
            xm[i, k] -= h
            G[i, k] = -(membrane.energy(xp)["total"] - membrane.energy(xm)["total"]) / (2 * h)
    return G


def central_difference(f, x, direction, h):
    """``(f(x + h d) - f(x - h d)) / (2 h)``: the derivative of f at x along ``d``
    (not normalised: d/ds f(x + s d) at s = 0)."""
    return (f(x + h * direction) - f(x - h * direction)) / (2 * h)
