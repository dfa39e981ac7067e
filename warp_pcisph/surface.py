"""Free-surface reconstruction: particle positions -> a closed, smooth triangle mesh.

Pipeline (Warp kernels on the reconstructor's device; the host reads a few counts per
frame to size the outputs):

1. **Sparse blocks.** The grid has cells of width ``c = cell * spacing`` on a lattice
   anchored at the world origin (a still fluid samples the same nodes every frame),
   stored as blocks of 8 x 8 x 8 nodes. A coarse table over the particles' bounding box
   maps block coordinates to storage; only blocks within the kernel support of some
   particle get storage. Nothing is allocated or evaluated elsewhere in the tank.
2. **Particle volumes.** ``V_i = s^3 / phi_i`` with ``phi_i = sum_j s^3 W_ij`` the
   fluid fraction at the particle (a hash-grid neighbour query): 1 in the bulk, 1/W(0) s^-3
   for a lone particle. This is splashsurf's normalisation (V = m / rho_i); it keeps a
   surface around drops and thin sheets, which ``normalize=False`` (V = s^3) loses.
3. **Colour field.** Every particle adds ``V_i W(|x - x_i|, h)`` (cubic spline of
   :mod:`warp_pcisph.sph_kernels`, support ``h = support * spacing``, default 2 s as in
   the solver) to the nodes within its support; the same pass accumulates the
   speed-weighted field and the unnormalised fluid fraction.
4. **Marching cubes** on the cells the iso level crosses (case tables of Lorensen &
   Cline 1987 as shipped in :class:`warp.geometry.IsoSurfaceMarchingCubes`), one vertex
   per crossed grid edge shared by the four cells around it, so the mesh is closed and
   manifold (the field is zero on the padded border of the stored region). Vertex speed
   is the speed-weighted field over the field, interpolated along the edge.
5. **Smoothing**: ``smoothing`` iterations of the umbrella Laplacian (two steps of
   ``lambda`` each), weighted per vertex by the fluid fraction so that lone particles and
   small drops keep their shape (the idea of splashsurf's smoothing weights, Löschner et
   al. 2023), then every vertex moves along its normal by the same distance so that the
   mesh encloses the raw marching-cubes volume again. ``taubin=True`` uses Taubin's
   lambda/mu filter (Taubin 1995) instead: no shrinkage, but the grid's staircase
   partly survives. Finally area-weighted vertex normals.

The pipeline is splashsurf's (https://splashsurf.physics-simulation.org: per-particle
volumes, cubic spline, iso 0.6, marching cubes, Laplacian smoothing); with the same
settings it gives the same triangle count on the canonical dam break (see
``tools/surface_compare.py``). The anisotropic kernels of Yu & Turk (2013), which would
flatten surfaces and keep thin sheets at coarser grids, are not implemented.

Cost: the splat dominates, about ``4/3 pi (h/c)^3`` node updates per particle. With
``threads > 1`` it runs on groups of x-slabs, alternating even and odd groups, so that
concurrent launches never write the same node; the other stages are linear in the number
of surface cells and run chunked. Buffers are kept between calls and only grow; all
kernels are module-level, compiled once per process.
"""

from __future__ import annotations

import math
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np
import warp as wp
import warp.geometry

from .sph_kernels import cubic_w

__all__ = ["SurfaceMesh", "SurfaceReconstructor", "mesh_volume", "boundary_edge_count"]

BLOCK = 8  # nodes per block along each axis
BLOCK_SHIFT = 3
BLOCK_NODES = BLOCK * BLOCK * BLOCK
SMOOTHING_FRACTION = (0.2, 0.3)
"""Smoothing weight ramps from 0 to 1 over this range of the fluid fraction sum_j s^3 W at a
vertex: ~0.19 on the surface of a lone particle, >= 0.3 where the surface bounds bulk fluid."""

_MC = warp.geometry.IsoSurfaceMarchingCubes
_CORNERS = _MC.CUBE_CORNER_OFFSETS
# For each of the 12 cube edges: (dx, dy, dz, axis) of the grid edge it is, relative to the
# cell's minimum corner: the edge starts at that node and runs along +axis.
_EDGE_OWNER = []
for _a, _b in _MC.EDGE_TO_CORNERS:
    _ca, _cb = _CORNERS[_a], _CORNERS[_b]
    _lo = tuple(min(p, q) for p, q in zip(_ca, _cb))
    _axis = [i for i in range(3) if _ca[i] != _cb[i]][0]
    _EDGE_OWNER.append((*_lo, _axis))
