"""The paper's formulation for lambda != 1: the velocity as a single layer of an unknown
density q (Zhang & Graham, Phys. Rev. Fluids 5, 023603 (2020), Sec. II.B; Pozrikidis 1992,
Sec. 5.3), scene key ``flow.formulation = "single-layer-density"``.

Units and kernels as in :mod:`capsule_fem.stokes.solver` (mu = 1, r = x - x0 source minus
target, G_ij = delta_ij / r + r_i r_j / r^3, T_ijk = -6 r_i r_j r_k / r^5, S[q] = Int G . q dS,
f_m the membrane load on the fluid, so the traction jump is Delta f = -f_m):

    u(x0) = u_inf(x0) + S[q](x0)
    q - kappa D'[q] = f_m / (4 pi (1 + lambda)) + kappa f_inf / (4 pi),
    kappa = (1 - lambda)/(1 + lambda),  f_inf = (L + L^T) . n,
    D'[q](x0) = -(1/(4 pi)) Int q(x) . T(x - x0) . n(x0) dS(x)   (the adjoint double layer).

This is the paper's equation q + (lambda - 1)/(4 pi (lambda + 1)) n_k(x0) Int q_i T_jik dS =
-(Delta f / (lambda + 1) + (lambda - 1)/(lambda + 1) f_inf) / (4 pi) with the paper's T taken
with r = x0 - x (the sign of the integral term flips with r).  Derivation: the traction of
S[q] on the two sides of the surface is -Int q . T(x - x0) . n(x0) dS -+ 4 pi q (outside /
inside; the jump -8 pi q is the single layer's force density 8 pi q), the inner fluid's stress
is lambda times that of u_inf + S[q], and Delta f = outer minus inner traction.  At lambda = 1
q = f_m / (8 pi) and u is the solver's single layer exactly: :class:`SingleLayerDensitySolver`
then runs the very code of :class:`~capsule_fem.stokes.solver.StokesSolver` (bit-identical).
D' has the spectrum of D (its W-adjoint, below): eigenvalue +1 on the normal field n
(D'[n] = n because S[n] = 0 on a closed surface; q -> q + c n leaves u unchanged), -1 with
left eigenvectors the rigid motions (Int q dS and the torque of q are (1 + kappa)^-1 those of
the right-hand side).

Discretisation.  D'_h = W^{-1} D_h^T W, the weighted transpose of the solver's vertex-rule
double layer D_h (W the lumped nodal areas; kernels in ``_adjoint``): row i is the vertex rule
of the adjoint kernel with the lumped normal a_i / w_i, plus the diagonal of D_h's singularity
subtraction.  It inherits D_h's exact properties: D_h V = -V for the rigid modes V gives
V^T W D'_h = -V^T W exactly.  f_inf is evaluated with the lumped normals a_i / w_i, so that
its net force and torque vanish exactly (sum_i a_i = 0 and sum_i x_i (x) a_i = volume I on a
closed polyhedron, sigma_inf symmetric).

Deflation (the weighted transpose of the direct form's, same spectrum):

* normal mode (lambda -> 0): D'_h is replaced by D'_h - n_L (<nv, q>_W) / (nv . a),
  n_L = a / w the lumped normals, nv the unit vertex normals.  This changes q only by
  kappa c (I - kappa D'_h)^{-1} n_L ~ a multiple of n_L, which the single layer does not see
  (S[nv] = 0 exactly with the normal-load subtraction; S[n_L] to the O(h^2) variation of
  |a_i| / w_i).  V^T a = 0 exactly, so this term has no rigid part.
* rigid modes (lambda -> infinity): D'_h is replaced by D'_h + P, P = V V^T W the same
  projector as the direct form's.  V^T W (I - kappa (D'_h - N + P)) = V^T W, so the deflated
  system B q = b' reproduces the undeflated discrete solution exactly when the right-hand side
  is b' = b - kappa/(1 + kappa) P b (the rigid part of q is then P b / (1 + kappa), as in the
  undeflated system).  The membrane load's net force and torque vanish (to round-off for the
  FEM load) and f_inf's exactly, so the 1/(1 + kappa) ~ lambda/2 multiplies only round-off
  in a capsule run; a load with a net force (the uniform traction of the tests) gets its
  exact force P b / (1 + kappa) = P f_m / (8 pi).

Dense up to ``dense_max_nodes`` (the matrix of K' assembled once per call, GMRES compiled:
``_kernels.gmres_deflated`` with the adjoint's vectors), matrix-free above (the compiled
row sums of ``_adjoint`` inside the Python GMRES of ``stokes.gmres``, same algorithm).  The
GMRES warm start is the solver's (the last densities, extrapolated in time).  Backend "dense"
only.
"""
from __future__ import annotations

import warnings

import numpy as np

from . import _adjoint
from . import _kernels as bk
from ._kernels import DeflatedOperator
from .flows import SimpleShear
from .gmres import gmres
from .solver import StokesSolver

__all__ = ["SingleLayerDensitySolver", "FORMULATIONS", "make_solver"]

FORMULATIONS = ("direct", "single-layer-density")


