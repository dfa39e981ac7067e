"""Density maps of triangle-mesh solids: Λ(x) = ∫_solid W(|x − y|) dy on a sparse grid near the surface.

A wall seen through its density map (Koschier & Bender 2017, "Density maps for improved SPH
boundary handling"; Bender et al. 2019, "Volume maps") adds ρ0 Λ(x) to a fluid particle's density
and pushes along ∇Λ(x), with no boundary particles. :func:`build_mesh_map` computes, per node of a
grid of spacing ``cell`` in the band |Φ| < h + 2 cell about the surface:

* (Λ, ∇Λ) [1, 1/m] by the surface quadrature of :mod:`warp_pcisph.boundary.map_build`;
* (Φ, ∇Φ) [m, 1]: the signed distance to the mesh, positive on the fluid side;
* with ``gravity_dir`` ĝ: Q(x) = ∫_solid max(ĝ·(y − x), 0) ∇_x W dy [1].

Layout: blocks of 8³ cells, each stored with its apron as 9³ nodes, so that a query reads one
block; a dense int32 table over the padded bounding box holds a block's index, or
:data:`EMPTY_FLUID` / :data:`EMPTY_SOLID` for a block without nodes (decided by the sign at its
centre, which lies farther than the band plus half a block diagonal from the surface). Beyond the
table: fluid for an obstacle, solid for a container. Off the band Λ is 0 (fluid) or 1 (solid),
∇Λ = 0, Φ = ±:data:`FAR`, Q = 0 (fluid) or ĝ/2 (solid: half the kernel lies below).

Queries (in the map's body frame): :func:`map_lambda` interpolates (Λ, ∇Λ) with a cubic-exact
Hermite scheme built from the stored values and gradients of the cell's 8 nodes (its gradient
equals the stored quadrature gradient at the nodes); :func:`map_lambda_linear` is plain trilinear,
value and gradient separately; :func:`map_phi` and :func:`map_moment` are trilinear.
"""

import numpy as np
import warp as wp

from .map_build import EMPTY_FLUID, EMPTY_SOLID, FAR, NODES_PER_BLOCK, MeshMap
from .map_host import DensityMap, build_mesh_map


@wp.func
def map_base(m: MeshMap, x: wp.vec3) -> int:
    """Index of the cell's (0, 0, 0) node for ``x`` [m], or a table code (< 0) where no node is stored."""
    rel = (x - m.origin) / m.cell
    bi = int(wp.floor(rel[0] / 8.0))
    bj = int(wp.floor(rel[1] / 8.0))
    bk = int(wp.floor(rel[2] / 8.0))
    if bi < 0 or bj < 0 or bk < 0 or bi >= m.dims[0] or bj >= m.dims[1] or bk >= m.dims[2]:
        return wp.where(m.outside == 1, EMPTY_SOLID, EMPTY_FLUID)
    code = m.table[(bk * m.dims[1] + bj) * m.dims[0] + bi]
    if code < 0:
        return code
    i = wp.clamp(int(wp.floor(rel[0])) - 8 * bi, 0, 7)
    j = wp.clamp(int(wp.floor(rel[1])) - 8 * bj, 0, 7)
    k = wp.clamp(int(wp.floor(rel[2])) - 8 * bk, 0, 7)
    return code * NODES_PER_BLOCK + (k * 9 + j) * 9 + i


@wp.func
def map_frac(m: MeshMap, x: wp.vec3) -> wp.vec3:
    """Position of ``x`` in its cell, in [0, 1]³ (the cell :func:`map_base` picks)."""
    rel = (x - m.origin) / m.cell
    out = wp.vec3(0.0, 0.0, 0.0)
    for d in range(3):
        b = wp.floor(rel[d] / 8.0) * 8.0
        out[d] = wp.clamp(rel[d] - b - wp.clamp(wp.floor(rel[d] - b), 0.0, 7.0), 0.0, 1.0)
    return out


