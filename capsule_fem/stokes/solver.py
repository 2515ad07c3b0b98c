"""Boundary-integral velocity of a closed membrane in an unbounded linear flow.

Units: lengths a, velocities a*gammadot, force densities mu*gammadot with mu = 1 (the outer
viscosity); the caller passes the membrane load f_m (force the membrane puts on the fluid per
unit area, already divided by Ca) at the nodes.

Equations (docs/theory.md "Units and conventions", Pozrikidis 1992), S[f] = Int G . f dS, D[q] = (1/4pi) PV Int q.T.n dS:

* lambda = 1:   u = u_inf + S[f_m] / (8 pi)
* lambda != 1:  u - kappa D[u] = 2/(1+lambda) u_inf + S[f_m] / (4 pi (1+lambda)),
  kappa = (1 - lambda)/(1 + lambda).

Wielandt deflation makes the second-kind operator uniformly well conditioned for
lambda in [0.01, 100]:

* normal mode (eigenvalue +1 of D, the lambda -> 0 trouble): D is replaced by
  D - n_v (a . u) / (a . n_v), with a_j the nodal area vectors (a . u is the exact flux of
  the P1 velocity through the polyhedron, zero for the true solution), n_v the vertex normals.
  This changes the discrete solution only by its (spurious) volume flux.
* rigid modes (eigenvalue -1, the lambda -> infinity trouble): D is replaced by D + P,
  P the area-weighted orthogonal projector on the six rigid motions.  With singularity
  subtraction the discrete D maps rigid motions to exactly minus themselves, so solving
  (I - kappa (D - N + P)) w = rhs and setting u = w - kappa/(1+kappa) P w reproduces the
  undeflated discrete solution exactly (see StokesSolver._solve_second_kind).

The deflated system is solved by GMRES (restarted, relative residual ``tol``) in one compiled
call (``_kernels.gmres_deflated``), started
from the quadratic extrapolation in time of the previous three calls' solutions (1.8 Arnoldi
steps per time step on the heaviest paper scene, against 4.1 from the linear extrapolation
of two; see StokesSolver._initial_guess).  Up to ``pair_weights_max_nodes`` the double layer's
geometric factor per node pair is computed once per call and read by every GMRES application
(``_kernels.stresslet_weights``): in :meth:`StokesSolver.velocity` by the right-hand side's
single layer, whose pair loop has the pair's distance already
(``_kernels.single_layer_weights``), elsewhere by the first GMRES application; without it, up to ``dense_max_nodes`` the
double-layer matrix is assembled once per call (benchmarks/stokes.py compares it with a dense
LU of the same operator), and above, every application is the matrix-free sum.
See _kernels for the quadrature.

Normal-load subtraction (Pozrikidis 1992): Int G(x0, x) . n(x) dS(x) = 0 for x0 on a closed
surface, so S[f](x_i) = S[f - (f_i . n_i) n](x_i).  The solver evaluates the right-hand side
with the discrete normal field nu (default: unit area-weighted vertex normals) and
c_i = f_i . nu_i / |nu_i|^2 inside the fused kernel (same N^2 pass):
the normal part of the density then vanishes at the target, which removes the O(h) error the
far-field vertex rule makes on the normal load (its error from triangles a few h away), and a
uniform normal load c nu gives exactly zero velocity.  Used for lambda = 1 and in the
lambda != 1 right-hand side.  The tangential part of a load keeps the O(h) far-field error
with the default single_layer_rule "vertex"; "strain-subtraction" removes it with the
reciprocal identity of a linear strain flow, S[E . n](x_i) = K[E . x](x_i) / 2 (exact on any
closed surface), subtracting the tangential part a_i of the density as E_i . n with
E_i . n_i = a_i: the whole density then vanishes at the target (tangential loads O(h^2):
tests/test_tangential_single_layer.py; ~1.5x the single layer's cost at 162 and 642 nodes).

Accuracy (icospheres, levels 2-4, tests/test_stokes.py): the single layer of normal loads
n Y_l converges as O(h^2) (l = 1, 2, 3; was O(h) without the subtraction), Int G . n dS = 0
as O(h^1.3); Int G dS = (16 pi/3) I as O(h^1.9) at these levels and the uniform-traction
translation as O(h^1.4) (lambda = 0.01) to O(h^2.9) (lambda = 100): a constant density is
partly tangential, and without the subtraction its tangential and normal O(h) errors happened
to cancel on the sphere (orders 2.0-3.8 then).  The double-layer spectrum and the Taylor rate
converge as O(h^2).  At level 2 the error left on smooth normal loads is mostly the flat
P1 geometry's: for n Y_2 the solver is 4.9 % off the sphere's value, converged quadrature on
the same polyhedron 3.9 %; the unsubtracted rule's 2.0 % there came from a partial
cancellation of its quadrature error against that geometric error.
Volume drift of the AR-2 capsule benchmark scene (examples/prolate_shear.toml, volume
correction off; fits of V/V0 - 1 against t): level 2: -2.3e-2 per unit time without the
subtraction (t in [0, 2]), -6.9e-4 with it (t in [0, 2]; -2.5e-4 over [0, 10]; the lumped
normal a_j / w_j gives -3.4e-3); level 3: -1.2e-2 without, -6.2e-5 with it (+3.5e-5 over
[0, 10]); lambda = 5, level 2: -5.0e-3 without, -4.1e-4 with it.  GMRES needs 5-8 iterations
(tol 1e-8, cold start) for lambda from 0.01 to 100 on a sphere, up to ~17 on an AR = 5 spheroid.

Optional backend "fmm" (fmm3dpy, extra ``capsule-fem[fmm]``): the far-field point sums by the
FMM at relative precision ``fmm_eps``, everything local unchanged (tests/test_fmm.py).  Dense
stays the default (docs/reports/performance.md compares the two).
"""
from __future__ import annotations

