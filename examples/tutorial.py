# ---
# jupyter:
#   jupytext:
#     formats: py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
# ---

# %% [markdown]
# # Tutorial: a prolate capsule in shear flow, from Python
#
# This walk-through builds the paper's baseline capsule (aspect ratio 2, Skalak membrane
# with C = 10, bending modulus 0.02, viscosity ratio 1, capillary number 0.2), runs it for a
# short time, reads its diagnostics, analyses its orbit, plots theta(t) and its running
# average, renders an off-screen picture and opens the VTK time series with pyvista.
#
# It is a plain Python script in jupytext's percent format: run it with
# `python examples/tutorial.py`, or open it as a notebook (`jupytext --to notebook`).
# The run is short (`T_END` below, 10 time units by default, about a minute); set the
# environment variable `TUTORIAL_T_END` to change it and `TUTORIAL_OUT` to choose where
# the run and the pictures go (default `runs/tutorial`).

# %%
import os
from pathlib import Path

import numpy as np

import capsule_fem as cf

T_END = float(os.environ.get("TUTORIAL_T_END", "10"))
OUT = Path(os.environ.get("TUTORIAL_OUT", "runs/tutorial"))

# %% [markdown]
# ## 1. Make a capsule
# A scene is the whole description of a case, section by section, exactly as in a scene
# file (`docs/guide/scene-keys.md` lists every key). `parse_scene` validates it and fills
# in the defaults; a wrong key or value raises `SceneError` naming it.

# %%
scene = cf.parse_scene({
    "capsule": {"shape": "prolate", "aspect_ratio": 2.0, "mesh_level": 2,
                "orientation_deg": [90.0, 5.0]},          # long axis 5 deg from the vorticity axis
    "membrane": {"law": "skalak", "skalak_C": 10.0, "bending_modulus": 0.02},
    "flow": {"kind": "simple-shear", "capillary_number": 0.2, "viscosity_ratio": 1.0},
    "time": {"t_end": T_END},
    "output": {"dir": str(OUT), "diagnostics_every": 0.05, "vtk_every": 1.0},
})
model = cf.build_model(scene)
mesh = model.reference
# the polyhedron's volume: a little below the smooth spheroid's 4 pi / 3 (its nodes lie on it)
print(f"{mesh.points.shape[0]} nodes, {mesh.triangles.shape[0]} triangles, "
      f"volume {cf.enclosed_volume(mesh.points, mesh.triangles):.4f} (4 pi / 3 = {4 * np.pi / 3:.4f})")

# %% [markdown]
# ## 2. Run it
# `run` writes the run directory (diagnostics, VTK series, checkpoints, summary) and returns
# the summary. `force=True` starts again if the directory already holds a run.

# %%
summary = cf.run(scene, OUT, force=True, quiet=True)
final = summary["final"]
print(f"t = {summary['t_final']:g} after {summary['steps']} steps: theta = {final['theta_deg']:.2f} deg, "
      f"Taylor deformation D = {final['taylor_deformation']:.4f}")

# %% [markdown]
# ## 3. Read the diagnostics
# `diagnostics.h5` holds one row every `output.diagnostics_every`: the orientation angles,
# the deformation, volume, area, energies and the particle stress.

# %%
d = cf.read_diagnostics(OUT / "diagnostics.h5")
print(sorted(d))
t, theta, phi = d["t"], d["theta_deg"], d["phi_deg"]
eta, n1, n2 = cf.intrinsic_viscosity_and_normal_stresses(d["particle_stress"])
print(f"{len(t)} records; at the end [eta] = {eta[-1]:.3f}, N1 = {n1[-1]:.3f}, N2 = {n2[-1]:.3f}")

# %% [markdown]
# ## 4. Analyse the orbit
# `analyze_orbit` looks for the plateau of theta_bar (the running average of theta over the
# paper's window of 50 time units; shorter runs use what they have), classifies the orbit and
# measures its period. A short run is not settled: the analysis says so rather than guess.

# %%
window = min(50.0, 0.5 * float(t[-1]))
orbit = cf.analyze_orbit(t, theta, phi, d.get("markers"), window=window)
pl = orbit.plateau
print(f"orbit: {orbit.orbit.mode}; settled: {pl.settled} ({pl.reason or 'ok'}); "
      f"theta_bar at the end: {pl.theta_bar_last:.2f} deg")

# %% [markdown]
# ## 5. Plot theta and its running average

# %%
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

fig, ax = plt.subplots(figsize=(6.4, 3.6))
ax.plot(t, theta, lw=0.8, label=r"$\theta(t)$")
ax.plot(t, cf.theta_bar(t, theta, window=window), lw=2.0, label=r"$\bar\theta(t)$")
ax.set_xlabel(r"$t\,\dot\gamma$")
ax.set_ylabel("angle to the vorticity axis (deg)")
ax.legend()
fig.tight_layout()
fig.savefig(OUT / "tutorial_theta.png", dpi=110)
plt.close(fig)

# %% [markdown]
# ## 6. Look at it
# An off-screen picture of the last frame, coloured by the speed of the membrane. Rendering
# needs an OpenGL context; `check_renderer` says whether one is available, and why not.

# %%
ok, message = cf.check_renderer()
if ok:
    cf.snapshot(OUT, OUT / "tutorial_snapshot.png", view="side", scalars="velocity")
else:
    print("no off-screen renderer:", message)

# %% [markdown]
# ## 7. Open the VTK time series with pyvista
# `vtk/capsule.pvd` lists one frame per `output.vtk_every`; ParaView opens it directly.
# From Python, `read_series` gives each frame's time and surface (a pyvista `PolyData`
# with the velocity, the membrane load, the mean curvature and the principal tensions).

# %%
frames = cf.read_series(OUT / "vtk" / "capsule.pvd")
t_last, surface = frames[-1]
print(f"{len(frames)} frames; the last, t = {t_last:g}: {surface.n_points} points, "
      f"arrays {sorted(surface.point_data.keys()) + sorted(surface.cell_data.keys())}")
speed = np.linalg.norm(surface.point_data["velocity"], axis=1)
print(f"membrane speed at t = {t_last:g}: {speed.min():.3f} to {speed.max():.3f} (units a gammadot)")
