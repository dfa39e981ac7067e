"""PCISPH: Predictive-Corrective Incompressible SPH.

B. Solenthaler, R. Pajarola, "Predictive-Corrective Incompressible SPH", ACM Trans.
Graph. 28(3) (SIGGRAPH 2009), Algorithm 1. Per step, after one neighbour search and the
non-pressure forces, p = 0 and F_p = 0; then repeat { predict v*, x*; predict ρ* at x*;
p += δ (ρ* - ρ0), clamped to p >= 0; recompute F_p } while the compression exceeds η or
fewer than ``min_iterations`` ran, up to ``max_iterations``. Then v and x are integrated.

Departures from the paper, each an option of :class:`SolverPCISPH.Config` (the measured
reasons are in docs/validation.md, "Physics"):

- ``delta = "particle"``: each particle's δ_i = min(δ, 1/(2 A_ii)), A_ii its own diagonal
  of the iteration (boundary included; :func:`~warp_pcisph.solvers.kernels.diagonal_scale`, computed in the
  non-pressure pass). The paper's prototype δ is 1/(2 A_ii) of a particle
  in a full lattice; next to walls and in sparse neighbourhoods δ A_ii reached 2.1-2.3 and the
  Jacobi update oscillated with period 2 (what a relaxation halving used to damp).
- ``stiffness_cap``: the part of a density error within η is corrected with at most the δ
  of the adaptive step's depth bound, so that a shorter step does not make PCISPH stiffer
  (δ grows as 1/Δt²): errors the tolerance allows are no longer projected away in one step
  as a velocity kick that grew as 1/Δt. Errors above η get the paper's full δ.
- ``force_density = "rest"``: ρ0 instead of ρ_i² in the pressure force (as SPlisHSPlasH's
  PCISPH and as δ assumes).
- ``warm_start``: start from a fraction of the previous step's pressure instead of 0.

Implementation notes: the prediction x* = x + Δt (v + Δt a) is fused into the kernel
that computes the acceleration it follows from, so an iteration is two kernels
(:func:`update_pressure_pcisph`, :func:`~warp_pcisph.solvers.kernels.compute_pressure_accel`)
over the step's neighbour list and one small host read of the per-chunk error reductions.
As in SPlisHSPlasH (``SimulationDataPCISPH::init``), the method owns its precomputation:
the scaling factor δ of a prototype particle (:func:`pcisph_delta_dt2`).
"""
import functools
import math
from dataclasses import dataclass

import numpy as np
import warp as wp

from ..errors import InputError
from ..sph.kernels import cubic_grad_w_np
from ..sph.launcher import Launcher
from ..sph.neighbors import NeighborLists
from ..util import inputs
from . import kernels as K
from . import step_control
from .base import SolverBase

ERROR_NORMS = ("max", "mean")
DELTAS = ("particle", "prototype")
FORCE_DENSITIES = ("rest", "particle")


def prototype_neighbors(spacing: float, h: float, dim: int = 3) -> np.ndarray:
    """Offsets x_i - x_j [m] of the neighbours of a particle inside a full cubic (2D: square) lattice of ``spacing``;
    shape (k, dim)."""
    r = int(math.ceil(h / spacing))
    k = np.arange(-r, r + 1, dtype=np.float64) * spacing
    d = np.stack(np.meshgrid(*([k] * dim), indexing="ij"), axis=-1).reshape(-1, dim)
    dist = np.linalg.norm(d, axis=1)
    return d[(dist > 0) & (dist < h)]


def pcisph_delta_dt2(spacing: float, h: float, mass: float, rest_density: float, dim: int = 3) -> float:
    """PCISPH scaling factor times Δt^2: δ Δt^2 [m^2] (Solenthaler & Pajarola 2009, eq. 8).

    δ = -1 / (β (-Σ∇W_ij · Σ∇W_ij - Σ ∇W_ij · ∇W_ij)), β = Δt^2 m^2 2 / ρ0^2, evaluated once
    for a prototype particle with a filled neighbourhood (a lattice of the particle spacing)
    and used for every particle. It is stored without Δt so that an adaptive step only
    divides by Δt^2: δ = (δ Δt^2) / Δt^2 [m^2/s^2]. In 2D the prototype sits in a square
    lattice and m = ρ0 s².
    """
    grads = cubic_grad_w_np(prototype_neighbors(spacing, h, dim), h)
    sum_grad = grads.sum(axis=0)
    denom = -float(sum_grad @ sum_grad) - float(np.einsum("ij,ij->", grads, grads))
    beta_over_dt2 = 2.0 * (mass / rest_density) ** 2
    return -1.0 / (beta_over_dt2 * denom)


