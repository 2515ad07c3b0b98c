"""Time-sequence figures and movies of a run (the paper's snapshot figures, Figs. 3 and 10).

A *run directory* holds ``vtk/capsule.pvd`` (surface frames with point and cell data)
and, optionally, ``vtk/markers.pvd`` (the material marker points); see
:mod:`capsule_fem.rundir.diagnostics`.  Frames are drawn with :class:`capsule_fem.pictures.render.Renderer`,
one reused off-screen window per view, so all frames of one picture share the same
fixed camera, the same view extent and the same colour limits and can be compared.

Layouts
-------
* ``single``: one PNG per (time, view).
* ``sequence``: one PNG, a grid of tiles with one *row per view* (e.g. side above
  front, as in the paper's Fig. 3) and one *column per time*, each tile with its time
  label.  With tile size ``(w, h)`` pixels, ``R`` views, ``C`` times and ``gap`` pixels
  of background between tiles, the image is ``(R h + (R - 1) gap)`` rows by
  ``(C w + (C - 1) gap)`` columns; a coloured picture (``color_by`` not ``"none"``)
  has one shared colour bar, ``gap + COLORBAR_WIDTH`` more columns on the right,
  instead of one per tile.
* movie: one movie frame per time, the views side by side (same gap), written with
  imageio (``.mp4`` through the ffmpeg binary of the ``imageio-ffmpeg`` package, H.264;
  ``.gif`` through Pillow).  For mp4 the frame is padded with background to a
  multiple of 16 pixels (H.264 macro blocks) instead of being rescaled.

Colouring (``color_by``), from the arrays the runner writes in each VTK frame
--------------------------------------------------------------------------------
* ``"tension"``: the mean principal tension ``(T1 + T2)/2`` (units G), from point data
  ``"tension"`` if a frame has it, else from the per-triangle cell data
  ``"tension_1"``, ``"tension_2"`` (constant on each P1 triangle), taken to the nodes
  by the lumped (area-weighted) average over the triangles around each node, the
  project's nodal-density convention, so the surface is smoothly shaded.
* ``"curvature"``: point data ``"mean_curvature"`` (units 1/a).
* ``"velocity"``: the magnitude of point data ``"velocity"`` (units a gammadot; the
  undisturbed shear included).
* ``"none"``: plain smooth-shaded surface.
A frame without the needed array raises :class:`MissingArrayError`, whose message names
the arrays the frame has.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from capsule_fem.rundir.names import VTK_DIR

from . import render

__all__ = ["Frame", "COLOR_BY", "COLORBAR_WIDTH", "colorbar_strip", "MissingArrayError", "load_frames", "select_frames",
           "frame_scalars", "view_extent", "tile_images", "sequence_image", "render_single",
           "write_movie", "save_png"]

COLOR_BY = ("tension", "curvature", "velocity", "none")
BACKGROUND = 255          # white, as the renderer's default background
# margin around the largest node radius of the shown frames (markers, label room)
EXTENT_MARGIN = 1.15
COLORBAR_WIDTH = 120      # pixels of the sequence picture's colour-bar strip
MP4_BLOCK = 16            # H.264 macro block: frame sizes are padded to a multiple of it


class MissingArrayError(KeyError):
    """A frame lacks the point/cell data that a colouring needs."""

    def __str__(self):  # KeyError would quote the message
        return str(self.args[0]) if self.args else ""


@dataclass
class Frame:
    """One stored time of a run: surface, markers and the frame's data arrays."""

    t: float
    points: np.ndarray
    triangles: np.ndarray
    markers: np.ndarray | None = None
    point_data: dict = field(default_factory=dict)
    cell_data: dict = field(default_factory=dict)


