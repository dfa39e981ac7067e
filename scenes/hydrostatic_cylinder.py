"""Hydrostatic cylinder: a 0.28 m deep pool at rest in a cylindrical container mesh, which must stay at rest."""

from warp_pcisph import Scene
from warp_pcisph.mesh_shapes import cylinder_mesh


def make_scene() -> Scene:
    """A closed cylinder (radius 0.2 m, 0.5 m high, 48 sides, axis x = z = 0.2 m) filled to 0.28 m.

    The fluid is a block clipped to the inside of the container (centres at least s/2 in).
    """
    scene = Scene(name="hydrostatic_cylinder", spacing=0.025, duration=1.0, fps=30.0)
    scene.set_container_mesh(cylinder_mesh((0.2, 0.0, 0.2), 0.2, 0.5, segments=48), name="cylinder")
    scene.add_fluid_block((0.0, 0.0, 0.0), (0.4, 0.28, 0.4))
    return scene
