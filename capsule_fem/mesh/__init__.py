"""Triangulated closed surfaces: the mesh object and its measures, the shapes we make
(icospheres, spheroids), validation, files (meshio) and topology (edges, incidence,
rings, near lists).  ``primitives`` holds the compiled geometric primitives that the
kernels of the other subpackages share.
"""
from capsule_fem._lazy import exports

__getattr__, __dir__, __all__ = exports(__name__, {
    'surface': ['SurfaceMesh', 'triangle_areas', 'triangle_normals', 'vertex_normals', 'surface_area', 'enclosed_volume', 'volume_centroid', 'second_moment', 'gyration_tensor'],
    'shapes': ['icosphere', 'spheroid', 'spheroid_semi_axes', 'equalise_areas', 'MESH_MAPPINGS', 'AXIS_FEATURES'],
    'validation': ['MeshError', 'validate_mesh'],
    'files': ['load_mesh', 'save_mesh', 'shipped_mesh_path', 'write_shipped_meshes'],
    'topology': ['edges', 'edge_lengths', 'shortest_edge', 'incidence_operator', 'umbrella_operator', 'vertex_rings', 'one_rings', 'near_triangles', 'near_vertices', 'near_nodes'],
})
