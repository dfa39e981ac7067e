"""WCSPH baseline: weakly compressible SPH with the Tait equation of state.

M. Becker, M. Teschner, "Weakly compressible SPH for free surface flows", SCA 2007:
p = (k ρ0 / γ) ((ρ/ρ0)^γ - 1) with γ = 7, clamped at p >= 0 (no tension at the free
surface). Shares every kernel with PCISPH except the pressure step; its time step is
limited by the speed of sound c0 = sqrt(k) through the CFL rule.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import warp as wp

from ..sph.launcher import Launcher
from ..util import inputs
from . import kernels as K
from .base import SolverBase


@wp.kernel
def tait_pressure(
    offset: int,
    chunk: int,
    rho: wp.array(dtype=wp.float32),
    rho0: float,
    tait_b: float,
    gamma: float,
    # outputs
    p: wp.array(dtype=wp.float32),
    partial: wp.array2d(dtype=wp.float32),
):
    """The Tait equation p = B ((rho/rho0)^gamma - 1), B = k rho0 / gamma, clamped >= 0; reduces the compression."""
    i = wp.tid() + offset
    r = rho[i]
    p[i] = wp.max(tait_b * (wp.pow(r / rho0, gamma) - 1.0), 0.0)
    c = wp.max(r / rho0 - 1.0, 0.0)
    wp.atomic_max(partial, chunk, K.ERR_MAX, c)
    wp.atomic_add(partial, chunk, K.ERR_SUM, c)


class SolverWCSPH(SolverBase):
    """WCSPH pressure from the Tait equation.

    Args:
        model: the built :class:`~warp_pcisph.sim.model.Model`.
        boundary: the scene's :class:`~warp_pcisph.boundary.base.Boundary`.
        launcher: chunked launcher.
        config: stiffness k [m^2/s^2] and exponent γ (:class:`SolverWCSPH.Config`).
    """

    name = "wcsph"
    bound_field = "wcsph"
    bound_text = "the solver's pressure bound"

    @dataclass
    class Config:
        """Options of the weakly compressible baseline (``Scene.wcsph``)."""

        stiffness: float = 1000.0
        """k in p = (k ρ0 / γ)((ρ/ρ0)^γ - 1) [m^2/s^2]; k is the squared speed of sound c0^2."""
        gamma: float = 7.0
        """Exponent γ of the Tait equation [1]."""

        def validate(self) -> None:
            """Raise :class:`InputError` naming the first bad field (prefixed ``wcsph.``)."""
            inputs.positive("wcsph.stiffness", self.stiffness)
            inputs.positive("wcsph.gamma", self.gamma)

    def __init__(self, model, boundary, launcher: Launcher, config: "SolverWCSPH.Config | None" = None,
                 pressure_factor: float = 1.0):
        super().__init__(model, boundary, launcher, pressure_factor)
        self.config = config or SolverWCSPH.Config()
        self._set_sound_speed(math.sqrt(self.config.stiffness))

    def _after_density(self, state) -> None:
        """The Tait pressure of the new density, with the compression reductions."""
        m = self.model
        c = self.config
        self.err_partial.zero_()
        self.launcher.launch(
            tait_pressure,
            state.particle_count,
            [state.rho, m.rest_density, c.stiffness * m.rest_density / c.gamma, c.gamma, state.p, self.err_partial],
        )

    def _pressure_solve(self, state, dt: float):
        self._pressure_accel(state, state.rho, state.p, dt)
        err_max, err_mean = self._read_errors(state.particle_count)
        return 0, True, err_max, err_mean

    def signal_speed(self, max_speed: float) -> float:
        return max_speed + self.sound_speed
