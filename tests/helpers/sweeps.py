"""A tiny sweep base (a level-1 sphere without bending to t = 0.5, checkpoints every 0.1)
for the sweep tests: cheap runs that still write diagnostics and checkpoints."""

TINY = """
[base.capsule]
shape = "sphere"
mesh_level = 1
[base.membrane]
bending_modulus = 0.0
[base.time]
t_end = 0.5
[base.output]
diagnostics_every = 0.05
vtk_every = 0.0
checkpoint_every = 0.1
"""
