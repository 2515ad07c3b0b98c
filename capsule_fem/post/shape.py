"""Shape, orientation and rheology of one capsule: pure functions of arrays.

Nothing here knows about scenes, files or time stepping; every function takes the
current node positions ``points`` (N, 3) and outward CCW ``triangles`` (M, 3)
(see :mod:`capsule_fem.mesh.surface`) and plain numpy arrays.

Conventions (docs/theory.md "Units and conventions")
---------------------------------
* Undisturbed simple shear ``u_inf = (y, 0, 0)``: x flow, y gradient, z vorticity.
* Long axis ``p = (sin th sin ph, sin th cos ph, cos th)``: ``theta`` is the polar angle
  from z (vorticity), ``phi`` the azimuth measured from y towards x (Jeffery's angles).
  ``p`` and ``-p`` are the same axis; we pick the sign with ``p_z >= 0`` so that
  ``theta`` lies in [0, 90] deg, and then ``phi = atan2(p_x, p_y)`` lies in
  (-180, 180] deg.  When the axis lies in the shear plane (``|p_z| <= 1e-9``, below
  which the sign of ``p_z`` is round-off) we pick ``p_y > 0`` (or ``p_x > 0`` if
  ``p_y == 0``), so ``phi`` lies in (-90, 90] there: a tumbling axis in the shear plane
  shows ``phi`` jumping by 180 deg every half turn; analyses that need a continuous
  angle unwrap modulo 180 deg in that case.
* Shapes are measured through the *equivalent ellipsoid*: the solid ellipsoid with the
  same volume-normalised second moment (``geometry.gyration_tensor``, which is
  ``diag(a^2, b^2, c^2)/5`` for a solid ellipsoid), so its semi-axes are ``sqrt(5 eig)``.
* Loads: ``load_on_fluid`` is ``f_m``, the membrane load on the fluid per unit area at
  the nodes, in viscous units (``mu gammadot``); the traction jump is ``Delta f = -f_m``.
  Nodal densities are P1 fields: linear on each flat triangle.
"""
from __future__ import annotations

import numpy as np

from capsule_fem.mesh.surface import enclosed_volume, gyration_tensor, volume_centroid

from . import _kernels as _pk

__all__ = [
    "principal_axes", "equivalent_ellipsoid", "long_axis", "orientation_angles",
    "axis_angles", "canonical_axis", "taylor_deformation", "plane_ellipse", "inclination_angle",
    "shape_measures",
    "particle_stress", "intrinsic_viscosity_and_normal_stresses",
    "running_average",
]

# below this relative eigenvalue gap the corresponding eigenvector is not defined
# better than ~ eps / gap ~ 1e-8 rad by float64 round-off; we report NaN there.
DEGENERATE_TOL = 1e-8
# |p_z| below this is round-off (an axis in the shear plane); see module docstring.
IN_PLANE_TOL = 1e-9

_PLANES = {"xy": (0, 1), "xz": (0, 2), "yz": (1, 2)}


# ----------------------------------------------------------------------------
# equivalent ellipsoid and orientation
# ----------------------------------------------------------------------------
def principal_axes(points, triangles):
    """Eigen-decomposition of the gyration tensor, largest first.

    Returns ``(eigenvalues (3,), axes (3, 3))`` with ``axes[:, k]`` the unit
    eigenvector of ``eigenvalues[k]`` and ``eigenvalues[0] >= [1] >= [2]`` (units a^2).
    """
    return _principal(gyration_tensor(points, triangles))


def _principal(gyration):
    w, v = np.linalg.eigh(gyration)
    return w[::-1].copy(), v[:, ::-1].copy()


def equivalent_ellipsoid(points, triangles):
    """Semi-axes (largest first, units a) and their directions (columns) of the
    equivalent ellipsoid: semi-axis ``sqrt(5 eig)`` of the gyration tensor."""
    w, v = principal_axes(points, triangles)
    return _semi_axes(w), v


def _semi_axes(w):
    return np.sqrt(5.0 * np.clip(w, 0.0, None))


def canonical_axis(p):
    """The sign of the axis ``p`` that the angle conventions use (module docstring)."""
    p = np.asarray(p, float)
    p = p / np.linalg.norm(p)
    if abs(p[2]) > IN_PLANE_TOL:
        return p if p[2] > 0 else -p
    if p[1] != 0.0:
        return p if p[1] > 0 else -p
    return p if p[0] >= 0 else -p


