"""DFSPH: Divergence-Free SPH.

J. Bender, D. Koschier, "Divergence-Free Smoothed Particle Hydrodynamics", SCA 2015, and
"Divergence-Free SPH for Incompressible and Viscous Fluids", IEEE TVCG 23(3), 2017
(Algorithms 1-3). Per step, after the one neighbour search: the density ρ_i and the factor
α_i; the divergence-free solve, which makes Dρ/Dt = 0 and changes v; the non-pressure
accelerations; the constant-density solve, which makes the predicted density
ρ*_i = ρ_i + Δt Dρ_i/Dt equal to ρ0; then x += Δt v. Both solves are Jacobi iterations with
the exact diagonal (the factor), warm-started from the previous step.

Written with pressures instead of the paper's stiffness κ_i = p_i / ρ_i, so that the force is
the library's pressure force a_i = −Σ_j m (p_i/ρ_i² + p_j/ρ_j²) ∇W_ij minus the boundary's
(:class:`~warp_pcisph.boundary.base.Boundary`), and the density solve's pressure is the
physical one (``state.p``, exported in frames). A pressure change δp_i changes the predicted
density by −Δt² δp_i A_i / ρ_i² with A_i = (Σ_j m ∇W_ij + D_b)·(Σ_j m ∇W_ij + G_b) + Σ_j |m ∇W_ij|²
and the boundary's (D_b, G_b) (``density_gradients``); so each iteration sets
p_i ← p_i + f_i max(e_i, 0) / Δt² with the factor f_i = ρ_i² / A_i [m²] (the paper's α_i ρ_i)
and the error e_i: ρ*_i − ρ0 for the density solve, Δt Dρ_i/Dt for the divergence solve.
As in SPlisHSPlasH, an iteration only adds pressure where the fluid is compressed: with the exact
diagonal, an update that also took pressure back (a projected Jacobi iteration) oscillated with
period 2 and grew (measured: a 0.4 m tank at Δt = 5 ms reached 10^13 Pa at the fourth step);
the warm start's fraction below 1 is what lets a pressure fall from one step to the next.
Dρ_i/Dt = m Σ_j (v_i − v_j)·∇W_ij plus the boundary's ``density_rate``, at the current pressures' velocities.

As in SPlisHSPlasH (``TimeStepDFSPH``): the divergence solve leaves particles with fewer than
20 neighbours (7 in 2D; fluid and boundary samples) alone; its error is the mean of
Δt max(Dρ/Dt, 0)/ρ0 over the particles; each warm start is a fraction of the previous step's
pressure, stored independently of Δt (the density solve's p [Pa], the divergence solve's
p^v Δt [Pa s]), the density solve's capped (``warm_start_cap``). Unlike the paper's CFL step alone,
the adaptive step is also bounded by the depth of the water (:meth:`SolverDFSPH.max_dt`): a deep
column at a step far above it needed up to 100 iterations per step and diverged. In the divergence
solve the boundary pushes with its term at p^v less its term at zero pressure (a hydrostatic wall
pressure pushes at p = 0; p^v corrects a velocity, no wall holds it).
"""
import dataclasses
import math
from dataclasses import dataclass

import warp as wp

from ..errors import InputError
from ..sph.launcher import Launcher
from ..sph.state import Field
from ..util import inputs
from . import kernels as K
from .base import SolverBase
from .dfsph_kernels import MIN_NEIGHBORS, MODES, add_scaled, dfsph_kernels, prototype_factor, warm_start
from .pcisph import scale_pressure

ERROR_NORMS = ("max", "mean")
PREDICTIONS = ("rate", "summation")


