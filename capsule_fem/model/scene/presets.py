"""Accuracy presets: the optional top-level key ``accuracy = "draft" | "paper" | "converged"``.

A preset only changes the defaults of the keys it names; a key given in the file (or by
``--set``) wins over it.  The resolved scene (``scene_to_toml``) keeps the preset's name and
every value it led to, so a resumed run reproduces it even if these tables change.

What a preset sets
------------------
Each preset is error-controlled (``time.tolerance``, :mod:`capsule_fem.stepping.control`;
the stability caps ``dt_factor`` and ``bending_dt_factor`` then default to the
error-controlled ones of :func:`capsule_fem.stepping.control.tolerance_caps`):

=========  ==========  ====================================================================
preset     mesh_level  tolerance (by scheme: ab2 / ab3 / abm4 / ros2 / ros34pw2)
=========  ==========  ====================================================================
draft      2           1e-5 / 1e-4 / 1e-3 / 3e-2 / 1e-3
paper      2           1e-6 / 1e-5 / 1e-4 / 1e-2 / 3e-4  (the paper's resolution and error)
converged  3           1e-6 / 1e-5 / 1e-5 / 3e-3 / 1e-4
=========  ==========  ====================================================================

The tolerances per scheme reach the same accuracy: a higher order's error per unit time
falls faster with the step, so it gets there at a looser tolerance (the speed-accuracy map
and the error-control measurements of docs/reports/performance.md, sections 5, 7, 14 and
18).  Every preset also takes the diagnostics records from the steps' dense output
(``output.interpolate_diagnostics = true``: the steps then do not depend on the record
interval, section 15), except in a scene whose own ``time.tolerance`` is 0.

Which scheme a preset runs
--------------------------
A scene that names ``time.scheme`` gets that scheme.  A scene that names none gets the
fastest scheme that meets the preset's accuracy at the scene's mesh level,
:func:`preset_scheme`: ``abm4`` up to mesh level 2 (at the "paper" preset on the paper's
heaviest case it takes 3.3x fewer velocity evaluations than ``ab2`` for the same [eta] and
N1, section 18, and ran it to t = 1000 2.6x faster than ``ros34pw2``, section 20), the
linearly implicit third-order ``ros34pw2`` from level 3, where the explicit bending cap
(~ l_min^3) sets abm4's steps (at 642 nodes, t = 300, "converged": 1.24x faster than
``abm4`` at the same accuracy, section 20).  A scene that sets ``time.tolerance = 0`` asks for a fixed rule,
where the cheapest step is the one-evaluation ``ab2``.  The paper's example scenes
(``examples/paper/``) name ``scheme = "ab2"`` and no preset: they reproduce its method.
"""
from __future__ import annotations

from typing import Any

from .base import SceneError, _short
from .timing import positive_tolerance

__all__ = ["ACCURACY_KEY", "ACCURACY_PRESETS", "SCHEME_PRESETS", "PRESET_SCHEMES",
           "preset_defaults", "preset_scheme", "apply_preset"]

ACCURACY_KEY = "accuracy"

# {preset: {section: {key: value}}}: the defaults under scheme "ab2"
ACCURACY_PRESETS = {
    "draft": {"capsule": {"mesh_level": 2}, "time": {"tolerance": 1e-5},
              "output": {"interpolate_diagnostics": True}},
    "paper": {"capsule": {"mesh_level": 2}, "time": {"tolerance": 1e-6},
              "output": {"interpolate_diagnostics": True}},
    "converged": {"capsule": {"mesh_level": 3}, "time": {"tolerance": 1e-6},
                  "output": {"interpolate_diagnostics": True}},
}
# {scheme: {preset: {section: {key: value}}}} over ACCURACY_PRESETS.  AB3 (error per unit
# time ~ h^3): at 1e-4 its time errors on the speed-accuracy cases are 0.27-0.47x, at 1e-5
# 0.08-0.22x those of the fixed rule dt_factor 0.02 (performance report, section 14).
# ABM4 (~ h^4): at 1e-4 they are 0.006-0.03x, and on the paper's heaviest case every result
# is within 0.26 of the fixed rule's error bars (section 18).  "converged" (level 3) keeps
# a tenfold margin under both.  ROS2: its estimate is that of the embedded first-order
# solution, so its tolerances are looser; on that case at 642 and 2562 nodes, 3e-3 gave
# theta_bar, [eta] and N1 within 0.003 deg, 3e-5 and 0.1 % of abm4's at 1e-5, 1e-2 within
# 0.034 deg, 5e-5 and 0.4 %, 3e-2 within 0.3 deg, 8e-4 and 1.3 % (section 19).  ROS34PW2:
# its estimate is of second order; on that case at 642 nodes to t = 300 (theta_bar still
# drifting there, so the errors accumulate), 1e-4 gave theta_bar, [eta] and N1 within
# 0.09 deg, 0.09 % and 0.01 % of abm4 at 1e-5 (inside [eta]'s and N1's standard errors,
# 0.4 % and 1.2 %), 3e-4 within 0.40 deg, 0.39 % and 0.09 %, 1e-3 within 0.88 deg, 1.5 % and
# 1.3 % (section 20).
SCHEME_PRESETS = {"ab3": {"draft": {"time": {"tolerance": 1e-4}},
                          "paper": {"time": {"tolerance": 1e-5}},
                          "converged": {"time": {"tolerance": 1e-5}}},
                  "abm4": {"draft": {"time": {"tolerance": 1e-3}},
                           "paper": {"time": {"tolerance": 1e-4}},
                           "converged": {"time": {"tolerance": 1e-5}}},
                  "ros2": {"draft": {"time": {"tolerance": 3e-2}},
                           "paper": {"time": {"tolerance": 1e-2}},
                           "converged": {"time": {"tolerance": 3e-3}}},
                  "ros34pw2": {"draft": {"time": {"tolerance": 1e-3}},
                               "paper": {"time": {"tolerance": 3e-4}},
                               "converged": {"time": {"tolerance": 1e-4}}}}
