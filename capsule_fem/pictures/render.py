"""Off-screen pictures of a capsule with pyvista (no display, no X server).

Backend
-------
VTK 9.4+ wheels pick the OpenGL window class at run time.  Before any window is made
this module sets ``VTK_DEFAULT_OPENGL_WINDOW=vtkEGLRenderWindow`` (unless the variable
is already set), so VTK renders through EGL and never tries X.  On a machine without a
GPU this is Mesa's software rasteriser (llvmpipe); on Debian/Ubuntu it needs the
system packages ``libegl1 libegl-mesa0 libgl1-mesa-dri libgbm1`` (and ``libgl1``).
The alternative ``VTK_DEFAULT_OPENGL_WINDOW=vtkOSMesaRenderWindow`` needs
``libosmesa6``.  :func:`check_renderer` tries a tiny render in a subprocess (a broken
GL stack can crash the process rather than raise) and explains what is missing.

Views (fixed cameras, parallel projection, half-height ``extent`` in units of a, all
centred on ``center`` -- the origin by default -- so frames are comparable)
-----------------------------------------------------------------------------------
``side``  looks along -z at the shear plane: +x right, +y up (flow to the right on top).
``front`` looks along +x (downstream): +z right, +y up; the flow goes into the screen
          above the centre and out of it below.
``top``   looks along -y (down the gradient axis): +x right, +z down.
``iso``   an oblique view from (+x, +y, +z), +y up.
World point ``(u, v)`` in the view's (right, up) coordinates lands at pixel column
``W/2 + u * (H/2)/extent`` and row ``H/2 - v * (H/2)/extent`` (row 0 at the top).
"""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np

from capsule_fem.rundir.names import VTK_DIR

os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")

__all__ = ["VIEWS", "render_mesh", "snapshot", "Renderer", "check_renderer", "RendererUnavailable"]

# view name -> (direction of projection, view up); right = direction x up
VIEWS = {
    "side": ((0.0, 0.0, -1.0), (0.0, 1.0, 0.0)),
    "front": ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0)),
    "top": ((0.0, -1.0, 0.0), (0.0, 0.0, -1.0)),
    "iso": (tuple(-np.array([1.0, 0.8, 1.4]) / np.linalg.norm([1.0, 0.8, 1.4])), (0.0, 1.0, 0.0)),
}
_FLOW_TEXT = {
    "side": "side view: x right, y up; flow u = (y, 0, 0)",
    "front": "front view (along x): z right, y up; flow into screen above, out below",
    "top": "top view (along -y): x right, z down; flow to the right (near side)",
    "iso": "iso view; flow u = (y, 0, 0)",
}
SURFACE_COLOR = (0.85, 0.82, 0.76)
MARKER_COLOR = (0.9, 0.05, 0.05)
ARROW_COLOR = (0.25, 0.25, 0.25)


class RendererUnavailable(RuntimeError):
    """No off-screen OpenGL context can be made on this machine."""


def _pv():
    import pyvista as pv

    pv.OFF_SCREEN = True
    return pv


def check_renderer(timeout=60.0):
    """``(ok, message)``: whether an off-screen render works here (tried in a
    subprocess, since a missing GL library may crash rather than raise)."""
    code = ("import capsule_fem.pictures.render as r, numpy as np\n"
            "p = np.array([[0,0,0],[1,0,0],[0,1,0],[0,0,1.]]); t = np.array([[0,2,1],[0,1,3],[0,3,2],[1,2,3]])\n"
            "img = r.render_mesh(p, t, window_size=(64, 64)); print('OK', img.std())\n")
    try:
        res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return False, "off-screen test render timed out"
    if res.returncode == 0 and res.stdout.startswith("OK"):
        return True, f"off-screen rendering works ({os.environ.get('VTK_DEFAULT_OPENGL_WINDOW')})"
    tail = (res.stderr or res.stdout).strip().splitlines()[-5:]
    return False, ("off-screen rendering failed (exit code %d). VTK needs EGL: on Debian/Ubuntu "
                   "`apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri libgbm1`, or set "
                   "VTK_DEFAULT_OPENGL_WINDOW=vtkOSMesaRenderWindow with libosmesa6 installed. "
                   "Last output: %s" % (res.returncode, " | ".join(tail)))


