"""The object: read a mesh file, weld it, choose inward normals, build the vertex graph,
and refine it with a surface model.

Modules: ``_formats`` (reading files), ``_welding`` (one vertex per position), ``_normals``
(bodies, orientation, the ``normals=`` policy), ``_graph`` (the vertex graph), ``_load`` (the
:class:`GraspObject` and the loaders), ``_refinement`` (subdivision, smooth and flat surface
models, grasp sites), ``_planar`` (2-D objects).
"""
from icr_jax.mesh._object import GraspObject, MeshWarning, edge_graph, neighbor_table, vertex_ids
from icr_jax.mesh._load import from_arrays, from_trimesh, load_object
from icr_jax.mesh._planar import ellipse, planar_object
from icr_jax.mesh._refinement import AUTO_CELLS, CREASE_ANGLE, SURFACES, auto_max_edge, refine

__all__ = ["GraspObject", "MeshWarning", "load_object", "from_trimesh", "from_arrays", "vertex_ids", "edge_graph",
           "neighbor_table", "refine", "SURFACES", "CREASE_ANGLE", "AUTO_CELLS", "auto_max_edge", "planar_object", "ellipse"]
