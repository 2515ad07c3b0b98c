"""Membrane strain-energy laws as pure functions of the principal stretches.

Conventions
-----------
* Units: G = 1 (moduli, energy densities and tensions are in units of the shear
  modulus G; the runner rescales by the capillary number).
* ``l1, l2`` are the principal stretch ratios; the invariants are (paper Eq. 3)
  ``I1 = l1^2 + l2^2 - 2`` and ``I2 = l1^2 l2^2 - 1 = J^2 - 1`` with ``J = l1 l2``
  the area ratio (deformed / reference).
* ``energy_density`` is W, the strain energy per unit REFERENCE area.
* ``tensions`` are the principal Cauchy tensions, force per unit DEFORMED length:
  ``T1 = (1/l2) dW/dl1``, ``T2 = (1/l1) dW/dl2``.  In terms of the invariant
  derivatives W1 = dW/dI1, W2 = dW/dI2 this is
  ``T1 = 2 (l1/l2) (W1 + l2^2 W2)`` and symmetrically for T2.
* ``d2W_dI2`` gives the second derivatives (W11, W12, W22) of W(I1, I2), which the
  tangent stiffness (:mod:`capsule_fem.membrane.tangent`) needs.
* Every function is vectorised over numpy arrays (broadcasting) and knows nothing
  of meshes.  ``kernel_code`` / ``kernel_params`` describe the law to the Numba
  kernels in :mod:`capsule_fem.membrane._kernels`, which evaluate the same formulas.

Small-strain moduli (G = 1): ``shear_modulus`` (= 1 for the elastic laws) and
``area_modulus`` K, defined by the isotropic tension T = K (J - 1) + O((J-1)^2)
under small equibiaxial stretch: K = 1 + 2C for Skalak, K = 3 for neo-Hookean.
"""
from __future__ import annotations

import numpy as np

__all__ = ["MembraneLaw", "Skalak", "NeoHookean", "Tension", "invariants"]

# codes understood by the Numba kernels (see _membrane_kernels._dW_dI)
SKALAK, NEO_HOOKEAN, TENSION = 0, 1, 2


def invariants(l1, l2):
    """(I1, I2) of paper Eq. 3 from the principal stretches."""
    l1 = np.asarray(l1, float)
    l2 = np.asarray(l2, float)
    return l1 * l1 + l2 * l2 - 2.0, l1 * l1 * l2 * l2 - 1.0


def _zero(I1, I2):
    """Zeros broadcast to the invariants' shape (constant second derivatives as arrays)."""
    return 0.0 * (np.asarray(I1, float) + np.asarray(I2, float))


class MembraneLaw:
    """Base: a strain energy W(I1, I2) per reference area; subclasses give W and
    its invariant derivatives, the tensions follow generically."""

    kernel_code: int = -1
    shear_modulus: float = 1.0
    area_modulus: float = np.nan
    #: True when the law resists in-plane shear (material nodes are meaningful)
    elastic: bool = True

    @property
    def kernel_params(self) -> np.ndarray:
        return np.zeros(1)

    # --- to be provided -------------------------------------------------------
    def energy_invariants(self, I1, I2):  # pragma: no cover - abstract
        raise NotImplementedError

    def dW_dI(self, I1, I2):  # pragma: no cover - abstract
        """(dW/dI1, dW/dI2)."""
        raise NotImplementedError

    def d2W_dI2(self, I1, I2):  # pragma: no cover - abstract
        """Second derivatives (W11, W12, W22) = (d2W/dI1^2, d2W/dI1 dI2, d2W/dI2^2) of the
        energy per reference area W(I1, I2), G units, arrays broadcast like I1 and I2.
        They enter the tangent stiffness (:mod:`capsule_fem.membrane.tangent`)."""
        raise NotImplementedError

    # --- generic ---------------------------------------------------------------
    def energy_density(self, l1, l2):
        """W per unit reference area (G units)."""
        return self.energy_invariants(*invariants(l1, l2))

    def tensions(self, l1, l2):
        """Principal Cauchy tensions (T1, T2) per deformed length (G units)."""
        l1 = np.asarray(l1, float)
        l2 = np.asarray(l2, float)
        W1, W2 = self.dW_dI(*invariants(l1, l2))
        T1 = 2.0 * (l1 / l2) * (W1 + l2 * l2 * W2)
        T2 = 2.0 * (l2 / l1) * (W1 + l1 * l1 * W2)
        return T1, T2

    def __repr__(self):
        return f"{type(self).__name__}()"


