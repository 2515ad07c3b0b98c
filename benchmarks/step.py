"""Time per full time step of the runner's loop, split into its parts, against the N^2 floor.

Run:  NUMBA_NUM_THREADS=2 .venv/bin/python benchmarks/step.py [--quick] [--levels=2,3,4] [--threads=2,1]

(``--proposed`` is accepted and ignored: the Numba bookkeeping kernels it used to patch in
(guards, volume-flux removal, shortest edge) are now the default.)

Scene: examples/prolate_shear.toml (AR 2 prolate Skalak C = 10, kB = 0.02, Ca = 0.2,
volume correction on), mesh levels 2 / 3 / 4 (162 / 642 / 2562 nodes), lambda = 1 and 5.
The model is built with ``capsule_fem.model.scene.load_scene`` + ``capsule_fem.model.model.build_model``,
and each step repeats the per-step work of ``Run.execute`` (runner.py) with diagnostics, VTK
and checkpoints off: shortest edge + adaptive dt + ``land_on_event``, the integrator's and
solver's history copies kept for a failure, ``integ.step(model.state_velocity, ...)`` (AB2),
``Guards.check``, ``model.project_markers``.

Parts (measured in a separate, instrumented pass of the same loop; the total is measured
uninstrumented):
  membrane  Membrane.force_density (fused Numba kernel, shear + bending)
  solve     StokesSolver.velocity (single layer; + double-layer GMRES for lambda != 1)
  update    the rest of integ.step: load / Ca, volume-flux removal, AB2 combination
  guards    Guards.check (finite, flipped / folded triangles, volume, area)
  other     shortest edge, dt, event landing, history copies, marker projection, loop
Compiled: the same steps by the compiled inner loop (capsule_fem.model.fast_step), continuing the
run, timed in batches of ``advance`` calls with no event in between.
Floor: the bare N^2 point-Stokeslet sum over the same nodes (``capsule_fem.stokes._kernels.
stokeslet_sum``, the floor of benchmarks/stokes.py), timed in the same run at the same thread
count.  It reads the nodes by component, so its inner loop vectorises; ``x rows`` gives the
ratio to the same sum reading (N, 3) rows (benchmarks/_floor_rows.py), the floor of the
performance report up to its section 9.

Timing: after a warm-up (Numba compile / cache load reported separately, then 30 steps so
AB2 is past its Heun start and GMRES is warm-started), ``batches`` batches of steps; the
table gives the minimum over batches of the mean time per step (the machine is shared: the
minimum is the capability) and the median.  The run is repeated for Numba thread counts
NUMBA_NUM_THREADS and 1.
"""
from __future__ import annotations

import os
import sys
import time
from pathlib import Path

_T_PROCESS = time.perf_counter()

import numpy as np  # noqa: E402

import _timing  # noqa: E402  (benchmarks/_timing.py; this folder is on sys.path as a script)

ROOT = Path(__file__).resolve().parents[1]
SCENE = ROOT / "examples" / "prolate_shear.toml"


def per_call(fn, batch_time=0.02, batches=15):
    return _timing.per_call(fn, batch_time, batches)


