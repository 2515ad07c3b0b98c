"""Time-sequence pictures and movies (capsule_fem.pictures.sequence): tile layout and size,
markers where the documented cameras put them, non-blank tiles, shared colour limits,
movies readable back with the right number of frames, frame selection and the
message for a missing colour array."""
import imageio.v3 as iio
import numpy as np
import pytest

from capsule_fem.pictures import render, sequence as sq

from helpers.synthetic_run import A1, make_run, tip

TIMES = (0.0, 1.0, 2.0, 3.0)
W, H = 200, 160       # tile size (pixels)
EXTENT = 2.0          # view half-height (units a): 40 px per unit length
GAP = 4


@pytest.fixture(scope="module", autouse=True)
def renderer_works():
    # Not a skip (as in test_render.py): without the GL stack no picture can be made.
    ok, msg = render.check_renderer()
    assert ok, msg


@pytest.fixture(scope="module")
def frames(tmp_path_factory):
    return sq.load_frames(make_run(tmp_path_factory.mktemp("run"), times=TIMES))


def red_pixels(img):
    # marker colour (0.9, 0.05, 0.05); surface, arrows and text are grey/black (test_render.py)
    r, g, b = (img[..., k].astype(int) for k in range(3))
    return (r > 120) & (g < 80) & (b < 80) & (r > 2 * g)


def tile(img, i, j, w=W, h=H, gap=GAP):
    return img[i * (h + gap): i * (h + gap) + h, j * (w + gap): j * (w + gap) + w]


def test_load_frames_reads_the_series_with_markers(frames):
    assert [f.t for f in frames] == list(TIMES)
    for f in frames:
        # the marker series holds the long-axis tip the synthetic run rotates (float64 round-off)
        np.testing.assert_allclose(f.markers[0], tip(f.t), atol=1e-12)
        assert f.points.shape[1] == 3 and f.triangles.shape[1] == 3
        assert {"velocity", "mean_curvature"} <= set(f.point_data)


def test_sequence_layout_size_and_tiles(frames):
    img = sq.sequence_image(frames, ("side", "front"), tile_size=(W, H), gap=GAP, extent=EXTENT)
    # rows = views, columns = times, GAP pixels between tiles (module docstring)
    assert img.shape == (2 * H + GAP, len(TIMES) * W + (len(TIMES) - 1) * GAP, 3)
    assert img.dtype == np.uint8
    for i in range(2):
        for j in range(len(TIMES)):
            # a blank (all-white) tile has zero variance; the capsule and labels give > 20
            # grey levels in every channel (same bound as test_render.py)
            assert tile(img, i, j).reshape(-1, 3).std(axis=0).min() > 20
    # the gaps are background (white) exactly
    assert (img[H:H + GAP] == 255).all() and (img[:, W:W + GAP] == 255).all()


def test_markers_are_where_the_side_view_camera_puts_them(frames):
    radius = 0.1
    img = sq.sequence_image(frames, ("side", "front"), tile_size=(W, H), gap=GAP, extent=EXTENT,
                            marker_radius=radius, show_flow=False)
    scale = (H / 2) / EXTENT          # pixels per unit length (render module docstring)
    for j, t in enumerate(TIMES):
        p = tip(t)                    # (A1 cos(t/2), -A1 sin(t/2), 0): on the side-view silhouette
        mask = red_pixels(tile(img, 0, j))
        assert mask.sum() > 10
        rows, cols = np.nonzero(mask)
        col, row = W / 2 + p[0] * scale, H / 2 - p[1] * scale
        # the visible part of the marker lies in its projected disc (radius r * scale = 4 px),
        # so its centroid does; +1 px for pixel-centre conventions (as in test_render.py)
        tol = radius * scale + 1.0
        assert abs(cols.mean() + 0.5 - col) < tol and abs(rows.mean() + 0.5 - row) < tol
    # front view (camera on -x): at t = 0 the tip is at +x, straight behind the capsule,
    # so no marker pixel may show; at t = 3 it is at y = -A1 sin(1.5) < 0, below centre
    assert red_pixels(tile(img, 1, 0)).sum() == 0
    rows, _ = np.nonzero(red_pixels(tile(img, 1, 3)))
    assert rows.size > 0 and rows.mean() > H / 2
    assert abs(rows.mean() + 0.5 - (H / 2 + A1 * np.sin(1.5) * scale)) < radius * scale + 1.0


def test_coloured_sequence_has_one_shared_colour_bar(frames):
    img = sq.sequence_image(frames, ("side",), color_by="tension", tile_size=(W, H), gap=GAP,
                            extent=EXTENT, show_flow=False)
    n = len(TIMES)
    assert img.shape == (H, n * W + (n - 1) * GAP + GAP + sq.COLORBAR_WIDTH, 3)
    bar = img[:, -sq.COLORBAR_WIDTH:]
    assert bar.reshape(-1, 3).std(axis=0).min() > 20
    # the synthetic tension is linspace(0, 1) + t over the triangles: with one colour
    # scale for all tiles (viridis: dark violet at the low end, yellow at the top) the
    # capsule at t = 3 is much brighter than at t = 0; per-tile limits would make them equal
    def capsule_brightness(k):
        tl = tile(img, 0, k).astype(float)
        body = tl.sum(axis=2) < 3 * 250
        return tl[body].mean()
    assert capsule_brightness(n - 1) > capsule_brightness(0) + 40


