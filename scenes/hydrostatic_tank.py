"""Hydrostatic tank: a 0.3 m deep pool at rest, which must stay at rest."""

from warp_pcisph import Scene


def make_scene() -> Scene:
    """Tank [0,0.4]x[0,0.5]x[0,0.4] m filled to 0.3 m; nothing should move."""
    scene = Scene(name="hydrostatic_tank", spacing=0.025, duration=1.0, fps=30.0)
    scene.set_tank((0.0, 0.0, 0.0), (0.4, 0.5, 0.4))
    scene.add_fluid_block((0.0, 0.0, 0.0), (0.4, 0.3, 0.4))
    return scene
