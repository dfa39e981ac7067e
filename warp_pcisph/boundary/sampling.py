"""Sampling of static walls and obstacles into boundary particles (Akinci et al. 2012).

N. Akinci, M. Ihmsen, G. Akinci, B. Solenthaler, M. Teschner, "Versatile rigid-fluid
coupling for incompressible SPH", ACM Trans. Graph. 31(4), 2012.

A fluid particle stands for a cube of side s (the spacing) around its centre, so a fluid
block [lo, hi] holds centres at lo + s/2, lo + 3s/2, ... Each boundary particle's volume
psi_b = 1 / sum_k W_bk is computed on the device (:func:`boundary_volumes`) and
corrects for the uneven sampling at edges and corners.

Where the layer goes: with a single layer sampled at the spacing, Akinci's volumes
over-weight the wall (a plane sum of W is smaller than a volume sum), so a fluid particle
one spacing from the layer has 6.4 % too much density and a tank at rest would start
compressed at every wall. :func:`wall_layer_offset` finds the distance d0 (1.098 s for the
cubic spline with h = 2 s) at which a fluid particle facing a flat wall has exactly the rest
density, and the layer is put d0 - s/2 behind the wall surface (outside the tank, inside an
obstacle), so that fluid filling a box up to its walls starts at rest. Where two or three
walls of the tank meet, the layers overlap and a fluid particle in the edge or corner
started 0.26 % / 0.82 % over-dense; :func:`tank_corner_factors` scales the volumes of the
edge and corner boundary particles so that it starts at rest too.

How the boundary pushes: :class:`BoundaryConfig` (``Scene.boundary``) chooses the pressure
a boundary particle carries, the fluid particle's own (``"mirror"``, Akinci et al. 2012) or
its hydrostatic extrapolation p_b = p_i + ρ0 g·(x_b − x_i) (``"hydrostatic"``, after
Adami, Hu & Adams 2012), used in :func:`~warp_pcisph.solvers.kernels.compute_pressure_accel`.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import warp as wp

from ..errors import InputError
from ..sph.kernels import cubic_grad_w_np, cubic_w_n, cubic_w_np, kernel_norms
from ..util import inputs
from ..util.frame import Box

BOUNDARY_PRESSURES = ("hydrostatic", "mirror")


@dataclass
class BoundaryConfig:
    """How walls and obstacles act on the fluid (``Scene.boundary``)."""

    model: str = "particles"
    """The boundary model, a key of :data:`warp_pcisph.boundary.MODELS`: ``"particles"``, one
    sampled layer of boundary particles (Akinci et al. 2012), or ``"implicit"``, exact kernel
    integrals over the solid (:mod:`warp_pcisph.boundary.implicit`: boxes, moving boxes, static meshes)."""
    pressure: str = "hydrostatic"
    """Pressure of a boundary particle b seen from fluid particle i. ``"hydrostatic"``:
    p_b = max(p_i + ρ0 g·(x_b − x_i), 0), the fluid's pressure extrapolated to b with the
    hydrostatic gradient (Adami, Hu & Adams 2012; Band et al. 2018). ``"mirror"``: p_b = p_i
    (Akinci et al. 2012). With the mirror a wall carries no pressure gradient, so the layer
    of fluid along a vertical wall gets 86.5 % of the support it needs against gravity (a
    lattice sum, docs/validation.md) and a tank at rest turns over in a slow convection cell
    (sinking along the walls); the floor layer gets 51 % and its pressure rises to make up."""
    slip: str = "free"
    """Static walls in the implicit model: ``"free"`` (free slip: pressure only) or ``"no-slip"``
    (the wall viscosity that moving bodies always have). The particle model is free-slip at static walls."""
    corner_volumes: bool = True
    """Scale the volumes of the tank's edge and corner boundary particles so that fluid
    filling the tank's edges and corners starts at the rest density
    (:func:`tank_corner_factors`); False keeps Akinci's volumes there (corner particles start
    0.82 % over-dense, which a PCISPH step removes in one step: a kick growing as 1/Δt)."""

    @classmethod
    def paper(cls, **overrides) -> "BoundaryConfig":
        """Akinci et al. 2012 as published: the mirrored boundary pressure p_b = p_i and Akinci's volumes
        at the tank's edges and corners; the other fields at their defaults unless given."""
        return cls(**{"pressure": "mirror", "corner_volumes": False, **overrides})

    def validate(self) -> None:
        """Raise :class:`InputError` naming the first bad field (prefixed ``boundary.``)."""
        if not isinstance(self.model, str):  # the name is checked against the registry by Scene.validate
            raise InputError(f"boundary.model: expected a model name, got {self.model!r}")
        inputs.choice("boundary.pressure", self.pressure, BOUNDARY_PRESSURES)
        inputs.choice("boundary.slip", self.slip, ("free", "no-slip"))
        if not isinstance(self.corner_volumes, bool):
            raise InputError(f"boundary.corner_volumes: expected True or False, got {self.corner_volumes!r}")


