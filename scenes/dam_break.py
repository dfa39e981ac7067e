"""Dam break: a 0.6 m water cube collapses along a 1.6 m tank (the canonical benchmark scene)."""

from warp_pcisph import Scene


def make_scene() -> Scene:
    """Tank [0,1.6]x[0,0.67]x[0,0.6] m, water [0,0.6]^3 m against the x = 0 wall.

    The default spacing 0.03 m (8,000 particles) runs in about a minute on 2 cores;
    ``--spacing 0.02`` is the benchmark resolution (27,000 particles), as in the
    SPlisHSPlasH reference scene.
    """
    scene = Scene(name="dam_break", spacing=0.03, duration=2.0, fps=30.0)
    scene.set_tank((0.0, 0.0, 0.0), (1.6, 0.67, 0.6))
    scene.add_fluid_block((0.0, 0.0, 0.0), (0.6, 0.6, 0.6))
    return scene
