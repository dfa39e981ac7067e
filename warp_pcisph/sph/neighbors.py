"""Per-step neighbour lists from ``wp.HashGrid``, and reordering of particles by cell.

Lists have a fixed number of slots per particle: particle i's fluid neighbours are
``fluid[i * fluid_slots + k]`` for ``k < fluid_count[i]`` (self excluded) and its boundary
neighbours ``boundary[i * boundary_slots + k]`` for ``k < boundary_count[i]``. They are
built once per step from hash-grid queries and reused by every loop of the step,
including all PCISPH iterations (list loops run about 6x faster than repeated hash-grid
queries: docs/performance.md, "Warp on the CPU"). Kernels receive them as one
:class:`NeighborLists` struct.

Kernels follow :mod:`warp_pcisph.sph.launcher`'s convention (``offset``, ``chunk`` first);
parameters after the ``# outputs`` comment are written.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from .kernels import cubic_grad_factor_n, cubic_w_n, kernel_norms
from .launcher import Launcher
from .state import head

# columns of the list build's per-chunk reduction
NBR_MAX_FLUID = 0
NBR_MAX_BOUNDARY = 1


@wp.struct
class NeighborLists:
    """The step's neighbour lists: fluid neighbours, and the boundary samples hashed with them.

    ``boundary[...]`` indexes the boundary model's samples (:attr:`~warp_pcisph.boundary.base.Boundary.sample_x`);
    a model without samples has none. ``fluid_grad`` / ``boundary_grad`` hold each pair's kernel-gradient factor g with
    ∇W_ij = (x_i - x_j) g at the step's start positions (:func:`~warp_pcisph.sph.kernels.cubic_grad_factor_n`).
    """

    fluid: wp.array(dtype=wp.int32)
    fluid_grad: wp.array(dtype=wp.float32)
    fluid_count: wp.array(dtype=wp.int32)
    fluid_slots: int
    boundary: wp.array(dtype=wp.int32)
    boundary_grad: wp.array(dtype=wp.float32)
    boundary_count: wp.array(dtype=wp.int32)
    boundary_slots: int
    boundary_psi: wp.array(dtype=wp.float32)
    """Volume ψ_b of each boundary sample [m^dim] (the boundary model's
    :attr:`~warp_pcisph.boundary.base.Boundary.sample_psi`)."""
    h: float
    """Support radius [m]."""
    w_norm: float
    """Normalisation of W for the run's dimension (:func:`~warp_pcisph.sph.kernels.kernel_norms`)."""
    g_norm: float
    """Normalisation of the gradient factor."""


@wp.kernel
def build_neighbor_lists(
    offset: int,
    chunk: int,
    grid: wp.uint64,
    points: wp.array(dtype=wp.vec3),
    fluid_count: int,
    h: float,
    mass: float,
    rho0: float,
    # outputs
    nl: NeighborLists,
    rho: wp.array(dtype=wp.float32),
    partial: wp.array2d(dtype=wp.float32),
):
    """One hash-grid query over fluid and boundary points (``points`` = fluid then boundary).

    Writes both lists with each pair's gradient factor and the density
    rho_i = m W(0) + sum_j m W_ij + rho0 sum_b psi_b W_ib (Akinci et al. 2012) [kg/m^3];
    reduces the largest neighbour counts (a count above the slots means the lists must grow).
    """
    i = wp.tid() + offset
    xi = points[i]
    h2 = h * h
    n = int(0)
    nb = int(0)
    wf = cubic_w_n(0.0, h, nl.w_norm)
    wb = float(0.0)
    max_f = nl.fluid_slots
    max_b = nl.boundary_slots
    query = wp.hash_grid_query(grid, xi, h)
    j = int(0)
    while wp.hash_grid_query_next(query, j):
        if j != i:
            d = xi - points[j]
            r2 = wp.dot(d, d)
            if r2 < h2:
                r = wp.sqrt(r2)
                if j < fluid_count:
                    if n < max_f:
                        nl.fluid[i * max_f + n] = j
                        nl.fluid_grad[i * max_f + n] = cubic_grad_factor_n(r, h, nl.g_norm)
                    n += 1
                    wf += cubic_w_n(r, h, nl.w_norm)
                else:
                    b = j - fluid_count
                    if nb < max_b:
                        nl.boundary[i * max_b + nb] = b
                        nl.boundary_grad[i * max_b + nb] = cubic_grad_factor_n(r, h, nl.g_norm)
                    nb += 1
                    wb += nl.boundary_psi[b] * cubic_w_n(r, h, nl.w_norm)
    nl.fluid_count[i] = wp.min(n, max_f)
    nl.boundary_count[i] = wp.min(nb, max_b)
    rho[i] = mass * wf + rho0 * wb
    wp.atomic_max(partial, chunk, NBR_MAX_FLUID, float(n))
    wp.atomic_max(partial, chunk, NBR_MAX_BOUNDARY, float(nb))


