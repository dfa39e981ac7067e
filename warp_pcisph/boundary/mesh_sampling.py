"""Boundary particles on triangle meshes and inside tests with ``wp.Mesh`` (Akinci et al. 2012).

Where the samples go, as for the box walls of :mod:`warp_pcisph.boundary.sampling`: one layer at
the spacing, :func:`~warp_pcisph.boundary.sampling.wall_layer_offset` (0.598 s) behind the surface,
into the solid: inwards for an obstacle, outwards for a container (the water is inside
it). The layer is the mesh with every vertex moved along its angle-weighted normal by the
offset over the smallest cosine to its faces (a mitred offset: a box's corner moves by
(d, d, d), exactly the grown or shrunk box of the box walls), but never past half the
solid's thickness there (a ray cast from the vertex into the solid; a 1 cm plate at 2 cm
spacing collapses to one layer in its mid-plane, as ``obstacle_layer_box`` does for a thin
box). That offset mesh is sampled densely (vertices first, then edges, then faces, so
corners and edges keep a sample) and thinned to a blue-noise set by greedy dart
throwing (:func:`poisson_cull`) at radius :data:`CULL_RADIUS` s, about 1.6 times the number
density of the s-lattice on a flat face, so that the irregular set has no gap that water
forces its way through. ψ_b = 1/Σ W_bk then evens out what is left uneven.

Inside tests use ``wp.mesh_query_point_sign_normal`` (watertight, consistently oriented
meshes: :func:`warp_pcisph.geometry.meshes.place` checks it); the per-step escape test of closed
meshes is :mod:`warp_pcisph.boundary.escape`.
"""

from __future__ import annotations

import math

import numpy as np
import warp as wp

from ..errors import InputError
from ..geometry.meshes import TriMesh
from .escape import label_grid, mesh_tally
from .sampling import wall_layer_offset

CULL_RADIUS = 0.6
"""Dart-throwing radius in spacings. At 0.765 s (the lattice's one sample per s^2) the largest gap
was 0.91 s (lattice: 0.71 s) and a 6 cm block dropped 0.1-0.25 m into a box container mesh leaked
in 8 of 8 drops at s = 0.01 m (box tank walls: none, 0.8 mm penetration); at 0.6 s none of 16 drops
(box mesh and cylinder) leaked, at most 2.8 mm penetration (``test_mesh_container_holds_a_dropped_block``)."""
SAMPLES_PER_S2 = 1.6
"""Samples per s^2 of offset surface at :data:`CULL_RADIUS` (1.57: 3,337 on a unit cube at s = 0.05 m; box walls
2,168)."""
DENSE_STEP = 0.25
"""Step of the dense sampling that the dart throwing thins, in spacings."""
FAR = 1.0e6


def wp_mesh(mesh: TriMesh, device) -> wp.Mesh:
    """A ``wp.Mesh`` of ``mesh`` (keep it alive while its id is used)."""
    return wp.Mesh(points=wp.array(mesh.points.astype(np.float32), dtype=wp.vec3, device=device),
                   indices=wp.array(mesh.triangles.reshape(-1).astype(np.int32), dtype=wp.int32, device=device))


@wp.kernel
def _signed_distance(mesh: wp.uint64, x: wp.array(dtype=wp.vec3), use_sign: int, out: wp.array(dtype=float)):
    i = wp.tid()
    xi = x[i]
    d = float(FAR)
    if use_sign == 1:
        q = wp.mesh_query_point_sign_normal(mesh, xi, float(FAR))
        if q.result:
            d = q.sign * wp.length(xi - wp.mesh_eval_position(mesh, q.face, q.u, q.v))
    else:
        q = wp.mesh_query_point_no_sign(mesh, xi, float(FAR))
        if q.result:
            d = wp.length(xi - wp.mesh_eval_position(mesh, q.face, q.u, q.v))
    out[i] = d