def _axis_samples(a: float, b: float, spacing: float) -> np.ndarray:
    """Evenly spaced samples from a to b (both included), as close to ``spacing`` as divides evenly."""
    length = b - a
    n = int(round(length / spacing))
    if n <= 0:
        return np.array([(a + b) * 0.5])
    return a + np.arange(n + 1) * (length / n)


def sample_box_surface(lo, hi, spacing: float) -> np.ndarray:
    """Points on the surface of the box [lo, hi] at about ``spacing`` apart, shape (m, 3), float32.

    The nodes of the lattice of :func:`_axis_samples` that lie on one of the six faces, in
    lexicographic (x, y, z) order. Built slice by slice along x, so memory is that of the
    surface points, not of the box's volume.
    """
    ax, ay, az = (_axis_samples(float(lo[d]), float(hi[d]), spacing) for d in range(3))
    gy, gz = np.meshgrid(ay, az, indexing="ij")
    if len(ay) <= 2 or len(az) <= 2:
        ring = np.ones(gy.shape, dtype=bool)
    else:
        ring = (gy == ay[0]) | (gy == ay[-1]) | (gz == az[0]) | (gz == az[-1])
    plane = np.stack([gy.ravel(), gz.ravel()], axis=1)
    edge = np.stack([gy[ring], gz[ring]], axis=1)
    parts = []
    for i, x in enumerate(ax):
        yz = plane if (i == 0 or i == len(ax) - 1 or len(ax) <= 2) else edge
        parts.append(np.column_stack([np.full(len(yz), x), yz]))
    return np.concatenate(parts, axis=0).astype(np.float32)


def _axis_count(a: float, b: float, spacing: float) -> int:
    """len(_axis_samples(a, b, spacing)) without building it."""
    q = (b - a) / spacing
    if not np.isfinite(q):
        return 1 << 62
    n = int(round(q))
    return 1 if n <= 0 else n + 1


def surface_sample_count(box: Box, spacing: float, dim: int = 3) -> int:
    """How many points :func:`sample_box_surface` (2D: :func:`sample_rect_outline`) returns for ``box``, computed
    without sampling."""
    n = [_axis_count(float(box.lo[d]), float(box.hi[d]), spacing) for d in range(dim)]
    inner = total = 1
    for k in n:
        inner *= max(k - 2, 0)
        total *= k
    return total - inner


def fill_count(box: Box, spacing: float, dim: int = 3) -> int:
    """How many particles :func:`fill_box` puts in ``box``, computed without filling it."""
    total = 1
    for d in range(dim):
        q = (box.hi[d] - box.lo[d]) / spacing + 1e-6
        total *= int(np.floor(q)) if np.isfinite(q) else 1 << 62
    return total


def sample_rect_outline(lo, hi, spacing: float) -> np.ndarray:
    """2D: points on the outline of the rectangle [lo, hi] (x, y) at about ``spacing`` apart, z = 0; shape (m, 3),
    float32."""
    ax = _axis_samples(float(lo[0]), float(hi[0]), spacing)
    ay = _axis_samples(float(lo[1]), float(hi[1]), spacing)
    gx, gy = np.meshgrid(ax, ay, indexing="ij")
    on = np.zeros(gx.shape, dtype=bool)
    for g, axis in ((gx, ax), (gy, ay)):
        on |= True if len(axis) <= 2 else (g == axis[0]) | (g == axis[-1])
    pts = np.stack([gx[on], gy[on], np.zeros(int(on.sum()))], axis=1)
    return pts.astype(np.float32)


