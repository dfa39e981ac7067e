"""Per-step neighbour lists from ``wp.HashGrid``, and reordering of particles by cell."""

from __future__ import annotations

import numpy as np
import warp as wp

from .parallel import Launcher
from .solvers.kernels import NBR_MAX_BOUNDARY, NBR_MAX_FLUID, build_neighbor_lists, reorder_by_cell


class NeighborSearch:
    """Fluid-fluid and fluid-boundary neighbour lists with a fixed number of slots per particle.

    The hash grid's cell width equals the support radius h, so a query visits 27 cells.
    Slots start at ``max_fluid`` / ``max_boundary`` and grow (with a reallocation) when a
    particle has more neighbours; :attr:`grown` counts such events.

    Args:
        model: the :class:`~warp_pcisph.model.Model`.
        launcher: chunked launcher.
        max_fluid: initial fluid neighbour slots (a full lattice has 32 within h = 2 s).
        max_boundary: initial boundary neighbour slots.
    """

    def __init__(self, model, launcher: Launcher, max_fluid: int = 48, max_boundary: int = 48):
        self.model = model
        self.launcher = launcher
        self.device = model.device
        n = model.fluid_count
        self.grid = wp.HashGrid(*model.grid_dims, device=self.device)
        self.max_f = int(max_fluid)
        self.max_b = int(max_boundary)
        self.cnt_f = wp.zeros(n, dtype=wp.int32, device=self.device)
        self.cnt_b = wp.zeros(n, dtype=wp.int32, device=self.device)
        self.nbr_f = wp.zeros(n * self.max_f, dtype=wp.int32, device=self.device)
        self.nbr_b = wp.zeros(max(1, n * self.max_b), dtype=wp.int32, device=self.device)
        self.partial = wp.zeros((launcher.chunks, 2), dtype=wp.float32, device=self.device)
        self.grown = 0
        self.max_fluid_neighbors = 0
        self.max_boundary_neighbors = 0
        self._version = -1
        # buffers for reordering
        self._x2 = wp.zeros(n, dtype=wp.vec3, device=self.device)
        self._v2 = wp.zeros(n, dtype=wp.vec3, device=self.device)
        self._ids2 = wp.zeros(n, dtype=wp.int32, device=self.device)

    def list_args(self) -> list:
        """The neighbour-list arguments every list loop takes, in kernel order."""
        m = self.model
        return [self.nbr_f, self.cnt_f, self.max_f, m.boundary_x, m.boundary_psi, self.nbr_b, self.cnt_b, self.max_b]

    def reorder(self, state) -> None:
        """Sort the state's particles by grid cell (x, v and ids move together)."""
        n = state.particle_count
        self.grid.build(state.x, self.model.h)
        self.launcher.launch(reorder_by_cell, n, [self.grid.id, state.x, state.v, state.ids, self._x2, self._v2, self._ids2])
        state.x, self._x2 = self._x2, state.x
        state.v, self._v2 = self._v2, state.v
        state.ids, self._ids2 = self._ids2, state.ids
        state.version += 1

    def update(self, state) -> None:
        """Build the lists for the state's current positions (skipped when already current)."""
        if self._version == state.version:
            return
        m = self.model
        n = state.particle_count
        self.grid.build(state.x, m.h)
        while True:
            self.partial.zero_()
            self.launcher.launch(
                build_neighbor_lists,
                n,
                [self.grid.id, state.x, m.boundary_grid.id, m.boundary_x, int(m.boundary_count > 0), m.h, self.max_f, self.max_b,
                 self.nbr_f, self.cnt_f, self.nbr_b, self.cnt_b, self.partial],
            )
            counts = self.partial.numpy().max(axis=0)
            need_f, need_b = int(counts[NBR_MAX_FLUID]), int(counts[NBR_MAX_BOUNDARY])
            self.max_fluid_neighbors, self.max_boundary_neighbors = need_f, need_b
            if need_f <= self.max_f and need_b <= self.max_b:
                break
            self._grow(max(need_f, self.max_f), max(need_b, self.max_b), n)
        self._version = state.version

    def _grow(self, need_f: int, need_b: int, n: int) -> None:
        self.grown += 1
        self.max_f = int(np.ceil(need_f * 1.25))
        self.max_b = int(np.ceil(need_b * 1.25))
        self.nbr_f = wp.zeros(n * self.max_f, dtype=wp.int32, device=self.device)
        self.nbr_b = wp.zeros(max(1, n * self.max_b), dtype=wp.int32, device=self.device)
