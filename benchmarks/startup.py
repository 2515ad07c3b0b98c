"""Start-up time: process start to the first step, with a warm Numba cache.

Run:  NUMBA_NUM_THREADS=2 .venv/bin/python benchmarks/startup.py [--repeats=5]

1. Wall time of the command
       capsule-fem run examples/prolate_shear.toml --set time.t_end=0.01 --out DIR --force --quiet
   (min and median over repeats, after one warm-up run that fills the Numba cache).  With
   dt = 0.02 Ca l_min ~ 1e-3 the run takes ~10 steps, 1 diagnostics record at t = 0 and one
   at 0.01... (t_end = 0.01 < diagnostics_every), a VTK frame at t = 0, a final checkpoint
   and summary.json.
2. Its parts, measured in a fresh process each (min over repeats): bare interpreter
   (``python -c pass``), ``import capsule_fem.cli.main``, ``import capsule_fem.run.runner`` (what the run
   command imports), then in-process: load_scene, build_model, Run set-up + the first
   diagnostics record and VTK frame (Numba cache loads), the first step (Heun), and 10 more.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PY = sys.executable
CLI = str(Path(PY).with_name("capsule-fem"))

PARTS = r'''
import time, json
t0 = time.perf_counter()
import capsule_fem.run.runner as R
from capsule_fem.model.scene import load_scene
from capsule_fem.model.model import build_model
from capsule_fem.stepping.guards import Guards
from capsule_fem.stepping.integrators import make_integrator
from capsule_fem.stepping.timestep import adaptive_dt
from capsule_fem.mesh.surface import enclosed_volume, surface_area
t1 = time.perf_counter()
sc = load_scene("examples/prolate_shear.toml", ["time.t_end=0.01"])
t2 = time.perf_counter()
m = build_model(sc)
t3 = time.perf_counter()
state = m.initial_state()
f, u = m.load_and_velocity(m.nodes(state), 0.0)   # what the t = 0 diagnostics record calls
m.membrane.energy(m.nodes(state))
t4 = time.perf_counter()
integ = make_integrator("ab2")
g = Guards(m.triangles, enclosed_volume(state, m.triangles), surface_area(state, m.triangles))
dt = adaptive_dt(m.shortest_edge(state), m.capillary_number, 0.02, m.bending_modulus)
new = integ.step(m.state_velocity, state, 0.0, dt); g.check(new, state, dt)
t5 = time.perf_counter()
for k in range(10):
    s2 = integ.step(m.state_velocity, new, dt * (k + 1), dt); g.check(s2, new, dt); new = s2
t6 = time.perf_counter()
print(json.dumps({"imports runner+scene+model": t1 - t0, "load_scene": t2 - t1,
                  "build_model": t3 - t2, "first velocity + energy (cache loads)": t4 - t3,
                  "first step (Heun, guards)": t5 - t4, "10 more steps": t6 - t5}))
'''


def wall(cmd, env, cwd=ROOT):
    t0 = time.perf_counter()
    subprocess.run(cmd, env=env, cwd=cwd, check=True, capture_output=True)
    return time.perf_counter() - t0


def main(argv):
    reps = 5
    for a in argv:
        if a.startswith("--repeats="):
            reps = int(a.split("=")[1])
    env = dict(os.environ)
    print(f"date (UTC) {time.strftime('%Y-%m-%d %H:%M', time.gmtime())}; NUMBA_NUM_THREADS="
          f"{env.get('NUMBA_NUM_THREADS', 'unset')}; load average {os.getloadavg()[0]:.2f}")
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [CLI, "run", "examples/prolate_shear.toml", "--set", "time.t_end=0.01", "--out",
               f"{tmp}/su", "--force", "--quiet"]
        wall(cmd, env)  # warm the Numba cache
        ts = sorted(wall(cmd, env) for _ in range(reps))
        steps = json.loads((Path(tmp) / "su" / "summary.json").read_text())["steps"]
    print(f"capsule-fem run ... t_end=0.01 ({steps} steps): wall min {ts[0]:.2f} s, "
          f"median {ts[len(ts) // 2]:.2f} s")
    rows = {
        "python -c pass": [PY, "-c", "pass"],
        "python -c 'import capsule_fem.cli.main'": [PY, "-c", "import capsule_fem.cli.main"],
        "python -c 'import capsule_fem.run.runner'": [PY, "-c", "import capsule_fem.run.runner"],
        "python -c 'import capsule_fem.run.runner, capsule_fem.rundir.diagnostics'": [PY, "-c", "import capsule_fem.run.runner, capsule_fem.rundir.diagnostics"],
    }
    for name, cmd in rows.items():
        print(f"  {name:55s} {min(wall(cmd, env) for _ in range(reps)):6.3f} s (process wall)")
    best = None
    for _ in range(reps):
        r = subprocess.run([PY, "-c", PARTS], env=env, cwd=ROOT, check=True, capture_output=True,
                           text=True)
        cur = json.loads(r.stdout.strip().splitlines()[-1])
        best = cur if best is None else {k: min(best[k], cur[k]) for k in cur}
    for k, v in best.items():
        print(f"  in-process {k:44s} {v:6.3f} s")


if __name__ == "__main__":
    main(sys.argv[1:])