_EDGE_OWNER = tuple(_EDGE_OWNER)
_CASE_TO_RANGE = np.asarray(_MC.CASE_TO_TRI_RANGE, dtype=np.int32)
_TRI_COUNT = ((_CASE_TO_RANGE[1:] - _CASE_TO_RANGE[:-1]) // 3).astype(np.int32)  # triangles per case


@dataclass
class SurfaceMesh:
    """A triangle mesh of the fluid surface.

    Attributes:
        points: vertex positions [m], shape (nv, 3), float32.
        face_vertex_indices: triangles, shape (m, 3), int32, counter-clockwise seen from
            outside the fluid (right-handed, normals point out).
        normals: unit vertex normals pointing out of the fluid, shape (nv, 3), float32.
        speed: |v| interpolated from the particles [m/s], shape (nv,), float32 (zeros
            when no velocities were given).
    """

    points: np.ndarray
    face_vertex_indices: np.ndarray
    normals: np.ndarray
    speed: np.ndarray

    @property
    def vertex_count(self) -> int:
        return int(self.points.shape[0])

    @property
    def triangle_count(self) -> int:
        return int(self.face_vertex_indices.shape[0])

    def volume(self) -> float:
        """Enclosed volume [m^3] (divergence theorem; exact for a closed mesh)."""
        return mesh_volume(self.points, self.face_vertex_indices)

    def is_closed(self) -> bool:
        """Every edge is shared by exactly two triangles."""
        return boundary_edge_count(self.face_vertex_indices) == 0


def mesh_volume(points: np.ndarray, faces: np.ndarray) -> float:
    """Signed volume [m^3] enclosed by a triangle mesh (positive for outward winding)."""
    p = np.asarray(points, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    if len(f) == 0:
        return 0.0
    a, b, c = p[f[:, 0]], p[f[:, 1]], p[f[:, 2]]
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)


def boundary_edge_count(faces: np.ndarray) -> int:
    """Number of undirected edges not shared by exactly two triangles (0 for a closed manifold mesh)."""
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    if len(f) == 0:
        return 0
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    e.sort(axis=1)
    key = e[:, 0] * (int(e.max()) + 1) + e[:, 1]
    _, counts = np.unique(key, return_counts=True)
    return int(np.count_nonzero(counts != 2))


# ---------------------------------------------------------------------------- kernels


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
    for bi in range(wp.max(int(wp.floor((p[0] - reach_lo) / block_width)), 0), wp.min(int(wp.floor((p[0] + reach_hi) / block_width)), bdims[0] - 1) + 1):
        for bj in range(wp.max(int(wp.floor((p[1] - reach_lo) / block_width)), 0), wp.min(int(wp.floor((p[1] + reach_hi) / block_width)), bdims[1] - 1) + 1):
            for bk in range(wp.max(int(wp.floor((p[2] - reach_lo) / block_width)), 0), wp.min(int(wp.floor((p[2] + reach_hi) / block_width)), bdims[2] - 1) + 1):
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
    to keep small drops from being smoothed away).

    Plain (non-atomic) adds: concurrent launches must cover particles whose supports
    share no node (see SurfaceReconstructor._splat_ranges).
    """
    tid = wp.tid() + offset
    q = (x[tid] - origin) / cell
    unit = volume_unit
    hc = h / cell
    h2 = h * h
    s = float(0.0)
    if use_speed != 0:
        s = speed[tid]
    volume = weight[tid]
    nx = bdims[0] * 8
    ny = bdims[1] * 8
    nz = bdims[2] * 8
    i0 = wp.max(int(wp.ceil(q[0] - hc)), 0)
    i1 = wp.min(int(wp.floor(q[0] + hc)), nx - 1)
    for i in range(i0, i1 + 1):
        dx = (float(i) - q[0]) * cell
        rx = h2 - dx * dx
        if rx > 0.0:
            jr = wp.sqrt(rx) / cell
            j0 = wp.max(int(wp.ceil(q[1] - jr)), 0)
            j1 = wp.min(int(wp.floor(q[1] + jr)), ny - 1)
            for j in range(j0, j1 + 1):
                dy = (float(j) - q[1]) * cell
                ry = rx - dy * dy
                if ry > 0.0:
                    kr = wp.sqrt(ry) / cell
                    k0 = wp.max(int(wp.ceil(q[2] - kr)), 0)
                    k1 = wp.min(int(wp.floor(q[2] + kr)), nz - 1)
                    rowbase = ((i & 7) * 8 + (j & 7)) * 8
                    tbase = ((i >> 3) * bdims[1] + (j >> 3)) * bdims[2]
                    kb = int(-1)
                    slot = int(-1)
                    for k in range(k0, k1 + 1):
                        dz = (float(k) - q[2]) * cell
                        r2 = dx * dx + dy * dy + dz * dz
                        if r2 < h2:
                            if (k >> 3) != kb:
                                kb = k >> 3
                                slot = table[tbase + kb]
                            if slot >= 0:
                                w = cubic_w(wp.sqrt(r2), h)
                                n = slot * 512 + rowbase + (k & 7)
                                field[n] = field[n] + wp.vec3(volume * w, volume * w * s, unit * w)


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


@wp.kernel
def _cell_codes(
    offset: int,
    blocks: wp.array(dtype=wp.vec3i),
    table: wp.array(dtype=wp.int32),
    bdims: wp.vec3i,
    phi: wp.array(dtype=wp.vec3),
    iso: float,
    codes: wp.array(dtype=wp.int32),
):
    """Marching-cubes case of the cell whose minimum corner is this node (bit c: corner c inside)."""
    n = wp.tid() + offset
    ijk = _node_coords(n, blocks)
    code = int(0)
    if phi[n][0] >= iso:
        code = 1
    if _value(_neighbor(n, ijk, 1, 0, 0, table, bdims), phi) >= iso:
        code = code | 2
    if _value(_neighbor(n, ijk, 1, 1, 0, table, bdims), phi) >= iso:
        code = code | 4
    if _value(_neighbor(n, ijk, 0, 1, 0, table, bdims), phi) >= iso:
        code = code | 8
    if _value(_neighbor(n, ijk, 0, 0, 1, table, bdims), phi) >= iso:
        code = code | 16
    if _value(_neighbor(n, ijk, 1, 0, 1, table, bdims), phi) >= iso:
        code = code | 32
    if _value(_neighbor(n, ijk, 1, 1, 1, table, bdims), phi) >= iso:
        code = code | 64
    if _value(_neighbor(n, ijk, 0, 1, 1, table, bdims), phi) >= iso:
        code = code | 128
    codes[n] = code


@wp.kernel
def _write_vertices(
    offset: int,
    active: wp.array(dtype=wp.int32),
    codes: wp.array(dtype=wp.int32),
    vert_offsets: wp.array(dtype=wp.int32),
    blocks: wp.array(dtype=wp.vec3i),
    table: wp.array(dtype=wp.int32),
    bdims: wp.vec3i,
    field: wp.array(dtype=wp.vec3),
    iso: float,
    origin: wp.vec3,
    cell: float,
    edge_vertex: wp.array(dtype=wp.int32),
    points: wp.array(dtype=wp.vec3),
    vspeed: wp.array(dtype=float),
    vfraction: wp.array(dtype=float),
):
    """The vertices on this node's +x, +y, +z edges that cross the iso level."""
    a = wp.tid() + offset
    n = active[a]
    code = codes[n]
    ijk = _node_coords(n, blocks)
    fa = field[n]
    pa = origin + wp.vec3(float(ijk[0]), float(ijk[1]), float(ijk[2])) * cell
    out = vert_offsets[a]
    inside = code & 1
    # corners 1 (+x), 3 (+y), 4 (+z) of the cell
    for axis in range(3):
        bit = 2
        di = 1
        dj = 0
        dk = 0
        if axis == 1:
            bit = 8
            di = 0
            dj = 1
        elif axis == 2:
            bit = 16
            di = 0
            dk = 1
        vid = int(-1)
        if (int(code & bit != 0)) != inside:
            m = _neighbor(n, ijk, di, dj, dk, table, bdims)
            fb = wp.vec3(0.0)
            if m >= 0:
                fb = field[m]
            t = wp.clamp((iso - fa[0]) / (fb[0] - fa[0]), 0.0, 1.0)
            points[out] = pa + wp.vec3(float(di), float(dj), float(dk)) * (t * cell)
            f = fa + t * (fb - fa)
            spd = float(0.0)
            if f[0] > 0.0:
                spd = f[1] / f[0]
            vspeed[out] = spd
            vfraction[out] = f[2]
            vid = out
            out += 1
        edge_vertex[n * 3 + axis] = vid


