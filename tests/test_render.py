"""Off-screen rendering: works without a display, images carry the scene where the
documented cameras put it (capsule_fem.pictures.render module docstring)."""
import os

import numpy as np
import pytest

from capsule_fem.pictures import render
from capsule_fem.mesh.shapes import icosphere
from capsule_fem.rundir.vtk import VTKSeries

EXTENT = 2.0
W, H = 320, 240


@pytest.fixture(scope="module", autouse=True)
def renderer_works():
    # Not a skip: CI must have the GL stack (libegl1, libegl-mesa0, libgl1-mesa-dri); if it
    # does not, every picture the product promises is missing, so fail with the fix.
    ok, msg = render.check_renderer()
    assert ok, msg


@pytest.fixture(scope="module")
def sphere():
    return icosphere(3)


def red_pixels(img):
    # the marker colour is (0.9, 0.05, 0.05); the surface (0.85, 0.82, 0.76), arrows and
    # text are grey: strongly red and weakly green/blue picks the markers only
    r, g, b = (img[..., k].astype(int) for k in range(3))
    return (r > 120) & (g < 80) & (b < 80) & (r > 2 * g)


# documented (right, up) screen axes of each view, written out here independently of the code
SCREEN_AXES = {
    "side": (np.array([1.0, 0, 0]), np.array([0, 1.0, 0])),
    "front": (np.array([0, 0, 1.0]), np.array([0, 1.0, 0])),
    "top": (np.array([1.0, 0, 0]), np.array([0, 0, -1.0])),
}
# camera on +z, -x, +y respectively: a marker on the sphere's visible side
VISIBLE_POINTS = {
    "side": np.array([0.7, 0.3, 0.0]),
    "front": np.array([0.0, 0.3, 0.7]),
    "top": np.array([0.7, 0.0, -0.3]),
}
VIEW_NORMAL = {"side": np.array([0, 0, 1.0]), "front": np.array([-1.0, 0, 0]), "top": np.array([0, 1.0, 0])}


@pytest.mark.parametrize("view", ["side", "front", "top"])
def test_marker_appears_where_the_camera_puts_it(view, sphere):
    p = VISIBLE_POINTS[view]
    p = p + VIEW_NORMAL[view] * np.sqrt(1 - p @ p)   # onto the unit sphere, facing the camera
    radius = 0.08
    img = render.render_mesh(sphere.points, sphere.triangles, markers=p[None], view=view,
                             window_size=(W, H), extent=EXTENT, marker_radius=radius, show_flow=False)
    assert img.shape == (H, W, 3) and img.dtype == np.uint8
    mask = red_pixels(img)
    assert mask.sum() > 10
    rows, cols = np.nonzero(mask)
    scale = (H / 2) / EXTENT                      # pixels per unit length (parallel projection)
    right, up = SCREEN_AXES[view]
    col = W / 2 + (p @ right) * scale
    row = H / 2 - (p @ up) * scale
    # the visible part of the marker lies inside its projected disc (radius r * scale, ~5 px),
    # so its centroid does too; +1 px for pixel-centre conventions and rasterisation
    tol = radius * scale + 1.0
    assert abs(cols.mean() + 0.5 - col) < tol and abs(rows.mean() + 0.5 - row) < tol
    # and, plainly: on the documented side of the centre
    assert (cols.mean() > W / 2) == (p @ right > 0)


@pytest.mark.parametrize("view", list(render.VIEWS))
def test_every_view_renders_the_capsule_silhouette(view, sphere):
    axes = np.array([0.8, 0.8, 1.5])
    pts = sphere.points * axes
    img = render.render_mesh(pts, sphere.triangles, view=view, window_size=(W, H), extent=EXTENT,
                             show_flow=False)
    # the shadow of an ellipsoid along the unit direction d has area
    # pi sqrt(b^2 c^2 dx^2 + a^2 c^2 dy^2 + a^2 b^2 dz^2); the frame is (2E)^2 W/H
    d = np.asarray(render.VIEWS[view][0])
    a, b, c = axes
    shadow = np.pi * np.sqrt((b * c * d[0]) ** 2 + (a * c * d[1]) ** 2 + (a * b * d[2]) ** 2)
    expected = shadow / ((2 * EXTENT) ** 2 * W / H)
    covered = (img.astype(int).sum(axis=2) < 3 * 250).mean()     # not the white background
    # rasterisation decides a half-pixel band along the outline (perimeter * 0.5 px / area:
    # 2% for the 0.8-radius disc at 60 px per unit) and the inscribed level-3 polyhedron's
    # shadow is ~0.5% smaller: 3%
    assert covered == pytest.approx(expected, rel=0.03)


@pytest.mark.parametrize("view", list(render.VIEWS))
def test_decorated_frames_are_non_blank(view, sphere):
    img = render.render_mesh(sphere.points, sphere.triangles, markers=sphere.points[:3], view=view,
                             window_size=(W, H), time_label=3.25,
                             scalars=sphere.points[:, 2] if view == "iso" else None)
    # a blank (all-white) frame has zero variance in every channel
    assert img.reshape(-1, 3).std(axis=0).min() > 20


def test_reused_renderer_leaves_nothing_of_the_previous_frame(sphere, tmp_path):
    left = np.array([[-0.6, 0.0, 0.8]])
    right = np.array([[0.6, 0.0, 0.8]])
    with render.Renderer("side", window_size=(W, H), extent=EXTENT) as r:
        a = r.render(sphere.points, sphere.triangles, right)
        b = r.render(sphere.points, sphere.triangles, left, file=tmp_path / "b.png")
    assert red_pixels(a)[:, W // 2:].sum() > 10 and red_pixels(a)[:, : W // 2].sum() == 0
    assert red_pixels(b)[:, : W // 2].sum() > 10 and red_pixels(b)[:, W // 2:].sum() == 0
    assert (tmp_path / "b.png").stat().st_size > 1000


def test_snapshot_of_last_frame_of_a_run(sphere, tmp_path):
    vtk = tmp_path / "run" / "vtk"
    caps, marks = VTKSeries(vtk, "capsule"), VTKSeries(vtk, "markers")
    for t, shift in ((0.0, -0.6), (1.0, 0.6)):   # the last frame has the marker on the right
        marks.write(t, np.array([[shift, 0.0, 0.8]]))
        caps.write(t, sphere.points, sphere.triangles, point_data={"velocity": sphere.points})
    out = tmp_path / "snap.png"
    img = render.snapshot(tmp_path / "run", out, view="side", scalars="velocity", window_size=(W, H),
                          extent=EXTENT)
    assert out.exists() and out.stat().st_size > 1000
    mask = red_pixels(img)
    assert mask[:, W // 2:].sum() > 10 and mask[:, : W // 2].sum() == 0
    with pytest.raises(KeyError, match="no point data 'tension'"):
        render.snapshot(tmp_path / "run", out, scalars="tension", window_size=(W, H))


def test_backend_is_set_so_no_x_server_is_tried():
    assert os.environ["VTK_DEFAULT_OPENGL_WINDOW"] in ("vtkEGLRenderWindow", "vtkOSMesaRenderWindow")
