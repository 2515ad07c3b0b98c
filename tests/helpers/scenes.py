"""Small scenes for tests: a base scene as nested dicts, with keys overridden by name."""
from __future__ import annotations

from capsule_fem.model.scene import parse_scene


def scene_from(base: dict, **over):
    """``parse_scene`` of ``base`` with ``section__key=value`` overrides (``base`` is left as it is)."""
    data = {k: dict(v) for k, v in base.items()}
    for dotted, v in over.items():
        sec, key = dotted.split("__")
        data[sec][key] = v
    return parse_scene(data)
