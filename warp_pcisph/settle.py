"""Settling: a damped run before t = 0 that brings the fluid into the solver's own equilibrium.

A fluid block is sampled on a lattice at exactly ρ0, but PCISPH started from p = 0 each step
(the paper) holds a column at rest only with a compression of about ``time.pressure_factor``²
η at its bottom (docs/validation.md, "Step independence"): a cold-started run therefore first
sags into that compression and rings (about 0.1 m/s in the built-in tank at any step). Settling
runs the solver for ``Scene.settle.duration`` seconds at the adaptive step before the clock
starts, removing ``damping`` of the velocity after every step (dynamic relaxation; Otter et al.
1966, used for SPH initial conditions e.g. by Colagrossi et al. 2012), then zeroes the velocity
and starts the run at t = 0 from the settled positions.

``mode = "vertical"``: only the motion along gravity is kept during settling (the horizontal
position of every particle is held), so a dam-break column is compressed by its own weight but
cannot start to flow; ``"free"``: particles move in every direction (a tank whose fluid touches
walls on every side may rearrange too).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import warp as wp

from . import inputs
from .errors import InputError

SETTLE_MODES = ("vertical", "free")


@dataclass
class SettleConfig:
    """Settling before t = 0 (``Scene.settle``)."""

    duration: float = 0.0
    """Settling time [s] before the clock starts (0: none, the fluid starts on its lattice at ρ0)."""
    mode: str = "vertical"
    """``"vertical"``: hold every particle's horizontal position (a dam-break column does not
    flow); ``"free"``: move in every direction."""
    damping: float = 1.0
    """Fraction of the velocity removed after each settling step [1] (1: the velocity is reset,
    a steepest descent towards the equilibrium)."""

    def validate(self) -> None:
        """Raise :class:`InputError` naming the first bad field (prefixed ``settle.``)."""
        d = inputs.finite("settle.duration", self.duration)
        if d < 0.0:
            raise InputError(f"settle.duration: must be >= 0 [s], got {self.duration!r}")
        inputs.choice("settle.mode", self.mode, SETTLE_MODES)
        k = inputs.finite("settle.damping", self.damping)
        if not 0.0 < k <= 1.0:
            raise InputError(f"settle.damping: must be in (0, 1], got {self.damping!r}")


@wp.kernel
def damp_settling(offset: int, chunk: int, x_hold: wp.array(dtype=wp.vec3), up: wp.vec3, vertical: int, keep: float,
                  # outputs
                  x: wp.array(dtype=wp.vec3), v: wp.array(dtype=wp.vec3)):
    """v *= keep; with ``vertical`` != 0 also x = x_hold + up (up · (x - x_hold)) and v along ``up`` only."""
    i = wp.tid() + offset
    vi = v[i] * keep
    if vertical != 0:
        xh = x_hold[i]
        x[i] = xh + up * wp.dot(x[i] - xh, up)
        vi = up * wp.dot(vi, up)
    v[i] = vi


def settle(sim) -> int:
    """Run ``sim.scene.settle`` on a freshly built :class:`~warp_pcisph.simulation.Simulation`; returns the steps taken.

    Steps use the adaptive rule (a fixed ``time.dt`` applies to the run, not to settling) and
    are not counted in the run's statistics; the clock stays at 0. A settling step that goes
    wrong (NaN, compression above 50 %, an escaped particle) ends it with the run's
    :class:`~warp_pcisph.errors.SimulationDiverged`.
    """
    cfg = sim.scene.settle
    if cfg.duration <= 0.0:
        return 0
    solver, state = sim.solver, sim.state
    vertical = 1 if cfg.mode == "vertical" else 0
    x_hold = wp.zeros_like(state.x)
    t, steps = 0.0, 0
    while t < cfg.duration * (1.0 - 1e-9):
        dt = min(min(sim._dt_bounds().values()), cfg.duration - t)
        if not (dt > 0.0 and math.isfinite(dt)):
            break
        if vertical:
            wp.copy(x_hold, state.x)
        stats = solver.step(state, dt, reorder=False, retries=sim.scene.time.retries)
        sim.launcher.launch(damp_settling, state.particle_count, [x_hold, solver._up, vertical, 1.0 - cfg.damping, state.x, state.v])
        sim._check_divergence(stats, -t)
        sim._max_speed, sim._fluid_height = stats.max_speed * (1.0 - cfg.damping), stats.fluid_height
        t += stats.dt
        steps += 1
    state.v.zero_()
    state.version += 1  # the held positions moved after the step's tally: new lists and density
    solver.prepare(state)
    sim._max_speed, sim._fluid_height, _, _ = solver.tally(state)
    return steps
