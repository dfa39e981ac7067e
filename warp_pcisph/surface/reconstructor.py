"""SurfaceReconstructor: the per-frame driver of the surface pipeline."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
import warp as wp

from ..sph.launcher import Launcher
from .extract import _CASE_TO_RANGE, _EDGE_OWNER, _MC, _TRI_COUNT, _cell_codes, _write_triangles, _write_vertices
from .field import BLOCK, BLOCK_NODES, _mark_blocks, _particle_weights_chunked, _splat, splat_phases
from .mesh import SurfaceMesh, empty_mesh
from .smoothing import (SMOOTHING_FRACTION, _count_incidence, _fill_incidence, _laplacian_step, _offset_along_normals,
                        _smoothing_weights, _vertex_normals, _volume_area)

MAX_TABLE_BLOCKS = 1 << 25
"""Most blocks the table over the particles' bounding box may have (8 bytes each, 256 MiB at
the limit): a cube of 322 blocks a side, 26 m at cell 0.01 m (the dam break's tank: 1,440)."""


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
        self._launcher = Launcher(self.device, int(threads))
        self.threads = self._launcher.threads
        self._buf = _Buffers(self.device)
        d = self.device
        self._case_to_range = wp.array(_CASE_TO_RANGE, dtype=wp.int32, device=d)
        self._tri_edges = wp.array(np.asarray(_MC.TRI_LOCAL_INDICES, dtype=np.int32), dtype=wp.int32, device=d)
        self._edge_owner = wp.array(np.asarray(_EDGE_OWNER, dtype=np.int32), dtype=wp.vec4i, device=d)
        self.last_timings: dict[str, float] = {}
        self.last_stats: dict[str, int] = {}

    def close(self) -> None:
        """Stop the worker threads."""
        self._launcher.close()

    # ------------------------------------------------------------------ launches
    def _run_ranges(self, kernel, ranges, inputs) -> None:
        """Launch ``kernel(offset, *inputs)`` over each (offset, count) range, concurrently."""
        self._launcher.launch_ranges(kernel, ranges, inputs)

    def _par(self, kernel, n: int, inputs) -> None:
        """Launch a race-free kernel over n items split evenly over the threads."""
        t = self.threads if n >= 4096 else 1
        bounds = [n * i // t for i in range(t + 1)]
        self._run_ranges(kernel, [(bounds[i], bounds[i + 1] - bounds[i]) for i in range(t)], inputs)

    def _splat_phases(self, slab_of_particle: np.ndarray, slab_width: float) -> list[list[tuple[int, int]]]:
        if self.threads == 1:
            return [[(0, slab_of_particle.shape[0])]]
        return splat_phases(slab_of_particle, slab_width, self.h, self.threads)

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
        self.last_timings = tick.times
        if n == 0:
            return empty_mesh()
        g = self._blocks(x_np, speed_np)
        tick("blocks")
        self._field(g)
        tick("splat")
        if not self._extract(g):
            return empty_mesh()
        tick("marching_cubes")
        self._smooth(g)
        tick("smoothing")
        nv = g.nv
        mesh = SurfaceMesh(
            points=g.points.numpy().copy(),
            face_vertex_indices=g.faces.numpy().reshape(-1, 3).copy(),
            normals=g.normals.numpy().copy(),
            speed=g.vspeed.numpy().copy() if speed_np is not None else np.zeros(nv, dtype=np.float32),
        )
        tick("copy")
        return mesh

    def _blocks(self, x_np: np.ndarray, speed_np: np.ndarray | None) -> _Grid:
        """Stage 1: the block table and storage; the particles sorted by block."""
        d, buf = self.device, self._buf
        n = x_np.shape[0]
        c, h = self.cell, self.h
        bw = BLOCK * c
        # blocks on a lattice anchored at the world origin, padded by h + 2 cells
        pad = h + 2.0 * c
        lo = np.floor((x_np.min(axis=0) - pad) / bw).astype(np.int64)
        hi = np.floor((x_np.max(axis=0) + pad) / bw).astype(np.int64)
        bdims_np = (hi - lo + 1).astype(np.int64)
        total = int(np.prod(bdims_np))
        if total > MAX_TABLE_BLOCKS:
            raise ValueError(
                f"cell: {self.cell_fraction} of the spacing gives {total} blocks over the particles' "
                "bounding box, more than the table allows (particles far apart?); drop outliers or use a larger cell"
            )
        g = _Grid(n=n, speed=speed_np is not None, origin=wp.vec3(*(lo * bw).astype(np.float32)),
                  bdims=wp.vec3i(*map(int, bdims_np)), ref=wp.vec3(*x_np.mean(axis=0)))
        g.x = buf.get("x", n, wp.vec3)
        g.x.assign(x_np)
        # active blocks: the support of every particle, padded by one cell below so that
        # every crossed edge and cell has its owner node stored
        flags = buf.get("flags", total, wp.int32, zero=True)
        keys = buf.get("keys", n, wp.int32)
        wp.launch(_mark_blocks, dim=n, inputs=[g.x, g.origin, bw, h + c, h, g.bdims, flags, keys], device=d)
        active_blocks = np.flatnonzero(flags.numpy())
        nb = int(active_blocks.size)
        table_np = np.full(total, -1, dtype=np.int32)
        table_np[active_blocks] = np.arange(nb, dtype=np.int32)
        g.table = buf.get("table", total, wp.int32)
        g.table.assign(table_np)
        by, bz = int(bdims_np[1]), int(bdims_np[2])
        bcoords = np.stack([active_blocks // (by * bz), (active_blocks // bz) % by, active_blocks % bz], axis=1)
        g.blocks = buf.get("blocks", nb, wp.vec3i)
        g.blocks.assign(bcoords.astype(np.int32))
        g.nn = nb * BLOCK_NODES
        # particles in block order: a cache-friendly splat, and x-slabs for the threads
        order = np.argsort(keys.numpy(), kind="stable")
        g.x.assign(x_np[order])
        g.spd = buf.get("speed", n, float)
        if speed_np is not None:
            g.spd.assign(speed_np[order])
        g.phases = self._splat_phases(keys.numpy()[order] // (by * bz), bw)
        self.last_stats.update(blocks=nb, nodes=g.nn)
        return g

    def _field(self, g: _Grid) -> None:
        """Stage 2: particle volumes, then the splat of the three node fields."""
        d, buf, h = self.device, self._buf, self.h
        g.values = buf.get("field", g.nn, wp.vec3, zero=True)
        weight = buf.get("weight", g.n, float)
        grid_id = wp.uint64(0)
        if self.normalize:
            if self._grid is None:
                self._grid = wp.HashGrid(128, 128, 128, device=d)
            self._grid.build(g.x, h)
            grid_id = self._grid.id
        self._par(_particle_weights_chunked, g.n, [grid_id, g.x, h, self.volume, int(self.normalize), weight])
        args = [g.x, g.spd, int(g.speed), weight, self.volume, g.origin, self.cell, h, g.table, g.bdims, g.values]
        for phase in g.phases:
            self._run_ranges(_splat, phase, args)

    def _extract(self, g: _Grid) -> bool:
        """Stage 3: marching cubes on the cells the surface crosses; False when there are none."""
        buf, nn = self._buf, g.nn
        codes = buf.get("codes", nn, wp.int32)
        self._par(_cell_codes, nn, [g.blocks, g.table, g.bdims, g.values, self.iso, codes])
        codes_np = codes.numpy()
        act_np = np.flatnonzero((codes_np != 0) & (codes_np != 255)).astype(np.int32)
        m = int(act_np.size)
        self.last_stats.update(surface_cells=m)
        if m == 0:
            return False
        cact = codes_np[act_np]
        inside = cact & 1
        nvert = ((cact >> 1) & 1 != inside).astype(np.int32) + ((cact >> 3) & 1 != inside) + ((cact >> 4) & 1 != inside)
        ntri = _TRI_COUNT[cact]
        vo = np.cumsum(nvert, dtype=np.int64)
        to = np.cumsum(ntri, dtype=np.int64)
        g.nv, g.nt = int(vo[-1]), int(to[-1])
        active = buf.get("active", m, wp.int32)
        active.assign(act_np)
        voffs = buf.get("voffs", m, wp.int32)
        voffs.assign((vo - nvert).astype(np.int32))
        toffs = buf.get("toffs", m, wp.int32)
        toffs.assign((to - ntri).astype(np.int32))
        edge_vertex = buf.get("edge_vertex", 3 * nn, wp.int32)
        g.points = buf.get("points", g.nv, wp.vec3)
        g.vspeed = buf.get("vspeed", g.nv, float)
        g.vfrac = buf.get("vfraction", g.nv, float)
        self._par(
            _write_vertices,
            m,
            [active, codes, voffs, g.blocks, g.table, g.bdims, g.values, self.iso, g.origin, self.cell, edge_vertex,
             g.points, g.vspeed, g.vfrac],
        )
        g.faces = buf.get("faces", 3 * g.nt, wp.int32)
        self._par(
            _write_triangles,
            m,
            [active, codes, toffs, g.blocks, g.table, g.bdims, self._case_to_range, self._tri_edges, self._edge_owner,
             edge_vertex, g.faces],
        )
        self.last_stats.update(vertices=g.nv, triangles=g.nt)
        return True

    def _smooth(self, g: _Grid) -> None:
        """Stage 4: vertex -> incident corners, smoothing, normals, volume restoration."""
        d, buf, nv, nt = self.device, self._buf, g.nv, g.nt
        faces, pts = g.faces, g.points
        degree = buf.get("degree", nv, wp.int32, zero=True)
        wp.launch(_count_incidence, dim=nt, inputs=[faces, degree], device=d)
        start = buf.get("start", nv, wp.int32)
        wp.utils.array_scan(degree, start, inclusive=False)
        cursor = buf.get("cursor", nv, wp.int32, zero=True)
        next_v = buf.get("next_v", 3 * nt, wp.int32)
        prev_v = buf.get("prev_v", 3 * nt, wp.int32)
        wp.launch(_fill_incidence, dim=nt, inputs=[faces, start, cursor, next_v, prev_v], device=d)
        tmp = buf.get("points_tmp", nv, wp.vec3)
        g.normals = buf.get("normals", nv, wp.vec3)
        lam = self.smoothing_lambda
        second = -(lam + 0.03) if self.taubin else lam
        restore = self.smoothing > 0 and not self.taubin
        if restore:
            vol_area = buf.get("vol_area", 2, wp.float64, zero=True)
            wp.launch(_volume_area, dim=nt, inputs=[faces, pts, g.ref, vol_area], device=d)
            v_raw = float(vol_area.numpy()[0])
        sweight = buf.get("smoothing_weight", nv, float)
        self._par(_smoothing_weights, nv, [g.vfrac, SMOOTHING_FRACTION[0], SMOOTHING_FRACTION[1], sweight])
        for _ in range(self.smoothing):
            self._par(_laplacian_step, nv, [start, degree, next_v, pts, lam, sweight, tmp])
            self._par(_laplacian_step, nv, [start, degree, next_v, tmp, second, sweight, pts])
        self._par(_vertex_normals, nv, [start, degree, next_v, prev_v, pts, g.normals])
        if restore:
            # Laplacian smoothing shrinks: move every vertex along its normal so that the
            # mesh encloses the raw mesh's volume again
            vol_area.zero_()
            wp.launch(_volume_area, dim=nt, inputs=[faces, pts, g.ref, vol_area], device=d)
            v_smooth, area = (float(a) for a in vol_area.numpy())
            if area > 0.0:
                # a first-order correction: bounded, so that a collapsed tiny mesh cannot explode
                c = self.cell
                shift = min(max((v_raw - v_smooth) / area, -0.5 * c), 0.5 * c)
                self._par(_offset_along_normals, nv, [g.normals, shift, pts])
                self.last_stats["volume_shift"] = shift


@dataclass
class _Grid:
    """What one reconstruct call passes from stage to stage."""

    n: int
    speed: bool
    origin: wp.vec3
    bdims: wp.vec3i
    ref: wp.vec3
    x: wp.array = None
    spd: wp.array = None
    table: wp.array = None
    blocks: wp.array = None
    nn: int = 0
    phases: list = field(default_factory=list)
    values: wp.array = None
    nv: int = 0
    nt: int = 0
    points: wp.array = None
    vspeed: wp.array = None
    vfrac: wp.array = None
    faces: wp.array = None
    normals: wp.array = None
