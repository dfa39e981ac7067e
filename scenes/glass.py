"""Glass: water poured from an emitter into an empty cylindrical glass (a container mesh), 3 s."""

from warp_pcisph import Scene
from warp_pcisph.mesh_shapes import cylinder_mesh


def make_scene() -> Scene:
    """An empty glass of radius 0.1 m and height 0.3 m (a closed cylinder, 48 sides, axis
    x = z = 0.1 m); a circular jet of radius 3 cm, 25 cm above the floor, pours down at 1 m/s
    for 1 s (3,200 particles at the default spacing: 32 per layer, the lattice's count in a
    disc of radius 3 s, 13 % above pi r^2 / s^2), hits the floor at about 2.4 m/s and fills the
    glass to about 10 cm, then settles until t = 3 s.

    Measured (s = 0.01 m, 2 threads): 2,676 steps, 0 escaped, largest speed 3.0 m/s, max
    compression 0.999 %, 0 unconverged steps, 24 s. With the mesh walls' earlier, sparser
    sampling such a jet pushed particles through the floor (issue 12's notes).
    """
    scene = Scene(name="glass", spacing=0.01, duration=3.0, fps=30.0)
    scene.set_container_mesh(cylinder_mesh((0.1, 0.0, 0.1), 0.1, 0.3, segments=48), name="glass")
    scene.add_emitter((0.1, 0.25, 0.1), (0.0, -1.0, 0.0), 0.03, 1.0, stop=1.0)
    return scene
