"""Boundary particles (Akinci et al. 2012): one sampled layer of walls and obstacles, the default boundary model.

N. Akinci, M. Ihmsen, G. Akinci, B. Solenthaler, M. Teschner, "Versatile rigid-fluid coupling
for incompressible SPH", ACM Trans. Graph. 31(4), 2012.

The tank's walls, static obstacle boxes and meshes are sampled into one layer of particles
(:mod:`warp_pcisph.boundary.sampling`, :mod:`warp_pcisph.boundary.mesh_sampling`); each
sample b stands for the fluid volume ψ_b = 1 / Σ_k W_bk of its own set (per rigid set:
:func:`~warp_pcisph.boundary.moving.rigid_volumes`), with the tank's edges and corners scaled
so that fluid filling them starts at rest (:func:`~warp_pcisph.boundary.sampling.tank_corner_factors`).
Samples of moving bodies come after every static one (:attr:`AkinciBoundary.moving_first`)
and are placed every step from their motion (:class:`~warp_pcisph.boundary.moving.MovingBoundary`).

What a sample contributes to fluid particle i (the :class:`~warp_pcisph.boundary.base.Boundary`
functions):

- density: ρ0 Σ_b ψ_b W(x_i − x_b), the samples at the step's end;
- pressure: −κ ρ0 Σ_b ψ_b ((p_i + p_b)/2) / ρ_i² ∇W_ib with p_b = max(p_i − ρ0 g·(x_i − x_b), 0),
  the fluid's pressure extrapolated hydrostatically (Adami, Hu & Adams 2012; ``Scene.boundary.pressure
  = "hydrostatic"``) or mirrored, p_b = p_i (Akinci et al. 2012, eq. 10; ``"mirror"``);
  κ = :func:`~warp_pcisph.boundary.sampling.wall_pressure_gain` makes a flat wall balance
  uniform pressure;
- density rate: ρ0 Σ_b ψ_b (v_i − v_b)·∇W_ib, v_b the moving samples' velocities (0 for static ones);
- friction: only moving bodies, with u_ib = v_i − v_b (Akinci et al. 2012, eq. 11-13; Band
  et al. 2018); static walls are free-slip.
"""

import numpy as np
import warp as wp

from ..sph.kernels import cubic_w_n
from ..sph.neighbors import NeighborLists
from .base import Boundary
from .moving import MovingBoundary, moving_bodies, moving_tally, rigid_volumes
from .sampling import boundary_volumes, sample_boundaries, sample_tank, tank_corner_factors, wall_pressure_gain


@wp.struct
class AkinciData:
    """The samples as the solver kernels see them.

    ``x``: centres at the step's start [m]; ``x_pred``: at the step's end [m] (the same array as ``x``
    unless obstacles move); ``psi``: volumes ψ_b [m^dim]; ``v``: the moving samples' velocities [m/s]
    (index b − ``moving_first``); ``moving_first``: the first moving sample, −1 without moving bodies;
    ``wall_gain``: κ [1]; ``wall_gravity``: g for the hydrostatic boundary pressure, 0 for the mirror [m/s^2].
    """

    x: wp.array(dtype=wp.vec3)
    x_pred: wp.array(dtype=wp.vec3)
    psi: wp.array(dtype=wp.float32)
    v: wp.array(dtype=wp.vec3)
    moving_first: int
    wall_gain: float
    wall_gravity: wp.vec3


@wp.func
def akinci_density(i: int, xi: wp.vec3, rho0: float, nl: NeighborLists, bd: AkinciData):
    """ρ0 Σ_b ψ_b W(|x_i − x_b|) over i's boundary neighbours, the samples at the step's end [kg/m^3]."""
    sb = float(0.0)
    for k in range(nl.boundary_count[i]):
        b = nl.boundary[i * nl.boundary_slots + k]
        sb += bd.psi[b] * cubic_w_n(wp.length(xi - bd.x_pred[b]), nl.h, nl.w_norm)
    return rho0 * sb


