r"""Helfrich bending of a closed triangulated membrane (paper Eq. 1, Meyer et al. 2003).

Conventions
-----------
* n is the OUTWARD unit normal; the mean curvature H is defined by
  ``Delta_s x = 2 H n`` (Laplace-Beltrami of the position), so a sphere of radius R
  has ``H = -1/R``.  K is the Gaussian curvature (1/R^2 on a sphere).
* Energy ``E_b = (K_B / 2) Int (2H + c0)^2 dS`` with the paper's spontaneous
  curvature ``c0 = -2 H0`` (c0 = 2/R0 > 0 for a spontaneous sphere of radius R0).
  The Gaussian term K_Bbar Int K dS = 4 pi K_Bbar is a constant on a closed
  surface (Gauss-Bonnet), exerts no force and is omitted.
* Units: K_B in G a^2 (the paper's kappa_B hat), loads in G / a.

Load (derivation)
-----------------
Under a normal variation ``delta x = psi n``:  ``delta dS = -2 H psi dS``
(since div_s n = -2H) and ``delta(2H) = Delta_s psi + (4H^2 - 2K) psi``.
With c0 carried by the material points (unchanged by the variation),

  delta E_b = K_B Int [(2H + c0) delta(2H) + (1/2)(2H + c0)^2 (-2H psi)] dS
            = K_B Int psi [Delta_s (2H + c0) + (2H + c0)(2H^2 - 2K - c0 H)] dS,

after one integration by parts, so the load on the fluid per unit area is

  f_b = -delta E_b / delta x
      = -K_B [Delta_s (2H + c0) + (2H + c0)(2H^2 - 2K - c0 H)] n.

Checks: a sphere R with c0 = 0 is force-free; with c0 = 1, R = 1, f_b = +K_B n
(outward), matching -dE/dR / (4 pi R^2) for E(R) = 2 pi K_B (R - 2)^2.  When c0 is a
field, the Laplace-Beltrami acts on (2H + c0), so the rest shape with c0 = -2 H_rest
is force-free (docs/theory.md "Units and conventions").

Variant (``spontaneous_curvature_laplacian="dropped"``): the shape equation derived for a
UNIFORM c0, used by many codes also when c0 varies over the surface,

  f_b = -K_B [Delta_s (2H) + (2H + c0)(2H^2 - 2K - c0 H)] n
      = (the exact load above) + K_B (Delta_s c0) n.

It is not the variation of E_b when c0 varies (the two agree when c0 is uniform), and
the rest shape with c0 = -2 H_rest then carries the bending prestress
-K_B Delta_s(2H_rest) n = +K_B (Delta_s c0) n.

Where c0 comes from (``spontaneous_curvature``): a number; ``"rest"``, c0_i = -2 H_i of
the DISCRETE rest mesh (same operator: the rest mesh is exactly force-free); or, for a
spheroid rest shape, ``"rest-analytic"``, c0 = -2 H of the EXACT spheroid at each rest node
(:func:`spheroid_spontaneous_curvature`): for the ellipsoid sum_k x_k^2 / a_k^2 = 1,

  c0 = -2H = (a_1^2 + a_2^2 + a_3^2 - |x|^2) / (a_1^2 a_2^2 a_3^2 h^3),
  h^2 = sum_k x_k^2 / a_k^4,

(2/R on a sphere of radius R; at the pole of the prolate spheroid x^2/a1^2 + (y^2+z^2)/a2^2
= 1 it is 2 a1/a2^2, on its equator 1/a2 + a2/a1^2).  The rest mesh then carries the load
of the error e = 2H_h + c0 of the Meyer 2H: its bending energy (K_B/2) sum A e^2 vanishes
with refinement (order 2.7 on the AR 2 prolate), but e does not converge pointwise on the
axis-scaled icosphere (max 0.08 at levels 3 and 4), so neither does the load, which holds
Delta_s e (rms density 1.9, 3.3, 6.1 K_B at levels 2, 3, 4; tests/test_bending_variants.py).

Discretisation (Meyer, Desbrun, Schroeder & Barr 2003)
------------------------------------------------------
Cotangent Laplace-Beltrami ``(Delta_s u)_i = (1/2A_i) sum_j (cot a_ij + cot b_ij)(u_j - u_i)``
with the mixed Voronoi area A_i; ``2H_i = (Delta_s x)_i . n_i`` with n_i the
area-weighted vertex normal; ``K_i = (2 pi - sum of corner angles) / A_i``.
The NODAL bending force is ``a_i f_b(x_i)`` with a_i the lumped P1 area of the
current surface (so that nodal force / lumped area, the membrane's force density,
is the Meyer pointwise load itself), and the bending energy
``E_h = (K_B/2) sum_i A_i (2H_i + c0_i)^2``.  This pointwise force is not the exact
gradient of E_h: energies and the integrated normal load converge at second order,
but the net force and torque are only small (observed <= 2e-3 relative for c0 = 0 and
<= 2.2e-2 for c0 = "rest" on a deformed prolate shape, not shrinking with refinement;
tests/test_bending.py).  ``force="variational"`` instead gives the exact gradient
-dE_h/dx (see :func:`capsule_fem.membrane._kernels.bending_gradient_forces`), whose
net force and torque vanish to round-off.

The time loop uses the Numba kernels in :mod:`capsule_fem.membrane._kernels`;
:func:`reference_bending` is an independent numpy implementation whose Laplacian is
scikit-fem's P1 stiffness matrix on the current surface (the oracle).
"""
from __future__ import annotations

