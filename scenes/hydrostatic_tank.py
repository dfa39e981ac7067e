"""Hydrostatic tank: a 0.3 m deep pool at rest, which must stay at rest."""

from warp_pcisph import Scene, SettleConfig


def make_scene() -> Scene:
    """Tank [0,0.4]x[0,0.5]x[0,0.4] m filled to 0.3 m; nothing should move.

    The fluid is settled before t = 0 (``scene.settle``, docs/validation.md "Physics (issue 10)"):
    the lattice is jittered by 0.1 spacing and relaxed for 6 s with 3 % of the velocity removed
    per step, into the solver's own equilibrium. Started on the cubic lattice instead
    (``scene.settle.duration = 0``), the column first sags into the compression that holds it
    (0.1 m/s) and then the lattice creeps (median 2.5-3.3 mm/s at 2 s at the default spacing).
    """
    scene = Scene(name="hydrostatic_tank", spacing=0.025, duration=1.0, fps=30.0)
    scene.set_tank((0.0, 0.0, 0.0), (0.4, 0.5, 0.4))
    scene.add_fluid_block((0.0, 0.0, 0.0), (0.4, 0.3, 0.4))
    scene.settle = SettleConfig(duration=6.0, mode="free", damping=0.03, jitter=0.1)
    return scene
