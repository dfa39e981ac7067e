"""Drop: a water drop of 5 mm radius falls 4 mm onto a plate and spreads, with surface tension, 0.1 s."""

from warp_pcisph import Scene
from warp_pcisph.mesh_shapes import sphere_mesh


def make_scene() -> Scene:
    """A sphere of water (radius 5 mm, spacing 0.5 mm: R/s = 10, about 4,200 particles) released at rest with
    its lowest point 4 mm above the floor of a 3 x 2 x 3 cm box, which is the plate; water's surface tension
    σ = 0.0728 N/m (``surface_tension.model = "akinci2013"``). It reaches the plate at about 0.28 m/s after
    29 ms and spreads into a puddle that surface tension holds together. The capillary step bound
    sqrt(ρ0 s³ / (2π σ)) is 5.2e-4 s; the pressure bound (2.2e-4 s) sets the steps.
    """
    scene = Scene(name="drop", spacing=0.0005, duration=0.1, fps=100.0)
    scene.set_tank((-0.015, 0.0, -0.015), (0.015, 0.02, 0.015))
    scene.add_fluid_mesh(sphere_mesh((0.0, 0.009, 0.0), 0.005, rings=24), name="drop")
    scene.surface_tension.model = "akinci2013"
    return scene
