"""Per-step neighbour lists from ``wp.HashGrid``, and reordering of particles by cell.

Lists have a fixed number of slots per particle: particle i's fluid neighbours are
``fluid[i * fluid_slots + k]`` for ``k < fluid_count[i]`` (self excluded) and its boundary
neighbours ``boundary[i * boundary_slots + k]`` for ``k < boundary_count[i]``. They are
built once per step from hash-grid queries and reused by every loop of the step,
including all PCISPH iterations (list loops run about 6x faster than repeated hash-grid
queries, ``../shared/design/warp_cpu_performance.md``). Kernels receive them as one
:class:`NeighborLists` struct.

Kernels follow :mod:`warp_pcisph.parallel`'s convention (``offset``, ``chunk`` first);
parameters after the ``# outputs`` comment are written.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from .parallel import Launcher
from .sph_kernels import cubic_grad_factor_n, cubic_w_n, kernel_norms

# columns of the list build's per-chunk reduction
NBR_MAX_FLUID = 0
NBR_MAX_BOUNDARY = 1


@wp.struct
class NeighborLists:
    """The step's neighbour lists and the boundary particles they point into.

    ``fluid_grad`` / ``boundary_grad`` hold each pair's kernel-gradient factor g with
    ∇W_ij = (x_i - x_j) g at the step's start positions (:func:`cubic_grad_factor`).
    """

    fluid: wp.array(dtype=wp.int32)
    fluid_grad: wp.array(dtype=wp.float32)
    fluid_count: wp.array(dtype=wp.int32)
    fluid_slots: int
    boundary: wp.array(dtype=wp.int32)
    boundary_grad: wp.array(dtype=wp.float32)
    boundary_count: wp.array(dtype=wp.int32)
    boundary_slots: int
    boundary_x: wp.array(dtype=wp.vec3)
    """Boundary particle centres [m] at the step's start."""
    boundary_x_pred: wp.array(dtype=wp.vec3)
    """Boundary particle centres at the step's end [m], where the density prediction sees them: the
    same array as ``boundary_x`` unless obstacles move (:class:`~warp_pcisph.moving_boundary.MovingBoundary`)."""
    boundary_psi: wp.array(dtype=wp.float32)
    """Boundary particle volumes ψ_b [m^dim]."""
    w_norm: float
    """Normalisation of W for the run's dimension (:func:`~warp_pcisph.sph_kernels.kernel_norms`)."""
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


@wp.kernel
def reorder_by_cell(
    offset: int,
    chunk: int,
    grid: wp.uint64,
    x: wp.array(dtype=wp.vec3),
    v: wp.array(dtype=wp.vec3),
    ids: wp.array(dtype=wp.int32),
    p: wp.array(dtype=wp.float32),
    # outputs
    x_out: wp.array(dtype=wp.vec3),
    v_out: wp.array(dtype=wp.vec3),
    ids_out: wp.array(dtype=wp.int32),
    p_out: wp.array(dtype=wp.float32),
):
    """Gather particles into the hash grid's cell order, carrying the stable id and the last pressure (a warm start reads it)."""
    i = wp.tid() + offset
    src = wp.hash_grid_point_id(grid, i)
    x_out[i] = x[src]
    v_out[i] = v[src]
    ids_out[i] = ids[src]
    p_out[i] = p[src]


@wp.kernel
def compact_kept(
    offset: int,
    chunk: int,
    keep: wp.array(dtype=wp.int32),
    dest: wp.array(dtype=wp.int32),
    x: wp.array(dtype=wp.vec3),
    v: wp.array(dtype=wp.vec3),
    ids: wp.array(dtype=wp.int32),
    p: wp.array(dtype=wp.float32),
    # outputs
    x_out: wp.array(dtype=wp.vec3),
    v_out: wp.array(dtype=wp.vec3),
    ids_out: wp.array(dtype=wp.int32),
    p_out: wp.array(dtype=wp.float32),
):
    """Moves each kept particle (``keep[i]`` = 1) to slot ``dest[i]``, the exclusive prefix sum of ``keep``."""
    i = wp.tid() + offset
    if keep[i] != 0:
        k = dest[i]
        x_out[k] = x[i]
        v_out[k] = v[i]
        ids_out[k] = ids[i]
        p_out[k] = p[i]


def head(a: wp.array, n: int) -> wp.array:
    """The first ``n`` rows of ``a``: ``a`` itself when that is all of it (no view is made)."""
    return a if n == a.shape[0] else a[:n]


