"""Host side of :mod:`warp_pcisph.boundary.maps`: the block layout, the build in chunks, the disk cache.

The cache (``cache_dir``, else ``$WARP_PCISPH_CACHE``, else ``~/.cache/warp_pcisph/maps``) holds one
``.npz`` per map, named by a SHA-256 of the mesh, h, cell, the side of the fluid, ĝ and
:data:`FORMAT`; it is written to a temporary file in the same folder and moved into place with
``os.replace``, so a killed build leaves no half-written entry under the final name.
"""

import hashlib
import math
import os
import tempfile
import time
import zipfile
from pathlib import Path

import numpy as np
import warp as wp

from ..errors import InputError
from .map_build import GL_NODES, NODES_PER_BLOCK, block_phi, node_values

EMPTY_FLUID = -1
"""Table code of a block without nodes on the fluid side."""
EMPTY_SOLID = -2
"""Table code of a block without nodes inside the solid."""


@wp.struct
class MeshMap:
    """A density map on the device: grid ``origin`` [m], node spacing ``cell`` [m], ``dims`` blocks per axis,
    ``table`` (block index or code, x fastest), per node ``lam`` (Λ, ∇Λ), ``phi`` (Φ, ∇Φ), ``mom`` (Q; one zero
    entry when not built); ``outside`` (1: beyond the table is solid), ``gdir`` (ĝ, zero when not built), ``h`` [m]."""

    origin: wp.vec3
    cell: float
    dims: wp.vec3i
    table: wp.array(dtype=wp.int32)
    lam: wp.array(dtype=wp.vec4)
    phi: wp.array(dtype=wp.vec4)
    mom: wp.array(dtype=wp.vec3)
    has_mom: int
    outside: int
    gdir: wp.vec3
    h: float


FORMAT = 1
"""Version of the map's content and file; part of the cache key."""
GRID_SHIFT = np.array([0.2371, 0.3119, 0.4173])
"""Offset of the node grid from the padded bounding box, in cells: keeps nodes off the faces and edges of meshes
with round coordinates (a node exactly on an edge line has no well-defined one-sided limit there)."""
CHUNK_BLOCKS = 32
"""Blocks per launch of the node quadrature (progress is reported between launches)."""
PROGRESS_AFTER = 1.0
"""Seconds of build after which ``progress`` is called (between launches)."""


def cache_root(cache_dir=None) -> Path:
    """The cache folder: ``cache_dir``, else ``$WARP_PCISPH_CACHE``, else ``~/.cache/warp_pcisph/maps``."""
    if cache_dir is not None:
        return Path(cache_dir)
    env = os.environ.get("WARP_PCISPH_CACHE")
    return Path(env) if env else Path.home() / ".cache" / "warp_pcisph" / "maps"


def map_key(points, triangles, h, cell, fluid_inside, gravity_dir) -> str:
    """SHA-256 (hex) of everything a map depends on."""
    dig = hashlib.sha256()
    dig.update(f"density-map v{FORMAT} h={float(h)!r} cell={float(cell)!r} inside={bool(fluid_inside)}".encode())
    dig.update(np.ascontiguousarray(points, dtype=np.float64).tobytes())
    dig.update(np.ascontiguousarray(triangles, dtype=np.int64).tobytes())
    if gravity_dir is not None:
        dig.update(np.asarray(gravity_dir, dtype=np.float64).tobytes())
    return dig.hexdigest()


class DensityMap:
    """A built map: ``data`` (the :class:`MeshMap` struct for kernels), ``nodes`` (stored nodes, 729 a block),
    ``band_nodes`` (those with |Φ| < h + 2 cell), ``nbytes`` (device arrays), ``build_seconds`` (of the build that
    made it, also for a cache hit: ``cached`` tells), ``arrays`` (the host copies that are saved)."""

    def __init__(self, arrays: dict, device, build_seconds: float, cached: bool):
        self.arrays = arrays
        self.device = device
        self.build_seconds = float(build_seconds)
        self.cached = cached
        g = arrays["gdir"]
        m = MeshMap()
        m.origin = wp.vec3(*(float(v) for v in arrays["origin"]))
        m.cell = float(arrays["cell"])
        m.h = float(arrays["h"])
        m.dims = wp.vec3i(*(int(v) for v in arrays["dims"]))
        m.table = wp.array(arrays["table"].astype(np.int32), dtype=wp.int32, device=device)
        m.lam = wp.array(arrays["lam"], dtype=wp.vec4, device=device)
        m.phi = wp.array(arrays["phi"], dtype=wp.vec4, device=device)
        has_mom = len(arrays["mom"]) > 0
        m.mom = wp.array(arrays["mom"] if has_mom else np.zeros((1, 3), np.float32), dtype=wp.vec3, device=device)
        m.has_mom = int(has_mom)
        m.outside = int(arrays["fluid_inside"])
        m.gdir = wp.vec3(*(float(v) for v in g))
        self.data = m
        self.nodes = len(arrays["lam"])
        band = float(arrays["h"]) + 2.0 * float(arrays["cell"])
        self.band_nodes = int((np.abs(arrays["phi"][:, 0]) < band).sum())
        self.nbytes = int(sum(a.size * a.dtype.itemsize for k, a in arrays.items()
                              if k in ("table", "lam", "phi", "mom")))