@wp.kernel
def _write_triangles(
    offset: int,
    active: wp.array(dtype=wp.int32),
    codes: wp.array(dtype=wp.int32),
    tri_offsets: wp.array(dtype=wp.int32),
    blocks: wp.array(dtype=wp.vec3i),
    table: wp.array(dtype=wp.int32),
    bdims: wp.vec3i,
    case_to_range: wp.array(dtype=wp.int32),
    tri_edges: wp.array(dtype=wp.int32),
    edge_owner: wp.array(dtype=wp.vec4i),
    edge_vertex: wp.array(dtype=wp.int32),
    faces: wp.array(dtype=wp.int32),
):
    a = wp.tid() + offset
    n = active[a]
    code = codes[n]
    ijk = _node_coords(n, blocks)
    start = case_to_range[code]
    end = case_to_range[code + 1]
    out = tri_offsets[a] * 3
    for t in range(start, end):
        e = edge_owner[tri_edges[t]]
        m = _neighbor(n, ijk, e[0], e[1], e[2], table, bdims)
        # the tables wind counter-clockwise around "outside" corners; ours are the inside
        # ones (positive field), so reverse each triangle to face out of the fluid
        u = t - start
        faces[out + u - u % 3 + 2 - u % 3] = edge_vertex[m * 3 + e[3]]


