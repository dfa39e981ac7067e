"""PCISPH: Predictive-Corrective Incompressible SPH.

B. Solenthaler, R. Pajarola, "Predictive-Corrective Incompressible SPH", ACM Trans.
Graph. 28(3) (SIGGRAPH 2009), Algorithm 1. Per step, after one neighbour search and the
non-pressure forces, p = 0 and F_p = 0; then repeat { predict v*, x*; predict ρ* at x*;
p += δ (ρ* - ρ0), clamped to p >= 0; recompute F_p } while the compression exceeds η or
fewer than ``min_iterations`` ran, up to ``max_iterations``. Then v and x are integrated.

Implementation notes: the prediction x* = x + Δt (v + Δt a) is fused into the kernel
that computes the acceleration it follows from, so an iteration is two kernels
(:func:`update_pressure_pcisph`, :func:`compute_pressure_accel`) over the step's neighbour
list and one small host read of the per-chunk error reductions.
"""

from __future__ import annotations

import math

import warp as wp

from ..parallel import Launcher
from ..scene import PCISPHConfig
from . import kernels as K
from .base import SolverBase


class SolverPCISPH(SolverBase):
    """PCISPH pressure solver.

    Args:
        model: the built :class:`~warp_pcisph.model.Model` (provides δ Δt^2).
        launcher: chunked launcher.
        config: η, stopping norm and iteration bounds.
    """

    name = "pcisph"

    def __init__(self, model, launcher: Launcher, config: PCISPHConfig | None = None):
        super().__init__(model, launcher)
        self.config = config or PCISPHConfig()
        self.unconverged_steps = 0
        self._p_alt = wp.zeros(model.fluid_count, dtype=wp.float32, device=model.device)
        self._p_best = wp.zeros(model.fluid_count, dtype=wp.float32, device=model.device)

    def max_dt(self, fluid_height: float) -> float:
        """Largest step [s] at which a water column of ``fluid_height`` [m] stays within η.

        Each step starts from p = 0, and k Jacobi-like corrections p += δ ρ_err build at
        most p ≈ k δ ρ0 c from a compression c. Holding a column of height H at rest needs
        ρ0 |g| H at its bottom, so the compression left after the minimum k iterations is
        c = |g| H Δt² / (k δΔt²). Requiring c <= η gives Δt <= sqrt(k η δΔt² / (|g| H)).
        Beyond it the iteration count grows with Δt² (and with the depth in particle
        layers), so larger steps only cost more; deep columns then stall at max_iterations
        and blow up. Measured: a 0.2 m column at spacing 2.5 mm diverged at Δt = 0.36 ms
        and runs at 3 iterations per step below this bound.
        """
        g = self.gravity_norm
        if g <= 0.0 or fluid_height <= 0.0:
            return math.inf
        c = self.config
        return math.sqrt(c.min_iterations * c.eta * self.model.delta_dt2 / (g * max(fluid_height, self.model.spacing)))

    def _pressure_solve(self, state, dt: float):
        m = self.model
        c = self.config
        n = state.particle_count
        delta = m.delta_dt2 / (dt * dt)
        # the paper: p = 0, F_p = 0; x_pred already holds x + dt (v + dt a_nonp)
        state.p.zero_()
        list_args = self.neighbors.list_args()
        iterations = 0
        err_max = err_mean = 0.0
        relax = 1.0
        prev = best = float("inf")
        p_in, p_out = state.p, self._p_alt
        while True:
            # err measures p_in (through x*); the kernel writes the corrected p_out
            self.err_partial.zero_()
            self.launcher.launch(
                K.update_pressure_pcisph,
                n,
                [self.x_pred, *list_args, m.mass, m.rest_density, m.h, relax * delta, p_in, self.rho_pred, p_out, self.err_partial],
            )
            err_max, err_mean = self._read_errors()
            err = err_max if c.error == "max" else err_mean
            if err < best:
                best, best_errors = err, (err_max, err_mean)
                wp.copy(self._p_best, p_in)
            self._pressure_accel(state, self.rho_pred, p_out, dt)
            iterations += 1
            p_in, p_out = p_out, p_in
            if err > prev and relax > c.min_relaxation:
                # the error grew: δ overshoots somewhere (a sparse neighbourhood at the free
                # surface or a wall), which shows as a period-2 oscillation; damp the update
                relax = max(0.5 * relax, c.min_relaxation)
            prev = err
            if iterations >= c.min_iterations and err <= c.eta:
                converged = True
                break
            if iterations >= c.max_iterations:
                converged = False
                self.unconverged_steps += 1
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