@wp.func
def _herm(t: float, f0: float, f1: float, g0: float, g1: float, c: float) -> wp.vec2:
    """The cubic Hermite correction of a lerp on an edge of length ``c`` and its derivative along the edge."""
    sl = (f1 - f0) / c
    a = g0 - sl
    b = g1 - sl
    val = c * t * (1.0 - t) * ((1.0 - t) * a - t * b)
    der = (1.0 - t) * (1.0 - 3.0 * t) * a - t * (2.0 - 3.0 * t) * b
    return wp.vec2(val, der)


@wp.func
def _axis_terms(m: MeshMap, base: int, axis: int, t: wp.vec3) -> wp.vec4:
    """Hermite corrections along ``axis`` on the cell's 4 edges parallel to it, blended over the other two axes:
    (value, d/d axis, d/d u, d/d v), (axis, u, v) cyclic."""
    stride = wp.vec3i(1, 9, 81)
    ua = (axis + 1) % 3
    va = (axis + 2) % 3
    out = wp.vec4(0.0, 0.0, 0.0, 0.0)
    for e in range(4):
        iu = e % 2
        iv = e // 2
        n0 = base + iu * stride[ua] + iv * stride[va]
        a = m.lam[n0]
        b = m.lam[n0 + stride[axis]]
        hc = _herm(t[axis], a[0], b[0], a[1 + axis], b[1 + axis], m.cell)
        wu = wp.where(iu == 1, t[ua], 1.0 - t[ua])
        wv = wp.where(iv == 1, t[va], 1.0 - t[va])
        du = wp.where(iu == 1, 1.0, -1.0) / m.cell
        dv = wp.where(iv == 1, 1.0, -1.0) / m.cell
        out += wp.vec4(wu * wv * hc[0], wu * wv * hc[1], du * wv * hc[0], wu * dv * hc[0])
    return out


@wp.func
def _deep_lambda(m: MeshMap, code: int) -> wp.vec4:
    return wp.vec4(wp.where(code == EMPTY_SOLID, 1.0, 0.0), 0.0, 0.0, 0.0)


