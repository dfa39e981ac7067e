"""Settling before t = 0 (``Scene.settle``): the fluid starts in the cold-started PCISPH's own equilibrium.

Numbers from ``tools/tank_study.py`` and docs/theory.md ("Settling and the fluid at rest").
"""

from __future__ import annotations

import numpy as np
import pytest
from test_physics import start_speed

import warp_pcisph as wps
from warp_pcisph import InputError, Simulation


def _tank(spacing=0.05, settle=0.3, **kw):
    """The built-in tank with vertical settling for ``settle`` seconds (its own free settling replaced)."""
    sc = wps.load_scene("hydrostatic_tank")
    sc.spacing = spacing
    sc.settle = wps.SettleConfig(duration=settle)
    for k, v in kw.items():
        setattr(sc.settle, k, v)
    return sc


@pytest.mark.parametrize("field, value, fragment", [
    ("duration", -0.1, "settle.duration: must be >= 0"),
    ("duration", "1", "settle.duration: expected a number"),
    ("mode", "sideways", "settle.mode"),
    ("damping", 0.0, "settle.damping: must be in (0, 1]"),
    ("damping", 1.5, "settle.damping: must be in (0, 1]"),
    ("jitter", 0.5, "settle.jitter: must be in [0, 0.25]"),
    ("seed", -1, "settle.seed"),
    ("tail", -0.01, "settle.tail: must be >= 0"),
])
def test_bad_settle_fields_name_themselves(field, value, fragment):
    sc = _tank()
    setattr(sc.settle, field, value)
    with pytest.raises(InputError, match=fragment.replace("(", r"\(").replace(")", r"\)").replace("[", r"\[")):
        sc.validate()


def test_vertical_settling_compresses_the_column_to_the_solvers_equilibrium(device):
    """After 0.3 s of vertical settling: the clock is at 0, nothing moves, no step is counted, every
    particle keeps its horizontal position, and the inner layers are compressed as the capped,
    cold-started solver needs to hold them: p ≈ k δ_within ρ0 e with δ_within = |g| H / (k η f²)
    gives e(y) = f² η (H − y) / H (f = ``time.pressure_factor`` = 0.7). Measured at s = 0.05 m, layer
    by layer from the floor: 0.424, 0.355, 0.329, 0.191, 0.182 % against 0.449, 0.368, 0.286, 0.204,
    0.123 % (the layers pair up, the top layer is the free surface). The relation needs one f, so the
    step is the depth rule's (``pcisph.step_rule = "depth"``): the default rule moves f between 0.7 and
    0.85 while settling (its bottom layer measured 0.586 %, f ≈ 0.80)."""
    sc = _tank()
    sc.pcisph.step_rule = "depth"
    sim = sc.build(threads=1)
    assert sim.settle_steps > 50 and sim.time == 0.0 and sim.summary().steps == 0
    assert np.abs(sim.velocities()).max() == 0.0
    x0, x, rho = sim.model.initial_positions, sim.positions(), sim.density()
    assert np.array_equal(x[:, [0, 2]], x0[:, [0, 2]])
    s, depth, f, eta = sim.model.spacing, 0.3, sc.time.pressure_factor, sc.pcisph.eta
    inner = np.minimum.reduce([x0[:, 0], 0.4 - x0[:, 0], x0[:, 2], 0.4 - x0[:, 2]]) > 2 * s
    for y in np.unique(np.round(x0[:, 1], 4))[:-1]:
        layer = inner & (np.abs(x0[:, 1] - y) < 1e-4)
        e = rho[layer].mean() / 1000.0 - 1.0
        assert e == pytest.approx(f * f * eta * (depth - y) / depth, abs=0.0007), y
    # without settling the same tank starts on its lattice at rho0
    assert _tank(settle=0.0).build(threads=1).density().max() <= 1000.0 * (1 + 1e-4)


@pytest.fixture(scope="module")
def settled_start_speeds():
    """Largest speed [m/s] over the first 0.02 s of the tank at s = 0.05 m, per fixed step: settled as the
    scene does (free, jittered, 6 s), vertically for 0.3 s, and not at all."""
    out = {}
    for label in ("scene", "vertical", "cold"):
        for dt in (1e-5, 1e-4, 1e-3, None):
            sc = wps.load_scene("hydrostatic_tank")
            if label != "scene":
                sc.settle = wps.SettleConfig(duration=0.3 if label == "vertical" else 0.0)
            out[label, dt] = start_speed(sc, dt)
    return out


STEPS = (1e-5, 1e-4, 1e-3, None)


@pytest.mark.slow
def test_settled_tank_start_does_not_depend_on_the_step(settled_start_speeds):
    """The step-independence target, met by the scene's settling: measured dt = 1e-5 / 1e-4 /
    1e-3 s / adaptive: 7.82 / 6.90 / 6.73 / 6.67 mm/s (cold start 149 / 148 / 135 / 108 mm/s). The
    last 0.05 s of settling run at the fixed step (``settle.tail``); without that tail the state
    settled at the adaptive step started at 18.9 / 18.1 / 14.4 / 4.7 mm/s (4 s of settling)."""
    speeds = [settled_start_speeds["scene", dt] for dt in STEPS]
    assert max(speeds) < 0.010, speeds


def test_vertical_settling_removes_most_of_the_start_up_sag(settled_start_speeds):
    """Measured, dt = 1e-5 / 1e-4 / 1e-3 s / adaptive: vertically settled 38.5 / 38.1 / 34.7 / 29.5 mm/s,
    cold start 149 / 148 / 135 / 108 mm/s. What is left is at the fluid's top edges along the walls,
    which vertical settling holds in place: they move outwards and down (about 0.18 g)."""
    settled = [settled_start_speeds["vertical", dt] for dt in STEPS]
    cold = [settled_start_speeds["cold", dt] for dt in STEPS]
    assert max(settled) < 0.045, settled
    assert max(settled) / min(settled) < 1.5, settled
    assert all(s < 0.35 * c for s, c in zip(settled, cold)), (settled, cold)


def test_resume_does_not_settle_again(tmp_path):
    first = _tank(settle=0.2).build(threads=1)
    first.scene.duration = 0.1
    first.run(duration=0.05)
    first.save_checkpoint(tmp_path / "t.checkpoint")
    x, t = first.positions(), first.time
    first.close()
    resumed = Simulation.resume(tmp_path / "t.checkpoint")
    assert resumed.settle_steps == 0
    assert np.array_equal(resumed.positions(), x) and resumed.time == t > 0.0
    resumed.close()


def test_jittered_settling_with_emitter_capacity(device):
    """Arrays sized for an emitter hold spare rows: settling jitters only the particles present."""
    sc = wps.Scene(name="settle_emit", spacing=0.05, duration=0.2, fps=10.0)
    sc.set_tank((0, 0, 0), (0.5, 0.6, 0.5))
    sc.add_fluid_block((0, 0, 0), (0.5, 0.2, 0.5))
    sc.add_emitter((0.25, 0.45, 0.25), (0, -1, 0), 0.1, 0.5, start=0.05)
    sc.settle.duration, sc.settle.mode, sc.settle.jitter = 0.05, "free", 0.1
    sim = sc.build(device=device, threads=1)
    n0 = sim.particle_count
    assert sim.model.capacity > n0 and sim.settle_steps > 0
    x = sim.positions()
    # jitter 0.1 s plus the settling
    assert np.all(np.isfinite(x)) and np.abs(x - sim.model.initial_positions).max() < 0.3 * 0.05
    summary = sim.run()
    assert sim.particle_count > n0 and summary.max_escaped == 0 and summary.emitted == sim.particle_count - n0