def wall_layer_offset(spacing: float, dim: int = 3) -> float:
    """Distance [m] from a wall surface to its boundary-particle layer.

    Solves, by bisection, rho_fluid(first layer of a half-lattice) + rho0 psi sum_b W(d0) = rho0
    for the layer distance d0 from the first fluid layer (psi from the layer's own sum),
    and returns d0 - s/2: the first fluid layer sits s/2 inside the surface. In 2D the
    lattice is a square one and the wall layer a line.
    """
    return _wall_offset_unit(dim) * spacing


_K = np.arange(-3, 4, dtype=np.float64)  # lattice offsets reaching past h = 2 s
_PX, _PZ = np.meshgrid(_K, _K, indexing="ij")


def _layer(d: float, dim: int) -> np.ndarray:
    """Offsets x_i - x_b from a particle to a flat wall layer of unit spacing at distance d below it (h = 2)."""
    if dim == 3:
        return np.stack([-_PX.ravel(), np.full(_PX.size, d), -_PZ.ravel()], axis=1)
    return np.stack([-_K, np.full(_K.size, d)], axis=1)


def _plane(d: float, dim: int = 3) -> float:
    """Σ W over a flat layer (a line in 2D) of unit spacing at distance d (h = 2)."""
    return float(cubic_w_np(np.linalg.norm(_layer(d, dim), axis=1), 2.0, dim).sum())


def _half_lattice(dim: int, sign: int) -> np.ndarray:
    """Offsets x_i - x_j from a particle to the lattice points on one side of it (sign > 0: y >= 0, < 0: y < 0)."""
    ys = _K[_K >= 0] if sign > 0 else _K[_K < 0]
    grids = np.meshgrid(_K, ys, _K, indexing="ij") if dim == 3 else np.meshgrid(_K, ys, indexing="ij")
    return np.stack([-g.ravel() for g in grids], axis=1)


@lru_cache(maxsize=2)
def _wall_offset_unit(dim: int = 3) -> float:
    # in units of the spacing (s = 1, h = 2), densities in units of rho0 (m = rho0 s^dim)
    h = 2.0
    # first layer of a half-lattice
    own = float(cubic_w_np(np.linalg.norm(_half_lattice(dim, +1), axis=1), h, dim).sum())
    psi = 1.0 / _plane(0.0, dim)  # Akinci volume of a particle in a flat layer
    lo, hi = 1.0, h
    for _ in range(60):  # the wall's share decreases with the distance d on (s, h)
        mid = 0.5 * (lo + hi)
        if own + psi * _plane(mid, dim) > 1.0:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi) - 0.5


@lru_cache(maxsize=2)
def wall_pressure_gain(dim: int = 3) -> float:
    """κ: factor on Akinci's boundary pressure term -m ρ0 ψ_b (p_i/ρ_i²) ∇W_ib [1].

    In a fluid at uniform pressure p the symmetric pressure force on a particle vanishes
    because Σ∇W = 0 over a full neighbourhood. At a wall, the missing fluid neighbours'
    share 2 m (p/ρ²) Σ_missing ∇W must come from the boundary. κ makes the flat-wall layer
    (at :func:`wall_layer_offset`, with Akinci volumes) supply exactly that share, so that
    uniform pressure exerts no net force next to a wall and the wall-adjacent layer carries
    the hydrostatic pressure: with κ = 1 (Akinci et al. 2012, eq. 10, as written) that
    layer needs 1.75x the hydrostatic pressure to hold the water up. κ = 1.754 for the
    cubic spline with h = 2 s in 3D.
    """
    h = 2.0
    d0 = _wall_offset_unit(dim) + 0.5  # layer distance from the first fluid layer
    g_missing = cubic_grad_w_np(_half_lattice(dim, -1), h).sum(axis=0)[1]  # the fluid below the wall
    psi = 1.0 / _plane(0.0, dim)
    g_layer = psi * cubic_grad_w_np(_layer(d0, dim), h).sum(axis=0)[1]
    return float(2.0 * g_missing / g_layer)