@wp.func
def map_lambda_linear(m: MeshMap, x: wp.vec3) -> wp.vec4:
    """(Λ, ∇Λ) [1, 1/m] at ``x`` [m] (body frame), value and gradient interpolated trilinearly."""
    base = map_base(m, x)
    if base < 0:
        return _deep_lambda(m, base)
    t = map_frac(m, x)
    out = wp.vec4(0.0, 0.0, 0.0, 0.0)
    for c in range(8):
        i = c % 2
        j = (c // 2) % 2
        k = c // 4
        w = wp.where(i == 1, t[0], 1.0 - t[0]) * wp.where(j == 1, t[1], 1.0 - t[1]) * wp.where(k == 1, t[2], 1.0 - t[2])
        out += w * m.lam[base + i + 9 * j + 81 * k]
    return out


@wp.func
def map_lambda(m: MeshMap, x: wp.vec3) -> wp.vec4:
    """(Λ, ∇Λ) [1, 1/m] at ``x`` [m] (body frame): trilinear values plus, along each axis, the cubic Hermite
    correction of the cell's edges from the stored gradients; the returned gradient is that interpolant's
    (exact for cubic Λ, equal to the stored quadrature gradient at the nodes)."""
    base = map_base(m, x)
    if base < 0:
        return _deep_lambda(m, base)
    t = map_frac(m, x)
    val = float(0.0)
    grad = wp.vec3(0.0, 0.0, 0.0)
    for c in range(8):
        i = c % 2
        j = (c // 2) % 2
        k = c // 4
        wx = wp.where(i == 1, t[0], 1.0 - t[0])
        wy = wp.where(j == 1, t[1], 1.0 - t[1])
        wz = wp.where(k == 1, t[2], 1.0 - t[2])
        f = m.lam[base + i + 9 * j + 81 * k][0]
        sx = wp.where(i == 1, 1.0, -1.0) / m.cell
        sy = wp.where(j == 1, 1.0, -1.0) / m.cell
        sz = wp.where(k == 1, 1.0, -1.0) / m.cell
        val += wx * wy * wz * f
        grad += f * wp.vec3(sx * wy * wz, wx * sy * wz, wx * wy * sz)
    for axis in range(3):
        a = _axis_terms(m, base, axis, t)
        val += a[0]
        grad[axis] = grad[axis] + a[1]
        grad[(axis + 1) % 3] = grad[(axis + 1) % 3] + a[2]
        grad[(axis + 2) % 3] = grad[(axis + 2) % 3] + a[3]
    return wp.vec4(val, grad[0], grad[1], grad[2])


@wp.func
def map_phi(m: MeshMap, x: wp.vec3) -> wp.vec4:
    """(Φ, ∇Φ) [m, 1] at ``x`` [m] (body frame), trilinear; (±FAR, 0) where no node is stored (+: fluid side)."""
    base = map_base(m, x)
    if base < 0:
        return wp.vec4(wp.where(base == EMPTY_SOLID, -FAR, FAR), 0.0, 0.0, 0.0)
    t = map_frac(m, x)
    out = wp.vec4(0.0, 0.0, 0.0, 0.0)
    for c in range(8):
        i = c % 2
        j = (c // 2) % 2
        k = c // 4
        w = wp.where(i == 1, t[0], 1.0 - t[0]) * wp.where(j == 1, t[1], 1.0 - t[1]) * wp.where(k == 1, t[2], 1.0 - t[2])
        out += w * m.phi[base + i + 9 * j + 81 * k]
    return out


@wp.func
def map_moment(m: MeshMap, x: wp.vec3) -> wp.vec3:
    """Q [1] at ``x`` [m] (body frame), trilinear; zero when the map was built without a gravity direction."""
    if m.has_mom == 0:
        return wp.vec3(0.0, 0.0, 0.0)
    base = map_base(m, x)
    if base < 0:
        return wp.where(base == EMPTY_SOLID, 0.5 * m.gdir, wp.vec3(0.0, 0.0, 0.0))
    t = map_frac(m, x)
    out = wp.vec3(0.0, 0.0, 0.0)
    for c in range(8):
        i = c % 2
        j = (c // 2) % 2
        k = c // 4
        w = wp.where(i == 1, t[0], 1.0 - t[0]) * wp.where(j == 1, t[1], 1.0 - t[1]) * wp.where(k == 1, t[2], 1.0 - t[2])
        out += w * m.mom[base + i + 9 * j + 81 * k]
    return out


@wp.kernel
def sample_map(m: MeshMap, x: wp.array(dtype=wp.vec3), hermite: int, lam: wp.array(dtype=wp.vec4),
               phi: wp.array(dtype=wp.vec4), mom: wp.array(dtype=wp.vec3)):
    """All three queries at the points ``x`` [m] (tests, tools)."""
    i = wp.tid()
    if hermite == 1:
        lam[i] = map_lambda(m, x[i])
    else:
        lam[i] = map_lambda_linear(m, x[i])
    phi[i] = map_phi(m, x[i])
    mom[i] = map_moment(m, x[i])


def sample(dmap: "DensityMap", points: np.ndarray, hermite: bool = True) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(Λ, ∇Λ) (n, 4), (Φ, ∇Φ) (n, 4) and Q (n, 3) of a built map at ``points`` [m] (body frame), float64."""
    dev = dmap.device
    n = len(points)
    x = wp.array(np.asarray(points, dtype=np.float32).reshape(-1, 3), dtype=wp.vec3, device=dev)
    lam = wp.zeros(n, dtype=wp.vec4, device=dev)
    phi = wp.zeros(n, dtype=wp.vec4, device=dev)
    mom = wp.zeros(n, dtype=wp.vec3, device=dev)
    if n:
        wp.launch(sample_map, dim=n, inputs=[dmap.data, x, int(hermite)], outputs=[lam, phi, mom], device=dev)
    return (lam.numpy().astype(np.float64), phi.numpy().astype(np.float64), mom.numpy().astype(np.float64))


__all__ = ["EMPTY_FLUID", "EMPTY_SOLID", "FAR", "DensityMap", "MeshMap", "build_mesh_map", "map_lambda",
           "map_lambda_linear", "map_moment", "map_phi", "sample"]
