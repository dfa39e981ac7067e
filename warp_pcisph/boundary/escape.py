"""The per-step escape test of closed meshes with ``wp.Mesh``: a labelled grid per mesh, and the query near its surface.

The escape tally runs every step for every particle, and a closest-point query with an
unbounded radius costs ~5 µs, so each closed mesh gets a grid of cells of one spacing labelled
once at build time: deep inside, deep outside (both certain for any point of the cell), or
near the surface, where the kernel asks the mesh with a radius of a few spacings (~0.35 µs).
The labels come from blocks of 8^3 cells first, so the build's unbounded queries grow with
the surface, not the volume (a 2,048-triangle sphere at s = 5 mm: 636k cells in 0.49 s
instead of 2.7 s). Inside tests use ``wp.mesh_query_point_sign_normal`` (watertight,
consistently oriented meshes: :func:`warp_pcisph.geometry.meshes.place` checks it).
"""

from __future__ import annotations

import math

import numpy as np
import warp as wp

from ..geometry.meshes import TriMesh

FAR = 1.0e6
CELL = 1.0
"""Cell size of the escape grid in spacings."""
BLOCK = 8
"""Cells per block edge of the escape grid's first, coarse labelling."""
LABEL_OUTSIDE, LABEL_INSIDE, LABEL_NEAR = 0, 1, 2


@wp.struct
class MeshTally:
    """What the step tally needs to tell whether a particle left the water's side of each closed mesh.

    Per mesh ``k``: ``ids[k]`` (a ``wp.Mesh``), ``container[k]`` (1: the water belongs inside,
    0: an obstacle, the water belongs outside), ``depth[k]`` (the layer offset [m]: a particle
    counts as escaped once it is more than this far on the wrong side), a grid of cells
    (``lo[k]`` [m], ``cell[k]`` [m], ``dims[k]``, labels from ``start[k]`` in ``labels``) and
    ``band[k]``, the query radius for cells near the surface [m].
    """

    ids: wp.array(dtype=wp.uint64)
    container: wp.array(dtype=wp.int32)
    depth: wp.array(dtype=float)
    band: wp.array(dtype=float)
    lo: wp.array(dtype=wp.vec3)
    cell: wp.array(dtype=float)
    dims: wp.array(dtype=wp.vec3i)
    start: wp.array(dtype=wp.int32)
    labels: wp.array(dtype=wp.int8)


@wp.func
def mesh_escaped_one(x: wp.vec3, mt: MeshTally, k: int) -> bool:
    """True when ``x`` is deeper than the layer on the wrong side of mesh ``k`` (inside an obstacle, outside the
    container)."""
    rel = (x - mt.lo[k]) / mt.cell[k]
    n = mt.dims[k]
    i = int(wp.floor(rel[0]))
    j = int(wp.floor(rel[1]))
    iz = int(wp.floor(rel[2]))
    label = int(LABEL_OUTSIDE)
    if i >= 0 and j >= 0 and iz >= 0 and i < n[0] and j < n[1] and iz < n[2]:
        label = int(mt.labels[mt.start[k] + (i * n[1] + j) * n[2] + iz])
    inside = label == LABEL_INSIDE
    deep = label != LABEL_NEAR
    if not deep:
        q = wp.mesh_query_point_sign_normal(mt.ids[k], x, mt.band[k])
        if q.result:
            deep = wp.length(x - wp.mesh_eval_position(mt.ids[k], q.face, q.u, q.v)) > mt.depth[k]
            inside = q.sign < 0.0
    return deep and inside != (mt.container[k] == 1)


@wp.func
def mesh_escaped(x: wp.vec3, mt: MeshTally) -> bool:
    """True when ``x`` is deeper than the layer inside an obstacle mesh or outside the container mesh."""
    out = bool(False)
    for k in range(mt.ids.shape[0]):
        if mesh_escaped_one(x, mt, k):
            out = True
    return out


@wp.func
def _classify(mesh: wp.uint64, c: wp.vec3, near: float) -> int:
    """LABEL_NEAR within ``near`` [m] of the surface, else which side ``c`` is on (no face at all: outside)."""
    label = int(LABEL_OUTSIDE)
    q = wp.mesh_query_point_sign_normal(mesh, c, float(FAR))
    if q.result:
        if wp.length(c - wp.mesh_eval_position(mesh, q.face, q.u, q.v)) <= near:
            label = LABEL_NEAR
        elif q.sign < 0.0:
            label = LABEL_INSIDE
    return label


