"""Pictures: off-screen renders (pyvista), time-sequence layouts and movies, and the
matplotlib plots of a run or a table of runs.
"""
from capsule_fem._lazy import exports

__getattr__, __dir__, __all__ = exports(__name__, {
    'render': ['render_mesh', 'snapshot', 'check_renderer', 'RendererUnavailable', 'Renderer'],
    'sequence': ['load_frames', 'select_frames', 'sequence_image', 'render_single', 'write_movie'],
    'plots': ['plot_run', 'plot_theta_bar', 'plot_bifurcation', 'plot_rheology', 'table_from_runs', 'read_table', 'write_table'],
})