def test_missing_colour_array_names_what_is_there(tmp_path):
    bare = sq.load_frames(make_run(tmp_path / "bare", times=(0.0,), point_data=False, cell_data=False))
    with pytest.raises(sq.MissingArrayError, match=r"tension_1.*point data: none; cell data: none"):
        sq.sequence_image(bare, ("side",), color_by="tension", tile_size=(W, H))
    with pytest.raises(sq.MissingArrayError, match="'mean_curvature' point data"):
        sq.frame_scalars(bare[0], "curvature")
    with pytest.raises(ValueError, match="color_by must be one of"):
        sq.frame_scalars(bare[0], "pressure")


def test_velocity_colour_is_the_magnitude(frames):
    v, name = sq.frame_scalars(frames[1], "velocity")
    # rigid rotation at 1/2 about -z: |u| = |(x, y)|/2 (exact up to float64 round-off)
    np.testing.assert_allclose(v, 0.5 * np.hypot(frames[1].points[:, 0], frames[1].points[:, 1]),
                               rtol=1e-12, atol=1e-14)
    assert name == "|velocity|"


@pytest.mark.parametrize("suffix", [".mp4", ".gif"])
def test_movie_is_readable_with_the_right_frame_count(frames, tmp_path, suffix):
    out = tmp_path / f"movie{suffix}"
    n = sq.write_movie(frames, out, ("side", "front"), tile_size=(W, H), gap=GAP, fps=5, extent=EXTENT)
    assert n == len(TIMES)
    back = list(iio.imiter(out))
    assert len(back) == len(TIMES)
    width = 2 * W + GAP
    if suffix == ".mp4":   # padded to whole 16-pixel macro blocks (module docstring)
        assert back[0].shape[:2] == (-(-H // 16) * 16, -(-width // 16) * 16)
    else:
        assert back[0].shape[:2] == (H, width)
    for fr in back:
        # lossy H.264 / 256-colour GIF still keep a non-blank frame (> 20 grey levels, as above)
        assert np.asarray(fr)[..., :3].reshape(-1, 3).std(axis=0).min() > 20


def test_movie_rejects_other_formats(frames, tmp_path):
    with pytest.raises(ValueError, match=r"\.mp4 or \.gif"):
        sq.write_movie(frames, tmp_path / "m.avi")


def test_single_layout_writes_one_png_per_frame_and_view(frames, tmp_path):
    paths = sq.render_single(frames[:2], tmp_path, ("side", "top"), tile_size=(W, H), extent=EXTENT)
    assert [p.name for p in paths] == ["frame_0000_side.png", "frame_0000_top.png",
                                       "frame_0001_side.png", "frame_0001_top.png"]
    for p in paths:
        img = iio.imread(p)
        assert img.shape[:2] == (H, W) and img[..., :3].reshape(-1, 3).std(axis=0).min() > 20


def test_select_frames():
    ta = [0.0, 1.0, 2.0, 3.0, 4.0]
    assert sq.select_frames(ta, times=[2.2, 0.4, 4.0]) == [2, 0, 4]
    assert sq.select_frames(ta, every=2) == [0, 2, 4]
    assert sq.select_frames(ta, count=3) == [0, 2, 4]
    assert sq.select_frames(ta, count=99) == [0, 1, 2, 3, 4]
    assert sq.select_frames(ta) == [0, 1, 2, 3, 4]
    with pytest.raises(ValueError, match="outside the stored frames"):
        sq.select_frames(ta, times=[7.0])
    with pytest.raises(ValueError, match="every must be >= 1"):
        sq.select_frames(ta, every=0)


def test_view_extent_holds_every_node(frames):
    e = sq.view_extent(frames)
    r = max(np.linalg.norm(f.points, axis=1).max() for f in frames)
    # the definition: EXTENT_MARGIN times the largest node radius (exact)
    assert e == pytest.approx(sq.EXTENT_MARGIN * r, rel=1e-15) and e > r


def test_tile_images_rejects_ragged_grids():
    a = np.zeros((4, 5, 3), np.uint8)
    with pytest.raises(ValueError):
        sq.tile_images([[a, a], [a]])
    with pytest.raises(ValueError):
        sq.tile_images([[a, np.zeros((5, 5, 3), np.uint8)]])


def test_every_movie_frame_keeps_its_colour_bar(frames, tmp_path):
    # Regression: a reused Renderer used to draw the colour bar on the first frame only.
    # With extent 4 the capsule (node radius <= 1.6 a) stays within 0.2 H of the centre,
    # so the bar's strip (x from 0.86 W, y from 0.25 H to 0.75 H, render.Renderer) is bar only.
    out = tmp_path / "bar.gif"
    sq.write_movie(frames, out, ("side",), color_by="tension", tile_size=(W, H), extent=4.0,
                   show_flow=False)
    for fr in iio.imiter(out):
        strip = np.asarray(fr)[int(0.3 * H):int(0.7 * H), int(0.87 * W):int(0.93 * W), :3].astype(int)
        assert (strip.sum(axis=2) < 3 * 200).mean() > 0.3      # coloured, not white background


def test_cell_tension_is_averaged_to_the_nodes(frames):
    f = frames[2]
    v, name = sq.frame_scalars(f, "tension")
    assert name == "mean tension" and v.shape == (len(f.points),)
    # cell values (T1 + T2)/2 = (linspace(0, 1) + t)/2: an average of them lies in their range
    lo, hi = f.t / 2, (1 + f.t) / 2
    assert v.min() >= lo - 1e-12 and v.max() <= hi + 1e-12
    # a uniform cell field stays uniform (weights sum to one; float64 round-off)
    f2 = sq.Frame(f.t, f.points, f.triangles, cell_data={"tension_1": np.full(len(f.triangles), 3.0),
                                                         "tension_2": np.full(len(f.triangles), 1.0)})
    np.testing.assert_allclose(sq.frame_scalars(f2, "tension")[0], 2.0, rtol=1e-14)
