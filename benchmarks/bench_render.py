"""Time per off-screen frame (capsule_fem.pictures.render): a fresh window per frame
(render_mesh) against one reused window (Renderer), at the paper's 162 nodes and at
2562 nodes.  The first frame of the process (GL context and library start-up) is
timed and reported separately."""
import time

from capsule_fem.pictures import render
from capsule_fem.model.markers import marker_nodes
from capsule_fem.mesh.shapes import spheroid

REPEAT = 8


def main():
    print(f"backend: {render.check_renderer()[1]}")
    m0 = spheroid(2.0, 2)
    t0 = time.perf_counter()
    render.render_mesh(m0.points, m0.triangles, window_size=(600, 600))
    print(f"first frame of the process (start-up included): {time.perf_counter() - t0:.3f} s")
    print(f"{'nodes':>6} {'size':>9} {'render_mesh s/frame':>20} {'Renderer s/frame':>17} {'ratio':>6}")
    for level in (2, 4):
        m = spheroid(2.0, level)
        idx = marker_nodes(m.points)
        for size in ((600, 600), (1200, 900)):
            t0 = time.perf_counter()
            for i in range(REPEAT):
                render.render_mesh(m.points, m.triangles, m.points[idx], "side", window_size=size,
                                   time_label=float(i))
            fresh = (time.perf_counter() - t0) / REPEAT
            with render.Renderer("side", size) as r:
                r.render(m.points, m.triangles, m.points[idx])     # window set-up, not timed
                t0 = time.perf_counter()
                for i in range(REPEAT):
                    r.render(m.points * (1 + 1e-3 * i), m.triangles, m.points[idx], time_label=float(i))
                reused = (time.perf_counter() - t0) / REPEAT
            print(f"{m.n_points:>6} {size[0]}x{size[1]:<4} {fresh:>20.3f} {reused:>17.3f} {fresh / reused:>6.2f}")


if __name__ == "__main__":
    main()