@wp.kernel
def _count_incidence(faces: wp.array(dtype=wp.int32), degree: wp.array(dtype=wp.int32)):
    """Faces per vertex (single-threaded launch: plain increments)."""
    f = wp.tid()
    for c in range(3):
        v = faces[3 * f + c]
        degree[v] = degree[v] + 1


@wp.kernel
def _fill_incidence(
    faces: wp.array(dtype=wp.int32),
    start: wp.array(dtype=wp.int32),
    cursor: wp.array(dtype=wp.int32),
    next_v: wp.array(dtype=wp.int32),
    prev_v: wp.array(dtype=wp.int32),
):
    """Per vertex, for each incident face, the face's next and previous corner.

    On a closed oriented manifold mesh the "next" corners are exactly the vertex's
    neighbours, each once.
    """
    f = wp.tid()
    for c in range(3):
        v = faces[3 * f + c]
        slot = start[v] + cursor[v]
        next_v[slot] = faces[3 * f + (c + 1) % 3]
        prev_v[slot] = faces[3 * f + (c + 2) % 3]
        cursor[v] = cursor[v] + 1


@wp.kernel
def _laplacian_step(
    offset: int,
    start: wp.array(dtype=wp.int32),
    degree: wp.array(dtype=wp.int32),
    next_v: wp.array(dtype=wp.int32),
    src: wp.array(dtype=wp.vec3),
    factor: float,
    weight: wp.array(dtype=float),
    dst: wp.array(dtype=wp.vec3),
):
    """dst = src + factor w_v (mean of the neighbours - src): the uniform ("umbrella") Laplacian."""
    v = wp.tid() + offset
    p = src[v]
    d = degree[v]
    acc = wp.vec3(0.0)
    s0 = start[v]
    for q in range(d):
        acc += src[next_v[s0 + q]]
    if d > 0:
        dst[v] = p + (factor * weight[v]) * (acc / float(d) - p)
    else:
        dst[v] = p


@wp.kernel
def _smoothing_weights(
    offset: int, fraction: wp.array(dtype=float), lo: float, hi: float, weight: wp.array(dtype=float)
):
    """1 where the surface bounds bulk fluid, falling to 0 around lone particles and small drops."""
    v = wp.tid() + offset
    weight[v] = wp.smoothstep(lo, hi, fraction[v])


@wp.kernel
def _volume_area(
    faces: wp.array(dtype=wp.int32), points: wp.array(dtype=wp.vec3), ref: wp.vec3, out: wp.array(dtype=wp.float64)
):
    """out[0] += signed volume, out[1] += area, in float64 (single-threaded launch: plain adds)."""
    f = wp.tid()
    a = points[faces[3 * f]] - ref
    b = points[faces[3 * f + 1]] - ref
    c = points[faces[3 * f + 2]] - ref
    out[0] = out[0] + wp.float64(wp.dot(a, wp.cross(b, c)) / 6.0)
    out[1] = out[1] + wp.float64(0.5 * wp.length(wp.cross(b - a, c - a)))


