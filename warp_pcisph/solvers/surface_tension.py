"""Surface tension: a non-pressure acceleration added to the step's prediction.

``Scene.surface_tension`` (:class:`SurfaceTensionConfig`) selects the model by the name of its
reference; ``"none"`` (the default) builds nothing and the step launches no extra kernel.
``"akinci2013"`` is the cohesion-and-curvature force of Akinci, Akinci & Teschner 2013
(:mod:`warp_pcisph.solvers.akinci_tension`: the force and how σ maps to its γ).

:meth:`SurfaceTension.apply` runs right after the solver's non-pressure pass, which has written
a_nonp and the first predicted positions x* = x + Δt (v + Δt a_nonp): it adds a_st to a_nonp and
Δt² a_st to x*, so the pressure solve (PCISPH's prediction, DFSPH's and WCSPH's accelerations)
sees it as it sees gravity and viscosity. Two passes over the step's neighbour lists: the normals,
then the force; one per-particle array, allocated when the run is built.

Explicit surface tension limits the step by the capillary waves of the resolution,
Δt ≤ sqrt(ρ0 s³ / (2π σ)) (Brackbill, Kothe & Zemach, J. Comput. Phys. 100, 1992, eq. 61):
:data:`STEP_FACTOR` × :func:`capillary_dt`, one more bound of the adaptive rule when the model is not ``"none"``.
"""

import math
from dataclasses import dataclass

import warp as wp

from ..sph.neighbors import NeighborLists
from ..util import inputs
from .akinci_tension import akinci_force, akinci_normals, gamma_from_sigma

MODELS = ("none", "akinci2013")
"""The surface-tension models by the name of their reference (``surface_tension.model``)."""


STEP_FACTOR = 0.5
"""The step bound is this × :func:`capillary_dt` [1]. Measured: DFSPH, a 2D square of water (1 cm, s = 0.5 mm,
zero gravity) at fixed steps: at 1.0 × the bound particles leave at 6 m/s within 5 steps, at 0.5 × and 0.25 ×
the square rounds up with none lost (PCISPH survives 1.0 × only by halving its steps)."""


@dataclass
class SurfaceTensionConfig:
    """Surface tension (``Scene.surface_tension``; ``--set surface_tension.model=akinci2013``).

    With a model other than ``"none"`` the adaptive step also obeys the capillary bound
    (:meth:`SurfaceTension.max_dt`) and the artificial viscosity's speed of sound is at least
    :meth:`SurfaceTension.sound_speed`.
    """

    model: str = "none"
    """``"none"`` (no surface tension, nothing launched) or ``"akinci2013"`` (cohesion and curvature,
    Akinci, Akinci & Teschner 2013: :mod:`warp_pcisph.solvers.akinci_tension`)."""
    sigma: float = 0.0728
    """The surface tension coefficient σ [N/m]; water against air at 20 °C is 0.0728. The model's own
    constant follows from it (:func:`~warp_pcisph.solvers.akinci_tension.gamma_from_sigma`)."""

    def validate(self) -> None:
        """Raise :class:`~warp_pcisph.errors.InputError` naming the first bad field (prefixed ``surface_tension.``)."""
        inputs.choice("surface_tension.model", self.model, MODELS)
        inputs.positive("surface_tension.sigma", self.sigma)


def capillary_dt(spacing: float, rest_density: float, sigma: float) -> float:
    """The capillary step bound sqrt(ρ0 s³ / (2π σ)) [s] (Brackbill et al. 1992) for spacing s [m],
    rest density ρ0 [kg/m³] and σ [N/m]."""
    return math.sqrt(rest_density * spacing**3 / (2.0 * math.pi * sigma))


class SurfaceTension:
    """The surface tension of one run: its constants, kernels and per-particle normals.

    Args:
        model: the built :class:`~warp_pcisph.sim.model.Model`.
        launcher: the run's :class:`~warp_pcisph.sph.launcher.Launcher`.
        config: the scene's :class:`SurfaceTensionConfig` (a model other than ``"none"``).
    """

    def __init__(self, model, launcher, config: SurfaceTensionConfig):
        self.model = model
        self.launcher = launcher
        self.config = config
        self.sigma = float(config.sigma)
        self.gamma = gamma_from_sigma(self.sigma, model.rest_density, model.h, model.dim)
        """Akinci's γ for σ at the run's support radius (:func:`.akinci_tension.gamma_from_sigma`)."""
        self.normal = wp.zeros(model.capacity, dtype=wp.vec4, device=model.device)
        """Akinci's surface normal n_i = h Σ_j (m/ρ_j) ∇W_ij [1] and ρ_i [kg/m^3] of the last step, as
        (n_x, n_y, n_z, ρ_i) (storage order)."""

    def sound_speed(self) -> float:
        """10 × the phase speed sqrt(π σ / (ρ0 s)) of the shortest capillary wave the particles resolve
        (wavelength 2 s) [m/s]: Monaghan's c >= 10 v_max for the artificial viscosity, which without
        gravity would otherwise have no speed of sound."""
        return 10.0 * math.sqrt(math.pi * self.sigma / (self.model.rest_density * self.model.spacing))

    def max_dt(self) -> float:
        """:data:`STEP_FACTOR` × :func:`capillary_dt` for the run [s]."""
        return STEP_FACTOR * capillary_dt(self.model.spacing, self.model.rest_density, self.sigma)

    def apply(self, state, lists: NeighborLists, dt: float, a_nonp: wp.array, x_pred: wp.array) -> None:
        """a_nonp += a_st and x_pred += dt² a_st over the step's lists (the normals, then the force)."""
        m, n = self.model, state.particle_count
        self.launcher.launch(akinci_normals, n, [state.x, state.rho, lists, m.mass, self.normal])
        self.launcher.launch(akinci_force, n, [state.x, self.normal, lists, m.mass, m.rest_density, self.gamma, dt,
                                               a_nonp, x_pred])


def build(model, launcher, config: SurfaceTensionConfig | None) -> SurfaceTension | None:
    """The run's surface tension, or ``None`` for ``model = "none"`` (the step then launches nothing for it)."""
    if config is None or config.model == "none":
        return None
    return SurfaceTension(model, launcher, config)
