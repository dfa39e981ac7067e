"""Obstacle: a dam break that hits a box standing in the middle of the tank."""

from warp_pcisph import Scene


def make_scene() -> Scene:
    """The dam break tank with a 0.12 x 0.24 x 0.2 m box on the floor 0.9 m downstream."""
    scene = Scene(name="obstacle", spacing=0.04, duration=2.0, fps=30.0)
    scene.set_tank((0.0, 0.0, 0.0), (1.6, 0.67, 0.6))
    scene.add_fluid_block((0.0, 0.0, 0.0), (0.6, 0.6, 0.6))
    scene.add_obstacle_box((0.9, 0.0, 0.2), (1.02, 0.24, 0.4))
    return scene
