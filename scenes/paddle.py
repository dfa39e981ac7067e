"""Paddle: a piston paddle oscillating at one end of a long tank makes waves (a moving obstacle)."""

from warp_pcisph import Scene
from warp_pcisph.motion import Oscillation


def make_scene() -> Scene:
    """Tank [0,1.5]x[0,0.45]x[0,0.2] m, water 0.2 m deep in front of a 0.04 m thick paddle at x = 0.08-0.12 m.

    The paddle spans the tank's width and stands on its floor; it moves along x by
    0.05 m sin(2π t / 0.8 s), its amplitude ramped up over the first 0.4 s
    (:class:`~warp_pcisph.motion.Oscillation`), a piston wavemaker: at most 0.39 m/s. The default
    spacing 0.025 m gives 3,520 fluid particles; 4 s of waves.
    """
    scene = Scene(name="paddle", spacing=0.025, duration=4.0, fps=30.0)
    scene.set_tank((0.0, 0.0, 0.0), (1.5, 0.45, 0.2))
    scene.add_fluid_block((0.12, 0.0, 0.0), (1.5, 0.2, 0.2))
    scene.add_obstacle_box((0.08, 0.0, 0.0), (0.12, 0.4, 0.2),
                           motion=Oscillation(amplitude=(0.05, 0.0, 0.0), period=0.8, ramp=0.4))
    return scene