class Stepper:
    """The runner's per-step work (runner.Run.execute), events and observers off."""

    def __init__(self, level: int, viscosity_ratio: float):
        from capsule_fem.stepping.guards import Guards
        from capsule_fem.stepping.integrators import make_integrator
        from capsule_fem.mesh.surface import enclosed_volume, surface_area
        from capsule_fem.model.model import build_model
        from capsule_fem.model.scene import load_scene

        self.scene = load_scene(SCENE, [f"capsule.mesh_level={level}",
                                        f"flow.viscosity_ratio={viscosity_ratio}",
                                        "time.t_end=1000", "output.diagnostics_every=1000",
                                        "output.vtk_every=0", "output.checkpoint_every=0"])
        t0 = time.perf_counter()
        self.model = build_model(self.scene)
        self.build_s = time.perf_counter() - t0
        sc, m = self.scene, self.model
        x0 = m.reference.points
        self.integ = make_integrator(sc.time.scheme)
        self.guards = Guards(m.triangles, enclosed_volume(x0, m.triangles), surface_area(x0, m.triangles),
                             sc.time.max_volume_change, sc.time.max_area_change, sc.time.max_energy,
                             sc.time.dt_factor)
        self.state = m.initial_state()
        self.t = 0.0
        self.t_end = sc.time.t_end
        self.timers = None  # dict of accumulated seconds when instrumented

    # ---------------------------------------------------------------- one step
    def step(self):
        from capsule_fem.stepping.timestep import adaptive_dt, land_on_event
        sc, model, integ = self.scene, self.model, self.integ
        state, t = self.state, self.t
        nodes = model.nodes(state)
        l_min = model.shortest_edge(state)
        dt_ad = adaptive_dt(l_min, model.capillary_number, sc.time.dt_factor,
                            model.bending_modulus, sc.time.bending_dt_factor, sc.time.max_dt)
        h, lands = land_on_event(t, dt_ad, self.t_end)
        hist = integ.history()          # kept by the runner for a last_good checkpoint
        solver_w = model.solver_state()
        new = integ.step(model.state_velocity, state, t, h)
        t_new = self.t_end if lands else t + h
        self.guards.check(model.nodes(new), nodes, t_new)
        self.state, self.t = model.project_markers(new), t_new
        return hist, solver_w

    def instrumented_step(self):
        """Same work, with perf_counter split points (membrane / solve via wrappers)."""
        from capsule_fem.stepping.timestep import adaptive_dt, land_on_event
        sc, model, integ, tm = self.scene, self.model, self.integ, self.timers
        pc = time.perf_counter
        t_a = pc()
        state, t = self.state, self.t
        nodes = model.nodes(state)
        l_min = model.shortest_edge(state)
        dt_ad = adaptive_dt(l_min, model.capillary_number, sc.time.dt_factor,
                            model.bending_modulus, sc.time.bending_dt_factor, sc.time.max_dt)
        h, lands = land_on_event(t, dt_ad, self.t_end)
        integ.history()
        model.solver_state()
        t_b = pc()
        m0, s0 = tm["membrane"], tm["solve"]
        new = integ.step(model.state_velocity, state, t, h)
        t_c = pc()
        t_new = self.t_end if lands else t + h
        self.guards.check(model.nodes(new), nodes, t_new)
        t_d = pc()
        self.state, self.t = model.project_markers(new), t_new
        t_e = pc()
        inner = (tm["membrane"] - m0) + (tm["solve"] - s0)
        tm["update"] += (t_c - t_b) - inner
        tm["guards"] += t_d - t_c
        tm["other"] += (t_b - t_a) + (t_e - t_d)

    def instrument(self):
        """Wrap the membrane and solver calls with timers (instance attributes only)."""
        self.timers = dict.fromkeys(("membrane", "solve", "update", "guards", "other"), 0.0)
        tm = self.timers
        mem, sol = self.model.membrane, self.model.solver
        fd, vel = mem.force_density, sol.velocity

        def force_density(points, out=None):
            t0 = time.perf_counter()
            r = fd(points, out)
            tm["membrane"] += time.perf_counter() - t0
            return r

        def velocity(points, f, t=0.0):
            t0 = time.perf_counter()
            r = vel(points, f, t)
            tm["solve"] += time.perf_counter() - t0
            return r

        mem.force_density = force_density
        sol.velocity = velocity

    def uninstrument(self):
        for obj, name in ((self.model.membrane, "force_density"), (self.model.solver, "velocity")):
            obj.__dict__.pop(name, None)
        self.timers = None


def time_steps(st: Stepper, batch_time: float, batches: int):
    """(min, median) over batches of the mean seconds per step."""
    st.step()
    t0 = time.perf_counter()
    st.step()
    n = max(3, int(batch_time / max(time.perf_counter() - t0, 1e-7)))
    ts = []
    for _ in range(batches):
        t0 = time.perf_counter()
        for _ in range(n):
            st.step()
        ts.append((time.perf_counter() - t0) / n)
    return min(ts), float(np.median(ts)), n


def compiled_steps(st: Stepper, batch_time: float, batches: int):
    """(min, median) over batches of the seconds per step of the compiled inner loop
    (capsule_fem.model.fast_step) continuing the Stepper's state and history, no events."""
    from capsule_fem.model.fast_step import CompiledLoop
    loop = CompiledLoop.build(st.scene, st.model, st.guards, "compiled")
    far = 1e9

    def advance(n):
        st.state, st.t, steps, _, _, guard = loop.advance(st.state, st.t, far, far, n, st.integ)
        assert steps == n and not guard
    advance(2)
    t0 = time.perf_counter()
    advance(2)
    n = max(3, int(batch_time / max((time.perf_counter() - t0) / 2, 1e-7)))
    ts = []
    for _ in range(batches):
        t0 = time.perf_counter()
        advance(n)
        ts.append((time.perf_counter() - t0) / n)
    return min(ts), float(np.median(ts))


def split_steps(st: Stepper, steps: int, batches: int):
    """Per-part seconds per step: for each part, the min over batches."""
    st.instrument()
    best = None
    its = []
    for _ in range(batches):
        for k in st.timers:
            st.timers[k] = 0.0
        for _ in range(steps):
            st.instrumented_step()
            its.append(st.model.solver.last_iterations)
        cur = {k: v / steps for k, v in st.timers.items()}
        best = cur if best is None else {k: min(best[k], cur[k]) for k in cur}
    st.uninstrument()
    return best, float(np.mean(its))