def axis_angles(p):
    """Jeffery angles ``(theta_deg, phi_deg)`` of an axis direction ``p`` (3,).

    ``theta`` in [0, 90], ``phi`` in (-180, 180] (in (-90, 90] for an in-plane axis);
    ``theta`` uses atan2, well conditioned also near the vorticity axis.
    """
    p = canonical_axis(p)
    theta = np.degrees(np.arctan2(np.hypot(p[0], p[1]), p[2]))
    phi = np.degrees(np.arctan2(p[0], p[1]))
    if phi <= -180.0:
        phi += 360.0
    return float(theta), float(phi)


def long_axis(points, triangles, axis="long", degenerate_tol=DEGENERATE_TOL):
    """Unit direction of the equivalent ellipsoid's longest (``axis="long"``) or
    shortest (``axis="short"``) axis, with the sign convention of the module
    docstring; NaN (3,) when that eigenvalue is degenerate within ``degenerate_tol``
    (relative gap), i.e. the axis is not defined: a sphere, or the long axis of an
    oblate spheroid (use ``axis="short"``, its symmetry axis, there)."""
    w, v = principal_axes(points, triangles)
    return _axis_of(w, v, axis, degenerate_tol)


def _axis_of(w, v, axis, degenerate_tol):
    if axis == "long":
        k, gap = 0, (w[0] - w[1]) / w[0]
    elif axis == "short":
        k, gap = 2, (w[1] - w[2]) / w[0]
    else:
        raise ValueError(f"axis must be 'long' or 'short', got {axis!r}")
    if not gap > degenerate_tol:
        return np.full(3, np.nan)
    return canonical_axis(v[:, k])


def orientation_angles(points, triangles, axis="long", degenerate_tol=DEGENERATE_TOL):
    """Jeffery angles ``(theta_deg, phi_deg)`` of the long axis (eigenvector of the
    largest gyration eigenvalue).

    theta: polar angle from the vorticity axis z, in [0, 90] deg; phi: azimuth from y
    towards x, in (-180, 180] deg ((-90, 90] for an axis in the shear plane).
    Degenerate shapes (sphere; oblate spheroid's long axis) give ``(nan, nan)``:
    the axis is undefined, not zero.  ``axis="short"`` reports the shortest axis
    instead (the symmetry axis of an oblate capsule).
    """
    return _angles_or_nan(long_axis(points, triangles, axis, degenerate_tol))


def _angles_or_nan(p):
    if not np.isfinite(p).all():
        return float("nan"), float("nan")
    return axis_angles(p)


def taylor_deformation(points, triangles, plane=None, section="projection"):
    """Taylor deformation ``D = (L - B)/(L + B)`` of the equivalent ellipsoid.

    ``plane=None`` (default): L and B are the largest and smallest of its three
    semi-axes (the 3-D measure; orientation independent).
    ``plane="xy"`` (also "xz", "yz"): L and B are the semi-axes of the ellipse that the
    equivalent ellipsoid makes in that plane (see :func:`plane_ellipse` for
    ``section``), the shear-plane measure the small-deformation literature
    (Taylor, Barthes-Biesel) reports.  Both agree when the smallest axis is normal to
    the plane.  Dimensionless, in [0, 1).
    """
    if plane is None:
        return _deformation_3d(equivalent_ellipsoid(points, triangles)[0])
    major, minor, _ = plane_ellipse(points, triangles, plane, section)
    return float((major - minor) / (major + minor))


def plane_ellipse(points, triangles, plane="xy", section="projection"):
    """The equivalent ellipsoid's ellipse in a coordinate plane through its centre.

    Returns ``(major, minor, angle_deg)``: semi-axes (units a) and the angle of the
    major axis from the plane's first coordinate axis towards its second (for "xy":
    from +x towards +y, counter-clockwise in the side view), in (-90, 90] deg; NaN
    angle for a circle.

    ``section="projection"`` (default): the ellipsoid's shadow on the plane, whose
    matrix is the plane block of ``5 * gyration`` (the 2-D second moment of the
    projected solid); this is the profile seen in a side-view picture.
    ``section="cut"``: the cross-section by the plane through the centroid, whose
    matrix is the inverse of the plane block of ``(5 * gyration)^-1``.  The two agree
    when a principal axis is normal to the plane.
    """
    if plane not in _PLANES:
        raise ValueError(f"plane must be one of {sorted(_PLANES)}, got {plane!r}")
    return _ellipse_of(gyration_tensor(points, triangles), plane, section)