def _scalar_values(scalars):
    s = np.asarray(scalars, float)
    return np.linalg.norm(s, axis=1) if s.ndim == 2 else s


class Renderer:
    """A reusable off-screen window for one view (saves the window set-up per frame).

    ``with Renderer("side") as r: img = r.render(points, triangles, ...)``.
    Options as in :func:`render_mesh`.
    """

    def __init__(self, view="side", window_size=(600, 600), extent=2.2, center=(0.0, 0.0, 0.0),
                 marker_radius=0.06, marker_color=MARKER_COLOR, cmap="viridis", clim=None,
                 scalars_name="", show_flow=True, background="white", show_scalar_bar=True):
        if view not in VIEWS:
            raise ValueError(f"view must be one of {list(VIEWS)}, got {view!r}")
        pv = _pv()
        self.view, self.extent = view, float(extent)
        self.center = np.asarray(center, float)
        self.window_size = tuple(int(v) for v in window_size)
        self.opts = dict(marker_radius=marker_radius, marker_color=marker_color, cmap=cmap,
                         clim=clim, scalars_name=scalars_name, show_flow=show_flow,
                         show_scalar_bar=show_scalar_bar)
        self.background = background
        self._plotter = pv.Plotter(off_screen=True, window_size=self.window_size)

    def _set_camera(self):
        d, up = (np.asarray(v, float) for v in VIEWS[self.view])
        cam = self._plotter.camera
        cam.focal_point = tuple(self.center)
        cam.position = tuple(self.center - 10.0 * self.extent * d)
        cam.up = tuple(up)
        self._plotter.enable_parallel_projection()
        cam.parallel_scale = self.extent
        cam.clipping_range = (1e-3 * self.extent, 40.0 * self.extent)

    def _add_flow(self, pv):
        e, c = self.extent, self.center
        arrows = []
        if self.view in ("side", "iso"):
            arrows = [((-0.25 * e, 0.85 * e, 0.0), (1.0, 0.0, 0.0)), ((0.25 * e, -0.85 * e, 0.0), (-1.0, 0.0, 0.0))]
        elif self.view == "top":
            arrows = [((-0.25 * e, 0.0, -0.85 * e), (1.0, 0.0, 0.0))]
        for start, direction in arrows:
            arrow = pv.Arrow(start=c + np.array(start), direction=direction, scale=0.5 * e,
                             tip_length=0.3, tip_radius=0.08, shaft_radius=0.025)
            self._plotter.add_mesh(arrow, color=ARROW_COLOR, lighting=False)
        self._plotter.add_text(_FLOW_TEXT[self.view], position="lower_left", font_size=8, color="black")

    def render(self, points, triangles, markers=None, scalars=None, time_label=None, file=None):
        """Render one frame; returns the (H, W, 3) uint8 image (and writes ``file``)."""
        pv = _pv()
        p = self._plotter
        p.suppress_rendering = True  # no render per added actor; one at the screenshot
        p.clear_actors()             # keeps the light kit (clear() would drop the lights)
        # forget the previous frame's colour bar too: clear_actors removed its actor, and a
        # stale registry entry would stop add_mesh from drawing a new one (and would widen
        # the bar's range to the union of all frames' ranges)
        p.scalar_bars.clear()
        p.set_background(self.background)
        o = self.opts
        surf = pv.PolyData.from_regular_faces(np.asarray(points, float), np.asarray(triangles, np.int64))
        if scalars is None:
            p.add_mesh(surf, color=SURFACE_COLOR, smooth_shading=True, specular=0.2)
        else:
            name = o["scalars_name"] or "value"
            vals = _scalar_values(scalars)
            if vals.shape[0] == surf.n_points:
                surf.point_data[name] = vals
            elif vals.shape[0] == surf.n_cells:
                surf.cell_data[name] = vals
            else:
                raise ValueError(f"scalars must have one value per point ({surf.n_points}) or per "
                                 f"triangle ({surf.n_cells}), got {vals.shape[0]}")
            p.add_mesh(surf, scalars=name, cmap=o["cmap"], clim=o["clim"], smooth_shading=True,
                       specular=0.2, show_scalar_bar=o["show_scalar_bar"], scalar_bar_args=dict(title=name, color="black", vertical=True,
                                                          position_x=0.86, position_y=0.25, height=0.5))
        if markers is not None and len(markers):
            m = np.atleast_2d(np.asarray(markers, float))
            cloud = pv.PolyData(m)
            balls = cloud.glyph(geom=pv.Sphere(radius=o["marker_radius"], theta_resolution=16,
                                               phi_resolution=16), scale=False, orient=False)
            p.add_mesh(balls, color=o["marker_color"], smooth_shading=True)
        if o["show_flow"]:
            self._add_flow(pv)
        if time_label is not None:
            text = time_label if isinstance(time_label, str) else f"t = {float(time_label):.2f}"
            p.add_text(text, position="upper_left", font_size=12, color="black")
        self._set_camera()
        p.suppress_rendering = False
        p.render()
        img = p.screenshot(None, return_img=True)
        if file is not None:
            _save_png(file, img)
        return np.asarray(img[..., :3], dtype=np.uint8)

    def close(self):
        if self._plotter is not None:
            self._plotter.close()
            self._plotter = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _save_png(file, img):
    import matplotlib.image

    Path(file).parent.mkdir(parents=True, exist_ok=True)
    matplotlib.image.imsave(str(file), np.ascontiguousarray(img[..., :3]))