@wp.kernel
def _offset_along_normals(
    offset: int, normals: wp.array(dtype=wp.vec3), distance: float, points: wp.array(dtype=wp.vec3)
):
    v = wp.tid() + offset
    points[v] = points[v] + distance * normals[v]


@wp.kernel
def _vertex_normals(
    offset: int,
    start: wp.array(dtype=wp.int32),
    degree: wp.array(dtype=wp.int32),
    next_v: wp.array(dtype=wp.int32),
    prev_v: wp.array(dtype=wp.int32),
    points: wp.array(dtype=wp.vec3),
    normals: wp.array(dtype=wp.vec3),
):
    """Area-weighted mean of the incident faces' normals, normalised."""
    v = wp.tid() + offset
    p = points[v]
    acc = wp.vec3(0.0)
    s0 = start[v]
    for q in range(degree[v]):
        acc += wp.cross(points[next_v[s0 + q]] - p, points[prev_v[s0 + q]] - p)
    ln = wp.length(acc)
    if ln > 0.0:
        normals[v] = acc / ln
    else:
        normals[v] = wp.vec3(0.0, 1.0, 0.0)


# ---------------------------------------------------------------------------- driver


class _Ticker:
    """Wall time of consecutive stages [s] (CPU launches are synchronous)."""

    def __init__(self):
        self.times: dict[str, float] = {}
        self._t = time.perf_counter()

    def __call__(self, name: str) -> None:
        t = time.perf_counter()
        self.times[name] = self.times.get(name, 0.0) + t - self._t
        self._t = t


class _Buffers:
    """Named Warp arrays that only grow (by 1.5x), so steady frames allocate nothing."""

    def __init__(self, device):
        self.device = device
        self._arrays: dict[str, wp.array] = {}

    def get(self, name: str, n: int, dtype, zero: bool = False) -> wp.array:
        a = self._arrays.get(name)
        n = max(int(n), 1)
        if a is None or a.shape[0] < n or a.dtype != dtype:
            a = wp.empty(int(n * 1.5) + 16, dtype=dtype, device=self.device)
            self._arrays[name] = a
        view = a[:n]
        if zero:
            view.zero_()
        return view