def load_frames(run_dir) -> list[Frame]:
    """All frames of ``RUN_DIR/vtk/capsule.pvd`` (time order), each with the marker
    positions of the nearest-in-time frame of ``markers.pvd`` if that exists.

    Raises ``FileNotFoundError`` when the run has no surface series or it is empty.
    """
    from capsule_fem.rundir.vtk import read_series

    vtk = Path(run_dir) / VTK_DIR
    pvd = vtk / "capsule.pvd"
    if not pvd.exists():
        raise FileNotFoundError(f"{pvd} not found (no VTK output in this run directory)")
    series = read_series(pvd)
    if not series:
        raise FileNotFoundError(f"{pvd} lists no frames")
    mk_t, mk = np.array([]), []
    if (vtk / "markers.pvd").exists():
        ms = read_series(vtk / "markers.pvd")
        mk_t = np.array([t for t, _ in ms])
        mk = [np.asarray(m.points, float) for _, m in ms]
    frames = []
    for t, mesh in series:
        markers = mk[int(np.argmin(np.abs(mk_t - t)))] if len(mk) else None
        frames.append(Frame(
            t=float(t), points=np.asarray(mesh.points, float),
            triangles=np.asarray(mesh.regular_faces, np.int64), markers=markers,
            point_data={k: np.asarray(mesh.point_data[k]) for k in mesh.point_data.keys()},
            cell_data={k: np.asarray(mesh.cell_data[k]) for k in mesh.cell_data.keys()}))
    return frames


def select_frames(times_available, times=None, every=None, count=None) -> list[int]:
    """Indices of the frames to show.

    ``times``: for each requested time the nearest stored frame (in the order given;
    a time outside the stored range raises ``ValueError``, since the nearest frame
    would silently be the first or last).  ``every=N``: every N-th frame, starting
    with the first.  ``count=K`` (when neither is given): K frames evenly spread
    from the first to the last.  Nothing given: all frames.
    """
    ta = np.asarray(times_available, float)
    n = len(ta)
    if n == 0:
        raise ValueError("no frames to choose from")
    if times is not None and every is not None:
        raise ValueError("give either times or every, not both")
    if times is not None:
        req = np.atleast_1d(np.asarray(times, float))
        if req.size == 0:
            raise ValueError("no times given")
        # half the largest spacing of stored frames: a request farther than this from
        # the stored range is not a frame of this run
        slack = 0.5 * (np.diff(ta).max() if n > 1 else 0.0) + 1e-9 * max(1.0, abs(ta).max())
        bad = req[(req < ta[0] - slack) | (req > ta[-1] + slack)]
        if bad.size:
            raise ValueError(f"time(s) {', '.join(f'{v:g}' for v in bad)} outside the stored "
                             f"frames (t = {ta[0]:g} .. {ta[-1]:g})")
        return [int(np.argmin(np.abs(ta - v))) for v in req]
    if every is not None:
        if int(every) < 1:
            raise ValueError(f"every must be >= 1, got {every}")
        return list(range(0, n, int(every)))
    if count is not None:
        k = max(1, min(int(count), n))
        return sorted(set(np.round(np.linspace(0, n - 1, k)).astype(int).tolist()))
    return list(range(n))


def _available(frame: Frame) -> str:
    pd = ", ".join(sorted(frame.point_data)) or "none"
    cd = ", ".join(sorted(frame.cell_data)) or "none"
    return f"point data: {pd}; cell data: {cd}"


def _cells_to_nodes(points, triangles, values):
    """Area-weighted average of per-triangle ``values`` over the triangles at each node."""
    from capsule_fem.mesh.surface import triangle_areas

    w = triangle_areas(points, triangles)
    num, den = np.zeros(len(points)), np.zeros(len(points))
    for k in range(3):
        np.add.at(num, triangles[:, k], w * values)
        np.add.at(den, triangles[:, k], w)
    return num / np.where(den > 0, den, 1.0)


def frame_scalars(frame: Frame, color_by: str):
    """``(values, name)`` to colour ``frame`` by (module docstring), ``(None, "")`` for
    ``"none"``.  Values are per point (N,) or per triangle (M,)."""
    if color_by in (None, "none"):
        return None, ""
    if color_by == "tension":
        if "tension" in frame.point_data:
            return np.asarray(frame.point_data["tension"], float), "tension"
        if "tension_1" in frame.cell_data and "tension_2" in frame.cell_data:
            t1 = np.asarray(frame.cell_data["tension_1"], float)
            t2 = np.asarray(frame.cell_data["tension_2"], float)
            return _cells_to_nodes(frame.points, frame.triangles, 0.5 * (t1 + t2)), "mean tension"
        need = "'tension' point data or 'tension_1' and 'tension_2' cell data"
    elif color_by == "curvature":
        if "mean_curvature" in frame.point_data:
            return np.asarray(frame.point_data["mean_curvature"], float), "mean_curvature"
        need = "'mean_curvature' point data"
    elif color_by == "velocity":
        if "velocity" in frame.point_data:
            v = np.asarray(frame.point_data["velocity"], float)
            return (np.linalg.norm(v, axis=1) if v.ndim == 2 else np.abs(v)), "|velocity|"
        need = "'velocity' point data"
    else:
        raise ValueError(f"color_by must be one of {', '.join(COLOR_BY)}, got {color_by!r}")
    raise MissingArrayError(f"--color-by {color_by} needs {need}; the frame at t = {frame.t:g} "
                            f"has {_available(frame)}")


