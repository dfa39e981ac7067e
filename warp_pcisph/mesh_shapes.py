"""Procedural closed meshes, for scene scripts: ``from warp_pcisph.mesh_shapes import box_mesh``.

The implementation lives in :mod:`warp_pcisph.geometry.shapes`; this module re-exports its public names.
"""

from .geometry.shapes import box_mesh, cylinder_mesh, drinking_glass_mesh, sphere_mesh, wedge_mesh, write_obj

__all__ = ["box_mesh", "cylinder_mesh", "drinking_glass_mesh", "sphere_mesh", "wedge_mesh", "write_obj"]