@functools.cache
def pcisph_kernels(boundary_cls):
    """PCISPH's kernels for one boundary model class: ``update_pressure`` and the non-pressure pass
    with the per-particle diagonal (``nonpressure``)."""
    Data = boundary_cls.Data
    density_at = K.boundary_kernels(boundary_cls).density_at
    gradients = boundary_cls.density_gradients

    @wp.func
    def diagonal_scale(i: int, xi: wp.vec3, sf: wp.vec3, s2: float, nl: NeighborLists, bd: Data, rho0: float,
                       diag_factor: float):
        """min(1, 1 / (2 δ A_ii)) from the fluid sums sf = Σ_j m ∇W_ij, s2 = Σ_j |m ∇W_ij|² and the boundary.

        A_ii = -∂ρ*_i/∂p_i = (Δt²/ρ0²) (D_i · G_i + s2), D_i = sf + D_b (how x_i moves ρ_i), G_i = sf + G_b
        (how p_i moves x_i), with the boundary's (D_b, G_b) (``density_gradients``); ``diag_factor`` = 2 δΔt².
        """
        db, gb = gradients(i, xi, rho0, nl, bd)
        a = diag_factor * (wp.dot(sf + db, sf + gb) + s2) / (rho0 * rho0)
        return 1.0 / wp.max(a, 1.0)

    @wp.kernel(module="unique")
    def update_pressure_pcisph(offset: int, chunk: int, x_pred: wp.array(dtype=wp.vec3), nl: NeighborLists, bd: Data,
                               mass: float, rho0: float, delta: float, delta_within: float, knee: float,
                               scale: wp.array(dtype=wp.float32), p_in: wp.array(dtype=wp.float32),
                               # outputs
                               rho_pred: wp.array(dtype=wp.float32), p: wp.array(dtype=wp.float32),
                               partial: wp.array2d(dtype=wp.float32)):
        """PCISPH correction: rho* at x*, p = p_in + scale_i δ(rho* - rho0) clamped >= 0; reduces the compression.

        δ(e) = ``delta_within`` e for the error e up to ``knee`` [kg/m^3] and ``delta`` beyond it
        (the paper: ``delta_within`` = ``delta``); ``scale`` holds δ_i / δ (the diagonal scale).
        """
        i = wp.tid() + offset
        r = density_at(i, x_pred, nl, bd, mass, rho0)
        rho_pred[i] = r
        err = r - rho0
        dp = delta_within * wp.min(err, knee) + delta * wp.max(err - knee, 0.0)
        p[i] = wp.max(p_in[i] + scale[i] * dp, 0.0)
        c = wp.max(err / rho0, 0.0)
        wp.atomic_max(partial, chunk, K.ERR_MAX, c)
        wp.atomic_add(partial, chunk, K.ERR_SUM, c)

    return update_pressure_pcisph, K.nonpressure_kernel(boundary_cls, diagonal_scale)


@wp.kernel
def scale_pressure(offset: int, chunk: int, p_prev: wp.array(dtype=wp.float32), w: float,
                   # outputs
                   p: wp.array(dtype=wp.float32)):
    """Warm start: p = w p_prev."""
    i = wp.tid() + offset
    p[i] = w * p_prev[i]


