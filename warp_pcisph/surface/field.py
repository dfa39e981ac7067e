"""The colour field on sparse blocks: block storage, particle volumes, the splat.

Nodes live in blocks of 8 x 8 x 8; a table over the particles' bounding box (in blocks)
maps block coordinates to a storage slot or -1. Node (i, j, k) of the global lattice is
``slot * 512 + ((i & 7) * 8 + (j & 7)) * 8 + (k & 7)``.
"""

from __future__ import annotations

import math

import numpy as np
import warp as wp

from ..sph.kernels import cubic_w

BLOCK = 8  # nodes per block along each axis
BLOCK_SHIFT = 3
BLOCK_NODES = BLOCK * BLOCK * BLOCK


@wp.func
def _block_slot(i: int, j: int, k: int, table: wp.array(dtype=wp.int32), bdims: wp.vec3i) -> int:
    """Storage slot of the block holding node (i, j, k), or -1 (no block / outside)."""
    slot = int(-1)
    if i >= 0 and j >= 0 and k >= 0:
        bi = i >> 3
        bj = j >> 3
        bk = k >> 3
        if bi < bdims[0] and bj < bdims[1] and bk < bdims[2]:
            slot = table[(bi * bdims[1] + bj) * bdims[2] + bk]
    return slot


@wp.func
def _node_at(i: int, j: int, k: int, table: wp.array(dtype=wp.int32), bdims: wp.vec3i) -> int:
    """Flat storage index of node (i, j, k), or -1 when its block is not stored."""
    slot = _block_slot(i, j, k, table, bdims)
    n = int(-1)
    if slot >= 0:
        n = slot * 512 + (((i & 7) * 8 + (j & 7)) * 8 + (k & 7))
    return n


@wp.func
def _node_coords(n: int, blocks: wp.array(dtype=wp.vec3i)) -> wp.vec3i:
    b = blocks[n >> 9]
    loc = n & 511
    return wp.vec3i(b[0] * 8 + (loc >> 6), b[1] * 8 + ((loc >> 3) & 7), b[2] * 8 + (loc & 7))


@wp.func
def _neighbor(
    n: int, ijk: wp.vec3i, di: int, dj: int, dk: int, table: wp.array(dtype=wp.int32), bdims: wp.vec3i
) -> int:
    """Storage index of node ijk + (di, dj, dk) (offsets 0 or 1), -1 if not stored; in-block fast path."""
    r = int(-1)
    if (ijk[0] & 7) + di < 8 and (ijk[1] & 7) + dj < 8 and (ijk[2] & 7) + dk < 8:
        r = n + di * 64 + dj * 8 + dk
    else:
        r = _node_at(ijk[0] + di, ijk[1] + dj, ijk[2] + dk, table, bdims)
    return r


@wp.func
def _value(m: int, field: wp.array(dtype=wp.vec3)) -> float:
    v = float(0.0)
    if m >= 0:
        v = field[m][0]
    return v


@wp.kernel
def _mark_blocks(
    x: wp.array(dtype=wp.vec3),
    origin: wp.vec3,
    block_width: float,
    reach_lo: float,
    reach_hi: float,
    bdims: wp.vec3i,
    flags: wp.array(dtype=wp.int32),
    keys: wp.array(dtype=wp.int32),
):
    """Flag the blocks a particle's (padded) support overlaps; key = the particle's own block."""
    tid = wp.tid()
    p = x[tid] - origin
    for bi in range(wp.max(int(wp.floor((p[0] - reach_lo) / block_width)), 0),
                    wp.min(int(wp.floor((p[0] + reach_hi) / block_width)), bdims[0] - 1) + 1):
        for bj in range(wp.max(int(wp.floor((p[1] - reach_lo) / block_width)), 0),
                        wp.min(int(wp.floor((p[1] + reach_hi) / block_width)), bdims[1] - 1) + 1):
            for bk in range(wp.max(int(wp.floor((p[2] - reach_lo) / block_width)), 0),
                            wp.min(int(wp.floor((p[2] + reach_hi) / block_width)), bdims[2] - 1) + 1):
                flags[(bi * bdims[1] + bj) * bdims[2] + bk] = 1
    bi = int(wp.floor(p[0] / block_width))
    bj = int(wp.floor(p[1] / block_width))
    bk = int(wp.floor(p[2] / block_width))
    keys[tid] = (bi * bdims[1] + bj) * bdims[2] + bk