def tank_layer_box(tank: Box, spacing: float, dim: int = 3) -> Box:
    """The box through the tank's boundary-particle layer: the inner box grown by :func:`wall_layer_offset`
    (in 2D on x and y only; z stays 0)."""
    s = wall_layer_offset(spacing, dim)
    grow = [s if d < dim else 0.0 for d in range(3)]
    return Box(tuple(v - g for v, g in zip(tank.lo, grow)), tuple(v + g for v, g in zip(tank.hi, grow)))


def obstacle_layer_box(obstacle: Box, spacing: float, dim: int = 3) -> Box:
    """The box through an obstacle's boundary-particle layer: shrunk by :func:`wall_layer_offset` (never inverted)."""
    lo, hi = [], []
    off = wall_layer_offset(spacing, dim)
    for d, (a, b) in enumerate(zip(obstacle.lo, obstacle.hi)):
        s = min(off, 0.5 * (b - a)) if d < dim else 0.0
        lo.append(a + s)
        hi.append(b - s)
    return Box(tuple(lo), tuple(hi))


def sample_boundaries(tank: Box, obstacles, spacing: float, dim: int = 3, walls: bool = True) -> np.ndarray:
    """All boundary particles of a closed box tank and its box obstacles, shape (m, 3), float32 [m].

    3D: one layer on the six faces of each box; 2D: one line on the four edges (z = 0).
    The tank's particles come first (:func:`sample_tank`); ``walls=False`` leaves them out
    (a container mesh holds the water instead).
    """
    sample = sample_box_surface if dim == 3 else sample_rect_outline
    parts = [sample_tank(tank, spacing, dim)] if walls else [np.zeros((0, 3), np.float32)]
    for ob in obstacles:
        parts.append(sample(*_lohi(obstacle_layer_box(ob, spacing, dim)), spacing))
    return np.concatenate(parts, axis=0)


def sample_tank(tank: Box, spacing: float, dim: int = 3) -> np.ndarray:
    """The boundary particles of the tank's six walls (2D: four edges), shape (m, 3), float32 [m]."""
    sample = sample_box_surface if dim == 3 else sample_rect_outline
    return sample(*_lohi(tank_layer_box(tank, spacing, dim)), spacing)


def _lohi(box: Box):
    return box.lo, box.hi


def fill_box(box: Box, spacing: float, dim: int = 3) -> np.ndarray:
    """Fluid particle centres filling ``box`` on a cubic (2D: square) lattice: lo + (k + 1/2) s; shape (n, 3), float32.

    The count per axis is floor(L / s) (with a 1e-6 relative slack), so every particle's
    cube lies inside the box. In 2D the particles lie at z = 0.
    """
    axes = []
    for d in range(dim):
        length = box.hi[d] - box.lo[d]
        n = int(np.floor(length / spacing + 1e-6))
        axes.append(box.lo[d] + (np.arange(n) + 0.5) * spacing)
    if dim == 2:
        axes.append(np.zeros(1))
    gx, gy, gz = np.meshgrid(*axes, indexing="ij")
    return np.stack([gx.ravel(), gy.ravel(), gz.ravel()], axis=1).astype(np.float32)


@wp.kernel
def compute_boundary_volume(
    grid: wp.uint64,
    xb: wp.array(dtype=wp.vec3),
    h: float,
    norm: float,
    # outputs
    psi_b: wp.array(dtype=wp.float32),
):
    """psi_b = 1 / sum_k W_bk over boundary neighbours, self included (Akinci et al. 2012) [m^dim]."""
    b = wp.tid()
    xi = xb[b]
    s = float(0.0)
    query = wp.hash_grid_query(grid, xi, h)
    k = int(0)
    while wp.hash_grid_query_next(query, k):
        s += cubic_w_n(wp.length(xi - xb[k]), h, norm)
    psi_b[b] = 1.0 / s


