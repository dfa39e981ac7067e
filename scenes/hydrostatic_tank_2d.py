"""Hydrostatic tank 2D: a 0.3 m deep pool at rest in a 2D tank, which must stay at rest."""

from warp_pcisph import Scene


def make_scene() -> Scene:
    """2D tank [0,0.4]x[0,0.5] m filled to 0.3 m (1,200 particles at the default spacing); nothing should move."""
    scene = Scene(name="hydrostatic_tank_2d", dim=2, spacing=0.01, duration=1.0, fps=30.0)
    scene.set_tank((0.0, 0.0), (0.4, 0.5))
    scene.add_fluid_block((0.0, 0.0), (0.4, 0.3))
    return scene
