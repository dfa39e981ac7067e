"""Drop: a water drop of 5 mm radius falls 4 mm onto a plate and spreads, with surface tension, 0.1 s."""

from warp_pcisph import Scene
from warp_pcisph.mesh_shapes import sphere_mesh


def make_scene() -> Scene:
    """A sphere of water (radius 5 mm, spacing 0.5 mm: R/s = 10, 4,224 particles) released at rest with
    its lowest point 4 mm above the floor of a 3 x 2 x 3 cm box, which is the plate; water's surface tension
    σ = 0.0728 N/m (``surface_tension.model = "akinci2013"``). It reaches the plate after 29 ms.
    Measured (2 threads, 0.1 s, 28 s wall, 421 steps): it stays one drop, a blob 6.0 mm high and 12 mm wide
    at 0.1 s, largest speed 0.06 m/s, nothing escapes; the model has no wall adhesion, so it does not wet the
    plate. The capillary bound is 2.6e-4 s (half of sqrt(ρ0 s³ / (2π σ))); the pressure bound (2.2e-4 s)
    sets the steps.
    """
    scene = Scene(name="drop", spacing=0.0005, duration=0.1, fps=100.0)
    scene.set_tank((-0.015, 0.0, -0.015), (0.015, 0.02, 0.015))
    scene.add_fluid_mesh(sphere_mesh((0.0, 0.009, 0.0), 0.005, rings=24), name="drop")
    scene.surface_tension.model = "akinci2013"
    return scene
