"""What the SPH solvers share: scratch arrays, the neighbour search, integration, tallies.

A solver is built as ``SolverX(model, launcher, SolverX.Config(...))``; each solver class
owns its ``Config`` dataclass (with ``validate()``) and registers in
:data:`warp_pcisph.solvers.METHODS`.
"""

from __future__ import annotations

import math

import numpy as np
import warp as wp

from ..moving_boundary import MovingBoundary
from ..neighbors import NeighborSearch
from ..parallel import Launcher
from ..stats import StepStats
from . import kernels as K


class SolverBase:
    """Shared machinery. Subclasses implement :meth:`_pressure_solve`.

    ``step(state, dt)`` advances ``state`` in place by ``dt`` seconds, in the order of
    SPlisHSPlasH's time step: neighbour lists (once), density, non-pressure forces, the
    method's pressure solve, integration.
    """

    name = "base"

    def __init__(self, model, launcher: Launcher):
        self.model = model
        self.launcher = launcher
        d = model.device
        n = model.capacity
        self.neighbors = NeighborSearch(model, launcher)
        self.moving = MovingBoundary(model) if model.moving_bodies else None
        """Places the moving obstacles' boundary particles every step (``None`` in a static scene)."""
        if self.moving is not None:
            self.neighbors.lists.boundary_x_pred = self.moving.boundary_x_pred
            self.neighbors.moving = (self.moving.first, self.moving.count)
        self._moving_first = model.moving_first if self.moving is not None else -1
        self._boundary_v = self.moving.boundary_v if self.moving is not None else wp.zeros(1, dtype=wp.vec3, device=d)
        self.a_nonp = wp.zeros(n, dtype=wp.vec3, device=d)
        self.a_p = wp.zeros(n, dtype=wp.vec3, device=d)
        self.x_pred = wp.zeros(n, dtype=wp.vec3, device=d)
        self.rho_pred = wp.zeros(n, dtype=wp.float32, device=d)
        self.p_field = wp.zeros(n, dtype=wp.float32, device=d)
        """The pressure field of the last :meth:`pressure_field` (frames only; never read by a step)."""
        self.delta_scale = wp.ones(n, dtype=wp.float32, device=d)
        """PCISPH's δ_i / δ per particle for the step's positions (all 1 unless ``diag_factor`` > 0)."""
        self.diag_factor = 0.0
        self.err_partial = launcher.reduction_array(2)
        self.tally_partial = launcher.reduction_array(K.TALLY_COLUMNS)
        init = np.zeros(self.tally_partial.shape, dtype=np.float32)
        init[:, K.TALLY_TOP] = init[:, K.TALLY_NEG_BOTTOM] = -np.finfo(np.float32).max
        self._tally_init = wp.array(init, dtype=wp.float32, device=d)
        g = np.asarray(model.gravity, dtype=np.float64)
        self.gravity_norm = float(np.linalg.norm(g))
        self._up = wp.vec3(*(-g / self.gravity_norm)) if self.gravity_norm > 0 else wp.vec3(0.0, 1.0, 0.0)
        hydrostatic = model.boundary_pressure == "hydrostatic"
        self.wall_gravity = model.gravity_wp if hydrostatic else wp.vec3(0.0, 0.0, 0.0)
        self.rest_density_force = 0
        self.alpha_ch = 0.0
        self.fluid_height = 0.0
        self.bound_factor = 1.0
        """``time.pressure_factor``, set by the simulation: the adaptive step is this times :meth:`max_dt`."""
        self._lo = wp.vec3(*model.escape_lo)
        self._hi = wp.vec3(*model.escape_hi)

    def _set_sound_speed(self, c: float) -> None:
        """The speed of sound c [m/s] of the artificial viscosity: α c h (``Scene.artificial_viscosity``)."""
        self.sound_speed = float(c)
        self.alpha_ch = self.model.artificial_viscosity * self.sound_speed * self.model.h

    def effective_viscosity(self) -> float:
        """ν plus the artificial viscosity's equivalent α c h / 10 (Monaghan 2005, 3D) [m²/s], for the viscous step bound."""
        return self.model.viscosity + 0.1 * self.alpha_ch

    # -- pieces --------------------------------------------------------------------------
    def prepare(self, state, reorder: bool = False) -> None:
        """Optionally re-sort by cell, then make neighbour lists and density current for ``state.x``."""
        if reorder:
            self.neighbors.reorder(state)
        if self.neighbors.update(state):
            self._after_density(state)

    def pressure_field(self, state) -> wp.array:
        """The pressure field at the particles [Pa] (:func:`~warp_pcisph.solvers.kernels.pressure_field`:
        a moving-least-squares fit of ``state.p`` over each particle's neighbours), for frames.

        A particle's own pressure is the multiplier that holds its arrangement: in a settled,
        slightly disordered tank it follows each particle's compression, a static pattern with
        6 % scatter that a time average does not remove (docs/validation.md, "Pressure field").
        Makes the lists current first; returns :attr:`p_field` (storage order).
        """
        self.prepare(state)
        self.launcher.launch(K.pressure_field, state.particle_count,
                             [state.x, state.p, self.neighbors.lists, self.model.h, int(self.model.dim == 2), self.p_field])
        return self.p_field

    def _after_density(self, state) -> None:
        """Hook run once the density of new positions is known."""

    def _nonpressure(self, state, dt: float) -> None:
        m = self.model
        self.launcher.launch(
            K.compute_nonpressure_accel,
            state.particle_count,
            [state.x, state.v, state.rho, self.neighbors.lists, m.gravity_wp, m.viscosity, self.alpha_ch, m.mass, m.rest_density, m.h, dt,
             self.diag_factor, m.wall_gain, self._moving_first, self._boundary_v, self.a_nonp, self.x_pred, self.delta_scale],
        )

    def _pressure_accel(self, state, rho, p, dt: float) -> None:
        m = self.model
        self.launcher.launch(
            K.compute_pressure_accel,
            state.particle_count,
            [state.x, state.v, rho, p, self.a_nonp, self.neighbors.lists, m.mass, m.rest_density, self.rest_density_force,
             m.wall_gain, self.wall_gravity, dt, self.a_p, self.x_pred],
        )

    def _read_errors(self, n: int) -> tuple[float, float]:
        """(max, mean) compression of the last solve over ``n`` particles."""
        e = self.err_partial.numpy()
        return float(e[:, K.ERR_MAX].max()), float(e[:, K.ERR_SUM].sum()) / max(n, 1)

    def _integrate(self, state, dt: float) -> tuple[float, float, int, int]:
        m = self.model
        wp.copy(self.tally_partial, self._tally_init)
        self.launcher.launch(
            K.integrate,
            state.particle_count,
            [self.a_nonp, self.a_p, dt, self._lo, self._hi, self._up, m.obstacle_core_lo, m.obstacle_core_hi, m.mesh_tally, m.moving_tally,
             m.sink_lo, m.sink_hi, state.x, state.v, self.neighbors.keep, self.tally_partial],
        )
        state.version += 1
        return self._read_tally()

    def tally(self, state) -> tuple[float, float, int, int]:
        """(max speed [m/s], fluid height [m], escaped, non-finite) of ``state`` without stepping."""
        m = self.model
        wp.copy(self.tally_partial, self._tally_init)
        self.launcher.launch(
            K.tally_state,
            state.particle_count,
            [state.x, state.v, self._lo, self._hi, self._up, m.obstacle_core_lo, m.obstacle_core_hi, m.mesh_tally, m.moving_tally,
             m.sink_lo, m.sink_hi, self.neighbors.keep, self.tally_partial],
        )
        return self._read_tally()[:4]

    def _read_tally(self) -> tuple[float, float, int, int, int]:
        """(max speed, fluid height, escaped, non-finite, in a sink) of the last tally: the step's one host read."""
        t = self.tally_partial.numpy()
        height = max(0.0, float(t[:, K.TALLY_TOP].max()) + float(t[:, K.TALLY_NEG_BOTTOM].max()))
        self.fluid_height = height
        return (float(t[:, K.TALLY_VMAX].max()), height, int(round(t[:, K.TALLY_ESCAPED].sum())), int(round(t[:, K.TALLY_NONFINITE].sum())),
                int(round(t[:, K.TALLY_REMOVED].sum())))

    # -- the step ------------------------------------------------------------------------
    def step(self, state, dt: float, reorder: bool = False, retries: int = 0, clock=None) -> StepStats:
        """Advance ``state`` in place by ``dt`` [s], or by less: see ``retries``.

        Args:
            retries: when the pressure solve does not converge, halve the step and solve again,
                up to this many times. Nothing has moved before integration, so a retry reuses
                the step's neighbour lists. The returned ``dt`` is the step actually taken.
            clock: ``clock(dt, halvings) -> t_end`` [s], the time the step ends at; moving
                obstacles are placed for it. ``None``: they hold still where they are (settling
                before t = 0, :func:`~warp_pcisph.settle.settle`, steps without a clock).
        """
        if not (dt > 0 and math.isfinite(dt)):
            raise ValueError(f"dt: must be > 0 and finite, got {dt!r}")
        self.prepare(state, reorder=reorder)
        total = 0
        halved = 0
        while True:
            if self.moving is not None:
                self.moving.predict(clock(dt, halved) if clock is not None else self.moving.time, dt)
            self._nonpressure(state, dt)
            iterations, converged, err_max, err_mean = self._pressure_solve(state, dt)
            total += iterations
            if converged or halved >= retries:
                break
            dt *= 0.5
            halved += 1
        vmax, height, escaped, nonfinite, removed = self._integrate(state, dt)
        if self.moving is not None:
            self.moving.commit()
        if removed:  # particles in a sink: the survivors move together (in order), the count drops
            self.neighbors.compact(state, removed)
        return StepStats(dt, total, converged, err_max, err_mean, vmax, height, escaped, nonfinite, halved, removed)

    def place_moving(self, t: float) -> None:
        """Put moving obstacles where they are at time ``t`` [s] (a resumed run); nothing in a static scene."""
        if self.moving is not None:
            self.moving.place(t)

    def _pressure_solve(self, state, dt: float) -> tuple[int, bool, float, float]:  # pragma: no cover - abstract
        raise NotImplementedError

    def signal_speed(self, max_speed: float) -> float:
        """Speed the CFL rule divides by [m/s]."""
        return max_speed

    def checkpoint_arrays(self) -> dict[str, wp.array]:
        """The solver's arrays that carry over from one step to the next (a checkpoint saves and
        restores them, in storage order). None by default: scratch arrays are rewritten every step.
        A solver that keeps state between steps returns it here (name -> array)."""
        return {}

    checkpoint_scalars = ("fluid_height",)
    """Attributes carried from one step to the next that a checkpoint saves and restores
    (the fluid height of the last tally sets PCISPH's stiffness cap)."""

    def step_problem(self, stats: StepStats) -> str | None:
        """Why a finished step's result is wrong for this method (the run then stops as diverged), or None."""
        return None

    def max_dt(self, fluid_height: float) -> float:
        """A method-specific bound on the time step [s] (none by default)."""
        return math.inf