@wp.func
def akinci_density_gradients(i: int, xi: wp.vec3, rho0: float, nl: NeighborLists, bd: AkinciData):
    """(D_b, G_b): D_b = Σ_b ρ0 ψ_b ∇W_ib (how x_i moves ρ_i), G_b = κ D_b (how p_i moves x_i through the walls)."""
    sb = wp.vec3(0.0, 0.0, 0.0)
    bslots = nl.boundary_slots
    for k in range(nl.boundary_count[i]):
        b = nl.boundary[i * bslots + k]
        sb += (xi - bd.x[b]) * (nl.boundary_grad[i * bslots + k] * bd.psi[b] * rho0)
    return sb, bd.wall_gain * sb


@wp.func
def akinci_pressure_accel(i: int, xi: wp.vec3, pp: float, inv_ri2: float, rho0: float, nl: NeighborLists,
                          bd: AkinciData):
    """κ ρ0 Σ_b ψ_b ((p_i + p_b)/2) / ρ_i² ∇W_ib [m/s^2] (the solver subtracts it), p_b hydrostatic or mirrored."""
    ab = wp.vec3(0.0, 0.0, 0.0)
    bslots = nl.boundary_slots
    for k in range(nl.boundary_count[i]):
        b = nl.boundary[i * bslots + k]
        d = xi - bd.x[b]
        pb = wp.max(pp - rho0 * wp.dot(bd.wall_gravity, d), 0.0)
        ab += d * (nl.boundary_grad[i * bslots + k] * bd.psi[b] * (0.5 * (pp + pb)))
    return ab * (bd.wall_gain * rho0 * inv_ri2)


@wp.func
def akinci_friction(i: int, xi: wp.vec3, vi: wp.vec3, nu: float, alpha_ch: float, eps: float, nl: NeighborLists,
                    bd: AkinciData):
    """The viscosity and artificial viscosity of moving samples b >= ``moving_first`` [m/s^2] (zero without them).

    The fluid terms of the non-pressure pass with a sample as the neighbour (a sample stands for
    the fluid mass ρ0 ψ_b): Morris 2 ν Σ_b ψ_b u_ib (x_ib · ∇W_ib) / (|x_ib|² + 0.01 h²) and
    Monaghan's Σ_b ψ_b α c h min(u_ib · x_ib, 0) ∇W_ib / (|x_ib|² + 0.01 h²), u_ib = v_i − v_b.
    """
    av = wp.vec3(0.0, 0.0, 0.0)
    aa = wp.vec3(0.0, 0.0, 0.0)
    if bd.moving_first < 0:
        return av
    bslots = nl.boundary_slots
    for k in range(nl.boundary_count[i]):
        b = nl.boundary[i * bslots + k]
        if b >= bd.moving_first:
            d = xi - bd.x[b]
            r2 = wp.dot(d, d)
            u = vi - bd.v[b - bd.moving_first]
            q = nl.boundary_grad[i * bslots + k] * bd.psi[b] / (r2 + eps)
            av += u * (r2 * q)
            aa += d * (q * wp.min(wp.dot(u, d), 0.0))
    return av * (2.0 * nu) + aa * alpha_ch


@wp.func
def akinci_density_rate(i: int, xi: wp.vec3, vi: wp.vec3, rho0: float, nl: NeighborLists, bd: AkinciData):
    """The boundary's part of Dρ_i/Dt, ρ0 Σ_b ψ_b (v_i − v_b)·∇W_ib [kg/m^3/s], v_b = 0 below ``moving_first``."""
    s = float(0.0)
    bslots = nl.boundary_slots
    for k in range(nl.boundary_count[i]):
        b = nl.boundary[i * bslots + k]
        u = vi
        if bd.moving_first >= 0 and b >= bd.moving_first:
            u = vi - bd.v[b - bd.moving_first]
        s += wp.dot(u, xi - bd.x[b]) * (nl.boundary_grad[i * bslots + k] * bd.psi[b])
    return rho0 * s


