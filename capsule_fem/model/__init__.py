"""A scene (the validated TOML description of a case) and the model built from it: the
membrane, the solver, node motion and the marker points.
"""
from capsule_fem._lazy import exports
from capsule_fem._legacy import forwarder

__getattr__, __dir__, __all__ = exports(__name__, {
    'scene': ['Scene', 'SceneError', 'load_scene', 'parse_scene', 'scene_to_toml', 'scene_to_dict', 'scene_from_toml', 'apply_overrides'],
    'model': ['Model', 'build_model', 'reference_mesh', 'rotation_to_axis'],
    'markers': ['marker_nodes', 'locate_on_surface', 'interpolate_on_surface'],
}, fallback=forwarder('model'))
