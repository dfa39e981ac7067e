"""Model (what never changes during a run) and State (what each step changes)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import warp as wp

from .boundary import fill_box, obstacle_layer_box, sample_boundaries, tank_layer_box, wall_pressure_gain
from .frame import Box, SceneGeometry
from .solvers.kernels import compute_boundary_volume
from .sph_kernels import cubic_grad_w_np


def grid_dims(lo, hi, cell: float, cap: int = 128) -> tuple[int, int, int]:
    """Hash grid dimensions covering [lo, hi] with cells of width ``cell``, capped per axis."""
    return tuple(int(min(cap, max(1, math.ceil((hi[d] - lo[d]) / cell) + 1))) for d in range(3))  # type: ignore[return-value]


def prototype_neighbors(spacing: float, h: float) -> np.ndarray:
    """Offsets x_i - x_j [m] of the neighbours of a particle inside a full cubic lattice of ``spacing``."""
    r = int(math.ceil(h / spacing))
    k = np.arange(-r, r + 1, dtype=np.float64) * spacing
    d = np.stack(np.meshgrid(k, k, k, indexing="ij"), axis=-1).reshape(-1, 3)
    dist = np.linalg.norm(d, axis=1)
    return d[(dist > 0) & (dist < h)]


def pcisph_delta_dt2(spacing: float, h: float, mass: float, rest_density: float) -> float:
    """PCISPH scaling factor times Δt^2: δ Δt^2 [m^2] (Solenthaler & Pajarola 2009, eq. 8).

    δ = -1 / (β (-Σ∇W_ij · Σ∇W_ij - Σ ∇W_ij · ∇W_ij)), β = Δt^2 m^2 2 / ρ0^2, evaluated once
    for a prototype particle with a filled neighbourhood (a lattice of the particle spacing)
    and used for every particle. It is stored without Δt so that an adaptive step only
    divides by Δt^2: δ = (δ Δt^2) / Δt^2 [m^2/s^2].
    """
    grads = cubic_grad_w_np(prototype_neighbors(spacing, h), h)
    sum_grad = grads.sum(axis=0)
    denom = -float(sum_grad @ sum_grad) - float(np.einsum("ij,ij->", grads, grads))
    beta_over_dt2 = 2.0 * (mass / rest_density) ** 2
    return -1.0 / (beta_over_dt2 * denom)


class Model:
    """Constants and static arrays of a built scene, on one Warp device.

    Attributes:
        spacing: particle spacing s [m]; particle radius s/2.
        h: support radius 2 s [m].
        mass: fluid particle mass ρ0 s^3 [kg].
        rest_density: ρ0 [kg/m^3].
        fluid_count / boundary_count: particle counts.
        boundary_x: boundary particle centres [m], shape (boundary_count,), vec3.
        boundary_psi: boundary particle volumes ψ_b [m^3], shape (boundary_count,).
        delta_dt2: PCISPH δ Δt^2 [m^2].
        wall_gain: κ, the factor on the boundary pressure term (see
            :func:`~warp_pcisph.boundary.wall_pressure_gain`) [1].
        escape_lo / escape_hi: a fluid particle outside this box (through the tank's
            boundary layer) has left the tank [m].
    """

    def __init__(self, scene, device):
        self.device = device
        self.scene = scene
        s = float(scene.spacing)
        self.spacing = s
        self.h = 2.0 * s
        self.rest_density = float(scene.rest_density)
        self.mass = self.rest_density * s**3
        self.gravity = wp.vec3(*scene.gravity)
        self.viscosity = float(scene.viscosity)
        self.tank: Box = scene.tank
        self.obstacles: tuple[Box, ...] = tuple(scene.obstacles)

        fluid = np.concatenate([fill_box(b, s) for b in scene.fluid_blocks], axis=0)
        self.initial_positions = fluid
        self.fluid_count = int(fluid.shape[0])

        bx = sample_boundaries(self.tank, self.obstacles, s)
        self.boundary_positions = bx
        self.boundary_count = int(bx.shape[0])
        layer = tank_layer_box(self.tank, s)
        self.escape_lo, self.escape_hi = layer.lo, layer.hi
        self.domain_lo = tuple(v - self.h for v in layer.lo)
        self.domain_hi = tuple(v + self.h for v in layer.hi)
        self.grid_dims = grid_dims(self.domain_lo, self.domain_hi, self.h)

        cores = [obstacle_layer_box(ob, s) for ob in self.obstacles]
        self.obstacle_core_lo = wp.array([c.lo for c in cores], dtype=wp.vec3, device=device) if cores else wp.zeros(0, dtype=wp.vec3, device=device)
        self.obstacle_core_hi = wp.array([c.hi for c in cores], dtype=wp.vec3, device=device) if cores else wp.zeros(0, dtype=wp.vec3, device=device)

        self.boundary_x = wp.array(bx, dtype=wp.vec3, device=device)
        self.boundary_psi = wp.zeros(self.boundary_count, dtype=wp.float32, device=device)
        if self.boundary_count:
            grid = wp.HashGrid(*self.grid_dims, device=device)
            grid.build(self.boundary_x, self.h)
            wp.launch(compute_boundary_volume, dim=self.boundary_count, inputs=[grid.id, self.boundary_x, self.h], outputs=[self.boundary_psi], device=device)

        self.delta_dt2 = pcisph_delta_dt2(s, self.h, self.mass, self.rest_density)
        self.wall_gain = wall_pressure_gain()

    @property
    def particle_radius(self) -> float:
        return 0.5 * self.spacing

    def geometry(self, fps: float) -> SceneGeometry:
        return SceneGeometry(
            name=self.scene.name,
            tank=self.tank,
            obstacles=self.obstacles,
            particle_radius=self.particle_radius,
            boundary_positions=self.boundary_positions,
            fps=float(fps),
        )

    def state(self) -> "State":
        """A new state at rest at the sampled initial positions, ids 0..n-1."""
        n = self.fluid_count
        d = self.device
        return State(
            x=wp.array(self.initial_positions, dtype=wp.vec3, device=d),
            v=wp.zeros(n, dtype=wp.vec3, device=d),
            ids=wp.array(np.arange(n, dtype=np.int32), dtype=wp.int32, device=d),
            rho=wp.full(n, self.rest_density, dtype=wp.float32, device=d),
            p=wp.zeros(n, dtype=wp.float32, device=d),
        )


@dataclass
class State:
    """Per-particle arrays that change every step, in storage order (sorted by grid cell).

    Attributes:
        x: positions [m], shape (n,), vec3.
        v: velocities [m/s], shape (n,), vec3.
        ids: stable particle id of each storage slot, shape (n,), int32.
        rho: density at ``x`` [kg/m^3] (valid once computed for the current positions).
        p: pressure of the last pressure solve [Pa].
        version: bumped whenever ``x`` changes, so derived data know when they are stale.
    """

    x: wp.array
    v: wp.array
    ids: wp.array
    rho: wp.array
    p: wp.array
    version: int = 0

    @property
    def particle_count(self) -> int:
        return self.x.shape[0]
