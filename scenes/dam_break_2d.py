"""Dam break 2D: a 0.6 m x 0.6 m water column collapses along a 1.6 m tank (the canonical scene in 2D)."""

from warp_pcisph import Scene


def make_scene() -> Scene:
    """2D tank [0,1.6]x[0,0.67] m, water [0,0.6]^2 m against the x = 0 wall.

    The default spacing 0.006 m (10,000 particles, a/s = 100) runs 2 s in a few minutes
    on 2 cores.
    """
    scene = Scene(name="dam_break_2d", dim=2, spacing=0.006, duration=2.0, fps=30.0)
    scene.set_tank((0.0, 0.0), (1.6, 0.67))
    scene.add_fluid_block((0.0, 0.0), (0.6, 0.6))
    return scene
