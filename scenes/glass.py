"""Glass: water poured from an emitter into a drinking glass standing in a tank, 3 s."""

from warp_pcisph import Scene
from warp_pcisph.mesh_shapes import drinking_glass_mesh


def make_scene() -> Scene:
    """A drinking glass (an open cup: outer radius 0.08 m, 0.2 m high, walls 6 mm and a base 12 mm thick, 48 sides,
    one closed solid mesh) on the floor of a 0.3 x 0.35 x 0.3 m tank; a circular jet of radius 2.5 cm, 30 cm above
    the floor, pours down at 1 m/s for 1 s into the cup, which holds it, then it settles until t = 3 s.

    The water has water's surface tension (``surface_tension.model = "akinci2013"``): the jet thins as it
    speeds up, as continuity says (within 5 % at s = 5 mm; without it the jet keeps its radius, docs/theory.md).
    With it (s = 0.01 m, 3 s, 2 threads): none escaped, 4 particles rest outside the cup, largest speed
    0.23 m/s at 3 s. The cup's walls are 0.6 spacings thick; rendered with a glass material it reads as a
    drinking glass. Measured without surface tension (s = 0.01 m, 2 threads, 3 s): with the default particle
    walls every particle stays in the cup, none nearer its surface than 0.37 s, largest speed 0.01 m/s at 3 s;
    with ``--boundary implicit`` none enters the glass either, but 190 of the 1,600 rest within 0.25 s of its
    surface and 4.5 % of the particles' steps end with a centre put back on it (the thin wall's density map
    holds less than a half-space's: docs/theory.md).
    """
    scene = Scene(name="glass", spacing=0.01, duration=3.0, fps=30.0)
    scene.set_tank((0.0, 0.0, 0.0), (0.3, 0.35, 0.3))
    scene.add_obstacle_mesh(drinking_glass_mesh((0.15, 0.0, 0.15), 0.08, 0.2, 0.006, 0.012), name="glass")
    scene.add_emitter((0.15, 0.3, 0.15), (0.0, -1.0, 0.0), 0.025, 1.0, stop=1.0)
    scene.surface_tension.model = "akinci2013"
    return scene