@wp.kernel
def _splat(
    offset: int,
    x: wp.array(dtype=wp.vec3),
    speed: wp.array(dtype=float),
    use_speed: int,
    weight: wp.array(dtype=float),
    volume_unit: float,
    origin: wp.vec3,
    cell: float,
    h: float,
    table: wp.array(dtype=wp.int32),
    bdims: wp.vec3i,
    field: wp.array(dtype=wp.vec3),
):
    """Scatter one particle's kernel onto the nodes inside its support.

    Per node: (sum V_j W, sum V_j W |v_j|, sum s^3 W), i.e. the colour field, the
    speed-weighted colour field and the unnormalised colour (the fluid fraction, used
    to keep small drops from being smoothed away). Rows of nodes are clipped to the
    sphere, the block slot is looked up once per 8 nodes, W is the cubic spline in q.

    ``atomic_add`` is atomic on CUDA only; on the CPU it is a plain add, so concurrent CPU
    launches must cover particles whose supports share no node (see :func:`splat_phases`).
    """
    tid = wp.tid() + offset
    q = (x[tid] - origin) / cell  # in cells
    hc = h / cell
    hc2 = hc * hc
    inv_hc2 = 1.0 / hc2
    s = float(0.0)
    if use_speed != 0:
        s = speed[tid]
    norm = 8.0 / (3.14159265358979 * h * h * h)  # the 3D cubic spline's factor
    vw = weight[tid] * norm
    vs = vw * s
    vu = volume_unit * norm
    i0 = wp.max(int(wp.ceil(q[0] - hc)), 0)
    i1 = wp.min(int(wp.floor(q[0] + hc)), bdims[0] * 8 - 1)
    for i in range(i0, i1 + 1):
        dx = float(i) - q[0]
        rx = hc2 - dx * dx
        if rx > 0.0:
            jr = wp.sqrt(rx)
            j0 = wp.max(int(wp.ceil(q[1] - jr)), 0)
            j1 = wp.min(int(wp.floor(q[1] + jr)), bdims[1] * 8 - 1)
            for j in range(j0, j1 + 1):
                dy = float(j) - q[1]
                ry = rx - dy * dy
                if ry > 0.0:
                    kr = wp.sqrt(ry)
                    k0 = wp.max(int(wp.ceil(q[2] - kr)), 0)
                    k1 = wp.min(int(wp.floor(q[2] + kr)), bdims[2] * 8 - 1)
                    rowbase = ((i & 7) * 8 + (j & 7)) * 8
                    tbase = ((i >> 3) * bdims[1] + (j >> 3)) * bdims[2]
                    d2 = (dx * dx + dy * dy) * inv_hc2
                    k = k0
                    while k <= k1:
                        kb = k >> 3
                        kend = wp.min(k1, kb * 8 + 7)
                        slot = table[tbase + kb]
                        if slot >= 0:
                            base = slot * 512 + rowbase - kb * 8
                            for kk in range(k, kend + 1):
                                dz = float(kk) - q[2]
                                q2 = d2 + dz * dz * inv_hc2
                                if q2 < 1.0:
                                    qq = wp.sqrt(q2)
                                    w = float(0.0)
                                    if qq <= 0.5:
                                        w = 6.0 * q2 * (qq - 1.0) + 1.0
                                    else:
                                        a = 1.0 - qq
                                        w = 2.0 * a * a * a
                                    wp.atomic_add(field, base + kk, wp.vec3(vw * w, vs * w, vu * w))
                        k = kend + 1


@wp.kernel
def _particle_weights_chunked(
    offset: int,
    grid: wp.uint64,
    x: wp.array(dtype=wp.vec3),
    h: float,
    volume: float,
    normalize: int,
    weight: wp.array(dtype=float),
):
    """Particle volume V_i: s^3, or with ``normalize`` s^3 / phi_i (phi_i = sum_j s^3 W_ij, fluid only)."""
    i = wp.tid() + offset
    w = volume
    if normalize != 0:
        p = x[i]
        acc = float(0.0)
        query = wp.hash_grid_query(grid, p, h)
        j = int(0)
        while wp.hash_grid_query_next(query, j):
            r = wp.length(p - x[j])
            if r < h:
                acc += cubic_w(r, h)
        w = 1.0 / acc  # acc >= W(0) > 0 (the particle itself)
    weight[i] = w


def splat_phases(slab_of_particle: np.ndarray, slab_width: float, h: float,
                 threads: int) -> list[list[tuple[int, int]]]:
    """Particle ranges (sorted by slab) for the splat: phases of ranges that share no node.

    Groups of whole x-slabs, each group wider than 2 h, in x order; even groups run
    concurrently, then odd ones: a particle writes only nodes within h of itself, so
    groups two apart never meet.
    """
    n = slab_of_particle.shape[0]
    min_slabs = int(math.floor(2.0 * h / slab_width)) + 1
    nslab = int(slab_of_particle[-1]) + 1
    groups = min(2 * threads, nslab // min_slabs)
    if groups < 3:
        return [[(0, n)]]
    # cut at slab boundaries close to equal particle counts, each group >= min_slabs slabs
    counts = np.bincount(slab_of_particle, minlength=nslab)
    cum = np.concatenate([[0], np.cumsum(counts)])
    cuts = [0]
    for g in range(1, groups):
        target = n * g / groups
        s = int(np.searchsorted(cum, target))
        s = max(s, cuts[-1] + min_slabs)
        if s > nslab - min_slabs * (groups - g):
            s = nslab - min_slabs * (groups - g)
        cuts.append(s)
    cuts.append(nslab)
    if any(b - a < min_slabs for a, b in zip(cuts, cuts[1:])):
        return [[(0, n)]]
    rng = [(int(cum[a]), int(cum[b] - cum[a])) for a, b in zip(cuts, cuts[1:])]
    return [rng[0::2], rng[1::2]]
