"""Density maps of triangle-mesh solids: Λ(x) = ∫_solid W(|x − y|) dy on a sparse grid near the surface.

A wall seen through its density map (Koschier & Bender 2017, "Density maps for improved SPH
boundary handling"; Bender et al. 2019, "Volume maps") adds ρ0 Λ(x) to a fluid particle's density
and pushes along ∇Λ(x), with no boundary particles. :func:`build_mesh_map` computes, per node of a
grid of spacing ``cell`` in the band |Φ| < h + 2 cell about the surface:

* (Λ, ∇Λ) [1, 1/m] by the surface quadrature of :mod:`warp_pcisph.boundary.map_build`;
* (Φ, ∇Φ) [m, 1]: the signed distance to the mesh, positive on the fluid side;
* with ``gravity_dir`` ĝ: Q(x) = ∫_solid ĝ·(y − x) ∇_x W dy [1], the first moment of the hydrostatic boundary
  pressure p_i + ρ0 g ĝ·(y − x_i) (computed as the half below x minus the half above).

Layout: blocks of 8³ cells, each stored with its apron as 9³ nodes, so that a query reads one
block; a dense int32 table over the padded bounding box holds a block's index, or
:data:`EMPTY_FLUID` / :data:`EMPTY_SOLID` for a block without nodes (decided by the sign at its
centre, which lies farther than the band plus half a block diagonal from the surface). Beyond the
table: fluid for an obstacle, solid for a container. Off the band Λ is 0 (fluid) or 1 (solid),
∇Λ = 0, Φ = ±:data:`FAR`, Q = 0 (fluid) or ĝ (solid: the whole kernel's ĝ ∫ W).

Queries (in the map's body frame): :func:`map_lambda` interpolates (Λ, ∇Λ) with a cubic-exact
Hermite scheme built from the stored values and gradients of the cell's 8 nodes (its gradient
equals the stored quadrature gradient at the nodes); :func:`map_lambda_linear` is plain trilinear,
value and gradient separately; :func:`map_phi` and :func:`map_moment` are trilinear.

Accuracy (``tests/test_maps.py``, h = 2 s, against a brute-force ray quadrature): the stored nodes are
within 1e-5 of it, so the interpolation sets the error. With :func:`map_lambda` the largest errors over
a box, cylinder, wedge (also rotated), container and drinking glass were, for Λ (of 1) and ∇Λ (of its
flat-wall maximum 1.4/h): 0.16 % and 1.3 % at cell = s/2, 0.035 % and 0.37 % at s/3, 0.028 % and
0.17 % at s/4. Pass cell <= s/3 for 0.5 % in ∇Λ. The interpolated ∇Λ jumps across cell faces by up to
about twice that error (its normal component; Λ itself is continuous).
"""

import numpy as np
import warp as wp

from .map_build import FAR, NODES_PER_BLOCK
from .map_host import EMPTY_FLUID, EMPTY_SOLID, DensityMap, MeshMap, build_mesh_map


@wp.func
def map_base(m: MeshMap, x: wp.vec3) -> int:
    """Index of the cell's (0, 0, 0) node for ``x`` [m], or a table code (< 0) where no node is stored."""
    rel = (x - m.origin) / m.cell
    span = 8.0 * wp.vec3(float(m.dims[0]), float(m.dims[1]), float(m.dims[2]))
    if not (rel[0] >= 0.0 and rel[1] >= 0.0 and rel[2] >= 0.0 and rel[0] < span[0] and rel[1] < span[1]
            and rel[2] < span[2]):  # also false for NaN; tested before the conversion to int
        return wp.where(m.outside == 1, EMPTY_SOLID, EMPTY_FLUID)
    bi = wp.min(int(rel[0] / 8.0), m.dims[0] - 1)
    bj = wp.min(int(rel[1] / 8.0), m.dims[1] - 1)
    bk = wp.min(int(rel[2] / 8.0), m.dims[2] - 1)
    code = m.table[(bk * m.dims[1] + bj) * m.dims[0] + bi]
    if code < 0:
        return code
    i = wp.clamp(int(wp.floor(rel[0])) - 8 * bi, 0, 7)
    j = wp.clamp(int(wp.floor(rel[1])) - 8 * bj, 0, 7)
    k = wp.clamp(int(wp.floor(rel[2])) - 8 * bk, 0, 7)
    return code * NODES_PER_BLOCK + (k * 9 + j) * 9 + i