def render_mesh(points, triangles, markers=None, view="side", scalars=None, file=None,
                window_size=(600, 600), time_label=None, **options):
    """Render a capsule surface off-screen; returns an (H, W, 3) uint8 image.

    points (N, 3), triangles (M, 3): the surface (units a); markers (k, 3): positions
    drawn as spheres; view: "side" | "front" | "top" | "iso" (module docstring);
    scalars: (N,) or (M,) values (an (N, 3) vector field is shown by its magnitude)
    coloured with ``cmap``; otherwise plain smooth-shaded surface.  file: PNG path to
    write too.  window_size: (width, height) pixels.  time_label: a number (shown as
    "t = 12.50") or a string.  options: ``extent`` (half-height of the view, default
    2.2 a), ``center``, ``marker_radius`` (0.06 a), ``marker_color``, ``cmap``,
    ``clim`` (fix it to compare frames), ``scalars_name``, ``show_flow`` (True),
    ``show_scalar_bar`` (True; the colour bar of ``scalars``).
    """
    with Renderer(view, window_size, **options) as r:
        return r.render(points, triangles, markers, scalars, time_label, file)


def snapshot(run_dir, file, view="side", scalars=None, time=None, **options):
    """Render a frame of a run's VTK series (``RUN_DIR/vtk/capsule.pvd`` and, if it
    exists, ``markers.pvd``) to ``file``; returns the image.

    ``time=None`` takes the last frame, otherwise the frame nearest that time.
    ``scalars``: the name of a point-data array of the frame (vectors by magnitude).
    Other keywords go to :func:`render_mesh`.
    """
    from capsule_fem.rundir.vtk import read_series

    vtk_dir = Path(run_dir) / VTK_DIR
    frames = read_series(vtk_dir / "capsule.pvd")
    if not frames:
        raise FileNotFoundError(f"{vtk_dir / 'capsule.pvd'} lists no frames")
    times = np.array([t for t, _ in frames])
    k = len(frames) - 1 if time is None else int(np.argmin(np.abs(times - time)))
    t, mesh = frames[k]
    markers = None
    mpath = vtk_dir / "markers.pvd"
    if mpath.exists():
        mframes = read_series(mpath)
        if mframes:
            mt = np.array([tt for tt, _ in mframes])
            markers = np.asarray(mframes[int(np.argmin(np.abs(mt - t)))][1].points)
    values = None
    if scalars is not None:
        if scalars not in mesh.point_data:
            raise KeyError(f"frame at t = {t} has no point data '{scalars}' "
                           f"(has: {', '.join(mesh.point_data.keys()) or 'none'})")
        values = np.asarray(mesh.point_data[scalars])
        options.setdefault("scalars_name", scalars)
    return render_mesh(np.asarray(mesh.points), np.asarray(mesh.regular_faces), markers, view,
                       values, file, time_label=t, **options)
