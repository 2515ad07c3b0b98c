"""Where the error controller's shrink episodes come from: a check of the hypothesis of
docs/reports/performance.md section 7 that the two-step spikes of the estimate are kinks of the
bending load where a triangle turns obtuse (the mixed Voronoi area switches formula there).

Run:  NUMBA_NUM_THREADS=2 .venv/bin/python checks/estimate_spikes.py SCENE [--t-end=20] [--set KEY=VALUE ...]

The scene must be error-controlled (time.tolerance > 0).  The Python loop's controller calls
(time_step caps, AB2.velocity_at, second_difference_norm, propose_step, land_in_equal_steps on
the diagnostics times) step it to ``--t-end`` with no output; after every step the set of obtuse
corners of every triangle is compared with the step before.  Printed: what set the steps; the
fraction of steps that changed an obtuse corner; the shrink episodes (a shrink after a step that
was not one) and how many had a change in the 3 steps before (the steps whose velocities enter
the second difference), against the fraction of all 3-step windows that hold one; the median
ratio of |d2| at an episode's start to |d2| two steps before.
"""
from __future__ import annotations

import argparse
import math

import numpy as np


def obtuse_corners(x, tri):
    """(M,) int8: bit k set where corner k of the triangle is obtuse."""
    p = x[tri]
    out = np.zeros(len(tri), dtype=np.int8)
    for k in range(3):
        a, b, c = p[:, k], p[:, (k + 1) % 3], p[:, (k + 2) % 3]
        out |= (np.einsum("ij,ij->i", b - a, c - a) < 0).astype(np.int8) << k
    return out


def main(argv=None) -> int:
    from capsule_fem.model.model import build_model
    from capsule_fem.model.scene import load_scene
    from capsule_fem.stepping.control import land_in_equal_steps, propose_step
    from capsule_fem.stepping.integrators import make_integrator
    from capsule_fem.stepping.timestep import time_step

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scene")
    ap.add_argument("--t-end", type=float, default=20.0)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    args = ap.parse_args(argv)
    sc = load_scene(args.scene, [f"time.t_end={args.t_end}"] + args.set)
    if not sc.time.tolerance > 0:
        ap.error("the scene is not error-controlled (time.tolerance = 0)")
    m = build_model(sc)
    integ = make_integrator("ab2", error_control=True)
    integ.error_rows = m.n_nodes
    every = sc.output.diagnostics_every or args.t_end
    x, t, tri = m.initial_state(), 0.0, m.triangles
    corners = obtuse_corners(x, tri)
    limits, changed, d2s = [], [], []
    while t < args.t_end * (1 - 1e-12):
        cap, cap_limit = time_step(m.shortest_edge(x), m.capillary_number, sc.time.dt_factor,
                                   m.bending_modulus, sc.time.bending_dt_factor, sc.time.max_dt)
        v = integ.velocity_at(m.state_velocity, x, t)
        d2 = integ.second_difference_norm(v)
        h, limit = propose_step(cap, cap_limit, d2, integ.dt_prev, sc.time.tolerance)
        t_event = min(args.t_end, (math.floor(t / every + 1e-9) + 1) * every)
        h, lands = land_in_equal_steps(t, h, t_event)
        x = integ.step(m.state_velocity, x, t, h)
        t = t_event if lands else t + h
        new = obtuse_corners(x, tri)
        limits.append(limit)
        changed.append(bool((new != corners).any()))
        d2s.append(0.0 if d2 is None else d2)
        corners = new
    limits, changed, d2s = np.array(limits), np.array(changed), np.array(d2s)
    names, counts = np.unique(limits, return_counts=True)
    print(f"{len(limits)} steps to t = {args.t_end:g}; set by: "
          + ", ".join(f"{n} {c}" for n, c in zip(names, counts)))
    print(f"steps that changed an obtuse corner: {changed.mean():.3f}")
    starts = [i for i in range(3, len(limits)) if limits[i] == "shrink" and limits[i - 1] != "shrink"]
    with_change = [changed[i - 3:i].any() for i in starts]
    windows = [changed[i - 3:i].any() for i in range(3, len(limits))]
    print(f"shrink episodes: {len(starts)}; with an obtuse change in the 3 steps before: "
          f"{np.mean(with_change) if starts else float('nan'):.3f} "
          f"(all 3-step windows: {np.mean(windows):.3f})")
    ratios = [d2s[i] / d2s[i - 2] for i in starts if d2s[i - 2] > 0]
    if ratios:
        print(f"|d2| at an episode's start / two steps before: median {np.median(ratios):.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
