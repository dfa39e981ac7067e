"""Surface tension: a non-pressure acceleration added to the step's prediction.

``Scene.surface_tension`` (:class:`SurfaceTensionConfig`) selects the model by the name of its
reference; ``"none"`` (the default) builds nothing and the step launches no extra kernel.

``"morris2000"``: the continuum surface force (J. U. Brackbill, D. B. Kothe, C. Zemach,
J. Comput. Phys. 100, 1992) in the SPH form of J. P. Morris (Int. J. Numer. Meth. Fluids 33, 2000).
The colour field c (1 in the liquid, 0 outside) has the gradient, pointing into the liquid,

    n_i = Σ_j (m/ρ_j) ∇W_ij  [1/m]  (plus ``wall_wetting`` × Σ_b ψ_b ∇W_ib of the boundary),

the curvature κ_i = −∇·n̂ over the neighbours whose normals are reliable (|n_j| > ε = 0.1/h,
Morris's threshold, raised from his 0.01/h for the lattice noise of a settled interior):

    ∇·n̂_i = d Σ_j (m/ρ_j)(n̂_j − n̂_i)·∇W_ij / Σ_j (m/ρ_j) (−x_ij·∇W_ij)

(d the dimension; the denominator is d for a full neighbourhood and corrects the missing
neighbours at the surface, as Morris's normalisation does), and the force per volume
f_i = σ κ_i n_i, so a_i = σ κ_i n_i / ρ_i. The model's constant is σ itself [N/m]: across the
interface ∫ |n| dn = 1, so the jump in pressure it holds is σκ (the Young–Laplace pressure σ/R
of a 2D drop, 2σ/R of a 3D one).

Walls enter the colour field through the boundary model's ``density_gradients``
(Σ_b ρ0 ψ_b ∇W_ib, divided by ρ0): with ``wall_wetting = 1`` a wall counts as liquid (no
surface along it, the free surface meets it at about 90°), with 0 as gas (the liquid next to it
is a surface and is drawn away from it).

Explicit surface tension limits the step by the capillary waves of the resolution:
Δt ≤ sqrt(ρ s³ / (2π σ)) (Brackbill et al. 1992, eq. 61), :meth:`SurfaceTension.max_dt`.
"""

import functools
import math
from dataclasses import dataclass

import numpy as np
import warp as wp

from ..errors import InputError
from ..util import inputs
from .akinci_tension import akinci_force, akinci_normals, gamma_from_sigma
from ..sph.kernels import cubic_grad_w_np, cubic_w_n, cubic_w_np
from ..sph.neighbors import NeighborLists

MODELS = ("none", "akinci2013", "morris2000")
"""The surface-tension models by the name of their reference (``surface_tension.model``)."""

NORMAL_THRESHOLD = 0.25
"""A normal counts in the curvature when |n| exceeds this share of a flat lattice surface's, I / (2 s) (the
threshold of Morris 2000) [1]."""


@dataclass
class SurfaceTensionConfig:
    """Surface tension (``Scene.surface_tension``; ``--set surface_tension.model=morris2000``).

    Attributes:
        model: ``"none"`` (no surface tension, nothing launched) or ``"morris2000"`` (the continuum
            surface force, Brackbill et al. 1992 in Morris 2000's SPH form).
        sigma: the surface tension coefficient σ [N/m]; water against air at 20 °C is 0.0728.
        wall_wetting: the share of a wall that counts as liquid in the colour field [0, 1]: 1 a wall
            is no surface (the free surface meets it at about 90°), 0 the liquid beside it is drawn away.
    """

    model: str = "none"
    sigma: float = 0.0728
    wall_wetting: float = 1.0

    def validate(self) -> None:
        """Raise :class:`~warp_pcisph.errors.InputError` naming the first bad field (prefixed ``surface_tension.``)."""
        inputs.choice("surface_tension.model", self.model, MODELS)
        inputs.positive("surface_tension.sigma", self.sigma)
        inputs.finite("surface_tension.wall_wetting", self.wall_wetting)
        if not 0.0 <= self.wall_wetting <= 1.0:
            raise InputError(f"surface_tension.wall_wetting: must be in [0, 1], got {self.wall_wetting!r}")