def view_extent(frames, center=(0.0, 0.0, 0.0)) -> float:
    """A view half-height (units a) that holds every node of ``frames`` with a margin:
    ``EXTENT_MARGIN`` times the largest distance of a node from ``center``."""
    c = np.asarray(center, float)
    r = max(float(np.linalg.norm(f.points - c, axis=1).max()) for f in frames)
    return EXTENT_MARGIN * max(r, 1e-3)


def _clim(frames, color_by):
    if color_by in (None, "none"):
        return None
    vals = [frame_scalars(f, color_by)[0] for f in frames]
    lo = min(float(np.nanmin(v)) for v in vals)
    hi = max(float(np.nanmax(v)) for v in vals)
    if not hi > lo:   # a uniform field: a small symmetric range keeps the colour bar valid
        pad = 1e-6 * max(1.0, abs(lo))
        lo, hi = lo - pad, hi + pad
    return (lo, hi)


def tile_images(grid, gap=4, background=BACKGROUND) -> np.ndarray:
    """Compose a grid (list of rows, each a list of equal-size (h, w, 3) uint8 images)
    into one image with ``gap`` background pixels between tiles."""
    rows = len(grid)
    cols = len(grid[0]) if rows else 0
    if rows == 0 or cols == 0 or any(len(r) != cols for r in grid):
        raise ValueError("grid must be a non-empty list of rows of equal length")
    h, w = grid[0][0].shape[:2]
    out = np.full((rows * h + (rows - 1) * gap, cols * w + (cols - 1) * gap, 3), background, np.uint8)
    for i, row in enumerate(grid):
        for j, img in enumerate(row):
            if img.shape[:2] != (h, w):
                raise ValueError(f"tile ({i}, {j}) is {img.shape[:2]}, expected {(h, w)}")
            y, x = i * (h + gap), j * (w + gap)
            out[y:y + h, x:x + w] = img[..., :3]
    return out


def colorbar_strip(height, clim, label="", cmap="viridis", width=COLORBAR_WIDTH) -> np.ndarray:
    """A (height, width, 3) uint8 image of a vertical colour bar (matplotlib, Agg) for
    the colour limits ``clim`` -- the shared bar of a sequence picture."""
    from matplotlib import colormaps
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize
    from matplotlib.figure import Figure

    dpi = 100.0
    fig = Figure(figsize=(width / dpi, height / dpi), dpi=dpi, facecolor="white")
    canvas = FigureCanvasAgg(fig)
    ax = fig.add_axes((0.12, 0.15, 0.16, 0.7))
    fig.colorbar(ScalarMappable(Normalize(*clim), colormaps[cmap]), cax=ax)
    ax.set_title(label, fontsize=9, loc="left")
    ax.tick_params(labelsize=8)
    canvas.draw()
    img = np.asarray(canvas.buffer_rgba())[..., :3]
    out = np.full((height, width, 3), BACKGROUND, np.uint8)   # exact size whatever the rounding
    h, w = min(height, img.shape[0]), min(width, img.shape[1])
    out[:h, :w] = img[:h, :w]
    return out


def save_png(file, img) -> Path:
    """Write an (H, W, 3) uint8 image as PNG (parent directories created)."""
    import imageio.v3 as iio

    path = Path(file)
    path.parent.mkdir(parents=True, exist_ok=True)
    iio.imwrite(path, np.ascontiguousarray(img[..., :3], dtype=np.uint8), extension=".png")
    return path


