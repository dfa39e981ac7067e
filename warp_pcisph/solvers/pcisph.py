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
        self.relaxed_steps = 0

    def _pressure_solve(self, state, dt: float):
        m = self.model
        c = self.config
        n = state.particle_count
        delta = m.delta_dt2 / (dt * dt)
        if c.warm_start:
            # F_p of the previous step's pressure at the current positions, and x* from it
            self._pressure_accel(state, state.rho, dt)
        else:
            # the paper: p = 0, F_p = 0; x_pred already holds x + dt (v + dt a_nonp)
            state.p.zero_()
        list_args = self.neighbors.list_args()
        iterations = 0
        err_max = err_mean = 0.0
        relax = 1.0
        prev = float("inf")
        while True:
            self.err_partial.zero_()
            self.launcher.launch(
                K.update_pressure_pcisph,
                n,
                [self.x_pred, *list_args, m.mass, m.rest_density, m.h, relax * delta, self.rho_pred, state.p, self.err_partial],
            )
            self._pressure_accel(state, self.rho_pred, dt)
            iterations += 1
            err_max, err_mean = self._read_errors()
            err = err_max if c.error == "max" else err_mean
            if err > prev and relax > c.min_relaxation:
                # the error grew: δ overshoots somewhere (a sparse neighbourhood at the free
                # surface or a wall), which shows as a period-2 oscillation; damp the update
                relax = max(0.5 * relax, c.min_relaxation)
                self.relaxed_steps += 1 if relax == 0.5 else 0
            prev = err
            if iterations >= c.min_iterations and err <= c.eta:
                converged = True
                break
            if iterations >= c.max_iterations:
                converged = False
                self.unconverged_steps += 1
                break
        return iterations, converged, err_max, err_mean