import numpy as np

from . import _kernels as _k
from .fem import stiffness_matrix

__all__ = ["Curvatures", "discrete_curvatures", "Helfrich", "reference_bending",
           "reference_curvatures", "spheroid_spontaneous_curvature", "C0_LAPLACIAN"]


class Curvatures:
    """Meyer discrete geometry of one configuration (arrays of length N unless noted)."""

    def __init__(self, n_points, n_triangles, triangles):
        # the kernels' argument group (a plain tuple: see _kernels), with the node rings of
        # ``triangles`` and the per-triangle scratch of the gather
        self.arrays = tuple(_k.CurvatureArrays.build(triangles, n_points))
        if self.arrays[0].shape[0] != n_triangles:
            raise ValueError(f"{n_triangles} triangles announced, {self.arrays[0].shape[0]} given")
        (self.cot, self.mixed_area, self.lap, self.normal, self.normal_length, self.deficit,
         self.twoH, self.gauss) = self.arrays[:8]
        # cot (M, 3); lap = A_i (Delta_s x)_i; deficit = angle deficit; twoH = 2H (sphere:
        # -2/R); gauss = K

    @property
    def mean(self):
        return 0.5 * self.twoH


def discrete_curvatures(points, triangles) -> Curvatures:
    """Mixed areas, vertex normals, 2H, K and angle deficits (Numba kernel)."""
    x = np.ascontiguousarray(points, float)
    t = np.ascontiguousarray(triangles, np.int64)
    c = Curvatures(x.shape[0], t.shape[0], t)
    _k.curvatures(x, t, c.arrays)
    return c


BENDING_FORCES = {"pointwise": 1, "variational": 2, "balanced": 3}
# spontaneous_curvature_laplacian: the kernels' c0_laplacian flag (_kernels.BendingWork)
C0_LAPLACIAN = {"kept": 1, "dropped": 0}


