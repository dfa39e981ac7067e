"""What the SPH solvers share: the step in SPlisHSPlasH's order, scratch arrays, integration, the tally.

A solver is built as ``SolverX(model, boundary, launcher, SolverX.Config(...))``; each solver
class owns its ``Config`` dataclass (with ``validate()``) and registers in
:data:`warp_pcisph.solvers.METHODS`. It does SPH only: emitters, sinks, moving bodies and
settling are the :class:`~warp_pcisph.sim.simulation.Simulation`'s, and walls act through the
boundary model (:class:`~warp_pcisph.boundary.base.Boundary`) whose Warp functions its kernels call.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, ClassVar

import warp as wp

from ..boundary.tally import TALLY_COLUMNS, read_tally, tally_init, tally_state
from ..sph.launcher import Launcher
from ..sph.neighbors import NeighborSearch
from ..sph.state import Field
from ..util.stats import StepStats
from . import kernels as K


@dataclass
class Control:
    """The step's inputs from outside the fluid: where the boundary is at the step's end.

    Attributes:
        end_time: ``end_time(dt, halvings) -> t_end`` [s], the time a step of ``dt`` [s] (after
            ``halvings`` retries) ends at; moving bodies are placed there before the pressure solve.
            ``None``: they hold still where they are (settling before t = 0).
    """

    end_time: Callable[[float, int], float] | None = None


class SolverBase:
    """Shared machinery. Subclasses implement :meth:`_pressure_solve`.

    ``step(state, control, dt)`` advances ``state`` in place by ``dt`` seconds, in the order of
    SPlisHSPlasH's time step: neighbour lists (once), density, non-pressure forces, the method's
    pressure solve, integration with the step tally. The state is updated in place rather than
    into a second state: the neighbour lists, the cell order and the solver's scratch arrays all
    refer to its rows, and a second copy of every field would double the memory per particle.

    Args:
        model: the built :class:`~warp_pcisph.sim.model.Model`.
        boundary: the scene's :class:`~warp_pcisph.boundary.base.Boundary`.
        launcher: chunked launcher.
        pressure_factor: the adaptive step is this times :meth:`max_dt` (``time.pressure_factor``) [1].
    """

    name = "base"
    state_fields: ClassVar[tuple[Field, ...]] = ()
    """Per-particle fields the method keeps from one step to the next, beyond the core ones
    (:data:`~warp_pcisph.sph.state.CORE_FIELDS`); the state moves, emits and checkpoints them."""
    checkpoint_scalars: ClassVar[tuple[str, ...]] = ("fluid_height",)
    """Attributes carried from one step to the next that a checkpoint saves and restores
    (the fluid height of the last tally sets PCISPH's stiffness cap)."""
    bound_field = "time.pressure_factor"
    """The input the method's step bound (:meth:`max_dt`) follows, for error messages."""
    bound_text = "the solver's pressure bound"
    """The method's step bound in words, for error messages."""

    def __init__(self, model, boundary, launcher: Launcher, pressure_factor: float = 1.0):
        self.model = model
        self.boundary = boundary
        self.launcher = launcher
        self.pressure_factor = float(pressure_factor)
        d = model.device
        n = model.capacity
        self.neighbors = NeighborSearch(model, boundary, launcher)
        self.kernels = K.boundary_kernels(type(boundary))
        self.a_nonp = wp.zeros(n, dtype=wp.vec3, device=d)
        self.a_p = wp.zeros(n, dtype=wp.vec3, device=d)
        self.x_pred = wp.zeros(n, dtype=wp.vec3, device=d)
        self.rho_pred = wp.zeros(n, dtype=wp.float32, device=d)
        self.p_field = wp.zeros(n, dtype=wp.float32, device=d)
        """The pressure field of the last :meth:`pressure_field` (frames only; never read by a step)."""
        sinks = model.sink_lo.shape[0] > 0
        self.keep = wp.zeros(n if sinks else 0, dtype=wp.int32, device=d)
        """Per particle, 1 to keep, 0 when it ended the step in a sink (written by the integration; only with sinks)."""
        self.err_partial = launcher.reduction_array(2)
        self.tally_partial = launcher.reduction_array(TALLY_COLUMNS)
        self._tally_init = tally_init(self.tally_partial)
        self.gravity_norm = model.gravity_norm
        self.alpha_ch = 0.0
        self.fluid_height = 0.0
        self.rest_density_force = 0
        """1: ρ0 in place of ρ_i in the pressure force's p/ρ² (a method's choice; 0 here)."""
        self.tension = None
        """The run's :class:`~warp_pcisph.solvers.surface_tension.SurfaceTension` (set by the simulation), or None."""

    def _set_sound_speed(self, c: float) -> None:
        """The speed of sound c [m/s] of the artificial viscosity: α c h (``Scene.artificial_viscosity``)."""
        self.sound_speed = float(c)
        self.alpha_ch = self.model.artificial_viscosity * self.sound_speed * self.model.h

    def set_surface_tension(self, tension) -> None:
        """Use ``tension`` (a :class:`~warp_pcisph.solvers.surface_tension.SurfaceTension`, or None) in the
        non-pressure stage; the artificial viscosity's speed of sound becomes at least its
        :meth:`~warp_pcisph.solvers.surface_tension.SurfaceTension.sound_speed`."""
        self.tension = tension
        if tension is not None:
            self._set_sound_speed(max(self.sound_speed, tension.sound_speed()))

    def effective_viscosity(self) -> float:
        """ν plus the artificial viscosity's equivalent α c h / 10 (Monaghan 2005, 3D) [m²/s], for the viscous step
        bound."""
        return self.model.viscosity + 0.1 * self.alpha_ch

    # -- pieces --------------------------------------------------------------------------
    def prepare(self, state, reorder: bool = False) -> None:
        """Optionally re-sort by cell, then make neighbour lists and density current for ``state.x``."""
        if reorder:
            self.neighbors.reorder(state)
        if self.neighbors.update(state):
            self.boundary.add_density(state, self.neighbors.lists, self.launcher)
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
                             [state.x, state.p, self.neighbors.lists, int(self.model.dim == 2), self.p_field])
        return self.p_field

    def _after_density(self, state) -> None:
        """Hook run once the density of new positions is known."""

    def _nonpressure_kernel(self):
        """The non-pressure kernel the method launches (with its per-particle hook, if any)."""
        return self.kernels.nonpressure

    def _hook(self) -> tuple[float, wp.array]:
        """(factor, output) of the non-pressure kernel's per-particle hook (none by default)."""
        return 0.0, self.rho_pred

    def _nonpressure(self, state, dt: float) -> None:
        m = self.model
        factor, out = self._hook()
        self.launcher.launch(
            self._nonpressure_kernel(),
            state.particle_count,
            [state.x, state.v, state.rho, self.neighbors.lists, self.boundary.data, m.gravity_wp, m.viscosity,
             self.alpha_ch, m.mass, m.rest_density, dt, factor, self.a_nonp, self.x_pred, out],
        )
        if self.tension is not None:
            self.tension.apply(state, self.neighbors.lists, dt, self.a_nonp, self.x_pred)

    def _pressure_accel(self, state, rho, p, dt: float) -> None:
        m = self.model
        self.launcher.launch(
            self.kernels.pressure_accel,
            state.particle_count,
            [state.x, state.v, rho, p, self.a_nonp, self.neighbors.lists, self.boundary.data, m.mass, m.rest_density,
             self.rest_density_force, dt, self.a_p, self.x_pred],
        )

    def _read_errors(self, n: int) -> tuple[float, float]:
        """(max, mean) compression of the last solve over ``n`` particles."""
        e = self.err_partial.numpy()
        return float(e[:, K.ERR_MAX].max()), float(e[:, K.ERR_SUM].sum()) / max(n, 1)

    def _integrate(self, state, dt: float) -> tuple[float, float, int, int, int]:
        wp.copy(self.tally_partial, self._tally_init)
        self.launcher.launch(K.integrate, state.particle_count, [self.a_nonp, self.a_p, dt, self.boundary.tally,
                                                                 state.x, state.v, self.keep, self.tally_partial])
        self.boundary.after_integrate(state, self.launcher, dt)
        state.version += 1
        return self._read_tally()

    def tally(self, state) -> tuple[float, float, int, int]:
        """(max speed [m/s], fluid height [m], escaped, non-finite) of ``state`` without stepping."""
        wp.copy(self.tally_partial, self._tally_init)
        self.launcher.launch(tally_state, state.particle_count,
                             [state.x, state.v, self.boundary.tally, self.keep, self.tally_partial])
        return self._read_tally()[:4]

    def _read_tally(self) -> tuple[float, float, int, int, int]:
        """(max speed, fluid height, escaped, non-finite, in a sink) of the last tally: the step's one host read."""
        out = read_tally(self.tally_partial)
        self.fluid_height = out[1]
        return out

    # -- the step ------------------------------------------------------------------------
    def step(self, state, control: Control | None, dt: float, reorder: bool = False, retries: int = 0) -> StepStats:
        """Advance ``state`` in place by ``dt`` [s], or by less: see ``retries``.

        Args:
            control: where the boundary is at the step's end (:class:`Control`); ``None``: moving
                bodies hold still.
            reorder: sort the particles by grid cell first.
            retries: when the pressure solve does not converge, halve the step and solve again,
                up to this many times. Nothing has moved before integration, so a retry reuses
                the step's neighbour lists. The returned ``dt`` is the step actually taken.

        The boundary's moving bodies are predicted at the step's end but not committed there:
        the caller commits them (:meth:`~warp_pcisph.boundary.base.Boundary.commit`) and removes
        the particles the step left in a sink (:attr:`keep`, ``StepStats.removed``).
        """
        if not (dt > 0 and math.isfinite(dt)):
            raise ValueError(f"dt: must be > 0 and finite, got {dt!r}")
        self.prepare(state, reorder=reorder)
        end_time = control.end_time if control is not None else None
        total = 0
        halved = 0
        while True:
            if self.boundary.moving:
                self.boundary.predict(end_time(dt, halved) if end_time is not None else self.boundary.time, dt)
            self._nonpressure(state, dt)
            iterations, converged, err_max, err_mean = self._pressure_solve(state, dt)
            total += iterations
            if converged or halved >= retries:
                break
            dt *= 0.5
            halved += 1
        vmax, height, escaped, nonfinite, removed = self._integrate(state, dt)
        return StepStats(dt, total, converged, err_max, err_mean, vmax, height, escaped, nonfinite, halved, removed)

    def _pressure_solve(self, state, dt: float) -> tuple[int, bool, float, float]:  # pragma: no cover - abstract
        raise NotImplementedError

    def signal_speed(self, max_speed: float) -> float:
        """Speed the CFL rule divides by [m/s]."""
        return max_speed

    def step_problem(self, stats: StepStats) -> str | None:
        """Why a finished step's result is wrong for this method (the run then stops as diverged), or None."""
        return None

    def max_dt(self, fluid_height: float) -> float:
        """A method-specific bound on the time step [s] (none by default)."""
        return math.inf

    def capillary_dt(self) -> float:
        """The surface tension's step bound [s] (:meth:`~warp_pcisph.solvers.surface_tension.SurfaceTension.max_dt`;
        inf without surface tension)."""
        return self.tension.max_dt() if self.tension is not None else math.inf