@functools.cache
def flat_surface_integral(dim: int) -> float:
    """I = Σ_layers |n| s through the flat free surface of a lattice of spacing s (h = 2 s) [1].

    The colour gradient n (the module doc) is sampled on the liquid side only, where c falls from 1
    to its value at the outermost layer; dividing the force by I makes δ_s = |n| / I integrate to 1
    across the surface, as the continuum surface force's δ_s does (2D 0.161, 3D 0.153).
    """
    s, h, vol = 1.0, 2.0, 1.0
    side = np.arange(-3, 4, dtype=np.float64)
    lateral = (np.stack(np.meshgrid(side, side), -1).reshape(-1, 2) if dim == 3 else side[:, None])
    layers = np.arange(12)

    def offsets(dz: float) -> np.ndarray:  # x_i - x_j to every particle of a layer dz below i (along the last axis)
        return np.concatenate([lateral, np.full((len(lateral), 1), dz)], axis=1)

    colour = [min(sum(vol * cubic_w_np(np.linalg.norm(offsets(float(k - z)), axis=1), h, dim).sum()
                      for k in layers), 1.0) for z in layers]
    total = 0.0
    for z in range(4):
        n = np.zeros(dim)
        for k in layers:
            d = offsets(float(k - z))
            r = np.linalg.norm(d, axis=1)
            keep = (r > 0) & (r < h)
            n += vol * (colour[k] - colour[z]) * cubic_grad_w_np(d[keep], h, dim).sum(axis=0)
        total += float(np.linalg.norm(n)) * s
    return total


def capillary_dt(spacing: float, rest_density: float, sigma: float) -> float:
    """The capillary step bound sqrt(ρ0 s³ / (2π σ)) [s] (Brackbill et al. 1992)."""
    return math.sqrt(rest_density * spacing**3 / (2.0 * math.pi * sigma))


class SurfaceTension:
    """The surface tension of one run: its kernels and its one per-particle array (allocated once).

    :meth:`apply` runs after the non-pressure pass: it adds a_st to ``a_nonp`` and dt² a_st to the
    predicted positions, so the pressure solve sees it as it sees gravity and viscosity.
    """

    def __init__(self, model, boundary, launcher, config: SurfaceTensionConfig):
        self.model = model
        self.boundary = boundary
        self.launcher = launcher
        self.config = config
        self.sigma = float(config.sigma)
        self.delta_integral = flat_surface_integral(model.dim)
        """Σ |n| s through a flat lattice surface: what the colour gradient holds of the jump 1 → 0 [1]."""
        self.scale = self.sigma / (self.delta_integral * model.rest_density)
        """σ / (I ρ0): a_i = scale κ_i n_i [m^3/s^2]."""
        self.threshold = NORMAL_THRESHOLD * self.delta_integral / (2.0 * model.spacing)
        self.normal = wp.zeros(model.capacity, dtype=wp.vec3, device=model.device)
        """The colour gradient n_i of the last step [1/m] (storage order)."""
        self.kappa = wp.zeros(model.capacity, dtype=wp.float32, device=model.device)
        """The curvature κ_i of the last step [1/m] (storage order)."""
        self._normals, self._curvature, self._force = csf_kernels(type(boundary))
        self.gamma = gamma_from_sigma(self.sigma, model.rest_density, model.h, model.dim)
        """Akinci et al. 2013's γ for σ (:func:`~warp_pcisph.solvers.akinci_tension.gamma_from_sigma`)."""

    def sound_speed(self) -> float:
        """10 × the phase speed sqrt(π σ / (ρ0 s)) of the shortest capillary wave the particles resolve
        (wavelength 2 s) [m/s]: Monaghan's c >= 10 v_max for the artificial viscosity, which without gravity
        would have none."""
        return 10.0 * math.sqrt(math.pi * self.sigma / (self.model.rest_density * self.model.spacing))

    def max_dt(self) -> float:
        """:func:`capillary_dt` for the run [s]."""
        return capillary_dt(self.model.spacing, self.model.rest_density, self.sigma)

    def apply(self, state, lists: NeighborLists, dt: float, a_nonp: wp.array, x_pred: wp.array) -> None:
        """a_nonp += a_st and x_pred += dt² a_st for the step's lists (normals first, then the force)."""
        m, n = self.model, state.particle_count
        if self.config.model == "akinci2013":
            self.launcher.launch(akinci_normals, n, [state.x, state.rho, lists, m.mass, self.normal])
            self.launcher.launch(akinci_force, n, [state.x, state.rho, self.normal, lists, m.mass, m.rest_density,
                                                   self.gamma, dt, a_nonp, x_pred])
            return
        self.launcher.launch(self._normals, n, [state.x, state.rho, lists, self.boundary.data, m.mass,
                                                m.rest_density, self.normal])
        self.launcher.launch(self._curvature, n, [state.x, self.normal, lists, self.threshold, 1.0 / m.h,
                                                  float(m.dim), self.kappa])
        self.launcher.launch(self._force, n, [state.x, self.normal, self.kappa, lists, self.scale, self.threshold, dt,
                                              a_nonp, x_pred])


