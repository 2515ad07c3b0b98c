"""Test helper: minus the gradient of a membrane's total energy by central differences."""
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
