"""WCSPH baseline: weakly compressible SPH with the Tait equation of state.

M. Becker, M. Teschner, "Weakly compressible SPH for free surface flows", SCA 2007:
p = (k ρ0 / γ) ((ρ/ρ0)^γ - 1) with γ = 7, clamped at p >= 0 (no tension at the free
surface). Shares every kernel with PCISPH except the pressure step; its time step is
limited by the speed of sound c0 = sqrt(k) through the CFL rule.
"""

from __future__ import annotations

import math

from ..parallel import Launcher
from ..scene import WCSPHConfig
from . import kernels as K
from .base import SolverBase


class SolverWCSPH(SolverBase):
    """WCSPH pressure from the Tait equation.

    Args:
        model: the built :class:`~warp_pcisph.model.Model`.
        launcher: chunked launcher.
        config: stiffness k [m^2/s^2] and exponent γ.
    """

    name = "wcsph"

    def __init__(self, model, launcher: Launcher, config: WCSPHConfig | None = None):
        super().__init__(model, launcher)
        self.config = config or WCSPHConfig()
        self.sound_speed = math.sqrt(self.config.stiffness)

    def _after_density(self, state) -> None:
        """The Tait pressure of the new density, with the compression reductions."""
        m = self.model
        c = self.config
        self.err_partial.zero_()
        self.launcher.launch(
            K.tait_pressure,
            state.particle_count,
            [state.rho, m.rest_density, c.stiffness * m.rest_density / c.gamma, c.gamma, state.p, self.err_partial],
        )

    def _pressure_solve(self, state, dt: float):
        self._pressure_accel(state, state.rho, state.p, dt)
        err_max, err_mean = self._read_errors()
        return 0, True, err_max, err_mean

    def signal_speed(self, max_speed: float) -> float:
        return max_speed + self.sound_speed