def floor_time(x, batch_time, rows=False):
    from capsule_fem.stokes import _kernels as bk
    from _floor_rows import stokeslet_sum_rows
    x = np.ascontiguousarray(x)
    g = 0.01 * np.sin(2.0 * x[:, [1, 2, 0]])
    out = np.zeros_like(x)
    kernel = stokeslet_sum_rows if rows else bk.stokeslet_sum
    return per_call(lambda: kernel(x, g, out), batch_time)


def first_call_times():
    """Seconds of the first step per kind of model (Numba compile, or on-disk cache load),
    and the import + build times, in this process."""
    t0 = time.perf_counter()
    import capsule_fem.model.model  # noqa: F401
    import capsule_fem.run.runner  # noqa: F401
    t_imp = time.perf_counter() - t0
    out = {"import capsule_fem.run.runner (s)": t_imp}
    for lam in (1.0, 5.0):
        t0 = time.perf_counter()
        st = Stepper(2, lam)
        out[f"build level 2, lambda={lam:g} (s)"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        st.step()  # Heun: two velocity evaluations
        out[f"first step, lambda={lam:g} (s)"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        st.step()
        out[f"second step, lambda={lam:g} (s)"] = time.perf_counter() - t0
    return out


def main(argv):
    import numba
    quick = "--quick" in argv
    if "--proposed" in argv:
        print("--proposed: no longer needed; the Numba bookkeeping kernels of "
              "capsule_fem.stepping._kernels are now what Guards.check and Model use")
    levels = (2, 3, 4)
    for a in argv:
        if a.startswith("--levels"):
            levels = tuple(int(v) for v in a.split("=", 1)[1].split(","))
    batch_time = 0.05 if quick else 0.3
    batches = 5 if quick else 9

    print(f"date (UTC): {time.strftime('%Y-%m-%d %H:%M', time.gmtime())}; cpu count {os.cpu_count()}; "
          f"NUMBA_NUM_THREADS={os.environ.get('NUMBA_NUM_THREADS', 'unset')} "
          f"(numba.config {numba.config.NUMBA_NUM_THREADS}); load average {os.getloadavg()[0]:.2f}")
    print("first calls (Numba compile or on-disk cache load; excluded from the table):")
    for k, v in first_call_times().items():
        print(f"  {k:40s} {v:8.3f}")
    print()

    nth_max = numba.config.NUMBA_NUM_THREADS
    counts = sorted({nth_max, 1}, reverse=True)
    for a in argv:
        if a.startswith("--threads="):
            counts = [int(v) for v in a.split("=", 1)[1].split(",")]
    for nth in counts:
        numba.set_num_threads(nth)
        print(f"===== Numba threads: {nth}; load average {os.getloadavg()[0]:.2f}")
        print(f"{'nodes':>6} {'lam':>4} {'step ms min/med':>17} {'floor ms':>9} {'x floor':>7} "
              f"{'membr':>7} {'solve':>7} {'update':>7} {'guards':>7} {'other':>7} {'its':>5} "
              f"{'compiled ms min/med':>19} {'x floor':>7} {'rows ms':>8} {'x rows':>7}")
        for level in levels:
            for lam in (1.0, 5.0):
                st = Stepper(level, lam)
                for _ in range(30 if level < 4 else 5):
                    st.step()
                tf = floor_time(st.model.nodes(st.state), batch_time / 3)
                tr = floor_time(st.model.nodes(st.state), batch_time / 3, rows=True)
                tstep = time_steps(st, batch_time, batches)
                n_split = max(3, tstep[2])
                parts, its = split_steps(st, n_split, max(3, batches // 2))
                tc = compiled_steps(st, batch_time, batches)
                print(f"{st.model.n_nodes:6d} {lam:4g} {tstep[0] * 1e3:8.3f}/{tstep[1] * 1e3:8.3f} "
                      f"{tf[0] * 1e3:9.4f} {tstep[0] / tf[0]:7.2f} "
                      + " ".join(f"{parts[k] * 1e3:7.3f}" for k in ("membrane", "solve", "update",
                                                                   "guards", "other"))
                      + f" {its:5.1f} {tc[0] * 1e3:9.3f}/{tc[1] * 1e3:9.3f} {tc[0] / tf[0]:7.2f}"
                      f" {tr[0] * 1e3:8.4f} {tc[0] / tr[0]:7.2f}",
                      flush=True)
        print("(ms per step; step: min/median over batches of the uninstrumented Python loop; x floor: "
              "step min / floor min; parts: instrumented pass, min over batches; its: mean GMRES "
              "iterations per step; compiled: the compiled inner loop continuing the same run, "
              "min/median over batches, and its min / floor min; rows ms, x rows: the (N, 3)-rows "
              "floor's min, and compiled min / it)\n")
    numba.set_num_threads(nth_max)


if __name__ == "__main__":
    main(sys.argv[1:])