@wp.kernel
def _label_blocks(mesh: wp.uint64, lo: wp.vec3, size: float, dims: wp.vec3i, reach: float,
                  labels: wp.array(dtype=wp.int8)):
    # a block of BLOCK^3 cells whose centre is farther than reach from the surface lies wholly on one side
    t = wp.tid()
    iz = t % dims[2]
    j = (t // dims[2]) % dims[1]
    i = t // (dims[1] * dims[2])
    labels[t] = wp.int8(_classify(mesh, lo + size * wp.vec3(float(i) + 0.5, float(j) + 0.5, float(iz) + 0.5), reach))


@wp.kernel
def _label_cells(mesh: wp.uint64, lo: wp.vec3, cell: float, dims: wp.vec3i, near: float,
                 blocks: wp.array(dtype=wp.int8), bdims: wp.vec3i, labels: wp.array(dtype=wp.int8)):
    t = wp.tid()
    iz = t % dims[2]
    j = (t // dims[2]) % dims[1]
    i = t // (dims[1] * dims[2])
    label = int(blocks[((i // BLOCK) * bdims[1] + j // BLOCK) * bdims[2] + iz // BLOCK])
    if label == LABEL_NEAR:  # only cells of blocks near the surface ask the mesh
        label = _classify(mesh, lo + cell * wp.vec3(float(i) + 0.5, float(j) + 0.5, float(iz) + 0.5), near)
    labels[t] = wp.int8(label)


def label_grid(mesh: TriMesh, wmesh: wp.Mesh, spacing: float, depth: float, device):
    """(lo, cell, dims, labels, band) of a mesh's escape grid: cells of ``CELL`` spacings over its box grown by
    depth + 2 cells, labelled deep inside, deep outside or near (within half a cell diagonal + depth of the surface).

    Cells are labelled by blocks of ``BLOCK``^3 first, so the unbounded queries scale with the surface, not the volume.
    """
    cell = float(spacing) * CELL
    lo = np.asarray(mesh.lo) - (depth + 2 * cell)
    dims = np.ceil((np.asarray(mesh.hi) + depth + 2 * cell - lo) / cell).astype(int)
    r_cell = 0.5 * math.sqrt(3.0) * cell
    bdims = (dims + BLOCK - 1) // BLOCK
    blocks = wp.zeros(int(bdims.prod()), dtype=wp.int8, device=device)
    wp.launch(_label_blocks, dim=int(bdims.prod()), inputs=[wmesh.id, wp.vec3(*lo), cell * BLOCK,
              wp.vec3i(*bdims.tolist()), r_cell * BLOCK + depth + r_cell], outputs=[blocks], device=device)
    labels = wp.zeros(int(dims.prod()), dtype=wp.int8, device=device)
    wp.launch(_label_cells, dim=int(dims.prod()), inputs=[wmesh.id, wp.vec3(*lo), cell, wp.vec3i(*dims.tolist()),
              r_cell + depth, blocks, wp.vec3i(*bdims.tolist())], outputs=[labels], device=device)
    return lo, cell, dims, labels.numpy(), 2.0 * r_cell + depth + 1e-3 * cell


def mesh_tally(entries, device) -> MeshTally:
    """A :class:`MeshTally` of ``entries``: ``(wmesh, container, depth, label_grid(...))`` tuples (may be empty)."""
    mt = MeshTally()
    mt.ids = wp.array([e[0].id for e in entries], dtype=wp.uint64, device=device)
    mt.container = wp.array([int(e[1]) for e in entries], dtype=wp.int32, device=device)
    mt.depth = wp.array([float(e[2]) for e in entries], dtype=float, device=device)
    grids = [e[3] for e in entries]
    mt.lo = (wp.array([g[0].tolist() for g in grids], dtype=wp.vec3, device=device) if grids
             else wp.zeros(0, dtype=wp.vec3, device=device))
    mt.cell = wp.array([g[1] for g in grids], dtype=float, device=device)
    mt.dims = (wp.array([g[2].tolist() for g in grids], dtype=wp.vec3i, device=device) if grids
               else wp.zeros(0, dtype=wp.vec3i, device=device))
    starts = np.cumsum([0] + [len(g[3]) for g in grids])[:-1]
    mt.start = wp.array(starts.astype(np.int32), dtype=wp.int32, device=device)
    labels = np.concatenate([g[3] for g in grids]) if grids else np.zeros(1, dtype=np.int8)
    mt.labels = wp.array(labels, dtype=wp.int8, device=device)
    mt.band = wp.array([g[4] for g in grids], dtype=float, device=device)
    return mt