class SingleLayerDensitySolver(StokesSolver):
    """Membrane velocity u = u_inf + S[q] with the single-layer density q of the paper's
    second-kind equation (module docstring).  Same parameters and interface as
    :class:`~capsule_fem.stokes.solver.StokesSolver` (``velocity``, ``single_layer``,
    ``double_layer``, ``warm_start`` / ``set_warm_start``, ``last_iterations``); the warm start
    is the last density (or two), backend "dense" only.  At lambda = 1 it is StokesSolver.
    """

    formulation = "single-layer-density"
    has_pair_weights = False   # its adjoint double layer: the dense matrix or the plain sum

    def __init__(self, mesh, viscosity_ratio: float = 1.0, flow=SimpleShear(), **kwargs):
        if kwargs.get("backend", "dense") != "dense":
            raise ValueError(f"SingleLayerDensitySolver: backend must be 'dense', got "
                             f"{kwargs['backend']!r} (no FMM adjoint double layer)")
        super().__init__(mesh, viscosity_ratio, flow, **kwargs)

    # ------------------------------------------------------------------ operators
    def adjoint_double_layer(self, points, q):
        """D'[q] = -(1/(4 pi)) Int q(x) . T(x - x0) . n(x0) dS(x) at the nodes, (N, 3): the
        weighted transpose W^{-1} D^T W of :meth:`double_layer` (D'[n] ~ n)."""
        x = self._geometry(points)
        q = np.ascontiguousarray(q, dtype=np.float64)
        out = np.empty((self.n_points, 3))
        _adjoint.adjoint_sum(x, self._a, self._w, q, out)
        return out / (4.0 * np.pi) - q

    # ------------------------------------------------------------------ solve
    def density(self, points, force_density, t: float = 0.0):
        """The single-layer density q (N, 3) of ``velocity`` (u = u_inf + S[q]; at lambda = 1
        q = f_m / (8 pi)).  Advances the warm start as ``velocity`` does."""
        x = self._geometry(points)
        f = self._load_array(force_density)
        if self.viscosity_ratio == 1.0:
            self.last_iterations = 0
            return f / (8.0 * np.pi)
        return self._solve_density(x, f, t)

    def velocity(self, points, force_density, t: float = 0.0):
        """Velocity (N, 3) of the nodes for the membrane load ``force_density`` (N, 3) on the
        fluid (viscous units) and the undisturbed flow at time t."""
        if self.viscosity_ratio == 1.0:
            return super().velocity(points, force_density, t)   # the same code: bit-identical
        x = self._geometry(points)
        q = self._solve_density(x, self._load_array(force_density), t)
        u = self._single_layer_raw(x, q)
        u += self.flow.velocity(x, t)
        return u

    def _load_array(self, force_density):
        f = np.asarray(force_density, dtype=np.float64)
        if f.shape != (self.n_points, 3):
            raise ValueError(f"force_density must have shape ({self.n_points}, 3), got {f.shape}")
        return f

    def _solve_density(self, x, f, t):
        """Solve q - kappa D'[q] = f / (4 pi (1 + lambda)) + kappa f_inf / (4 pi) with the
        deflation of the module docstring; geometry must be current."""
        n = self.n_points
        lam, kap = self.viscosity_ratio, self.kappa
        w, a3 = self._w, self._a
        nl = a3 / w[:, None]                                  # lumped normals a_i / w_i
        L = self.flow.gradient(t)
        b = f / (4.0 * np.pi * (1.0 + lam)) + (kap / (4.0 * np.pi)) * (nl @ (L + L.T))
        V = self._V
        bk.rigid_modes(x, w, V)
        b = b.reshape(-1)
        b1 = np.empty_like(b)
        bk.remove_rigid_part(b, V, w, kap / (1.0 + kap), b1)   # b - kappa/(1+kappa) P b
        nv3 = np.empty((n, 3))
        bk.normal_field(w, a3, True, nv3)                     # unit vertex normals
        # DeflatedOperator's deflation term is nv (a . q)/(a . nv): the adjoint's right vector
        # n_L goes in its nv slot, its left vector W nv in the a slot
        op = tuple(DeflatedOperator(x=x, a3=a3, a=(w[:, None] * nv3).reshape(-1),
                                    nv=nl.reshape(-1), w=w, V=V, kappa=kap))
        q0 = self._initial_guess(b1, t)
        if self.dense:
            mat = self._mat
            _adjoint.adjoint_matrix(x, a3, w, mat)
        else:
            mat = None

        def matvec(u):
            if mat is not None:
                ku = np.empty_like(u)
                bk.dense_matvec(mat, u, ku)
            else:
                out = np.empty((n, 3))
                _adjoint.adjoint_sum(x, a3, w, u.reshape(n, 3), out)
                ku = out.reshape(-1)
            res = np.empty_like(u)
            bk.deflated_operator(op, ku, u, res)
            return res

        if mat is not None:
            q = np.empty_like(b1)
            its = int(bk.gmres_deflated(op, mat, b1, q0, self.tol, self.restart,
                                        self.max_iterations, q))
        else:
            q, its = gmres(matvec, b1, q0, self.tol, self.restart, self.max_iterations)
        self.last_residual = None
        if its >= self.max_iterations:
            r = b1 - matvec(q)
            self.last_residual = float(np.sqrt(np.einsum("i,i->", r, r)
                                               / max(np.einsum("i,i->", b1, b1), 1e-300)))
        if self.last_residual is not None and self.last_residual > self.tol:
            warnings.warn(f"SingleLayerDensitySolver: GMRES stopped after {its} iterations at "
                          f"relative residual {self.last_residual:.2e} > tol {self.tol:.1e}",
                          RuntimeWarning, stacklevel=4)
        self._remember(q, t)
        self.last_iterations = its
        return q.reshape(n, 3)


def make_solver(mesh, viscosity_ratio: float = 1.0, flow=SimpleShear(), *,
                formulation: str = "direct", **kwargs):
    """The Stokes solver of a formulation: "direct" (:class:`StokesSolver`, the velocity
    equation) or "single-layer-density" (:class:`SingleLayerDensitySolver`)."""
    if formulation == "direct":
        return StokesSolver(mesh, viscosity_ratio, flow, **kwargs)
    if formulation == "single-layer-density":
        return SingleLayerDensitySolver(mesh, viscosity_ratio, flow, **kwargs)
    raise ValueError(f"formulation must be one of {FORMULATIONS}, got {formulation!r}")