def build(model, boundary, launcher, config: SurfaceTensionConfig | None) -> SurfaceTension | None:
    """The run's surface tension, or ``None`` for ``model = "none"`` (the step then launches nothing for it)."""
    if config is None or config.model == "none":
        return None
    return SurfaceTension(model, boundary, launcher, config)


@functools.cache
def csf_kernels(boundary_cls):
    """(normals, curvature, force, stress force) kernels for one boundary model class (made once)."""
    Data = boundary_cls.Data

    @wp.kernel(module="unique")
    def csf_normals(offset: int, chunk: int, x: wp.array(dtype=wp.vec3), rho: wp.array(dtype=wp.float32),
                    nl: NeighborLists, bd: Data, mass: float, rho0: float,
                    # outputs
                    normal: wp.array(dtype=wp.vec3)):
        """n_i = Σ_j (m/ρ0) (c_j − c_i) ∇W_ij with c = min(ρ/ρ0, 1) [1/m]."""
        i = wp.tid() + offset
        xi = x[i]
        vol = mass / rho0
        ci = wp.min(rho[i] / rho0, 1.0)
        n = wp.vec3(0.0, 0.0, 0.0)
        slots = nl.fluid_slots
        for k in range(nl.fluid_count[i]):
            j = nl.fluid[i * slots + k]
            cj = wp.min(rho[j] / rho0, 1.0)
            n += (xi - x[j]) * (nl.fluid_grad[i * slots + k] * vol * (cj - ci))
        normal[i] = n

    @wp.kernel(module="unique")
    def csf_curvature(offset: int, chunk: int, x: wp.array(dtype=wp.vec3), normal: wp.array(dtype=wp.vec3),
                      nl: NeighborLists, threshold: float, kappa_max: float, dim: float,
                      # outputs
                      kappa: wp.array(dtype=wp.float32)):
        """κ_i = −∇·n̂ over the neighbours with reliable normals (module doc), within ±``kappa_max`` [1/m]."""
        i = wp.tid() + offset
        ni = normal[i]
        li = wp.length(ni)
        out = float(0.0)
        if li > threshold:
            xi = x[i]
            nhi = ni / li
            div = float(0.0)
            norm = float(0.0)
            slots = nl.fluid_slots
            for k in range(nl.fluid_count[i]):
                j = nl.fluid[i * slots + k]
                nj = normal[j]
                lj = wp.length(nj)
                if lj > threshold:
                    d = xi - x[j]
                    g = nl.fluid_grad[i * slots + k]
                    div += g * wp.dot(nj / lj - nhi, d)
                    norm -= g * wp.dot(d, d)
            if norm > 0.0:
                out = wp.clamp(-dim * div / norm, -kappa_max, kappa_max)
        kappa[i] = out

    @wp.kernel(module="unique")
    def csf_force(offset: int, chunk: int, x: wp.array(dtype=wp.vec3), normal: wp.array(dtype=wp.vec3),
                  kappa: wp.array(dtype=wp.float32), nl: NeighborLists, scale: float, threshold: float, dt: float,
                  # outputs
                  a_nonp: wp.array(dtype=wp.vec3), x_pred: wp.array(dtype=wp.vec3)):
        """a_i = σ κ̄_i n_i / (I ρ0), κ̄ the kernel average of κ over the neighbours with reliable normals;
        added to a_nonp, dt² a_i to x_pred."""
        i = wp.tid() + offset
        ni = normal[i]
        if wp.length(ni) > threshold:
            xi = x[i]
            sw = float(0.0)
            sk = float(0.0)
            slots = nl.fluid_slots
            for k in range(nl.fluid_count[i]):
                j = nl.fluid[i * slots + k]
                if wp.length(normal[j]) > threshold:
                    w = cubic_w_n(wp.length(xi - x[j]), nl.h, nl.w_norm)
                    sw += w
                    sk += w * kappa[j]
            if sw > 0.0:
                a = ni * (scale * sk / sw)
                a_nonp[i] = a_nonp[i] + a
                x_pred[i] = x_pred[i] + a * (dt * dt)

    return csf_normals, csf_curvature, csf_force
