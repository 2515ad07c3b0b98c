"""Numba quadrature of the Stokes single and double layers at the nodes of a flat-triangle
P1 surface (no knowledge of scenes, flows or solvers).

Notation: nodes x_j (N, 3), triangles (M, 3) outward CCW, P1 densities at the nodes.
Unnormalised layers (the solver applies 1/(8 pi) and 1/(4 pi)):

    S[f](x_i) = Int G(x - x_i) . f(x) dS(x)
    K[q](x_i) = PV Int (q(x) - q(x_i)) . T(x - x_i) . n(x) dS(x)       (singularity subtracted)

so that the double layer of the design notes is D[q] = K[q] / (4 pi) - q(x_i)
(PV Int T . n dS = -4 pi I on a closed surface).

Quadrature (the "point sum + local correction" split):

* Far triangles: the 3-point vertex rule Int_t g dS ~ (A_t / 3) sum_a g(x_a).  Summed over
  triangles this is a point sum over nodes with weights w_j = lumped area (single layer) or
  area vectors a_j = sum_t A_t n_t / 3 (double layer): one O(N^2) loop, the same as the bare
  point-Stokeslet floor.
* Triangles containing the target (single layer): the Duffy map from the target vertex,
  x = x_i + u (x_1 - x_i) + u v (x_2 - x_1), cancels the 1/r singularity; the u-integral of
  the P1 density is done exactly, leaving a smooth 1-D Gauss-Legendre integral in v.  The
  point sum's vertex-rule value for those triangles is subtracted.
* Triangles containing the target (double layer): exactly zero (the flat triangle contains
  x_i, so r . n_t = 0); the vertex rule also gives zero, so no correction is needed.
* Normal-load subtraction (single layer): each target i integrates its own density
  f - c_i nu (nu a nodal normal field, c_i nu_i the normal part of f_i), legitimate because
  Int G . n dS = 0 at surface points; the pair loop pays 3 extra FMAs for it.
* Strain subtraction (single_layer_rule "strain-subtraction", :func:`single_layer_strain`):
  the target's tangential density a_i is subtracted too, as E_i . l (l = a_j / w_j, the strain
  E_i = b m + m b with E_i . l_i = a_i), and its single layer added back as the vertex-rule
  double layer K[E_i . x](x_i) / 2 (reciprocal identity, see :class:`StrainLoad`), in the same
  pair loop: the whole density then vanishes at the target and its tangential part converges
  at O(h^2) as well.
* Near triangles of the single layer (listed per target by the caller, with the vertex
  nearest the target first): a conical-product Gauss rule on the Duffy map from that vertex,
  minus the vertex-rule value.  The double layer gets no near correction: its subtracted
  integrand is bounded and the vertex rule is already O(h^2) there (a 1-ring correction
  changed its error by 2 %, measured at levels 2 and 3).
* In the fused kernel the point sum skips the target's 1-ring neighbours: all their
  triangles are the target's self or near triangles, so the vertex-rule value the two
  corrections would subtract for them is exactly their point-sum term; the corrections then
  subtract only for the near triangles' outer (2-ring) nodes.  The near rule's points and
  densities are tabulated once per call for every (triangle, starting corner)
  (:func:`near_points`).  Same sums regrouped: equal to round-off (tests/test_kernels.py).
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit, prange

from capsule_fem.mesh.primitives import triangle_cross

from .greens import stokeslet_dot

FOUR_PI = 4.0 * np.pi


# ---------------------------------------------------------------------------------------------
# Argument groups, one per concern.  The named tuples below define each group's layout; the
# kernels take a group as a tuple in that field order and unpack it positionally on entry
# (a NamedTuple or a plain tuple both work).  The solver builds them once (Surface once per
# call: its points change) and passes plain tuples: Numba types a plain tuple of arrays on
# its fast path, a named tuple field by field in Python on every call.
# ---------------------------------------------------------------------------------------------
class Surface(NamedTuple):
    """The P1 surface of one call: points x (N, 3), triangles tris (M, 3) (outward CCW) and
    their nodal geometry (:func:`nodal_geometry`): lumped areas w (N,), area vectors a (N, 3)."""
    x: np.ndarray
    tris: np.ndarray
    w: np.ndarray
    a: np.ndarray


class SelfRule(NamedTuple):
    """The target's own triangles and their rule: CSR (ptr (N+1,), tri, corner) of the
    triangles around each node and the corner (0, 1, 2) the node occupies
    (:func:`capsule_fem.mesh.topology.vertex_rings`); gv, gw the Gauss-Legendre nodes and
    weights on [0, 1] of the 1-D Duffy integral."""
    ptr: np.ndarray
    tri: np.ndarray
    corner: np.ndarray
    gv: np.ndarray
    gw: np.ndarray


class NearRule(NamedTuple):
    """Near-field quadrature tables of the single layer (see :func:`_near_target`).

    ptr (N+1,), tc (K,): CSR of each node's near triangles as 3 t + c; slot (K, 3),
    node_ptr (N+1,), node (L,), ring1 (L,): the merged vertex-rule subtraction
    (:func:`capsule_fem.mesh.topology.near_nodes`); gu, gw: the Gauss-Legendre rule on [0, 1]
    of the conical product; filled per call: wsub (N, max L_i) scratch, area3 (M,) and
    points (3 M nq^2, 9) (:func:`near_points`; 0 rows without near triangles)."""
    ptr: np.ndarray
    tc: np.ndarray
    slot: np.ndarray
    node_ptr: np.ndarray
    node: np.ndarray
    ring1: np.ndarray
    wsub: np.ndarray
    area3: np.ndarray
    points: np.ndarray
    gu: np.ndarray
    gw: np.ndarray


class PointSkip(NamedTuple):
    """Nodes the fused single layer's point sum leaves out for each target, CSR (ptr (N+1,),
    node, sorted per target): the target and, when ring_skipped, its 1-ring neighbours."""
    ptr: np.ndarray
    node: np.ndarray
    ring_skipped: bool


class NormalLoad(NamedTuple):
    """Normal-load subtraction of the single layer: kind 0 none, 1 unit, 2 lumped nodal normal
    field (:func:`normal_field`); nu (N, 3) and c (N,) its work arrays, written by
    :func:`single_layer` (the field and c_i = normal_load(f, nu))."""
    kind: int
    nu: np.ndarray
    c: np.ndarray


class DeflatedOperator(NamedTuple):
    """The Wielandt-deflated second-kind operator (see :func:`deflated_operator`): points x
    (N, 3), area vectors a3 (N, 3) and the same flat a (3N,), unit vertex normals nv (3N,),
    nodal weights w (N,), orthonormal rigid modes V (3N, 6), kappa = (1 - lambda)/(1 + lambda)."""
    x: np.ndarray
    a3: np.ndarray
    a: np.ndarray
    nv: np.ndarray
    w: np.ndarray
    V: np.ndarray
    kappa: float


@njit(cache=True)
def nodal_geometry(x, tris, w, a):
    """Lumped P1 nodal areas w (N,) and nodal area vectors a (N, 3) = sum_t A_t n_t / 3."""
    w[:] = 0.0
    a[:] = 0.0
    for t in range(tris.shape[0]):
        i0, i1, i2 = tris[t, 0], tris[t, 1], tris[t, 2]
        c0, c1, c2 = triangle_cross(x, i0, i1, i2)
        area3 = 0.5 * np.sqrt(c0 * c0 + c1 * c1 + c2 * c2) / 3.0
        for i in (i0, i1, i2):
            w[i] += area3
            a[i, 0] += c0 / 6.0
            a[i, 1] += c1 / 6.0
            a[i, 2] += c2 / 6.0


@njit(cache=True, inline="always")
def _by_component(x, out):
    """out[k, j] = x[j, k]: the (N, 3) rows as three contiguous (N,) columns.  The pair loops
    read the source node j's coordinates from these, so that the loop over j runs on unit-stride
    arrays and compiles to vector instructions (measured in docs/reports/performance.md,
    section 10); the arithmetic per pair is unchanged."""
    for j in range(x.shape[0]):
        out[0, j] = x[j, 0]
        out[1, j] = x[j, 1]
        out[2, j] = x[j, 2]


@njit(cache=True, inline="always")
def _inverse_distance(d2):
    """1 / sqrt(d2), and 0 at d2 == 0 (a coincident pair), without a branch, so that the pair
    loops that call it stay vectorisable."""
    inv = 1.0 / np.sqrt(d2 + (d2 == 0.0))
    return inv * (d2 != 0.0)


@njit(cache=True, parallel=True, fastmath=True)
def stokeslet_sum(x, g, out):
    """out_i = sum_{j != i} G(x_j - x_i) . g_j  (the bare N^2 point-Stokeslet sum)."""
    n = x.shape[0]
    X = np.empty((3, n))
    F = np.empty((3, n))
    _by_component(x, X)
    _by_component(g, F)
    for i in prange(n):
        xi0 = X[0, i]; xi1 = X[1, i]; xi2 = X[2, i]
        s0 = 0.0; s1 = 0.0; s2 = 0.0
        for j in range(n):
            r0 = X[0, j] - xi0; r1 = X[1, j] - xi1; r2 = X[2, j] - xi2
            d2 = r0 * r0 + r1 * r1 + r2 * r2
            inv = _inverse_distance(d2)   # the j == i term is excluded: d2 == 0 there
            c = (r0 * F[0, j] + r1 * F[1, j] + r2 * F[2, j]) * inv * inv * inv
            s0 += F[0, j] * inv + r0 * c
            s1 += F[1, j] * inv + r1 * c
            s2 += F[2, j] * inv + r2 * c
        out[i, 0] = s0; out[i, 1] = s1; out[i, 2] = s2


# The double-layer pair loops below take the points X, area vectors A and density Q by
# component ((3, N), :func:`_by_component`).
@njit(cache=True, inline="always", fastmath=True)
def _stresslet_factor(X, A, j, xi0, xi1, xi2):
    """(r, g) of one node pair of the vertex-rule double layer: r = x_j - x_i and the part that
    depends on the geometry only, g = -6 (r . a_j) / |r|^5 (0 at r = 0)."""
    r0 = X[0, j] - xi0; r1 = X[1, j] - xi1; r2 = X[2, j] - xi2
    d2 = r0 * r0 + r1 * r1 + r2 * r2
    inv = _inverse_distance(d2)
    inv2 = inv * inv
    return r0, r1, r2, -6.0 * (r0 * A[0, j] + r1 * A[1, j] + r2 * A[2, j]) * inv * inv2 * inv2


@njit(cache=True, inline="always", fastmath=True)
def _stresslet_term(Q, j, qi0, qi1, qi2, r0, r1, r2, g):
    """(q_j - q_i) . T . a_j of one pair from its (r, g): r ((q_j - q_i) . r) g."""
    c = ((Q[0, j] - qi0) * r0 + (Q[1, j] - qi1) * r1 + (Q[2, j] - qi2) * r2) * g
    return r0 * c, r1 * c, r2 * c


@njit(cache=True, inline="always", fastmath=True)
def _stresslet_target(i, X, A, Q):
    """sum_{j != i} (q_j - q_i) . T(x_j - x_i) . a_j at node i: one row of the vertex-rule
    double layer (shared by stresslet_sum and the matrix-free GMRES operator)."""
    xi0 = X[0, i]; xi1 = X[1, i]; xi2 = X[2, i]
    qi0 = Q[0, i]; qi1 = Q[1, i]; qi2 = Q[2, i]
    s0 = 0.0; s1 = 0.0; s2 = 0.0
    for j in range(X.shape[1]):
        r0, r1, r2, g = _stresslet_factor(X, A, j, xi0, xi1, xi2)
        t0, t1, t2 = _stresslet_term(Q, j, qi0, qi1, qi2, r0, r1, r2, g)
        s0 += t0; s1 += t1; s2 += t2
    return s0, s1, s2


@njit(cache=True, parallel=True, fastmath=True)
def stresslet_sum(x, a, q, out):
    """out_i = sum_{j != i} (q_j - q_i) . T(x_j - x_i) . a_j   (vertex rule of K[q])."""
    n = x.shape[0]
    X = np.empty((3, n)); A = np.empty((3, n)); Q = np.empty((3, n))
    _by_component(x, X); _by_component(a, A); _by_component(q, Q)
    for i in prange(n):
        out[i, 0], out[i, 1], out[i, 2] = _stresslet_target(i, X, A, Q)


@njit(cache=True, inline="always", fastmath=True)
def _stresslet_row(i, X, A, G):
    """Row i of the pair weights: G[i, j] = g of :func:`_stresslet_factor`."""
    xi0 = X[0, i]; xi1 = X[1, i]; xi2 = X[2, i]
    for j in range(X.shape[1]):
        G[i, j] = _stresslet_factor(X, A, j, xi0, xi1, xi2)[3]


@njit(cache=True, parallel=True, fastmath=True)
def stresslet_weights(x, a, G):
    """G[i, j] = -6 (r . a_j) / |r|^5, r = x_j - x_i (0 at j = i): the part of the vertex-rule
    double layer that depends on the geometry only, (N, N).  Computed once per solve, it makes
    every GMRES application of K a sum without square roots or divisions
    (:func:`_stresslet_target_weights`), for N^2 doubles of memory (the dense matrix of K
    takes 9 N^2)."""
    n = x.shape[0]
    X = np.empty((3, n)); A = np.empty((3, n))
    _by_component(x, X); _by_component(a, A)
    for i in prange(n):
        _stresslet_row(i, X, A, G)


@njit(cache=True, inline="always", fastmath=True)
def _stresslet_target_weights(i, X, G, Q):
    """:func:`_stresslet_target` with the geometry factor taken from G (stresslet_weights)."""
    xi0 = X[0, i]; xi1 = X[1, i]; xi2 = X[2, i]
    qi0 = Q[0, i]; qi1 = Q[1, i]; qi2 = Q[2, i]
    s0 = 0.0; s1 = 0.0; s2 = 0.0
    for j in range(X.shape[1]):
        t0, t1, t2 = _stresslet_term(Q, j, qi0, qi1, qi2, X[0, j] - xi0, X[1, j] - xi1,
                                     X[2, j] - xi2, G[i, j])
        s0 += t0; s1 += t1; s2 += t2
    return s0, s1, s2


@njit(cache=True, inline="always", fastmath=True)
def _stresslet_target_fill(i, X, A, G, Q):
    """:func:`_stresslet_target_weights` after computing row i of G (the first GMRES
    application of a solve fills G, the later ones read it)."""
    _stresslet_row(i, X, A, G)
    return _stresslet_target_weights(i, X, G, Q)


@njit(cache=True, parallel=True, fastmath=True)
def stresslet_sum_weights(x, G, q, out):
    """:func:`stresslet_sum` through the weights G of :func:`stresslet_weights`."""
    n = x.shape[0]
    X = np.empty((3, n)); Q = np.empty((3, n))
    _by_component(x, X); _by_component(q, Q)
    for i in prange(n):
        out[i, 0], out[i, 1], out[i, 2] = _stresslet_target_weights(i, X, G, Q)


@njit(cache=True, parallel=True, fastmath=True)
def stresslet_matrix(x, a, mat):
    """Dense (3N, 3N) matrix of q -> K[q] (vertex rule, singularity subtracted)."""
    n = x.shape[0]
    for i in prange(n):
        xi0 = x[i, 0]; xi1 = x[i, 1]; xi2 = x[i, 2]
        d00 = 0.0; d01 = 0.0; d02 = 0.0; d11 = 0.0; d12 = 0.0; d22 = 0.0
        for j in range(n):
            if j == i:
                continue
            r0 = x[j, 0] - xi0; r1 = x[j, 1] - xi1; r2 = x[j, 2] - xi2
            d2 = r0 * r0 + r1 * r1 + r2 * r2
            inv = 1.0 / np.sqrt(d2)
            c = -6.0 * (r0 * a[j, 0] + r1 * a[j, 1] + r2 * a[j, 2]) * inv / (d2 * d2)
            # block (i, j): out_i,k += c r_k r_m q_j,m  (symmetric 3x3)
            b00 = c * r0 * r0; b01 = c * r0 * r1; b02 = c * r0 * r2
            b11 = c * r1 * r1; b12 = c * r1 * r2; b22 = c * r2 * r2
            mat[3 * i, 3 * j] = b00; mat[3 * i, 3 * j + 1] = b01; mat[3 * i, 3 * j + 2] = b02
            mat[3 * i + 1, 3 * j] = b01; mat[3 * i + 1, 3 * j + 1] = b11; mat[3 * i + 1, 3 * j + 2] = b12
            mat[3 * i + 2, 3 * j] = b02; mat[3 * i + 2, 3 * j + 1] = b12; mat[3 * i + 2, 3 * j + 2] = b22
            d00 += b00; d01 += b01; d02 += b02; d11 += b11; d12 += b12; d22 += b22
        mat[3 * i, 3 * i] = -d00; mat[3 * i, 3 * i + 1] = -d01; mat[3 * i, 3 * i + 2] = -d02
        mat[3 * i + 1, 3 * i] = -d01; mat[3 * i + 1, 3 * i + 1] = -d11; mat[3 * i + 1, 3 * i + 2] = -d12
        mat[3 * i + 2, 3 * i] = -d02; mat[3 * i + 2, 3 * i + 1] = -d12; mat[3 * i + 2, 3 * i + 2] = -d22


@njit(cache=True, fastmath=True)
def _self_target(i, x, tris, rule, f, nu, ci, vertex_rule):
    """Self-triangle correction of node i for the density f - ci nu (see
    stokeslet_self_correction); vertex_rule = False leaves out the vertex-rule subtraction
    (the fused single layer, whose point sum skips the target's 1-ring instead)."""
    ptr, ring_tri, ring_corner, gv, gw = rule     # SelfRule
    nq = gv.shape[0]
    s0 = 0.0; s1 = 0.0; s2 = 0.0
    # density at the target vertex (its normal part is removed when ci is the target's
    # normal load, see single_layer)
    q00 = f[i, 0] - ci * nu[i, 0]; q01 = f[i, 1] - ci * nu[i, 1]; q02 = f[i, 2] - ci * nu[i, 2]
    for k in range(ptr[i], ptr[i + 1]):
        t = ring_tri[k]
        c = ring_corner[k]
        i1 = tris[t, (c + 1) % 3]
        i2 = tris[t, (c + 2) % 3]
        e10 = x[i1, 0] - x[i, 0]; e11 = x[i1, 1] - x[i, 1]; e12 = x[i1, 2] - x[i, 2]
        e20 = x[i2, 0] - x[i, 0]; e21 = x[i2, 1] - x[i, 1]; e22 = x[i2, 2] - x[i, 2]
        c0 = e11 * e22 - e12 * e21
        c1 = e12 * e20 - e10 * e22
        c2 = e10 * e21 - e11 * e20
        area = 0.5 * np.sqrt(c0 * c0 + c1 * c1 + c2 * c2)
        q10 = f[i1, 0] - ci * nu[i1, 0]; q11 = f[i1, 1] - ci * nu[i1, 1]; q12 = f[i1, 2] - ci * nu[i1, 2]
        q20 = f[i2, 0] - ci * nu[i2, 0]; q21 = f[i2, 1] - ci * nu[i2, 1]; q22 = f[i2, 2] - ci * nu[i2, 2]
        a0 = 0.0; a1 = 0.0; a2 = 0.0
        for m in range(nq):
            v = gv[m]
            d0 = (1.0 - v) * e10 + v * e20
            d1 = (1.0 - v) * e11 + v * e21
            d2 = (1.0 - v) * e12 + v * e22
            p0 = q00 + (1.0 - v) * q10 + v * q20
            p1 = q01 + (1.0 - v) * q11 + v * q21
            p2 = q02 + (1.0 - v) * q12 + v * q22
            g0, g1, g2 = stokeslet_dot(d0, d1, d2, p0, p1, p2)
            a0 += gw[m] * g0; a1 += gw[m] * g1; a2 += gw[m] * g2
        if vertex_rule:
            v10, v11, v12 = stokeslet_dot(e10, e11, e12, q10, q11, q12)
            v20, v21, v22 = stokeslet_dot(e20, e21, e22, q20, q21, q22)
            a0 -= (v10 + v20) / 3.0; a1 -= (v11 + v21) / 3.0; a2 -= (v12 + v22) / 3.0
        s0 += area * a0; s1 += area * a1; s2 += area * a2
    return s0, s1, s2


@njit(cache=True, parallel=True)
def stokeslet_self_correction(x, tris, rule, f, nu, c, out):
    """out_i += sum over triangles t containing node i of
    [Duffy-rule Int_t G(x - x_i) . q dS  -  vertex-rule value (A_t/3) sum_{a != i} G(x_a - x_i) . q_a],
    q = f - c_i nu the target's density (c = 0: plain f).

    rule: :class:`SelfRule`, the CSR list of the triangles around each node with the corner
    the node occupies, and the Gauss-Legendre nodes and weights on [0, 1].
    Duffy with the u-integral exact: Int_t G . f dS = A Int_0^1 G(d(v)) . (f_i + (1-v) f_1 + v f_2) dv,
    d(v) = (1 - v)(x_1 - x_i) + v (x_2 - x_i)  (G is homogeneous of degree -1).
    """
    for i in prange(x.shape[0]):
        s0, s1, s2 = _self_target(i, x, tris, rule, f, nu, c[i], True)
        out[i, 0] += s0; out[i, 1] += s1; out[i, 2] += s2


@njit(cache=True, parallel=True, fastmath=True)
def near_points(x, tris, f, nu, near):
    """:func:`_near_points` as a kernel of its own (the FMM path and the tests call it; the
    fused single layers inline the loop into their own parallel region)."""
    _near_points(x, tris, f, nu, near)


@njit(cache=True, inline="always", fastmath=True)
def _near_points(x, tris, f, nu, near):
    """Quadrature points of every (triangle, starting corner) pair for the near correction,
    written to near.points and near.area3 (:class:`NearRule`):
    the conical-product Gauss rule on the Duffy map from corner c, x = x_j0 + u (x_j1 - x_j0)
    + u v (x_j2 - x_j1) (j0 = tris[t, c], CCW), Jacobian 2 A u.  Row p = (3 t + c) nq^2 +
    mu nq + mv of P (3 M nq^2, 9) holds the point (columns 0-2), w_p f(x_p) (3-5) and
    w_p nu(x_p) (6-8), w_p the rule's weight times the Jacobian and f, nu the P1
    interpolants; area3[t] = A_t / 3.  These do not depend on the target, so they are made once
    per call instead of once per (target, triangle).  O(M), parallel over triangles (each
    writes only its own rows, so the values do not depend on the thread count)."""
    nptr, near_tc, near_slot, nnptr, nnode, ring1, wsub, area3, P, gu, gw = near   # NearRule
    nq = gu.shape[0]
    nq2 = nq * nq
    if P.shape[0] == 0:   # no near triangles (near_rings = 0)
        return
    if P.shape[0] != 3 * tris.shape[0] * nq2 or P.shape[1] != 9 or area3.shape[0] != tris.shape[0]:
        raise ValueError("near_points: P must be (3 M nq^2, 9) and area3 (M,)")
    # the rule on the reference triangle: barycentric b1, b2 and weight / (2 A) per point
    B1 = np.empty(nq2); B2 = np.empty(nq2); W = np.empty(nq2)
    for mu in range(nq):
        for mv in range(nq):
            k = mu * nq + mv
            B1[k] = gu[mu] * (1.0 - gu[mv]); B2[k] = gu[mu] * gu[mv]; W[k] = gw[mu] * gw[mv] * gu[mu]
    for t in prange(tris.shape[0]):
        for c in range(3):
            j0 = tris[t, c]; j1 = tris[t, (c + 1) % 3]; j2 = tris[t, (c + 2) % 3]
            x00 = x[j0, 0]; x01 = x[j0, 1]; x02 = x[j0, 2]
            e10 = x[j1, 0] - x00; e11 = x[j1, 1] - x01; e12 = x[j1, 2] - x02
            e20 = x[j2, 0] - x00; e21 = x[j2, 1] - x01; e22 = x[j2, 2] - x02
            c0 = e11 * e22 - e12 * e21
            c1 = e12 * e20 - e10 * e22
            c2 = e10 * e21 - e11 * e20
            jac = np.sqrt(c0 * c0 + c1 * c1 + c2 * c2)  # 2 A
            if c == 0:
                area3[t] = jac / 6.0
            f00 = f[j0, 0]; f01 = f[j0, 1]; f02 = f[j0, 2]
            g10 = f[j1, 0] - f00; g11 = f[j1, 1] - f01; g12 = f[j1, 2] - f02
            g20 = f[j2, 0] - f00; g21 = f[j2, 1] - f01; g22 = f[j2, 2] - f02
            n00 = nu[j0, 0]; n01 = nu[j0, 1]; n02 = nu[j0, 2]
            m10 = nu[j1, 0] - n00; m11 = nu[j1, 1] - n01; m12 = nu[j1, 2] - n02
            m20 = nu[j2, 0] - n00; m21 = nu[j2, 1] - n01; m22 = nu[j2, 2] - n02
            base = (3 * t + c) * nq2
            for k in range(nq2):
                p = base + k
                b1 = B1[k]; b2 = B2[k]; wgt = jac * W[k]
                P[p, 0] = x00 + b1 * e10 + b2 * e20
                P[p, 1] = x01 + b1 * e11 + b2 * e21
                P[p, 2] = x02 + b1 * e12 + b2 * e22
                P[p, 3] = wgt * (f00 + b1 * g10 + b2 * g20)
                P[p, 4] = wgt * (f01 + b1 * g11 + b2 * g21)
                P[p, 5] = wgt * (f02 + b1 * g12 + b2 * g22)
                P[p, 6] = wgt * (n00 + b1 * m10 + b2 * m20)
                P[p, 7] = wgt * (n01 + b1 * m11 + b2 * m21)
                P[p, 8] = wgt * (n02 + b1 * m12 + b2 * m22)


@njit(cache=True, fastmath=True)
def _near_target(i, x, near, f, nu, ci, skip_ring1):
    """Near-triangle correction of node i for the single layer of the density f - ci nu
    (near: :class:`NearRule`, unpacked as ptr, near_tc, near_slot, nnptr, nnode, ring1,
    wsub, area3, P, gu, gw).

    near_tc[k] = 3 t + c: the k-th near triangle t of node i and the corner c nearest the
    target (chosen once by the caller), whose Duffy map from that corner gives the rule's
    points in P (see near_points; the density at a point is P[p, 3:6] - ci P[p, 6:9]), minus
    the vertex rule (A/3) sum_a G(x_a - x_i) . f_a that the point sum gave the triangle.

    The vertex-rule part is merged per node: nnode[nnptr[i]:nnptr[i+1]] are the distinct
    vertices of i's near triangles, near_slot[k] the positions of triangle k's vertices in that
    list, and wsub[i, :] (scratch) accumulates sum over i's near triangles holding a node of
    A_t / 3, so each node costs one Stokeslet instead of one per triangle holding it (~18
    instead of ~52 per target on an icosphere).  skip_ring1: leave out the nodes flagged in
    ring1 (the target's 1-ring neighbours: all their triangles are the target's self or near
    triangles, so their vertex-rule weight is their whole lumped area, and the fused single
    layer leaves them out of its point sum instead).
    """
    ptr, near_tc, near_slot, nnptr, nnode, ring1, wsub, area3, P, gu, gw = near   # NearRule
    nq2 = gu.shape[0] * gu.shape[0]
    s0 = 0.0; s1 = 0.0; s2 = 0.0
    xi0 = x[i, 0]; xi1 = x[i, 1]; xi2 = x[i, 2]
    m0 = nnptr[i]
    for q in range(nnptr[i + 1] - m0):
        wsub[i, q] = 0.0
    for k in range(ptr[i], ptr[i + 1]):
        tc = near_tc[k]
        base = tc * nq2
        for p in range(base, base + nq2):
            v0, v1, v2 = stokeslet_dot(P[p, 0] - xi0, P[p, 1] - xi1, P[p, 2] - xi2,
                                       P[p, 3] - ci * P[p, 6], P[p, 4] - ci * P[p, 7],
                                       P[p, 5] - ci * P[p, 8])
            s0 += v0; s1 += v1; s2 += v2
        third = area3[tc // 3]
        wsub[i, near_slot[k, 0]] += third
        wsub[i, near_slot[k, 1]] += third
        wsub[i, near_slot[k, 2]] += third
    for q in range(nnptr[i + 1] - m0):
        if skip_ring1 and ring1[m0 + q]:
            continue
        j = nnode[m0 + q]
        wq = wsub[i, q]
        v0, v1, v2 = stokeslet_dot(x[j, 0] - xi0, x[j, 1] - xi1, x[j, 2] - xi2,
                                   f[j, 0] - ci * nu[j, 0], f[j, 1] - ci * nu[j, 1], f[j, 2] - ci * nu[j, 2])
        s0 -= wq * v0; s1 -= wq * v1; s2 -= wq * v2
    return s0, s1, s2


@njit(cache=True, parallel=True)
def near_correction(x, near, f, nu, c, out):
    """out_i += near-triangle correction of the single layer of f - c_i nu (see _near_target;
    near.points, near.area3 from near_points of the same f and nu)."""
    for i in prange(x.shape[0]):
        s0, s1, s2 = _near_target(i, x, near, f, nu, c[i], False)
        out[i, 0] += s0; out[i, 1] += s1; out[i, 2] += s2


@njit(cache=True, parallel=True)
def stresslet_flux(x, a, out):
    """out_i = sum_{j != i} T(x_j - x_i) . a_j  (3, 3) per node: the vertex rule of
    PV Int T_ijk n_k dS, which is -4 pi I on a closed surface."""
    n = x.shape[0]
    for i in prange(n):
        for p in range(3):
            for m in range(3):
                out[i, p, m] = 0.0
        for j in range(n):
            if j == i:
                continue
            r0 = x[j, 0] - x[i, 0]; r1 = x[j, 1] - x[i, 1]; r2 = x[j, 2] - x[i, 2]
            d2 = r0 * r0 + r1 * r1 + r2 * r2
            c = -6.0 * (r0 * a[j, 0] + r1 * a[j, 1] + r2 * a[j, 2]) / (d2 * d2 * np.sqrt(d2))
            r = (r0, r1, r2)
            for p in range(3):
                for m in range(3):
                    out[i, p, m] += c * r[p] * r[m]


@njit(cache=True)
def normal_field(w, a, unit, nu):
    """Nodal normal field of the normal-load subtraction: nu_j = a_j / |a_j| (unit = True: the
    area-weighted vertex normal) or a_j / w_j (the lumped P1 projection of the face normals;
    a uniform pressure p puts exactly the load p a_j / w_j on the nodes)."""
    for j in range(a.shape[0]):
        if unit:
            s = 1.0 / np.sqrt(a[j, 0] * a[j, 0] + a[j, 1] * a[j, 1] + a[j, 2] * a[j, 2])
        else:
            s = 1.0 / w[j]
        nu[j, 0] = a[j, 0] * s; nu[j, 1] = a[j, 1] * s; nu[j, 2] = a[j, 2] * s


@njit(cache=True)
def normal_load(f, nu, c):
    """c_i = (f_i . nu_i) / (nu_i . nu_i): the multiple of the nodal normal field nu that
    carries f's normal load at node i (f_i - c_i nu_i is tangential)."""
    for i in range(f.shape[0]):
        c[i] = ((f[i, 0] * nu[i, 0] + f[i, 1] * nu[i, 1] + f[i, 2] * nu[i, 2])
                / (nu[i, 0] * nu[i, 0] + nu[i, 1] * nu[i, 1] + nu[i, 2] * nu[i, 2]))


@njit(cache=True, inline="always", fastmath=True)
def _point_term(X, WF, WN, j, xi0, xi1, xi2, ci):
    """One pair of :func:`_point_sum`: G(r) . (wf_j - ci wn_j) with r = x_j - x_i, and r, 1/|r|
    (0 for a coincident pair, branch-free)."""
    r0 = X[0, j] - xi0; r1 = X[1, j] - xi1; r2 = X[2, j] - xi2
    d2 = r0 * r0 + r1 * r1 + r2 * r2
    inv = _inverse_distance(d2)
    g0 = WF[0, j] - ci * WN[0, j]
    g1 = WF[1, j] - ci * WN[1, j]
    g2 = WF[2, j] - ci * WN[2, j]
    cc = (r0 * g0 + r1 * g1 + r2 * g2) * inv * inv * inv
    return g0 * inv + r0 * cc, g1 * inv + r1 * cc, g2 * inv + r2 * cc, r0, r1, r2, inv


@njit(cache=True, inline="always", fastmath=True)
def _point_sum(X, WF, WN, xi0, xi1, xi2, ci):
    """sum_{j: x_j != x_i} G(x_j - x_i) . (wf_j - ci wn_j) over all nodes (X, WF, WN by
    component, (3, N)); the coincident target is masked branch-free, as in stokeslet_sum, so
    that the whole loop runs on vector instructions."""
    s0 = 0.0; s1 = 0.0; s2 = 0.0
    for j in range(X.shape[1]):
        t0, t1, t2, r0, r1, r2, inv = _point_term(X, WF, WN, j, xi0, xi1, xi2, ci)
        s0 += t0; s1 += t1; s2 += t2
    return s0, s1, s2


@njit(cache=True, inline="always", fastmath=True)
def _point_sum_weights(X, WF, WN, A, G, i, xi0, xi1, xi2, ci):
    """:func:`_point_sum`, writing row i of the double layer's pair weights G on the way: G[i, j]
    = g of :func:`_stresslet_factor` (A: the area vectors by component), from the r and 1/|r|
    the single layer computes anyway, so that a solve at lambda != 1 does not take the square
    roots and divisions of its N^2 pairs twice (:func:`single_layer_weights`)."""
    s0 = 0.0; s1 = 0.0; s2 = 0.0
    for j in range(X.shape[1]):
        t0, t1, t2, r0, r1, r2, inv = _point_term(X, WF, WN, j, xi0, xi1, xi2, ci)
        s0 += t0; s1 += t1; s2 += t2
        inv2 = inv * inv
        G[i, j] = -6.0 * (r0 * A[0, j] + r1 * A[1, j] + r2 * A[2, j]) * inv * inv2 * inv2
    return s0, s1, s2


@njit(cache=True, inline="always", fastmath=True)
def _single_layer_start(surf, f, load, near):
    """The target-independent part of :func:`single_layer`: the normal load (work arrays of
    ``load``), the points and the pre-weighted densities by component (X, w f, w nu: the pair
    loop then costs the floor's arithmetic + 3 FMAs), the near rule's points."""
    x, tris, w, a = surf                   # Surface
    subtract, nu, c = load                 # NormalLoad
    n = x.shape[0]
    if subtract == 0:
        c[:] = 0.0
        nu[:, :] = 0.0
    else:
        normal_field(w, a, subtract == 1, nu)
        normal_load(f, nu, c)
    X = np.empty((3, n))
    wf = np.empty((3, n))
    wn = np.empty((3, n))
    _by_component(x, X)
    for j in range(n):
        for k in range(3):
            wf[k, j] = w[j] * f[j, k]
            wn[k, j] = w[j] * nu[j, k]
    if near[1].shape[0] > 0:               # NearRule.tc: any near triangles
        _near_points(x, tris, f, nu, near)
    return X, wf, wn


@njit(cache=True, inline="always", fastmath=True)
def _single_layer_finish(i, X, wf, wn, s0, s1, s2, surf, f, load, rule, near, skip, out):
    """out_i of :func:`single_layer` from the point sum (s0, s1, s2) over all nodes: minus the
    skipped nodes' terms, plus the self and near corrections."""
    x, tris, w, a = surf                   # Surface
    subtract, nu, c = load                 # NormalLoad
    skip_ptr, skip_node, ring_skipped = skip   # PointSkip
    xi0 = X[0, i]; xi1 = X[1, i]; xi2 = X[2, i]
    ci = c[i]
    for e in range(skip_ptr[i], skip_ptr[i + 1]):
        j = skip_node[e]
        if j != i:
            t0, t1, t2 = stokeslet_dot(X[0, j] - xi0, X[1, j] - xi1, X[2, j] - xi2,
                                       wf[0, j] - ci * wn[0, j], wf[1, j] - ci * wn[1, j],
                                       wf[2, j] - ci * wn[2, j])
            s0 -= t0; s1 -= t1; s2 -= t2
    a0, a1, a2 = _self_target(i, x, tris, rule, f, nu, ci, not ring_skipped)
    b0, b1, b2 = _near_target(i, x, near, f, nu, ci, ring_skipped)
    out[i, 0] = s0 + a0 + b0; out[i, 1] = s1 + a1 + b1; out[i, 2] = s2 + a2 + b2


@njit(cache=True, parallel=True, fastmath=True)
def single_layer(surf, f, load, rule, near, skip, out):
    """Fused single layer at the nodes, out_i = S[f - c_i nu](x_i): point sum with weights w,
    self-triangle and near corrections, all of the target's own density f - c_i nu (one
    parallel launch; same arithmetic as stokeslet_sum + the two corrections).

    surf: :class:`Surface` (x, w, a current); rule: :class:`SelfRule`; near:
    :class:`NearRule`; skip: :class:`PointSkip`.  load (:class:`NormalLoad`): kind
    (``subtract`` below) 0 = plain S[f] (c = 0); 1 / 2 = normal-load subtraction with the unit / lumped
    nodal normal field nu = normal_field(w, a) and c_i = normal_load(f, nu) (both written to
    the work arrays load.nu, load.c).  Then out_i = S[f](x_i) - c_i S[nu](x_i), which is consistent
    because S[n] = 0 at the points of a closed surface (Pozrikidis 1992): the subtracted density
    has no normal part at the target, which removes the O(h) far-field vertex-rule error of the
    normal load, and a uniform normal load c nu gives exactly zero.

    The point sum runs over the nodes not in skip_node[skip_ptr[i]:skip_ptr[i+1]]: the target,
    and with ring_skipped its 1-ring too -- the vertex rule over its self and near triangles
    gives those nodes exactly their lumped weight, which the corrections would subtract again
    (so they subtract nothing for them).  It is summed as all nodes minus the skipped ones:
    one unbroken loop over j vectorises, eight short ones do not.
    """
    X, wf, wn = _single_layer_start(surf, f, load, near)
    c = load[2]
    for i in prange(X.shape[1]):
        s0, s1, s2 = _point_sum(X, wf, wn, X[0, i], X[1, i], X[2, i], c[i])
        _single_layer_finish(i, X, wf, wn, s0, s1, s2, surf, f, load, rule, near, skip, out)


@njit(cache=True, parallel=True, fastmath=True)
def single_layer_weights(surf, f, load, rule, near, skip, out, G):
    """:func:`single_layer`, filling the double layer's pair weights G (N, N) of the same nodes
    on the way (:func:`stresslet_weights`'s values, from the same pair loop): the right-hand
    side of a solve at lambda != 1 and the weights its GMRES then reads
    (``gmres_deflated(..., filled=True)``)."""
    X, wf, wn = _single_layer_start(surf, f, load, near)
    a = surf[3]
    n = X.shape[1]
    A = np.empty((3, n))
    _by_component(a, A)
    c = load[2]
    for i in prange(n):
        s0, s1, s2 = _point_sum_weights(X, wf, wn, A, G, i, X[0, i], X[1, i], X[2, i], c[i])
        _single_layer_finish(i, X, wf, wn, s0, s1, s2, surf, f, load, rule, near, skip, out)


# ---------------------------------------------------------------------------------------------
# Strain subtraction (single_layer_rule "strain-subtraction"): the target's whole density is
# subtracted, its normal part by c_i nu as above, its tangential part a_i by the traction
# field E_i . l of the linear strain E_i = b_i m_i + m_i b_i (l = a_j / w_j the lumped normal
# field, m_i = l_i / |l_i|, b_i = a_i / |l_i|, so E_i . l_i = a_i), whose single layer is known
# from the Lorentz reciprocal identity for the interior flow u = E . x (stress 2 E) at a
# surface point x_i,
#
#     Int G(x - x_i) . (E . n) dS = (1/2) Int (E . (x - x_i)) . T(x - x_i) . n dS = K[E . x](x_i) / 2
#
# (exact on any closed surface, polyhedra included: the subtracted double layer has no jump
# term; l is a P1 stand-in for n, O(h^2) in the result).  Its right side is the vertex-rule
# double layer, second order for this bounded
# integrand; the remainder density f - c_i nu - E_i . l vanishes at the target, so its
# vertex rule is second order too (error per far triangle ~ h^4 / d^2 instead of h^4 / d^3).
# ---------------------------------------------------------------------------------------------
class StrainLoad(NamedTuple):
    """Work arrays of the strain subtraction, written by :func:`single_layer_strain`:
    b (N, 3) = (f_i - c_i nu_i) / |l_i|, m (N, 3) = a_i / |a_i| (:func:`strain_load`), l (N, 3)
    the lumped normal field a_j / w_j that carries E . n (whatever nu the normal load uses:
    w_j l_j = a_j, so the point sum of E . l is the vertex rule of E . n_t on the flat
    triangles; 25-35 % smaller errors than the unit field, levels 2-4), and q (3 M nq^2, 3)
    the weighted l at the near rule's points (:func:`near_field_points`; 0 rows without near
    triangles)."""
    b: np.ndarray
    m: np.ndarray
    l: np.ndarray
    q: np.ndarray


@njit(cache=True)
def strain_load(f, nu, c, w, a, b, m, l):
    """l_j = a_j / w_j, m_i = a_i / |a_i| and b_i = (f_i - c_i nu_i) / |l_i|: the strain
    E_i = b_i m_i + m_i b_i (symmetric, traceless up to round-off: nu_i is parallel to a_i)
    with E_i . l_i = f_i - c_i nu_i, the tangential part of the target's density
    (c_i = normal_load(f, nu))."""
    for i in range(f.shape[0]):
        an = np.sqrt(a[i, 0] * a[i, 0] + a[i, 1] * a[i, 1] + a[i, 2] * a[i, 2])
        s = w[i] / an                      # 1 / |l_i|
        for k in range(3):
            l[i, k] = a[i, k] / w[i]
            m[i, k] = a[i, k] / an
            b[i, k] = (f[i, k] - c[i] * nu[i, k]) * s


@njit(cache=True, fastmath=True)
def near_field_points(x, tris, g, near, Q):
    """Q[p] = w_p g(x_p) at the near rule's points (the rows of near.points, see
    :func:`near_points`), g a P1 field (N, 3)."""
    nq = near[9].shape[0]                  # NearRule.gu
    gu, gw = near[9], near[10]
    nq2 = nq * nq
    if Q.shape[0] == 0:
        return
    B1 = np.empty(nq2); B2 = np.empty(nq2); W = np.empty(nq2)
    for mu in range(nq):
        for mv in range(nq):
            k = mu * nq + mv
            B1[k] = gu[mu] * (1.0 - gu[mv]); B2[k] = gu[mu] * gu[mv]; W[k] = gw[mu] * gw[mv] * gu[mu]
    for t in range(tris.shape[0]):
        for c in range(3):
            j0 = tris[t, c]; j1 = tris[t, (c + 1) % 3]; j2 = tris[t, (c + 2) % 3]
            e10 = x[j1, 0] - x[j0, 0]; e11 = x[j1, 1] - x[j0, 1]; e12 = x[j1, 2] - x[j0, 2]
            e20 = x[j2, 0] - x[j0, 0]; e21 = x[j2, 1] - x[j0, 1]; e22 = x[j2, 2] - x[j0, 2]
            c0 = e11 * e22 - e12 * e21
            c1 = e12 * e20 - e10 * e22
            c2 = e10 * e21 - e11 * e20
            jac = np.sqrt(c0 * c0 + c1 * c1 + c2 * c2)
            base = (3 * t + c) * nq2
            for k in range(nq2):
                b1 = B1[k]; b2 = B2[k]; wgt = jac * W[k]
                for d in range(3):
                    Q[base + k, d] = wgt * (g[j0, d] + b1 * (g[j1, d] - g[j0, d]) + b2 * (g[j2, d] - g[j0, d]))


@njit(cache=True, inline="always")
def _strain_density(f, nu, l, j, ci, b0, b1, b2, m0, m1, m2):
    """f_j - c_i nu_j - E_i . l_j, E_i = b m + m b: target i's subtracted density at node j."""
    n0 = l[j, 0]; n1 = l[j, 1]; n2 = l[j, 2]
    mn = m0 * n0 + m1 * n1 + m2 * n2
    bn = b0 * n0 + b1 * n1 + b2 * n2
    return (f[j, 0] - ci * nu[j, 0] - b0 * mn - m0 * bn, f[j, 1] - ci * nu[j, 1] - b1 * mn - m1 * bn,
            f[j, 2] - ci * nu[j, 2] - b2 * mn - m2 * bn)


@njit(cache=True, inline="always", fastmath=True)
def _strain_identity(r0, r1, r2, a0, a1, a2, b0, b1, b2, m0, m1, m2):
    """The coefficient k of r in node j's vertex-rule term of K[E . x](x_i) / 2,
    (E . r) . T(r) . a_j / 2 = k r, k = -6 (m . r)(b . r)(r . a_j) / |r|^5 (r . E . r = 2 (m . r)(b . r))."""
    d2 = r0 * r0 + r1 * r1 + r2 * r2
    inv = 1.0 / np.sqrt(d2)
    return (-6.0 * (m0 * r0 + m1 * r1 + m2 * r2) * (b0 * r0 + b1 * r1 + b2 * r2)
            * (r0 * a0 + r1 * a1 + r2 * a2) * inv / (d2 * d2))


@njit(cache=True, inline="always", fastmath=True)
def _point_sum_strain(x, wf, wn, a, xi0, xi1, xi2, ci, b0, b1, b2, m0, m1, m2, j0, j1):
    """sum_{j0 <= j < j1} [G(x_j - x_i) . (w_j (f_j - c_i nu_j) - E_i . a_j) + K-term of
    E_i . x at j / 2] (no coincident node in the range; w_j l_j = a_j)."""
    s0 = 0.0; s1 = 0.0; s2 = 0.0
    for j in range(j0, j1):
        r0 = x[j, 0] - xi0; r1 = x[j, 1] - xi1; r2 = x[j, 2] - xi2
        d2 = r0 * r0 + r1 * r1 + r2 * r2
        inv = 1.0 / np.sqrt(d2)
        inv3 = inv / d2
        n0 = a[j, 0]; n1 = a[j, 1]; n2 = a[j, 2]
        mn = m0 * n0 + m1 * n1 + m2 * n2
        bn = b0 * n0 + b1 * n1 + b2 * n2
        g0 = wf[j, 0] - ci * wn[j, 0] - b0 * mn - m0 * bn
        g1 = wf[j, 1] - ci * wn[j, 1] - b1 * mn - m1 * bn
        g2 = wf[j, 2] - ci * wn[j, 2] - b2 * mn - m2 * bn
        k = (-6.0 * (m0 * r0 + m1 * r1 + m2 * r2) * (b0 * r0 + b1 * r1 + b2 * r2)
             * (r0 * n0 + r1 * n1 + r2 * n2) * inv3 / d2)
        cc = (r0 * g0 + r1 * g1 + r2 * g2) * inv3 + k
        s0 += g0 * inv + r0 * cc
        s1 += g1 * inv + r1 * cc
        s2 += g2 * inv + r2 * cc
    return s0, s1, s2


@njit(cache=True)
def _self_target_strain(i, x, tris, rule, f, nu, l, ci, b0, b1, b2, m0, m1, m2, vertex_rule):
    """_self_target for target i's strain-subtracted density (_strain_density)."""
    ptr, ring_tri, ring_corner, gv, gw = rule     # SelfRule
    nq = gv.shape[0]
    s0 = 0.0; s1 = 0.0; s2 = 0.0
    q00, q01, q02 = _strain_density(f, nu, l, i, ci, b0, b1, b2, m0, m1, m2)
    for k in range(ptr[i], ptr[i + 1]):
        t = ring_tri[k]
        c = ring_corner[k]
        i1 = tris[t, (c + 1) % 3]
        i2 = tris[t, (c + 2) % 3]
        e10 = x[i1, 0] - x[i, 0]; e11 = x[i1, 1] - x[i, 1]; e12 = x[i1, 2] - x[i, 2]
        e20 = x[i2, 0] - x[i, 0]; e21 = x[i2, 1] - x[i, 1]; e22 = x[i2, 2] - x[i, 2]
        c0 = e11 * e22 - e12 * e21
        c1 = e12 * e20 - e10 * e22
        c2 = e10 * e21 - e11 * e20
        area = 0.5 * np.sqrt(c0 * c0 + c1 * c1 + c2 * c2)
        q10, q11, q12 = _strain_density(f, nu, l, i1, ci, b0, b1, b2, m0, m1, m2)
        q20, q21, q22 = _strain_density(f, nu, l, i2, ci, b0, b1, b2, m0, m1, m2)
        a0 = 0.0; a1 = 0.0; a2 = 0.0
        for mq in range(nq):
            v = gv[mq]
            d0 = (1.0 - v) * e10 + v * e20
            d1 = (1.0 - v) * e11 + v * e21
            d2 = (1.0 - v) * e12 + v * e22
            p0 = q00 + (1.0 - v) * q10 + v * q20
            p1 = q01 + (1.0 - v) * q11 + v * q21
            p2 = q02 + (1.0 - v) * q12 + v * q22
            g0, g1, g2 = stokeslet_dot(d0, d1, d2, p0, p1, p2)
            a0 += gw[mq] * g0; a1 += gw[mq] * g1; a2 += gw[mq] * g2
        if vertex_rule:
            v10, v11, v12 = stokeslet_dot(e10, e11, e12, q10, q11, q12)
            v20, v21, v22 = stokeslet_dot(e20, e21, e22, q20, q21, q22)
            a0 -= (v10 + v20) / 3.0; a1 -= (v11 + v21) / 3.0; a2 -= (v12 + v22) / 3.0
        s0 += area * a0; s1 += area * a1; s2 += area * a2
    return s0, s1, s2


@njit(cache=True, fastmath=True)
def _near_target_strain(i, x, near, f, nu, l, Q, ci, b0, b1, b2, m0, m1, m2, skip_ring1):
    """_near_target for target i's strain-subtracted density: at a rule point the weighted
    density is P[p, 3:6] - c_i P[p, 6:9] - E_i . Q[p] (E_i linear, l P1, Q[p] = w_p l(x_p))."""
    ptr, near_tc, near_slot, nnptr, nnode, ring1, wsub, area3, P, gu, gw = near   # NearRule
    nq2 = gu.shape[0] * gu.shape[0]
    s0 = 0.0; s1 = 0.0; s2 = 0.0
    xi0 = x[i, 0]; xi1 = x[i, 1]; xi2 = x[i, 2]
    m0_ = nnptr[i]
    for q in range(nnptr[i + 1] - m0_):
        wsub[i, q] = 0.0
    for k in range(ptr[i], ptr[i + 1]):
        tc = near_tc[k]
        base = tc * nq2
        for p in range(base, base + nq2):
            n0 = Q[p, 0]; n1 = Q[p, 1]; n2 = Q[p, 2]
            mn = m0 * n0 + m1 * n1 + m2 * n2
            bn = b0 * n0 + b1 * n1 + b2 * n2
            v0, v1, v2 = stokeslet_dot(P[p, 0] - xi0, P[p, 1] - xi1, P[p, 2] - xi2,
                                       P[p, 3] - ci * P[p, 6] - b0 * mn - m0 * bn,
                                       P[p, 4] - ci * P[p, 7] - b1 * mn - m1 * bn,
                                       P[p, 5] - ci * P[p, 8] - b2 * mn - m2 * bn)
            s0 += v0; s1 += v1; s2 += v2
        third = area3[tc // 3]
        wsub[i, near_slot[k, 0]] += third
        wsub[i, near_slot[k, 1]] += third
        wsub[i, near_slot[k, 2]] += third
    for q in range(nnptr[i + 1] - m0_):
        if skip_ring1 and ring1[m0_ + q]:
            continue
        j = nnode[m0_ + q]
        wq = wsub[i, q]
        g0, g1, g2 = _strain_density(f, nu, l, j, ci, b0, b1, b2, m0, m1, m2)
        v0, v1, v2 = stokeslet_dot(x[j, 0] - xi0, x[j, 1] - xi1, x[j, 2] - xi2, g0, g1, g2)
        s0 -= wq * v0; s1 -= wq * v1; s2 -= wq * v2
    return s0, s1, s2


@njit(cache=True, parallel=True, fastmath=True)
def single_layer_strain(surf, f, load, strain, rule, near, skip, out):
    """Fused single layer with the strain subtraction (single_layer_rule "strain-subtraction"):
    out_i = S[f - c_i nu - E_i . nu](x_i) + K[E_i . x](x_i) / 2, which equals S[f](x_i) on a
    closed surface (see StrainLoad); the arguments as for :func:`single_layer`, whose
    normal-load subtraction (load.kind 1 or 2) it extends, plus strain (:class:`StrainLoad`,
    work arrays).  The point sum skips the same nodes as single_layer's, but the double-layer
    term (vertex rule, no near correction) runs over every node but the target."""
    x, tris, w, a = surf                   # Surface
    subtract, nu, c = load                 # NormalLoad
    bs, ms, ls, Q = strain                 # StrainLoad
    skip_ptr, skip_node, ring_skipped = skip   # PointSkip
    n = x.shape[0]
    normal_field(w, a, subtract == 1, nu)
    normal_load(f, nu, c)
    strain_load(f, nu, c, w, a, bs, ms, ls)
    wf = np.empty((n, 3))
    wn = np.empty((n, 3))
    for j in range(n):
        for k in range(3):
            wf[j, k] = w[j] * f[j, k]
            wn[j, k] = w[j] * nu[j, k]
    if near[1].shape[0] > 0:               # NearRule.tc: any near triangles
        _near_points(x, tris, f, nu, near)
        near_field_points(x, tris, ls, near, Q)
    for i in prange(n):
        xi0 = x[i, 0]; xi1 = x[i, 1]; xi2 = x[i, 2]
        ci = c[i]
        b0 = bs[i, 0]; b1 = bs[i, 1]; b2 = bs[i, 2]
        m0 = ms[i, 0]; m1 = ms[i, 1]; m2 = ms[i, 2]
        s0 = 0.0; s1 = 0.0; s2 = 0.0
        start = 0
        for e in range(skip_ptr[i], skip_ptr[i + 1]):
            j = skip_node[e]
            t0, t1, t2 = _point_sum_strain(x, wf, wn, a, xi0, xi1, xi2, ci, b0, b1, b2, m0, m1, m2,
                                           start, j)
            s0 += t0; s1 += t1; s2 += t2
            if j != i:    # a skipped 1-ring node: its double-layer term only
                r0 = x[j, 0] - xi0; r1 = x[j, 1] - xi1; r2 = x[j, 2] - xi2
                k = _strain_identity(r0, r1, r2, a[j, 0], a[j, 1], a[j, 2], b0, b1, b2, m0, m1, m2)
                s0 += k * r0; s1 += k * r1; s2 += k * r2
            start = j + 1
        t0, t1, t2 = _point_sum_strain(x, wf, wn, a, xi0, xi1, xi2, ci, b0, b1, b2, m0, m1, m2, start, n)
        s0 += t0; s1 += t1; s2 += t2
        a0, a1, a2 = _self_target_strain(i, x, tris, rule, f, nu, ls, ci, b0, b1, b2, m0, m1, m2,
                                         not ring_skipped)
        d0, d1, d2 = _near_target_strain(i, x, near, f, nu, ls, Q, ci, b0, b1, b2, m0, m1, m2, ring_skipped)
        out[i, 0] = s0 + a0 + d0; out[i, 1] = s1 + a1 + d1; out[i, 2] = s2 + a2 + d2


@njit(cache=True, parallel=True, fastmath=True)
def dense_matvec(mat, u, out):
    """out = mat @ u in Numba threads (keeps BLAS threads from contending with Numba's)."""
    n = mat.shape[0]
    for i in prange(n):
        acc = 0.0
        for j in range(n):
            acc += mat[i, j] * u[j]
        out[i] = acc


@njit(cache=True)
def rigid_modes(x, w, V):
    """V (3N, 6): the rigid motions (translations e_k, rotations e_k x (x - c) about the
    w-weighted centroid c), orthonormalised by modified Gram-Schmidt in <u, v> = sum_j w_j u_j.v_j."""
    n = x.shape[0]
    c0 = 0.0; c1 = 0.0; c2 = 0.0; ws = 0.0
    for j in range(n):
        c0 += w[j] * x[j, 0]; c1 += w[j] * x[j, 1]; c2 += w[j] * x[j, 2]; ws += w[j]
    c0 /= ws; c1 /= ws; c2 /= ws
    V[:, :] = 0.0
    for j in range(n):
        r0 = x[j, 0] - c0; r1 = x[j, 1] - c1; r2 = x[j, 2] - c2
        V[3 * j, 0] = 1.0
        V[3 * j + 1, 1] = 1.0
        V[3 * j + 2, 2] = 1.0
        # e_x cross r = (0, -r2, r1); e_y cross r = (r2, 0, -r0); e_z cross r = (-r1, r0, 0)
        V[3 * j + 1, 3] = -r2; V[3 * j + 2, 3] = r1
        V[3 * j, 4] = r2; V[3 * j + 2, 4] = -r0
        V[3 * j, 5] = -r1; V[3 * j + 1, 5] = r0
    m = 3 * n
    for k in range(6):
        for l in range(k):
            s = 0.0
            for i in range(m):
                s += w[i // 3] * V[i, l] * V[i, k]
            for i in range(m):
                V[i, k] -= s * V[i, l]
        s = 0.0
        for i in range(m):
            s += w[i // 3] * V[i, k] * V[i, k]
        s = 1.0 / np.sqrt(s)
        for i in range(m):
            V[i, k] *= s


@njit(cache=True)
def remove_rigid_part(w, V, wts, scale, out):
    """out = w - scale V V^T W w (flat (3N,) vectors; V the orthonormal rigid modes, W the
    nodal weights wts repeated per component): the undeflation u = w - kappa/(1+kappa) P w
    of StokesSolver._solve_second_kind."""
    m = w.shape[0]
    coef = np.zeros(6)
    for i in range(m):
        wi = wts[i // 3] * w[i]
        for k in range(6):
            coef[k] += V[i, k] * wi
    for i in range(m):
        p = 0.0
        for k in range(6):
            p += V[i, k] * coef[k]
        out[i] = w[i] - scale * p


@njit(cache=True)
def deflated_operator(op, ku, u, out):
    """out = u - kappa (D u - N u + P u) with D u = ku / (4 pi) - u (ku = K[u]),
    N u = nv (a . u) / (a . nv) (normal-mode deflation), P u = V V^T W u (rigid modes);
    op: :class:`DeflatedOperator` (a, nv, w, V, kappa used)."""
    x, a3, a, nv, w, V, kappa = op         # DeflatedOperator
    m = u.shape[0]
    au = 0.0
    an = 0.0
    for i in range(m):
        au += a[i] * u[i]
        an += a[i] * nv[i]
    coef = np.zeros(6)
    for i in range(m):
        wu = w[i // 3] * u[i]
        for k in range(6):
            coef[k] += V[i, k] * wu
    r = au / an
    for i in range(m):
        p = 0.0
        for k in range(6):
            p += V[i, k] * coef[k]
        du = ku[i] / FOUR_PI - u[i] - nv[i] * r + p
        out[i] = u[i] - kappa * du


@njit(cache=True, inline="always")
def _deflated_apply(op, mat, u, ku, out, fill, XA):
    """out = (I - kappa (D - N + P)) u, with K[u] by one of three forms of ``mat``: the dense
    matrix of K (3N, 3N); the pair weights G of stresslet_weights (N, N), filled by this call
    when ``fill``; or None, the matrix-free stresslet sum (Numba compiles one branch per type
    of mat).  ku is scratch (3N,); XA = (X, A, Q): the points and area vectors of op by
    component and scratch for u's (:func:`_by_component`, (3, N) each).  Inlined, so that its
    prange loops become parallel loops of the caller (calling a separately compiled parallel
    kernel from compiled code slowed every later parallel launch under the OpenMP layer)."""
    x, a3, a, nv, w, V, kappa = op         # DeflatedOperator
    X, A, Q = XA
    n = x.shape[0]
    kq = ku.reshape((n, 3))
    if mat is not None:
        m3 = u.shape[0]
        if mat.shape[0] == m3:
            for i in prange(m3):
                acc = 0.0
                for j in range(m3):
                    acc += mat[i, j] * u[j]
                ku[i] = acc
        else:
            _by_component(u.reshape((n, 3)), Q)
            if fill:
                for i in prange(n):
                    kq[i, 0], kq[i, 1], kq[i, 2] = _stresslet_target_fill(i, X, A, mat, Q)
            else:
                for i in prange(n):
                    kq[i, 0], kq[i, 1], kq[i, 2] = _stresslet_target_weights(i, X, mat, Q)
    else:
        _by_component(u.reshape((n, 3)), Q)
        for i in prange(n):
            kq[i, 0], kq[i, 1], kq[i, 2] = _stresslet_target(i, X, A, Q)
    deflated_operator(op, ku, u, out)


@njit(cache=True, inline="always")
def _vdot(p, q):
    s = 0.0
    for i in range(p.shape[0]):
        s += p[i] * q[i]
    return s


@njit(cache=True)
def givens_column(H, cs, sn, g, k):
    """GMRES least-squares update for Arnoldi column k: apply the previous Givens rotations
    to H[:, k], make the new one that zeroes H[k+1, k], and rotate the residual vector g.
    Shared by the compiled GMRES below and the Python one of the FMM path (_gmres.py)."""
    for j in range(k):
        t = cs[j] * H[j, k] + sn[j] * H[j + 1, k]
        H[j + 1, k] = -sn[j] * H[j, k] + cs[j] * H[j + 1, k]
        H[j, k] = t
    d = np.hypot(H[k, k], H[k + 1, k])
    cs[k] = H[k, k] / d
    sn[k] = H[k + 1, k] / d
    H[k, k] = d
    H[k + 1, k] = 0.0
    g[k + 1] = -sn[k] * g[k]
    g[k] = cs[k] * g[k]


@njit(cache=True, parallel=True, fastmath=True)
def gmres_deflated(op, mat, b, x0, tol, restart, max_iterations, sol, filled=False):
    """Restarted GMRES (modified Gram-Schmidt Arnoldi, Givens rotations) on the deflated
    second-kind operator of :func:`_deflated_apply` (op: :class:`DeflatedOperator`; mat: the
    dense matrix of K, the (N, N) pair weights of stresslet_weights -- filled by the first
    application of this call --, or None for the matrix-free sum), all in one compiled call (the same
    algorithm as ``stokes.gmres``; it stops when the Givens residual estimate |g_k+1| of the
    Arnoldi cycle is <= tol ||b||, or when the true residual ||b - A x|| <= tol ||b|| at the
    start of a cycle -- the latter is the only check of a warm start that is already good).

    ``filled``: the pair weights in ``mat`` are already those of these nodes
    (:func:`single_layer_weights`), so the first application reads them instead.

    Writes the solution into ``sol`` (3N,) and returns the number of Arnoldi matvecs."""
    m3 = b.shape[0]
    bnorm = np.sqrt(_vdot(b, b))
    if bnorm == 0.0:
        sol[:] = 0.0
        return 0
    sol[:] = x0
    ku = np.empty(m3)
    r = np.empty(m3)
    n = m3 // 3
    XA = (np.empty((3, n)), np.empty((3, n)), np.empty((3, n)))
    _by_component(op[0], XA[0])
    _by_component(op[1], XA[1])
    total = 0
    fill = not filled
    while True:
        _deflated_apply(op, mat, sol, ku, r, fill, XA)
        fill = False
        for i in range(m3):
            r[i] = b[i] - r[i]
        beta = np.sqrt(_vdot(r, r))
        if beta <= tol * bnorm or total >= max_iterations:
            return total
        m = min(restart, max_iterations - total)
        Q = np.empty((m + 1, m3))
        H = np.zeros((m + 1, m))
        cs = np.zeros(m)
        sn = np.zeros(m)
        g = np.zeros(m + 1)
        g[0] = beta
        for i in range(m3):
            Q[0, i] = r[i] / beta
        k_done = 0
        converged = False
        for k in range(m):
            wk = Q[k + 1]
            _deflated_apply(op, mat, Q[k], ku, wk, False, XA)
            total += 1
            for j in range(k + 1):  # modified Gram-Schmidt
                hj = _vdot(Q[j], wk)
                H[j, k] = hj
                for i in range(m3):
                    wk[i] -= hj * Q[j, i]
            h_sub = np.sqrt(_vdot(wk, wk))
            H[k + 1, k] = h_sub
            if h_sub > 0.0:
                for i in range(m3):
                    wk[i] /= h_sub
            givens_column(H, cs, sn, g, k)
            k_done = k + 1
            if abs(g[k + 1]) <= tol * bnorm or h_sub == 0.0:  # converged or happy breakdown
                converged = True
                break
        # back substitution H y = g (upper triangular k_done x k_done), then x += Q^T y
        y = np.zeros(k_done)
        for p in range(k_done - 1, -1, -1):
            s = g[p]
            for q in range(p + 1, k_done):
                s -= H[p, q] * y[q]
            y[p] = s / H[p, p]
        for p in range(k_done):
            yp = y[p]
            for i in range(m3):
                sol[i] += yp * Q[p, i]
        if converged:
            # |g[k+1]| is the residual norm of the updated iterate in exact arithmetic; the
            # true relative residual was 5e-9 to 9.6e-9 at tol 1e-8 in every case checked
            # (lambda 0.01 to 100, sphere and AR 2 / 5 spheroids, levels 2-3, dense and
            # matrix-free): skip the confirming matvec
            return total