def _ellipse_of(gyration, plane, section):
    i, j = _PLANES[plane]
    a = 5.0 * gyration
    idx = np.ix_((i, j), (i, j))
    if section == "projection":
        w, v = np.linalg.eigh(a[idx])          # semi-axes^2, ascending
        sq, vec = w[::-1], v[:, ::-1]
    elif section == "cut":
        w, v = np.linalg.eigh(np.linalg.inv(a)[idx])  # 1/semi-axes^2, ascending
        sq, vec = 1.0 / w, v
    else:
        raise ValueError(f"section must be 'projection' or 'cut', got {section!r}")
    major, minor = np.sqrt(sq)
    if not (major - minor) > DEGENERATE_TOL * major:
        return float(major), float(minor), float("nan")
    ang = np.degrees(np.arctan2(vec[1, 0], vec[0, 0]))
    if ang > 90.0:
        ang -= 180.0
    elif ang <= -90.0:
        ang += 180.0
    return float(major), float(minor), float(ang)


def inclination_angle(points, triangles, section="projection"):
    """Inclination of the capsule in the shear plane, in degrees, in (-90, 90].

    Angle from +x towards +y of the major axis of the equivalent ellipsoid's ellipse
    in the x-y plane (``section`` as in :func:`plane_ellipse`; default the projected
    profile).  Small-deformation theory gives +45 deg (the extensional axis of
    ``u = (y, 0, 0)``).  NaN when the in-plane profile is a circle.
    """
    return plane_ellipse(points, triangles, "xy", section)[2]


def _deformation_3d(s):
    return float((s[0] - s[2]) / (s[0] + s[2]))


def shape_measures(points, triangles) -> dict:
    """The shape columns of a diagnostics record from one gyration tensor:
    ``theta_deg``, ``phi_deg`` (:func:`orientation_angles`), ``taylor_deformation`` (the 3-D
    measure of :func:`taylor_deformation`) and ``inclination_deg``
    (:func:`inclination_angle`, projection), each bitwise what that function returns, in one
    compiled call (the same arithmetic; the functions would compute the tensor three times
    and cost ~10x more in numpy calls)."""
    x, t = _xt(points, triangles)
    out = np.empty(4)
    _pk.shape_columns(x, t, DEGENERATE_TOL, IN_PLANE_TOL, out)
    return {"theta_deg": float(out[0]), "phi_deg": float(out[1]),
            "taylor_deformation": float(out[2]), "inclination_deg": float(out[3])}


def _xt(points, triangles):
    return (np.ascontiguousarray(points, dtype=np.float64),
            np.ascontiguousarray(triangles, dtype=np.int64))


