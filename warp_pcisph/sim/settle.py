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

import numpy as np
import warp as wp

from ..errors import InputError
from ..util import inputs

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
    jitter: float = 0.0
    """Before settling, displace every fluid particle by a uniform random offset of up to this
    fraction of the spacing along each axis (2D: x and y) [1], so that a ``"free"`` settling
    leaves the cubic lattice (a symmetric arrangement that steepest descent cannot leave) for a
    relaxed, disordered one. Deterministic (``seed``)."""
    seed: int = 0
    """Seed of the jitter's random generator."""
    tail: float = 0.05
    """With a fixed ``time.dt``: the last ``tail`` seconds of settling run at that step, with the
    velocity damped at the rate 15 / ``tail`` [1/s], so that the settled state is the equilibrium of
    the run's own step (the cold-started solver's rest state depends a little on the step:
    settled at the adaptive step only, the tank started at 19 mm/s at Δt = 1e-5 s) [s]."""

    def validate(self) -> None:
        """Raise :class:`InputError` naming the first bad field (prefixed ``settle.``)."""
        d = inputs.finite("settle.duration", self.duration)
        if d < 0.0:
            raise InputError(f"settle.duration: must be >= 0 [s], got {self.duration!r}")
        inputs.choice("settle.mode", self.mode, SETTLE_MODES)
        k = inputs.finite("settle.damping", self.damping)
        if not 0.0 < k <= 1.0:
            raise InputError(f"settle.damping: must be in (0, 1], got {self.damping!r}")
        j = inputs.finite("settle.jitter", self.jitter)
        if not 0.0 <= j <= 0.25:
            raise InputError(f"settle.jitter: must be in [0, 0.25] (a fraction of the spacing), got {self.jitter!r}")
        inputs.integer("settle.seed", self.seed, minimum=0)
        t = inputs.finite("settle.tail", self.tail)
        if t < 0.0:
            raise InputError(f"settle.tail: must be >= 0 [s], got {self.tail!r}")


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


def _jitter(sim, cfg: SettleConfig) -> None:
    """x += U(-jitter s, jitter s) per axis (not z in 2D), drawn in particle-id order."""
    m, state = sim.model, sim.state
    rng = np.random.default_rng(cfg.seed)
    n = state.particle_count  # the arrays may hold spare capacity for emitters beyond the first n rows
    d = rng.uniform(-cfg.jitter * m.spacing, cfg.jitter * m.spacing, (state.next_id, 3))
    if m.dim == 2:
        d[:, 2] = 0.0
    x = state.x.numpy()
    x[:n] += d[state.ids.numpy()[:n]].astype(np.float32)
    state.x.assign(x)
    state.version += 1


def settle(sim) -> int:
    """Run ``sim.scene.settle`` on a freshly built :class:`~warp_pcisph.sim.simulation.Simulation`; returns the steps
    taken.

    Steps use the adaptive rule, but with a fixed ``time.dt`` the last ``tail`` seconds use that
    step (:class:`SettleConfig`). They are not counted in the run's statistics; the clock stays at 0. A settling step
    that goes wrong (NaN, compression above 50 %, an escaped particle) ends it with the run's
    :class:`~warp_pcisph.errors.SimulationDiverged`, its time negative (seconds before t = 0).
    """
    cfg = sim.scene.settle
    if cfg.duration <= 0.0:
        return 0
    solver, state = sim.solver, sim.state
    if cfg.jitter > 0.0:
        _jitter(sim, cfg)
    vertical = 1 if cfg.mode == "vertical" else 0
    up = wp.vec3(*sim.model.up)
    x_hold = wp.zeros_like(state.x)
    fixed = sim.scene.time.dt
    tail = min(cfg.tail, cfg.duration) if fixed is not None and cfg.tail > 0.0 else 0.0
    t, steps = 0.0, 0
    while t < cfg.duration * (1.0 - 1e-9):
        in_tail = t >= (cfg.duration - tail) * (1.0 - 1e-9) and tail > 0.0
        left = cfg.duration - t
        dt = (min(float(fixed), left) if in_tail
              else min(min(sim.dt_bounds().values()), left - tail if tail > 0.0 else left))
        if not (dt > 0.0 and math.isfinite(dt)):
            break
        keep = math.exp(-15.0 * dt / tail) if in_tail else 1.0 - cfg.damping
        if vertical:
            wp.copy(x_hold, state.x)
        stats = sim.advance(dt, None, reorder=False, retries=0 if in_tail else sim.scene.time.retries)
        sim.launcher.launch(damp_settling, state.particle_count, [x_hold, up, vertical, keep, state.x, state.v])
        sim.check_step(stats, t - cfg.duration)  # a settling step's time is before t = 0
        sim.max_speed, sim.fluid_height = stats.max_speed * keep, stats.fluid_height
        t += stats.dt
        steps += 1
    state.v.zero_()
    state.version += 1  # the held positions moved after the step's tally: new lists and density
    solver.prepare(state)
    sim.max_speed, sim.fluid_height, _, _ = solver.tally(state)
    return steps