import warnings

import numpy as np

from capsule_fem.mesh.topology import (
    near_nodes,
    near_triangles,
    near_vertices,
    one_rings,
    vertex_rings,
)

from . import _fmm
from . import _kernels as bk
from ._kernels import DeflatedOperator, NearRule, NormalLoad, PointSkip, SelfRule, StrainLoad, Surface
from .flows import SimpleShear
from .gmres import gmres
from .quadrature import gauss_legendre_01

__all__ = ["StokesSolver",]


def _dot(a, b):
    # einsum rather than BLAS: OpenBLAS worker threads spinning beside Numba's OpenMP threads
    # slow the solve down; einsum stays in-thread.
    return np.einsum("i,i->", a, b)


def rigid_modes(points, weights):
    """The six rigid motions at the nodes, orthonormal in the weighted inner product
    <u, v> = sum_j w_j u_j . v_j, as a (3N, 6) array (translations, then rotations about the
    weighted centroid; modified Gram-Schmidt)."""
    x = np.ascontiguousarray(points, dtype=np.float64)
    V = np.empty((3 * x.shape[0], 6))
    bk.rigid_modes(x, np.ascontiguousarray(weights, dtype=np.float64), V)
    return V


class StokesSolver:
    """Membrane velocity at the nodes for a closed P1 surface (see module docstring).

    Parameters
    ----------
    mesh : geometry.SurfaceMesh
        Its triangles (connectivity) are fixed for the solver's life; the points are passed
        to every call.
    viscosity_ratio : float
        lambda = inner / outer viscosity (> 0).
    flow : flows.LinearFlow
        Undisturbed flow (default simple shear (y, 0, 0)).
    near_rings : int
        Single layer: triangles within this many vertex rings beyond the node's own triangles
        are re-integrated by a conical Gauss rule (0 disables).  Default 1, chosen by measured
        accuracy and cost.  Max error of S[f] for a generic smooth f against an all-triangle
        high-order quadrature on the same polyhedron (icosphere level 2 / 3): self only
        3.5 % / 1.7 %, 1 ring 2.0 % / 1.0 %, 2 rings 1.3 % / 0.7 % (2.6x the near work).
        The remainder is the O(h) error of the far vertex rule (see tests/test_stokes.py).
    near_order, self_order : int
        Gauss-Legendre points per direction of the near rule (2: within 6e-4 / 3e-4 of the
        converged near rule at levels 2 / 3) and of the 1-D Duffy
        integral over the node's own triangles (8: ~1e-6 relative on a right isosceles
        triangle, spectral).
    normal_subtraction : "unit", "lumped" or None
        Nodal normal field of the normal-load subtraction: "unit" (default) the unit
        area-weighted vertex normals a_j / |a_j|; "lumped" a_j / w_j (a uniform pressure p
        puts exactly p a_j / w_j on the nodes, so that load gives zero velocity); None
        disables the subtraction (first-order single layer of the normal load).  Both fields
        give O(h^2) for normal loads and the same errors on a sphere; "unit" was chosen for the
        smaller volume drift measured in the capsule benchmark scene (see module docstring).
    tol, restart, max_iterations : GMRES controls (relative residual).
    extrapolate : bool
        Start GMRES from an extrapolation of the last solutions in time (default) rather
        than from the last one; the answer is the same to ``tol``.
    warm_start_order : int
        Degree of that extrapolation: 2 (default, quadratic through the last three
        solutions), 1 (linear, the rule before 0.3) or 0 (the last solution); see
        :meth:`_initial_guess`.
    pair_weights_max_nodes : int
        Up to this many nodes the double layer keeps its geometric factor per node pair
        (``_kernels.stresslet_weights``, N^2 doubles: 0.2 MB at 162 nodes, 3.3 MB at 642, 8 MB
        at 1000), filled once per call (by the right-hand side's single layer in
        :meth:`velocity`, else by the first GMRES application) and read by the GMRES
        applications, which then need no square root or division: per lambda = 5 step 1.16x faster than the
        matrix-free sum at 642 nodes and about 1.05x faster than the dense matrix at 162
        (docs/reports/performance.md section 9).  Dense backend, direct formulation.
    dense_max_nodes : int
        Where the pair weights do not apply (``pair_weights_max_nodes = 0``, or the
        single-layer-density formulation), up to this many nodes the double-layer operator is
        assembled as a dense matrix once per call; above, matrix-free.  Dense backend only.
    backend : "dense" or "fmm"
        How the far-field point sums are evaluated.  "dense" (default): the O(N^2) Numba sums.
        "fmm": fmm3dpy's fast multipole method (optional extra ``capsule-fem[fmm]``; ImportError
        naming it otherwise) replaces only the point sums -- the single layer of f and of the
        normal field, the stresslet sum of the double layer and its flux -- while the self and
        near corrections and the deflation are unchanged; GMRES then runs in Python
        (``_gmres.gmres``, same algorithm and stopping rule as the compiled one).
    fmm_eps : float
        Requested relative precision of the FMM (backend "fmm").
    single_layer_rule : "vertex" or "strain-subtraction"
        "vertex" (default): the rule above, whose normal-load subtraction makes the normal part
        of a load second order while the tangential part keeps the far vertex rule's O(h)
        error.  "strain-subtraction": each target also subtracts the tangential part a_i of
        its density, as the traction field E_i . l of the linear strain E_i = b m + m b
        (l = a_j / w_j, m = l_i / |l_i|, b = a_i / |l_i|), and adds back its single layer from the
        reciprocal identity S[E . n](x_i) = K[E . x](x_i) / 2 (vertex-rule double layer,
        same N^2 pass; see _kernels.StrainLoad): the whole density then vanishes at the
        target and the tangential part converges at O(h^2) too
        (tests/test_tangential_single_layer.py).  Needs the normal subtraction and the dense
        backend.
    """

    has_pair_weights = True   # the direct double layer K has them (stokes._kernels.stresslet_weights)

    def __init__(self, mesh, viscosity_ratio: float = 1.0, flow=SimpleShear(), *, near_rings: int = 1,
                 near_order: int = 2, self_order: int = 8, tol: float = 1e-8, restart: int = 40,
                 max_iterations: int = 200, dense_max_nodes: int = 400,
                 pair_weights_max_nodes: int = 1000,
                 normal_subtraction: str | None = "unit", extrapolate: bool = True,
                 backend: str = "dense", fmm_eps: float = 1e-9, single_layer_rule: str = "vertex",
                 warm_start_order: int = 2):
        if normal_subtraction not in ("lumped", "unit", None):
            raise ValueError(f"normal_subtraction must be 'lumped', 'unit' or None, got {normal_subtraction!r}")
        if backend not in ("dense", "fmm"):
            raise ValueError(f"backend must be 'dense' or 'fmm', got {backend!r}")
        if backend == "fmm":
            _fmm.require()
            if not (np.isfinite(fmm_eps) and 0.0 < fmm_eps < 1.0):
                raise ValueError(f"fmm_eps must be in (0, 1), got {fmm_eps!r}")
        if single_layer_rule not in ("vertex", "strain-subtraction"):
            raise ValueError(f"single_layer_rule must be 'vertex' or 'strain-subtraction', got {single_layer_rule!r}")
        if single_layer_rule != "vertex" and (backend != "dense" or normal_subtraction is None):
            raise ValueError(f"single_layer_rule {single_layer_rule!r} needs backend 'dense' and a "
                             f"normal_subtraction (got {backend!r}, {normal_subtraction!r})")
        self.single_layer_rule = single_layer_rule
        self.backend, self.fmm_eps = backend, float(fmm_eps)
        self.normal_subtraction = normal_subtraction
        self._subtract = {None: 0, "unit": 1, "lumped": 2}[normal_subtraction]
        lam = float(viscosity_ratio)
        if not np.isfinite(lam) or lam <= 0.0:
            raise ValueError(f"viscosity_ratio must be a finite positive number, got {viscosity_ratio!r}")
        self.viscosity_ratio = lam
        self.flow = SimpleShear() if flow is None else flow  # flows are immutable: sharing is safe
        self.triangles = np.ascontiguousarray(mesh.triangles, dtype=np.int64)
        self.n_points = int(mesh.points.shape[0])
        n = self.n_points
        # the kernels' argument groups (stokes._kernels): built once, filled per call
        self._self_rule = SelfRule(*vertex_rings(self.triangles, n), *gauss_legendre_01(self_order))
        if near_rings > 0:
            nptr, ntc = near_triangles(self.triangles, mesh.points, near_rings)
        else:
            nptr, ntc = np.zeros(n + 1, np.int64), np.zeros(0, np.int64)
        n_rule = 3 * self.triangles.shape[0] * int(near_order) ** 2 if near_rings > 0 else 0
        ring_ptr, ring = one_rings(self.triangles, n)
        self._near = NearRule(nptr, ntc, *near_nodes(nptr, near_vertices(self.triangles, ntc), (ring_ptr, ring)),
                              np.zeros(self.triangles.shape[0]), np.zeros((n_rule, 9)),
                              *gauss_legendre_01(near_order))
        # nodes the fused kernel's point sum leaves out: the target's 1-ring when near
        # triangles are corrected (their vertex-rule weight is then all subtracted), else the
        # target alone
        if near_rings > 0:
            self._skip = PointSkip(ring_ptr, ring, True)
        else:
            self._skip = PointSkip(np.arange(n + 1, dtype=np.int64), np.arange(n, dtype=np.int64), False)
        self.tol, self.restart, self.max_iterations = float(tol), int(restart), int(max_iterations)
        # the double layer: pair weights where the formulation has them (the direct one, up to
        # pair_weights_max_nodes), else the dense matrix up to dense_max_nodes, else matrix-free
        self.pair_weights = (self.has_pair_weights and backend == "dense" and n <= pair_weights_max_nodes)
        self.dense = n <= dense_max_nodes and backend == "dense" and not self.pair_weights
        self.kappa = (1.0 - lam) / (1.0 + lam)
        # workspace
        self._w = np.zeros(n)
        self._a = np.zeros((n, 3))
        self._load = NormalLoad(self._subtract, np.zeros((n, 3)), np.zeros(n))
        # the fused single layer's groups as plain tuples (see stokes._kernels)
        self._single_layer_groups = tuple(tuple(g) for g in (self._load, self._self_rule, self._near,
                                                             self._skip))
        self._strain = (tuple(StrainLoad(np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 3)),
                                         np.zeros((n_rule, 3))))
                        if single_layer_rule != "vertex" else None)
        self._out = np.zeros((n, 3))
        # the double layer's work array: the dense matrix (3N, 3N), the pair weights (N, N) or None
        if lam == 1.0:
            self._mat = None
        elif self.dense:
            self._mat = np.zeros((3 * n, 3 * n))
        elif self.pair_weights:
            self._mat = np.zeros((n, n))
        else:
            self._mat = None
        self._V = np.zeros((3 * n, 6))
        self._w_prev = None
        self._t_prev = None           # the call times of _w_prev's rows (None: legacy form)
        self.extrapolate = bool(extrapolate)
        if int(warm_start_order) not in (0, 1, 2):
            raise ValueError(f"warm_start_order must be 0, 1 or 2, got {warm_start_order!r}")
        self.warm_start_order = int(warm_start_order) if self.extrapolate else 0
        self.last_iterations = 0      # GMRES iterations of the last velocity() call (0 for lambda = 1)
        self.last_residual = None     # set only when GMRES hit max_iterations

    # ------------------------------------------------------------------ geometry
    def _geometry(self, points):
        x = np.ascontiguousarray(points, dtype=np.float64)
        if x.shape != (self.n_points, 3):
            raise ValueError(f"points must have shape ({self.n_points}, 3), got {x.shape}")
        bk.nodal_geometry(x, self.triangles, self._w, self._a)
        return x

    # ------------------------------------------------------------------ operators
    def _single_layer_raw(self, x, f, weights=None):
        """Int G . f dS at the nodes (no prefactor), with the normal load subtracted when
        enabled: S[f](x_i) - c_i S[nu](x_i); geometry must be current.  ``weights``: an (N, N)
        array to fill with the double layer's pair weights of these nodes on the way (the
        vertex rule and the dense backend only)."""
        f = np.ascontiguousarray(f, dtype=np.float64)
        if self.backend == "fmm":
            return self._single_layer_fmm(x, f)
        out = np.empty((self.n_points, 3))
        surf = tuple(Surface(x, self.triangles, self._w, self._a))
        load, rule, near, skip = self._single_layer_groups
        if self._strain is not None:    # single_layer_rule "strain-subtraction"
            bk.single_layer_strain(surf, f, load, self._strain, rule, near, skip, out)
            return out
        if weights is not None:
            bk.single_layer_weights(surf, f, load, rule, near, skip, out, weights)
            return out
        bk.single_layer(surf, f, load, rule, near, skip, out)
        return out

    def _single_layer_fmm(self, x, f):
        """_single_layer_raw with the point sums of w f and w nu by the FMM (one tree), then
        the same self and near corrections as the fused dense kernel."""
        w, nu, c = self._w, self._load.nu, self._load.c
        if self._subtract:
            bk.normal_field(w, self._a, self._subtract == 1, nu)
            bk.normal_load(f, nu, c)
            p = _fmm.stokeslet_sums(x, np.stack([w[:, None] * f, w[:, None] * nu]), self.fmm_eps)
            out = p[0] - c[:, None] * p[1]
        else:
            nu[:] = 0.0
            c[:] = 0.0
            out = _fmm.stokeslet_sums(x, w[:, None] * f, self.fmm_eps)[0]
        out = np.ascontiguousarray(out)
        _, rule, near, _ = self._single_layer_groups
        bk.stokeslet_self_correction(x, self.triangles, rule, f, nu, c, out)
        bk.near_points(x, self.triangles, f, nu, near)
        bk.near_correction(x, near, f, nu, c, out)
        return out

    def _stresslet_fmm(self, x, q, flux):
        """K[q] = sum_j (q_j - q_i) . T(x_j - x_i) . a_j by the FMM: the plain stresslet sum
        minus q_i . M_i, M_i = ``flux`` (the stresslet flux of the area vectors)."""
        return _fmm.stresslet_sum(x, q, self._a, self.fmm_eps)[0] - np.einsum("ipm,im->ip", flux, q)

    def single_layer(self, points, f):
        """(1/(8 pi)) Int G . f dS at the nodes: the velocity a P1 force density f (mu = 1)
        induces in an unbounded fluid, (N, 3) (normal load subtracted, as in velocity())."""
        x = self._geometry(points)
        return self._single_layer_raw(x, f) / (8.0 * np.pi)

    def double_layer(self, points, q):
        """D[q] = (1/(4 pi)) PV Int q . T . n dS at the nodes, (N, 3) (rigid motions -> -q)."""
        x = self._geometry(points)
        q = np.ascontiguousarray(q, dtype=np.float64)
        if self.backend == "fmm":
            out = self._stresslet_fmm(x, q, _fmm.stresslet_flux(x, self._a, self.fmm_eps))
            return out / (4.0 * np.pi) - q
        out = np.empty((self.n_points, 3))
        bk.stresslet_sum(x, self._a, q, out)
        return out / (4.0 * np.pi) - q

    # ------------------------------------------------------------------ solve
    def velocity(self, points, force_density, t: float = 0.0):
        """Velocity (N, 3) of the nodes for the membrane load ``force_density`` (N, 3) on the
        fluid (viscous units) and the undisturbed flow at time t."""
        x = self._geometry(points)
        f = np.asarray(force_density, dtype=np.float64)
        if f.shape != (self.n_points, 3):
            raise ValueError(f"force_density must have shape ({self.n_points}, 3), got {f.shape}")
        uinf = self.flow.velocity(x, t)
        lam = self.viscosity_ratio
        filled = self._fills_weights()
        if filled:    # the right-hand side's pair loop also fills the double layer's weights
            s = self._single_layer_raw(x, f, weights=self._mat)
        else:
            s = self._single_layer_raw(x, f)
        if lam == 1.0:
            self.last_iterations = 0
            s *= 1.0 / (8.0 * np.pi)
            s += uinf
            return s
        rhs = (2.0 / (1.0 + lam)) * uinf + s / (4.0 * np.pi * (1.0 + lam))
        return self._solve_second_kind(x, rhs, t, filled=filled)

    def _fills_weights(self) -> bool:
        """Whether :meth:`velocity` fills the pair weights in its single layer's pair loop
        (``stokes._kernels.single_layer_weights``) for the GMRES that follows: lambda != 1,
        the pair weights, the vertex single-layer rule, this class's double layer."""
        return (self._mat is not None and self.pair_weights and self.viscosity_ratio != 1.0
                and self.has_pair_weights and self._strain is None and self.backend == "dense")

    def compiled_single_layer(self):
        """The kernel groups of the lambda = 1 velocity for a compiled loop calling the kernels
        of ``capsule_fem.stokes.compiled`` itself: (triangles, w, a, (load, rule, near, skip),
        L, scale) with w, a this solver's nodal geometry work arrays, L the flow's velocity
        gradient and scale = 1 / (8 pi); None where :meth:`velocity` is not that single-layer
        sum (lambda != 1, the fmm backend, a subclass such as another formulation, or another
        single-layer rule)."""
        if (type(self) is not StokesSolver or self.viscosity_ratio != 1.0 or self.backend != "dense"
                or self.single_layer_rule != "vertex"):
            return None
        from .flows import LinearFlow
        if not isinstance(self.flow, LinearFlow) or type(self.flow).velocity is not LinearFlow.velocity:
            return None     # a flow whose velocity is not the steady L . x
        return (self.triangles, self._w, self._a, self._single_layer_groups,
                np.ascontiguousarray(self.flow.gradient(), dtype=np.float64), 1.0 / (8.0 * np.pi))

    def compiled_second_kind(self):
        """The groups of the lambda != 1 velocity for a compiled loop (``capsule_fem.stokes.compiled``):
        ``(triangles, w, a, (load, rule, near, skip), L, c_inf, c_s, kappa, c_undeflate, nv,
        V, mat, (tol, restart, max_iterations, warm_start_order, True))`` with the right-hand side
        ``c_inf u_inf + s / c_s`` (c_inf = 2/(1+lambda), c_s = 4 pi (1+lambda)), the
        undeflation scale c_undeflate = kappa/(1+kappa), this solver's work arrays (nodal
        geometry w, a, unit normals nv (N, 3), rigid modes V, the dense matrix mat (3N, 3N),
        the pair weights (N, N) or None for the matrix-free sum); the last True is normal_field's ``unit`` as a run-time bool
        (a literal True makes Numba compile normal_field again, with other round-off); None
        where :meth:`velocity` is not that solve (lambda = 1,
        the fmm backend, another formulation or single-layer rule, a flow that is not L . x)."""
        if (type(self) is not StokesSolver or self.viscosity_ratio == 1.0 or self.backend != "dense"
                or self.single_layer_rule != "vertex"):
            return None
        from .flows import LinearFlow
        if not isinstance(self.flow, LinearFlow) or type(self.flow).velocity is not LinearFlow.velocity:
            return None
        lam, kap = self.viscosity_ratio, self.kappa
        return (self.triangles, self._w, self._a, self._single_layer_groups,
                np.ascontiguousarray(self.flow.gradient(), dtype=np.float64),
                2.0 / (1.0 + lam), 4.0 * np.pi * (1.0 + lam), kap, kap / (1.0 + kap),
                np.empty((self.n_points, 3)), self._V, self._mat,
                (self.tol, self.restart, self.max_iterations, self.warm_start_order, True))

    # ------------------------------------------------------------------ warm start
    @property
    def warm_start(self):
        """What the solver carries from one :meth:`velocity` call to the next: None (cold,
        and always None at lambda = 1), or a (k, 3N + 1) array, k <= 3: the last k
        second-kind solutions, newest first, each followed by the time t of its call.  A
        copy; give it back with :meth:`set_warm_start` to make the next call repeat bitwise
        what it would have done (restarts, observers)."""
        if self._w_prev is None:
            return None
        if self._t_prev is None:      # a legacy warm start restored as it was
            return np.array(self._w_prev)
        return np.column_stack([self._w_prev, self._t_prev])

    def set_warm_start(self, w, iterations: int | None = None) -> None:
        """Restore a warm start saved from :attr:`warm_start` (None: cold start), and
        optionally the GMRES iteration count reported by :attr:`last_iterations`.  Also
        accepted, from checkpoints written before the times were kept: the last solution
        (3N,) or the last two stacked (2, 3N), extrapolated as then (equal steps)."""
        self._w_prev = self._t_prev = None
        if w is not None:
            w = np.array(w, dtype=np.float64)
            m3 = 3 * self.n_points
            if w.ndim == 2 and w.shape[1] == m3 + 1:
                self._w_prev, self._t_prev = np.ascontiguousarray(w[:, :m3]), w[:, m3].copy()
            else:
                self._w_prev = w
        if iterations is not None:
            self.last_iterations = int(iterations)

    def _initial_guess(self, b, t: float = 0.0):
        """GMRES start: the polynomial through the last ``warm_start_order + 1`` solutions at
        distinct call times, evaluated at this call's time t (Lagrange form).  Along a
        trajectory its error is O(dt^(order + 1)): at the default order 2 (quadratic) the
        heaviest paper scene needs 1.8 Arnoldi steps per solve on average against 4.1 with
        the linear extrapolation (docs/reports/performance.md section 9).  Fewer points when
        fewer are known, when two calls shared a time (only the newer is kept, see
        _remember) or when t lies outside [t_newest, t_newest + 4 (t_newest - t_next)]
        (a jump, e.g. a new initial state: the last solution alone); b with no history."""
        wp = self._w_prev
        if wp is None:
            return b
        wp = np.asarray(wp, dtype=np.float64)
        if self._t_prev is None:       # legacy warm start: no times
            if wp.ndim == 2:
                return 2.0 * wp[0] - wp[1] if self.extrapolate else wp[0].copy()
            return wp.reshape(-1).copy()
        ts = self._t_prev
        k = min(len(ts), self.warm_start_order + 1)
        if k >= 2:
            span = ts[0] - ts[1]
            if not (span > 0.0 and 0.0 <= t - ts[0] <= 4.0 * span):
                k = 1
        if k == 1:
            return wp[0].copy()
        weights = [1.0] * k
        for j in range(k):
            for m in range(k):
                if m != j:
                    weights[j] *= (t - ts[m]) / (ts[j] - ts[m])
        w0 = weights[0] * wp[0]
        for j in range(1, k):
            w0 += weights[j] * wp[j]
        return w0

    def _remember(self, w, t: float = 0.0):
        """Keep the solution of the call at time t (newest first, at most 3).  A call at the
        time of the newest replaces it (a second solve at one time, e.g. Heun's corrector
        after its predictor), so the kept times are strictly decreasing along a run."""
        t = float(t)
        if self._w_prev is None or self._t_prev is None or self.warm_start_order == 0:
            self._w_prev, self._t_prev = w[None, :].copy(), np.array([t])
            return
        keep = 1 if t == self._t_prev[0] else 0
        if t < self._t_prev[0]:      # time went back (a rerun from an earlier state)
            keep = len(self._t_prev)
        self._w_prev = np.vstack([w[None, :], self._w_prev[keep:2 + keep]])
        self._t_prev = np.concatenate([[t], self._t_prev[keep:2 + keep]])

    def extrapolated_velocity(self, points, t: float = 0.0):
        """The velocity (N, 3) at time t of the nodes ``points`` from the kept solutions of the
        last calls, without a solve: their polynomial in time (the warm start of
        :meth:`_initial_guess`) evaluated at t and undeflated at these nodes, as
        :meth:`velocity` undeflates its solution.  None at lambda = 1 (no density is solved
        for) or with no kept solution.  Its error is the warm start's, O(dt^3) along a
        trajectory; the warm start itself is left as it was.  None also for a subclass (another
        formulation, whose kept solutions are not this density)."""
        if (type(self) is not StokesSolver or self.viscosity_ratio == 1.0 or self._w_prev is None
                or self._t_prev is None):
            return None      # (another formulation keeps other solutions)
        x = self._geometry(points)
        n = self.n_points
        w = np.asarray(self._initial_guess(np.zeros(3 * n), t), dtype=np.float64)
        bk.rigid_modes(x, self._w, self._V)
        u = np.empty(3 * n)
        bk.remove_rigid_part(np.ascontiguousarray(w), self._V, self._w, self.kappa / (1.0 + self.kappa), u)
        return u.reshape(n, 3)

    def _solve_second_kind(self, x, rhs, t: float = 0.0, filled: bool = False):
        """Solve u - kappa D[u] = rhs with normal-mode and rigid-mode Wielandt deflation (t:
        the time of the call, for the warm start; ``filled``: the pair weights are already
        those of x)."""
        n = self.n_points
        kap = self.kappa
        a = self._a.reshape(-1)
        nv3 = np.empty((n, 3))
        bk.normal_field(self._w, self._a, True, nv3)    # unit vertex normals a_j / |a_j|
        nv = nv3.reshape(-1)
        V = self._V
        bk.rigid_modes(x, self._w, V)
        wts = self._w
        op = tuple(DeflatedOperator(x=x, a3=self._a, a=a, nv=nv, w=wts, V=V, kappa=kap))
        fmm = self.backend == "fmm"
        flux = _fmm.stresslet_flux(x, self._a, self.fmm_eps) if fmm else None
        mat = self._mat   # the dense matrix, the pair weights (GMRES fills them) or None
        if self.dense:
            bk.stresslet_matrix(x, self._a, mat)

        def matvec(u):  # the residual report after max_iterations; the operator of the fmm path
            if fmm:
                ku = self._stresslet_fmm(x, u.reshape(n, 3), flux).reshape(-1)
            elif self.dense:
                ku = mat @ u
            elif mat is not None:     # the pair weights, filled by the GMRES call
                out = np.empty((n, 3))
                bk.stresslet_sum_weights(x, mat, u.reshape(n, 3), out)
                ku = out.reshape(-1)
            else:
                out = np.empty((n, 3))
                bk.stresslet_sum(x, self._a, u.reshape(n, 3), out)
                ku = out.reshape(-1)
            res = np.empty_like(u)
            bk.deflated_operator(op, ku, u, res)
            return res

        b = rhs.reshape(-1)
        w0 = self._initial_guess(b, t)
        # GMRES in one compiled call
        if fmm:  # the FMM cannot be called from compiled code: Python GMRES, same algorithm
            w, its = gmres(matvec, b, w0, self.tol, self.restart, self.max_iterations)
        else:
            w = np.empty_like(b)
            its = int(bk.gmres_deflated(op, mat, b, w0, self.tol, self.restart, self.max_iterations, w,
                                        bool(filled)))
        self.last_residual = None
        if its >= self.max_iterations:
            r = b - matvec(w)
            self.last_residual = float(np.sqrt(_dot(r, r) / max(_dot(b, b), 1e-300)))
        if self.last_residual is not None and self.last_residual > self.tol:
            warnings.warn(f"StokesSolver: GMRES stopped after {its} iterations at relative residual "
                          f"{self.last_residual:.2e} > tol {self.tol:.1e}", RuntimeWarning, stacklevel=3)
        self._remember(w, t)
        self.last_iterations = its
        u = np.empty_like(w)
        bk.remove_rigid_part(w, V, wts, kap / (1.0 + kap), u)   # w - kappa/(1+kappa) P w
        return u.reshape(n, 3)
