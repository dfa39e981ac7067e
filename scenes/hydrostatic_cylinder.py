"""Hydrostatic cylinder: a 0.28 m deep pool at rest in a cylindrical container mesh, which must stay at rest."""

from warp_pcisph import Scene, SettleConfig
from warp_pcisph.mesh_shapes import cylinder_mesh


def make_scene() -> Scene:
    """A closed cylinder (radius 0.2 m, 0.5 m high, 48 sides, axis x = z = 0.2 m) filled to 0.28 m.

    The fluid is a block clipped to the inside of the container (centres at least s/2 in), settled
    before t = 0 as ``hydrostatic_tank`` is (jitter 0.1 spacing, 6 s, 3 % damping per step).
    Measured at s = 0.04 m, 2 s: mean 1.42, median 1.01, 99th percentile 5.6 mm/s at the last
    frame (from the clipped lattice, ``settle.duration = 0``: mean 7.3 mm/s over the last 0.5 s).
    """
    scene = Scene(name="hydrostatic_cylinder", spacing=0.025, duration=1.0, fps=30.0)
    scene.set_container_mesh(cylinder_mesh((0.2, 0.0, 0.2), 0.2, 0.5, segments=48), name="cylinder")
    scene.add_fluid_block((0.0, 0.0, 0.0), (0.4, 0.28, 0.4))
    scene.settle = SettleConfig(duration=6.0, mode="free", damping=0.03, jitter=0.1)
    return scene