# the scheme a preset runs when the scene names none: ((lowest mesh level, scheme), ...),
# the last entry whose level the scene's mesh_level reaches wins (preset_scheme)
PRESET_SCHEMES = ((0, "abm4"), (3, "ros34pw2"))
# the scheme of a fixed rule (time.tolerance = 0) when the scene names none: at a given
# step the cheapest, one velocity evaluation a step
FIXED_RULE_SCHEME = "ab2"


def preset_defaults(name: str, scheme: str = "ab2") -> dict:
    """The defaults that accuracy preset ``name`` sets in a scene whose ``time.scheme`` is
    ``scheme``: ``ACCURACY_PRESETS[name]`` with ``SCHEME_PRESETS[scheme][name]`` over it,
    ``{section: {key: value}}`` (KeyError for an unknown preset)."""
    out = {sec: dict(keys) for sec, keys in ACCURACY_PRESETS[name].items()}
    for sec, keys in SCHEME_PRESETS.get(scheme, {}).get(name, {}).items():
        out.setdefault(sec, {}).update(keys)
    return out


def preset_scheme(name: str, mesh_level: int) -> str:
    """The scheme accuracy preset ``name`` runs at ``mesh_level`` when the scene names none:
    the fastest one that meets the preset's accuracy there (PRESET_SCHEMES)."""
    if name not in ACCURACY_PRESETS:
        raise KeyError(name)
    chosen = PRESET_SCHEMES[0][1]
    for level, scheme in PRESET_SCHEMES:
        if mesh_level >= level:
            chosen = scheme
    return chosen


def _table(data: dict, section: str) -> dict:
    table = data.get(section)
    return table if isinstance(table, dict) else {}


def _chosen_scheme(name: str, data: dict) -> Any:
    """The scene's own time.scheme, or the one the preset picks (module docstring)."""
    time = _table(data, "time")
    if "scheme" in time:
        return time["scheme"]
    if "tolerance" in time and not positive_tolerance(time):
        return FIXED_RULE_SCHEME
    level = _table(data, "capsule").get("mesh_level", ACCURACY_PRESETS[name]["capsule"]["mesh_level"])
    if isinstance(level, bool) or not isinstance(level, int):
        level = ACCURACY_PRESETS[name]["capsule"]["mesh_level"]   # its own check reports it
    return preset_scheme(name, level)


def apply_preset(data: dict, source: str) -> tuple[dict, str | None]:
    """Remove the top-level ``accuracy`` key and fill in the defaults of its preset (keys
    present in the data win), the scheme included.  Returns (data, preset name or None)."""
    if ACCURACY_KEY not in data:
        return data, None
    name = data[ACCURACY_KEY]
    if not isinstance(name, str) or name not in ACCURACY_PRESETS:
        allowed = " | ".join(f'"{k}"' for k in ACCURACY_PRESETS)
        raise SceneError(f"{source}: {ACCURACY_KEY}: unknown accuracy preset (got {_short(name)}); "
                         f"allowed: {allowed} (or no {ACCURACY_KEY} key)")
    out = {k: v for k, v in data.items() if k != ACCURACY_KEY}
    scheme = _chosen_scheme(name, out)
    given = out.get("output", {})
    defaults = preset_defaults(name, scheme if isinstance(scheme, str) else "ab2")
    defaults["time"] = {"scheme": scheme, **defaults.get("time", {})}
    for sec, keys in defaults.items():
        table = out.get(sec, {})
        if isinstance(table, dict):  # a non-table is reported by the validation
            out[sec] = {**keys, **table}
    # the interpolated records need a tolerance (or abm4): a scene that turns the tolerance
    # off keeps the landing
    time, output = out.get("time"), out.get("output")
    if (isinstance(time, dict) and isinstance(output, dict) and isinstance(given, dict)
            and "interpolate_diagnostics" not in given and not positive_tolerance(time)):
        out["output"] = {k: v for k, v in output.items() if k != "interpolate_diagnostics"}
    return out, name