class Helfrich:
    """Bending term with preallocated work arrays (used by :class:`Membrane`).

    ``spontaneous_curvature``: a number (constant c0), an (N,) array of c0 at the
    material points, or ``"rest"``: c0 = -2 H of the reference mesh (discrete, same
    operator), which makes the reference shape exactly force-free.

    ``force``: ``"balanced"`` (default): the Meyer/Kumar-Graham pointwise load above
    (the paper's) minus the rigid-body distribution F0 + Omega x r that carries its
    spurious net force and torque (:func:`capsule_fem.membrane._kernels.remove_rigid_load`);
    ``"pointwise"``: the same load without that correction; ``"variational"``: the exact
    gradient -dE_h/dx of the same discrete energy E_h (Numba, hand-differentiated;
    conserves net force and torque to round-off and is energy-consistent, but is noisier
    pointwise at the 12 valence-5 nodes of an icosphere mesh, e.g. +25% normal load
    there on the c0 = 1 sphere).

    Why "balanced" is the default: a free capsule must feel no net force or torque from
    its own membrane.  The raw pointwise load with c0 = "rest" carries up to ~2 % of
    sum |F| as net force/torque, and that spurious torque changes which orbit a
    capsule reaches: AR 2, kB 0.2, lambda 5, Ca 1, alpha 5 goes to the shear plane
    (theta_bar -> 90) with "pointwise" but rolls (theta_bar 1.3 deg at t = 300, the
    paper's result) with "balanced" and with "variational", which agree with each other
    to 0.1 deg (docs/reports/reproduction.md).

    ``spontaneous_curvature_laplacian``: ``"kept"`` (default): the pointwise load's
    Laplace-Beltrami acts on 2H + c0, the exact first variation of E_b for a material c0;
    ``"dropped"``: on 2H alone, the shape equation derived for a uniform c0 (the
    K_B Delta_s c0 n term dropped; module docstring).  The two agree when c0 is uniform.
    Only for the "balanced" and "pointwise" loads: "variational" is the exact gradient of
    E_h and has no such term, so "dropped" with it is a ValueError.
    """

    def __init__(self, reference_points, triangles, bending_modulus, spontaneous_curvature="rest",
                 force="balanced", spontaneous_curvature_laplacian="kept"):
        if force not in BENDING_FORCES:
            raise ValueError(f"bending force must be one of {sorted(BENDING_FORCES)}, got {force!r}")
        if spontaneous_curvature_laplacian not in C0_LAPLACIAN:
            raise ValueError(f"spontaneous_curvature_laplacian must be 'kept' or 'dropped', "
                             f"got {spontaneous_curvature_laplacian!r}")
        if spontaneous_curvature_laplacian == "dropped" and force == "variational":
            raise ValueError("spontaneous_curvature_laplacian 'dropped' needs the 'balanced' or "
                             "'pointwise' bending force ('variational' is the exact gradient of "
                             "the discrete energy)")
        self.kind = BENDING_FORCES[force]
        self.c0_laplacian = C0_LAPLACIAN[spontaneous_curvature_laplacian]
        self.triangles = np.ascontiguousarray(triangles, np.int64)
        self.bending_modulus = float(bending_modulus)
        n = reference_points.shape[0]
        self.c0 = spontaneous_curvature_field(reference_points, self.triangles, spontaneous_curvature)
        self.work = Curvatures(n, self.triangles.shape[0], self.triangles)
        self.phi = np.empty(n)
        self.lphi = np.empty(n)
        self.wn = np.empty((n, 3))
        self.vn = np.empty((n, 3))
        self.beta = np.empty(n)
        self._ws = tuple(_k.BendingWork(self.bending_modulus, self.kind, self.c0,
                                        self.c0_laplacian, self.work.arrays,
                                        self.phi, self.lphi, self.wn, self.vn, self.beta,
                                        np.empty((self.triangles.shape[0], 3, 3))))

    def workspace(self):
        """The bending argument group of the membrane kernels: a tuple in the layout of
        ``_kernels.BendingWork`` (modulus, load kind, c0, the c0_laplacian flag and the work
        arrays above)."""
        return self._ws

    def energy(self, x):
        """The bending energy kb/2 sum_i A_i (2H_i + c0_i)^2 of configuration x (G a^2), the
        value :meth:`add_forces` returns, without computing the forces."""
        return float(_k.bending_energy(np.ascontiguousarray(x, dtype=np.float64), self.triangles,
                                       self._ws))

    def add_forces(self, x, force, lumped):
        """Add the nodal bending forces to ``force`` (N, 3); return the bending energy.

        ``lumped``: lumped P1 areas of the current configuration (quadrature weights of
        the pointwise load)."""
        ws = self._ws
        if self.kind == 3:
            fb = np.zeros_like(force)
            e = _k.bending_forces(x, self.triangles, ws, lumped, fb)
            _k.remove_rigid_load(np.ascontiguousarray(x, dtype=np.float64), fb)
            force += fb
            return e
        if self.kind == 1:
            return _k.bending_forces(x, self.triangles, ws, lumped, force)
        return _k.bending_gradient_forces(x, self.triangles, ws, force)


