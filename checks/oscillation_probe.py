"""Probe behind AB2's oscillation guard (docs/reports/stability.md, section 1).

Steps a scene with the bare loop (AB2 + Model.state_velocity + adaptive_dt, no event
landing, no guards) for 700 steps and prints, over the steps, the largest and the median
of max|v_n - v_(n-1)| / max|v_n|: ~1e-3 to 0.05 when the step is stable, ~2 when the
parasitic AB2 mode oscillates.  The guard itself is off here (the ratio is computed
from the recorded velocities, the step calls ``f`` once per AB2 step).

    NUMBA_NUM_THREADS=1 .venv/bin/python checks/oscillation_probe.py
"""
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from stability_map import _scene  # noqa: E402

import capsule_fem.stepping as dyn  # noqa: E402
from capsule_fem.model.model import build_model  # noqa: E402
from capsule_fem.model.scene import parse_scene  # noqa: E402


def probe(level, ca, kb, f, b, lam=1.0, nsteps=700):
    d, _, _ = _scene(level, ca, kb, f, b)
    d["flow"]["viscosity_ratio"] = lam
    m = build_model(parse_scene(d))
    x, t, vs, ratios = m.initial_state(), 0.0, [], []
    integ = dyn.AB2()
    integ._watch_oscillation = lambda *args: None  # measure, do not stop
    def vel(x, t):
        v = m.state_velocity(x, t)
        vs.append(v)
        return v
    for n in range(nsteps):
        h = dyn.adaptive_dt(m.shortest_edge(x), ca, f, kb, b)
        try:
            x = integ.step(vel, x, t, h)
        except Exception as exc:  # no guards here: a blow-up ends in NaN inside the kernels
            print(f"  (diverged at step {n}: {type(exc).__name__})")
            break
        t += h
        if len(vs) >= 2:
            ratios.append(np.abs(vs[-1] - vs[-2]).max() / np.abs(vs[-1]).max())
        if not np.isfinite(x).all():
            break
    r = np.array(ratios)
    print(f"L{level} Ca {ca:g} kB {kb:g} lambda {lam:g} dt_factor {f:g} bending_dt_factor {b:g}: "
          f"max {r.max():.3g}, after 50 steps {r[50:].max():.3g}, median {np.median(r):.3g}", flush=True)


if __name__ == "__main__":
    for f in (0.08, 0.095, 0.1131, 0.1345, 0.16):
        probe(2, 0.05, 0.02, f, 1e3)
    probe(2, 0.2, 0.0, 0.1131, 1e3)
    probe(2, 0.2, 0.0, 0.1345, 1e3)
    probe(2, 0.2, 0.02, 0.02, 0.2)
    probe(2, 0.65, 0.2, 0.02, 0.2, lam=5.0)
    probe(2, 0.2, 0.0, 0.02, 0.2, lam=100.0)
    probe(2, 10.0, 0.02, 0.02, 0.2)
    for b in (0.8, 1.0, 1.13, 1.6):
        probe(2, 1.0, 1.0, 1e3, b)