class AkinciBoundary(Boundary):
    """Walls and obstacles as one layer of boundary particles (see the module doc).

    Attributes:
        positions: every sample's centre at t = 0 [m], (count, 3) float32.
        x: the samples' centres now [m] (moving ones follow their motion).
        psi: ψ_b [m^dim].
        moving_first: index of the first moving sample (= ``count`` without moving bodies).
        bodies: the moving obstacles (:class:`~warp_pcisph.boundary.moving.MovingBody`).
    """

    name = "particles"
    Data = AkinciData
    density = akinci_density
    density_gradients = akinci_density_gradients
    pressure_accel = akinci_pressure_accel
    friction = akinci_friction
    density_rate = akinci_density_rate
    supports_moving = True
    has_samples = True

    def __init__(self, model, scene):
        m, d, s, dim = model, model.device, model.spacing, model.dim
        static = tuple(ob for k, ob in enumerate(m.obstacles) if f"obstacles[{k}]" not in getattr(scene, "motions", {}))
        bx = sample_boundaries(m.tank, static, s, dim, walls=m.container_mesh is None)
        bx = np.concatenate([bx, m.meshes.boundary_points], axis=0)
        first = len(bx)
        bodies = moving_bodies(scene, s, dim, m.meshes, first)
        entries = [m.meshes.moving_entries[k] for k in sorted(m.meshes.moving_entries)]
        super().__init__(model, scene, moving_tally(bodies, entries, d))
        self.moving_first, self.bodies = first, bodies
        bx = np.concatenate([bx] + [b.rest for b in self.bodies], axis=0)
        self.positions = bx
        self.count = int(bx.shape[0])
        self.x = wp.array(bx, dtype=wp.vec3, device=d) if len(bx) else wp.zeros(0, dtype=wp.vec3, device=d)
        if self.bodies:  # each rigid set on its own, so that moving does not change any volume
            self.psi = rigid_volumes(bx, self.moving_first, self.bodies, m.grid_dims, m.h, d, dim)
        else:
            self.psi = boundary_volumes(self.x, m.grid_dims, m.h, d, dim)
        if scene.boundary.corner_volumes and self.count and m.container_mesh is None:
            n_tank = len(sample_tank(m.tank, s, dim))
            psi = self.psi.numpy().astype(np.float64)
            psi[:n_tank] *= tank_corner_factors(m.tank, s, bx[:n_tank], psi[:n_tank], m.rest_density, dim)
            self.psi.assign(psi.astype(np.float32))
        self.sample_x, self.sample_psi, self.sample_slots = self.x, self.psi, 32
        self.mover = (MovingBoundary(self.bodies, dim, d, self.x, self.moving_first, self.tally.moving)
                      if self.bodies else None)
        """Places the moving bodies' samples every step (``None`` in a static scene)."""
        if self.mover is not None:
            self.moving_samples = (self.mover.first, self.mover.count)
        self.data = AkinciData()
        self.data.x = self.x
        self.data.x_pred = self.mover.x_pred if self.mover is not None else self.x
        self.data.psi = self.psi
        self.data.v = self.mover.v if self.mover is not None else wp.zeros(1, dtype=wp.vec3, device=d)
        self.data.moving_first = self.moving_first if self.mover is not None else -1
        self.data.wall_gain = wall_pressure_gain(dim)
        self.data.wall_gravity = m.gravity_wp if scene.boundary.pressure == "hydrostatic" else wp.vec3(0.0, 0.0, 0.0)

    def export_points(self) -> np.ndarray:
        """The static samples' centres [m] (moving bodies are exported as their shapes)."""
        return self.positions[: self.moving_first]

    @property
    def moving(self) -> bool:
        return self.mover is not None

    def place(self, t: float) -> None:
        if self.mover is not None:
            self.mover.place(t)
        self.time = float(t)

    def predict(self, t_end: float, dt: float) -> None:
        if self.mover is not None:
            self.mover.predict(t_end, dt)

    def commit(self) -> None:
        if self.mover is not None:
            self.mover.commit()
            self.time = self.mover.time