class SolverDFSPH(SolverBase):
    """DFSPH pressure solver (see the module doc).

    Args:
        model: the built :class:`~warp_pcisph.sim.model.Model`.
        boundary: the scene's :class:`~warp_pcisph.boundary.base.Boundary`.
        launcher: chunked launcher.
        config: thresholds, iteration bounds and warm starts (:class:`SolverDFSPH.Config`).
        pressure_factor: ``time.pressure_factor``: the adaptive step is at most this times :meth:`max_dt` [1].

    Attributes:
        factor: f_i = ρ_i² / A_i of the step's positions [m²] (the paper's α_i ρ_i).
        factor_div: f_i, or 0 where the divergence solve leaves the particle alone.
        divergence_iterations: iterations of the last divergence solve.
        divergence_unconverged: divergence solves that stopped at their iteration cap.
    """

    name = "dfsph"
    state_fields = (Field("p_div", "float32", "the divergence solve's pressure times its step, p^v Δt [Pa s] "
                          "(its warm start)"),)
    checkpoint_scalars = ("fluid_height", "divergence_dt")
    bound_field = "dfsph.eta"
    bound_text = ("the solver's pressure bound (for DFSPH: dfsph.eta, dfsph.min_iterations, dfsph.warm_start "
                  "and the depth of the water)")

    @dataclass
    class Config:
        """Options of the DFSPH pressure solver (``Scene.dfsph``)."""

        eta: float = 0.01
        """Density error threshold of the constant-density solve: it stops once the predicted
        compression (ρ*−ρ0)/ρ0 is <= η [1] (SPlisHSPlasH: ``maxError``, in percent)."""
        error: str = "max"
        """Which compression is held below η: ``"max"`` over the particles or ``"mean"`` (SPlisHSPlasH's)."""
        min_iterations: int = 2
        """Constant-density iterations run even when the error is already below η (SPlisHSPlasH: 2)."""
        max_iterations: int = 100
        """Constant-density iteration cap; a step that reaches it is counted and reported as unconverged."""
        prediction: str = "summation"
        """The constant-density solve's predicted density: ``"summation"``, the density summed at
        x* = x + Δt v* over the step's lists with the boundary at the step's end (as PCISPH predicts it), or
        ``"rate"``, the paper's (and SPlisHSPlasH's) linear ρ_i + Δt Dρ_i/Dt. Measured on the dam break at
        0.04 m (0.5 s, CFL 0.4): the largest true compression at the next step's start was 1.10 % with
        ``"summation"`` and 11.6 % with ``"rate"`` (3.3 % at CFL 0.2), where the front hits the far wall
        and the linear prediction reported 0.7-0.9 %."""
        divergence: bool = True
        """Run the divergence-free solve (SPlisHSPlasH: ``enableDivergenceSolver``)."""
        eta_divergence: float = 0.001
        """Divergence error threshold: the mean of Δt max(Dρ/Dt, 0)/ρ0 over the particles [1]
        (SPlisHSPlasH: ``maxErrorV`` = 0.1 %)."""
        min_iterations_divergence: int = 1
        """Divergence iterations run even when the error is already below ``eta_divergence``."""
        max_iterations_divergence: int = 100
        """Divergence iteration cap (a solve that reaches it is counted in ``divergence_unconverged``)."""
        depth_bound: bool = True
        """Bound the adaptive step by the depth of the water (:meth:`SolverDFSPH.max_dt`) besides the CFL rule;
        False: the paper's CFL step alone (measured: the quick validation's 2D tank at rest, 20 layers at
        Δt = 4.2 ms, needed up to 100 iterations a step and diverged at 0.08 s)."""
        warm_start: float = 0.5
        """The constant-density solve starts from this fraction of the previous step's pressure [1]
        (SPlisHSPlasH: 0.5; 0: from p = 0)."""
        warm_start_cap: float = 2.0
        """The constant-density solve's warm start is at most this times ρ0 |g| H (H the fluid's height) [1];
        0: no cap. Without it a pressure that an iteration could only add to grew at a particle near the
        surface of the settling tank to 84 kPa (30 ρ0 g H) and its warm start shot it out at 14 m/s;
        SPlisHSPlasH caps its warm start too."""
        warm_start_divergence: float = 0.5
        """The divergence solve starts from this fraction of the previous step's p^v Δt, over Δt [1]
        (SPlisHSPlasH: 0.5)."""

        def validate(self) -> None:
            """Raise :class:`InputError` naming the first bad field (prefixed ``dfsph.``)."""
            for name in ("eta", "eta_divergence"):
                value = inputs.positive(f"dfsph.{name}", getattr(self, name))
                if value >= 1.0:
                    raise InputError(f"dfsph.{name}: must be < 1 (a fraction, 0.01 = 1 %), got {value!r}")
            inputs.choice("dfsph.error", self.error, ERROR_NORMS)
            inputs.choice("dfsph.prediction", self.prediction, PREDICTIONS)
            for suffix, low in (("", 1), ("_divergence", 0)):
                lo, hi = f"min_iterations{suffix}", f"max_iterations{suffix}"
                first = inputs.integer(f"dfsph.{lo}", getattr(self, lo), minimum=low)
                cap = getattr(self, hi)
                if isinstance(cap, bool) or not isinstance(cap, int) or cap < max(first, 1):
                    raise InputError(f"dfsph.{hi}: must be an integer >= max(dfsph.{lo}, 1), got {cap!r}")
            for name in ("divergence", "depth_bound"):
                if not isinstance(getattr(self, name), bool):
                    raise InputError(f"dfsph.{name}: expected True or False, got {getattr(self, name)!r}")
            if inputs.finite("dfsph.warm_start_cap", self.warm_start_cap) < 0.0:
                raise InputError(f"dfsph.warm_start_cap: must be >= 0, got {self.warm_start_cap!r}")
            for name in ("warm_start", "warm_start_divergence"):
                w = inputs.finite(f"dfsph.{name}", getattr(self, name))
                if not 0.0 <= w < 1.0:  # at 1 a pressure could never fall (the iterations only add to it)
                    raise InputError(f"dfsph.{name}: must be in [0, 1), got {w!r}")

    def __init__(self, model, boundary, launcher: Launcher, config: "SolverDFSPH.Config | None" = None,
                 pressure_factor: float = 1.0):
        super().__init__(model, boundary, launcher, pressure_factor)
        self.config = config or SolverDFSPH.Config()
        d, n = model.device, model.capacity
        self.k = dfsph_kernels(type(boundary))
        self.factor = wp.zeros(n, dtype=wp.float32, device=d)
        self.factor_div = wp.zeros(n, dtype=wp.float32, device=d)
        self.v_pred = wp.zeros(n, dtype=wp.vec3, device=d)
        self._no_accel = wp.zeros(n, dtype=wp.vec3, device=d)
        self._p_alt = wp.zeros(n, dtype=wp.float32, device=d)
        self._p_prev = wp.zeros(n, dtype=wp.float32, device=d)
        self._pv = wp.zeros(n, dtype=wp.float32, device=d)
        self._pv_alt = wp.zeros(n, dtype=wp.float32, device=d)
        self._pr2 = wp.zeros(n, dtype=wp.float32, device=d)
        """p/ρ² of the pressure the next acceleration uses [m^5/(kg s^2)]."""
        self._prev_version = -1
        self._div_version = -1
        self._a_eps = 1e-6 * (model.rest_density / model.h) ** 2
        self.prototype_factor = prototype_factor(model.spacing, model.h, model.mass, model.rest_density, model.dim)
        self.divergence_iterations = 0
        self.divergence_unconverged = 0
        self.divergence_dt = 0.0
        """The step of the last divergence solve [s] (``state.p_div`` / it is that solve's pressure p^v)."""
        self._p_total = wp.zeros(n, dtype=wp.float32, device=d)
        # the artificial viscosity's speed of sound: PCISPH's rule, 10 sqrt(2 g H0), so both methods model one fluid
        self._set_sound_speed(10.0 * math.sqrt(2.0 * self.gravity_norm * model.initial_height))

    def max_dt(self, fluid_height: float) -> float:
        """Largest step [s] at which ``min_iterations`` build the pressure of a column ``fluid_height`` [m] deep.

        An iteration adds at most f η ρ0 / Δt² of pressure where the compression is η (f the factor of
        a particle in a full lattice, :attr:`prototype_factor`), and each step has to rebuild the
        (1 − w) ρ0 g H of the hydrostatic pressure that the warm start w did not keep:
        Δt <= sqrt(k η f / ((1 − w) g H)). PCISPH's depth bound with DFSPH's gain (the exact diagonal,
        twice PCISPH's δ), k = 2 and w = 0.5: 1.6 times PCISPH's. inf with ``depth_bound`` off.
        """
        c = self.config
        g = self.gravity_norm
        if not c.depth_bound or g <= 0.0 or fluid_height <= 0.0:
            return math.inf
        return math.sqrt(c.min_iterations * c.eta * self.prototype_factor
                         / ((1.0 - c.warm_start) * g * max(fluid_height, self.model.spacing)))

    def acting_pressure(self, state) -> wp.array:
        """p + p^v per particle [Pa] (storage order): the pressure that acted over the last step, both solves'."""
        inv_dt = 1.0 / self.divergence_dt if self.divergence_dt > 0.0 else 0.0
        self.launcher.launch(add_scaled, state.particle_count, [state.p, state.p_div, inv_dt, self._p_total])
        return self._p_total

    def pressure_field(self, state) -> wp.array:
        """The frames' pressure field [Pa]: the fit of :meth:`SolverBase.pressure_field
        <warp_pcisph.solvers.base.SolverBase.pressure_field>` through p + p^v, both solves' pressures (each acts
        over the whole step; at rest the divergence solve carries part of the weight)."""
        self.prepare(state)
        self.launcher.launch(K.pressure_field, state.particle_count,
                             [state.x, self.acting_pressure(state), self.neighbors.lists, int(self.model.dim == 2),
                              self.p_field])
        return self.p_field

    def _after_density(self, state) -> None:
        """The factors of the new positions."""
        m = self.model
        self.launcher.launch(self.k.factor, state.particle_count,
                             [state.x, state.rho, self.neighbors.lists, self.boundary.data, m.mass, m.rest_density,
                              self._a_eps, MIN_NEIGHBORS[m.dim], self.factor, self.factor_div])

    def _accel(self, state, p, a_base, dt: float, wall_increment: int) -> None:
        m = self.model
        self.launcher.launch(self.k.accel, state.particle_count,
                             [state.x, state.v, state.rho, p, self._pr2, a_base, self.neighbors.lists,
                              self.boundary.data, m.mass, m.rest_density, dt, wall_increment, self.a_p, self.v_pred,
                              self.x_pred])

    def _update(self, state, dt: float, mode: str, factor, p_in, p_out) -> None:
        m = self.model
        self.launcher.launch(self.k.update, state.particle_count,
                             [state.x, self.v_pred, self.x_pred, state.rho, self.neighbors.lists, self.boundary.data,
                              m.mass, m.rest_density, dt, MODES[mode], factor, p_in, p_out, self._pr2,
                              self.err_partial])

    def _warm_cap(self, mode: str) -> float:
        """The largest warm-start pressure [Pa]: ``warm_start_cap`` ρ0 |g| H for the density solve, none for the
        divergence solve."""
        cap = self.config.warm_start_cap * self.model.rest_density * self.gravity_norm
        if mode == "divergence" or cap <= 0.0:
            return 3.0e38
        return cap * max(self.fluid_height, self.model.spacing)

    def _iterate(self, state, dt: float, warm: tuple, p, p_alt, factor, a_base, mode: str, limits) -> tuple:
        """Jacobi iterations from the warm start until the error is within ``limits`` = (η, norm, min, max).

        ``warm`` = (stored, scale): p starts as scale × stored, at most :meth:`_warm_cap`.
        Returns (iterations, converged, max error, mean error, the final pressure's array); :attr:`a_p` and
        :attr:`v_pred` hold what the final pressure gives.
        """
        eta, norm, first, cap = limits
        increment = 1 if mode == "divergence" else 0
        self.launcher.launch(warm_start, state.particle_count,
                             [warm[0], warm[1], self._warm_cap(mode), factor, state.rho, p, self._pr2])
        self._accel(state, p, a_base, dt, increment)
        p_in, p_out = p, p_alt
        iterations = 0
        while True:
            self.err_partial.zero_()
            self._update(state, dt, mode, factor, p_in, p_out)
            err_max, err_mean = self._read_errors(state.particle_count)
            self._accel(state, p_out, a_base, dt, increment)
            iterations += 1
            p_in, p_out = p_out, p_in
            converged = iterations >= first and (err_max if norm == "max" else err_mean) <= eta
            if converged or iterations >= cap:
                return iterations, converged, err_max, err_mean, p_in

    def _divergence_solve(self, state, dt: float) -> None:
        """Make Dρ/Dt = 0 at the start of the step: v += Δt a(p^v); p^v Δt into ``state.p_div``."""
        c = self.config
        n = state.particle_count
        self.divergence_iterations = 0
        if not c.divergence or n == 0:
            return
        limits = (c.eta_divergence, "mean", c.min_iterations_divergence, c.max_iterations_divergence)
        warm = (state.p_div, c.warm_start_divergence / dt)
        iterations, converged, _, _, final = self._iterate(state, dt, warm, self._pv, self._pv_alt, self.factor_div,
                                                           self._no_accel, "divergence", limits)
        self.divergence_iterations = iterations
        self.divergence_unconverged += 0 if converged else 1
        wp.copy(state.v, self.v_pred, count=n)
        self.launcher.launch(scale_pressure, n, [final, dt, state.p_div])
        self.divergence_dt = float(dt)

    def _nonpressure(self, state, dt: float) -> None:
        """The divergence solve once per step (a halved retry keeps its velocities), then the non-pressure pass."""
        if self._div_version != state.version:
            self._divergence_solve(state, dt)
            self._div_version = state.version
        super()._nonpressure(state, dt)

    def _pressure_solve(self, state, dt: float):
        c = self.config
        if self._prev_version != state.version:  # a new step (a halved retry restarts from the same pressure)
            wp.copy(self._p_prev, state.p)
            self._prev_version = state.version
        limits = (c.eta, c.error, c.min_iterations, c.max_iterations)
        iterations, converged, err_max, err_mean, final = self._iterate(state, dt, (self._p_prev, c.warm_start),
                                                                        state.p, self._p_alt, self.factor,
                                                                        self.a_nonp, c.prediction, limits)
        if final is not state.p:
            wp.copy(state.p, final)
        return iterations, converged, err_max, err_mean

    def step(self, state, control, dt: float, reorder: bool = False, retries: int = 0):
        """:meth:`SolverBase.step <warp_pcisph.solvers.base.SolverBase.step>`, with the divergence iterations."""
        stats = super().step(state, control, dt, reorder=reorder, retries=retries)
        return dataclasses.replace(stats, divergence_iterations=self.divergence_iterations)

    unconverged_limit = (10.0, 0.05)
    """An unconverged step whose compression (by the stopping norm) exceeds max(10 η, 5 %) ends the run."""

    def step_problem(self, stats) -> str | None:
        """A converged step above η, or an unconverged one above :attr:`unconverged_limit` (by the stopping norm)."""
        c = self.config
        err = stats.density_error_mean if c.error == "mean" else stats.density_error_max
        factor, floor = self.unconverged_limit
        limit = c.eta * (1.0 + 1e-6) if stats.converged else max(factor * c.eta, floor)
        if err <= limit:
            return None
        what = "converged step" if stats.converged else f"unconverged step ({stats.iterations} iterations)"
        return f"a {what} reports compression {err * 100:.3g} % ({c.error}) above {limit * 100:.3g} % (dfsph.eta)"
