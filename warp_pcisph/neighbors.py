"""Per-step neighbour lists from ``wp.HashGrid``, and reordering of particles by cell."""

from __future__ import annotations

import numpy as np
import warp as wp

from .parallel import Launcher
from .solvers.kernels import NBR_MAX_BOUNDARY, NBR_MAX_FLUID, build_neighbor_lists, reorder_by_cell


class NeighborSearch:
    """Fluid-fluid and fluid-boundary neighbour lists with a fixed number of slots per particle.

    One hash grid holds the fluid particles followed by the (static) boundary particles, so
    a single query per fluid particle finds both kinds; its cell width equals the support
    radius h, so a query visits 27 cells. The same pass stores each pair's kernel-gradient
    factor and the density. Slots start at ``max_fluid`` / ``max_boundary`` and grow (with a
    reallocation) when a particle has more neighbours; :attr:`grown` counts such events.

    Args:
        model: the :class:`~warp_pcisph.model.Model`.
        launcher: chunked launcher.
        max_fluid: initial fluid neighbour slots (a full lattice has 32 within h = 2 s).
        max_boundary: initial boundary neighbour slots.
    """

    def __init__(self, model, launcher: Launcher, max_fluid: int = 40, max_boundary: int = 32):
        self.model = model
        self.launcher = launcher
        self.device = model.device
        n = model.fluid_count
        self.grid = wp.HashGrid(*model.grid_dims, device=self.device)
        self.sort_grid = wp.HashGrid(*model.grid_dims, device=self.device)
        self.points = wp.zeros(n + model.boundary_count, dtype=wp.vec3, device=self.device)
        if model.boundary_count:
            wp.copy(self.points, model.boundary_x, dest_offset=n)
        self.max_f = int(max_fluid)
        self.max_b = int(max_boundary)
        self.cnt_f = wp.zeros(n, dtype=wp.int32, device=self.device)
        self.cnt_b = wp.zeros(n, dtype=wp.int32, device=self.device)
        self._alloc_lists(n)
        self.partial = launcher.reduction_array(2)
        self.grown = 0
        self.max_fluid_neighbors = 0
        self.max_boundary_neighbors = 0
        self._version = -1
        # buffers for reordering
        self._x2 = wp.zeros(n, dtype=wp.vec3, device=self.device)
        self._v2 = wp.zeros(n, dtype=wp.vec3, device=self.device)
        self._ids2 = wp.zeros(n, dtype=wp.int32, device=self.device)

    def list_args(self) -> list:
        """The neighbour-list arguments of the density loops, in kernel order."""
        m = self.model
        return [self.nbr_f, self.cnt_f, self.max_f, m.boundary_x, m.boundary_psi, self.nbr_b, self.cnt_b, self.max_b]

    def force_args(self) -> list:
        """The neighbour-list arguments of the force loops (with gradient factors), in kernel order."""
        m = self.model
        return [self.nbr_f, self.gf_f, self.cnt_f, self.max_f, m.boundary_x, m.boundary_psi, self.nbr_b, self.gf_b, self.cnt_b, self.max_b]

    def reorder(self, state) -> None:
        """Sort the state's particles by grid cell (x, v and ids move together)."""
        n = state.particle_count
        self.sort_grid.build(state.x, self.model.h)
        self.launcher.launch(reorder_by_cell, n, [self.sort_grid.id, state.x, state.v, state.ids, self._x2, self._v2, self._ids2])
        state.x, self._x2 = self._x2, state.x
        state.v, self._v2 = self._v2, state.v
        state.ids, self._ids2 = self._ids2, state.ids
        state.version += 1

    def update(self, state) -> bool:
        """Build the lists and the density ``state.rho`` for the current positions.

        Returns False (and does nothing) when they are already current.
        """
        if self._version == state.version:
            return False
        m = self.model
        n = state.particle_count
        wp.copy(self.points, state.x, count=n)
        self.grid.build(self.points, m.h)
        while True:
            self.partial.zero_()
            self.launcher.launch(
                build_neighbor_lists,
                n,
                [self.grid.id, self.points, n, m.boundary_psi, m.h, m.mass, m.rest_density, self.max_f, self.max_b,
                 self.nbr_f, self.gf_f, self.cnt_f, self.nbr_b, self.gf_b, self.cnt_b, state.rho, self.partial],
            )
            counts = self.partial.numpy().max(axis=0)
            need_f, need_b = int(counts[NBR_MAX_FLUID]), int(counts[NBR_MAX_BOUNDARY])
            self.max_fluid_neighbors, self.max_boundary_neighbors = need_f, need_b
            if need_f <= self.max_f and need_b <= self.max_b:
                break
            self._grow(max(need_f, self.max_f), max(need_b, self.max_b), n)
        self._version = state.version
        return True

    def _alloc_lists(self, n: int) -> None:
        d = self.device
        self.nbr_f = wp.zeros(max(1, n * self.max_f), dtype=wp.int32, device=d)
        self.gf_f = wp.zeros(max(1, n * self.max_f), dtype=wp.float32, device=d)
        self.nbr_b = wp.zeros(max(1, n * self.max_b), dtype=wp.int32, device=d)
        self.gf_b = wp.zeros(max(1, n * self.max_b), dtype=wp.float32, device=d)

    def _grow(self, need_f: int, need_b: int, n: int) -> None:
        self.grown += 1
        self.max_f = int(np.ceil(need_f * 1.25))
        self.max_b = int(np.ceil(need_b * 1.25))
        self._alloc_lists(n)