def coplanar_edges(points: np.ndarray, tris: np.ndarray) -> np.ndarray:
    """Per face, bit k set where its edge k is shared with a face of the same plane (a quad's diagonal, a fan's
    spoke): such pairs' edge terms cancel, and leaving both out is exact and saves most of a fine-cut face's work."""
    a, b, c = (points[tris[:, k]] for k in range(3))
    n = np.cross(b - a, c - a)
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
    directed = np.concatenate([tris[:, [0, 1]], tris[:, [1, 2]], tris[:, [2, 0]]])
    face = np.tile(np.arange(len(tris)), 3)
    bit = np.repeat(np.arange(3), len(tris))
    _, inv, cnt = np.unique(np.sort(directed, axis=1), axis=0, return_inverse=True, return_counts=True)
    inv = inv.reshape(-1)
    order = np.argsort(inv, kind="stable")
    pair = cnt[inv[order]] == 2
    first, second = order[pair][0::2], order[pair][1::2]
    flat = np.einsum("ij,ij->i", n[face[first]], n[face[second]]) > 1.0 - 1e-10
    mask = np.zeros(len(tris), dtype=np.int32)
    for sel in (first[flat], second[flat]):
        np.bitwise_or.at(mask, face[sel], 1 << bit[sel])
    return mask


def _layout(wmesh, points, h, cell, device):
    """Padded grid origin, blocks per axis, block-centre distances (negative inside) [m]."""
    band = h + 2.0 * cell
    lo = points.min(axis=0) - band - 2.0 * cell
    hi = points.max(axis=0) + band + 2.0 * cell
    step = 8.0 * cell
    origin = lo - GRID_SHIFT * cell
    dims = np.maximum(1, np.ceil((hi - origin) / step).astype(np.int64))
    centre = wp.zeros(int(np.prod(dims)), dtype=float, device=device)
    wp.launch(block_phi, dim=centre.shape[0], inputs=[wmesh.id, wp.vec3(*origin.astype(np.float32)), float(step),
              wp.vec3i(*(int(d) for d in dims))], outputs=[centre], device=device)
    return origin, dims, centre.numpy().astype(np.float64)


def _check(points, triangles, h, cell, gravity_dir):
    pts = np.asarray(points, dtype=np.float64)
    tris = np.asarray(triangles)
    if pts.ndim != 2 or pts.shape[1] != 3 or tris.ndim != 2 or tris.shape[1] != 3 or len(tris) == 0:
        raise InputError(f"density map: expected points (n, 3) and triangles (m, 3), got {pts.shape} and {tris.shape}")
    if not (h > 0 and cell > 0 and math.isfinite(h) and math.isfinite(cell)):
        raise InputError(f"density map: h and cell must be > 0, got h = {h!r}, cell = {cell!r}")
    g = None
    if gravity_dir is not None:
        g = np.asarray(gravity_dir, dtype=np.float64).reshape(3)
        if not abs(np.linalg.norm(g) - 1.0) < 1e-3:
            raise InputError(f"density map: gravity_dir must be a unit vector, got {tuple(g)}")
        g = g / np.linalg.norm(g)
    return pts, tris.astype(np.int64), g


