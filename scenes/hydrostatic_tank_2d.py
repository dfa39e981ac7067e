"""Hydrostatic tank 2D: a 0.3 m deep pool at rest in a 2D tank, which must stay at rest."""

from warp_pcisph import Scene, SettleConfig


def make_scene() -> Scene:
    """2D tank [0,0.4]x[0,0.5] m filled to 0.3 m (1,200 particles at the default spacing); nothing should move.

    Settled before t = 0 as the 3D ``hydrostatic_tank`` is (jitter 0.1 spacing, 6 s, 3 % of the
    velocity removed per step). Measured at s = 0.01 m, 2 s (``tools/tank_study.py rest --scene
    hydrostatic_tank_2d``): median 0.48 mm/s, max 2.2 mm/s, single-frame pressure L2 5.8 %;
    from the cubic lattice (``scene.settle.duration = 0``): 3.3 mm/s, 9.8 mm/s, 6.5 %.
    """
    scene = Scene(name="hydrostatic_tank_2d", dim=2, spacing=0.01, duration=1.0, fps=30.0)
    scene.set_tank((0.0, 0.0), (0.4, 0.5))
    scene.add_fluid_block((0.0, 0.0), (0.4, 0.3))
    scene.settle = SettleConfig(duration=6.0, mode="free", damping=0.03, jitter=0.1)
    return scene