def boundary_volumes(xb: wp.array, grid_dims: tuple[int, int, int], h: float, device, dim: int = 3) -> wp.array:
    """Akinci volumes ψ_b [m^dim] of the boundary particles ``xb`` (support radius ``h`` [m])."""
    psi = wp.zeros(xb.shape[0], dtype=wp.float32, device=device)
    if xb.shape[0]:
        grid = wp.HashGrid(*grid_dims, device=device)
        grid.build(xb, h)
        wp.launch(compute_boundary_volume, dim=xb.shape[0], inputs=[grid.id, xb, h, kernel_norms(dim, h)[0]],
                  outputs=[psi], device=device)
    return psi


def _bisect_factor(density, rest_density: float) -> float:
    """The factor f in [0, 1] with density(f) = rest_density (density grows with f); 1 if already <= rest."""
    if density(1.0) <= rest_density:
        return 1.0
    lo, hi = 0.0, 1.0
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        if density(mid) > rest_density:
            hi = mid
        else:
            lo = mid
    return 0.5 * (lo + hi)


def tank_corner_factors(tank: Box, spacing: float, xb: np.ndarray, psi: np.ndarray, rest_density: float,
                        dim: int = 3) -> np.ndarray:
    """Factors on the volumes ψ_b of the tank's boundary particles ``xb`` [1], shape (len(xb),).

    A boundary particle lies on a face, an edge (two coordinates on the layer box's
    extremes) or a corner (three) of the layer box. For each edge direction, the factor on
    that edge's particles is solved (bisection) so that a fluid particle of the filled
    lattice at the middle of the edge, s/2 from both walls, has the rest density; then the
    corners' factor for the corner particle at s/2 from three walls (2D: two). Faces keep 1 (the
    layer offset already makes them exact). Densities are numpy sums with the cubic spline.
    """
    s = float(spacing)
    h = 2.0 * s
    layer = tank_layer_box(tank, s, dim)
    xb = np.asarray(xb, dtype=np.float64)
    lo_l, hi_l = np.asarray(layer.lo), np.asarray(layer.hi)
    ext = ((np.abs(xb - lo_l) < 1e-4 * s) | (np.abs(xb - hi_l) < 1e-4 * s))[:, :dim]
    kinds = ext.sum(axis=1)
    factors = np.ones(len(xb))
    lo = np.asarray(tank.lo, dtype=np.float64)
    hi = np.asarray(tank.hi, dtype=np.float64)
    mass = rest_density * s**dim

    def density_at(x, f):
        axes = []  # the tank's fluid lattice lo + (k + 1/2) s, within h of x
        for a in range(dim):
            n = int(np.floor((hi[a] - lo[a]) / s + 1e-6))
            k = np.arange(max(0, int((x[a] - h - lo[a]) / s) - 1), min(n, int((x[a] + h - lo[a]) / s) + 2))
            axes.append(lo[a] + (k + 0.5) * s)
        if dim == 2:
            axes.append(np.zeros(1))
        fluid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
        rf = np.linalg.norm(fluid - x, axis=1)
        rb = np.linalg.norm(xb - x, axis=1)
        return mass * cubic_w_np(rf, h, dim).sum() + rest_density * (psi * f * cubic_w_np(rb, h, dim)).sum()

    for d in range(3 if dim == 3 else 0):  # edges parallel to axis d (3D only: 2D walls meet at corners)
        sel = (kinds == 2) & ~ext[:, d]
        if not sel.any():
            continue
        probe = lo + 0.5 * s
        probe[d] = 0.5 * (lo[d] + hi[d])
        factors[sel] = _bisect_factor(lambda f: density_at(probe, np.where(sel, f, factors)), rest_density)
    corner = kinds == dim
    if corner.any():
        probe = lo + 0.5 * s
        if dim == 2:
            probe[2] = 0.0
        factors[corner] = _bisect_factor(lambda f: density_at(probe, np.where(corner, f, factors)), rest_density)
    return factors