def spontaneous_curvature_field(reference_points, triangles, spontaneous_curvature):
    """c0 at every node from a number, an (N,) array or ``"rest"``.  (``"rest-analytic"``
    needs the exact rest surface, which a mesh does not know: the caller passes the array of
    :func:`spheroid_spontaneous_curvature`, as capsule_fem.model.model.build_model does.)"""
    n = reference_points.shape[0]
    if isinstance(spontaneous_curvature, str):
        if spontaneous_curvature == "rest-analytic":
            raise ValueError("spontaneous_curvature 'rest-analytic' needs the exact rest surface: "
                             "pass spheroid_spontaneous_curvature(points, semi_axes, rotation)")
        if spontaneous_curvature != "rest":
            raise ValueError(f"spontaneous_curvature must be a number, an array or 'rest', "
                             f"got {spontaneous_curvature!r}")
        return np.ascontiguousarray(-discrete_curvatures(reference_points, triangles).twoH)
    c0 = np.asarray(spontaneous_curvature, float)
    if c0.ndim == 0:
        c0 = np.full(n, float(c0))
    if c0.shape != (n,) or not np.isfinite(c0).all():
        raise ValueError(f"spontaneous_curvature array must be finite with shape ({n},), got {c0.shape}")
    return np.ascontiguousarray(c0)


def spheroid_spontaneous_curvature(points, semi_axes, rotation=None):
    """c0 = -2H (N,) of the exact ellipsoid sum_k y_k^2 / a_k^2 = 1 at ``points`` (N, 3),
    with ``semi_axes`` (a_1, a_2, a_3) and y = R^T x the points in the ellipsoid's own frame
    (``rotation`` R, (3, 3), maps that frame to the points' one, as reference_mesh rotates
    the rest mesh: x = R y; None: the identity).  Outward normal, H = -1/R on a sphere:

        c0 = (a_1^2 + a_2^2 + a_3^2 - |y|^2) / (a_1^2 a_2^2 a_3^2 h^3),  h^2 = sum_k y_k^2 / a_k^4

    (the divergence of the unit normal grad F / |grad F| of F = sum_k y_k^2 / a_k^2, on the
    surface).  Points off the surface by round-off give c0 to that round-off (points further
    off than 1e-8 in sum_k y_k^2 / a_k^2 - 1 are a ValueError: the formula is that of the
    surface); a sphere with all a_k equal gives exactly 2 / a_1 (no round-off)."""
    x = np.asarray(points, float)
    a = np.asarray(semi_axes, float)
    if x.ndim != 2 or x.shape[1] != 3 or a.shape != (3,) or not (a > 0).all():
        raise ValueError(f"points must be (N, 3) and semi_axes three positive numbers, got "
                         f"{x.shape} and {a.shape}")
    y = x if rotation is None else x @ np.asarray(rotation, float)   # y_i = R^T x_i
    off = np.abs(np.sum(y * y / (a * a), axis=1) - 1.0).max(initial=0.0)
    if not off <= 1e-8:
        raise ValueError(f"the points are not on the ellipsoid with semi-axes {a.tolist()} "
                         f"(largest |sum y_k^2 / a_k^2 - 1| = {off:.3g}); c0 = -2H of the exact "
                         f"surface needs its nodes on it")
    if a[0] == a[1] == a[2]:
        return np.full(x.shape[0], 2.0 / a[0])
    h = np.sqrt(np.sum(y * y / a**4, axis=1))
    return np.ascontiguousarray((np.sum(a * a) - np.sum(y * y, axis=1)) / (np.prod(a) ** 2 * h**3))


