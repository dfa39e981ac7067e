"""Mesh obstacle: the dam break runs up a wedge read from an OBJ file (a triangle-mesh obstacle)."""

from pathlib import Path

import warp_pcisph
from warp_pcisph import Scene

WEDGE = Path(warp_pcisph.__file__).resolve().parent / "data" / "wedge.obj"


def make_scene() -> Scene:
    """The dam break tank with a ramp 0.3 m long rising to 0.2 m, 0.3 m wide, at x = 0.9-1.2 m.

    The mesh is ``warp_pcisph/data/wedge.obj`` (``mesh_shapes.wedge_mesh(0.9, 1.2, 0.2, 0.15, 0.45)``):
    the surge runs up the slope and is thrown over the vertical back face.
    """
    scene = Scene(name="mesh_obstacle", spacing=0.04, duration=2.0, fps=30.0)
    scene.set_tank((0.0, 0.0, 0.0), (1.6, 0.67, 0.6))
    scene.add_fluid_block((0.0, 0.0, 0.0), (0.6, 0.6, 0.6))
    scene.add_obstacle_mesh(WEDGE, name="wedge")
    return scene
