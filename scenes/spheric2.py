"""SPHERIC Test 2: a 0.55 m water column breaks against a box (Kleefsman et al. 2005).

Kleefsman, Fekken, Veldman, Iwanowski, Buchner (2005), "A Volume-of-Fluid based simulation
method for wave impact problems", J. Comput. Phys. 206:363-393; the MARIN experiment that
SPHERIC distributes as its validation Test 2. ``warp-pcisph validate spheric2`` compares this
geometry with the measured water heights and box pressures
(``warp_pcisph/data/kleefsman_2005.csv``).
"""

from warp_pcisph import Scene


def make_scene() -> Scene:
    """Tank [0,3.22]x[0,1]x[0,1] m; water [1.992,3.22]x[0,0.55]x[0,1] m against the x = 3.22 wall;
    a 0.161 x 0.161 x 0.403 m box on the floor at x = 0.6635-0.8245, z = 0.2985-0.7015.

    x runs from the wall behind the box to the wall behind the water, y up. The default
    spacing 0.025 m (43,000 water particles) runs the 2 s in a few minutes on 2 cores and
    divides the column's height and depth exactly (a block holds floor(L / s) particles
    per axis: at 0.04 m the column would be 0.52 m high, at 0.02 m 0.54 m). The validation
    runs this scene at 0.02 m (``--quick``: 0.05 m) with a frame every 5 ms.
    """
    scene = Scene(name="spheric2", spacing=0.025, duration=2.0, fps=50.0)
    scene.set_tank((0.0, 0.0, 0.0), (3.22, 1.0, 1.0))
    scene.add_fluid_block((1.992, 0.0, 0.0), (3.22, 0.55, 1.0))
    scene.add_obstacle_box((0.6635, 0.0, 0.2985), (0.8245, 0.161, 0.7015))
    return scene
