"""Glass: water poured from an emitter into a cylindrical glass (a container mesh), 3 s."""

from warp_pcisph import Scene
from warp_pcisph.mesh_shapes import cylinder_mesh


def make_scene() -> Scene:
    """A glass of radius 0.1 m and height 0.3 m (a closed cylinder, 48 sides, axis x = z = 0.1 m)
    holding 4 cm of water (1,104 particles at the default spacing); a circular jet of radius 3 cm,
    15 cm above the floor, pours down at 0.5 m/s for 1.5 s (2,400 particles: 32 per layer, the
    lattice's count in a disc of radius 3 s, 13 % above pi r^2 / s^2), so the water rises to about
    11 cm, below the nozzle (the emitter's layers assume the water ahead of it moves away), then
    it settles until t = 3 s. Measured: 2,582 steps, 0 escaped, max compression 0.99 %.

    Measured (issue 12): a jet from 27 cm onto the bare floor (2.4 m/s at impact), or a
    splash in the corner of floor and wall, pushed single particles through the container
    mesh's boundary layer, on main as well (a 6 cm block dropped from 15 cm leaks at
    t = 0.26 s): hence the pool and the gentle pour.
    """
    scene = Scene(name="glass", spacing=0.01, duration=3.0, fps=30.0)
    scene.set_container_mesh(cylinder_mesh((0.1, 0.0, 0.1), 0.1, 0.3, segments=48), name="glass")
    scene.add_fluid_block((0.0, 0.0, 0.0), (0.2, 0.04, 0.2))
    scene.add_emitter((0.1, 0.15, 0.1), (0.0, -1.0, 0.0), 0.03, 0.5, stop=1.5)
    return scene