class SolverPCISPH(SolverBase):
    """PCISPH pressure solver.

    Args:
        model: the built :class:`~warp_pcisph.sim.model.Model`.
        boundary: the scene's :class:`~warp_pcisph.boundary.base.Boundary`.
        launcher: chunked launcher.
        config: η, stopping norm and iteration bounds (:class:`SolverPCISPH.Config`).
        pressure_factor: ``time.pressure_factor``: the adaptive step is this times :meth:`max_dt` [1].

    Attributes:
        delta_dt2: δ Δt^2 of the prototype particle [m^2] (:func:`pcisph_delta_dt2`).
    """

    name = "pcisph"

    @dataclass
    class Config:
        """Options of the PCISPH pressure solver (``Scene.pcisph``)."""

        eta: float = 0.01
        """Density error threshold η: the iteration stops once the compression (ρ*-ρ0)/ρ0 is <= η [1]."""
        error: str = "max"
        """Which compression is held below η: ``"max"`` over fluid particles (the paper's rule) or ``"mean"``."""
        min_iterations: int = 3
        """Iterations run even when the error is already below η."""
        max_iterations: int = 100
        """Iteration cap; a step that reaches it is counted and reported as unconverged."""
        delta: str = "particle"
        """``"particle"``: δ_i = min(δ, 1/(2 A_ii)) per particle (:func:`~warp_pcisph.solvers.kernels.diagonal_scale`);
        ``"prototype"``: the paper's one δ for every particle."""
        stiffness_cap: bool = True
        """Correct the part of the density error within η with at most the δ of the depth
        bound's step (``time.pressure_factor`` × :meth:`depth_dt`); False: the paper's δ ∝ 1/Δt²
        for every error, so a shorter step projects the same sub-η error away faster (a tank
        at rest at Δt = 1e-5 s was kicked to 100 m/s)."""
        force_density: str = "rest"
        """Density in the pressure force's p/ρ²: ``"rest"`` ρ0 (SPlisHSPlasH's PCISPH; what δ
        assumes) or ``"particle"`` ρ_i (the start-of-step density; in a thin jet ρ_i ≈ 0.4-0.7 ρ0
        made the force 2-6x what δ expects)."""
        warm_start: float = 0.0
        """Start each step from this fraction of the previous step's pressure (0: the paper's
        p = 0) [1]. A one-mode model of the iteration (docs/validation.md) is unstable above
        0.5 for deep (slowly converging) modes; measured: 0.6 already grew a bounce in the tank."""
        step_rule: str = "iterations"
        """Adaptive steps: ``"iterations"`` scales the depth-bound step by a factor that follows the
        iteration count (:mod:`~warp_pcisph.solvers.step_control`, SPlisHSPlasH's rule); ``"depth"``:
        ``time.pressure_factor`` × the depth bound alone."""
        grow_below: int = 4
        """``step_rule = "iterations"``: a step set by the pressure bound that converged in fewer
        iterations grows the next one by 1.1 (SPlisHSPlasH: 5, with 2 minimum iterations)."""
        shrink_above: int = 3
        """``step_rule = "iterations"``: a step that took more iterations shrinks the next one by 0.9
        (SPlisHSPlasH: 10)."""
        step_ceiling: float = 0.85
        """``step_rule = "iterations"``: the step is at most this times the depth bound :meth:`depth_dt`, or
        ``time.pressure_factor`` times it where that is larger (the rule never takes a shorter step) [1]."""

        @classmethod
        def paper(cls, **overrides) -> "SolverPCISPH.Config":
            """Solenthaler & Pajarola's PCISPH as published: one prototype δ for every particle, δ ∝ 1/Δt²
            for every error (no stiffness cap), ρ_i² in the pressure force; the other fields at their
            defaults unless given. For comparisons: the defaults' departures are measured in docs/theory.md."""
            return cls(**{"delta": "prototype", "stiffness_cap": False, "force_density": "particle", **overrides})

        def validate(self) -> None:
            """Raise :class:`InputError` naming the first bad field (prefixed ``pcisph.``)."""
            inputs.positive("pcisph.eta", self.eta)
            if self.eta >= 1.0:
                raise InputError(f"pcisph.eta: must be < 1 (a fraction, 0.01 = 1 %), got {self.eta!r}")
            inputs.choice("pcisph.error", self.error, ERROR_NORMS)
            inputs.integer("pcisph.min_iterations", self.min_iterations, minimum=1)
            if (isinstance(self.max_iterations, bool) or not isinstance(self.max_iterations, int)
                    or self.max_iterations < self.min_iterations):
                raise InputError(f"pcisph.max_iterations: must be an integer >= min_iterations, "
                                 f"got {self.max_iterations!r}")
            inputs.choice("pcisph.delta", self.delta, DELTAS)
            inputs.choice("pcisph.force_density", self.force_density, FORCE_DENSITIES)
            if not isinstance(self.stiffness_cap, bool):
                raise InputError(f"pcisph.stiffness_cap: expected True or False, got {self.stiffness_cap!r}")
            step_control.validate(self)
            w = inputs.finite("pcisph.warm_start", self.warm_start)
            if not 0.0 <= w < 1.0:
                raise InputError(f"pcisph.warm_start: must be in [0, 1), got {self.warm_start!r}")

    def __init__(self, model, boundary, launcher: Launcher, config: "SolverPCISPH.Config | None" = None,
                 pressure_factor: float = 1.0):
        super().__init__(model, boundary, launcher, pressure_factor)
        self.config = config or SolverPCISPH.Config()
        c = self.config
        self.delta_dt2 = pcisph_delta_dt2(model.spacing, model.h, model.mass, model.rest_density, model.dim)
        n = model.capacity
        self._p_alt = wp.zeros(n, dtype=wp.float32, device=model.device)
        self._p_best = wp.zeros(n, dtype=wp.float32, device=model.device)
        self._p_prev = wp.zeros(n, dtype=wp.float32, device=model.device)
        self._prev_version = -1
        self._update_kernel, self._nonpressure_pcisph = pcisph_kernels(type(boundary))
        self.delta_scale = wp.ones(n, dtype=wp.float32, device=model.device)
        """δ_i / δ per particle for the step's positions (all 1 unless ``delta = "particle"``)."""
        self.diag_factor = 2.0 * self.delta_dt2 if c.delta == "particle" else 0.0
        """2 δΔt² when the non-pressure pass writes :attr:`delta_scale` (``delta = "particle"``), else 0."""
        self.rest_density_force = 1 if c.force_density == "rest" else 0
        self.step_factor = 1.0
        """``step_rule = "iterations"``: the adaptive step is this times ``pressure_factor`` × the depth bound [1]."""
        # speed of sound of the artificial viscosity: 10x the free-fall speed sqrt(2 g H0) of the
        # initial fluid height (Monaghan's c >= 10 v_max, the 1 % compression of a weakly compressible fluid)
        self._set_sound_speed(10.0 * math.sqrt(2.0 * self.gravity_norm * model.initial_height))

    checkpoint_scalars = ("fluid_height", "step_factor")
    """Carried between steps and saved by checkpoints: the fluid height (stiffness cap, depth bound) and the
    step rule's factor."""
    bound_field = "pcisph.eta"
    bound_text = ("the solver's pressure bound (for PCISPH: pcisph.eta, pcisph.min_iterations "
                  "and the depth of the water)")

    def _nonpressure_kernel(self):
        return self._nonpressure_pcisph

    def _hook(self):
        return self.diag_factor, self.delta_scale

    unconverged_limit = (10.0, 0.05)
    """An unconverged step whose compression (by the stopping norm) exceeds max(10 η, 5 %) ends the run."""

    def step_problem(self, stats) -> str | None:
        """A converged step above η (by the stopping norm), or an unconverged one above :attr:`unconverged_limit` η."""
        c = self.config
        err = stats.density_error_max if c.error == "max" else stats.density_error_mean
        if stats.converged and err > c.eta * (1.0 + 1e-6):
            return (f"a converged step reports compression {err * 100:.3g} % ({c.error}) "
                    f"above pcisph.eta = {c.eta * 100:.3g} %")
        limit = max(self.unconverged_limit[0] * c.eta, self.unconverged_limit[1])
        if not stats.converged and err > limit:
            return (f"the pressure solve did not converge in {stats.iterations} iterations: compression "
                    f"{err * 100:.3g} % ({c.error}) is above max({self.unconverged_limit[0]:g} x pcisph.eta, "
                    f"{self.unconverged_limit[1] * 100:g} %) = {limit * 100:.3g} %")
        return None

    def max_dt(self, fluid_height: float) -> float:
        """The step bound [s]: :meth:`depth_dt`, times :attr:`step_factor` with ``step_rule = "iterations"``."""
        depth = self.depth_dt(fluid_height)
        return depth * self.step_factor if self.config.step_rule == "iterations" else depth

    def step(self, state, control, dt: float, reorder: bool = False, retries: int = 0):
        """:meth:`SolverBase.step`; then the step rule's factor follows the step's iteration count."""
        aimed = self.pressure_factor * self.max_dt(self.fluid_height)
        stats = super().step(state, control, dt, reorder=reorder, retries=retries)
        c = self.config
        if c.step_rule == "iterations":
            self.step_factor = step_control.next_factor(
                self.step_factor, dt, aimed, stats.iterations, stats.converged, stats.halvings, c,
                max(1.0, c.step_ceiling / self.pressure_factor))
        return stats

    def depth_dt(self, fluid_height: float) -> float:
        """Largest step [s] at which a water column of ``fluid_height`` [m] stays within η.

        Each step starts from p = 0, and k Jacobi-like corrections p += δ ρ_err build at
        most p ≈ k δ ρ0 c from a compression c. Holding a column of height H at rest needs
        ρ0 g H at its bottom (g the magnitude of gravity), so the compression left after the
        minimum k iterations is c = g H Δt² / (k δΔt²). Requiring c <= η gives
        Δt <= sqrt(k η δΔt² / (g H)).
        Beyond it the iteration count grows with Δt² (and with the depth in particle
        layers), so larger steps only cost more; deep columns then stall at max_iterations
        and blow up (docs/validation.md, "Time step"). With a warm start w the first iterate
        already holds w of the pressure, so only (1 - w) of it needs the compression: the bound
        grows by 1/sqrt(1 - w).
        """
        g = self.gravity_norm
        if g <= 0.0 or fluid_height <= 0.0:
            return math.inf
        c = self.config
        # a warm start w carries w of the pressure over, so only (1 - w) of it is rebuilt from compression
        return math.sqrt(c.min_iterations * c.eta * self.delta_dt2
                         / ((1.0 - c.warm_start) * g * max(fluid_height, self.model.spacing)))

    def delta_within(self, delta: float) -> float:
        """δ [m²/s²] for the part of the error within η: ``delta``, capped by ``stiffness_cap``.

        The cap is δ at the depth bound's step, Δt_b = f × :meth:`depth_dt` of the current fluid
        height (f = ``pressure_factor``, ``time.pressure_factor``): δΔt²/Δt_b² = g H / (k η f²),
        g the magnitude of gravity.
        """
        if not self.config.stiffness_cap or self.gravity_norm <= 0.0:
            return delta
        c = self.config
        cap = ((1.0 - c.warm_start) * self.gravity_norm * max(self.fluid_height, self.model.spacing)
               / (c.min_iterations * c.eta * self.pressure_factor**2))
        return min(delta, cap)

    def _correct(self, state, delta: float, delta_within: float, p_in, p_out) -> tuple[float, float]:
        """One correction: ρ* at x*, p_out = p_in + δ_i (ρ* - ρ0); returns (max, mean) compression of p_in."""
        m = self.model
        self.err_partial.zero_()
        self.launcher.launch(
            self._update_kernel,
            state.particle_count,
            [self.x_pred, self.neighbors.lists, self.boundary.data, m.mass, m.rest_density, delta, delta_within,
             self.config.eta * m.rest_density, self.delta_scale, p_in, self.rho_pred, p_out, self.err_partial],
        )
        return self._read_errors(state.particle_count)

    def _start_pressure(self, state, dt: float) -> None:
        """p at the first iteration: the paper's p = 0, or ``warm_start`` × the previous step's
        pressure, which then acts in the first prediction x*."""
        w = self.config.warm_start
        if w <= 0.0:
            state.p.zero_()
            return
        if self._prev_version != state.version:  # a new step (a halved retry reuses the same start)
            wp.copy(self._p_prev, state.p)
            self._prev_version = state.version
        self.launcher.launch(scale_pressure, state.particle_count, [self._p_prev, w, state.p])
        self._pressure_accel(state, state.rho, state.p, dt)

    def _pressure_solve(self, state, dt: float):
        c = self.config
        delta = self.delta_dt2 / (dt * dt)
        delta_within = self.delta_within(delta)
        # the paper: p = 0, F_p = 0; x_pred already holds x + dt (v + dt a_nonp)
        self._start_pressure(state, dt)
        iterations = 0
        best = float("inf")
        best_errors = (0.0, 0.0)
        p_in, p_out = state.p, self._p_alt
        while True:
            # err measures p_in (through x*); the kernel writes the corrected p_out
            err_max, err_mean = self._correct(state, delta, delta_within, p_in, p_out)
            err = err_max if c.error == "max" else err_mean
            if err < best:
                best, best_errors = err, (err_max, err_mean)
                wp.copy(self._p_best, p_in)
            self._pressure_accel(state, self.rho_pred, p_out, dt)
            iterations += 1
            p_in, p_out = p_out, p_in
            converged = iterations >= c.min_iterations and err <= c.eta
            if converged or iterations >= c.max_iterations:
                break
        if converged:
            final = p_in  # the last corrected pressure, which F_p was computed from
        else:
            # a stalled iteration keeps raising p where compression cannot be relieved (a jet
            # slamming into a wall); fall back on the pressure that gave the smallest error
            final = self._p_best
            self._pressure_accel(state, self.rho_pred, final, dt)
            err_max, err_mean = best_errors
        if final is not state.p:
            wp.copy(state.p, final)
        return iterations, converged, err_max, err_mean