class _Views:
    """One reused :class:`render.Renderer` per view, with shared extent and colours."""

    def __init__(self, frames, views, color_by, tile_size, extent=None, **options):
        for v in views:
            if v not in render.VIEWS:
                raise ValueError(f"unknown view {v!r}; choose from {', '.join(render.VIEWS)}")
        if not views:
            raise ValueError("no views given")
        self.color_by = color_by
        self.clim = _clim(frames, color_by)       # also checks every frame has the array
        self.name = frame_scalars(frames[0], color_by)[1]
        self.cmap = options.get("cmap", "viridis")
        ext = view_extent(frames) if extent is None else float(extent)
        self.renderers = [render.Renderer(v, tile_size, extent=ext, clim=self.clim,
                                          scalars_name=self.name, **options) for v in views]

    def draw(self, frame: Frame):
        values = frame_scalars(frame, self.color_by)[0]
        return [r.render(frame.points, frame.triangles, frame.markers, values, time_label=frame.t)
                for r in self.renderers]

    def close(self):
        for r in self.renderers:
            r.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def sequence_image(frames, views=("side", "front"), color_by="none", tile_size=(320, 320),
                   gap=4, file=None, extent=None, **options) -> np.ndarray:
    """The sequence layout: rows = ``views``, columns = ``frames`` (module docstring).

    ``frames``: list of :class:`Frame` (e.g. ``[load_frames(d)[k] for k in select_frames(...)]``);
    ``tile_size``: (width, height) pixels of one tile; ``extent``: view half-height
    (units a; default :func:`view_extent` of the frames); other keywords go to
    :class:`render.Renderer` (``marker_radius``, ``cmap``, ``show_flow``, ...).
    Returns the (H, W, 3) uint8 image and writes it to ``file`` (PNG) if given.
    """
    if not frames:
        raise ValueError("no frames to draw")
    options.setdefault("show_scalar_bar", False)   # one shared bar, added below
    with _Views(frames, list(views), color_by, tile_size, extent, **options) as vw:
        columns = [vw.draw(f) for f in frames]
    grid = [[columns[j][i] for j in range(len(frames))] for i in range(len(views))]
    img = tile_images(grid, gap)
    if vw.clim is not None and not options["show_scalar_bar"]:
        bar = colorbar_strip(img.shape[0], vw.clim, vw.name, vw.cmap)
        img = np.concatenate([img, np.full((img.shape[0], gap, 3), BACKGROUND, np.uint8), bar], axis=1)
    if file is not None:
        save_png(file, img)
    return img


def render_single(frames, out_dir, views=("side",), color_by="none", tile_size=(600, 600),
                  extent=None, prefix="frame", **options) -> list[Path]:
    """The single layout: ``OUT/{prefix}_{k:04d}_{view}.png`` for each frame k and view
    (k counts the given frames).  Returns the written paths."""
    if not frames:
        raise ValueError("no frames to draw")
    out, paths = Path(out_dir), []
    with _Views(frames, list(views), color_by, tile_size, extent, **options) as vw:
        for k, f in enumerate(frames):
            for v, img in zip(views, vw.draw(f)):
                paths.append(save_png(out / f"{prefix}_{k:04d}_{v}.png", img))
    return paths


def _pad_to_block(img, block):
    h, w = img.shape[:2]
    H, W = -(-h // block) * block, -(-w // block) * block
    if (H, W) == (h, w):
        return img
    out = np.full((H, W, 3), BACKGROUND, np.uint8)
    out[:h, :w] = img
    return out


def write_movie(frames, file, views=("side", "front"), color_by="none", tile_size=(320, 320),
                gap=4, fps=10.0, extent=None, **options) -> int:
    """A movie of ``frames`` (one movie frame each: the views side by side) to ``file``
    (``.mp4`` or ``.gif``).  Frames are rendered and streamed to the writer one at a
    time (constant memory).  Returns the number of movie frames written."""
    import imageio.v2 as iio2

    path = Path(file)
    suffix = path.suffix.lower()
    if suffix not in (".mp4", ".gif"):
        raise ValueError(f"movie file must end in .mp4 or .gif, got {path.name!r}")
    if not frames:
        raise ValueError("no frames to draw")
    if not fps > 0:
        raise ValueError(f"fps must be > 0, got {fps}")
    path.parent.mkdir(parents=True, exist_ok=True)
    if suffix == ".mp4":
        writer = iio2.get_writer(path, format="FFMPEG", fps=float(fps), codec="libx264",
                                 macro_block_size=MP4_BLOCK, quality=8)
    else:   # Pillow's GIF writer: duration per frame in ms, loop forever
        writer = iio2.get_writer(path, mode="I", duration=1000.0 / fps, loop=0)
    n = 0
    try:
        with _Views(frames, list(views), color_by, tile_size, extent, **options) as vw:
            for f in frames:
                img = tile_images([vw.draw(f)], gap)
                writer.append_data(_pad_to_block(img, MP4_BLOCK) if suffix == ".mp4" else img)
                n += 1
    finally:
        writer.close()
    return n