class SurfaceReconstructor:
    """Reconstruct the fluid's free surface from particle positions.

    Args:
        spacing: particle spacing s [m] (the simulation's; particle radius s/2).
        cell: marching-cubes cell width as a fraction of the spacing. Default 0.5 (one
            particle radius; splashsurf counts in radii, so its ``cube_size=1``). 0.25 is
            splashsurf's default resolution: ~4x the triangles at ~5x the cost.
        iso: iso level of the colour field (1 inside a resting fluid, 0 outside). Default
            0.6, splashsurf's: with the normalised volumes a block or drop of N particles at
            rest then encloses N s^3 within ~1 %.
        smoothing: smoothing iterations (default 10; 0 keeps the raw marching-cubes mesh).
        smoothing_lambda: step factor of each Laplacian (or Taubin lambda) step, in (0, 1);
            default 0.5.
        taubin: Taubin lambda/mu smoothing (mu = -(lambda + 0.03)) instead of the weighted
            Laplacian with volume restoration.
        support: kernel support radius h in spacings (default 2: the solver's h = 2 s).
        normalize: per-particle volumes s^3 / phi_i (default) instead of s^3.
        threads: CPU threads (default 1).
        device: Warp device (default "cpu").

    Call :meth:`reconstruct` once per frame; buffers are reused between calls.
    """

    def __init__(
        self,
        spacing: float,
        cell: float = 0.5,
        iso: float = 0.6,
        smoothing: int = 10,
        smoothing_lambda: float = 0.5,
        support: float = 2.0,
        normalize: bool = True,
        taubin: bool = False,
        threads: int = 1,
        device: str | None = "cpu",
    ):
        for name, val in (("spacing", spacing), ("cell", cell), ("iso", iso), ("support", support)):
            if isinstance(val, bool) or not isinstance(val, (int, float)) or not math.isfinite(val) or val <= 0:
                raise ValueError(f"{name}: {val!r} must be a positive number")
        if iso >= 1.0:
            raise ValueError(f"iso: {iso!r} must be below 1 (the colour field inside a resting fluid)")
        if not (0.0 < float(smoothing_lambda) < 1.0):
            raise ValueError(f"smoothing_lambda: {smoothing_lambda!r} must be in (0, 1)")
        if isinstance(smoothing, bool) or int(smoothing) != smoothing or smoothing < 0:
            raise ValueError(f"smoothing: {smoothing!r} must be an integer >= 0")
        if isinstance(threads, bool) or int(threads) != threads or threads < 1:
            raise ValueError(f"threads: {threads!r} must be an integer >= 1")
        self.spacing = float(spacing)
        self.cell_fraction = float(cell)
        self.cell = self.spacing * self.cell_fraction
        self.iso = float(iso)
        self.smoothing = int(smoothing)
        self.smoothing_lambda = float(smoothing_lambda)
        self.support = float(support)
        self.h = self.support * self.spacing
        self.volume = self.spacing**3
        self.normalize = bool(normalize)
        self.taubin = bool(taubin)
        self._grid = None
        self.device = wp.get_device(device)
        self.threads = 1 if self.device.is_cuda else int(threads)
        self._pool = ThreadPoolExecutor(self.threads, thread_name_prefix="surface") if self.threads > 1 else None
        self._buf = _Buffers(self.device)
        d = self.device
        self._case_to_range = wp.array(_CASE_TO_RANGE, dtype=wp.int32, device=d)
        self._tri_edges = wp.array(np.asarray(_MC.TRI_LOCAL_INDICES, dtype=np.int32), dtype=wp.int32, device=d)
        self._edge_owner = wp.array(np.asarray(_EDGE_OWNER, dtype=np.int32), dtype=wp.vec4i, device=d)
        self.last_timings: dict[str, float] = {}
        self.last_stats: dict[str, int] = {}

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None

    def __del__(self):  # pragma: no cover - interpreter shutdown order
        try:
            self.close()
        except Exception:
            pass

    # ------------------------------------------------------------------ launches
    def _run_ranges(self, kernel, ranges, inputs) -> None:
        """Launch ``kernel(offset, *inputs)`` over each (offset, count) range, concurrently."""
        ranges = [(o, c) for o, c in ranges if c > 0]
        if self._pool is None or len(ranges) < 2:
            for o, c in ranges:
                wp.launch(kernel, dim=c, inputs=[o, *inputs], device=self.device)
            return
        futures = [self._pool.submit(wp.launch, kernel, dim=c, inputs=[o, *inputs], device=self.device) for o, c in ranges]
        for f in futures:
            f.result()

    def _par(self, kernel, n: int, inputs) -> None:
        """Launch a race-free kernel over n items split evenly over the threads."""
        t = self.threads if n >= 4096 else 1
        bounds = [n * i // t for i in range(t + 1)]
        self._run_ranges(kernel, [(bounds[i], bounds[i + 1] - bounds[i]) for i in range(t)], inputs)

    def _splat_phases(self, slab_of_particle: np.ndarray, slab_width: float) -> list[list[tuple[int, int]]]:
        """Particle ranges (sorted by slab) for the splat: phases of ranges that share no node.

        Groups of whole x-slabs, each group wider than 2 h, in x order; even groups run
        concurrently, then odd ones: a particle writes only nodes within h of itself, so
        groups two apart never meet.
        """
        n = slab_of_particle.shape[0]
        if self._pool is None:
            return [[(0, n)]]
        min_slabs = int(math.floor(2.0 * self.h / slab_width)) + 1
        nslab = int(slab_of_particle[-1]) + 1
        groups = min(2 * self.threads, nslab // min_slabs)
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

    # ------------------------------------------------------------------ main
    def reconstruct(self, positions: np.ndarray, velocities: np.ndarray | None = None) -> SurfaceMesh:
        """Mesh the surface of the particles at ``positions`` [m], shape (n, 3).

        ``velocities`` [m/s], shape (n, 3), give the vertices' ``speed``; without them it
        is 0. No particles give an empty mesh. Timings of the stages [s] are left in
        :attr:`last_timings`, sizes in :attr:`last_stats`.
        """
        tick = _Ticker()
        x_np = np.ascontiguousarray(positions, dtype=np.float32).reshape(-1, 3)
        n = x_np.shape[0]
        speed_np = None
        if velocities is not None:
            v_np = np.asarray(velocities, dtype=np.float32).reshape(-1, 3)
            if v_np.shape[0] != n:
                raise ValueError(f"velocities: {v_np.shape[0]} rows, expected {n}")
            speed_np = np.sqrt(np.einsum("ij,ij->i", v_np, v_np)).astype(np.float32)
        if n and not np.all(np.isfinite(x_np)):
            raise ValueError("positions: not all finite")
        self.last_stats = {"particles": n, "blocks": 0, "nodes": 0, "surface_cells": 0, "vertices": 0, "triangles": 0}
        if n == 0:
            return _empty_mesh()

        d = self.device
        buf = self._buf
        c, h = self.cell, self.h
        bw = BLOCK * c
        # blocks on a lattice anchored at the world origin, padded by h + 2 cells
        pad = h + 2.0 * c
        lo = np.floor((x_np.min(axis=0) - pad) / bw).astype(np.int64)
        hi = np.floor((x_np.max(axis=0) + pad) / bw).astype(np.int64)
        bdims_np = (hi - lo + 1).astype(np.int64)
        nblocks_total = int(np.prod(bdims_np))
        if nblocks_total >= 2**31 // BLOCK_NODES:
            raise ValueError(
                f"cell: {self.cell_fraction} of the spacing gives {nblocks_total} blocks over the particles' "
                "bounding box, too many; use a larger cell"
            )
        origin = wp.vec3(*(lo * bw).astype(np.float32))
        bdims = wp.vec3i(*map(int, bdims_np))

        x = buf.get("x", n, wp.vec3)
        x.assign(x_np)
        tick("prepare")

        # 1. active blocks: the support of every particle, padded by one cell below so that
        #    every crossed edge and cell has its owner node stored
        flags = buf.get("flags", nblocks_total, wp.int32, zero=True)
        keys = buf.get("keys", n, wp.int32)
        wp.launch(_mark_blocks, dim=n, inputs=[x, origin, bw, h + c, h, bdims, flags, keys], device=d)
        flags_np = flags.numpy()
        active_blocks = np.flatnonzero(flags_np)
        nb = int(active_blocks.size)
        table_np = np.full(nblocks_total, -1, dtype=np.int32)
        table_np[active_blocks] = np.arange(nb, dtype=np.int32)
        table = buf.get("table", nblocks_total, wp.int32)
        table.assign(table_np)
        by, bz = int(bdims_np[1]), int(bdims_np[2])
        bcoords = np.stack([active_blocks // (by * bz), (active_blocks // bz) % by, active_blocks % bz], axis=1)
        blocks = buf.get("blocks", nb, wp.vec3i)
        blocks.assign(bcoords.astype(np.int32))
        nn = nb * BLOCK_NODES
        # particles in block order: cache-friendly splat, and x-slabs for the threads
        order = np.argsort(keys.numpy(), kind="stable")
        xs = x_np[order]
        x.assign(xs)
        spd = buf.get("speed", n, float)
        if speed_np is not None:
            spd.assign(speed_np[order])
        phases = self._splat_phases(keys.numpy()[order] // (by * bz), bw)
        tick("blocks")

        # 2. colour field and speed-weighted colour field
        field = buf.get("field", nn, wp.vec3, zero=True)
        weight = buf.get("weight", n, float)
        if self.normalize:
            if self._grid is None:
                self._grid = wp.HashGrid(128, 128, 128, device=d)
            self._grid.build(x, 0.5 * h)  # query visits 5^3 half-width cells: fewer candidates than 3^3
            grid_id = self._grid.id
        else:
            grid_id = wp.uint64(0)
        self._par(_particle_weights_chunked, n, [grid_id, x, h, self.volume, int(self.normalize), weight])
        tick("weights")
        args = [x, spd, int(speed_np is not None), weight, self.volume, origin, c, h, table, bdims, field]
        for phase in phases:
            self._run_ranges(_splat, phase, args)
        tick("splat")

        # 3. marching cubes on the cells the surface crosses
        codes = buf.get("codes", nn, wp.int32)
        self._par(_cell_codes, nn, [blocks, table, bdims, field, self.iso, codes])
        codes_np = codes.numpy()
        act_np = np.flatnonzero((codes_np != 0) & (codes_np != 255)).astype(np.int32)
        m = int(act_np.size)
        self.last_stats.update(blocks=nb, nodes=nn, surface_cells=m)
        if m == 0:
            return _empty_mesh()
        cact = codes_np[act_np]
        inside = cact & 1
        nvert = ((cact >> 1) & 1 != inside).astype(np.int32) + ((cact >> 3) & 1 != inside) + ((cact >> 4) & 1 != inside)
        ntri = _TRI_COUNT[cact]
        vo = np.cumsum(nvert, dtype=np.int64)
        to = np.cumsum(ntri, dtype=np.int64)
        nv, nt = int(vo[-1]), int(to[-1])
        active = buf.get("active", m, wp.int32)
        active.assign(act_np)
        voffs = buf.get("voffs", m, wp.int32)
        voffs.assign((vo - nvert).astype(np.int32))
        toffs = buf.get("toffs", m, wp.int32)
        toffs.assign((to - ntri).astype(np.int32))
        edge_vertex = buf.get("edge_vertex", 3 * nn, wp.int32)
        pts = buf.get("points", nv, wp.vec3)
        vspeed = buf.get("vspeed", nv, float)
        vfrac = buf.get("vfraction", nv, float)
        self._par(
            _write_vertices,
            m,
            [active, codes, voffs, blocks, table, bdims, field, self.iso, origin, c, edge_vertex, pts, vspeed, vfrac],
        )
        faces = buf.get("faces", 3 * nt, wp.int32)
        self._par(
            _write_triangles,
            m,
            [active, codes, toffs, blocks, table, bdims, self._case_to_range, self._tri_edges, self._edge_owner, edge_vertex, faces],
        )
        self.last_stats.update(vertices=nv, triangles=nt)
        tick("marching_cubes")

        # 4. vertex -> incident corners, Taubin smoothing, normals
        degree = buf.get("degree", nv, wp.int32, zero=True)
        wp.launch(_count_incidence, dim=nt, inputs=[faces, degree], device=d)
        start = buf.get("start", nv, wp.int32)
        wp.utils.array_scan(degree, start, inclusive=False)
        cursor = buf.get("cursor", nv, wp.int32, zero=True)
        next_v = buf.get("next_v", 3 * nt, wp.int32)
        prev_v = buf.get("prev_v", 3 * nt, wp.int32)
        wp.launch(_fill_incidence, dim=nt, inputs=[faces, start, cursor, next_v, prev_v], device=d)
        tmp = buf.get("points_tmp", nv, wp.vec3)
        nrm = buf.get("normals", nv, wp.vec3)
        lam = self.smoothing_lambda
        second = -(lam + 0.03) if self.taubin else lam
        if self.smoothing and not self.taubin:
            # the volume of the raw mesh
            vol_area = buf.get("vol_area", 2, wp.float64, zero=True)
            ref = wp.vec3(*x_np.mean(axis=0))
            wp.launch(_volume_area, dim=nt, inputs=[faces, pts, ref, vol_area], device=d)
            v_raw = float(vol_area.numpy()[0])
        sweight = buf.get("smoothing_weight", nv, float)
        self._par(_smoothing_weights, nv, [vfrac, SMOOTHING_FRACTION[0], SMOOTHING_FRACTION[1], sweight])
        for _ in range(self.smoothing):
            self._par(_laplacian_step, nv, [start, degree, next_v, pts, lam, sweight, tmp])
            self._par(_laplacian_step, nv, [start, degree, next_v, tmp, second, sweight, pts])
        self._par(_vertex_normals, nv, [start, degree, next_v, prev_v, pts, nrm])
        if self.smoothing and not self.taubin:
            # Laplacian smoothing shrinks: move every vertex along its normal so that the
            # mesh encloses the raw mesh's volume again
            vol_area.zero_()
            wp.launch(_volume_area, dim=nt, inputs=[faces, pts, ref, vol_area], device=d)
            v_smooth, area = (float(a) for a in vol_area.numpy())
            if area > 0.0:
                # a first-order correction: bounded, so that a collapsed tiny mesh cannot explode
                shift = min(max((v_raw - v_smooth) / area, -0.5 * c), 0.5 * c)
                self._par(_offset_along_normals, nv, [nrm, shift, pts])
                self.last_stats["volume_shift"] = shift
        tick("smoothing")
        mesh = SurfaceMesh(
            points=pts.numpy().copy(),
            face_vertex_indices=faces.numpy().reshape(-1, 3).copy(),
            normals=nrm.numpy().copy(),
            speed=vspeed.numpy().copy() if speed_np is not None else np.zeros(nv, dtype=np.float32),
        )
        tick("copy")
        self.last_timings = tick.times
        return mesh


def _empty_mesh() -> SurfaceMesh:
    return SurfaceMesh(
        points=np.zeros((0, 3), dtype=np.float32),
        face_vertex_indices=np.zeros((0, 3), dtype=np.int32),
        normals=np.zeros((0, 3), dtype=np.float32),
        speed=np.zeros(0, dtype=np.float32),
    )