class Skalak(MembraneLaw):
    """Skalak et al. (1973), paper Eq. 2: W = (1/4)[I1^2 + 2 I1 - 2 I2 + C I2^2].

    T1 = (l1/l2) [l1^2 - 1 + C l2^2 (l1^2 l2^2 - 1)] (docs/theory.md "Reference values").
    Small-strain area modulus K = 1 + 2C.
    """

    kernel_code = SKALAK

    def __init__(self, C: float = 10.0):
        C = float(C)
        if not np.isfinite(C) or C <= -0.5:
            raise ValueError(f"Skalak C must be finite and > -1/2 (positive area modulus), got {C!r}")
        self.C = C
        self.area_modulus = 1.0 + 2.0 * C

    @property
    def kernel_params(self):
        return np.array([self.C])

    def energy_invariants(self, I1, I2):
        I1 = np.asarray(I1, float)
        I2 = np.asarray(I2, float)
        return 0.25 * (I1 * I1 + 2.0 * I1 - 2.0 * I2 + self.C * I2 * I2)

    def dW_dI(self, I1, I2):
        I1 = np.asarray(I1, float)
        I2 = np.asarray(I2, float)
        return 0.5 * (I1 + 1.0), 0.5 * (self.C * I2 - 1.0)

    def d2W_dI2(self, I1, I2):
        """(W11, W12, W22) = (1/2, 0, C/2): W is quadratic in the invariants."""
        zero = _zero(I1, I2)
        return 0.5 + zero, zero, 0.5 * self.C + zero

    def __repr__(self):
        return f"Skalak(C={self.C:g})"


class NeoHookean(MembraneLaw):
    """Zero-thickness neo-Hookean membrane: W = (1/2)[l1^2 + l2^2 - 3 + 1/(l1 l2)^2]
    = (1/2)[I1 - 1 + 1/(1 + I2)].

    T1 = (1/(l1 l2)) [l1^2 - 1/(l1 l2)^2] (docs/theory.md "Reference values"); area modulus K = 3.
    """

    kernel_code = NEO_HOOKEAN
    area_modulus = 3.0

    def energy_invariants(self, I1, I2):
        I1 = np.asarray(I1, float)
        I2 = np.asarray(I2, float)
        return 0.5 * (I1 - 1.0 + 1.0 / (1.0 + I2))

    def dW_dI(self, I1, I2):
        I1 = np.asarray(I1, float)
        I2 = np.asarray(I2, float)
        return 0.5 + 0.0 * I1, -0.5 / (1.0 + I2) ** 2

    def d2W_dI2(self, I1, I2):
        """(W11, W12, W22) = (0, 0, 1/(1 + I2)^3): W is linear in I1."""
        zero = _zero(I1, I2)
        return zero, zero, 1.0 / (1.0 + np.asarray(I2, float)) ** 3 + zero


class Tension(MembraneLaw):
    """A drop: constant isotropic tension, W = tension * J (energy = tension * area).

    T1 = T2 = tension for every stretch; no shear resistance (shear_modulus = 0)
    and the tension does not change with J, so the small-strain area modulus
    dT/dJ is 0.  ``tension`` is in the units the caller uses (G or sigma).
    """

    kernel_code = TENSION
    shear_modulus = 0.0
    area_modulus = 0.0
    elastic = False

    def __init__(self, tension: float = 1.0):
        tension = float(tension)
        if not np.isfinite(tension):
            raise ValueError(f"tension must be finite, got {tension!r}")
        self.tension = tension

    @property
    def kernel_params(self):
        return np.array([self.tension])

    def energy_invariants(self, I1, I2):
        I1 = np.asarray(I1, float)
        return self.tension * np.sqrt(1.0 + np.asarray(I2, float)) + 0.0 * I1

    def dW_dI(self, I1, I2):
        I1 = np.asarray(I1, float)
        return 0.0 * I1, 0.5 * self.tension / np.sqrt(1.0 + np.asarray(I2, float))

    def d2W_dI2(self, I1, I2):
        """(W11, W12, W22) = (0, 0, -tension / (4 (1 + I2)^(3/2))): W = tension sqrt(1 + I2)."""
        zero = _zero(I1, I2)
        return zero, zero, -0.25 * self.tension / (1.0 + np.asarray(I2, float)) ** 1.5 + zero

    def __repr__(self):
        return f"Tension(tension={self.tension:g})"
