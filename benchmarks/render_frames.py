"""Time per rendered frame of the picture layouts (capsule_fem.pictures.sequence) on a
synthetic run: a rigid AR = 2 prolate spheroid turning in the shear plane, written
with io.VTKSeries (surface + marker series, the runner's point/cell data names).

Layouts timed, all with (W x H) tiles and the same frames:
* single   -- render_single: one PNG per (frame, view)
* sequence -- sequence_image: one PNG of rows = views x columns = frames
* movie    -- write_movie (mp4, H.264): one movie frame = the views side by side
Reported per rendered tile (one view of one frame) and per output picture; ratios
are against the single layout measured in the same run.  The first render of the
process (GL context and library start-up) and the frame loading are timed
separately.  Usage: ``python benchmarks/render_frames.py [--level 2] [--frames 12]``.
"""
import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from capsule_fem.pictures import render, sequence as sq
from capsule_fem.mesh.shapes import spheroid
from capsule_fem.rundir.vtk import VTKSeries


def make_frames(root, level, n):
    mesh = spheroid(2.0, level)
    caps, marks = VTKSeries(root / "vtk", "capsule"), VTKSeries(root / "vtk", "markers")
    tipn = int(np.argmax(mesh.points[:, 2]))
    for k in range(n):
        t = float(k)
        c, s = np.cos(-t / 2), np.sin(-t / 2)
        R = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]]) @ np.array([[0, 0, 1.0], [0, 1, 0], [-1, 0, 0]])
        x = mesh.points @ R.T
        u = np.cross([0.0, 0.0, -0.5], x)
        ntri = len(mesh.triangles)
        caps.write(t, x, mesh.triangles, point_data={"velocity": u, "mean_curvature": x[:, 0]},
                   cell_data={"tension_1": np.full(ntri, t), "tension_2": np.zeros(ntri)})
        marks.write(t, x[[tipn]])
    return mesh.n_points


def timed(fn):
    t0 = time.perf_counter()
    out = fn()
    return time.perf_counter() - t0, out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--level", type=int, nargs="+", default=[2, 4])
    ap.add_argument("--frames", type=int, default=12)
    ap.add_argument("--size", type=int, default=400, help="tile width = height (pixels)")
    a = ap.parse_args()
    print(f"backend: {render.check_renderer()[1]}")
    size = (a.size, a.size)
    views = ("side", "front")
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        m = spheroid(2.0, 2)
        dt, _ = timed(lambda: render.render_mesh(m.points, m.triangles, window_size=size))
        print(f"first render of the process (start-up included): {dt:.3f} s")
        print(f"tiles {a.size}x{a.size} px, views {','.join(views)}, {a.frames} frames, colour by tension")
        hdr = f"{'nodes':>6} {'layout':>9} {'pictures':>8} {'s/picture':>10} {'s/tile':>8} {'tile ratio':>10}"
        for level in a.level:
            root = tmp / f"L{level}"
            n_nodes = make_frames(root, level, a.frames)
            dl, frames = timed(lambda: sq.load_frames(root))
            print(f"\nlevel {level} ({n_nodes} nodes): load_frames {dl / a.frames * 1e3:.1f} ms/frame")
            print(hdr)
            tiles = a.frames * len(views)
            t_single, _ = timed(lambda: sq.render_single(frames, root / "single", views, "tension", size))
            t_seq, _ = timed(lambda: sq.sequence_image(frames, views, "tension", size,
                                                       file=root / "sequence.png"))
            t_mov, _ = timed(lambda: sq.write_movie(frames, root / "m.mp4", views, "tension", size))
            per_single = t_single / tiles
            for name, total, pics in (("single", t_single, tiles), ("sequence", t_seq, 1),
                                      ("movie", t_mov, a.frames)):
                per_tile = total / tiles
                print(f"{n_nodes:>6} {name:>9} {pics:>8} {total / pics:>10.3f} {per_tile:>8.3f} "
                      f"{per_tile / per_single:>10.2f}")


if __name__ == "__main__":
    main()