# ----------------------------------------------------------------------------
# rheology (paper Eq. 9)
# ----------------------------------------------------------------------------
def particle_stress(points, triangles, load_on_fluid, velocity, viscosity_ratio, origin=None):
    """Dimensionless particle stress tensor of the paper's Eq. 9, (3, 3).

    ``Sigma_ij = (1/V_p) Int [Delta f_i x_j + (lambda - 1)(u_i n_j + u_j n_i)] dS``
    with ``Delta f = -load_on_fluid``.

    Parameters
    ----------
    points, triangles : current surface (units a).
    load_on_fluid : (N, 3) nodal f_m per unit area (viscous units mu gammadot).
    velocity : (N, 3) nodal membrane velocity (units a gammadot); may be None when
        ``viscosity_ratio == 1`` (the term vanishes).
    viscosity_ratio : lambda.
    origin : point from which x is measured; default the capsule's volume centroid,
        which makes the result independent of where the capsule is even if the
        discrete load has a small net force (for a force-free load any origin gives
        the same tensor).

    Notes
    -----
    Discretisation: Delta f and x are both linear on each flat triangle, so
    ``Int f x^T dS`` is integrated exactly with the P1 mass matrix
    ``M_ab = A (1 + delta_ab) / 12``, i.e. ``A/12 [sum_a f_a x_a^T + (sum f)(sum x)^T]``;
    the normal is the triangle's, ``Int u dS = A mean(u_a)``.  ``V_p`` is the enclosed
    volume of the polyhedron.  Since ``sum_t A_t c_t n_t^T = V I`` exactly on a closed
    polyhedron (divergence theorem), a linear velocity field is integrated exactly.
    """
    x = np.ascontiguousarray(points, dtype=np.float64)
    tri = np.ascontiguousarray(triangles, dtype=np.int64)
    df = -np.ascontiguousarray(load_on_fluid, dtype=np.float64)
    if df.shape != x.shape:
        raise ValueError(f"load_on_fluid must have shape {x.shape}, got {df.shape}")
    o = volume_centroid(x, tri) if origin is None else np.ascontiguousarray(origin, dtype=np.float64)
    lam = float(viscosity_ratio)
    if lam != 1.0:
        if velocity is None:
            raise ValueError("velocity is required when viscosity_ratio != 1")
        u = np.ascontiguousarray(velocity, dtype=np.float64)
        if u.shape != x.shape:
            raise ValueError(f"velocity must have shape {x.shape}, got {u.shape}")
    else:
        u = x   # not read
    s = np.empty((3, 3))
    _pk.particle_stress_sums(x, tri, df, o, u, lam - 1.0, s)   # one compiled pass
    return s / enclosed_volume(x, tri)


def intrinsic_viscosity_and_normal_stresses(sigma):
    """``([eta], N1, N2) = (Sigma_xy, Sigma_xx - Sigma_yy, Sigma_yy - Sigma_zz)``.

    ``sigma`` is one (3, 3) tensor (floats returned) or a series (n, 3, 3) (arrays).
    """
    s = np.asarray(sigma, float)
    eta = s[..., 0, 1]
    n1 = s[..., 0, 0] - s[..., 1, 1]
    n2 = s[..., 1, 1] - s[..., 2, 2]
    if s.ndim == 2:
        return float(eta), float(n1), float(n2)
    return eta, n1, n2


# ----------------------------------------------------------------------------
# time series
# ----------------------------------------------------------------------------
def running_average(t, y, window=50.0):
    """Trailing time-window average on a (possibly non-uniform) time grid.

    ``ybar(t_i) = 1/(t_i - s_i) Int_{s_i}^{t_i} y dt`` with ``s_i = max(t_0, t_i - window)``,
    ``y`` taken piecewise linear between samples (trapezoidal rule, with linear
    interpolation at the window start).  Before one full window has elapsed the average
    covers what is available; ``ybar(t_0) = y_0``.  ``y`` may have trailing dimensions
    (averaged along axis 0).  ``t`` must be strictly increasing.
    """
    t = np.asarray(t, float)
    y = np.asarray(y, float)
    if t.ndim != 1 or y.shape[0] != t.shape[0]:
        raise ValueError(f"t must be 1-D and match y's first axis: {t.shape} vs {y.shape}")
    if t.size < 2:
        return y.copy()
    if np.any(np.diff(t) <= 0):
        raise ValueError("t must be strictly increasing")
    if not window > 0:
        raise ValueError(f"window must be > 0, got {window!r}")
    yy = y.reshape(len(t), -1)
    dt = np.diff(t)[:, None]
    cum = np.concatenate([np.zeros((1, yy.shape[1])), np.cumsum(0.5 * dt * (yy[1:] + yy[:-1]), axis=0)])
    s = np.maximum(t[0], t - window)
    k = np.clip(np.searchsorted(t, s, side="right") - 1, 0, len(t) - 2)   # interval holding s
    frac = ((s - t[k]) / (t[k + 1] - t[k]))[:, None]
    ys = yy[k] + frac * (yy[k + 1] - yy[k])            # y at the window start
    cum_s = cum[k] + 0.5 * (s - t[k])[:, None] * (yy[k] + ys)
    span = (t - s)[:, None]
    out = np.where(span > 0, (cum - cum_s) / np.where(span > 0, span, 1.0), yy)
    return out.reshape(y.shape)
