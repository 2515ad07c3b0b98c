"""Quadrature rules on the unit interval, for the near-field and self-triangle integrals.
"""
from __future__ import annotations

import numpy as np

__all__ = ['gauss_legendre_01']


def gauss_legendre_01(n: int):
    """Gauss-Legendre nodes and weights on [0, 1]."""
    t, w = np.polynomial.legendre.leggauss(int(n))
    return 0.5 * (t + 1.0), 0.5 * w