def signed_distances(wmesh: wp.Mesh, x: np.ndarray, closed: bool, device) -> np.ndarray:
    """Distance [m] of each point to the mesh: negative inside a closed mesh; unsigned for an open one."""
    out = wp.zeros(len(x), dtype=float, device=device)
    if len(x):
        xs = wp.array(np.asarray(x, dtype=np.float32), dtype=wp.vec3, device=device)
        wp.launch(_signed_distance, dim=len(x), inputs=[wmesh.id, xs, int(closed)], outputs=[out], device=device)
    return out.numpy().astype(np.float64)


@wp.kernel
def _ray_depth(mesh: wp.uint64, start: wp.array(dtype=wp.vec3), direction: wp.array(dtype=wp.vec3),
               max_t: wp.array(dtype=float), out: wp.array(dtype=float)):
    i = wp.tid()
    q = wp.mesh_query_ray(mesh, start[i], direction[i], max_t[i])
    out[i] = wp.where(q.result, q.t, float(FAR))


def vertex_normals(points: np.ndarray, tris: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Angle-weighted unit vertex normals and, per vertex, the smallest cosine between it and its faces' normals."""
    a, b, c = (points[tris[:, k]] for k in range(3))
    fn = np.cross(b - a, c - a)
    fn /= np.linalg.norm(fn, axis=1, keepdims=True)
    vn = np.zeros_like(points)
    for k, (p, q, r) in enumerate(((a, b, c), (b, c, a), (c, a, b))):
        u, v = q - p, r - p
        ang = np.arccos(np.clip(np.einsum("ij,ij->i", u, v) / (np.linalg.norm(u, axis=1) * np.linalg.norm(v, axis=1)),
                                -1, 1))
        np.add.at(vn, tris[:, k], fn * ang[:, None])
    vn /= np.maximum(np.linalg.norm(vn, axis=1, keepdims=True), 1e-30)
    cos = np.ones(len(points))
    for k in range(3):
        np.minimum.at(cos, tris[:, k], np.einsum("ij,ij->i", vn[tris[:, k]], fn))
    return vn, cos


def offset_vertices(mesh: TriMesh, wmesh: wp.Mesh, depth: float, outward: bool, device) -> np.ndarray:
    """Vertices moved ``depth`` [m] into the solid (mitred, at most half the solid's thickness along the move)."""
    if depth <= 0:
        return mesh.points.copy()
    vn, cos = vertex_normals(mesh.points, mesh.triangles)
    direction = vn if outward else -vn
    move = depth / np.maximum(cos, 1.0 / 3.0)
    eps = 1e-4 * depth
    start = mesh.points + direction * eps
    t = wp.zeros(len(start), dtype=float, device=device)
    wp.launch(_ray_depth, dim=len(start),
              inputs=[wmesh.id, wp.array(start.astype(np.float32), dtype=wp.vec3, device=device),
              wp.array(direction.astype(np.float32), dtype=wp.vec3, device=device),
              wp.array((2.0 * move + eps).astype(np.float32), dtype=float, device=device)], outputs=[t], device=device)
    move = np.minimum(move, 0.5 * (t.numpy().astype(np.float64) + eps))
    return mesh.points + direction * move[:, None]


def _edges(tris: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unique undirected edges (k, 2) and, per edge, the cosine between its two faces' normals (1 for a boundary
    edge)."""
    directed = np.concatenate([tris[:, [0, 1]], tris[:, [1, 2]], tris[:, [2, 0]]])
    face = np.tile(np.arange(len(tris)), 3)
    edges, inv = np.unique(np.sort(directed, axis=1), axis=0, return_inverse=True)
    inv = inv.reshape(-1)
    order = np.argsort(inv, kind="stable")
    first = np.searchsorted(inv[order], np.arange(len(edges)))
    last = np.searchsorted(inv[order], np.arange(len(edges)), side="right") - 1
    return edges, face[order[first]], face[order[last]]


def _segment_points(p0: np.ndarray, p1: np.ndarray, step: float) -> np.ndarray:
    n_e = np.ceil(np.linalg.norm(p1 - p0, axis=1) / step).astype(np.int64)
    parts = [np.zeros((0, 3))]
    for n in np.unique(n_e[n_e > 1]):
        sel = n_e == n
        f = (np.arange(1, n) / n)[None, :, None]
        parts.append((p0[sel][:, None, :] * (1 - f) + p1[sel][:, None, :] * f).reshape(-1, 3))
    return np.concatenate(parts)


def dense_points(points: np.ndarray, tris: np.ndarray, step: float, sharp_cos: float = 0.866) -> np.ndarray:
    """Points about ``step`` [m] apart covering the mesh, in the order the dart throwing keeps them:
    the vertices and points of sharp edges (faces meeting at more than 30 degrees, and open
    edges) first, so corners and creases keep their samples, then every other vertex, edge and
    face point (random on faces) in a fixed random order (ordered scans leave stripes on finely cut faces)."""
    a, b, c = (points[tris[:, k]] for k in range(3))
    fn = np.cross(b - a, c - a)
    fn /= np.linalg.norm(fn, axis=1, keepdims=True)
    edges, f0, f1 = _edges(tris)
    sharp = (np.einsum("ij,ij->i", fn[f0], fn[f1]) < sharp_cos) | (f0 == f1)
    corner = np.zeros(len(points), dtype=bool)
    corner[edges[sharp].reshape(-1)] = True
    first = [points[corner], _segment_points(points[edges[sharp, 0]], points[edges[sharp, 1]], step)]
    rest = [points[~corner], _segment_points(points[edges[~sharp, 0]], points[edges[~sharp, 1]], step)]
    rng = np.random.default_rng(12)
    area = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
    count = rng.poisson(area / step**2)  # uniform random candidates: a lattice would quantise the distances
    tri = np.repeat(np.arange(len(tris)), count)
    r1, r2 = np.sqrt(rng.random(len(tri)))[:, None], rng.random(len(tri))[:, None]
    rest.append(a[tri] * (1 - r1) + b[tri] * (r1 * (1 - r2)) + c[tri] * (r1 * r2))
    rest = np.concatenate(rest)
    rest = rest[rng.permutation(len(rest))]
    return np.concatenate(first + [rest])


@wp.kernel
def _greedy_cull(grid: wp.uint64, x: wp.array(dtype=wp.vec3), r: float, keep: wp.array(dtype=wp.int32)):
    # one thread, in index order: a point is kept unless an earlier kept point lies within r
    for i in range(x.shape[0]):
        xi = x[i]
        ok = int(1)
        q = wp.hash_grid_query(grid, xi, r)
        j = int(0)
        while wp.hash_grid_query_next(q, j):
            if j < i and keep[j] == 1:
                if wp.length(x[j] - xi) < r:
                    ok = 0
        keep[i] = ok


def poisson_cull(points: np.ndarray, radius: float, device) -> np.ndarray:
    """The points (in order) that no earlier kept point is closer to than ``radius`` [m]: greedy dart throwing."""
    if len(points) == 0:
        return points
    x = wp.array(np.asarray(points, dtype=np.float32), dtype=wp.vec3, device=device)
    ext = np.ptp(points, axis=0)
    grid = wp.HashGrid(*(int(min(128, max(1, math.ceil(e / radius) + 1))) for e in ext), device=device)
    grid.build(x, radius)
    keep = wp.zeros(len(points), dtype=wp.int32, device=device)
    wp.launch(_greedy_cull, dim=1, inputs=[grid.id, x, float(radius)], outputs=[keep], device=device)
    return np.asarray(points)[keep.numpy() == 1]


def sample_mesh_layer(mesh: TriMesh, wmesh: wp.Mesh, spacing: float, outward: bool, device) -> np.ndarray:
    """Boundary particles of one mesh surface [m], shape (m, 3), float32.

    A closed mesh's layer lies :func:`wall_layer_offset` into the solid (``outward`` for a
    container); an open mesh (a sheet) is sampled on the surface itself.
    """
    depth = wall_layer_offset(spacing) if mesh.closed else 0.0
    layer = offset_vertices(mesh, wmesh, depth, outward, device)
    pts = dense_points(layer, mesh.triangles, DENSE_STEP * spacing)
    return poisson_cull(pts, CULL_RADIUS * spacing, device).astype(np.float32)


# -- everything a scene's meshes add to a model --------------------------------------------------
class MeshBoundary:
    """Boundary particles, fluid filtering and fills, and the escape data of a scene's meshes.

    Args:
        obstacles: obstacle meshes (closed or open sheets); the water stays outside. Those whose
            index is in ``moving`` keep their samples and escape entries apart (``moving_samples``,
            ``moving_entries``: :mod:`warp_pcisph.boundary.moving` moves them).
        container: a closed mesh the water stays inside, or ``None`` (a box tank).
        fluids: closed meshes filled with water.
        spacing: s [m].
    """

    def __init__(self, obstacles, container: TriMesh | None, fluids, spacing: float, device, moving=()):
        self.spacing = s = float(spacing)
        self.device = device
        self.depth = wall_layer_offset(s)
        self.container = container
        self.obstacles = tuple(obstacles)
        self.fluids = tuple(fluids)
        self._wp = {}  # id(mesh) -> wp.Mesh, alive as long as the model
        self.moving_samples, self.moving_entries = {}, {}  # obstacle index -> rest samples, escape entry (kept apart)
        samples, entries = [], []
        for k, (mesh, inside) in enumerate([(m, False) for m in self.obstacles]
                                           + ([(container, True)] if container is not None else [])):
            wm = self._mesh(mesh)
            pts = sample_mesh_layer(mesh, wm, s, inside, device)
            entry = (wm, inside, self.depth, label_grid(mesh, wm, s, self.depth, device)) if mesh.closed else None
            if k in moving and not inside:
                self.moving_samples[k] = pts
                if entry is not None:
                    self.moving_entries[k] = entry
                continue
            samples.append(pts)
            if entry is not None:
                entries.append(entry)
        self.boundary_points = np.concatenate(samples).astype(np.float32) if samples else np.zeros((0, 3), np.float32)
        self.tally = mesh_tally(entries, device)

    def _mesh(self, mesh: TriMesh) -> wp.Mesh:
        if id(mesh) not in self._wp:
            self._wp[id(mesh)] = wp_mesh(mesh, self.device)
        return self._wp[id(mesh)]

    def outer_box(self, lo, hi) -> tuple[tuple, tuple]:
        """``(lo, hi)`` grown to hold every mesh and boundary sample, by a spacing more [m]."""
        pts = [np.asarray([lo, hi], dtype=np.float64), self.boundary_points.astype(np.float64),
               *self.moving_samples.values()]
        pts += [m.points for m in self.obstacles + ((self.container,) if self.container is not None else ())]
        allp = np.concatenate(pts)
        return tuple(allp.min(axis=0) - self.spacing), tuple(allp.max(axis=0) + self.spacing)

    def fluid(self, block_points: np.ndarray) -> np.ndarray:
        """Fluid particles: ``block_points`` plus the fills of the fluid meshes (lattice points inside, so the
        particles' mass matches the mesh's volume), less those less than s/2 inside the container or
        within s/2 of (or inside) an obstacle; overlapping fills keep the earlier particle."""
        s = self.spacing
        parts = [np.asarray(block_points, dtype=np.float64).reshape(-1, 3)]
        for mesh in self.fluids:
            lo, hi = np.asarray(mesh.lo), np.asarray(mesh.hi)
            axes = [lo[d] + (np.arange(int(np.floor((hi[d] - lo[d]) / s + 1e-6))) + 0.5) * s for d in range(3)]
            grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
            parts.append(grid[signed_distances(self._mesh(mesh), grid, True, self.device) < 0.0])
        x = np.concatenate(parts)
        keep = np.ones(len(x), dtype=bool)
        if self.container is not None:
            keep &= signed_distances(self._mesh(self.container), x, True, self.device) <= -0.5 * s * (1 - 1e-6)
        for mesh in self.obstacles:
            keep &= signed_distances(self._mesh(mesh), x, mesh.closed, self.device) >= 0.5 * s * (1 - 1e-6)
        x = x[keep]
        if self.fluids:
            x = poisson_cull(x, 0.5 * s, self.device)
        if len(x) == 0:
            raise InputError("fluid: no fluid particle is left inside the container and outside the obstacle meshes")
        return x.astype(np.float32)
