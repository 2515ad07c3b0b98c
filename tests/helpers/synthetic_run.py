"""A small synthetic run directory for the picture tests: a rigid AR = 2 prolate
spheroid (equal-volume, a = 1) whose long axis lies in the shear plane and turns at the
rigid-sphere rate 1/2 about -z (docs/theory.md "Reference values"), written with the project's own
writers (rundir.diagnostics.DiagnosticsFile, rundir.vtk.VTKSeries) in the layout the runner uses."""
from pathlib import Path

import numpy as np

from capsule_fem.mesh.shapes import spheroid, spheroid_semi_axes
from capsule_fem.rundir.diagnostics import DiagnosticsFile
from capsule_fem.rundir.vtk import VTKSeries

AR = 2.0
SEMI_AXES = spheroid_semi_axes(AR)          # (a2, a2, a1), symmetry axis z
A1 = float(SEMI_AXES[2])


def rotation(t):
    """Symmetry axis z -> x (rotate about y by +90 deg), then turn about -z by t/2."""
    to_x = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])
    c, s = np.cos(-t / 2), np.sin(-t / 2)
    turn = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return turn @ to_x


def tip(t):
    """The long-axis tip that starts at +x: (A1 cos(t/2), -A1 sin(t/2), 0)."""
    return rotation(t) @ np.array([0.0, 0.0, A1])


def make_run(root, times=(0.0, 1.0, 2.0, 3.0), level=2, point_data=True, cell_data=True,
             diag_times=None, capillary_number=0.2, alpha_deg=5.0, theta=None):
    """Write a run directory under ``root``; returns its path.

    VTK frames at ``times``; diagnostics rows at ``diag_times`` (default ``times``)
    with ``theta_deg = theta(t)`` (default 90 for the in-plane axis).
    """
    root = Path(root)
    mesh = spheroid(AR, level)
    tip_node = int(np.argmax(mesh.points[:, 2]))
    caps, marks = VTKSeries(root / "vtk", "capsule"), VTKSeries(root / "vtk", "markers")
    for t in times:
        R = rotation(t)
        x = mesh.points @ R.T
        u = np.cross(np.array([0.0, 0.0, -0.5]), x)            # rigid rotation
        pd = {"velocity": u, "mean_curvature": x[:, 0], "force_density": 0.0 * x} if point_data else {}
        ntri = len(mesh.triangles)
        cd = {"tension_1": np.linspace(0.0, 1.0, ntri) + t, "tension_2": np.zeros(ntri)} if cell_data else {}
        caps.write(t, x, mesh.triangles, point_data=pd, cell_data=cd)
        marks.write(t, x[[tip_node]], None, point_data={"marker_id": np.zeros(1)})
    dts = np.asarray(times if diag_times is None else diag_times, float)
    th = (lambda t: 90.0 + 0.0 * t) if theta is None else theta
    with DiagnosticsFile(root / "diagnostics.h5") as f:
        for t in dts:
            phi = np.degrees(np.arctan2(tip(t)[0], tip(t)[1]))
            f.append({"t": t, "theta_deg": th(t), "phi_deg": phi, "taylor_deformation": 0.33,
                      "inclination_deg": 0.0, "volume": 4 * np.pi / 3, "area": 13.0,
                      "energy_shear": 0.0, "energy_bending": 0.0, "dt": 0.01,
                      "particle_stress": np.diag([1.0, -0.5, -0.5]) + 2.5 * np.eye(3)[[1, 0, 2]] * [[1], [1], [0]],
                      "markers": tip(t)[None]})
    (root / "scene.toml").write_text(
        "[capsule]\nshape = \"prolate\"\naspect_ratio = 2.0\norientation_deg = [90.0, %r]\n"
        "[membrane]\nbending_modulus = 0.02\n[flow]\ncapillary_number = %r\nviscosity_ratio = 1.0\n"
        % (float(alpha_deg), float(capillary_number)))
    return root