@wp.func
def trilinear4(a: wp.array(dtype=wp.vec4), base: int, t: wp.vec3) -> wp.vec4:
    """Trilinear blend of a cell's 8 nodes in a 9³-node block from its (0, 0, 0) node ``base``, at fractions ``t``."""
    out = wp.vec4(0.0, 0.0, 0.0, 0.0)
    for c in range(8):
        i = c % 2
        j = (c // 2) % 2
        k = c // 4
        w = wp.where(i == 1, t[0], 1.0 - t[0]) * wp.where(j == 1, t[1], 1.0 - t[1]) * wp.where(k == 1, t[2], 1.0 - t[2])
        out += w * a[base + i + 9 * j + 81 * k]
    return out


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
def _axis_terms(t: wp.vec3, axis: int, c: float, a00: wp.vec4, b00: wp.vec4, a10: wp.vec4, b10: wp.vec4,
                a01: wp.vec4, b01: wp.vec4, a11: wp.vec4, b11: wp.vec4) -> wp.vec4:
    """Hermite corrections on the cell's 4 edges along ``axis`` (ends a, b; indexed by the cell corner along the
    next two axes u, v, cyclic) blended bilinearly over u and v: (value, d/d axis, d/du, d/dv)."""
    ta = t[axis]
    tu = t[(axis + 1) % 3]
    tv = t[(axis + 2) % 3]
    k = axis + 1
    e00 = _herm(ta, a00[0], b00[0], a00[k], b00[k], c)
    e10 = _herm(ta, a10[0], b10[0], a10[k], b10[k], c)
    e01 = _herm(ta, a01[0], b01[0], a01[k], b01[k], c)
    e11 = _herm(ta, a11[0], b11[0], a11[k], b11[k], c)
    lo = (1.0 - tu) * e00 + tu * e10  # v = 0
    hi = (1.0 - tu) * e01 + tu * e11  # v = 1
    val = (1.0 - tv) * lo + tv * hi
    du = ((1.0 - tv) * (e10[0] - e00[0]) + tv * (e11[0] - e01[0])) / c
    return wp.vec4(val[0], val[1], du, (hi[0] - lo[0]) / c)


@wp.func
def _deep_lambda(m: MeshMap, code: int) -> wp.vec4:
    return wp.vec4(wp.where(code == EMPTY_SOLID, 1.0, 0.0), 0.0, 0.0, 0.0)


@wp.func
def map_lambda_linear(m: MeshMap, x: wp.vec3) -> wp.vec4:
    """(Λ, ∇Λ) [1, 1/m] at ``x`` [m] (body frame), value and gradient interpolated trilinearly."""
    base = map_base(m, x)
    if base < 0:
        return _deep_lambda(m, base)
    return trilinear4(m.lam, base, map_frac(m, x))


@wp.func
def map_lambda(m: MeshMap, x: wp.vec3) -> wp.vec4:
    """(Λ, ∇Λ) [1, 1/m] at ``x`` [m] (body frame): trilinear values plus, along each axis, the cubic Hermite
    correction of the cell's edges from the stored gradients; the returned gradient is that interpolant's
    (exact for cubic Λ, equal to the stored quadrature gradient at the nodes). Reads the cell's 8 nodes."""
    base = map_base(m, x)
    if base < 0:
        return _deep_lambda(m, base)
    t = map_frac(m, x)
    c = m.cell
    c0 = m.lam[base]
    c1 = m.lam[base + 1]
    c2 = m.lam[base + 9]
    c3 = m.lam[base + 10]
    c4 = m.lam[base + 81]
    c5 = m.lam[base + 82]
    c6 = m.lam[base + 90]
    c7 = m.lam[base + 91]
    # trilinear part and its gradient
    y0 = (1.0 - t[0]) * wp.vec4(c0[0], c2[0], c4[0], c6[0]) + t[0] * wp.vec4(c1[0], c3[0], c5[0], c7[0])
    dx = wp.vec4(c1[0] - c0[0], c3[0] - c2[0], c5[0] - c4[0], c7[0] - c6[0]) / c
    z0 = (1.0 - t[1]) * y0[0] + t[1] * y0[1]
    z1 = (1.0 - t[1]) * y0[2] + t[1] * y0[3]
    val = (1.0 - t[2]) * z0 + t[2] * z1
    gx = (1.0 - t[2]) * ((1.0 - t[1]) * dx[0] + t[1] * dx[1]) + t[2] * ((1.0 - t[1]) * dx[2] + t[1] * dx[3])
    gy = ((1.0 - t[2]) * (y0[1] - y0[0]) + t[2] * (y0[3] - y0[2])) / c
    gz = (z1 - z0) / c
    ex = _axis_terms(t, 0, c, c0, c1, c2, c3, c4, c5, c6, c7)  # u = y, v = z
    ey = _axis_terms(t, 1, c, c0, c2, c4, c6, c1, c3, c5, c7)  # u = z, v = x
    ez = _axis_terms(t, 2, c, c0, c4, c1, c5, c2, c6, c3, c7)  # u = x, v = y
    val += ex[0] + ey[0] + ez[0]
    gx += ex[1] + ey[3] + ez[2]
    gy += ex[2] + ey[1] + ez[3]
    gz += ex[3] + ey[2] + ez[1]
    return wp.vec4(val, gx, gy, gz)


@wp.func
def map_phi(m: MeshMap, x: wp.vec3) -> wp.vec4:
    """(Φ, ∇Φ) [m, 1] at ``x`` [m] (body frame), trilinear; (±FAR, 0) where no node is stored (+: fluid side)."""
    base = map_base(m, x)
    if base < 0:
        return wp.vec4(wp.where(base == EMPTY_SOLID, -FAR, FAR), 0.0, 0.0, 0.0)
    return trilinear4(m.phi, base, map_frac(m, x))


@wp.func
def map_moment(m: MeshMap, x: wp.vec3) -> wp.vec3:
    """Q [1] at ``x`` [m] (body frame), trilinear; zero when the map was built without a gravity direction."""
    if m.has_mom == 0:
        return wp.vec3(0.0, 0.0, 0.0)
    base = map_base(m, x)
    if base < 0:
        return wp.where(base == EMPTY_SOLID, m.gdir, wp.vec3(0.0, 0.0, 0.0))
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