class NeighborSearch:
    """Fluid-fluid and fluid-boundary neighbour lists with a fixed number of slots per particle.

    One hash grid holds the fluid particles followed by the boundary model's samples (the moving
    ones, :attr:`moving`, copied in again at every update), so a single query per fluid particle
    finds both kinds; its cell width equals the support radius h, so a query visits 27 cells.
    The same pass stores each pair's kernel-gradient factor and the density. Slots start at
    ``max_fluid`` / ``boundary.sample_slots`` and grow (with a reallocation) when a particle has
    more neighbours; :attr:`grown` counts such events.

    Arrays have ``model.capacity`` rows; the state's first ``active`` particles are searched
    (the samples follow them in the grid's point array, moved when the count changes).

    Args:
        model: the :class:`~warp_pcisph.sim.model.Model`.
        boundary: the :class:`~warp_pcisph.boundary.base.Boundary` (its samples, if any).
        launcher: chunked launcher.
        max_fluid: initial fluid neighbour slots (a full lattice has 32 within h = 2 s).

    Attributes:
        lists: the :class:`NeighborLists` struct the solver kernels take.
    """

    def __init__(self, model, boundary, launcher: Launcher, max_fluid: int = 40):
        self.model = model
        self.launcher = launcher
        self.device = model.device
        n = model.capacity
        self.samples = boundary.sample_x
        self.sample_count = int(self.samples.shape[0])
        self.grid = wp.HashGrid(*model.grid_dims, device=self.device)
        self.sort_grid = wp.HashGrid(*model.grid_dims, device=self.device)
        self.points = wp.zeros(n + self.sample_count, dtype=wp.vec3, device=self.device)
        self._boundary_at = -1
        self._points_view = (n, self.points)
        self._place_boundary(model.fluid_count)
        self.lists = NeighborLists()
        self.lists.fluid_count = wp.zeros(n, dtype=wp.int32, device=self.device)
        self.lists.boundary_count = wp.zeros(n, dtype=wp.int32, device=self.device)
        self.lists.boundary_psi = boundary.sample_psi
        self.lists.h = model.h
        self.lists.w_norm, self.lists.g_norm = kernel_norms(model.dim, model.h)
        self._alloc_lists(n, int(max_fluid), int(boundary.sample_slots))
        self.partial = launcher.reduction_array(2)
        self.grown = 0
        self._version = -1
        self.moving: tuple[int, int] | None = boundary.moving_samples
        """``(first, count)`` of the samples that move: copied from the boundary's samples into the grid's points at
        every update."""
        self._views: dict = {}

    def _place_boundary(self, n: int) -> wp.array:
        """The grid's points for ``n`` fluid particles: the samples copied to rows n.. (when n changed), and the view of
        n + sample rows."""
        b = self.sample_count
        if n != self._boundary_at:
            if b:
                wp.copy(self.points, self.samples, dest_offset=n, count=b)
            self._boundary_at = n
            self._points_view = (n, head(self.points, n + b))
        return self._points_view[1]

    def head(self, a: wp.array, n: int) -> wp.array:
        """The first ``n`` rows of ``a`` (:func:`~warp_pcisph.sph.state.head`), with the views kept while the count
        stays (no new view object per step)."""
        if n == a.shape[0]:
            return a
        key = (a.ptr, n)
        view = self._views.get(key)
        if view is None:
            if len(self._views) > 16:
                self._views.clear()
            view = self._views[key] = a[:n]
        return view

    def reorder(self, state) -> None:
        """Sort the state's particles by grid cell (every permuted field of the state moves)."""
        self.sort_grid.build(self.head(state.x, state.particle_count), self.model.h)
        state.gather(self.sort_grid, self.launcher)

    def update(self, state) -> bool:
        """Build the lists and the density ``state.rho`` for the current positions.

        Returns False (and does nothing) when they are already current.
        """
        if self._version == state.version:
            return False
        m = self.model
        n = state.particle_count
        points = self._place_boundary(n)
        if n:
            wp.copy(self.points, state.x, count=n)
        if self.moving is not None:  # where the boundary now starts: row n
            first, count = self.moving
            wp.copy(self.points, self.samples, dest_offset=n + first, src_offset=first, count=count)
        self.grid.build(points, m.h)
        while True:
            self.partial.zero_()
            self.launcher.launch(
                build_neighbor_lists,
                n,
                [self.grid.id, points, n, m.h, m.mass, m.rest_density, self.lists, state.rho, self.partial],
            )
            counts = self.partial.numpy().max(axis=0)
            need_f, need_b = int(counts[NBR_MAX_FLUID]), int(counts[NBR_MAX_BOUNDARY])
            if need_f <= self.lists.fluid_slots and need_b <= self.lists.boundary_slots:
                break
            self.grown += 1
            grow_f = max(need_f, self.lists.fluid_slots)
            grow_b = max(need_b, self.lists.boundary_slots)
            self._alloc_lists(m.capacity, int(np.ceil(grow_f * 1.25)), int(np.ceil(grow_b * 1.25)))
        self._version = state.version
        return True

    def _alloc_lists(self, n: int, max_f: int, max_b: int) -> None:
        d = self.device
        nl = self.lists
        nl.fluid_slots = max_f
        nl.boundary_slots = max_b
        nl.fluid = wp.zeros(max(1, n * max_f), dtype=wp.int32, device=d)
        nl.fluid_grad = wp.zeros(max(1, n * max_f), dtype=wp.float32, device=d)
        nl.boundary = wp.zeros(max(1, n * max_b), dtype=wp.int32, device=d)
        nl.boundary_grad = wp.zeros(max(1, n * max_b), dtype=wp.float32, device=d)