# ----------------------------------------------------------------------------
# oracle: numpy + scikit-fem stiffness (the cotangent Laplacian)
# ----------------------------------------------------------------------------
def reference_curvatures(points, triangles):
    """(mixed area, normals, 2H, K, deficit, L) with L the skfem P1 stiffness matrix."""
    x = np.asarray(points, float)
    t = np.asarray(triangles)
    L = stiffness_matrix(x, t)  # K_ij; -(L x)_i = A_i (Delta_s x)_i
    p = [x[t[:, k]] for k in range(3)]
    cross = np.cross(p[1] - p[0], p[2] - p[0])
    area = 0.5 * np.linalg.norm(cross, axis=1)
    # corner angles and their cotangents
    ang, cot = [], []
    for k in range(3):
        u = p[(k + 1) % 3] - p[k]
        v = p[(k + 2) % 3] - p[k]
        d = np.einsum("ij,ij->i", u, v)
        s = np.linalg.norm(np.cross(u, v), axis=1)
        ang.append(np.arctan2(s, d))
        cot.append(d / s)
    ang = np.array(ang)
    cot = np.array(cot)
    n = x.shape[0]
    amix = np.zeros(n)
    obtuse = ang > np.pi / 2
    any_obt = obtuse.any(axis=0)
    for k in range(3):
        k1, k2 = (k + 1) % 3, (k + 2) % 3
        # squared lengths of the edges from corner k to corners k2 and k1
        l_k2 = np.sum((p[k2] - p[k]) ** 2, axis=1)
        l_k1 = np.sum((p[k1] - p[k]) ** 2, axis=1)
        vor = (l_k2 * cot[k1] + l_k1 * cot[k2]) / 8.0
        a = np.where(any_obt, np.where(obtuse[k], area / 2, area / 4), vor)
        np.add.at(amix, t[:, k], a)
    deficit = np.full(n, 2 * np.pi)
    nrm = np.zeros((n, 3))
    for k in range(3):
        np.subtract.at(deficit, t[:, k], ang[k])
        np.add.at(nrm, t[:, k], cross)
    nrm /= np.linalg.norm(nrm, axis=1)[:, None]
    twoH = -np.einsum("ij,ij->i", L @ x, nrm) / amix
    return amix, nrm, twoH, deficit / amix, deficit, L


def reference_bending(points, triangles, bending_modulus, c0, spontaneous_curvature_laplacian="kept"):
    """Nodal bending forces (N, 3) and energy by the oracle path (same formulas; "dropped":
    the Laplace-Beltrami acts on 2H instead of 2H + c0)."""
    amix, nrm, twoH, gauss, _, L = reference_curvatures(points, triangles)
    x = np.asarray(points, float)
    t = np.asarray(triangles)
    lumped = np.zeros(x.shape[0])
    a3 = np.linalg.norm(np.cross(x[t[:, 1]] - x[t[:, 0]], x[t[:, 2]] - x[t[:, 0]]), axis=1) / 6.0
    for k in range(3):
        np.add.at(lumped, t[:, k], a3)
    c0 = np.broadcast_to(np.asarray(c0, float), twoH.shape)
    phi = twoH + c0
    h = 0.5 * twoH
    psi = phi if spontaneous_curvature_laplacian == "kept" else twoH
    s = -bending_modulus * lumped * (-(L @ psi) / amix + phi * (2 * h * h - 2 * gauss - c0 * h))
    energy = 0.5 * bending_modulus * float(np.sum(amix * phi * phi))
    return s[:, None] * nrm, energy