class NeighborSearch:
    """Fluid-fluid and fluid-boundary neighbour lists with a fixed number of slots per particle.

    One hash grid holds the fluid particles followed by the boundary particles (the moving ones,
    :attr:`moving`, copied in again at every update), so
    a single query per fluid particle finds both kinds; its cell width equals the support
    radius h, so a query visits 27 cells. The same pass stores each pair's kernel-gradient
    factor and the density. Slots start at ``max_fluid`` / ``max_boundary`` and grow (with a
    reallocation) when a particle has more neighbours; :attr:`grown` counts such events.

    Arrays have ``model.capacity`` rows; the state's first ``active`` particles are searched
    (the boundary points follow them in the grid's point array, moved when the count changes).

    Args:
        model: the :class:`~warp_pcisph.model.Model`.
        launcher: chunked launcher.
        max_fluid: initial fluid neighbour slots (a full lattice has 32 within h = 2 s).
        max_boundary: initial boundary neighbour slots.

    Attributes:
        lists: the :class:`NeighborLists` struct the solver kernels take.
    """

    def __init__(self, model, launcher: Launcher, max_fluid: int = 40, max_boundary: int = 32):
        self.model = model
        self.launcher = launcher
        self.device = model.device
        n = model.capacity
        self.grid = wp.HashGrid(*model.grid_dims, device=self.device)
        self.sort_grid = wp.HashGrid(*model.grid_dims, device=self.device)
        self.points = wp.zeros(n + model.boundary_count, dtype=wp.vec3, device=self.device)
        self._boundary_at = -1
        self._points_view = (n, self.points)
        self._place_boundary(model.fluid_count)
        self.lists = NeighborLists()
        self.lists.fluid_count = wp.zeros(n, dtype=wp.int32, device=self.device)
        self.lists.boundary_count = wp.zeros(n, dtype=wp.int32, device=self.device)
        self.lists.boundary_x = model.boundary_x
        self.lists.boundary_x_pred = model.boundary_x
        self.lists.boundary_psi = model.boundary_psi
        self.lists.w_norm, self.lists.g_norm = kernel_norms(model.dim, model.h)
        self._alloc_lists(n, int(max_fluid), int(max_boundary))
        self.partial = launcher.reduction_array(2)
        self.grown = 0
        self._version = -1
        self.moving: tuple[int, int] | None = None
        """``(first, count)`` of the boundary particles that move (set by the solver): copied from
        ``model.boundary_x`` into the grid's points at every update."""
        # buffers for reordering
        self._x2 = wp.zeros(n, dtype=wp.vec3, device=self.device)
        self._v2 = wp.zeros(n, dtype=wp.vec3, device=self.device)
        self._ids2 = wp.zeros(n, dtype=wp.int32, device=self.device)
        self._p2 = wp.zeros(n, dtype=wp.float32, device=self.device)
        sinks = model.sink_lo.shape[0] > 0
        self.keep = wp.zeros(n if sinks else 0, dtype=wp.int32, device=self.device)
        """Per particle, 1 to keep, 0 when it ended the step in a sink (written by the integration; only with sinks)."""
        self._dest = wp.zeros(n if sinks else 0, dtype=wp.int32, device=self.device)
        self._views: dict = {}

    def _place_boundary(self, n: int) -> wp.array:
        """The grid's points for ``n`` fluid particles: the boundary copied to rows n.. (when n changed), and the view of n + boundary rows."""
        b = self.model.boundary_count
        if n != self._boundary_at:
            if b:
                wp.copy(self.points, self.model.boundary_x, dest_offset=n, count=b)
            self._boundary_at = n
            self._points_view = (n, head(self.points, n + b))
        return self._points_view[1]

    def _head(self, a: wp.array, n: int) -> wp.array:
        """:func:`head`, with the views kept while the count stays (no new view object per step)."""
        if n == a.shape[0]:
            return a
        key = (a.ptr, n)
        view = self._views.get(key)
        if view is None:
            if len(self._views) > 16:
                self._views.clear()
            view = self._views[key] = a[:n]
        return view

    def compact(self, state, removed: int) -> None:
        """Drop the particles flagged in :attr:`keep` (``removed`` of them), keeping the others' order."""
        n = state.particle_count
        wp.utils.array_scan(self._head(self.keep, n), self._head(self._dest, n), inclusive=False)
        self.launcher.launch(compact_kept, n, [self.keep, self._dest, state.x, state.v, state.ids, state.p, self._x2, self._v2, self._ids2, self._p2])
        self._swap(state)
        state.active = n - removed

    def _swap(self, state) -> None:
        state.x, self._x2 = self._x2, state.x
        state.v, self._v2 = self._v2, state.v
        state.ids, self._ids2 = self._ids2, state.ids
        state.p, self._p2 = self._p2, state.p
        state.version += 1

    def reorder(self, state) -> None:
        """Sort the state's particles by grid cell (x, v, ids and p move together)."""
        n = state.particle_count
        self.sort_grid.build(self._head(state.x, n), self.model.h)
        self.launcher.launch(reorder_by_cell, n, [self.sort_grid.id, state.x, state.v, state.ids, state.p, self._x2, self._v2, self._ids2, self._p2])
        self._swap(state)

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
            wp.copy(self.points, m.boundary_x, dest_offset=n + first, src_offset=first, count=count)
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
