"""The time-step rule: fixed or adaptive, and the bounds an adaptive step obeys.

:class:`TimeStepConfig` holds the options (``Scene.time``); :func:`adaptive_dt` is the rule.
The clock that shortens steps to land exactly on every frame time lives in
:class:`~warp_pcisph.sim.simulation.Simulation`. Measurements behind the defaults are in
``docs/validation.md`` ("Time step").
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..errors import InputError
from ..util import inputs


@dataclass
class TimeStepConfig:
    """Time step rule. Steps are shortened so that every frame time k/fps is hit exactly.

    Adaptive steps take the smallest of ``dt_max``, the CFL bound λ s / v_max, the viscous
    bound C s² / ν and the solver's own bound (``solver.max_dt``; for PCISPH it depends on
    the depth of the water).
    """

    dt: float | None = None
    """Fixed time step [s]; ``None`` picks Δt by the CFL rule each step."""
    cfl: float = 0.4
    """λ in Δt <= λ s / v_max (for WCSPH v_max includes the speed of sound) [1]."""
    dt_max: float = 0.005
    """Largest adaptive step [s]."""
    pressure_factor: float = 0.7
    """Safety factor on the solver's pressure bound ``solver.max_dt`` [1]."""
    viscous_factor: float = 0.25
    """C in the bound Δt <= C s² / ν of the explicit viscosity term [1] (s: particle spacing;
    Morris et al. 1997 give 0.125 h²/ν for their kernel). Above about 0.35 a particle's
    viscous acceleration flips sign every step and grows until it is kicked out of the flow."""
    retries: int = 3
    """Adaptive steps only: a step whose pressure solve reaches its iteration cap is halved
    and solved again, up to this many times (0: keep the unconverged result)."""
    dt_min: float = 1e-6
    """Smallest adaptive step [s]; needing less means the run diverged."""

    def validate(self) -> None:
        """Raise :class:`InputError` naming the first bad field (prefixed ``time.``)."""
        if self.dt is not None:
            inputs.positive("time.dt", self.dt)
        for name in ("cfl", "dt_max", "dt_min", "pressure_factor", "viscous_factor"):
            inputs.positive(f"time.{name}", getattr(self, name))
        inputs.integer("time.retries", self.retries, minimum=0)
        if self.dt_min > self.dt_max:
            raise InputError(f"time.dt_min: must be <= time.dt_max ({self.dt_max!r}), got {self.dt_min!r}")


def viscous_dt(config: TimeStepConfig, spacing: float, viscosity: float) -> float:
    """Stability bound of the explicit viscosity, ``viscous_factor`` s² / ν [s] (inf for ν = 0)."""
    return config.viscous_factor * spacing**2 / viscosity if viscosity > 0 else math.inf


def dt_bounds(config: TimeStepConfig, *, spacing: float, viscosity: float, signal_speed: float,
              solver_bound: float, capillary: float = math.inf) -> dict[str, float]:
    """Each bound an adaptive step obeys [s], by what sets it: ``"time.dt_max"``, ``"pressure"``
    (``pressure_factor`` × the solver's bound), ``"viscous"`` (C s²/ν) and ``"cfl"`` (λ s / speed); with
    surface tension (a finite ``capillary``) also ``"capillary"``, a fraction of sqrt(ρ0 s³ / (2π σ))
    (:meth:`~warp_pcisph.solvers.surface_tension.SurfaceTension.max_dt`)."""
    bounds = {
        "time.dt_max": config.dt_max,
        "pressure": config.pressure_factor * solver_bound,
        "viscous": viscous_dt(config, spacing, viscosity),
        "cfl": config.cfl * spacing / signal_speed if signal_speed > 0 else math.inf,
    }
    if capillary < math.inf:
        bounds["capillary"] = capillary
    return bounds


def adaptive_dt(config: TimeStepConfig, *, spacing: float, viscosity: float, signal_speed: float,
                solver_bound: float) -> float:
    """The adaptive step [s]: min(dt_max, pressure_factor × solver bound, viscous bound, λ s / speed).

    Args:
        spacing: particle spacing s [m].
        viscosity: kinematic viscosity ν [m²/s].
        signal_speed: the speed the CFL rule divides by [m/s] (WCSPH adds the speed of sound).
        solver_bound: the solver's own bound [s] (``inf`` if none).
    """
    return min(dt_bounds(config, spacing=spacing, viscosity=viscosity, signal_speed=signal_speed,
                         solver_bound=solver_bound).values())


BOUND_TEXT = {
    "time.dt_max": "time.dt_max",
    "viscous": "the explicit-viscosity bound time.viscous_factor s^2 / viscosity",
    "cfl": "the CFL bound time.cfl s / speed",
    "capillary": "the capillary bound 0.5 sqrt(rest_density s^3 / (2 pi surface_tension.sigma))",
}
"""Each bound of :func:`dt_bounds` in words (the solver's ``pressure`` bound describes itself)."""


def smallest_bound(bounds: dict[str, float], config: TimeStepConfig, solver_text: str) -> tuple[float, str]:
    """(the smallest bound [s], why it is not a step: empty, or the sentence saying it is below ``time.dt_min``)."""
    which = min(bounds, key=bounds.get)
    dt = bounds[which]
    text = solver_text if which == "pressure" else BOUND_TEXT[which]
    if dt < config.dt_min:
        return dt, f"time step {dt:.3g} s, set by {text}, is below time.dt_min {config.dt_min:g} s"
    return dt, ""


def check_first_dt(bounds: dict[str, float], config: TimeStepConfig, solver_field: str, solver_text: str,
                   viscosity: float, effective_viscosity: float, spacing: float) -> None:
    """Raise :class:`InputError` naming the input that sets a first step below ``time.dt_min`` (bad input, not
    a divergence): the solver's field for its bound, ``viscosity`` for the viscous one."""
    which = min(bounds, key=bounds.get)
    if bounds[which] < config.dt_min:
        field = {"pressure": solver_field, "viscous": "viscosity", "capillary": "surface_tension.sigma"}.get(which,
                                                                                                           which)
        text = solver_text if which == "pressure" else BOUND_TEXT[which]
        raise InputError(f"{field}: the first time step would be {bounds[which]:.3g} s, set by {text}, below "
                         f"time.dt_min = {config.dt_min:g} s (viscosity {viscosity:g} m^2/s, with the artificial "
                         f"viscosity {effective_viscosity:g} m^2/s, spacing {spacing:g} m)")
