"""The global time error of a run against the number of steps: fixed rules and error-controlled
rules (with optional filters of the estimate) stepped to the same time, compared node by node
with a reference run.

Run:  NUMBA_NUM_THREADS=2 .venv/bin/python checks/time_error.py SCENE --t-end=20 \
          --ref=fixed:0.005 fixed:0.02 fixed:0.04 tol:1e-6 tol:1e-6:median5 [--set KEY=VALUE ...]

Rules: ``fixed:F`` is the fixed rule at dt_factor F (the scene's bending cap); ``tol:T`` is
error control at tolerance T with the scene's caps (pass them with --set); ``ab3:F`` and
``ab3tol:T`` the same with ``time.scheme = "ab3"``; ``tol:T:FILTER`` (and ``ab3tol:T:FILTER``)
applies FILTER to the divided difference (second, third) before the controller sees it
(``ab3tol:T`` alone is AB3's own controller, which takes the median of the last 7 |d3|,
capsule_fem.stepping.control; with a FILTER, the raw |d3| goes through FILTER instead):

* ``medianK``: the median of the last K values of |d2| (K odd);
* ``clipR``: |d2| no more than R times the median of the last 5 values.

The loop is the Python loop's (time_step caps, AB2.velocity_at, second_difference_norm,
propose_step, land_in_equal_steps / land_on_event on the diagnostics times), as in
checks/estimate_spikes.py.  Printed per rule: steps, steps by limit, the GMRES Arnoldi steps per
velocity evaluation (StokesSolver.last_iterations; 0 at lambda = 1), the largest node
distance from the reference at t_end (units of a), and the error of the centre-of-mass-free
inertia tensor's largest eigenvalue (a shape measure that a phase error moves little).
"""
from __future__ import annotations

import argparse
import collections
import math
import time

import numpy as np


def _filtered(history: collections.deque, d2: float, kind: str) -> float:
    history.append(d2)
    if kind.startswith("median"):
        k = int(kind[len("median"):])
        return float(np.median(list(history)[-k:]))
    if kind.startswith("clip"):
        r = float(kind[len("clip"):])
        return float(min(d2, r * np.median(list(history)[-5:])))
    raise ValueError(f"unknown filter {kind!r}")


def run_rule(scene, sets, rule: str, t_end: float):
    from capsule_fem.model.model import build_model
    from capsule_fem.model.scene import load_scene
    from capsule_fem.stepping.control import land_in_equal_steps, propose_step, propose_step3
    from capsule_fem.stepping.integrators import make_integrator
    from capsule_fem.stepping.timestep import land_on_event, time_step

    parts = rule.split(":")
    extra = [f"time.t_end={t_end}"]
    scheme = "ab3" if parts[0].startswith("ab3") else "ab2"
    extra.append(f"time.scheme={scheme}")
    if parts[0] in ("fixed", "ab3"):
        extra += [f"time.dt_factor={parts[1]}", "time.tolerance=0"]
    else:
        extra += [f"time.tolerance={parts[1]}"]
    filt = parts[2] if len(parts) > 2 else None
    sc = load_scene(scene, sets + extra)
    m = build_model(sc)
    solves = [0, 0]          # velocity evaluations, GMRES Arnoldi steps (0 at lambda = 1)
    velocity = m.state_velocity

    def counted(x, t):
        v = velocity(x, t)
        solves[0] += 1
        solves[1] += m.solver.last_iterations
        return v
    m.state_velocity = counted
    tol = float(sc.time.tolerance)
    integ = make_integrator(scheme, error_control=tol > 0)
    integ.error_rows = m.n_nodes
    every = sc.output.diagnostics_every or t_end
    x, t = m.initial_state(), 0.0
    limits = collections.Counter()
    hist = collections.deque(maxlen=9)
    steps = 0
    while t < t_end * (1 - 1e-12):
        cap, cap_limit = time_step(m.shortest_edge(x), m.capillary_number, sc.time.dt_factor,
                                   m.bending_modulus, sc.time.bending_dt_factor, sc.time.max_dt)
        t_event = min(t_end, (math.floor(t / every + 1e-9) + 1) * every)
        if tol > 0:
            v = integ.velocity_at(m.state_velocity, x, t)
            if filt:
                d = integ.difference_norm(v)
                if d is not None:
                    d = _filtered(hist, d, filt)
                if scheme == "ab3":
                    h, limit = propose_step3(cap, cap_limit, d, integ.dt_prev, integ.dt_prev2, tol)
                else:
                    h, limit = propose_step(cap, cap_limit, d, integ.dt_prev, tol)
            else:
                h, limit = integ.propose(cap, cap_limit, v, tol)
            h, lands = land_in_equal_steps(t, h, t_event)
        else:
            limit = cap_limit
            h, lands = land_on_event(t, cap, t_event)
        x = integ.step(m.state_velocity, x, t, h)
        t = t_event if lands else t + h
        limits[limit] += 1
        steps += 1
    limits["GMRES steps per solve"] = round(solves[1] / max(solves[0], 1), 2)
    return x[:m.n_nodes].copy(), steps, limits


def shape_measure(x):
    y = x - x.mean(axis=0)
    return float(np.linalg.eigvalsh(y.T @ y / len(y)).max())


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scene")
    ap.add_argument("rules", nargs="+")
    ap.add_argument("--ref", required=True)
    ap.add_argument("--t-end", type=float, default=20.0)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    x_ref, n_ref, _ = run_rule(args.scene, args.set, args.ref, args.t_end)
    s_ref = shape_measure(x_ref)
    print(f"reference {args.ref}: {n_ref} steps ({time.perf_counter() - t0:.1f} s)", flush=True)
    print("| rule | steps | ref steps / steps | max node error (a) | shape error (rel.) | set by |")
    print("|---|---:|---:|---:|---:|---|")
    for rule in args.rules:
        x, n, limits = run_rule(args.scene, args.set, rule, args.t_end)
        err = float(np.sqrt(((x - x_ref) ** 2).sum(axis=1)).max())
        serr = abs(shape_measure(x) / s_ref - 1.0)
        gmres = limits.pop("GMRES steps per solve")
        by = ", ".join(f"{k} {v}" for k, v in limits.most_common()) + f"; GMRES steps per solve {gmres}"
        print(f"| {rule} | {n} | {n_ref / n:.2f} | {err:.3e} | {serr:.3e} | {by} |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
