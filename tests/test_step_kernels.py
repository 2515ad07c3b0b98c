"""The per-step bookkeeping kernels (capsule_fem.stepping._kernels) against the numpy expressions
they replace (dynamics.Guards, kinematics.remove_volume_flux, Model.shortest_edge).
Tolerances: float64 round-off of sums over O(10^3) terms (1e-12 relative)."""
import numpy as np
import pytest

from capsule_fem.model import _kernels as mk
from capsule_fem.stepping import _kernels as sk
from capsule_fem.stepping.guards import Guards, InstabilityError
from capsule_fem.mesh.topology import edges
from capsule_fem.mesh.surface import enclosed_volume, surface_area
from capsule_fem.mesh.shapes import spheroid
from capsule_fem.mesh.topology import incidence_operator
from capsule_fem.model.motion import remove_volume_flux as reference_remove_volume_flux


def _mesh():
    m = spheroid(2.0, 2)
    x = m.points * [1.1, 0.9, 1.0] + 0.03 * np.sin(3 * m.points[:, [1, 2, 0]])
    return m, np.ascontiguousarray(x)


def test_volume_flux_kernel_equals_numpy():
    m, x = _mesh()
    v = np.cos(2 * x) + 0.1
    ref = reference_remove_volume_flux(x, m.triangles, v, incidence_operator(m.triangles, len(x)))
    out = np.empty_like(v)
    mk.remove_volume_flux(x, m.triangles.astype(np.int64), v, np.empty_like(x), out)
    assert np.abs(out - ref).max() <= 1e-12 * np.abs(ref).max()


def test_ab2_advance_is_bitwise_the_numpy_expression():
    # same operations in the same order (no fastmath): bitwise equal, so a run's states do
    # not depend on which path took the step
    x, v, vp = (RNG_AB2.normal(size=(50, 3)) for _ in range(3))
    dt, b0, b1 = 1.7e-3, 1.3, -0.3
    x_new, dv = np.empty(150), np.empty(150)
    dmax, vmax = sk.ab2_advance(x.reshape(-1), v.reshape(-1), vp.reshape(-1), dt, b0, b1, x_new, dv)
    np.testing.assert_array_equal(x_new.reshape(50, 3), x + dt * (b0 * v + b1 * vp))
    np.testing.assert_array_equal(dv.reshape(50, 3), v - vp)
    assert dmax == np.abs(v - vp).max() and vmax == np.abs(v).max()


RNG_AB2 = np.random.default_rng(7)


def test_shortest_edge_kernel_equals_numpy():
    m, x = _mesh()
    e = edges(m.triangles)
    d = np.linalg.norm(x[e[:, 1]] - x[e[:, 0]], axis=1).min()
    assert mk.shortest_edge(x, e.astype(np.int64)) == pytest.approx(d, rel=1e-14)


def test_guard_scan_volume_area_and_flags():
    m, x = _mesh()
    tri = m.triangles.astype(np.int64)
    M = len(tri)
    n_old = np.empty((M, 3))
    res = np.zeros(4, np.int64)
    vol, area = sk.guard_scan(x, tri, n_old, False, n_old, np.empty_like(x), res)
    assert res[0] == sk.OK
    assert vol == pytest.approx(enclosed_volume(x, tri), rel=1e-12)
    assert area == pytest.approx(surface_area(x, tri), rel=1e-12)
    # a node pushed through the surface flips its triangles against the old normals
    y = x.copy()
    y[0] = -0.5 * x[0]  # through the centre: its triangles turn inside out
    n_new = np.empty((M, 3))
    sk.guard_scan(y, tri, n_old, True, n_new, np.empty_like(x), res)
    assert res[0] in (sk.FLIPPED, sk.FOLDED) and res[2] > 0
    y[3, 1] = np.nan
    sk.guard_scan(y, tri, n_old, True, n_new, np.empty_like(x), res)
    assert res[0] == sk.NON_FINITE


def test_guards_check_matches_numpy_reference():
    # Guards.check (Numba guard_scan) against Guards.check_reference (numpy): same totals
    # to round-off (different summation order: 1e-12) and the same first error message.
    m, x = _mesh()
    V0, A0 = enclosed_volume(m.points, m.triangles), surface_area(m.points, m.triangles)
    g1, g2 = Guards(m.triangles, V0, A0), Guards(m.triangles, V0, A0)
    r1 = g1.check_reference(x, m.points, 0.0)
    r2 = g2.check(x, m.points, 0.0)
    assert r2["volume"] == pytest.approx(r1["volume"], rel=1e-12)
    assert r2["area"] == pytest.approx(r1["area"], rel=1e-12)
    y = x.copy()
    y[0] = -0.5 * x[0]  # through the centre: its triangles turn inside out
    msgs = []
    for g, f in ((g1, Guards.check_reference), (g2, Guards.check)):
        with pytest.raises(InstabilityError) as exc:
            f(g, y, x, 0.1)
        msgs.append(str(exc.value))
    assert msgs[0] == msgs[1]
