"""The parameters of a run, read back from its directory, with one precedence.

``DIR/scene.toml`` first: it is the resolved scene of the current segment, written when
the run (or a resumed segment) starts, so it exists for a run in progress and follows a
resume that changed ``time.t_end``.  ``DIR/summary.json``'s ``parameters`` (the same
resolved scene, as written at the end of a completed segment) only when scene.toml is
missing or unreadable.
"""
from __future__ import annotations

import json
from pathlib import Path

from .names import SCENE, SUMMARY

__all__ = ["read_parameters", "toml_loads"]


def toml_loads(text: str) -> dict:
    """``tomllib.loads`` (Python >= 3.11) or ``tomli.loads`` (3.10)."""
    try:
        import tomllib
    except ModuleNotFoundError:       # Python 3.10: the tomli backport (a dependency there)
        import tomli as tomllib
    return tomllib.loads(text)


def read_parameters(run_dir) -> dict | None:
    """The run's resolved scene as a dict of sections, or None if neither file is readable."""
    run_dir = Path(run_dir)
    try:
        return toml_loads((run_dir / SCENE).read_text())
    except (OSError, ValueError):     # missing, unreadable, not TOML (TOMLDecodeError)
        pass
    try:
        params = json.loads((run_dir / SUMMARY).read_text()).get("parameters")
    except (OSError, ValueError, AttributeError):
        return None
    return params if isinstance(params, dict) else None