def _compute(pts, tris, h, cell, fluid_inside, g, device, progress) -> dict:
    """The node arrays of a new map (see :class:`DensityMap`)."""
    wmesh = wp.Mesh(points=wp.array(pts.astype(np.float32), dtype=wp.vec3, device=device),
                    indices=wp.array(tris.reshape(-1).astype(np.int32), dtype=wp.int32, device=device),
                    support_winding_number=True)
    origin, dims, centre = _layout(wmesh, pts, h, cell, device)
    reach = h + 2.0 * cell + math.sqrt(3.0) * 4.0 * cell  # band + half a block diagonal
    active = np.abs(centre) < reach
    solid = (centre < 0) != bool(fluid_inside)
    table = np.where(active, -1, np.where(solid, EMPTY_SOLID, EMPTY_FLUID)).astype(np.int32)
    order = np.flatnonzero(active)
    table[order] = np.arange(len(order), dtype=np.int32)
    nb = len(order)
    bijk = np.stack([order % dims[0], (order // dims[0]) % dims[1], order // (dims[0] * dims[1])], axis=1)
    n = nb * NODES_PER_BLOCK
    lam = wp.zeros(n, dtype=wp.vec4, device=device)
    phi = wp.zeros(n, dtype=wp.vec4, device=device)
    mom = wp.zeros(n if g is not None else 1, dtype=wp.vec3, device=device)
    blocks = wp.array(bijk.astype(np.int32), dtype=wp.vec3i, device=device)
    gl = wp.array(GL_NODES, dtype=wp.vec2, device=device)
    coplanar = wp.array(coplanar_edges(pts, tris), dtype=wp.int32, device=device)
    gdir = wp.vec3(*(g.astype(np.float32) if g is not None else (0.0, 0.0, 0.0)))
    start = time.perf_counter()
    for first in range(0, nb, CHUNK_BLOCKS):
        count = min(CHUNK_BLOCKS, nb - first)
        wp.launch(node_values, dim=count * NODES_PER_BLOCK,
                  inputs=[wmesh.id, coplanar, blocks, first, wp.vec3(*origin.astype(np.float32)), float(cell), float(h),
                          gl, gdir, int(g is not None), int(bool(fluid_inside))],
                  outputs=[lam, phi, mom], device=device)
        if progress is not None and time.perf_counter() - start > PROGRESS_AFTER:
            wp.synchronize_device(device)
            progress((first + count) / nb)
    return {"origin": origin, "cell": np.float64(cell), "h": np.float64(h), "dims": dims.astype(np.int64),
            "table": table, "blocks": bijk.astype(np.int32), "lam": lam.numpy(), "phi": phi.numpy(),
            "mom": mom.numpy() if g is not None else np.zeros((0, 3), np.float32),
            "gdir": g if g is not None else np.zeros(3), "fluid_inside": np.int64(bool(fluid_inside))}


def _save(path: Path, arrays: dict, seconds: float) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name + ".", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            np.savez(fh, build_seconds=np.float64(seconds), **arrays)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


KEYS = ("origin", "cell", "h", "dims", "table", "blocks", "lam", "phi", "mom", "gdir", "fluid_inside", "build_seconds")
"""What a cache file holds."""


def _load(path: Path):
    """(arrays, build seconds) of a cache file, or (None, 0) for one that is unreadable or incomplete (rebuilt)."""
    try:
        with np.load(path) as z:
            arrays = {k: z[k] for k in z.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile):
        return None, 0.0
    if set(arrays) != set(KEYS):
        return None, 0.0
    return arrays, float(arrays.pop("build_seconds"))


def build_mesh_map(points: np.ndarray, triangles: np.ndarray, h: float, cell: float, fluid_inside: bool, device,
                   gravity_dir=None, cache_dir=None, progress=None) -> DensityMap:
    """The density map of the closed, outward-wound mesh (``points`` (n, 3) [m], ``triangles`` (m, 3)) for the
    cubic spline of support ``h`` [m] on nodes ``cell`` [m] apart; the solid is the mesh's inside
    (``fluid_inside=False``, an obstacle) or its outside (a container). ``gravity_dir``: unit ĝ, to store Q.
    A map of the same inputs in the cache is loaded instead; ``progress(fraction)`` is called during a build once
    it has run a second. Pass ``cache_dir=False`` to neither read nor write the cache.
    """
    pts, tris, g = _check(points, triangles, h, cell, gravity_dir)
    path = None
    if cache_dir is not False:
        path = cache_root(cache_dir) / f"map-{map_key(pts, tris, h, cell, fluid_inside, g)}.npz"
        if path.is_file():
            arrays, seconds = _load(path)
            if arrays is not None:
                return DensityMap(arrays, device, seconds, cached=True)
    start = time.perf_counter()
    arrays = _compute(pts, tris, float(h), float(cell), fluid_inside, g, device, progress)
    seconds = time.perf_counter() - start
    if path is not None:
        try:
            _save(path, arrays, seconds)
        except OSError:
            pass  # a read-only or full disk: the map is still usable
    return DensityMap(arrays, device, seconds, cached=False)
